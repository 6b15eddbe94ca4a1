"""The plausibility gate on the operator's poses."""

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from moca_drake.human.body_model import INDEX, NUM_SEGMENTS, ForwardKinematics, MakeBodyModel
from moca_drake.human.human_signal import pack_poses
from moca_drake.human.pose_gate import PoseGate, PoseGateConfig
from moca_drake.human.postures import StandingPose

BODY = MakeBodyModel()
H = 1.0 / 80.0


def frame(lean=0.0, shift=(0.0, 0.0, 0.0)):
    rel = np.tile(np.eye(3), (NUM_SEGMENTS, 1, 1))
    rel[0] = Rotation.from_euler("y", lean).as_matrix()
    p0, R = StandingPose(BODY, rel)
    p = ForwardKinematics(BODY, p0, R) + np.asarray(shift)
    return pack_poses(p, Rotation.from_matrix(R).as_quat(scalar_first=True))


def run(gate, frames):
    """Each frame at its 80 Hz tick: the gate's output, then its update (as the Simulator does)."""
    context = gate.CreateDefaultContext()
    out = []
    for k, x in enumerate(frames):
        context.SetTime(k * H)
        gate.get_segment_poses_input_port().FixValue(context, x)
        out.append(gate.GetOutputPort("segment_poses").Eval(context).copy())
        context.SetDiscreteState(gate.EvalUniquePeriodicDiscreteUpdate(context))
    return out, gate.GetOutputPort("gate_status").Eval(context)


def test_a_person_moving_passes_unchanged():
    frames = [frame(lean=0.2 * math.sin(k / 10.0), shift=(0.01 * k, 0.0, 0.0)) for k in range(80)]  # 0.8 m/s walk
    out, status = run(PoseGate(BODY), frames)
    for x, y in zip(frames, out):
        np.testing.assert_array_equal(x, y)
    np.testing.assert_array_equal(status, 0.0)


@pytest.mark.parametrize("fault, reason", [("segment", 1), ("huge", 3), ("far", 3), ("nan", 0)])
def test_a_frame_no_person_produces_is_rejected(fault, reason):
    """One bad frame among good ones: NaN out, counted under its reason; the next good frame passes."""
    frames = [frame() for _ in range(5)]
    bad = frames[2].reshape(NUM_SEGMENTS, 7).copy()
    if fault == "segment":
        bad[INDEX["RightHand"], :3] += [0.0, 0.5, 0.0]  # the hand 0.5 m off its forearm
    elif fault == "huge":
        bad[:, :3] = 3e38  # a float32's largest, everywhere
    elif fault == "far":
        bad[INDEX["Pelvis"], 0] = 1e30
    else:
        bad[4, 2] = math.nan
    frames[2] = bad.ravel()
    out, status = run(PoseGate(BODY), frames)
    assert np.all(np.isnan(out[2]))
    for k in (0, 1, 3, 4):
        np.testing.assert_array_equal(out[k], frames[k])
    expected = np.zeros(4)
    expected[reason] = 1.0
    np.testing.assert_array_equal(status, expected)


def test_a_jump_is_rejected_and_a_new_place_is_accepted_after_the_reanchor_frames():
    """The whole body 50 m away in one frame (speed 4000 m/s): rejected; the stream staying there
    (the capture's origin was reset) is accepted after reanchor_frames consistent frames."""
    config = PoseGateConfig()
    frames = [frame() for _ in range(5)] + [frame(shift=(50.0, 0.0, 0.0)) for _ in range(config.reanchor_frames + 5)]
    out, status = run(PoseGate(BODY, config), frames)
    rejected = [k for k, y in enumerate(out) if np.all(np.isnan(y))]
    assert rejected == list(range(5, 5 + config.reanchor_frames))
    assert status[2] == config.reanchor_frames
    np.testing.assert_array_equal(out[-1], frames[-1])


def test_legs_are_not_checked_for_an_upper_body_suit():
    """An UpperBody MVNX fills the leg segments with the pelvis: rejected by the full check, passed
    with check_legs=False."""
    x = frame().reshape(NUM_SEGMENTS, 7).copy()
    for name in ("RightUpperLeg", "RightLowerLeg", "RightFoot", "RightToe", "LeftUpperLeg", "LeftLowerLeg",
                 "LeftFoot", "LeftToe"):
        x[INDEX[name]] = x[INDEX["Pelvis"]]
    frames = [x.ravel()] * 3
    _, status = run(PoseGate(BODY), frames)
    assert status[1] == 3
    out, status = run(PoseGate(BODY, check_legs=False), frames)
    np.testing.assert_array_equal(status, 0.0)
    np.testing.assert_array_equal(out[-1], frames[-1])


def kick(t: float) -> np.ndarray:
    """A standing body whose right leg swings forward about the hip in a kick: ±0.9 rad at 1.5 Hz,
    the toe at up to 0.9 x 9.4 x 0.95 ≈ 8.0 m/s (a real kick's toe: 7.4-8.0 m/s)."""
    from moca_drake.human.postures import OrientationsFromJointRotations

    rel = np.tile(np.eye(3), (NUM_SEGMENTS, 1, 1))
    rel[INDEX["RightUpperLeg"]] = Rotation.from_euler("y", -0.9 * math.sin(2 * math.pi * 1.5 * t)).as_matrix()
    R = OrientationsFromJointRotations(rel, np.eye(3))
    p = ForwardKinematics(BODY, np.array([0.0, 0.0, BODY.hip_height]), R)
    return pack_poses(p, Rotation.from_matrix(R).as_quat(scalar_first=True))


@pytest.mark.parametrize("rate, whole_ms", [(60.0, True), (80.0, True), (120.0, False), (240.0, False)])
def test_brisk_real_rates_pass_when_judged_by_their_time_stamps(rate, whole_ms):
    """A capture at ``rate`` (MVN's time code: whole milliseconds) read at the gate's 80 Hz ticks,
    zero, one or several frames per tick, the toe at up to 8 m/s: with the frames' own stamps no
    frame is rejected; judged over the tick instead (no stamps), the 60 Hz capture's 16.7 ms
    steps and the 80 Hz whole-ms stamps' doubled frames read faster than 10 m/s."""
    ticks = np.arange(int(2.0 / H)) * H
    frames = np.arange(int(2.2 * rate)) / rate
    if whole_ms:
        frames = np.round(frames * 1000.0) / 1000.0  # MVN's time code: 12 and 13 ms steps at 80 Hz
    arrivals = frames + 0.0004  # each frame arrives as it is stamped (the sender's clock), just after
    toe, stamps = [], []
    for t in ticks:
        j = int(np.searchsorted(arrivals, t + 1e-12, side="right")) - 1  # the newest frame at the tick
        stamps.append(frames[max(j, 0)])
        toe.append(kick(frames[max(j, 0)]))
    speeds = np.linalg.norm(np.diff([x.reshape(NUM_SEGMENTS, 7)[INDEX["RightToe"], :3] for x in toe], axis=0),
                            axis=1) / np.maximum(np.diff(stamps), 1e-9)
    assert 7.0 < speeds.max() <= 8.5  # the toe as fast as a real kick's

    def rejected(with_stamps: bool) -> float:
        gate = PoseGate(BODY)
        context = gate.CreateDefaultContext()
        for k, (x, s) in enumerate(zip(toe, stamps)):
            context.SetTime(k * H)
            gate.get_segment_poses_input_port().FixValue(context, x)
            if with_stamps:
                gate.get_frame_time_input_port().FixValue(context, [s])
            context.SetDiscreteState(gate.EvalUniquePeriodicDiscreteUpdate(context))
        return gate.GetOutputPort("gate_status").Eval(context)[2]

    assert rejected(True) == 0
    if rate in (60.0, 80.0):
        assert rejected(False) > 0  # the bug the stamps fix

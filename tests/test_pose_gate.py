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

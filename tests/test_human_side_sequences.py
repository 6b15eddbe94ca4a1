"""No input sequence crashes the human side, and every output stays finite and within its bounds.

The human-side systems of Fig. 2 behind the plausibility gate (watchdog, mode switch, motion planner,
CoP estimator, virtual torques, tele-impedance) are driven frame by frame through arbitrary
interleavings of valid poses (standing, leaning, arms raised: enough to switch modes), NaN, Inf,
huge but finite values, degenerate quaternions, 50 m jumps, garbage, repeated (a source that did
not update) and stalled frames, with the frames' own time stamps jittered, repeated or going
backwards. hypothesis draws the sequences, each driven on the loop's staged schedule (the
estimators one STAGE_OFFSET after the frame, the virtual torques and the planner two) and with
every system at the frame's instant; the regression cases of real captures that crashed the loop
are pinned as explicit examples. The crash sequence's latch test drives the latter: frame by frame
every stage sees the same frame, and the loop's version, the jump between the switch's stage and
the planner's, is the fault matrix's (moca_drake.app.faults, jump_at_switch).
"""

import math

from hypothesis import HealthCheck, example, given, settings
from hypothesis_profiles import Examples
from hypothesis import strategies as st
import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from scipy.spatial.transform import Rotation

from moca_drake.human.arm_model import ArmSegmentRotations
from moca_drake.human.body_model import INDEX, NUM_SEGMENTS, ForwardKinematics, MakeBodyModel
from moca_drake.human.cop_estimator import CopEstimator
from moca_drake.human.human_side import STAGE_OFFSET
from moca_drake.human.human_signal import POSE_SIZE, pack_poses
from moca_drake.human.mode_switch import ModeSwitch, ModeSwitchConfig, Phase
from moca_drake.human.motion_planner import _LATCHED, MotionPlanner, MotionPlannerConfig
from moca_drake.human.operator_watchdog import OperatorWatchdog
from moca_drake.human.pose_gate import PoseGate
from moca_drake.human.postures import StandingPose
from moca_drake.human.sesc import sesc_from_body, SescModel
from moca_drake.human.tele_impedance import TeleImpedance, TeleImpedanceConfig
from moca_drake.human.virtual_torques import VirtualTorques
from moca_drake.primitives import ConstantVector

BODY = MakeBodyModel()
FRAME = 1.0 / 80.0
EE = np.array([0.9, 0.1, 0.8, 0.0, 1.0, 0.0, 0.0])  # the measured TCP (x, y, z, qw, qx, qy, qz)
TELE = TeleImpedanceConfig()
PLANNER = MotionPlannerConfig()
MAX_FORCE = 60.0  # VirtualTorques' default saturation (N)


def _pose(right: float, left: float, pitch: float, roll: float, yaw: float, xy) -> np.ndarray:
    rel = np.tile(np.eye(3), (NUM_SEGMENTS, 1, 1))
    for side, flexion in (("Right", right), ("Left", left)):
        R_UA, R_FA, R_H = ArmSegmentRotations(np.array([flexion, 0, 0, 0.3, 0, 0, 0]))
        rel[INDEX[f"{side}UpperArm"]] = R_UA
        rel[INDEX[f"{side}ForeArm"]] = R_UA.T @ R_FA
        rel[INDEX[f"{side}Hand"]] = R_FA.T @ R_H
    p0, R = StandingPose(BODY, rel, yaw=yaw, xy=xy)
    # A lean about the ankles (the whole body tilts about the floor point under the pelvis).
    tilt = Rotation.from_euler("xy", [roll, pitch]).as_matrix()
    p = ForwardKinematics(BODY, p0, R)
    pivot = np.array([p0[0], p0[1], 0.0])
    p = (p - pivot) @ tilt.T + pivot
    R = tilt @ R
    return pack_poses(p, Rotation.from_matrix(R).as_quat(scalar_first=True))


def _build(staged: bool):
    """The human side behind the gate; ``staged``: on the loop's schedule (the estimators one
    STAGE_OFFSET after the frame, the virtual torques and the planner two, the virtual torques on
    the CoP's frame time: moca_drake.human.human_side), else every system at the frame's instant
    (each system's default, as a diagram of one's own builds them)."""
    first, second = (STAGE_OFFSET, 2 * STAGE_OFFSET) if staged else (0.0, 0.0)
    builder = DiagramBuilder()
    gate = builder.AddNamedSystem("pose_gate", PoseGate(BODY, period=FRAME, offset=first))
    watchdog = builder.AddNamedSystem("watchdog", OperatorWatchdog(offset=first))
    switch = builder.AddNamedSystem("mode_switch", ModeSwitch(ModeSwitchConfig(), offset=first))
    planner = builder.AddNamedSystem("planner", MotionPlanner(PLANNER, offset=second))
    cop = builder.AddNamedSystem("cop", CopEstimator(SescModel(d=sesc_from_body(BODY), calibration_rms_m=math.nan,
                                                               num_postures=0), BODY, period=FRAME, offset=first))
    virtual = builder.AddNamedSystem("virtual", VirtualTorques(period=FRAME, max_force=MAX_FORCE, offset=second))
    tele = builder.AddNamedSystem("tele", TeleImpedance(BODY, TELE, offset=first))
    ee = builder.AddNamedSystem("ee", ConstantVector(EE))
    base = builder.AddNamedSystem("base", ConstantVector(np.array([0.2, -0.1, 0.3])))
    poses = gate.GetOutputPort("segment_poses")
    for sink in (watchdog.get_segment_poses_input_port(), switch.get_segment_poses_input_port(),
                 planner.get_segment_poses_input_port(), cop.get_segment_poses_input_port(),
                 tele.get_segment_poses_input_port()):
        builder.Connect(poses, sink)
    builder.Connect(switch.GetOutputPort("phase"), planner.get_phase_input_port())
    builder.Connect(ee.get_output_port(), planner.get_ee_pose_measured_input_port())
    builder.Connect(base.get_output_port(), planner.get_base_pose_measured_input_port())
    builder.Connect(cop.GetOutputPort("cop_displacement"), virtual.get_cop_displacement_input_port())
    builder.ExportInput(gate.get_segment_poses_input_port(), "poses")
    builder.ExportInput(gate.get_frame_time_input_port(), "frame_time")
    if staged:
        builder.Connect(gate.GetOutputPort("frame_time"), cop.get_frame_time_input_port())
        builder.Connect(cop.GetOutputPort("frame_time"), virtual.get_frame_time_input_port())
    else:
        builder.Connect(gate.GetOutputPort("frame_time"), virtual.get_frame_time_input_port())
    builder.ExportInput(tele.get_emg_input_port(), "emg")
    return builder.Build()


DIAGRAM, STAGED = _build(False), _build(True)
_NAMES = ("pose_gate", "watchdog", "mode_switch", "planner", "cop", "virtual", "tele")

# A frame kind and how many frames of it in a row.
KINDS = ("valid", "raised", "both_raised", "nan", "inf", "huge", "zero_quaternion", "jump", "garbage", "repeat",
         "stall")
segments = st.lists(st.tuples(st.sampled_from(KINDS), st.integers(1, 50),
                              st.floats(-0.15, 0.15), st.floats(-0.1, 0.1)), min_size=1, max_size=8)
time_stamps = st.sampled_from(("exact", "jitter", "repeated", "backwards"))


#: The kinds no person could be: the gate must pass none of them on, and the operator is lost. A
#: jump (the whole body 50 m from the last valid frame) is one only against the frame the gate
#: passed just before: as a first frame, after a loss, or repeated, it is a person standing there.
IMPOSSIBLE = ("nan", "inf", "huge", "zero_quaternion", "garbage", "stall")


def _frames(plan, seed):
    """The sequence of (pose, frame time, kind) a plan of segments gives."""
    rng = np.random.default_rng(seed)
    last = _pose(0.0, 0.0, 0.0, 0.0, 0.0, (0.0, 0.0))
    out = []
    t = 0.0
    for kind, count, pitch, roll in plan:
        # A posture held through the segment, with a little tremor (a person's valid frames are
        # smooth: the gate's speed check would rightly reject postures that jump between frames).
        right = 1.5 if kind != "valid" else rng.uniform(0.0, 0.4)
        left = 1.5 if kind == "both_raised" else rng.uniform(0.0, 0.3)
        for _ in range(count):
            t += FRAME
            if kind in ("valid", "raised", "both_raised"):
                x = _pose(right + rng.normal(0, 0.003), left, pitch, roll, 0.0, (0.0, 0.0))
                last = x
            elif kind == "nan" or kind == "stall":
                x = np.full(POSE_SIZE, np.nan)
            elif kind == "inf":
                x = last.copy()
                x[rng.integers(POSE_SIZE)] = np.inf
            elif kind == "huge":
                x = last.copy()
                x[0:3] = 1e30
            elif kind == "zero_quaternion":
                x = last.copy()
                k = rng.integers(NUM_SEGMENTS)
                x[7 * k + 3:7 * k + 7] = 0.0
            elif kind == "jump":
                x = last.copy()
                x.reshape(NUM_SEGMENTS, 7)[:, :3] += [50.0, 0.0, 0.0]
            elif kind == "garbage":
                x = rng.uniform(-1e3, 1e3, POSE_SIZE)
            else:  # repeat: the source did not update
                x = last
            out.append((x, t, kind))
    return out


def _stamp(t, k, mode, rng):
    if mode == "jitter":
        return round(t + rng.uniform(-0.004, 0.004), 3)
    if mode == "repeated":
        return round(t - (k % 2) * FRAME, 3)
    if mode == "backwards":
        return t if k % 17 else t - 5.0
    return t


def _drive(frames, stamps="exact", emg_seed=0, record=None, diagram=DIAGRAM):
    """Steps the human side (``diagram``: DIAGRAM or STAGED) frame by frame, checking every
    frame's outputs at its end; returns the mode switch's phase after each frame. ``record`` (a
    dict) receives per frame the planner's entry latch ("latched") and its target ("target")."""
    DIAGRAM = diagram  # noqa: N806
    SYSTEMS = {name: diagram.GetSubsystemByName(name) for name in _NAMES}  # noqa: N806
    context = DIAGRAM.CreateDefaultContext()
    simulator = Simulator(DIAGRAM, context)
    rng = np.random.default_rng(emg_seed)
    ctx = {name: s.GetMyContextFromRoot(context) for name, s in SYSTEMS.items()}
    lo, hi = TELE.min_stiffness, TELE.max_stiffness
    phases, passed = [], None  # passed: the previous frame, if the gate passed it on
    for k, (x, t, kind) in enumerate(frames):
        DIAGRAM.get_input_port(0).FixValue(context, x)
        if DIAGRAM.num_input_ports() == 3:
            DIAGRAM.GetInputPort("frame_time").FixValue(context, [_stamp(t, k, stamps, rng)])
        emg = rng.normal(0.0, 0.3, (25, 2))
        if k % 23 == 5:
            emg[3, 1] = np.nan  # a broken sample now and then
        DIAGRAM.GetInputPort("emg").FixValue(context, emg)
        simulator.AdvanceTo(context.get_time() + FRAME)
        gated = SYSTEMS["pose_gate"].GetOutputPort("segment_poses").Eval(ctx["pose_gate"])
        assert np.all(np.isfinite(gated)) or np.all(np.isnan(gated))
        lost = SYSTEMS["watchdog"].GetOutputPort("operator_lost").Eval(ctx["watchdog"])[0]
        assert lost in (0.0, 1.0)
        jumped = kind == "jump" and passed is not None and np.linalg.norm(x[:3] - passed[:3]) > 40.0
        if kind in IMPOSSIBLE or jumped:  # nothing of it reaches the loop, and the operator counts as lost
            assert np.all(np.isnan(gated)) and lost == 1.0, (k, kind)
        passed = x if np.all(np.isfinite(gated)) else None
        phase = SYSTEMS["mode_switch"].GetOutputPort("phase").Eval(ctx["mode_switch"])[0]
        assert phase in (Phase.kLocomotion, Phase.kManipulation, Phase.kSwitchingBack)
        phases.append(int(phase))
        target = SYSTEMS["planner"].GetOutputPort("ee_pose_desired").Eval(ctx["planner"])
        if record is not None:
            record.setdefault("latched", []).append(ctx["planner"].get_discrete_state(0).value()[_LATCHED])
            record.setdefault("target", []).append(target.copy())
        twist = SYSTEMS["planner"].GetOutputPort("ee_twist_desired").Eval(ctx["planner"])
        assert np.all(np.isfinite(target)) and np.all(np.isfinite(twist))
        assert abs(np.linalg.norm(target[3:]) - 1.0) < 1e-6
        assert np.linalg.norm(target[:3] - EE[:3]) <= PLANNER.max_lead + 1e-9
        assert np.linalg.norm(twist[:3]) <= PLANNER.max_speed + 1e-6
        assert np.linalg.norm(twist[3:]) <= PLANNER.max_angular_speed + 1e-6
        dcp = SYSTEMS["cop"].GetOutputPort("cop_displacement").Eval(ctx["cop"])
        assert np.all(np.isfinite(dcp))
        tau = SYSTEMS["virtual"].get_virtual_torque_output_port().Eval(ctx["virtual"])
        assert np.all(np.isfinite(tau)) and math.hypot(tau[0], tau[1]) <= MAX_FORCE + 1e-9
        K = SYSTEMS["tele"].GetOutputPort("stiffness_desired").Eval(ctx["tele"]).reshape(6, 6)
        assert np.all(np.isfinite(K))
        e = np.linalg.eigvalsh(0.5 * (K[:3, :3] + K[:3, :3].T))
        assert lo - 1e-6 <= e.min() and e.max() <= hi + 1e-6
    return phases


# The sequence that crashed the loop (a ValueError in the motion planner): the right arm raised
# long enough to switch (the switch's phase changes on the hold's last frame and the planner sees
# it on the next), an implausible frame on the planner's first tick of Manipulation, then valid
# frames.
SWITCHED_AFTER = _drive(_frames([("raised", 2 * ModeSwitchConfig().hold_frames, 0.0, 0.0)], 0)).index(
    Phase.kManipulation)  # the index of the frame whose tick switched
CRASH = [("raised", SWITCHED_AFTER + 1, 0.0, 0.0), ("jump", 1, 0.0, 0.0), ("raised", 10, 0.0, 0.0)]


@settings(max_examples=Examples(40), suppress_health_check=[HealthCheck.too_slow])
@given(plan=segments, seed=st.integers(0, 2 ** 16), stamps=time_stamps)
@example(plan=CRASH, seed=0, stamps="exact")
@example(plan=[("raised", 40, 0.0, 0.0), ("nan", 1, 0.0, 0.0), ("raised", 20, 0.0, 0.0)], seed=1, stamps="repeated")
@example(plan=[("raised", 45, 0.1, 0.0), ("both_raised", 30, 0.0, 0.0), ("zero_quaternion", 2, 0.0, 0.0),
               ("valid", 30, 0.0, 0.0), ("raised", 45, 0.0, 0.0)], seed=2, stamps="backwards")
def test_no_sequence_crashes_the_human_side(plan, seed, stamps):
    """Every frame's outputs are checked inside _drive: finite and within their bounds, every frame
    no person could be refused by the gate with the operator lost on that frame; here, that every
    frame of the sequence was stepped through, on the loop's staged schedule (the virtual torques
    on the CoP's frame time) and with every system at the frame's instant."""
    frames = _frames(plan, seed)
    for diagram in (STAGED, DIAGRAM):
        assert len(_drive(frames, stamps, seed, diagram=diagram)) == len(frames) == sum(c for _, c, _, _ in plan)


def test_an_implausible_frame_at_the_switch_delays_the_latch():
    """The crash sequence: Manipulation is entered, the planner latches its entry on the first
    valid frame after the rejected one (one frame later than with no rejected frame, and not
    before), and the target starts at the measured TCP, where it had been following the robot."""
    clean, crashed = {}, {}
    _drive(_frames([("raised", SWITCHED_AFTER + 12, 0.0, 0.0)], 0), record=clean)
    phases = _drive(_frames(CRASH, 0), record=crashed)
    assert phases.index(Phase.kManipulation) == SWITCHED_AFTER
    assert phases[-1] == Phase.kManipulation
    first_clean = clean["latched"].index(1.0)
    first = crashed["latched"].index(1.0)
    jump = SWITCHED_AFTER + 1  # the rejected frame's index in CRASH
    assert first_clean == jump and first == jump + 1
    assert all(v == 1.0 for v in crashed["latched"][first:])  # latched once, and held
    for target in crashed["target"][:first + 1]:
        np.testing.assert_allclose(target, EE, atol=1e-12)


def test_invalid_frames_restart_the_gesture_hold():
    """0.4 s raised, one NaN frame, 0.4 s raised: no 0.5 s of consecutive valid frames, so no
    switch; 0.15 s more and the hold is complete."""
    n = ModeSwitchConfig().hold_frames
    plan = [("raised", int(0.8 * n), 0.0, 0.0), ("nan", 1, 0.0, 0.0), ("raised", int(0.8 * n), 0.0, 0.0)]
    assert set(_drive(_frames(plan, 0))) == {Phase.kLocomotion}
    plan[-1] = ("raised", n + 1, 0.0, 0.0)
    assert _drive(_frames(plan, 0))[-1] == Phase.kManipulation

"""The human side's compiled frames against their numpy references, to the bit.

MotionPlanner's update runs one compiled call (motion_planner._plan); PlanReference is the same
frame in numpy. TeleImpedance's frame runs two (the EMG filters, the pose to the robot's
stiffness) where it ran numpy between its kernels, and the synthetic operator's body one
(operator_pose._body_step); the numpy paths are written out here. Each pair is stepped side by
side on the same inputs (postures that wander and jump, so that the speed limit and the leash
engage; the planner's three phases in any order; frames and measured poses with NaN, the holds;
wrist goals within and beyond the arm's reach), and their results must stay equal to the last
bit: numpy's 3 x 3 products are BLAS calls and so are the kernels', in the same order.
"""

import collections
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from moca_drake.human.arm_model import _AXES as _ARM_AXES, ArmStateFromPoses
from moca_drake.human.body_model import INDEX, PARENT_INDEX, ForwardKinematics, MakeBodyModel
from moca_drake.human.emg import _sosfilt_block
from moca_drake.human.human_signal import pack_poses, unpack_poses
from moca_drake.human.motion_planner import _LATCHED, _LEASH, MotionPlanner, MotionPlannerConfig, PlanReference
from moca_drake.human.operator_pose import _FOOT_SEGMENTS, _POSE_SEGMENTS, _arm_ik, _body_step
from moca_drake.human.operator_tasks import Q_ARM_DOWN, Wait
from moca_drake.human.postures import RandomStaticPosture
from moca_drake.human.synthetic_operator import IK_DAMPING, IK_MAX_JOINT_STEP, Q_LIMITS, SyntheticOperator
from moca_drake.human.tele_impedance import TeleImpedance, TeleImpedanceConfig, _to_robot
from moca_drake.rotations import rotations_to_quaternions

BODY = MakeBodyModel()


def _assert_same_bits(a, b):
    """Equal to the bit: -0.0 and 0.0 differ here, and so do NaNs of other signs or payloads."""
    a, b = np.ascontiguousarray(a, dtype=float), np.ascontiguousarray(b, dtype=float)
    assert a.shape == b.shape
    np.testing.assert_array_equal(a.reshape(-1).view(np.uint64), b.reshape(-1).view(np.uint64))


def _frames(rng, n):
    """(phase, poses, ee, base) for n frames: a posture that wanders, with rare jumps and NaN."""
    p0, R = RandomStaticPosture(rng, BODY, scale=0.5)
    phase = 0
    ee = np.array([0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    for _ in range(n):
        if rng.random() < 0.05:
            phase = int(rng.integers(0, 3))
        turn = rng.normal(0.0, 1.0 if rng.random() < 0.05 else 0.05, 3)
        R = R @ Rotation.from_rotvec(turn).as_matrix()[None]
        poses = pack_poses(ForwardKinematics(BODY, p0, R), Rotation.from_matrix(R).as_quat(scalar_first=True))
        if rng.random() < 0.03:
            poses[rng.integers(0, poses.size)] = np.nan
        ee = ee.copy()
        ee[:3] += rng.normal(0.0, 0.01, 3)
        ee[3:] = (Rotation.from_quat(ee[3:], scalar_first=True)
                  * Rotation.from_rotvec(rng.normal(0.0, 0.05, 3))).as_quat(scalar_first=True)
        measured = ee.copy()
        if rng.random() < 0.05:
            measured[rng.integers(0, 7)] = np.nan
        base = rng.normal(0.0, 1.0, 3)
        if rng.random() < 0.05:
            base[rng.integers(0, 3)] = np.nan  # a latch that waits for a valid base pose
        yield phase, poses, measured, base


@pytest.mark.parametrize("config", [
    MotionPlannerConfig(),
    MotionPlannerConfig(scale=2.0, filter_cutoff_hz=0.0, max_lead=0.05, max_lead_angle=0.2),
    MotionPlannerConfig(track_orientation=False, max_speed=0.1, max_angular_speed=0.5, max_lead=0.05),
], ids=["default", "scaled_unfiltered_tight_leash", "position_only_slow"])
def test_planner_frame_equals_its_numpy_reference_to_the_bit(config):
    # Through the system (its update's reads of the ports and the settings), against PlanReference
    # on a copy of the state.
    planner = MotionPlanner(config)
    context = planner.CreateDefaultContext()
    rng = np.random.default_rng(11)
    latched = leashed = waited = 0
    for _ in range(12):
        context.SetDiscreteState(np.r_[np.zeros(30), [0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0], np.zeros(11)])
        reference = context.get_discrete_state_vector().CopyToVector()
        for phase, poses, ee, base in _frames(rng, 150):
            was_latched = reference[_LATCHED] > 0.5
            PlanReference(reference, phase, poses, ee, lambda base=base: base, config, planner._alpha)
            for port, value in (("segment_poses", poses), ("phase", [phase]), ("ee_pose_measured", ee),
                                ("base_pose_measured", base)):
                planner.GetInputPort(port).FixValue(context, value)
            context.SetDiscreteState(planner.EvalUniquePeriodicDiscreteUpdate(context).value())
            _assert_same_bits(context.get_discrete_state_vector().CopyToVector(), reference)
            latched += reference[_LATCHED] > 0.5
            waited += phase == 1 and not was_latched and reference[_LATCHED] < 0.5 and np.isfinite(poses).all()
        leashed += reference[_LEASH]
    # The sequences reach what they are meant to test: latched Manipulation frames, the leash, and
    # a latch that waits (a NaN in the measured pose or the base's on the frame it would latch).
    assert latched > 200 and leashed > 0 and waited > 0


def _tele_impedance_reference(system, config, state, poses, emg):
    """TeleImpedance's frame as the numpy path computes it (ArmStateFromPoses, endpoint_stiffness,
    _to_robot; the EMG filters' blocks with numpy's clip), on a copy of its state."""
    s = state.copy()
    sl = system._slices
    processor = system._emg
    if emg.size:
        n = processor._bp_size * processor.num_channels
        zf_bp = s[sl["filters"]][:n].reshape(-1, 2, 2).copy()
        zf_lp = s[sl["filters"]][n:].reshape(-1, 2, 2).copy()
        y = _sosfilt_block(processor._bp, np.ascontiguousarray(emg), zf_bp, False)
        activations = np.clip(_sosfilt_block(processor._lp, y, zf_lp, True) / processor._mvc, 0.0, 1.0)
        s[sl["filters"]] = np.concatenate([zf_bp.ravel(), zf_lp.ravel()])
        s[sl["a_cc"]] = float(np.min(activations[-1]))
    unpacked = unpack_poses(poses)
    if unpacked is None:
        s[sl["fault"]] = 1.0
        return s
    p, R = unpacked
    q, R_T8, p_sh = ArmStateFromPoses(p, R)
    K_W = system.arm.endpoint_stiffness(q, float(s[sl["a_cc"]][0]), R_T8, p_sh)
    if not _to_robot(K_W, R[INDEX["Pelvis"]], config.min_stiffness, config.scale, config.max_stiffness,
                     config.rotational_stiffness, s[sl["K_h"]], s[sl["K"]]):
        s[sl["K"]] = system._K_floor
        s[sl["fault"]] = 1.0
        return s
    s[sl["fault"]] = 0.0
    return s


def test_tele_impedance_frame_equals_the_numpy_path_to_the_bit():
    config = TeleImpedanceConfig()
    system = TeleImpedance(BODY, config)
    context = system.CreateDefaultContext()
    rng = np.random.default_rng(5)
    computed = 0
    for phase, poses, _, _ in _frames(rng, 600):
        emg = rng.normal(0.0, 0.3 * (1 + phase), (int(rng.integers(0, 15)), 2))
        system.get_segment_poses_input_port().FixValue(context, poses)
        system.get_emg_input_port().FixValue(context, emg)
        before = context.get_discrete_state_vector().CopyToVector()
        expected = _tele_impedance_reference(system, config, before, poses, emg)
        context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context).value())
        _assert_same_bits(context.get_discrete_state_vector().CopyToVector(), expected)
        computed += expected[system._slices["fault"]][0] == 0.0
    assert computed > 500  # most frames reach the stiffness (a few carry a NaN)


def _body_reference(operator, st_lean, lean_target, q_right, q_target, left, left_target, a_cc, a_cc_target, hand,
                    noise):
    """The synthetic operator's body step as numpy computes it (its _pose and the arm's IK between
    numpy operations, as its update did): what operator_pose._body_step computes in one call."""
    c, h = operator._config, operator._h
    a_lean = 1.0 - math.exp(-h / c.lean_time_constant)
    a_arm = 1.0 - math.exp(-h / c.arm_time_constant)
    lean = st_lean + a_lean * (lean_target - st_lean)
    branches = set()
    if hand is not None:
        p, R = operator._pose(lean, q_right, left)
        wrist = p[INDEX["RightHand"]] - p[INDEX["RightUpperArm"]]
        goal = hand[0]
        reach = operator._arm.geometry.upper_arm + operator._arm.geometry.forearm
        n_goal = float(np.linalg.norm(goal))
        if n_goal > reach:
            goal = goal * (reach / n_goal)
            branches.add("beyond reach")
        step = goal - wrist
        n = np.linalg.norm(step)
        branches.add("step limited" if n > c.hand_speed * h else "step whole")
        wrist_goal = wrist + (step * min(1.0, c.hand_speed * h / n) if n > 0 else step) * 1.0
        oriented = hand[1] is not None
        q_right = _arm_ik(np.array(q_right, float), np.ascontiguousarray(R[INDEX["T8"]]), np.asarray(wrist_goal, float),
                          np.ascontiguousarray(hand[1] if oriented else np.eye(3)), oriented, 3, IK_DAMPING,
                          IK_MAX_JOINT_STEP, *Q_LIMITS, np.array([operator._arm.geometry.upper_arm,
                                                                  operator._arm.geometry.forearm]), _ARM_AXES)
    else:
        q_right = q_right + a_arm * (q_target - q_right)
    left += a_arm * (left_target - left)
    a_cc += a_arm * (a_cc_target - a_cc)
    p, R = operator._pose(lean + noise[:2], np.clip(q_right + noise[2:], *Q_LIMITS), left)
    return (lean, q_right, left, a_cc, pack_poses(p, rotations_to_quaternions(R))), branches


def test_operator_body_step_equals_the_numpy_path_to_the_bit():
    operator = SyntheticOperator([Wait(duration=1.0)])
    c, h, g, body = operator._config, operator._h, operator._arm.geometry, operator.body
    rng = np.random.default_rng(9)
    lean, q, left, a_cc = np.zeros(2), Q_ARM_DOWN.copy(), 0.0, 0.0
    taken = collections.Counter()
    for k in range(800):
        lean_target = rng.normal(0.0, 0.1, 2)
        q_target = np.clip(q + rng.normal(0.0, 0.3, 7), *Q_LIMITS)
        hand = None
        if k % 3:  # reaching: a wrist goal near the arm's reach or beyond it, or a step away; oriented or not
            goal = rng.normal(0.0, 0.4, 3)
            if k % 5 == 0:
                p, _ = operator._pose(lean, q, left)
                goal = p[INDEX["RightHand"]] - p[INDEX["RightUpperArm"]] + rng.normal(0.0, 0.001, 3)
            R_goal = Rotation.from_rotvec(rng.normal(0.0, 1.0, 3)).as_matrix() if k % 2 else None
            hand = (goal, R_goal)
        noise = rng.normal(0.0, c.motor_noise, 9)
        left_target, a_cc_target = float(rng.uniform(0.0, 1.5)), float(rng.uniform(0.0, 1.0))
        expected, branches = _body_reference(operator, lean, lean_target, q, q_target, left, left_target, a_cc,
                                             a_cc_target, hand, noise)
        poses = np.empty(expected[4].size)
        got = _body_step(lean, lean_target, 1.0 - math.exp(-h / c.lean_time_constant), q, q_target,
                         1.0 - math.exp(-h / c.arm_time_constant), left, left_target, a_cc, a_cc_target,
                         hand is not None, np.array(hand[0] if hand else np.zeros(3)),
                         np.ascontiguousarray(hand[1] if hand and hand[1] is not None else np.eye(3)),
                         bool(hand and hand[1] is not None), g.upper_arm + g.forearm, c.hand_speed * h, IK_DAMPING,
                         IK_MAX_JOINT_STEP,
                         Q_LIMITS[0], Q_LIMITS[1], np.array([g.upper_arm, g.forearm]), _ARM_AXES, noise,
                         _POSE_SEGMENTS, PARENT_INDEX, np.ascontiguousarray(body.offsets, dtype=float),
                         np.asarray(body.heel, float), np.asarray(body.toe_tip, float), _FOOT_SEGMENTS, poses)
        for a, b in zip(got[:4] + (poses,), expected):
            _assert_same_bits(a, b)
        taken.update(branches)
        lean, q, left, a_cc = expected[:4]
    # The reaching frames took each way: a goal beyond the arm's reach brought onto it, the wrist's
    # step cut to the hand's speed and a step short enough to take whole.
    assert taken["beyond reach"] > 0 and taken["step limited"] > 0 and taken["step whole"] > 0, taken

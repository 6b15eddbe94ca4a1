"""The gesture mode switch (Section IV) and the motion planner (Section IV-B)."""

import numpy as np
from pydrake.systems.analysis import Simulator
from scipy.spatial.transform import Rotation

from moca_drake.human.arm_model import ArmSegmentRotations
from moca_drake.human.body_model import INDEX, NUM_SEGMENTS, ForwardKinematics, MakeBodyModel
from moca_drake.human.human_signal import pack_poses
from moca_drake.human.mode_switch import ModeSwitch, ModeSwitchConfig, Phase
from moca_drake.human.motion_planner import MotionPlanner, MotionPlannerConfig
from moca_drake.human.postures import StandingPose

BODY = MakeBodyModel()
FRAME = 1.0 / 80.0


def pose(right=0.0, left=0.0, yaw=0.0, right_q=None, xy=(0.0, 0.0)):
    """Standing; each arm raised forward by the given shoulder flexion (rad)."""
    rel = np.tile(np.eye(3), (NUM_SEGMENTS, 1, 1))
    for side, flexion in (("Right", right), ("Left", left)):
        q = np.array([flexion, 0, 0, 0.2, 0, 0, 0]) if (side == "Left" or right_q is None) else right_q
        R_UA, R_FA, R_H = ArmSegmentRotations(q)
        rel[INDEX[f"{side}UpperArm"]] = R_UA
        rel[INDEX[f"{side}ForeArm"]] = R_UA.T @ R_FA
        rel[INDEX[f"{side}Hand"]] = R_FA.T @ R_H
    p0, R = StandingPose(BODY, rel, yaw=yaw, xy=xy)
    p = ForwardKinematics(BODY, p0, R)
    return pack_poses(p, Rotation.from_matrix(R).as_quat(scalar_first=True))


class Switch:
    def __init__(self, config=None):
        self.system = ModeSwitch(config)
        self.sim = Simulator(self.system)
        self.ctx = self.sim.get_mutable_context()

    def hold(self, x, seconds):
        self.system.get_segment_poses_input_port().FixValue(self.ctx, x)
        phases = []
        for _ in range(int(round(seconds / FRAME))):
            self.sim.AdvanceTo(self.ctx.get_time() + FRAME)
            phases.append(int(self.system.GetOutputPort("phase").Eval(self.ctx)[0]))
        return phases


def test_every_transition():
    s = Switch()
    assert set(s.hold(pose(), 1.0)) == {Phase.kLocomotion}
    phases = s.hold(pose(right=1.5), 1.0)
    first = phases.index(Phase.kManipulation)
    hold = ModeSwitchConfig().hold_frames * FRAME
    assert hold - FRAME <= first * FRAME <= hold + FRAME  # the raised arm held for 0.5 s
    assert phases[-1] == Phase.kManipulation
    # Lowering the right arm alone does not leave Manipulation.
    assert set(s.hold(pose(), 1.0)) == {Phase.kManipulation}
    # Raise the left too: switching back; then both down: Locomotion.
    assert s.hold(pose(right=1.5, left=1.5), 0.6)[-1] == Phase.kSwitchingBack
    assert s.hold(pose(), 0.6)[-1] == Phase.kLocomotion
    # From switching back, lowering only the left resumes Manipulation.
    s.hold(pose(right=1.5), 0.6)
    s.hold(pose(right=1.5, left=1.5), 0.6)
    assert s.hold(pose(right=1.5), 0.5)[-1] == Phase.kSwitchingBack  # not yet: resuming takes 0.75 s
    assert s.hold(pose(right=1.5), 0.5)[-1] == Phase.kManipulation
    assert s.system.GetOutputPort("mode").Eval(s.ctx)[0] == 1.0


def test_both_arms_raised_do_not_enter_manipulation():
    """Sec. IV: the right arm raised with the left at the side enters Manipulation; both hands
    outside the cylinder (a T-pose, both arms raised forward) is not that gesture, however long
    it is held. Lowering the left then leaves the paper's gesture: it enters after the hold."""
    s = Switch()
    assert set(s.hold(pose(right=1.5, left=1.5), 1.0)) == {Phase.kLocomotion}
    phases = s.hold(pose(right=1.5), 1.0)
    first = phases.index(Phase.kManipulation)
    hold = ModeSwitchConfig().hold_frames * FRAME
    assert hold - FRAME <= first * FRAME <= hold + FRAME


def test_a_brief_gesture_is_ignored():
    s = Switch()
    s.hold(pose(right=1.5), 0.15)  # shorter than the debounce
    assert s.hold(pose(), 0.5)[-1] == Phase.kLocomotion


def test_a_swinging_arm_does_not_switch_but_a_held_one_does():
    """A walker's arm swing: the right hand swings forward out of the cylinder and back, at a
    walking cadence (period 1.1 s), out for about 0.35 s of each swing; 10 s of it never
    switches (the hand never stays within hold_radius for hold_frames). Then the arm raised and
    held: Manipulation after the hold."""
    s = Switch()
    config = ModeSwitchConfig()
    phases, outside = [], []
    for k in range(int(10.0 / FRAME)):
        flexion = 0.75 + 0.75 * np.sin(2 * np.pi * k * FRAME / 1.1)
        phases += s.hold(pose(right=flexion), FRAME)
        outside.append(s.system.GetOutputPort("hands_outside").Eval(s.ctx)[0])
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, outside, 0])))[::2]
    assert runs.max() * FRAME >= 0.3  # the debounce alone (0.25 s) would have switched
    assert set(phases) == {Phase.kLocomotion}
    phases = s.hold(pose(right=1.5), 1.0)
    assert phases.index(Phase.kManipulation) * FRAME <= config.hold_frames * FRAME + 0.4


def test_no_chatter_near_the_cylinder():
    """The right hand dithering ±2 cm (noise) around the cylinder's radius: the hysteresis (±3 cm)
    keeps the flag, hence the phase, from toggling."""
    config = ModeSwitchConfig()
    s = Switch(config)
    # Find the flexion that puts the right hand at the radius.
    from moca_drake.human.body_model import NUM_SEGMENTS as N

    def distance(flexion):
        a = pose(right=flexion).reshape(N, 7)
        return np.hypot(*(a[INDEX["RightHand"], :2] - a[INDEX["T8"], :2]))

    lo, hi = 0.0, 1.6
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if distance(mid) < config.radius else (lo, mid)
    rng = np.random.default_rng(3)
    flags = []
    for _ in range(200):
        f = mid + rng.uniform(-1, 1) * 0.02 / 0.6  # about ±2 cm at the hand
        s.hold(pose(right=f), FRAME)
        flags.append(s.system.GetOutputPort("hands_outside").Eval(s.ctx)[0])
    assert len(set(flags)) == 1
    assert s.system.GetOutputPort("phase").Eval(s.ctx)[0] == Phase.kLocomotion


def test_motion_planner_replays_the_hand_in_the_robot_base_frame():
    # The mapping itself: unfiltered, its speed limits out of the way.
    planner = MotionPlanner(MotionPlannerConfig(filter_cutoff_hz=0.0, max_speed=10.0, max_angular_speed=10.0))
    sim = Simulator(planner)
    ctx = sim.get_mutable_context()
    X_WE0 = np.array([1.0, 2.0, 0.9, 1.0, 0.0, 0.0, 0.0])
    psi0 = 0.5
    planner.get_ee_pose_measured_input_port().FixValue(ctx, X_WE0)
    planner.get_base_pose_measured_input_port().FixValue(ctx, [0.3, 1.5, psi0])
    q_arm = np.array([1.2, 0.0, 0.0, 0.6, 0.0, 0.0, 0.0])
    yaw_operator = -0.8  # the operator's own heading in the capture room does not matter
    planner.get_segment_poses_input_port().FixValue(ctx, pose(right_q=q_arm, yaw=yaw_operator))
    planner.get_phase_input_port().FixValue(ctx, [float(Phase.kLocomotion)])
    sim.AdvanceTo(0.1)
    planner.get_phase_input_port().FixValue(ctx, [float(Phase.kManipulation)])
    sim.AdvanceTo(0.2)
    np.testing.assert_allclose(planner.GetOutputPort("ee_pose_desired").Eval(ctx), X_WE0, atol=1e-9)
    # Move the hand by flexing the shoulder: the displacement in the operator frame...
    p_before = planner.GetOutputPort("hand_position_in_shoulder").Eval(ctx).copy()
    q2 = q_arm + [0.2, 0, 0, -0.1, 0, 0, 0]
    planner.get_segment_poses_input_port().FixValue(ctx, pose(right_q=q2, yaw=yaw_operator))
    sim.AdvanceTo(0.3)
    dp = planner.GetOutputPort("hand_position_in_shoulder").Eval(ctx) - p_before
    target = planner.GetOutputPort("ee_pose_desired").Eval(ctx)
    Rz = Rotation.from_euler("z", psi0).as_matrix()
    np.testing.assert_allclose(target[:3], X_WE0[:3] + Rz @ dp, atol=1e-9)
    # ...and the hand's rotation about its shoulder's lateral axis, replayed on the robot.
    R_rel = Rotation.from_quat(target[3:], scalar_first=True).as_matrix()
    expected = Rz @ Rotation.from_rotvec([0, -0.1, 0]).as_matrix() @ Rz.T  # flexion 0.2 - elbow 0.1
    np.testing.assert_allclose(R_rel, expected, atol=1e-9)
    # While switching back the target holds.
    planner.get_phase_input_port().FixValue(ctx, [float(Phase.kSwitchingBack)])
    planner.get_segment_poses_input_port().FixValue(ctx, pose(right_q=q_arm, yaw=yaw_operator))
    sim.AdvanceTo(0.5)
    np.testing.assert_allclose(planner.GetOutputPort("ee_pose_desired").Eval(ctx), target, atol=1e-12)
    np.testing.assert_array_equal(planner.GetOutputPort("ee_twist_desired").Eval(ctx), 0.0)


def test_motion_planner_low_pass_settles_on_the_hand_and_smooths_a_step():
    """A 5 cm hand step: the target reaches it with the filter's time constant, without a twist spike."""
    config = MotionPlannerConfig(filter_cutoff_hz=2.0)
    planner = MotionPlanner(config)
    sim = Simulator(planner)
    ctx = sim.get_mutable_context()
    planner.get_ee_pose_measured_input_port().FixValue(ctx, [0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    planner.get_base_pose_measured_input_port().FixValue(ctx, [0.0, 0.0, 0.0])
    q = np.array([1.2, 0.0, 0.0, 0.6, 0.0, 0.0, 0.0])
    planner.get_segment_poses_input_port().FixValue(ctx, pose(right_q=q))
    planner.get_phase_input_port().FixValue(ctx, [0.0])
    sim.AdvanceTo(0.1)
    planner.get_phase_input_port().FixValue(ctx, [1.0])
    sim.AdvanceTo(0.2)
    p0 = planner.GetOutputPort("hand_position_in_shoulder").Eval(ctx).copy()
    planner.get_segment_poses_input_port().FixValue(ctx, pose(right_q=q + [0.1, 0, 0, 0, 0, 0, 0]))
    sim.AdvanceTo(0.2 + 1.0 / (2 * np.pi * 2.0))  # one time constant
    dp = planner.GetOutputPort("hand_position_in_shoulder").Eval(ctx) - p0
    x = planner.GetOutputPort("ee_pose_desired").Eval(ctx)[:3] - [0.5, 0.0, 1.0]
    ratio = (x @ dp) / (dp @ dp)
    assert 0.55 < ratio < 0.72  # 1 - e^-1 = 0.63, within a frame of discretisation
    sim.AdvanceTo(2.0)
    np.testing.assert_allclose(planner.GetOutputPort("ee_pose_desired").Eval(ctx)[:3], [0.5, 0.0, 1.0] + dp, atol=1e-6)


def test_stiffness_is_rotated_by_the_entry_yaw_not_the_current_one():
    """The operator-frame stiffness maps onto the world with the yaw at Manipulation entry (as the
    hand does), so it does not change while the base turns."""
    from moca_drake.robot.impedance import stiffness_matrix
    from moca_drake.robot.robot_side import BaseToWorld

    system = BaseToWorld()
    ctx = system.CreateDefaultContext()
    K = stiffness_matrix([2000.0, 300.0, 300.0], 30.0)
    system.GetInputPort("stiffness_in_base").FixValue(ctx, K.ravel())
    system.GetInputPort("planar_in_base").FixValue(ctx, [10.0, 0.0, 0.0])
    system.GetInputPort("stiffness_frame_yaw").FixValue(ctx, [np.pi / 2])
    for yaw in (0.0, 1.0):
        system.GetInputPort("base_state").FixValue(ctx, [0, 0, yaw, 0, 0, 0])
        K_W = system.GetOutputPort("stiffness_in_world").Eval(ctx).reshape(6, 6)
        np.testing.assert_allclose(np.diag(K_W)[:3], [300.0, 2000.0, 300.0], atol=1e-9)  # x_O became world y
        np.testing.assert_allclose(system.GetOutputPort("planar_in_world").Eval(ctx)[:2],
                                   [10 * np.cos(yaw), 10 * np.sin(yaw)], atol=1e-9)  # the current yaw

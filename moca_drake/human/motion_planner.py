"""The motion planner of the Manipulation mode (Section IV-B)."""

from dataclasses import dataclass
import math

from numba import njit
import numpy as np
from pydrake.systems.framework import LeafSystem

from moca_drake.human.body_model import INDEX, NUM_SEGMENTS
from moca_drake.human.human_signal import POSE_SIZE, _unpack, unpack_poses
from moca_drake.human.mode_switch import Phase
from moca_drake.human.tele_impedance import operator_heading
from moca_drake.rotations import (_quaternion_rotation, _rotation_exp, _rotation_log, quaternion_into,
                                  quaternion_to_rotation, rotation_exp, rotation_log, rotation_to_quaternion)


# State entries beyond the poses (see MotionPlanner.__init__).
_LATCHED, _LEASH = 46, 47
_LOCOMOTION, _MANIPULATION = int(Phase.kLocomotion), int(Phase.kManipulation)
_PELVIS, _RIGHT_HAND, _RIGHT_UPPER_ARM = INDEX["Pelvis"], INDEX["RightHand"], INDEX["RightUpperArm"]


@njit(cache=True)
def _heading(R_pelvis):
    """operator_heading compiled (the same arithmetic)."""
    x = R_pelvis[:, 0].copy()
    x[2] = 0.0
    n = math.sqrt(np.dot(x, x))
    if n > 1e-6:
        x = x / n
    else:
        x[0], x[1], x[2] = 1.0, 0.0, 0.0
    R = np.zeros((3, 3))
    R[0, 0], R[1, 0], R[0, 1], R[1, 1], R[2, 2] = x[0], x[1], -x[1], x[0], 1.0
    return R


@njit(cache=True)
def _plan(s, phase, poses, ee, base, h, scale, track_orientation, alpha, max_speed, max_angular_speed, max_lead,
          max_lead_angle):
    """One frame of MotionPlanner on its state s (48, in place): PlanReference compiled, the same
    operations in the same order (numpy's products are BLAS calls, and so are these)."""
    R = np.empty((NUM_SEGMENTS, 3, 3))
    a = poses.reshape(NUM_SEGMENTS, 7)
    valid = _unpack(a, R)
    s[37:43] = 0.0
    s[0] = phase
    ee_valid = math.isfinite(ee.sum()) and np.dot(ee[3:], ee[3:]) > 0.25
    if phase == _LOCOMOTION:
        s[_LATCHED] = 0.0
    if phase == _LOCOMOTION or (phase == _MANIPULATION and s[_LATCHED] < 0.5):
        if ee_valid:
            s[30:37] = ee
    if not valid:
        return
    R_WO = _heading(R[_PELVIS])
    p_SH = a[_RIGHT_HAND, :3] - a[_RIGHT_UPPER_ARM, :3]
    s[43:46] = R_WO.T @ p_SH
    R_WH = R[_RIGHT_HAND].copy()
    if phase == _MANIPULATION and s[_LATCHED] < 0.5:
        if ee_valid and math.isfinite(base.sum()):
            s[1:8] = ee
            s[8] = base[2]
            s[9:18] = R_WO.ravel()
            s[18:21] = p_SH
            s[21:30] = R_WH.ravel()
            s[30:37] = ee
            s[_LATCHED] = 1.0
    if phase != _MANIPULATION or s[_LATCHED] < 0.5:
        return
    R_WO0 = s[9:18].copy().reshape(3, 3)
    psi0 = s[8]
    c, sn = math.cos(psi0), math.sin(psi0)
    Rz = np.zeros((3, 3))
    Rz[0, 0], Rz[0, 1], Rz[1, 0], Rz[1, 1], Rz[2, 2] = c, -sn, sn, c, 1.0
    dp = R_WO0.T @ (p_SH - s[18:21])
    target = np.empty(7)
    target[:3] = s[1:4] + scale * (Rz @ dp)
    R_WE0 = _quaternion_rotation(s[4:8])
    if track_orientation:
        dR = R_WO0.T @ R_WH @ s[21:30].copy().reshape(3, 3).T @ R_WO0
        R_WD = Rz @ dR @ Rz.T @ R_WE0
    else:
        R_WD = R_WE0
    previous = s[30:37].copy()
    R_prev = _quaternion_rotation(previous[3:])
    step = alpha * (target[:3] - previous[:3])
    n = math.sqrt(np.dot(step, step))
    if n > max_speed * h:
        step *= max_speed * h / n
    target[:3] = previous[:3] + step
    w = alpha * _rotation_log(R_WD @ R_prev.T)
    n = math.sqrt(np.dot(w, w))
    if n > max_angular_speed * h:
        w *= max_angular_speed * h / n
    R_f = _rotation_exp(w) @ R_prev
    leashed = False
    if ee_valid:
        lead = target[:3] - ee[:3]
        n = math.sqrt(np.dot(lead, lead))
        if n > max_lead:
            target[:3] = ee[:3] + lead * (max_lead / n)
            leashed = True
        R_E = _quaternion_rotation(ee[3:])
        e = _rotation_log(R_f @ R_E.T)
        n = math.sqrt(np.dot(e, e))
        if n > max_lead_angle:
            R_f = _rotation_exp(e * (max_lead_angle / n)) @ R_E
            leashed = True
    q = np.empty(4)
    quaternion_into(R_f, q)
    target[3:] = q
    if leashed:
        s[_LEASH] += 1.0
        step = target[:3] - previous[:3]
        w = _rotation_log(R_f @ R_prev.T)
    s[37:40] = step / h
    s[40:43] = w / h
    s[30:37] = target


@dataclass
class MotionPlannerConfig:
    period: float = 1.0 / 80.0
    # Robot displacement per unit of hand displacement.
    scale: float = 1.0
    # Track the hand's rotation as well as its position.
    track_orientation: bool = True
    # Cut-off (Hz) of the first-order low-pass on the target, against tremor and motion-capture
    # noise (which the frame-to-frame twist would otherwise amplify); 0 disables it.
    filter_cutoff_hz: float = 2.0
    # Speed limits of the target (m/s, rad/s), after the filter: a safety limit against jumps in
    # the operator's data (a capture glitch, an arm flung out); a hand moving the target at up to
    # 0.5 m/s (at scale 2) is not affected. 0.8 m/s is where the controllers' TCP speed limit
    # starts to act (ImpedanceLimits.tcp_speed_soft_fraction of tcp_speed_limit); 2 rad/s keeps the
    # wrist's joints (Franka's 2.61 rad/s) within their soft limit when the hand's turn is
    # replayed on them.
    max_speed: float = 0.8
    max_angular_speed: float = 2.0
    # The leash: the target stays within this distance (m) and angle (rad) of the measured TCP, so
    # that a jump or swing of the operator's hand cannot stretch the arm towards a far target (the
    # hand's mapping resumes as soon as the hand comes back within reach). Twice the controllers'
    # error saturation (ImpedanceLimits.max_position_error, max_orientation_error): the leash does
    # not act while the arm follows the hand or presses a surface.
    max_lead: float = 0.2
    max_lead_angle: float = 1.0


class MotionPlanner(LeafSystem):
    """The end-effector target: the robot's pose at mode entry plus the hand's displacement since.

    On entering Manipulation (phase 0 → 1) the planner records the robot's TCP pose X_WE0, the base
    yaw ψ0, the operator frame Σ_O0 (the operator's heading, z up) and the hand's pose relative to
    the right shoulder. Then, every frame,

        p_WD = p_WE0 + scale R_z(ψ0) Δp,   Δp = R_WO0ᵀ [(p_H - p_S)(t) - (p_H - p_S)(t0)],
        R_WD = R_z(ψ0) ΔR R_z(ψ0)ᵀ R_WE0,   ΔR = R_WO0ᵀ R_WH(t) R_WH(t0)ᵀ R_WO0,

    i.e. the hand's motion relative to the shoulder, in the operator's frame, replayed in the robot's
    base frame at entry (the operator faces the robot's camera view). The desired twist is the
    frame-to-frame difference over the period. The target is low-passed (first order,
    ``filter_cutoff_hz``) against tremor and capture noise, then its speed is limited
    (``max_speed``, ``max_angular_speed``) and the target is kept within ``max_lead`` and
    ``max_lead_angle`` of the measured TCP (the leash) before it is output. While the operator
    switches back (phase 2) the target holds and the twist is zero; in Locomotion the target follows
    the measured end-effector pose (so that the Manipulation controller never starts on a stale
    target). A bad frame holds the target; the entry is latched on the first valid frame in
    Manipulation with a valid measured pose (until then the target follows the robot, as in
    Locomotion), so an invalid frame at the switch only delays the latch.

    .. pydrake_system::

        name: MotionPlanner
        input_ports:
        - segment_poses
        - phase
        - ee_pose_measured
        - base_pose_measured
        output_ports:
        - ee_pose_desired
        - ee_twist_desired
        - hand_position_in_shoulder
        - base_yaw_at_entry
        - leash_ticks

    Poses are (x, y, z, qw, qx, qy, qz) in the world; ``base_pose_measured`` is (x, y, ψ);
    ``hand_position_in_shoulder`` is p_SH in Σ_O (Fig. 5's x_H^S); ``base_yaw_at_entry`` is ψ0, the
    rotation with which the operator's frame maps onto the world (for the stiffness too);
    ``leash_ticks`` counts the frames on which the leash held the target back.
    """

    def __init__(self, config: MotionPlannerConfig | None = None, offset: float = 0.0):
        super().__init__()
        self._config = config or MotionPlannerConfig()
        self._h = float(self._config.period)
        fc = float(self._config.filter_cutoff_hz)
        self._alpha = 1.0 if fc <= 0 else 1.0 - math.exp(-2.0 * math.pi * fc * self._h)
        self._no_base = np.full(3, math.nan)  # the base pose where it is not read
        self._poses = self.DeclareVectorInputPort("segment_poses", POSE_SIZE)
        self._phase = self.DeclareVectorInputPort("phase", 1)
        self._ee = self.DeclareVectorInputPort("ee_pose_measured", 7)
        self._base = self.DeclareVectorInputPort("base_pose_measured", 3)
        # State: phase (1), entry: X_WE0 (7), ψ0 (1), R_WO0 (9), p_SH0 (3), R_WH0 (9);
        # target (7), twist (6), p_SH in Σ_O (3), entry latched (1), leash engaged: ticks (1).
        self._state = self.DeclareDiscreteState(48)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, float(offset), self._update)
        t = {self.discrete_state_ticket(self._state)}
        v = lambda c: c.get_discrete_state(self._state).value()  # noqa: E731
        self.DeclareVectorOutputPort("ee_pose_desired", 7, lambda c, o: o.SetFromVector(v(c)[30:37]), t)
        self.DeclareVectorOutputPort("ee_twist_desired", 6, lambda c, o: o.SetFromVector(v(c)[37:43]), t)
        self.DeclareVectorOutputPort("hand_position_in_shoulder", 3, lambda c, o: o.SetFromVector(v(c)[43:46]), t)
        self.DeclareVectorOutputPort("base_yaw_at_entry", 1, lambda c, o: o.SetAtIndex(0, v(c)[8]), t)
        self.DeclareVectorOutputPort("leash_ticks", 1, lambda c, o: o.SetAtIndex(0, v(c)[_LEASH]), t)

    def get_segment_poses_input_port(self):
        return self._poses

    def get_phase_input_port(self):
        return self._phase

    def get_ee_pose_measured_input_port(self):
        return self._ee

    def get_base_pose_measured_input_port(self):
        return self._base

    def _initialize(self, context, discrete_state):
        s = discrete_state.get_mutable_value(self._state)
        ee = self._ee.Eval(context)
        s[30:37] = ee if math.isfinite(ee.sum()) else [0, 0, 0, 1, 0, 0, 0]

    def _update(self, context, discrete_state):
        s = discrete_state.get_mutable_value(self._state)
        phase = int(self._phase.Eval(context)[0])
        # The base pose is read on the frames where the entry may latch (PlanReference reads it
        # there once the frame's poses are valid). The settings as floats: an int from a YAML file
        # would compile another specialization of the kernel at the first frame.
        latching = phase == Phase.kManipulation and s[_LATCHED] < 0.5
        c = self._config
        _plan(s, phase, self._poses.Eval(context), self._ee.Eval(context),
              self._base.Eval(context) if latching else self._no_base, self._h, float(c.scale),
              bool(c.track_orientation), self._alpha, float(c.max_speed), float(c.max_angular_speed),
              float(c.max_lead), float(c.max_lead_angle))


def PlanReference(s: np.ndarray, phase: int, poses: np.ndarray, ee: np.ndarray, base, config: MotionPlannerConfig,
                  alpha: float) -> None:
    """One frame of the planner on its state ``s`` (48) in numpy: what the compiled ``_plan`` computes,
    operation for operation (tests/test_human_frame_kernels.py holds the two equal to the bit).
    ``base`` is called for the base pose (x, y, ψ) where the entry latches."""
    h = float(config.period)
    unpacked = unpack_poses(poses)
    s[37:43] = 0.0
    s[0] = phase
    ee_valid = math.isfinite(ee.sum()) and ee[3:].dot(ee[3:]) > 0.25
    if phase == Phase.kLocomotion:
        s[_LATCHED] = 0.0
    if phase == Phase.kLocomotion or (phase == Phase.kManipulation and s[_LATCHED] < 0.5):
        # The target follows the robot, so that the Manipulation controller, enabled at the
        # mode switch's tick (the planner latches the entry pose then, or on the first valid
        # frame after it), starts on a target within one tick's motion of the end-effector.
        if ee_valid:
            s[30:37] = ee
    if unpacked is None:
        return
    p, R = unpacked
    R_WO = operator_heading(R[INDEX["Pelvis"]])
    p_SH = p[INDEX["RightHand"]] - p[INDEX["RightUpperArm"]]
    s[43:46] = R_WO.T @ p_SH
    R_WH = R[INDEX["RightHand"]]
    if phase == Phase.kManipulation and s[_LATCHED] < 0.5:
        base = base()
        if ee_valid and math.isfinite(base.sum()):
            s[1:8] = ee
            s[8] = base[2]
            s[9:18] = R_WO.ravel()
            s[18:21] = p_SH
            s[21:30] = R_WH.ravel()
            s[30:37] = ee  # the target starts where the robot is: no jump, no twist spike
            s[_LATCHED] = 1.0
    if phase != Phase.kManipulation or s[_LATCHED] < 0.5:
        return
    R_WO0 = s[9:18].reshape(3, 3)
    psi0 = s[8]
    c, sn = math.cos(psi0), math.sin(psi0)
    Rz = np.array([[c, -sn, 0.0], [sn, c, 0.0], [0.0, 0.0, 1.0]])
    dp = R_WO0.T @ (p_SH - s[18:21])
    target = np.empty(7)
    target[:3] = s[1:4] + config.scale * (Rz @ dp)
    R_WE0 = quaternion_to_rotation(s[4:8])
    if config.track_orientation:
        dR = R_WO0.T @ R_WH @ s[21:30].reshape(3, 3).T @ R_WO0
        R_WD = Rz @ dR @ Rz.T @ R_WE0
    else:
        R_WD = R_WE0
    previous = s[30:37].copy()
    R_prev = quaternion_to_rotation(previous[3:])
    a = alpha
    step = a * (target[:3] - previous[:3])
    n = float(np.linalg.norm(step))
    if n > config.max_speed * h:
        step *= config.max_speed * h / n
    target[:3] = previous[:3] + step
    w = a * rotation_log(R_WD @ R_prev.T)
    n = float(np.linalg.norm(w))
    if n > config.max_angular_speed * h:
        w *= config.max_angular_speed * h / n
    R_f = rotation_exp(w) @ R_prev
    leashed = False
    if ee_valid:
        # The leash: the target within max_lead and max_lead_angle of the measured TCP.
        lead = target[:3] - ee[:3]
        n = float(np.linalg.norm(lead))
        if n > config.max_lead:
            target[:3] = ee[:3] + lead * (config.max_lead / n)
            leashed = True
        R_E = quaternion_to_rotation(ee[3:])
        e = rotation_log(R_f @ R_E.T)
        n = float(np.linalg.norm(e))
        if n > config.max_lead_angle:
            R_f = rotation_exp(e * (config.max_lead_angle / n)) @ R_E
            leashed = True
    target[3:] = rotation_to_quaternion(R_f)
    if leashed:
        s[_LEASH] += 1.0
        # The twist of the target as it moved, not as the hand asked.
        step = target[:3] - previous[:3]
        w = rotation_log(R_f @ R_prev.T)
    s[37:40] = step / h
    s[40:43] = w / h
    s[30:37] = target

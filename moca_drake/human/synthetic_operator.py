"""A synthetic operator: a closed-loop model of a person teleoperating MOCA.

The person stands on the motion-capture floor facing the screen (heading +x of the capture room),
watches the robot through a delayed view (``reaction_delay``), and works through a list of tasks:

- DriveTo: Locomotion. From the (delayed) base pose the person picks a base velocity towards the
  goal, v_des = sat(k e), and the CoP offset that asks for it through Eq. (16) and the admittance,
  ΔCP = D_adm v_des / K_S (plus a correction for the velocity error they see); they lean about the
  ankles so that their centre of mass, hence CoP, sits that far beyond the dead-zone, and stand up
  straight when the base is there.
- EnterManipulation / ExitManipulation: the gestures of Section IV (raise the right arm; raise the
  left too, then lower both), waiting until the interface has switched (seen with the delay).
- ReachPose: Manipulation. The hand moves at a rate proportional to the error between the goal and
  the end-effector the person sees (mapped into their frame as the motion planner maps the hand
  onto the robot): an integral action closed through the screen. The arm's joint angles follow from
  a damped least-squares IK of the human arm (wrist position and hand orientation), then the body's
  forward kinematics.
- FollowPath: the person sweeps the target through world waypoints at a speed (an arc for the
  door), moving the hand by the path's increments.
- Push: the hand moves the target beyond its pose along a direction (to press the drill), then back.
- CloseHand / OpenHand: the SoftHand trigger. Wait: stand still.
Each task has a co-contraction level: the person stiffens the arm (biceps and triceps together)
when pulling or drilling; the raw EMG is white noise scaled by the activation (plus a small tonic
level), consistent with the MVC recording ``mvc_recording()`` gives for calibration.

Everything is repeatable: the memory (delay line, posture, task progress) lives in the Context and
the noise of frame k comes from a generator seeded with (seed, k). The body is an individual one
(IndividualBody of the subject's anthropometric model, seeded), so the interface's SESC must be
calibrated to it: ``calibration_data()`` gives static postures with force-plate CoP.
"""

from dataclasses import dataclass, field
import copy
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from moca_drake.human.arm_model import _AXES as _ARM_AXES, ArmModel, MakeArmGeometry
from moca_drake.human.body_model import (
    INDEX, NUM_SEGMENTS, PARENT_INDEX, CenterOfMass, FootPoints, ForwardKinematics, MakeBodyModel,
)
from moca_drake.human.human_signal import POSE_SIZE, pack_poses
from moca_drake.human.mode_switch import Phase
from moca_drake.human.postures import IndividualBody, RandomStaticPosture
from moca_drake.human.support_polygon import MakeDeadZone
from moca_drake.rotations import (
    quaternion_to_rotation,
    rotation_exp,
    rotation_log,
    rotations_to_quaternions,
)
from moca_drake.human.operator_pose import (_FOOT_SEGMENTS, _POSE_SEGMENTS, _body_step, _operator_pose,
                                            _slerp_matrix)
from moca_drake.human.operator_tasks import (Q_ARM_DOWN, TASKS, Aim, CloseHand, DriveTo, EnterManipulation,
                                           ExitManipulation, FollowPath, OpenHand, OperatorConfig, Push, ReachPose,
                                           Wait)


Q_ARM_READY = np.array([0.9, 0.05, 0.0, 1.5, 0.0, 0.0, 0.0])  # hand in front of the chest
Q_LIMITS = (np.array([-0.8, -0.5, -1.5, 0.0, -1.5, -1.0, -0.5]), np.array([3.0, 2.5, 1.5, 2.5, 1.5, 1.0, 0.5]))
LEFT_RAISED = 1.5
# The arm's damped least-squares IK (operator_pose._arm_ik, three iterations a frame): the damping,
# and the most a joint moves in one iteration (rad), about 10 rad/s at 80 Hz: near the stretched
# arm's singularity an unbounded step would flip the arm through a posture no person takes.
IK_DAMPING = 0.05
IK_MAX_JOINT_STEP = 0.05


@dataclass
class _State:
    k: int = 0  # frame index
    delay: list = field(default_factory=list)  # observations, oldest first
    task: int = 0
    task_start: float = 0.0
    log: list = field(default_factory=list)  # (task index, name, start, end, completed)
    lean: np.ndarray = field(default_factory=lambda: np.zeros(2))  # pitch, roll (rad)
    q_right: np.ndarray = field(default_factory=lambda: Q_ARM_DOWN.copy())
    left: float = 0.0
    closure: float = 0.0
    a_cc: float = 0.0
    # Manipulation entry (as seen): base yaw; and the hand command: wrist position relative to the
    # shoulder and hand orientation, in Σ_O (the capture room's axes: the person faces +x).
    entry: float | None = None
    hand_cmd: np.ndarray | None = None
    R_hand_cmd: np.ndarray | None = None
    goal_reached_since: float | None = None
    step: int = 0  # sub-step of multi-stage tasks
    path_s: float = 0.0  # arc length travelled along a FollowPath
    push_start: np.ndarray | None = None
    target_W: np.ndarray | None = None  # the swept target (paths, pushes), or the EE last seen
    R_path: np.ndarray | None = None  # the path's orientation at the last frame
    poses: np.ndarray = field(default_factory=lambda: np.zeros(POSE_SIZE))
    emg: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))

    def __deepcopy__(self, memo):
        """A copy that shares the arrays: the update replaces them and never writes into one, so
        only the lists it appends to are copied (Drake clones the state on every update)."""
        other = copy.copy(self)
        other.delay = list(self.delay)
        other.log = list(self.log)
        return other


class SyntheticOperator(LeafSystem):
    """A seeded, closed-loop synthetic operator producing the human-frame signal.

    .. pydrake_system::

        name: SyntheticOperator
        input_ports:
        - base_pose_observed
        - ee_pose_observed
        - phase_observed
        output_ports:
        - segment_poses
        - foot_contacts
        - emg
        - hand_closure_commanded
        - task_index

    ``base_pose_observed`` (x, y, ψ) and ``ee_pose_observed`` (x, y, z, qw, qx, qy, qz) are the
    robot as the camera shows it (world frame); ``phase_observed`` the interface's mode-switch phase
    (what the person sees on screen). ``task_index`` counts finished tasks (len(tasks) when done).
    """

    def __init__(self, tasks, config: OperatorConfig | None = None):
        super().__init__()
        self._config = c = config or OperatorConfig()
        for task in tasks:
            if not isinstance(task, TASKS):
                raise TypeError(f"SyntheticOperator: unknown task {task!r}; tasks are {', '.join(t.__name__ for t in TASKS)}.")
        self._tasks = list(tasks)
        self._steps = {DriveTo: self._step_drive, EnterManipulation: self._step_enter,
                       ExitManipulation: self._step_exit, ReachPose: self._step_manipulate,
                       FollowPath: self._step_manipulate, Push: self._step_manipulate, CloseHand: self._step_hand,
                       OpenHand: self._step_hand, Wait: self._step_wait}
        rng = np.random.default_rng([c.seed, 7])
        self.nominal_body = MakeBodyModel(c.subject)
        self.body = IndividualBody(self.nominal_body, rng, c.mass_spread, c.com_spread, c.length_spread)
        self._arm = ArmModel(MakeArmGeometry(self.body))
        # The constant arguments of the body's kernels (_operator_pose's after the joint values;
        # _body_step's of the arm and the IK).
        self._pose_args = (_POSE_SEGMENTS, PARENT_INDEX, np.ascontiguousarray(self.body.offsets, dtype=float),
                           np.asarray(self.body.heel, float), np.asarray(self.body.toe_tip, float), _FOOT_SEGMENTS)
        g = self._arm.geometry
        self._reach = float(g.upper_arm + g.forearm)
        self._arm_lengths = np.array([g.upper_arm, g.forearm])
        self._h = float(c.period)
        self._n_delay = max(1, int(round(c.reaction_delay / self._h)))
        # Stance geometry (feet fixed at the origin, heading +x): the dead-zone, the upright CoM and
        # the CoM height, the person's sense of their own balance.
        p, R = self._pose(np.zeros(2), Q_ARM_DOWN, 0.0)
        self._zone = MakeDeadZone(FootPoints(self.body, p, R), c.dead_zone_fraction)
        com = CenterOfMass(self.body, p, R)
        self._com_upright = com[:2] - self._zone.centroid
        # The lean pivots about the ankles: the CoM's lever is its height above them.
        self._com_height = float(com[2] - p[INDEX["RightFoot"], 2])
        half = np.abs(self._zone.zone - self._zone.centroid).max(axis=0)
        support = np.abs(self._zone.support - self._zone.centroid).max(axis=0)
        self._zone_half, self._support_half = half, support
        self._inputs = (self.DeclareVectorInputPort("base_pose_observed", 3),
                        self.DeclareVectorInputPort("ee_pose_observed", 7),
                        self.DeclareVectorInputPort("phase_observed", 1))
        initial = _State()
        initial.poses = pack_poses(p, rotations_to_quaternions(R))
        self._state = self.DeclareAbstractState(AbstractValue.Make(initial))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._h, 0.0, self._update)
        s = lambda ctx: ctx.get_abstract_state(self._state).get_value()  # noqa: E731
        self.DeclareVectorOutputPort("segment_poses", POSE_SIZE, lambda ctx, o: o.SetFromVector(s(ctx).poses),
                                     {self.all_state_ticket()})
        self.DeclareVectorOutputPort("foot_contacts", 4, lambda ctx, o: o.SetFromVector(np.ones(4)),
                                     {self.nothing_ticket()})
        self.DeclareAbstractOutputPort("emg", lambda: AbstractValue.Make(np.zeros((0, 2))),
                                       lambda ctx, v: v.set_value(s(ctx).emg), {self.all_state_ticket()})
        self.DeclareVectorOutputPort("hand_closure_commanded", 1, lambda ctx, o: o.SetAtIndex(0, s(ctx).closure),
                                     {self.all_state_ticket()})
        self.DeclareVectorOutputPort("task_index", 1, lambda ctx, o: o.SetAtIndex(0, float(s(ctx).task)),
                                     {self.all_state_ticket()})

    # --- public helpers -------------------------------------------------------------------------
    @property
    def tasks(self) -> list:
        return list(self._tasks)

    def task_log(self, context) -> list:
        """(index, task name, start s, end s, completed) of the finished tasks."""
        return list(context.get_abstract_state(self._state).get_value().log)

    def calibration_data(self, num_postures: int = 60, cop_noise: float = 0.002):
        """Static postures on a force plate for SESC identification: (orientations (K, 23, 3, 3),
        pelvis positions (K, 3), measured CoP (K, 2)) of this person's body."""
        rng = np.random.default_rng([self._config.seed, 11])
        R_all, r0_all, cop = [], [], []
        for _ in range(num_postures):
            p0, R = RandomStaticPosture(rng, self.body)
            p = ForwardKinematics(self.body, p0, R)
            R_all.append(R)
            r0_all.append(p0)
            cop.append(CenterOfMass(self.body, p, R)[:2] + rng.normal(0.0, cop_noise, 2))
        return np.array(R_all), np.array(r0_all), np.array(cop)

    def mvc_recording(self, seconds: float = 3.0) -> np.ndarray:
        """Raw EMG (n, 2) of maximal co-contraction, for MVC normalization."""
        rng = np.random.default_rng([self._config.seed, 13])
        n = int(seconds * self._config.emg_rate)
        return self._config.emg_amplitude * rng.normal(0.0, 1.0, (n, 2))

    # --- the body ---------------------------------------------------------------------------------
    def _pose(self, lean, q_right, left):
        """Segment positions (23, 3) and orientations (23, 3, 3), the feet's midpoint under the
        origin and the lowest foot point on the floor, in one compiled call (_operator_pose)."""
        p, R = np.empty((NUM_SEGMENTS, 3)), np.empty((NUM_SEGMENTS, 3, 3))
        _operator_pose(float(lean[0]), float(lean[1]), np.asarray(q_right, float), float(left), *self._pose_args, p, R)
        return p, R

    def _wrist_and_hand(self, p, R):
        """Wrist position relative to the right shoulder and the hand's orientation (world = Σ_O)."""
        return p[INDEX["RightHand"]] - p[INDEX["RightUpperArm"]], R[INDEX["RightHand"]]

    # --- the update -------------------------------------------------------------------------------
    def _update(self, context, state):
        c = self._config
        st = copy.deepcopy(context.get_abstract_state(self._state).get_value())
        t = context.get_time()
        obs = [np.array(port.Eval(context), float) for port in self._inputs]
        st.delay.append(obs)
        if len(st.delay) > self._n_delay + 1:
            st.delay.pop(0)
        seen = st.delay[0]
        seen_prev = st.delay[1] if len(st.delay) > 1 else seen
        rng = np.random.default_rng([c.seed, 1000 + st.k])

        aim = Aim()
        if st.task < len(self._tasks):
            task = self._tasks[st.task]
            elapsed = t - st.task_start
            phase = int(round(seen[2][0])) if math.isfinite(seen[2][0]) else -1
            self._steps[type(task)](task, st, aim, seen, seen_prev, phase, elapsed)
            if not aim.done and elapsed > getattr(task, "timeout", math.inf):
                st.log.append((st.task, type(task).__name__, st.task_start, t, False))
                self._next(st, t)
            elif aim.done:
                st.log.append((st.task, type(task).__name__, st.task_start, t, True))
                self._next(st, t)
            if aim.hand is None and st.entry is not None and not isinstance(task, ExitManipulation):
                aim.hand = self._hold_target(st)
        elif st.entry is not None:
            aim.hand = self._hold_target(st)  # all done, still in Manipulation: keep the hand still
        lean_target, q_target, hand_target, left_target, a_cc = aim.lean, aim.q, aim.hand, aim.left, aim.a_cc

        # First-order dynamics of the body towards the targets, plus postural noise, in one
        # compiled call (operator_pose._body_step). A person does not reach for a point beyond the
        # arm's length: the wrist goal is kept on the sphere the arm can reach (chasing one beyond
        # it drove the IK through postures no one takes, the hand flung over the head).
        a_lean = 1.0 - math.exp(-self._h / c.lean_time_constant)
        a_arm = 1.0 - math.exp(-self._h / c.arm_time_constant)
        noise = rng.normal(0.0, c.motor_noise, 9)  # the frame's first draw, as before the IK
        reaching = hand_target is not None
        oriented = reaching and hand_target[1] is not None
        st.poses = np.empty(POSE_SIZE)
        st.lean, st.q_right, st.left, st.a_cc = _body_step(
            np.asarray(st.lean, float), np.asarray(lean_target, float), a_lean, np.asarray(st.q_right, float),
            np.asarray(q_target, float), a_arm, float(st.left), float(left_target), float(st.a_cc), float(a_cc),
            reaching, np.array(hand_target[0] if reaching else np.zeros(3), float),
            np.ascontiguousarray(hand_target[1] if oriented else np.eye(3), dtype=float), oriented,
            self._reach, float(c.hand_speed * self._h), IK_DAMPING, IK_MAX_JOINT_STEP, Q_LIMITS[0], Q_LIMITS[1],
            self._arm_lengths, _ARM_AXES, noise, *self._pose_args, st.poses)
        # EMG of this frame: white noise scaled by the activation (EMG processing band-passes it).
        n_emg = int(round((st.k + 1) * self._h * c.emg_rate)) - int(round(st.k * self._h * c.emg_rate))
        activation = np.clip(np.array(c.tonic_activation) + st.a_cc, 0.0, 1.0)
        st.emg = c.emg_amplitude * activation * rng.normal(0.0, 1.0, (n_emg, 2))
        st.k += 1
        state.get_mutable_abstract_state(self._state).set_value(st)

    # --- the tasks, one step each: what the person aims at this frame (``aim``), and whether done ---
    def _step_drive(self, task, st, aim, seen, seen_prev, phase, elapsed):
        aim.lean, aim.done = self._drive(task, seen, seen_prev)

    def _step_enter(self, task, st, aim, seen, seen_prev, phase, elapsed):
        aim.q = Q_ARM_READY
        if phase == Phase.kManipulation:
            p, R = self._pose(st.lean, st.q_right, st.left)
            st.hand_cmd, st.R_hand_cmd = self._wrist_and_hand(p, R)
            st.entry = float(seen[0][2])
            st.target_W = seen[1][:3].copy()
            aim.done = True

    def _step_exit(self, task, st, aim, seen, seen_prev, phase, elapsed):
        aim.hand = self._hold_target(st)
        if st.step == 0:
            aim.left = LEFT_RAISED
            if phase == Phase.kSwitchingBack:
                st.step = 1
        else:
            aim.hand = None
            aim.q = Q_ARM_DOWN
            if phase == Phase.kLocomotion:
                st.entry = None
                aim.done = True

    def _step_manipulate(self, task, st, aim, seen, seen_prev, phase, elapsed):
        aim.a_cc = task.co_contraction
        aim.hand, aim.done = self._manipulate(task, st, seen, elapsed)

    def _step_hand(self, task, st, aim, seen, seen_prev, phase, elapsed):
        aim.hand = self._hold_target(st)
        st.closure = 1.0 if isinstance(task, CloseHand) else 0.0
        aim.done = elapsed >= task.duration

    def _step_wait(self, task, st, aim, seen, seen_prev, phase, elapsed):
        aim.hand = self._hold_target(st)
        aim.done = elapsed >= task.duration

    def _next(self, st, t):
        st.task += 1
        st.task_start = t
        st.step = 0
        st.goal_reached_since = None
        st.path_s = 0.0
        st.push_start = None
        st.R_path = None

    def _drive(self, task: DriveTo, seen, seen_prev):
        c = self._config
        x, y, psi = seen[0]
        vx, vy = (seen[0][:2] - seen_prev[0][:2]) / self._h
        if not all(math.isfinite(v) for v in (x, y, psi, vx, vy)):
            return np.zeros(2), False
        cps, sps = math.cos(psi), math.sin(psi)
        e = np.array([task.x - x, task.y - y])
        e_M = np.array([cps * e[0] + sps * e[1], -sps * e[0] + cps * e[1]])
        v_M = np.array([cps * vx + sps * vy, -sps * vx + cps * vy])
        distance = float(np.linalg.norm(e))
        if distance < task.tolerance:
            return np.zeros(2), float(np.linalg.norm(v_M)) < 0.03
        v_des = c.drive_gain * e_M
        speed = float(np.linalg.norm(v_des))
        if speed > c.max_speed:
            v_des *= c.max_speed / speed
        # ΔCP that asks the admittance for v_des, corrected by the velocity error that is seen.
        dcp = (c.admittance_damping / c.virtual_stiffness) * (v_des + 0.5 * (v_des - v_M))
        cop = np.zeros(2)
        for i in range(2):
            if abs(dcp[i]) > 1e-3:
                edge = min(self._zone_half[i] + abs(dcp[i]), self._support_half[i] - 0.015)
                cop[i] = math.copysign(edge, dcp[i])
        shift = cop - self._com_upright  # CoM move relative to standing straight (stance = world axes)
        s = np.clip(shift / self._com_height, -0.5, 0.5)
        return np.array([math.asin(s[0]), -math.asin(s[1])]), False

    def _hold_target(self, st):
        """Keep the hand command where it is."""
        if st.entry is None or st.hand_cmd is None:
            return None
        return st.hand_cmd, st.R_hand_cmd

    def _Rz(self, st) -> np.ndarray:
        c, s = math.cos(st.entry), math.sin(st.entry)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    def _manipulate(self, task, st, seen, elapsed):
        c = self._config
        if st.entry is None:
            return None, elapsed > 0.5  # not in Manipulation: nothing to do
        Rz = self._Rz(st)
        ee_seen = seen[1]
        if not math.isfinite(ee_seen.sum()):
            return self._hold_target(st), False
        if isinstance(task, ReachPose):
            # The hand moves at a rate proportional to the error seen on screen (the planner maps
            # hand motion onto the target through R_z(ψ0)).
            goal = np.asarray(task.position, float)
            err = goal - ee_seen[:3]
            rate = c.reach_gain * (Rz.T @ err) / c.planner_scale
            n = np.linalg.norm(rate)
            if n > c.hand_speed:
                rate *= c.hand_speed / n
            st.hand_cmd = st.hand_cmd + self._h * rate
            if task.orientation_wxyz is not None:
                R_goal = quaternion_to_rotation(task.orientation_wxyz)
                w = c.reach_rotation_gain * (Rz.T @ rotation_log(R_goal @ quaternion_to_rotation(ee_seen[3:]).T))
                st.R_hand_cmd = rotation_exp(w * self._h) @ st.R_hand_cmd
            reached = np.linalg.norm(err) < task.tolerance
            if reached:
                st.goal_reached_since = st.goal_reached_since if st.goal_reached_since is not None else elapsed
            else:
                st.goal_reached_since = None
            st.target_W = ee_seen[:3].copy()
            done = st.goal_reached_since is not None and elapsed - st.goal_reached_since > 0.3
        else:
            # The target is swept (a path, or a push); the hand moves by the target's increments.
            previous = st.target_W if st.target_W is not None else ee_seen[:3].copy()
            if isinstance(task, FollowPath):
                pts = np.asarray(task.waypoints, float)
                if st.target_W is None or np.linalg.norm(st.target_W - ee_seen[:3]) < task.lag_limit:
                    st.path_s += task.speed * self._h
                seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
                cum = np.cumsum(seg)
                s_clip = min(st.path_s, float(cum[-1]))
                i = min(int(np.searchsorted(cum, s_clip)), len(seg) - 1)
                u = (s_clip - (cum[i] - seg[i])) / seg[i] if seg[i] > 0 else 1.0
                target = pts[i] + u * (pts[i + 1] - pts[i])
                first = st.path_s <= self._h * task.speed * 1.5
                if first:
                    previous = pts[0]  # the path starts where the person aims first
                if task.orientations_wxyz is not None:
                    quats = np.asarray(task.orientations_wxyz, float)
                    R_now = _slerp_matrix(quats[i], quats[i + 1], u)
                    if st.R_path is not None and not first:
                        dR_W = R_now @ st.R_path.T
                        st.R_hand_cmd = (Rz.T @ dR_W @ Rz) @ st.R_hand_cmd
                    st.R_path = R_now
                done = st.path_s >= float(cum[-1]) + 0.5 * task.speed
            else:  # Push
                if st.push_start is None:
                    st.push_start = previous.copy()
                d = np.asarray(task.direction, float)
                d = d / np.linalg.norm(d)
                ramp = min(1.0, elapsed / max(0.5 * task.duration, 1e-3))
                target = st.push_start + (ramp * task.depth if elapsed <= task.duration else 0.0) * d
                done = elapsed > task.duration + 1.0
            st.hand_cmd = st.hand_cmd + Rz.T @ (target - previous) / c.planner_scale
            st.target_W = target
        return (st.hand_cmd, st.R_hand_cmd), done



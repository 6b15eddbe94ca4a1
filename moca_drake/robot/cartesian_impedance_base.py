"""What the whole-body and the arm Cartesian impedance controllers share as Drake systems: ports,
state, the 1 kHz update with its limits and fault handling. The control laws are in the subclasses
(whole_body_impedance.py, arm_impedance.py); the mathematics in impedance.py.
"""

from dataclasses import dataclass, field

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from moca_drake.robot.impedance import (
    MIN_EIGENVALUE,
    ImpedanceLimits,
    OrientationError,
    clamp_stiffness,
    stiffness_matrix,
)
from moca_drake.robot.controller_model import NUM_TERMS, CalcModelTerms
from moca_drake.robot.robot_model import NUM_ARM, NUM_BASE, NUM_DOF, RobotModel
from moca_drake.robot.impedance_law import (_FAULT, _K, _SPEED, _STATE_SIZE, _TAU_ARM, _TAU_BASE,
                                            _at_rest, _compiled_tick_refs, _references_valid)


@dataclass
class CartesianImpedanceConfig:
    """Settings shared by the impedance controllers."""

    # Update period (s): 1 kHz, as the paper's impedance controllers and Franka's FCI.
    period: float = 1e-3
    # Damping ratios ζ of the six Cartesian modes (double-diagonalisation design).
    damping_ratio: list[float] = field(default_factory=lambda: [1.0] * 6)
    # Null-space stiffness K_n and damping D_n of Eq. (11), per arm joint (N m/rad, N m s/rad).
    nullspace_stiffness: list[float] = field(default_factory=lambda: [10.0] * 7)
    nullspace_damping: list[float] = field(default_factory=lambda: [3.0] * 7)
    orientation_error: OrientationError = OrientationError.kAngleAxis
    limits: ImpedanceLimits = field(default_factory=ImpedanceLimits)
    # Joint damping of the safe command (gravity compensation plus damping) on a fault (N m s/rad).
    safe_joint_damping: list[float] = field(default_factory=lambda: [10.0] * 4 + [3.0] * 3)
    # The stiffness used until the stiffness input says otherwise (N/m, N m/rad).
    initial_translational_stiffness: float = 500.0
    initial_rotational_stiffness: float = 30.0
    # The inertia-dependent terms, M_r⁻¹, Λ (Eq. 8) and the damping D_d, are recomputed every this
    # many ticks (and on the first tick after idle or a fault) and held in between; kinematics,
    # errors, stiffness, gravity and the torque are computed every tick. At 4 (250 Hz) and joint
    # speeds up to 1 rad/s the configuration moves at most 3 mrad between updates, and Λ by well
    # under 1%; it saves some 15 µs per tick (benchmarks/controller_tick.py). 1: every tick.
    dynamics_update_ticks: int = 4


class CartesianImpedanceBase(LeafSystem):
    """Base of the impedance LeafSystems.

    The command of a tick is computed from the measured state of that tick and sent at once, as a
    torque controller on the Panda's 1 kHz interface does: the outputs are direct feedthrough of
    ``robot_state`` (or of ``model_terms``, the ControllerModel's evaluation of that state, when it
    is connected), computed once per tick in a cache entry, and the periodic update stores what
    the tick computed (the rate-limited torque and stiffness, the held dynamics terms) as the
    memory of the next tick. The tick reads the inputs; if any is NaN or Inf (or the desired orientation is
    not a quaternion) it commands the safe action instead (gravity compensation plus joint damping
    on the arm, zero on the base) and sets ``fault``; if ``stop`` is set it commands the same without
    ``fault``; otherwise the subclass's control law gives the
    arm torque τ_r and the base virtual torque. Then the limits: the stiffness moves towards the
    (clamped) desired stiffness at most ``stiffness_rate_limit``; the torque without gravity,
    τ_d = τ_r - g_r, changes by at most ``torque_rate_limit`` h per tick (so a stiffness step
    can never violate Franka's 1000 N m/s); τ_r is saturated at the effort limits. Before those,
    the speed limits (ImpedanceLimits.joint_velocity_limits, tcp_speed_limit; impedance.limit_speeds):
    a joint beyond 80% of Franka's dq_max gets no torque that speeds it up and a damping on the
    excess, a TCP beyond 0.8 m/s relative to the arm's base a Cartesian damping; ``speed_limited``
    counts the ticks on which they acted.

    Subclasses set their law (``_law_id``, moca_drake.robot.impedance_law: Eq. 7-15 coupled or
    decoupled, the arm's) and its gains; the law runs compiled, from the ControllerModel's terms
    when ``model_terms`` is connected, else from the same terms of the controller's own model.
    """

    def __init__(self, config: CartesianImpedanceConfig, posture_size: int, model: RobotModel | None):
        super().__init__()
        self._config = config
        self._model = model or RobotModel()
        self._h = float(config.period)
        limits = config.limits
        self._tau_max = np.asarray(limits.torque_limits, float)
        self._dtau_max = float(limits.torque_rate_limit) * self._h
        self._dK_max = float(limits.stiffness_rate_limit) * self._h
        self._limits = limits
        self._zeta = np.asarray(config.damping_ratio, float)
        self._safe_damping = np.asarray(config.safe_joint_damping, float)
        self._dynamics_ticks = int(config.dynamics_update_ticks)
        if self._dynamics_ticks < 1:
            raise ValueError(f"dynamics_update_ticks must be at least 1, got {config.dynamics_update_ticks}.")
        K0 = stiffness_matrix(config.initial_translational_stiffness, config.initial_rotational_stiffness)
        self._K0 = clamp_stiffness(K0, limits)
        self._memo_key, self._memo_K = None, None
        self._own_terms = np.empty(NUM_TERMS)  # the terms without a ControllerModel (scratch)
        self._zero_base = np.zeros(NUM_BASE)
        self._zero_wrench = np.zeros(6)
        self._angle_axis = config.orientation_error is OrientationError.kAngleAxis
        self._max_position_error = float(limits.max_position_error)
        self._max_orientation_error = float(limits.max_orientation_error)
        self._speed_limits = limits.SpeedLimitArray(self._h)
        # Set by the subclass: its law (LAW_*) and null-space gains; the admittance's mass and
        # damping (whole-body law only).
        self._law_id = -1
        self._m_adm = np.ones(NUM_BASE)
        self._d_adm = np.zeros(NUM_BASE)
        if self._zeta.shape != (6,):
            raise ValueError("CartesianImpedanceConfig.damping_ratio needs 6 values.")

        self._state_port = self.DeclareVectorInputPort("robot_state", 2 * NUM_DOF)
        self._pose_port = self.DeclareVectorInputPort("ee_pose_desired", 7)
        self._twist_port = self.DeclareVectorInputPort("ee_twist_desired", 6)
        self._accel_port = self.DeclareVectorInputPort("ee_acceleration_desired", 6)
        self._stiffness_port = self.DeclareVectorInputPort("stiffness_desired", 36)
        self._posture_port = self.DeclareVectorInputPort("posture_desired", posture_size)
        # Optional: when connected and below 0.5 the controller is idle (another one drives the arm):
        # it commands gravity compensation only, its τ_d ramping to zero at the rate limit, so that it
        # takes over smoothly when enabled.
        self._enabled_port = self.DeclareVectorInputPort("enabled", 1)
        # Optional: when connected and at or above 0.5 (or NaN) the controller stops, e.g. on a collision
        # reflex (collision_reflex.py): the safe command (gravity compensation plus joint damping, zero
        # base torque) whatever the references, without raising ``fault``.
        self._stop_port = self.DeclareVectorInputPort("stop", 1)
        # Optional: the ControllerModel's terms at the measured state (then ``robot_state`` is not
        # read); without it the controller evaluates its own model.
        self._terms_port = self.DeclareVectorInputPort("model_terms", NUM_TERMS)

        # The references as the compiled tick reads them, in one cache entry that Drake recomputes
        # only when one of them (or ``enabled``) changes, at the operator's rate rather than every
        # tick: (idle, valid, pose (7), K_target (36, the clamped desired stiffness), V_d (6), A_d (6),
        # posture); with idle set, the rest is not evaluated.
        self._posture_size = posture_size
        self._refs_size = 2 + 7 + 36 + 6 + 6 + posture_size
        self._refs = self.DeclareCacheEntry(
            "references", ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(self._refs_size)),
                                        calc=self._calc_references),
            {p.ticket() for p in (self._pose_port, self._twist_port, self._accel_port, self._stiffness_port,
                                  self._posture_port, self._enabled_port)})
        self._stopped_refs = np.zeros(self._refs_size)  # what a stopped tick is given (not read)
        self._chain_arrays = None  # the model's CompiledChain arrays, fetched on the first compiled tick

        self._state_index = self.DeclareDiscreteState(self.initial_memory())
        # The tick: this tick's command and next memory, from the memory and the inputs.
        self._tick = self.DeclareCacheEntry(
            "tick", ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(_STATE_SIZE)), calc=self._calc_tick),
            {self.all_input_ports_ticket(), self.discrete_state_ticket(self._state_index)})
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        ticket = {self.cache_entry_ticket(self._tick.cache_index())}
        self._torque_out = self.DeclareVectorOutputPort(
            "arm_torque_commanded", NUM_ARM, lambda c, o: o.SetFromVector(self._t(c)[_TAU_ARM]), ticket)
        self._fault_out = self.DeclareVectorOutputPort(
            "fault", 1, lambda c, o: o.SetAtIndex(0, self._t(c)[_FAULT]), ticket)
        self._stiffness_out = self.DeclareVectorOutputPort(
            "stiffness", 36, lambda c, o: o.SetFromVector(self._t(c)[_K]), ticket)
        self._base_out = self.DeclareVectorOutputPort(
            "base_virtual_torque", NUM_BASE, lambda c, o: o.SetFromVector(self._t(c)[_TAU_BASE]), ticket)
        self.DeclareVectorOutputPort("speed_limited", 1, lambda c, o: o.SetAtIndex(0, self._s(c)[_SPEED]),
                                     {self.discrete_state_ticket(self._state_index)})

    # --- ports ----------------------------------------------------------------------------------
    def get_robot_state_input_port(self):
        return self._state_port

    def get_ee_pose_desired_input_port(self):
        return self._pose_port

    def get_ee_twist_desired_input_port(self):
        return self._twist_port

    def get_ee_acceleration_desired_input_port(self):
        return self._accel_port

    def get_stiffness_desired_input_port(self):
        return self._stiffness_port

    def get_posture_desired_input_port(self):
        return self._posture_port

    def get_enabled_input_port(self):
        return self._enabled_port

    def get_stop_input_port(self):
        return self._stop_port

    def get_model_terms_input_port(self):
        return self._terms_port

    def get_arm_torque_commanded_output_port(self):
        return self._torque_out

    def get_base_virtual_torque_output_port(self):
        return self._base_out

    def get_fault_output_port(self):
        return self._fault_out

    def get_stiffness_output_port(self):
        return self._stiffness_out

    @property
    def model(self) -> RobotModel:
        return self._model

    @property
    def config(self) -> CartesianImpedanceConfig:
        return self._config

    def initial_stiffness(self) -> np.ndarray:
        return self._K0.copy()

    # --- the compiled tick's arguments (also what RobotTick, moca_drake.robot.robot_tick, runs) --
    @property
    def law_id(self) -> int:
        """The control law the compiled tick runs (moca_drake.robot.impedance_law LAW_*)."""
        return self._law_id

    def initial_memory(self) -> np.ndarray:
        """The controller's state before its first tick (the initial stiffness applied)."""
        initial = np.zeros(_STATE_SIZE)
        initial[_K] = self._K0.ravel()
        return initial

    def tick_parameters(self) -> tuple:
        """The compiled tick's fixed arguments after ``chain`` (impedance_law._compiled_tick_refs)."""
        return (self._dK_max, self._dtau_max, self._tau_max, self._safe_damping, self._dynamics_ticks, self._zeta,
                self._angle_axis, self._max_position_error, self._max_orientation_error, self._Kn, self._Dn,
                self._m_adm, self._d_adm, MIN_EIGENVALUE, self._speed_limits)

    def FillReferences(self, refs: np.ndarray, idle: bool, pose, K_des, V_d, A_d, posture) -> None:
        """The references as the compiled tick reads them (the ``references`` cache entry's
        layout): (idle, valid, pose (7), K_target (36, the clamped desired stiffness), V_d (6),
        A_d (6), posture); with idle set, the rest is not read."""
        refs[0] = 1.0 if idle else 0.0
        refs[1] = 0.0
        if idle:
            return
        if _references_valid(pose, K_des, V_d, A_d, posture):
            refs[1] = 1.0
            refs[2:9] = pose
            refs[9:45] = self._target_stiffness(K_des)
            refs[45:51] = V_d
            refs[51:57] = A_d
            refs[57:] = posture

    @property
    def references_size(self) -> int:
        return self._refs_size

    # --- update ---------------------------------------------------------------------------------
    def _s(self, context) -> np.ndarray:
        return context.get_discrete_state(self._state_index).value()

    def _target_stiffness(self, K_des: np.ndarray) -> np.ndarray:
        """The clamped desired stiffness; recomputed only when the input changes (a pure memo)."""
        key = K_des.tobytes()
        if key != self._memo_key:
            self._memo_key = key
            self._memo_K = clamp_stiffness(K_des.reshape(6, 6), self._limits).ravel()
        return self._memo_K

    def _t(self, context) -> np.ndarray:
        """This tick's values (command and next memory), in the layout of the state."""
        return self._tick.Eval(context)

    def _update(self, context, discrete_state):
        # Drake hands the update the current state to modify.
        s = discrete_state.get_mutable_value(self._state_index)
        if _at_rest(s) and self._idle(context):
            return  # the tick would leave the memory as it is (its command is not in use)
        s[:] = self._t(context)

    def _idle(self, context) -> bool:
        """``enabled`` connected and below 0.5, ``stop`` not set."""
        if not (self._enabled_port.HasValue(context) and not self._enabled_port.Eval(context)[0] >= 0.5):
            return False
        return not (self._stop_port.HasValue(context) and not self._stop_port.Eval(context)[0] < 0.5)

    def _calc_tick(self, context, value):
        s = self._s(context)
        out = value.get_mutable_value()  # the cache's array (a Python object: read back without a cast)
        if self._terms_port.HasValue(context):
            terms = self._terms_port.Eval(context)
        else:  # no ControllerModel connected: the same terms from the controller's own model
            terms = self._own_terms
            CalcModelTerms(self._model, self._state_port.Eval(context), terms, compiled=True)
        self._calc_tick_compiled(context, s, out, terms)  # sets out = s first

    def _calc_references(self, context, value):
        refs = value.get_mutable_value()
        idle = self._enabled_port.HasValue(context) and not self._enabled_port.Eval(context)[0] >= 0.5
        if idle:
            self.FillReferences(refs, True, None, None, None, None, None)
            return
        self.FillReferences(refs, False, self._pose_port.Eval(context), self._stiffness_port.Eval(context),
                            self._twist_port.Eval(context), self._accel_port.Eval(context),
                            self._posture_port.Eval(context))

    def _calc_tick_compiled(self, context, s, out, terms):
        """The tick from the model terms in one compiled call (moca_drake.robot.impedance_law: the
        subclass's law is ``_law_id``; tests/compiled_tick_mirror.py is the step-by-step Python
        mirror the tests hold it to, tests/impedance_reference.py the oracle from the equations)."""
        stop = self._stop_port.HasValue(context) and not self._stop_port.Eval(context)[0] < 0.5
        refs = self._stopped_refs if stop else self._refs.Eval(context)
        if self._chain_arrays is None:
            self._chain_arrays = self._model.compiled.arrays
        _compiled_tick_refs(self._law_id, terms, s, out, refs, stop,
                            self._chain_arrays, self._dK_max, self._dtau_max, self._tau_max,
                            self._safe_damping, self._dynamics_ticks, self._zeta, self._angle_axis,
                            self._max_position_error, self._max_orientation_error, self._Kn, self._Dn, self._m_adm,
                            self._d_adm, MIN_EIGENVALUE, self._speed_limits)



def pose_vector(X) -> np.ndarray:
    """The 7-vector (x, y, z, qw, qx, qy, qz) of a RigidTransform, the layout of ee_pose_desired."""
    q = X.rotation().ToQuaternion()
    return np.concatenate([X.translation(), [q.w(), q.x(), q.y(), q.z()]])

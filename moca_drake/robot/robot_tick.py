"""The robot side's 1 kHz systems in one LeafSystem and one compiled call per tick (RobotTick).

AddRobotSide (robot_side.py) can build the 1 kHz part of Fig. 2's robot side as one system per
component: the ControllerModel, the arm (Locomotion) and whole-body (Manipulation) impedance
controllers, the mode's switch between their torques, the torque-rate limiter, the
external-torque observer, the collision reflex and the TCP pose, a dozen Python callbacks and their
ports every millisecond. RobotTick computes the same tick, with the same kernels in the same order,
from one state vector: one compiled call for the command (and the next memory), one output the
Panda reads, one periodic update that stores the memory. Its outputs are those the components'
were, to the last digit (tests/test_robot_tick.py steps both side by side); the components stay
what the other assemblies are made of (AddRobotControl, the tests of each law).

What a tick computes, at the measured state x_k, is what the components compute at t_k before the
plant's step, and what each stores at the update of t_k:

1. the controller plant's terms at x_k (ControllerModel; NaN for a non-finite state);
2. the mode's controller (mode ≥ 0.5: whole-body, else the arm's), its law on the terms, the
   references and its memory (CartesianImpedanceBase, moca_drake.robot.impedance_law); the other
   controller is idle (gravity compensation, τ_d ramping to zero) and, once at rest, skipped;
   ``stop`` (the reflex's latched state plus ``link_lost``, at or above 0.5, NaN too) gives both
   their safe command;
3. the last stage (TorqueRateLimiter): |Δτ| ≤ rate h and |τ| ≤ τ_max, NaN holding the last command;
4. the observer (ExternalTorqueObserver) on the terms and that command; the reflex
   (CollisionReflex) on the observer's residual as it stood before this update.
"""

import math

from numba import njit
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from moca_drake.robot.chain_kernels import _terms_or_nan
from moca_drake.robot.collision_reflex import CollisionReflexConfig, _reflex_tick
from moca_drake.robot.controller_model import NUM_TERMS, T_P_WE, T_Q_WE
from moca_drake.robot.external_torque_observer import (_R as _OBS_R, ExternalTorqueObserverConfig, _observer_tick,
                                                       _wrench_from_terms)
from moca_drake.robot.impedance_law import _FAULT, _STATE_SIZE, _TAU_ARM, _TAU_BASE, _at_rest, _compiled_tick_refs
from moca_drake.robot.robot_model import NUM_ARM, NUM_BASE, NUM_DOF

# Layout of the memory (the one discrete state group).
_WB = slice(0, _STATE_SIZE)  # the whole-body controller's (impedance_law's layout)
_ARM = slice(_WB.stop, _WB.stop + _STATE_SIZE)  # the arm controller's
_LIM = slice(_ARM.stop, _ARM.stop + NUM_ARM + 1)  # the last command sent and whether there is one
_OBS_SIZE = 4 * NUM_ARM + NUM_DOF * NUM_DOF
_OBS = slice(_LIM.stop, _LIM.stop + _OBS_SIZE)  # the observer's (p_0, σ, r, M_prev, w)
_REFLEX = _OBS.stop  # tripped
_STATUS = slice(_REFLEX + 1, _REFLEX + 5)  # tripped, joint, time, largest ratio
_COUNT = _STATUS.stop  # consecutive ticks above a threshold
MEMORY_SIZE = _COUNT + 1
_RESIDUAL = slice(_OBS.start + _OBS_R.start, _OBS.start + _OBS_R.stop)  # τ̂_ext in the memory
# Layout of the tick (a cache entry): the next memory, then what the outputs read.
_TAU = slice(MEMORY_SIZE, MEMORY_SIZE + NUM_ARM)  # the command sent (the last stage's)
_LAW = slice(_TAU.stop, _TAU.stop + NUM_ARM)  # the mode's law, before the last stage
_TERMS = slice(_LAW.stop, _LAW.stop + NUM_TERMS)  # the controller plant's terms at the measured state
# The whole-body controller's fault as its output gives it: an idle controller at rest is not
# ticked, but its output still says whether the measurement is broken (CartesianImpedanceBase).
_WB_FAULT = _TERMS.stop
TICK_SIZE = _WB_FAULT + 1
_R0, _TA0 = _OBS_R.start, _TAU_ARM.start
_I = (_WB.start, _ARM.start, _LIM.start, _OBS.start, _REFLEX, _STATUS.start, _COUNT, _TAU.start, _LAW.start,
      _TERMS.start, _WB_FAULT)


@njit(cache=True)
def _controller_tick(law, chain, params, terms, refs, enabled, stop, s, out):
    """One impedance controller's tick (impedance_law._compiled_tick_refs) from its memory s into
    out; an idle controller at rest is skipped (its tick would change nothing a later tick reads:
    CartesianImpedanceBase._update); True if it was ticked."""
    if not enabled and not stop and _at_rest(s):
        return False
    (dK_max, dtau_max, tau_max, safe_damping, dynamics_ticks, zeta, angle_axis, max_position_error,
     max_orientation_error, K_n, D_n, m_adm, d_adm, min_eigenvalue, speed_limits) = params
    _compiled_tick_refs(law, terms, s, out, refs, stop, chain, dK_max, dtau_max, tau_max, safe_damping,
                        dynamics_ticks, zeta, angle_axis, max_position_error, max_orientation_error, K_n, D_n,
                        m_adm, d_adm, min_eigenvalue, speed_limits)
    return True


@njit(cache=True)
def _robot_tick(x, P, parent, kind, frames, frame_body, a0, mode, stop, t, memory, wb_refs, arm_refs, wb_law, wb_chain, wb_params, arm_law,
                arm_chain, arm_params, step, tau_max, h, K_O, has_reflex, inverse_thresholds, ticks_needed, out):
    """One tick of the robot side from the measured state x (the chain's arrays P..a0 give its
    terms), the memory and the references into ``out`` (TICK_SIZE: the next memory, the command,
    the law's torque, the terms); the stages as the module says."""
    wb0, arm0, lim0, obs0, reflex0, status0, count0, tau0, law0, terms0, wb_fault = _I
    n, m = MEMORY_SIZE, _STATE_SIZE
    terms = out[terms0:terms0 + NUM_TERMS]
    _terms_or_nan(P, parent, kind, frames, frame_body, a0, x, terms)
    manipulation = math.isfinite(mode) and mode >= 0.5
    out[:n] = memory
    if _controller_tick(wb_law, wb_chain, wb_params, terms, wb_refs, manipulation, stop, memory[wb0:wb0 + m],
                        out[wb0:wb0 + m]):
        out[wb_fault] = out[wb0 + _FAULT]
    else:  # idle at rest: its output's fault is the measurement's (the tick it was not given says so)
        q, v = terms[:NUM_DOF], terms[NUM_DOF:2 * NUM_DOF]
        out[wb_fault] = 0.0 if math.isfinite(q.dot(q) + v.dot(v)) else 1.0
    _controller_tick(arm_law, arm_chain, arm_params, terms, arm_refs, not manipulation, stop, memory[arm0:arm0 + m],
                     out[arm0:arm0 + m])
    active = wb0 if manipulation else arm0
    law_torque = out[law0:law0 + NUM_ARM]
    law_torque[:] = out[active + _TA0:active + _TA0 + NUM_ARM]
    # The last stage (TorqueRateLimiter's _limit_rate and _store_command).
    tau = out[tau0:tau0 + NUM_ARM]
    if not math.isfinite(law_torque.dot(law_torque)):
        tau[:] = memory[lim0:lim0 + NUM_ARM]
    else:
        has_command = memory[lim0 + NUM_ARM] != 0.0
        for i in range(NUM_ARM):
            last = memory[lim0 + i]
            target = last + min(max(law_torque[i] - last, -step), step) if has_command else law_torque[i]
            tau[i] = min(max(target, -tau_max[i]), tau_max[i])
    out[lim0:lim0 + NUM_ARM] = tau
    out[lim0 + NUM_ARM] = 1.0 if math.isfinite(tau.dot(tau)) else 0.0
    # The observer on this tick's terms and command; the reflex on its residual before this update.
    _observer_tick(out[obs0:obs0 + _OBS_SIZE], terms, tau, h, K_O)
    if has_reflex:
        _reflex_tick(memory[obs0 + _R0:obs0 + _R0 + NUM_ARM], inverse_thresholds, ticks_needed, False, t,
                     out[reflex0:reflex0 + 1], out[status0:status0 + 4], out[count0:count0 + 1])


@njit(cache=True)
def _tcp_pose(terms, out):
    """The TCP pose (x, y, z, qw, qx, qy, qz) off the terms, w ≥ 0 (TcpPose)."""
    out[:3] = terms[T_P_WE:T_P_WE + 3]
    sign = 1.0 if terms[T_Q_WE] >= 0.0 else -1.0
    for i in range(4):
        out[3 + i] = sign * terms[T_Q_WE + i]


@njit(cache=True)
def _initial_observer(terms, memory):
    """The observer's p_0 = (M q̇)_r and M_prev = M at the initial state (ExternalTorqueObserver's
    initialization); zero for a non-finite state."""
    start = _I[3]
    memory[start:start + _OBS_SIZE] = 0.0
    q = terms[:NUM_DOF]
    v = terms[NUM_DOF:2 * NUM_DOF]
    if not math.isfinite(v.dot(v) + q.dot(q)):
        return
    M = terms[2 * NUM_DOF:2 * NUM_DOF + NUM_DOF * NUM_DOF].reshape(NUM_DOF, NUM_DOF)
    memory[start:start + NUM_ARM] = (M @ v)[NUM_BASE:]
    memory[start + 3 * NUM_ARM:start + 3 * NUM_ARM + NUM_DOF * NUM_DOF] = M.ravel()


class RobotTick(LeafSystem):
    """The robot side's 1 kHz systems in one LeafSystem (see the module's description).

    ``whole_body`` and ``arm`` are the two impedance controllers, configured (a
    WholeBodyImpedanceController, coupled or not, and an ArmImpedanceController; their laws,
    gains, limits and models are what this system runs; they are not added to a diagram). The arm's
    references are fixed: ``arm_pose`` (7, in ΣR), ``arm_posture`` (7) and ``arm_stiffness``
    (6 x 6, in ΣR), zero twist and acceleration; the whole-body controller's posture is
    ``whole_body_posture`` (10), its acceleration zero. ``effort_limits`` and ``torque_rate`` are the
    last stage's. ``reflex`` None: no collision reflex (``reflex`` reads 0). ``link_lost``: declare
    the input of that name (the robot's status stale: both controllers stop).

    .. pydrake_system::

        name: RobotTick
        input_ports:
        - robot_state
        - mode
        - ee_pose_desired
        - ee_twist_desired
        - stiffness_desired
        - link_lost (optional)
        output_ports:
        - arm_torque_commanded
        - arm_torque_law
        - base_virtual_torque
        - impedance_fault
        - ee_pose
        - external_torque_estimated
        - ee_wrench_estimated
        - base_external_torque_estimated
        - reflex (with a reflex)
        - status (with a reflex)

    ``robot_state`` (20) as the controllers read it; ``mode`` 0 Locomotion, 1 Manipulation;
    the whole-body controller's TCP target, twist and stiffness (world frame). ``arm_torque_commanded``
    goes to the Panda (the observer reads it as the measured torque); ``arm_torque_law`` is the
    mode's law before the last stage; ``base_virtual_torque`` and ``impedance_fault`` are the
    whole-body controller's; ``ee_pose`` the TCP pose (TcpPose); the observer's three estimates and
    the reflex's two outputs as those systems give them.
    """

    def __init__(self, whole_body, arm, *, arm_pose, arm_posture, arm_stiffness, whole_body_posture, effort_limits,
                 torque_rate: float, observer: ExternalTorqueObserverConfig | None = None,
                 reflex: CollisionReflexConfig | None = None, link_lost: bool = False, period: float = 1e-3):
        super().__init__()
        observer = observer or ExternalTorqueObserverConfig()
        for name, p in (("whole_body", whole_body.config.period), ("arm", arm.config.period),
                        ("observer", observer.period)) + ((("reflex", reflex.period),) if reflex else ()):
            if p != period:
                raise ValueError(f"RobotTick runs every {period} s; the {name}'s period is {p} s.")
        self._whole_body, self._arm = whole_body, arm
        self._wb_args = (whole_body.law_id, whole_body.model.compiled.arrays, whole_body.tick_parameters())
        self._arm_args = (arm.law_id, arm.model.compiled.arrays, arm.tick_parameters())
        self._chain_terms = whole_body.model.compiled.terms_arguments
        self._tau_max = np.asarray(effort_limits, float)
        self._step = float(torque_rate) * period
        self._h = float(observer.period)
        self._K_O = np.asarray(observer.gains, float)
        self._lambda2 = float(observer.wrench_damping) ** 2
        self._has_reflex = reflex is not None
        if reflex is not None:
            thresholds = np.asarray(reflex.joint_torque_thresholds, float)
            if thresholds.shape != (NUM_ARM,) or not np.all(thresholds > 0.0):
                raise ValueError(f"CollisionReflexConfig.joint_torque_thresholds needs {NUM_ARM} positive values, "
                                 f"got {reflex.joint_torque_thresholds}.")
            if not reflex.min_duration >= 0.0:
                raise ValueError(f"CollisionReflexConfig.min_duration must be at least 0, got {reflex.min_duration}.")
            self._inverse_thresholds = 1.0 / thresholds
            self._ticks_needed = max(1, round(reflex.min_duration / reflex.period))
        else:
            self._inverse_thresholds, self._ticks_needed = np.ones(NUM_ARM), 1

        # The fixed references: the arm's (idle and not), the whole-body posture and acceleration.
        self._arm_refs = {}
        for idle in (False, True):
            refs = np.zeros(arm.references_size)
            arm.FillReferences(refs, idle, np.asarray(arm_pose, float), np.asarray(arm_stiffness, float).ravel(),
                               np.zeros(6), np.zeros(6), np.asarray(arm_posture, float))
            self._arm_refs[idle] = refs
        self._wb_posture = np.asarray(whole_body_posture, float)
        self._zero6 = np.zeros(6)
        self._stopped_refs = np.zeros(whole_body.references_size)

        self._state_port = self.DeclareVectorInputPort("robot_state", 2 * NUM_DOF)
        self._mode_port = self.DeclareVectorInputPort("mode", 1)
        self._pose_port = self.DeclareVectorInputPort("ee_pose_desired", 7)
        self._twist_port = self.DeclareVectorInputPort("ee_twist_desired", 6)
        self._stiffness_port = self.DeclareVectorInputPort("stiffness_desired", 36)
        self._link_port = self.DeclareVectorInputPort("link_lost", 1) if link_lost else None

        memory = np.zeros(MEMORY_SIZE)
        memory[_WB] = whole_body.initial_memory()
        memory[_ARM] = arm.initial_memory()
        memory[_STATUS] = [0.0, -1.0, math.nan, 0.0]
        self._memory = self.DeclareDiscreteState(memory)
        memory_ticket = self.discrete_state_ticket(self._memory)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)

        # The terms for the TCP pose and the wrench estimate depend on the measured state alone, not
        # on the operator's references (as the ControllerModel's and the observer's did): no
        # feedthrough from those, and no whole tick when the 300 Hz admittance asks for the wrench
        # between ticks. The tick computes its own, in its kernel.
        self._terms = self.DeclareCacheEntry(
            "model_terms", ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(NUM_TERMS)),
                                         calc=self._calc_terms), {self._state_port.ticket()})
        # The whole-body references, recomputed when one of them or the mode changes.
        self._wb_refs = self.DeclareCacheEntry(
            "references", ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(whole_body.references_size)),
                                        calc=self._calc_references),
            {p.ticket() for p in (self._pose_port, self._twist_port, self._stiffness_port, self._mode_port)})
        self._tick = self.DeclareCacheEntry(
            "tick", ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(TICK_SIZE)), calc=self._calc_tick),
            {self.all_input_ports_ticket(), memory_ticket, self.cache_entry_ticket(self._wb_refs.cache_index())})
        tick = {self.cache_entry_ticket(self._tick.cache_index())}
        terms = {self.cache_entry_ticket(self._terms.cache_index())}
        self._wrench = self.DeclareCacheEntry(
            "wrench_and_base_torque", ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(9)),
                                                    calc=self._calc_wrench), terms | {memory_ticket})
        wrench = {self.cache_entry_ticket(self._wrench.cache_index())}

        def sliced(name, part, prerequisites):
            entry = {"tick": self._tick, "memory": None, "wrench": self._wrench}[part[0]]
            rows = part[1]
            size = len(range(*rows.indices(TICK_SIZE)))
            if entry is None:
                calc = lambda c, o: o.SetFromVector(c.get_discrete_state(self._memory).value()[rows])  # noqa: E731
            else:
                calc = lambda c, o: o.SetFromVector(entry.Eval(c)[rows])  # noqa: E731
            return self.DeclareVectorOutputPort(name, size, calc, prerequisites)

        self._torque_out = sliced("arm_torque_commanded", ("tick", _TAU), tick)
        self._law_out = sliced("arm_torque_law", ("tick", _LAW), tick)
        self._base_out = sliced("base_virtual_torque",
                                ("tick", slice(_WB.start + _TAU_BASE.start, _WB.start + _TAU_BASE.stop)), tick)
        self._fault_out = sliced("impedance_fault", ("tick", slice(_WB_FAULT, _WB_FAULT + 1)), tick)
        self._ee_pose_out = self.DeclareVectorOutputPort(
            "ee_pose", 7, lambda c, o: _tcp_pose(self._terms.Eval(c), o.get_mutable_value()), terms)
        self._tau_ext_out = sliced("external_torque_estimated", ("memory", _RESIDUAL), {memory_ticket})
        self._wrench_out = sliced("ee_wrench_estimated", ("wrench", slice(0, 6)), wrench)
        self._base_ext_out = sliced("base_external_torque_estimated", ("wrench", slice(6, 9)), wrench)
        self._reflex_out = self._status_out = None  # no reflex, no outputs of one
        if reflex is not None:
            self._reflex_out = sliced("reflex", ("memory", slice(_REFLEX, _REFLEX + 1)), {memory_ticket})
            self._status_out = sliced("status", ("memory", _STATUS), {memory_ticket})

    # --- ports ----------------------------------------------------------------------------------
    def get_robot_state_input_port(self):
        return self._state_port

    def get_mode_input_port(self):
        return self._mode_port

    def get_ee_pose_desired_input_port(self):
        return self._pose_port

    def get_ee_twist_desired_input_port(self):
        return self._twist_port

    def get_stiffness_desired_input_port(self):
        return self._stiffness_port

    def get_link_lost_input_port(self):
        return self._link_port

    def get_arm_torque_commanded_output_port(self):
        return self._torque_out

    def get_arm_torque_law_output_port(self):
        return self._law_out

    def get_base_virtual_torque_output_port(self):
        return self._base_out

    def get_fault_output_port(self):
        return self._fault_out

    def get_ee_pose_output_port(self):
        return self._ee_pose_out

    def get_external_torque_estimated_output_port(self):
        return self._tau_ext_out

    def get_ee_wrench_estimated_output_port(self):
        return self._wrench_out

    def get_base_external_torque_estimated_output_port(self):
        return self._base_ext_out

    def get_reflex_output_port(self):
        return self._reflex_out

    def get_status_output_port(self):
        return self._status_out

    @property
    def whole_body(self):
        """The whole-body controller whose law this system runs (not in a diagram)."""
        return self._whole_body

    @property
    def arm(self):
        """The arm controller whose law this system runs (not in a diagram)."""
        return self._arm

    # --- computation ----------------------------------------------------------------------------
    def _calc_terms(self, context, value):
        _terms_or_nan(*self._chain_terms, self._state_port.Eval(context), value.get_mutable_value())

    def _manipulation(self, context) -> bool:
        m = self._mode_port.Eval(context)[0]
        return math.isfinite(m) and m >= 0.5

    def _calc_references(self, context, value):
        refs = value.get_mutable_value()
        if not self._manipulation(context):
            self._whole_body.FillReferences(refs, True, None, None, None, None, None)
            return
        self._whole_body.FillReferences(refs, False, self._pose_port.Eval(context), self._stiffness_port.Eval(context),
                                        self._twist_port.Eval(context), self._zero6, self._wb_posture)

    def _calc_tick(self, context, value):
        memory = context.get_discrete_state(self._memory).value()
        mode = self._mode_port.Eval(context)[0]
        stops = 0.0
        if self._has_reflex:
            stops += memory[_REFLEX]
        if self._link_port is not None:
            stops += self._link_port.Eval(context)[0]
        stop = (self._has_reflex or self._link_port is not None) and not stops < 0.5
        wb_refs = self._stopped_refs if stop else self._wb_refs.Eval(context)
        wb_law, wb_chain, wb_params = self._wb_args
        arm_law, arm_chain, arm_params = self._arm_args
        _robot_tick(self._state_port.Eval(context), *self._chain_terms, mode, stop, context.get_time(), memory,
                    wb_refs, self._arm_refs[math.isfinite(mode) and mode >= 0.5], wb_law, wb_chain, wb_params, arm_law, arm_chain, arm_params,
                    self._step, self._tau_max, self._h, self._K_O, self._has_reflex, self._inverse_thresholds,
                    self._ticks_needed, value.get_mutable_value())

    def _update(self, context, discrete_state):
        memory = discrete_state.get_mutable_value(self._memory)
        tripped = memory[_REFLEX] == 0.0
        memory[:] = self._tick.Eval(context)[:MEMORY_SIZE]
        if tripped and memory[_REFLEX] != 0.0:
            # The trip's time is the update's, as CollisionReflex's (the tick does not depend on the
            # time: computed between ticks, for the admittance or the log, it serves the next one).
            memory[_STATUS.start + 2] = context.get_time()

    def _initialize(self, context, discrete_state):
        memory = discrete_state.get_mutable_value(self._memory)
        _initial_observer(self._terms.Eval(context), memory)

    def _calc_wrench(self, context, value):
        out = value.get_mutable_value()
        out[:] = 0.0
        _wrench_from_terms(self._terms.Eval(context),
                           context.get_discrete_state(self._memory).value()[_RESIDUAL], self._lambda2, out)

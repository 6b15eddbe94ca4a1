"""External joint torques and end-effector wrench from a generalized-momentum observer."""

from dataclasses import dataclass, field
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from moca_drake.robot.robot_model import NUM_ARM, NUM_BASE, NUM_DOF, RobotModel


@dataclass
class ExternalTorqueObserverConfig:
    # Update period (s).
    period: float = 1e-3
    # Observer gains K_O (1/s): each residual is τ_ext through a first-order low-pass of this bandwidth.
    gains: list[float] = field(default_factory=lambda: [50.0] * 7)
    # Damping λ of the least-squares wrench estimate F = (J Jᵀ + λ² I)⁻¹ J τ̂.
    wrench_damping: float = 1e-3


class ExternalTorqueObserver(LeafSystem):
    """Momentum-based residual (De Luca & Mattone 2005; Haddadin et al., T-RO 2017) emulating the
    Panda's external-torque estimate τ̂_ext (libfranka's ``tau_ext_hat_filtered``).

    For the arm rows of the 10-DoF model, p_r = (M(q) q̇)_r and ṗ_r = τ_r - g_r - (C q̇)_r + (Ṁ q̇)_r
    + τ_ext,r, so the residual

        r = K_O [ p_r(t) - p_r(0) - ∫ (τ_r - g_r - (C q̇)_r + (Ṁ q̇)_r + r) dt ]

    obeys ṙ = K_O (τ_ext,r - r). Discretised at the period h, with Ṁ q̇ ≈ (M_k - M_{k-1}) q̇_k / h.
    Counting the base's measured velocity in p_r and C q̇ keeps the base's motion from showing as an
    external torque (up to its acceleration coupling, which is in ṗ_r). The wrench at the TCP, in the
    world frame, is the damped least-squares F̂ = (J_r J_rᵀ + λ²I)⁻¹ J_r τ̂ with J_r = W J_r the arm's
    world-frame Jacobian; the base's external torque for the admittance's τ_ext,v (Eq. 5-6) is
    J_mᵀ F̂, the wrench as the whole body feels it.

    .. pydrake_system::

        name: ExternalTorqueObserver
        input_ports:
        - robot_state
        - arm_torque_measured
        output_ports:
        - external_torque_estimated
        - ee_wrench_estimated
        - base_external_torque_estimated

    ``arm_torque_measured`` is the torque the arm's actuators apply (the plant's net actuation of the
    panda instance, the Panda's joint-torque sensing). ``ee_wrench_estimated`` is [f; τ] in the world
    frame; ``base_external_torque_estimated`` is (F_x, F_y, τ_z) in the world frame.
    """

    def __init__(self, config: ExternalTorqueObserverConfig | None = None, model: RobotModel | None = None):
        super().__init__()
        self._config = config = config or ExternalTorqueObserverConfig()
        self._model = model or RobotModel()
        self._h = float(config.period)
        self._K_O = np.asarray(config.gains, float)
        self._lambda2 = float(config.wrench_damping) ** 2
        self._state_port = self.DeclareVectorInputPort("robot_state", 2 * NUM_DOF)
        self._tau_port = self.DeclareVectorInputPort("arm_torque_measured", NUM_ARM)
        # State: p_0 (7), σ (7), r (7), M_prev (100).
        self._n = 3 * NUM_ARM + NUM_DOF * NUM_DOF
        self._state_index = self.DeclareDiscreteState(self._n)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        ticket = {self.discrete_state_ticket(self._state_index)}
        self._tau_out = self.DeclareVectorOutputPort(
            "external_torque_estimated", NUM_ARM, lambda c, o: o.SetFromVector(self._s(c)[14:21]), ticket)
        # The wrench is computed when asked for (the admittance reads it at 300 Hz), from the residual
        # and the Jacobian at the measured state; Drake caches it until either changes.
        self._wrench_cache = self.DeclareCacheEntry(
            "wrench_and_base_torque",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(9)), calc=self._calc_wrench),
            {self.discrete_state_ticket(self._state_index), self.input_port_ticket(self._state_port.get_index())})
        deps = {self.cache_entry_ticket(self._wrench_cache.cache_index())}
        self._wrench_out = self.DeclareVectorOutputPort(
            "ee_wrench_estimated", 6, lambda c, o: o.SetFromVector(self._wrench(c)[:6]), deps)
        self._base_out = self.DeclareVectorOutputPort(
            "base_external_torque_estimated", 3, lambda c, o: o.SetFromVector(self._wrench(c)[6:]), deps)

    def get_robot_state_input_port(self):
        return self._state_port

    def get_arm_torque_measured_input_port(self):
        return self._tau_port

    def get_external_torque_estimated_output_port(self):
        return self._tau_out

    def get_ee_wrench_estimated_output_port(self):
        return self._wrench_out

    def get_base_external_torque_estimated_output_port(self):
        return self._base_out

    def _s(self, context):
        return context.get_discrete_state(self._state_index).value()

    def _initialize(self, context, discrete_state):
        x = self._state_port.Eval(context)
        out = np.zeros(self._n)
        if np.all(np.isfinite(x)):
            self._model.SetState(x[:NUM_DOF], x[NUM_DOF:])
            M = self._model.MassMatrix()
            out[0:7] = (M @ x[NUM_DOF:])[NUM_BASE:]
            out[21:21 + NUM_DOF * NUM_DOF] = M.ravel()
        discrete_state.set_value(self._state_index, out)

    def _update(self, context, discrete_state):
        s = self._s(context)
        x = self._state_port.Eval(context)
        tau = self._tau_port.Eval(context)
        if not math.isfinite(x.sum() + tau.sum()):
            return  # keep the last estimate; nothing sound can be integrated
        v = x[NUM_DOF:]
        model = self._model
        model.SetStateVector(x)
        M = model.MassMatrix()
        M_prev = s[21:21 + NUM_DOF * NUM_DOF].reshape(NUM_DOF, NUM_DOF)
        arm = slice(NUM_BASE, NUM_DOF)
        p = (M @ v)[arm]
        Mdot_v = ((M - M_prev) @ v)[arm] / self._h
        r_prev = s[14:21]
        sigma = s[7:14] + self._h * (tau - model.Gravity()[arm] - model.Bias()[arm] + Mdot_v + r_prev)
        r = self._K_O * (p - s[0:7] - sigma)
        out = discrete_state.get_mutable_value(self._state_index)
        out[7:14] = sigma
        out[14:21] = r
        out[21:] = M.ravel()

    def _calc_wrench(self, context, value):
        x = self._state_port.Eval(context)
        r = self._s(context)[14:21]
        out = np.zeros(9)
        if np.all(np.isfinite(x)):
            self._model.SetStateVector(x)
            J = self._model.WholeBodyJacobian()
            J_r = J[:, NUM_BASE:]
            F = np.linalg.solve(J_r @ J_r.T + self._lambda2 * np.eye(6), J_r @ r)
            out[:6] = F
            out[6:] = J[:, :NUM_BASE].T @ F
        value.set_value(out)

    def _wrench(self, context) -> np.ndarray:
        return self._wrench_cache.Eval(context)

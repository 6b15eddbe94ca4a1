"""External joint torques and end-effector wrench from a generalized-momentum observer."""

from dataclasses import dataclass, field
import math

from numba import njit
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from moca_drake.robot.controller_model import _B, _G, _J, _M, _Q, _V, NUM_TERMS, CalcModelTerms, ModelTerms, ModelTermsAt
from moca_drake.robot.robot_model import NUM_ARM, NUM_BASE, NUM_DOF, RobotModel


# Layout of the state.
_P0 = slice(0, NUM_ARM)  # p_r(0)
_SIGMA = slice(NUM_ARM, 2 * NUM_ARM)  # σ
_R = slice(2 * NUM_ARM, 3 * NUM_ARM)  # the residual r = τ̂_ext
_MPREV = slice(3 * NUM_ARM, 3 * NUM_ARM + NUM_DOF * NUM_DOF)  # M of the last tick, row-major
_W = slice(_MPREV.stop, _MPREV.stop + NUM_ARM)  # the integrand of the last tick
_SIGMA_START, _R_START, _MPREV_START, _W_START = _SIGMA.start, _R.start, _MPREV.start, _W.start
# Offsets in the model_terms vector (controller_model.py).
_T_Q, _T_V, _T_M, _T_G, _T_B, _T_J = _Q.start, _V.start, _M.start, _G.start, _B.start, _J.start


@dataclass
class ExternalTorqueObserverConfig:
    # Update period (s).
    period: float = 1e-3
    # Observer gains K_O (1/s): each residual is τ_ext through a first-order low-pass of this bandwidth.
    gains: list[float] = field(default_factory=lambda: [50.0] * 7)
    # Damping λ of the least-squares wrench estimate F = (J Jᵀ + λ² I)⁻¹ J τ̂.
    wrench_damping: float = 1e-3


@njit(cache=True)
def _observer_step(s, M, g, b, v, q, tau, h, K_O, out):
    """One tick of the observer (see ExternalTorqueObserver) from the state s into out (a copy of
    s on entry); a non-finite state or torque leaves out unchanged (the last estimate is kept)."""
    if not math.isfinite(v.dot(v) + q.dot(q) + tau.dot(tau)):
        return
    n = v.shape[0]
    for i in range(NUM_ARM):
        row = NUM_BASE + i
        p = 0.0
        Mdot_v = 0.0
        for j in range(n):
            p += M[row, j] * v[j]
            Mdot_v += (M[row, j] - s[_MPREV_START + row * n + j]) * v[j]
        sigma = s[_SIGMA_START + i] + h * s[_W_START + i]
        r = K_O[i] * (p - s[i] - sigma)
        out[_SIGMA_START + i] = sigma
        out[_R_START + i] = r
        out[_W_START + i] = tau[i] - g[row] - b[row] + Mdot_v / h + r
    out[_MPREV_START:_MPREV_START + n * n] = M.ravel()


@njit(cache=True)
def _observer_tick(s, terms, tau, h, K_O):
    """_observer_step in place on the state s, its terms read off a model_terms vector."""
    n = NUM_DOF
    _observer_step(s, terms[_T_M:_T_M + n * n].reshape(n, n), terms[_T_G:_T_G + n], terms[_T_B:_T_B + n],
                   terms[_T_V:_T_V + n], terms[_T_Q:_T_Q + n], tau, h, K_O, s)


@njit(cache=True)
def _wrench_from_terms(terms, r, lambda2, out):
    """_wrench_estimate with J_w read off a model_terms vector."""
    _wrench_estimate(terms[_T_J:_T_J + 6 * NUM_DOF].reshape(6, NUM_DOF), r, lambda2, out)


@njit(cache=True)
def _wrench_estimate(J, r, lambda2, out):
    """out = (F̂ (6), J_mᵀ F̂ (3)), F̂ = (J_r J_rᵀ + λ² I)⁻¹ J_r r; zero for a non-finite J."""
    if not math.isfinite(J.ravel().dot(J.ravel())):
        return
    J_r = np.ascontiguousarray(J[:, NUM_BASE:])
    F = np.linalg.solve(J_r @ J_r.T + lambda2 * np.eye(6), J_r @ r)
    out[:6] = F
    for i in range(NUM_BASE):  # J_mᵀ F̂ (J_m: the base's columns)
        acc = 0.0
        for k in range(6):
            acc += J[k, i] * F[k]
        out[6 + i] = acc


class ExternalTorqueObserver(LeafSystem):
    """Momentum-based residual (De Luca & Mattone 2005; Haddadin et al., T-RO 2017) emulating the
    Panda's external-torque estimate τ̂_ext (libfranka's ``tau_ext_hat_filtered``).

    For the arm rows of the 10-DoF model, p_r = (M(q) q̇)_r and ṗ_r = τ_r - g_r - (C q̇)_r + (Ṁ q̇)_r
    + τ_ext,r, so the residual

        r = K_O [ p_r(t) - p_r(0) - ∫ (τ_r - g_r - (C q̇)_r + (Ṁ q̇)_r + r) dt ]

    obeys ṙ = K_O (τ_ext,r - r). Discretised at the period h with explicit Euler, the integrand of
    tick k evaluated at the state of tick k and with the torque commanded for [t_k, t_k+1]:
    σ_n = σ_n-1 + h w_n-1, r_n = K_O (p_n - p_0 - σ_n), w_n = τ_n - g_n - (C q̇)_n + (Ṁ q̇)_n + r_n,
    with Ṁ q̇ ≈ (M_n - M_n-1) q̇_n / h.
    Counting the base's measured velocity in p_r and C q̇ keeps the base's motion from showing as an
    external torque (up to its acceleration coupling, which is in ṗ_r). The wrench at the TCP, in the
    world frame, is the damped least-squares F̂ = (J_r J_rᵀ + λ²I)⁻¹ J_r τ̂ with J_r = W J_r the arm's
    world-frame Jacobian; the base's external torque for the admittance's τ_ext,v (Eq. 5-6) is
    J_mᵀ F̂, the wrench as the whole body feels it. M, g, C q̇ and J come from ``model_terms`` (the
    ControllerModel's evaluation of the measured state) when it is connected, else from the
    observer's own model.

    .. pydrake_system::

        name: ExternalTorqueObserver
        input_ports:
        - robot_state
        - arm_torque_measured
        - model_terms (optional)
        output_ports:
        - external_torque_estimated
        - ee_wrench_estimated
        - base_external_torque_estimated

    ``arm_torque_measured`` is the torque the arm's actuators apply during the coming step (the
    command sent to the arm, within its effort limits: the Panda's joint-torque sensing). ``ee_wrench_estimated`` is [f; τ] in the world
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
        self._terms_port = self.DeclareVectorInputPort("model_terms", NUM_TERMS)
        # State: p_0 (7), σ (7), r (7), M_prev (100), w (7, the integrand of the last tick).
        self._n = 4 * NUM_ARM + NUM_DOF * NUM_DOF
        self._state_index = self.DeclareDiscreteState(self._n)
        # τ̂_ext = r again in a group of its own, the output as it is (a state output port: the
        # collision reflex reads it every tick with no Python call).
        self._r_index = self.DeclareDiscreteState(NUM_ARM)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        self._tau_out = self.DeclareStateOutputPort("external_torque_estimated", self._r_index)
        # The wrench is computed when asked for (the admittance reads it at 300 Hz), from the residual
        # and the Jacobian at the measured state; Drake caches it until either changes.
        self._wrench_cache = self.DeclareCacheEntry(
            "wrench_and_base_torque",
            ValueProducer(allocate=lambda: AbstractValue.Make(np.zeros(9)), calc=self._calc_wrench),
            {self.discrete_state_ticket(self._state_index), self._state_port.ticket(), self._terms_port.ticket()})
        deps = {self.cache_entry_ticket(self._wrench_cache.cache_index())}
        self._wrench_out = self.DeclareVectorOutputPort(
            "ee_wrench_estimated", 6, lambda c, o: o.SetFromVector(self._wrench(c)[:6]), deps)
        self._base_out = self.DeclareVectorOutputPort(
            "base_external_torque_estimated", 3, lambda c, o: o.SetFromVector(self._wrench(c)[6:]), deps)

    def get_robot_state_input_port(self):
        return self._state_port

    def get_arm_torque_measured_input_port(self):
        return self._tau_port

    def get_model_terms_input_port(self):
        return self._terms_port

    def get_external_torque_estimated_output_port(self):
        return self._tau_out

    def get_ee_wrench_estimated_output_port(self):
        return self._wrench_out

    def get_base_external_torque_estimated_output_port(self):
        return self._base_out

    def _s(self, context):
        return context.get_discrete_state(self._state_index).value()

    def _terms(self, context) -> ModelTerms:
        if self._terms_port.HasValue(context):
            return ModelTerms(self._terms_port.Eval(context), self._model)
        return ModelTermsAt(self._model, self._state_port.Eval(context))

    def _initialize(self, context, discrete_state):
        terms = self._terms(context)
        out = np.zeros(self._n)
        v = terms.v
        if math.isfinite(v.dot(v) + terms.q.dot(terms.q)):
            M = terms.MassMatrix()
            out[_P0] = (M @ v)[NUM_BASE:]
            out[_MPREV] = M.ravel()
        discrete_state.set_value(self._state_index, out)
        discrete_state.set_value(self._r_index, out[_R])

    def _terms_vector(self, context) -> np.ndarray:
        if self._terms_port.HasValue(context):
            return self._terms_port.Eval(context)
        terms = np.empty(NUM_TERMS)
        CalcModelTerms(self._model, self._state_port.Eval(context), terms)
        return terms

    def _update(self, context, discrete_state):
        # Drake hands the update the current state to modify: stepped in place (each entry is read
        # before its own is written).
        s = discrete_state.get_mutable_value(self._state_index)
        _observer_tick(s, self._terms_vector(context), self._tau_port.Eval(context), self._h, self._K_O)
        discrete_state.get_mutable_value(self._r_index)[:] = s[_R]

    def _calc_wrench(self, context, value):
        out = value.get_mutable_value()
        out[:] = 0.0
        _wrench_from_terms(self._terms_vector(context), self._s(context)[_R], self._lambda2, out)

    def _wrench(self, context) -> np.ndarray:
        return self._wrench_cache.Eval(context)

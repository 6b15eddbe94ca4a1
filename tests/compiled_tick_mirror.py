"""The Python mirror of the Cartesian impedance controllers' compiled tick: the same steps as the
law the package runs (moca_drake.robot.impedance_law), from the package's own functions, to hold
the compiled path to the step-by-step one. It is not independent of the package: the oracle
from the equations alone is tests/impedance_reference.py. Each function takes the controller (a
WholeBodyImpedanceController or an ArmImpedanceController) as ``self`` and reads its settings;
the model is a RobotModel set to the state (the MultibodyPlant's queries, step by step) or a
ModelTerms. tests/test_compiled_model.py holds the compiled tick to ``reference_update``;
tests/test_impedance_math.py holds ``law`` to Eq. (10)-(11) assembled independently.
"""

import math

import numpy as np

from moca_drake.robot.arm_impedance import ArmImpedanceController
from moca_drake.robot.controller_model import ModelTerms, ModelTermsAt
from moca_drake.robot.impedance import (MIN_EIGENVALUE, clamp_stiffness, dynamics_terms, impedance_tick, limit_speeds,
                                        quaternion_conjugate_product)
from moca_drake.robot.impedance_law import (_DAMP, _FAULT, _K, _LAMBDA, _MINV, _SPEED, _TAU_ARM, _TAU_BASE, _TAU_D,
                                            _TICK, _at_rest, _limit_torque, _rate_limited, _references_valid)
from moca_drake.robot.robot_model import NUM_ARM, NUM_BASE, NUM_DOF


def law(self, q, v, model, p_D, q_D, V_d, A_d, K, posture, g_r, cache=None):
    """The controller's law: (τ_r with gravity, the base virtual torque) at the model's state, for
    the desired pose (p_D, q_D as w, x, y, z), twist, acceleration, stiffness K (6 x 6) and posture;
    ``cache`` (refresh, s, out) holds the dynamics terms as the tick does (None: afresh)."""
    if isinstance(self, ArmImpedanceController):
        return arm_law(self, q, v, model, p_D, q_D, V_d, A_d, K, posture, g_r, cache)
    return whole_body_law(self, q, v, model, p_D, q_D, V_d, A_d, K, posture, g_r, cache)


def model_terms(self, context):
    """The model terms the tick reads: the ControllerModel's if connected, else its own model's."""
    if self._terms_port.HasValue(context):
        return ModelTerms(self._terms_port.Eval(context), self._model)
    return ModelTermsAt(self._model, self._state_port.Eval(context))


def reference_update(self, context):
    """The controller's next state from its state and inputs in ``context``, as its periodic update
    computes it, by the reference tick."""
    s = context.get_discrete_state_vector().CopyToVector()
    if _at_rest(s) and self._idle(context):
        return s
    out = s.copy()
    reference_tick(self, context, s, out)
    return out


def coriolis_times(self, u: np.ndarray, model=None) -> np.ndarray:
    """C u with C = diag(D_adm, C_r) (coupled) or C_r (decoupled), at the model's state."""
    model = model or self._model
    if self._coupled:
        return np.concatenate([self._d_adm * u[:NUM_BASE], model.ArmCoriolisTimes(u[NUM_BASE:])])
    return model.ArmCoriolisTimes(u)


def cartesian_coriolis_feedforward(self, J, V_d, Lambda, Minv_JT, model=None) -> np.ndarray:
    """μ ẋ_d of Eq. (9)-(10) at the model's state: μ ẋ_d = Λ (J M⁻¹ C u - J̇ u), u = J̄ ẋ_d.
    With a ModelTerms (the 1 kHz path) in one compiled call; with a RobotModel from the plant's
    queries (the reference the tests hold the compiled call to)."""
    model = model or self._model
    if isinstance(model, ModelTerms):
        return model.CartesianCoriolisFeedforward(J, V_d, Lambda, Minv_JT, self._d_adm)
    u = Minv_JT @ (Lambda @ V_d)
    Cu = coriolis_times(self, u, model)
    u_full = u if self._coupled else np.concatenate([np.zeros(NUM_BASE), u])
    return Lambda @ (Minv_JT.T @ Cu - model.WholeBodyJacobianDotTimes(u_full, J_now=self._J_w))


def nullspace_leak(self, J, qd, Lambda, Minv_JT, model=None) -> np.ndarray:
    """Λ (J M⁻¹ C - J̇)(I - J̄ J) q̇ at the model's state (the compensation of
    ``nullspace_compensation``), from the plant's queries as CartesianCoriolisFeedforward."""
    model = model or self._model
    u = qd - Minv_JT @ (Lambda @ (J @ qd))
    Cu = coriolis_times(self, u, model)
    u_full = u if self._coupled else np.concatenate([np.zeros(NUM_BASE), u])
    return Lambda @ (Minv_JT.T @ Cu - model.WholeBodyJacobianDotTimes(u_full, J_now=self._J_w))


def whole_body_law(self, q, v, model, p_WD, q_WD, V_d, A_d, K, posture, g_r, cache=None):
    J_w = self._J_w = model.WholeBodyJacobian()
    p_WE, q_WE = model.EndEffectorPositionQuaternion()
    if self._coupled:
        J, qd, q_now, q_d0 = J_w, v, q, posture
    else:
        J, qd, q_now, q_d0 = np.ascontiguousarray(J_w[:, NUM_BASE:]), v[NUM_BASE:], q[NUM_BASE:], posture[NUM_BASE:]
    if self._coupled:  # M⁻¹ = diag(M_adm⁻¹, M_r⁻¹): the arm block is set below
        M_inv = np.zeros((NUM_DOF, NUM_DOF))
        M_inv[:NUM_BASE, :NUM_BASE] = np.diag(1.0 / self._m_adm)
    else:
        M_inv = np.zeros((NUM_ARM, NUM_ARM))
    M_r_inv, Lambda, D = held_dynamics(self, cache, lambda: dynamics_terms(
        np.ascontiguousarray(model.MassMatrix()[NUM_BASE:, NUM_BASE:]), J, M_inv, K, self._zeta, MIN_EIGENVALUE))
    M_inv[-NUM_ARM:, -NUM_ARM:] = M_r_inv
    feedforward = np.zeros(6)
    if V_d.dot(V_d) > 0.0:
        feedforward = cartesian_coriolis_feedforward(self, J, V_d, Lambda, M_inv @ J.T, model)
    if self._compensate:
        feedforward = feedforward + nullspace_leak(self, J, qd, Lambda, M_inv @ J.T, model)
    tau = np.empty(J.shape[1])
    # The actual TCP twist J_w q̇ includes the base's motion in both modes.
    impedance_tick(J, M_inv, K, Lambda, D, p_WE, q_WE, p_WD, np.asarray(q_WD, float), self._angle_axis,
                   self._max_position_error, self._max_orientation_error, J_w, v, V_d, A_d, feedforward, qd,
                   q_now, q_d0, self._Kn, self._Dn, tau)
    if self._coupled:
        return g_r + tau[NUM_BASE:], tau[:NUM_BASE]
    return g_r + tau, np.zeros(NUM_BASE)


def arm_law(self, q, v, model, p_RD, q_RD, V_d, A_d, K, posture, g_r, cache=None):
    R_WR = model.ArmBaseRotation()
    J_W = model.WholeBodyJacobian()[:, NUM_BASE:]
    J = np.empty((6, NUM_ARM))
    J[:3] = R_WR.T @ J_W[:3]
    J[3:] = R_WR.T @ J_W[3:]
    M_inv = np.zeros((NUM_ARM, NUM_ARM))  # set from the held M_r⁻¹ below
    M_r_inv, Lambda, D = held_dynamics(self, cache, lambda: dynamics_terms(
        np.ascontiguousarray(model.MassMatrix()[NUM_BASE:, NUM_BASE:]), J, M_inv, K, self._zeta, MIN_EIGENVALUE))
    M_inv[:] = M_r_inv
    p_WE, q_WE = model.EndEffectorPositionQuaternion()
    p_RE = R_WR.T @ (p_WE - model.ArmBasePosition())
    q_RE = quaternion_conjugate_product(model.ArmBaseQuaternion(), q_WE)
    qd = v[NUM_BASE:]
    feedforward = np.zeros(6)
    if V_d.dot(V_d) > 0.0:
        # μ ẋ_d = Λ (J M⁻¹ C u - J̇ u), u = J̄ ẋ_d, with the arm's own J̇ (base held still),
        # rotated into ΣR.
        Minv_JT = M_inv @ J.T
        v_arm = np.concatenate([np.zeros(NUM_BASE), qd])
        if isinstance(model, ModelTerms):  # the 1 kHz path: one compiled call
            feedforward = model.CartesianCoriolisFeedforward(J, V_d, Lambda, Minv_JT, np.zeros(NUM_BASE), v=v_arm, R=R_WR.T)
        else:
            u = Minv_JT @ (Lambda @ V_d)
            Cu = model.ArmCoriolisTimes(u)
            Jdot_u_W = model.WholeBodyJacobianDotTimes(np.concatenate([np.zeros(NUM_BASE), u]), v=v_arm)
            Jdot_u = np.concatenate([R_WR.T @ Jdot_u_W[:3], R_WR.T @ Jdot_u_W[3:]])
            feedforward = Lambda @ (Minv_JT.T @ Cu - Jdot_u)
    tau = np.empty(NUM_ARM)
    impedance_tick(J, M_inv, K, Lambda, D, p_RE, q_RE, p_RD, np.asarray(q_RD, float), self._angle_axis,
                   self._max_position_error, self._max_orientation_error, J, qd, V_d, A_d, feedforward, qd,
                   q[NUM_BASE:], posture, self._Kn, self._Dn, tau)
    return g_r + tau, np.zeros(NUM_BASE)


def target_stiffness(self, K_des):
    """The clamped desired stiffness."""
    return clamp_stiffness(K_des.reshape(6, 6), self._limits).ravel()


def held_dynamics(self, cache, compute):
    """(M_r⁻¹, Λ, D_d): from ``compute()`` when ``cache`` is None or asks for a refresh (then
    stored in the state), else the values held in the state (see dynamics_update_ticks)."""
    if cache is None:
        return compute()
    refresh, s, out = cache
    if refresh:
        M_r_inv, Lambda, D = compute()
        out[_MINV] = M_r_inv.ravel()
        out[_LAMBDA] = Lambda.ravel()
        out[_DAMP] = D.ravel()
        return M_r_inv, Lambda, D
    return s[_MINV].reshape(NUM_ARM, NUM_ARM), s[_LAMBDA].reshape(6, 6), s[_DAMP].reshape(6, 6)


def reference_tick(self, context, s, out):
    """The tick from the controller's own model (no ControllerModel connected), step by step in
    Python with the subclass's ``_control``: the reference the compiled tick is tested against."""
    model = model_terms(self, context)
    q, v = model.q, model.v
    if not math.isfinite(q.dot(q) + v.dot(v)):  # NaN/Inf anywhere (a dot product is cheaper than sum())
        # Nothing can be computed from a broken measurement: hold the last command.
        out[_FAULT] = 1.0
        return
    g_r = model.Gravity()[NUM_BASE:]
    fault, safe = 1.0, True  # safe: command gravity plus joint damping
    idle = self._enabled_port.HasValue(context) and not self._enabled_port.Eval(context)[0] >= 0.5
    stop = self._stop_port.HasValue(context) and not self._stop_port.Eval(context)[0] < 0.5
    tick = int(s[_TICK])
    out[_TICK] = 0.0  # stopped, idle or faulty ticks: the next good tick recomputes the dynamics terms
    if stop:
        fault = 0.0  # stopped on request (collision reflex), not an input fault
    elif idle:
        tau_r, tau_base, fault, safe = g_r, np.zeros(NUM_BASE), 0.0, False
    elif _references_valid(pose := self._pose_port.Eval(context), K_des := self._stiffness_port.Eval(context),
                           V_d := self._twist_port.Eval(context), A_d := self._accel_port.Eval(context),
                           posture := self._posture_port.Eval(context)):
        K = out[_K]
        _rate_limited(s[_K], target_stiffness(self, K_des), self._dK_max, K)
        tau_r, tau_base = law(self, 
            q, v, model, pose[:3], pose[3:], V_d, A_d, K.reshape(6, 6), posture, g_r, (tick == 0, s, out))
        if math.isfinite(tau_r.dot(tau_r) + tau_base.dot(tau_base)):
            fault, safe = 0.0, False
            out[_TICK] = (tick + 1) % self._dynamics_ticks
    if safe:
        tau_r = g_r - self._safe_damping * v[NUM_BASE:]
        tau_base = np.zeros(NUM_BASE)
    elif not idle:
        M = model.MassMatrix()
        tau_r = np.array(tau_r, float)
        if limit_speeds(tau_r, g_r, np.ascontiguousarray(v[NUM_BASE:]), np.ascontiguousarray(np.diag(M)[NUM_BASE:]),
                        np.ascontiguousarray(model.WholeBodyJacobian()[:3, NUM_BASE:]), self._speed_limits):
            out[_SPEED] = s[_SPEED] + 1.0
    _limit_torque(tau_r, g_r, s[_TAU_D], self._dtau_max, self._tau_max, out[_TAU_D], out[_TAU_ARM])
    out[_TAU_BASE] = tau_base
    out[_FAULT] = fault

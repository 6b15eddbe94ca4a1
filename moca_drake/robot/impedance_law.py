"""The Cartesian impedance controllers' compiled tick (numba): the control laws of the whole-body
(Eq. 7-15), decoupled and arm controllers on the model terms of moca_drake.robot.controller_model,
the limits on the commanded torque, and the controller state's layout (CartesianImpedanceBase
holds that state; the mathematics is moca_drake.robot.impedance's).
"""


import math

from numba import njit
import numpy as np

from moca_drake.robot.chain_kernels import _cartesian_coriolis_feedforward, _coriolis_wrench
from moca_drake.robot.impedance import (
    dynamics_terms,
    impedance_tick,
    limit_speeds,
    quaternion_conjugate_product,
)
from moca_drake.robot.controller_model import (T_G as _T_G, T_J as _T_J, T_M as _T_M, T_P_WE as _T_P_WE,
                                             T_P_WR as _T_P_WR, T_Q as _T_Q, T_Q_WE as _T_Q_WE, T_Q_WR as _T_Q_WR,
                                             T_R_WR as _T_R_WR, T_V as _T_V)
from moca_drake.robot.robot_model import NUM_ARM, NUM_BASE, NUM_DOF


# Layout of the discrete state.
_TAU_D = slice(0, NUM_ARM)  # commanded arm torque without gravity, τ_d (rate-limited)
_TAU_ARM = slice(NUM_ARM, 2 * NUM_ARM)  # commanded arm torque τ_r = g_r + τ_d (saturated)
_TAU_BASE = slice(2 * NUM_ARM, 2 * NUM_ARM + NUM_BASE)  # base virtual torque
_K = slice(2 * NUM_ARM + NUM_BASE, 2 * NUM_ARM + NUM_BASE + 36)  # applied stiffness, row-major
_FAULT = 2 * NUM_ARM + NUM_BASE + 36
_TICK = _FAULT + 1  # ticks since the dynamics terms were computed (modulo dynamics_update_ticks)
_MINV = slice(_TICK + 1, _TICK + 1 + NUM_ARM * NUM_ARM)  # held M_r⁻¹, row-major
_LAMBDA = slice(_MINV.stop, _MINV.stop + 36)  # held Λ
_DAMP = slice(_LAMBDA.stop, _LAMBDA.stop + 36)  # held D_d
_SPEED = _DAMP.stop  # ticks on which a speed limit acted (ImpedanceLimits.joint_velocity_limits, tcp_speed_limit)
_STATE_SIZE = _SPEED + 1
_K_START, _MINV_START, _LAMBDA_START, _DAMP_START = _K.start, _MINV.start, _LAMBDA.start, _DAMP.start


@njit(cache=True)
def _references_valid(pose, K_des, V_d, A_d, posture) -> bool:
    """No NaN or Inf in any reference, and the desired orientation is a quaternion (norm > 1e-9).
    (A sum of squares is non-finite also for an entry beyond 1e150, no reference a robot can follow.)"""
    total = pose.dot(pose) + K_des.dot(K_des) + V_d.dot(V_d) + A_d.dot(A_d) + posture.dot(posture)
    return math.isfinite(total) and pose[3:].dot(pose[3:]) > 1e-18


@njit(cache=True)
def _rate_limited(current, target, max_step, out):
    """out = current + clip(target - current, -max_step, max_step), elementwise."""
    for i in range(current.shape[0]):
        out[i] = current[i] + min(max(target[i] - current[i], -max_step), max_step)


@njit(cache=True)
def _limit_torque(tau_r, g_r, tau_d_prev, max_step, tau_max, tau_d_out, tau_out):
    """τ_d = τ_r - g_r moved from τ_d_prev by at most max_step; τ_out = g_r + τ_d saturated at ±τ_max."""
    _rate_limited(tau_d_prev, tau_r - g_r, max_step, tau_d_out)
    for i in range(tau_out.shape[0]):
        tau_out[i] = min(max(g_r[i] + tau_d_out[i], -tau_max[i]), tau_max[i])


@njit(cache=True)
def _at_rest(s) -> bool:
    """The memory of a controller at rest: no fault, the dynamics terms due, τ_d and the base
    torque zero. An idle controller at rest may skip its update (CartesianImpedanceBase._update):
    its tick would change nothing that a later tick reads (the held dynamics are recomputed on the
    first tick after idle)."""
    if s[_FAULT] != 0.0 or s[_TICK] != 0.0:
        return False
    for i in range(NUM_ARM):
        if s[i] != 0.0:  # τ_d
            return False
    for i in range(2 * NUM_ARM, 2 * NUM_ARM + NUM_BASE):
        if s[i] != 0.0:  # base torque
            return False
    return True


# The control laws of the subclasses, for the compiled tick.
LAW_WHOLE_BODY, LAW_DECOUPLED, LAW_ARM = 0, 1, 2
# Added to a law's id: its null-space compensation on (WholeBodyImpedanceConfig.nullspace_compensation).
LAW_COMPENSATED = 8


@njit(cache=True)
def _law(law, terms, chain, p_D, q_D, V_d, A_d, K, posture, refresh, s, out, zeta, angle_axis, max_position_error,
         max_orientation_error, K_n, D_n, m_adm, d_adm, min_eigenvalue, tau_base):
    """The subclasses' control laws (WholeBodyImpedanceController._control, ArmImpedanceController.
    _control) on the compiled path: returns τ_r (with gravity) and writes the base virtual torque
    into tau_base; the held dynamics terms are recomputed when ``refresh`` and stored in ``out``."""
    P, parent, kind, frames, frame_body = chain
    compensate = law >= LAW_COMPENSATED
    law = law % LAW_COMPENSATED
    n, a = NUM_DOF, NUM_BASE
    q = terms[_T_Q:_T_Q + n]
    v = terms[_T_V:_T_V + n]
    g_r = terms[_T_G + a:_T_G + n]
    J_w = terms[_T_J:_T_J + 6 * n].reshape(6, n)
    p_WE = terms[_T_P_WE:_T_P_WE + 3]
    q_WE = terms[_T_Q_WE:_T_Q_WE + 4]
    M_r = np.ascontiguousarray(terms[_T_M:_T_M + n * n].reshape(n, n)[a:, a:])
    R = np.eye(3)
    if law == LAW_WHOLE_BODY:
        J = np.ascontiguousarray(J_w)
        qd, q_now, q_d0, p_E, q_E = v, q, posture, p_WE, q_WE
        M_inv = np.zeros((n, n))
        for i in range(a):
            M_inv[i, i] = 1.0 / m_adm[i]
        v_jdot = v
    elif law == LAW_DECOUPLED:
        J = np.ascontiguousarray(J_w[:, a:])
        qd, q_now, q_d0, p_E, q_E = v[a:], q[a:], posture[a:], p_WE, q_WE
        M_inv = np.zeros((NUM_ARM, NUM_ARM))
        v_jdot = v
    else:
        R_WR = terms[_T_R_WR:_T_R_WR + 9].reshape(3, 3)
        R = np.ascontiguousarray(R_WR.T)
        J = np.empty((6, NUM_ARM))
        J[:3] = R @ np.ascontiguousarray(J_w[:3, a:])
        J[3:] = R @ np.ascontiguousarray(J_w[3:, a:])
        p_E = R @ (p_WE - terms[_T_P_WR:_T_P_WR + 3])
        q_E = quaternion_conjugate_product(terms[_T_Q_WR:_T_Q_WR + 4], q_WE)
        qd, q_now, q_d0 = v[a:], q[a:], posture
        M_inv = np.zeros((NUM_ARM, NUM_ARM))
        v_jdot = np.zeros(n)
        v_jdot[a:] = v[a:]
    m = J.shape[1]
    if refresh:
        M_r_inv, Lambda, D = dynamics_terms(M_r, J, M_inv, K, zeta, min_eigenvalue)
        out[_MINV_START:_MINV_START + NUM_ARM * NUM_ARM] = M_r_inv.ravel()
        out[_LAMBDA_START:_LAMBDA_START + 36] = Lambda.ravel()
        out[_DAMP_START:_DAMP_START + 36] = D.ravel()
    else:
        M_r_inv = s[_MINV_START:_MINV_START + NUM_ARM * NUM_ARM].copy().reshape(NUM_ARM, NUM_ARM)
        Lambda = s[_LAMBDA_START:_LAMBDA_START + 36].copy().reshape(6, 6)
        D = s[_DAMP_START:_DAMP_START + 36].copy().reshape(6, 6)
        M_inv[m - NUM_ARM:, m - NUM_ARM:] = M_r_inv
    feedforward = np.zeros(6)
    moving = V_d.dot(V_d) > 0.0
    Minv_JT = np.ascontiguousarray(M_inv @ J.T) if moving or compensate else np.empty((0, 0))
    if moving:
        _cartesian_coriolis_feedforward(P, parent, kind, frames, frame_body, q, v_jdot, J, V_d, Lambda,
                                        Minv_JT, d_adm, R, feedforward)
    if compensate:
        # + Λ (J M⁻¹ C - J̇)(I - J̄ J) q̇: what the null-space motion puts into the task space.
        u = qd - Minv_JT @ (Lambda @ (J @ qd))
        leak = np.empty(6)
        _coriolis_wrench(P, parent, kind, frames, frame_body, q, v_jdot, J, np.ascontiguousarray(u), Lambda, Minv_JT,
                         d_adm, R, leak)
        feedforward += leak
    tau = np.empty(m)
    J_twist, v_twist = (J_w, v) if law != LAW_ARM else (J, qd)
    impedance_tick(J, M_inv, K, Lambda, D, p_E, q_E, p_D, q_D, angle_axis, max_position_error,
                   max_orientation_error, np.ascontiguousarray(J_twist), v_twist, V_d, A_d, feedforward, qd,
                   q_now, q_d0, K_n, D_n, tau)
    if law == LAW_WHOLE_BODY:
        tau_base[:] = tau[:a]
        return g_r + tau[a:]
    tau_base[:] = 0.0
    return g_r + tau


@njit(cache=True)
def _speed_limits(terms, tau_r, g_r, speed_limits) -> bool:
    """limit_speeds on τ_r at the terms' state: the arm's joint speeds, its inertias M_ii and the
    TCP's translational Jacobian relative to the arm's base (the world-frame J_w's arm columns: the
    base's own motion is not the arm's to limit)."""
    n, a = NUM_DOF, NUM_BASE
    v_arm = np.ascontiguousarray(terms[_T_V + a:_T_V + n])
    M = terms[_T_M:_T_M + n * n].reshape(n, n)
    M_diag = np.empty(NUM_ARM)
    for i in range(NUM_ARM):
        M_diag[i] = M[a + i, a + i]
    J_tcp = np.ascontiguousarray(terms[_T_J:_T_J + 6 * n].reshape(6, n)[:3, a:])
    return limit_speeds(tau_r, g_r, v_arm, M_diag, J_tcp, speed_limits)


@njit(cache=True)
def _compiled_tick(law, terms, s, out, idle, stop, references, pose, K_target, V_d, A_d, posture, chain, dK_max,
                   dtau_max, tau_max, safe_damping, dynamics_ticks, zeta, angle_axis, max_position_error,
                   max_orientation_error, K_n, D_n, m_adm, d_adm, min_eigenvalue, speed_limits):
    """CartesianImpedanceBase's tick on the compiled path (see _calc_tick): out (a copy of the
    state s on entry) receives the command and the next memory."""
    q = terms[_T_Q:_T_Q + NUM_DOF]
    v = terms[_T_V:_T_V + NUM_DOF]
    if not math.isfinite(q.dot(q) + v.dot(v)):
        out[_FAULT] = 1.0
        return
    g_r = terms[_T_G + NUM_BASE:_T_G + NUM_DOF].copy()
    fault, safe = 1.0, True
    tick = int(s[_TICK])
    out[_TICK] = 0.0
    tau_base = np.zeros(NUM_BASE)
    tau_r = g_r
    if stop:
        fault = 0.0
    elif idle:
        fault, safe = 0.0, False
    elif references:
        K = out[_K_START:_K_START + 36]
        _rate_limited(s[_K_START:_K_START + 36], K_target, dK_max, K)
        tau_r = _law(law, terms, chain, pose[:3], pose[3:], V_d, A_d, K.copy().reshape(6, 6), posture, tick == 0, s,
                     out, zeta, angle_axis, max_position_error, max_orientation_error, K_n, D_n, m_adm, d_adm,
                     min_eigenvalue, tau_base)
        if math.isfinite(tau_r.dot(tau_r) + tau_base.dot(tau_base)):
            fault, safe = 0.0, False
            out[_TICK] = (tick + 1) % dynamics_ticks
    if safe:
        tau_r = g_r - safe_damping * v[NUM_BASE:]
        tau_base[:] = 0.0
    elif not idle and _speed_limits(terms, tau_r, g_r, speed_limits):
        out[_SPEED] = s[_SPEED] + 1.0
    _limit_torque(tau_r, g_r, s[_TAU_D], dtau_max, tau_max, out[_TAU_D], out[_TAU_ARM])
    out[_TAU_BASE] = tau_base
    out[_FAULT] = fault


@njit(cache=True)
def _compiled_tick_refs(law, terms, s, out, refs, stop, chain, dK_max, dtau_max, tau_max, safe_damping,
                        dynamics_ticks, zeta, angle_axis, max_position_error, max_orientation_error, K_n, D_n,
                        m_adm, d_adm, min_eigenvalue, speed_limits):
    """_compiled_tick with out set to s first and the references read off the ``references``
    cache entry's vector (CartesianImpedanceBase._calc_references)."""
    out[:] = s
    _compiled_tick(law, terms, s, out, refs[0] > 0.5, stop, refs[1] > 0.5, refs[2:9], refs[9:45], refs[45:51],
                   refs[51:57], refs[57:], chain, dK_max, dtau_max, tau_max, safe_damping, dynamics_ticks, zeta,
                   angle_axis, max_position_error, max_orientation_error, K_n, D_n, m_adm, d_adm, min_eigenvalue,
                   speed_limits)

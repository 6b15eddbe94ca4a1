"""The compiled recursive algorithms of moca_drake.robot.compiled_model (numba): the kinematics of the
controller plant's joint chain, the composite-rigid-body mass matrix, recursive Newton-Euler, the
TCP Jacobian and its derivative's product, in world coordinates with spatial vectors about the
world origin (Featherstone, "Rigid Body Dynamics Algorithms", Springer 2008). The parameter
layout: per joint, a row of ``P`` (``_ROW`` numbers at the offsets below).
"""

import math

from numba import njit
import numpy as np

from moca_drake.rotations import quaternion_into


_REVOLUTE, _PRISMATIC = 0, 1
# Per joint, a row of _P: R_PF (9, row-major), p_PF (3), axis in F (3), R_MB (9), p_MB (3), mass (1),
# centre of mass in B (3), rotational inertia about the centre of mass in B (9), the joint's
# reflected drive inertia (1: rotor_inertia × gear_ratio², 0 without a drive; on M's diagonal).
_R_PF, _P_PF, _AXIS, _R_MB, _P_MB, _MASS, _COM, _IC, _ARMATURE = 0, 9, 12, 15, 24, 27, 28, 31, 40
_ROW = 41


@njit(cache=True, inline="always")
def _cross(a, b, out):
    x = a[1] * b[2] - a[2] * b[1]
    y = a[2] * b[0] - a[0] * b[2]
    z = a[0] * b[1] - a[1] * b[0]
    out[0], out[1], out[2] = x, y, z


@njit(cache=True, inline="always")
def _matmul3(A, B, out):
    for i in range(3):
        for j in range(3):
            out[i, j] = A[i, 0] * B[0, j] + A[i, 1] * B[1, j] + A[i, 2] * B[2, j]


@njit(cache=True, inline="always")
def _matvec3(A, b, out):
    for i in range(3):
        out[i] = A[i, 0] * b[0] + A[i, 1] * b[1] + A[i, 2] * b[2]


@njit(cache=True, inline="always")
def _matvec6(A, b, out):
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += A[i, j] * b[j]
        out[i] = acc


@njit(cache=True, inline="always")
def _dot6(a, b):
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3] + a[4] * b[4] + a[5] * b[5]


@njit(cache=True)
def _rotation(axis, angle, out):
    """out = the rotation by ``angle`` about the unit ``axis`` (Rodrigues)."""
    s, c = math.sin(angle), math.cos(angle)
    t = 1.0 - c
    x, y, z = axis[0], axis[1], axis[2]
    out[0, 0] = c + t * x * x
    out[0, 1] = t * x * y - s * z
    out[0, 2] = t * x * z + s * y
    out[1, 0] = t * x * y + s * z
    out[1, 1] = c + t * y * y
    out[1, 2] = t * y * z - s * x
    out[2, 0] = t * x * z - s * y
    out[2, 1] = t * y * z + s * x
    out[2, 2] = c + t * z * z


@njit(cache=True)
def _cross_motion(V, S, out, tmp):
    """out = V ×ₘ S = [ω × s_ω; ω × s_v + v × s_ω] for motion vectors V = [ω; v], S = [s_ω; s_v]."""
    _cross(V[:3], S[:3], out[:3])
    _cross(V[:3], S[3:], out[3:])
    _cross(V[3:], S[:3], tmp)
    out[3] += tmp[0]
    out[4] += tmp[1]
    out[5] += tmp[2]


@njit(cache=True)
def _kinematics(P, parent, kind, q, R_WB, p_WB, S, I_O):
    """Poses of the joints' bodies (R_WB, p_WB), motion subspaces S (n x 6, [ω; v_O]) and spatial
    inertias about the world origin in world coordinates I_O (n x 6 x 6)."""
    n = q.shape[0]
    R_FM = np.empty((3, 3))
    R_WF = np.empty((3, 3))
    R_WM = np.empty((3, 3))
    R_tmp = np.empty((3, 3))
    p_WF = np.empty(3)
    p_WM = np.empty(3)
    a = np.empty(3)
    c = np.empty(3)
    tmp = np.empty(3)
    for k in range(n):
        row = P[k]
        R_PF = row[_R_PF:_R_PF + 9].reshape(3, 3)
        p_PF = row[_P_PF:_P_PF + 3]
        axis = row[_AXIS:_AXIS + 3]
        j = parent[k]
        if j < 0:
            R_WF[:] = R_PF
            p_WF[:] = p_PF
        else:
            _matmul3(R_WB[j], R_PF, R_WF)
            _matvec3(R_WB[j], p_PF, tmp)
            for i in range(3):
                p_WF[i] = p_WB[j, i] + tmp[i]
        _matvec3(R_WF, axis, a)
        if kind[k] == _REVOLUTE:
            _rotation(axis, q[k], R_FM)
            _matmul3(R_WF, R_FM, R_WM)
            p_WM[:] = p_WF
            S[k, :3] = a
            _cross(p_WF, a, tmp)
            S[k, 3:] = tmp
        else:
            R_WM[:] = R_WF
            for i in range(3):
                p_WM[i] = p_WF[i] + a[i] * q[k]
            S[k, :3] = 0.0
            S[k, 3:] = a
        _matmul3(R_WM, row[_R_MB:_R_MB + 9].reshape(3, 3), R_WB[k])
        _matvec3(R_WM, row[_P_MB:_P_MB + 3], tmp)
        for i in range(3):
            p_WB[k, i] = p_WM[i] + tmp[i]
        m = row[_MASS]
        _matvec3(R_WB[k], row[_COM:_COM + 3], tmp)
        for i in range(3):
            c[i] = p_WB[k, i] + tmp[i]
        # Ic_W = R Ic_B Rᵀ; I_O = [[Ic_W - m [c]×², m [c]×], [-m [c]×, m 1]].
        _matmul3(R_WB[k], row[_IC:_IC + 9].reshape(3, 3), R_tmp)
        I = I_O[k]
        R = R_WB[k]
        for r in range(3):
            for s in range(3):
                I[r, s] = R_tmp[r, 0] * R[s, 0] + R_tmp[r, 1] * R[s, 1] + R_tmp[r, 2] * R[s, 2]
        cc = c[0] * c[0] + c[1] * c[1] + c[2] * c[2]
        for r in range(3):
            for s in range(3):
                I[r, s] += m * ((cc if r == s else 0.0) - c[r] * c[s])  # -[c]×² = |c|² 1 - c cᵀ
                I[3 + r, 3 + s] = m if r == s else 0.0
        I[0, 3], I[0, 4], I[0, 5] = 0.0, -m * c[2], m * c[1]
        I[1, 3], I[1, 4], I[1, 5] = m * c[2], 0.0, -m * c[0]
        I[2, 3], I[2, 4], I[2, 5] = -m * c[1], m * c[0], 0.0
        for r in range(3):
            for s in range(3):
                I[3 + r, s] = I[s, 3 + r]


@njit(cache=True)
def _rnea(parent, S, I_O, w, a0, tau, V, A, F):
    """tau = the joint forces for velocities w, zero joint accelerations and the root's spatial
    acceleration a0 (gravity as [0; -g]): C(q, w)w + g when a0 = [0; -g], C(q, w)w when a0 = 0.
    V, A, F: n x 6 scratch."""
    n = w.shape[0]
    Sw = np.empty(6)
    tmp = np.empty(6)
    t3 = np.empty(3)
    h = np.empty(6)
    for k in range(n):
        j = parent[k]
        for i in range(6):
            Sw[i] = S[k, i] * w[k]
            V[k, i] = Sw[i] if j < 0 else V[j, i] + Sw[i]
            A[k, i] = a0[i] if j < 0 else A[j, i]
        _cross_motion(V[k], Sw, tmp, t3)
        for i in range(6):
            A[k, i] += tmp[i]
        _matvec6(I_O[k], V[k], h)
        _matvec6(I_O[k], A[k], F[k])
        # + V ×* h for the force vector h = [n; f]: [ω × n + v × f; ω × f].
        _cross(V[k, :3], h[:3], t3)
        F[k, 0] += t3[0]
        F[k, 1] += t3[1]
        F[k, 2] += t3[2]
        _cross(V[k, 3:], h[3:], t3)
        F[k, 0] += t3[0]
        F[k, 1] += t3[1]
        F[k, 2] += t3[2]
        _cross(V[k, :3], h[3:], t3)
        F[k, 3] += t3[0]
        F[k, 4] += t3[1]
        F[k, 5] += t3[2]
    for k in range(n - 1, -1, -1):
        tau[k] = _dot6(S[k], F[k])
        j = parent[k]
        if j >= 0:
            for i in range(6):
                F[j, i] += F[k, i]


@njit(cache=True)
def _mass_matrix(parent, S, I_O, M, Ic):
    """M by the composite-rigid-body algorithm; Ic: n x 6 x 6 scratch."""
    n = S.shape[0]
    Ic[:] = I_O
    for k in range(n - 1, -1, -1):
        if parent[k] >= 0:
            Ic[parent[k]] += Ic[k]
    F = np.empty(6)
    for k in range(n):
        _matvec6(Ic[k], S[k], F)
        M[k, k] = _dot6(S[k], F)
        j = parent[k]
        while j >= 0:
            M[k, j] = M[j, k] = _dot6(S[j], F)
            j = parent[j]


@njit(cache=True)
def _frame_pose(R_WB, p_WB, body, R_BF, p_BF, R_out, p_out):
    _matmul3(R_WB[body], R_BF, R_out)
    _matvec3(R_WB[body], p_BF, p_out)
    for i in range(3):
        p_out[i] += p_WB[body, i]


@njit(cache=True)
def _point_jacobian(parent, S, body, p, J):
    """J (6 x n, rows [v; ω]) of the point p (world) fixed on ``body``: zero for the joints that
    are not its ancestors."""
    J[:] = 0.0
    t3 = np.empty(3)
    k = body
    while k >= 0:
        _cross(S[k, :3], p, t3)
        for i in range(3):
            J[i, k] = S[k, 3 + i] + t3[i]
            J[3 + i, k] = S[k, i]
        k = parent[k]


@njit(cache=True)
def _terms_or_nan(P, parent, kind, frames, frame_body, a0, x, out):
    """_terms, or NaN everywhere if x is not finite (ControllerModel's output)."""
    if not math.isfinite(x.dot(x)):
        out[:] = np.nan
        return
    _terms(P, parent, kind, frames, frame_body, a0, x, out)


@njit(cache=True)
def _terms(P, parent, kind, frames, frame_body, a0, x, out):
    """The model_terms layout of moca_drake.robot.controller_model: q, v, M, g, C q̇, J_w, p_WE,
    q_WE, p_WR, R_WR, q_WR (frames[0]: the TCP, frames[1]: ΣR, each R (9) and p (3) in its body)."""
    n = P.shape[0]
    q, v = x[:n], x[n:]
    R_WB = np.empty((n, 3, 3))
    p_WB = np.empty((n, 3))
    S = np.empty((n, 6))
    I_O = np.empty((n, 6, 6))
    scratch = np.empty((n, 6, 6))
    V, A, F = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    _kinematics(P, parent, kind, q, R_WB, p_WB, S, I_O)
    out[:n] = q
    out[n:2 * n] = v
    i = 2 * n
    M = out[i:i + n * n].reshape(n, n)
    _mass_matrix(parent, S, I_O, M, scratch)
    for k in range(n):  # the drives' reflected inertia, as MultibodyPlant.CalcMassMatrix adds it
        M[k, k] += P[k, _ARMATURE]
    i += n * n
    _rnea(parent, S, I_O, np.zeros(n), a0, out[i:i + n], V, A, F)
    i += n
    _rnea(parent, S, I_O, v, np.zeros(6), out[i:i + n], V, A, F)
    i += n
    R = np.empty((3, 3))
    p = np.empty(3)
    _frame_pose(R_WB, p_WB, frame_body[0], frames[0, :9].reshape(3, 3), frames[0, 9:], R, p)
    _point_jacobian(parent, S, frame_body[0], p, out[i:i + 6 * n].reshape(6, n))
    i += 6 * n
    out[i:i + 3] = p
    quaternion_into(R, out[i + 3:i + 7])
    i += 7
    _frame_pose(R_WB, p_WB, frame_body[1], frames[1, :9].reshape(3, 3), frames[1, 9:], R, p)
    out[i:i + 3] = p
    out[i + 3:i + 12] = R.ravel()
    quaternion_into(R, out[i + 12:i + 16])


@njit(cache=True)
def _coriolis_times(P, parent, kind, q, w, u, out):
    """out = C(q, w)u = [b(w + u) - b(w - u)] / 4, b(w) = C(q, w)w."""
    n = q.shape[0]
    R_WB = np.empty((n, 3, 3))
    p_WB = np.empty((n, 3))
    S = np.empty((n, 6))
    I_O = np.empty((n, 6, 6))
    _kinematics(P, parent, kind, q, R_WB, p_WB, S, I_O)
    _coriolis_times_at(parent, S, I_O, w, u, out)


@njit(cache=True)
def _coriolis_times_at(parent, S, I_O, w, u, out):
    """_coriolis_times from the chain's kinematics at q (_kinematics' S and I_O)."""
    n = w.shape[0]
    V, A, F = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
    b_plus = np.empty(n)
    b_minus = np.empty(n)
    zero = np.zeros(6)
    _rnea(parent, S, I_O, w + u, zero, b_plus, V, A, F)
    _rnea(parent, S, I_O, w - u, zero, b_minus, V, A, F)
    for k in range(n):
        out[k] = 0.25 * (b_plus[k] - b_minus[k])


@njit(cache=True)
def _jacobian_dot_times(P, parent, kind, frames, frame_body, q, v, u, out):
    """out = J̇_w(q, v) u (6, [v; ω]) of the TCP (frames[0])."""
    n = q.shape[0]
    R_WB = np.empty((n, 3, 3))
    p_WB = np.empty((n, 3))
    S = np.empty((n, 6))
    I_O = np.empty((n, 6, 6))
    _kinematics(P, parent, kind, q, R_WB, p_WB, S, I_O)
    _jacobian_dot_times_at(parent, frames, frame_body, R_WB, p_WB, S, v, u, out)


@njit(cache=True)
def _jacobian_dot_times_at(parent, frames, frame_body, R_WB, p_WB, S, v, u, out):
    """_jacobian_dot_times from the chain's kinematics at q (_kinematics' R_WB, p_WB and S)."""
    n = v.shape[0]
    body = frame_body[0]
    R = np.empty((3, 3))
    p = np.empty(3)
    _frame_pose(R_WB, p_WB, body, frames[0, :9].reshape(3, 3), frames[0, 9:], R, p)
    V = np.zeros((n, 6))
    for k in range(n):
        j = parent[k]
        for i in range(6):
            V[k, i] = S[k, i] * v[k] + (V[j, i] if j >= 0 else 0.0)
    Su = np.zeros(6)  # J_O u, [ω; v_O]
    Sdot_u = np.zeros(6)  # J̇_O u
    tmp = np.empty(6)
    t3 = np.empty(3)
    k = body
    while k >= 0:
        j = parent[k]
        for i in range(6):
            Su[i] += S[k, i] * u[k]
        if j >= 0:
            _cross_motion(V[j], S[k], tmp, t3)
            for i in range(6):
                Sdot_u[i] += tmp[i] * u[k]
        k = j
    # The TCP point's velocity ṗ = v_O + ω × p of its body's twist V[body].
    p_dot = np.empty(3)
    _cross(V[body, :3], p, p_dot)
    for i in range(3):
        p_dot[i] += V[body, 3 + i]
    _cross(Sdot_u[:3], p, t3)
    a = np.empty(3)
    _cross(Su[:3], p_dot, a)
    for i in range(3):
        out[i] = Sdot_u[3 + i] + t3[i] + a[i]
        out[3 + i] = Sdot_u[i]


@njit(cache=True)
def _cartesian_coriolis_feedforward(P, parent, kind, frames, frame_body, q, v, J, V_d, Lambda, Minv_JT, d_adm, R,
                                    out):
    """μ ẋ_d of Eq. (9)-(10) in one call: out = Λ (J M⁻¹ C u - R J̇_w(q, v) u_full), u = J̄ ẋ_d =
    M⁻¹Jᵀ Λ ẋ_d, for J over the whole body (10 columns: C = diag(D_adm, C_r), u_full = u) or over
    the arm alone (7 columns: C = C_r, u_full = (0, u)). C_r is at the arm's velocity with the
    base's motion left out (Eq. 6); R rotates J̇u's translation and rotation rows (the arm
    controller's ΣR; else the identity)."""
    _coriolis_wrench(P, parent, kind, frames, frame_body, q, v, J, Minv_JT @ (Lambda @ V_d), Lambda, Minv_JT,
                     d_adm, R, out)


@njit(cache=True)
def _coriolis_wrench(P, parent, kind, frames, frame_body, q, v, J, u, Lambda, Minv_JT, d_adm, R, out):
    """out = Λ (J M⁻¹ C u - R J̇_w(q, v) u_full) for a joint velocity u over J's columns (see
    _cartesian_coriolis_feedforward): u = J̄ ẋ_d gives μ ẋ_d; u = (I - J̄ J) q̇, the null-space
    part of the velocity, gives what Eq. (7) leaves out (WholeBodyImpedanceConfig.nullspace_compensation)."""
    n = q.shape[0]
    m = J.shape[1]
    arm = n - 7
    u_full = np.zeros(n)
    u_full[n - m:] = u
    w = np.zeros(n)
    w[arm:] = v[arm:]
    u_arm = np.zeros(n)
    u_arm[arm:] = u_full[arm:]
    # The chain's kinematics at q once, for both C u and J̇ u.
    R_WB = np.empty((n, 3, 3))
    p_WB = np.empty((n, 3))
    S = np.empty((n, 6))
    I_O = np.empty((n, 6, 6))
    _kinematics(P, parent, kind, q, R_WB, p_WB, S, I_O)
    Cu_arm = np.empty(n)
    _coriolis_times_at(parent, S, I_O, w, u_arm, Cu_arm)
    Cu = np.empty(m)
    Cu[m - 7:] = Cu_arm[arm:]
    if m == n:
        Cu[:arm] = d_adm * u[:arm]
    Jdot_u = np.empty(6)
    _jacobian_dot_times_at(parent, frames, frame_body, R_WB, p_WB, S, v, u_full, Jdot_u)
    rhs = Minv_JT.T @ Cu
    rhs[:3] -= R @ Jdot_u[:3]
    rhs[3:] -= R @ Jdot_u[3:]
    out[:] = Lambda @ rhs

"""The controller plant's kinematics and dynamics compiled into one numba kernel per quantity.

The 1 kHz controllers need, at every measured state, M(q), g(q), C(q, q̇)q̇, the TCP Jacobian J_w(q)
(Eq. 15), the poses X_WE (Eq. 13) and X_WR, and for μ ẋ_d of Eq. (9)-(10) the products C(q, q̇)u
and J̇_w(q, q̇)u. Asked of the MultibodyPlant one by one from Python, they cost some 100 µs per tick
(a few µs of computation each and the rest in crossing into C++ and back, and in the scratch
contexts' bookkeeping). ``CompiledChain`` reads the rigid-body parameters of the controller plant
once, from the plant itself (its joints, their frames and axes, the bodies' spatial inertias, the
gravity field), and evaluates the same quantities with the classic recursive algorithms in
compiled code, in one call per quantity. It is not a second model: every parameter comes from the
MultibodyPlant built from the model files, and ``tests/test_compiled_model.py`` checks every output
against the plant (MultibodyPlant's own CalcMassMatrix, CalcGravityGeneralizedForces,
CalcBiasTerm, CalcJacobianSpatialVelocity, CalcPoseInWorld, CalcBiasSpatialAcceleration) to
round-off at random states.

The algorithms (Featherstone, "Rigid Body Dynamics Algorithms", Springer 2008) in world
coordinates with spatial vectors about the world origin (motion [ω; v_O], force [n_O; f]): each
joint's motion subspace S_k = [a; o × a] (revolute, axis a through o) or [0; a] (prismatic);
Ṡ_k = V_parent ×ₘ S_k; the composite-rigid-body algorithm for M; the recursive Newton-Euler
algorithm for g (q̇ = 0, base accelerating against gravity) and for C(q, w)w; C(q, q̇)u by
polarization, [b(q̇ + u) - b(q̇ - u)] / 4 (the Christoffel symbols are symmetric); J̇ u exactly from
Ṡ_k (RobotModel's is a forward difference). Bodies welded together are lumped, so the kernel
loops over the 10 joints only.
"""

import math

from numba import njit
import numpy as np
from pydrake.multibody.tree import BodyIndex, PrismaticJoint, RevoluteJoint

from moca_drake.plant import MocaControllerPlant
from moca_drake.rotations import quaternion_into

_REVOLUTE, _PRISMATIC = 0, 1
# Per joint, a row of _P: R_PF (9, row-major), p_PF (3), axis in F (3), R_MB (9), p_MB (3), mass (1),
# centre of mass in B (3), rotational inertia about the centre of mass in B (9).
_R_PF, _P_PF, _AXIS, _R_MB, _P_MB, _MASS, _COM, _IC = 0, 9, 12, 15, 24, 27, 28, 31
_ROW = 40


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
    _mass_matrix(parent, S, I_O, out[i:i + n * n].reshape(n, n), scratch)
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


class CompiledChain:
    """The controller plant's joints and bodies as arrays, and the compiled evaluations.

    Joint k is the plant's joint of velocity index k (base_x, base_y, base_yaw, panda_joint1..7);
    its body is the joint's child with every body welded to it.
    """

    def __init__(self, controller_plant: MocaControllerPlant):
        plant = controller_plant.plant
        context = plant.CreateDefaultContext()
        joints = sorted((plant.get_joint(i) for i in plant.GetJointIndices() if plant.get_joint(i).num_velocities() > 0),
                        key=lambda j: j.velocity_start())
        n = len(joints)
        if [j.velocity_start() for j in joints] != list(range(n)) or n != plant.num_velocities() \
                or plant.num_positions() != n:
            raise ValueError("CompiledChain: every joint needs one position and one velocity, in order.")
        child_of = {int(j.child_body().index()): k for k, j in enumerate(joints)}
        inboard = {int(plant.get_joint(i).child_body().index()): plant.get_joint(i) for i in plant.GetJointIndices()}
        world = int(plant.world_body().index())

        def cluster(body) -> int:
            """The joint whose body this body is welded to (-1: the world)."""
            while True:
                index = int(body.index())
                if index in child_of:
                    return child_of[index]
                if index == world:
                    return -1
                if index not in inboard:
                    raise ValueError(f"CompiledChain: body {body.name()!r} is free (no inboard joint).")
                body = inboard[index].parent_body()

        members = {k: [] for k in range(n)}
        for i in range(plant.num_bodies()):
            body = plant.get_body(BodyIndex(i))
            k = cluster(body)
            if k >= 0:
                members[k].append(body.index())
        self._P = np.zeros((n, _ROW))
        self._parent = np.zeros(n, dtype=np.int64)
        self._kind = np.zeros(n, dtype=np.int64)
        root_frames = [j.child_body().body_frame() for j in joints]
        for k, joint in enumerate(joints):
            j = cluster(joint.parent_body())
            if j >= k:
                raise ValueError("CompiledChain: joints are not in topological order.")
            self._parent[k] = j
            parent_frame = plant.world_frame() if j < 0 else root_frames[j]
            X_PF = joint.frame_on_parent().CalcPose(context, parent_frame)
            X_MB = root_frames[k].CalcPose(context, joint.frame_on_child())
            if isinstance(joint, RevoluteJoint):
                self._kind[k], axis = _REVOLUTE, joint.revolute_axis()
            elif isinstance(joint, PrismaticJoint):
                self._kind[k], axis = _PRISMATIC, joint.translation_axis()
            else:
                raise ValueError(f"CompiledChain: joint {joint.name()!r} is a {joint.type_name()}.")
            M = plant.CalcSpatialInertia(context, root_frames[k], members[k])
            m, com = M.get_mass(), M.get_com()
            I_Bo = M.CalcRotationalInertia().CopyToFullMatrix3()
            Ic = I_Bo - m * (com.dot(com) * np.eye(3) - np.outer(com, com)) if m > 0 else np.zeros((3, 3))
            row = self._P[k]
            row[_R_PF:_R_PF + 9] = X_PF.rotation().matrix().ravel()
            row[_P_PF:_P_PF + 3] = X_PF.translation()
            row[_AXIS:_AXIS + 3] = np.asarray(axis) / np.linalg.norm(axis)
            row[_R_MB:_R_MB + 9] = X_MB.rotation().matrix().ravel()
            row[_P_MB:_P_MB + 3] = X_MB.translation()
            row[_MASS] = m
            row[_COM:_COM + 3] = com if m > 0 else 0.0
            row[_IC:_IC + 9] = Ic.ravel()
        self._frames = np.zeros((2, 12))
        self._frame_body = np.zeros(2, dtype=np.int64)
        for f, frame in enumerate((controller_plant.ee_frame, plant.GetFrameByName("panda_link0"))):
            k = cluster(frame.body())
            X = frame.CalcPose(context, root_frames[k])
            self._frames[f, :9] = X.rotation().matrix().ravel()
            self._frames[f, 9:] = X.translation()
            self._frame_body[f] = k
        self._a0 = np.concatenate([np.zeros(3), -plant.gravity_field().gravity_vector()])
        self.num_dofs = n
        self._identity = np.eye(3)
        #: The arrays the compiled functions take, as one tuple.
        self.arrays = (self._P, self._parent, self._kind, self._frames, self._frame_body)

    def CalcTerms(self, x: np.ndarray, out: np.ndarray) -> None:
        """Fills ``out`` with the model_terms layout (controller_model.py) at the state x = (q, v)."""
        _terms(self._P, self._parent, self._kind, self._frames, self._frame_body, self._a0, x, out)

    @property
    def terms_arguments(self) -> tuple:
        """The chain's arrays as _terms_or_nan takes them before (x, out)."""
        return (self._P, self._parent, self._kind, self._frames, self._frame_body, self._a0)

    def CoriolisTimes(self, q: np.ndarray, w: np.ndarray, u: np.ndarray) -> np.ndarray:
        """C(q, w)u (n), the Christoffel-consistent Coriolis matrix at velocities w."""
        out = np.empty(self.num_dofs)
        _coriolis_times(self._P, self._parent, self._kind, q, w, u, out)
        return out

    def CartesianCoriolisFeedforward(self, q, v, J, V_d, Lambda, Minv_JT, d_adm, R=None) -> np.ndarray:
        """μ ẋ_d of Eq. (9)-(10) (see _cartesian_coriolis_feedforward): J over 10 or 7 columns,
        J̇ at velocity v, rows rotated by R (identity if None)."""
        out = np.empty(6)
        _cartesian_coriolis_feedforward(self._P, self._parent, self._kind, self._frames, self._frame_body, q, v,
                                        np.ascontiguousarray(J), V_d, Lambda, np.ascontiguousarray(Minv_JT),
                                        d_adm, self._identity if R is None else np.ascontiguousarray(R), out)
        return out

    def JacobianDotTimes(self, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """J̇_w(q, v) u (6, rows [v; ω]) of the TCP in the world frame."""
        out = np.empty(6)
        _jacobian_dot_times(self._P, self._parent, self._kind, self._frames, self._frame_body, q, v, u, out)
        return out

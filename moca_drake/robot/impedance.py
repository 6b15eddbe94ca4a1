"""Cartesian impedance mathematics shared by the whole-body and the arm controllers.

Eq. (7), the closed loop the paper designs for:  Λ(x) x̃̈ + (μ(x, ẋ) + D_d) x̃̇ + K_d x̃ = F_ext.
The law of Eq. (10)-(12) gives it only when q̇ lies in J's row space: μ is defined through J̄,
so the null-space part (I - J̄ J) q̇ of the velocity (the base moving under D_adm, the arm's
self-motion) leaves  Λ x̃̈ + (μ + D_d) x̃̇ + K_d x̃ = F_ext - Λ (J M⁻¹ C - J̇)(I - J̄ J) q̇
(tests/test_impedance_math.py); WholeBodyImpedanceConfig.nullspace_compensation adds the torque
Jᵀ Λ (J M⁻¹ C - J̇)(I - J̄ J) q̇ that removes the right-hand side (off by default: the paper's law).
Eq. (8)-(9), with J̄ = M⁻¹Jᵀ Λ the dynamically consistent inverse (redundant robots; J̄ = J⁻¹ if
square):
    Λ = (J M⁻¹ Jᵀ)⁻¹,    μ = Λ (J M⁻¹ C - J̇) J̄.
Eq. (10):  τ_imp = g + Jᵀ (Λ ẍ_d + μ ẋ_d - K_d x̃ - D_d x̃̇).
Eq. (11)-(12):  τ_null = N (-D_n q̇ - K_n (q - q_d,0)),   N = I - Jᵀ Λ J M⁻¹  (Khatib).
Damping: the double-diagonalisation design (Albu-Schäffer et al., ICRA 2003): with K v = λ Λ v and
Vᵀ Λ V = I, D_d = 2 V⁻ᵀ diag(ξ_i √λ_i) V⁻¹, so that each decoupled mode obeys
z̈ + 2ξ√λ ż + λ z = 0.

Cartesian vectors are [translation; rotation]; x̃ = x - x_d, its rotational part the angle-axis
vector θk of R_WE R_WDᵀ (the rotation from the desired to the actual orientation, in the world
frame), as the paper uses angle-axis. The quaternion alternative 2 sgn(w) (x, y, z) of the same
rotation agrees to first order and is offered as ``OrientationError.kQuaternion``.
"""

from dataclasses import dataclass, field
import enum
import math

from numba import njit
import numpy as np

from moca_drake.rotations import quaternion_to_rotation, rotation_to_quaternion  # noqa: F401 (re-exported)

# The mathematics below runs at 1 kHz on matrices of at most 10 x 10, where each numpy or LAPACK
# call costs about a microsecond of Python overhead and the arithmetic itself far less; numba
# compiles each law into one native call (the result is cached on disk after the first run).
_kernel = njit(cache=True)

#: Eigenvalue floor of J M⁻¹ Jᵀ before its inversion (a damped inverse near singularities).
MIN_EIGENVALUE = 1e-6


class OrientationError(enum.Enum):
    kAngleAxis = "angle_axis"
    kQuaternion = "quaternion"


@_kernel
def _orientation_error(q_WE, q_WD, angle_axis, out):
    """Writes into out (3) the rotation q_WE q_WD⁻¹ as θk (angle_axis) or 2 sgn(w) (x, y, z)."""
    aw, ax, ay, az = q_WE[0], q_WE[1], q_WE[2], q_WE[3]
    n = math.sqrt(q_WD[0] * q_WD[0] + q_WD[1] * q_WD[1] + q_WD[2] * q_WD[2] + q_WD[3] * q_WD[3])
    bw, bx, by, bz = q_WD[0] / n, -q_WD[1] / n, -q_WD[2] / n, -q_WD[3] / n  # conjugate, normalized
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    k = 2.0 if not angle_axis or s < 1e-12 else 2.0 * math.atan2(s, w) / s
    out[0], out[1], out[2] = k * x, k * y, k * z


def quaternion_error(q_WE, q_WD, kind: OrientationError = OrientationError.kAngleAxis) -> np.ndarray:
    """Rotational part of x̃ from the actual and desired orientations as quaternions (w, x, y, z):
    the rotation q_WE q_WD⁻¹ from the desired to the actual orientation, in the world frame, as an
    angle-axis vector θk (or 2 sgn(w) (x, y, z) for ``kQuaternion``). q_WD need not be normalized."""
    out = np.empty(3)
    _orientation_error(np.asarray(q_WE, float), np.asarray(q_WD, float), kind is OrientationError.kAngleAxis, out)
    return out


def rotation_error(R_WE: np.ndarray, R_WD: np.ndarray, kind: OrientationError = OrientationError.kAngleAxis) -> np.ndarray:
    """quaternion_error() for rotation matrices R_WE (actual) and R_WD (desired), 3x3 arrays."""
    return quaternion_error(rotation_to_quaternion(R_WE), rotation_to_quaternion(R_WD), kind)


@_kernel
def _spd_factor(A, min_eigenvalue):
    """(A⁻¹, F, F⁻¹) with A⁻¹ = F Fᵀ, for a symmetric positive (semi)definite A.

    Cholesky A = L Lᵀ gives F = L⁻ᵀ, F⁻¹ = Lᵀ. If A is (nearly) singular, i.e. the Cholesky fails or
    a pivot falls below √min_eigenvalue, the eigenvalues of A are floored at ``min_eigenvalue``
    instead: A = V diag(e) Vᵀ, F = V diag(e)^-½, F⁻¹ = diag(e)^½ Vᵀ (a damped inverse).
    """
    factored = True
    try:
        L = np.linalg.cholesky(A)
    except Exception:  # not positive definite
        factored = False
        L = np.zeros_like(A)
    if factored and np.min(np.diag(L)) ** 2 > min_eigenvalue:
        L_inv = np.linalg.inv(L)
        return L_inv.T @ L_inv, np.ascontiguousarray(L_inv.T), np.ascontiguousarray(L.T)
    e, V = np.linalg.eigh(A)
    r = np.sqrt(np.maximum(e, min_eigenvalue))
    F = V / r
    return F @ F.T, np.ascontiguousarray(F), np.ascontiguousarray((V * r).T)


@_kernel
def _spd_inverse(A):
    """Inverse of a symmetric positive definite matrix (M_r) by Cholesky."""
    L = np.linalg.cholesky(A)  # raises LinAlgError if A is not positive definite
    L_inv = np.linalg.inv(L)
    return L_inv.T @ L_inv


def operational_space(J: np.ndarray, M_inv: np.ndarray, min_eigenvalue: float = MIN_EIGENVALUE):
    """Λ (Eq. 8), J̄ = M⁻¹JᵀΛ, the torque projector N (Eq. 12) and a factor F of Λ = F Fᵀ with F⁻¹,
    for Jacobian J and M⁻¹.

    Near a singularity J M⁻¹ Jᵀ loses rank; its eigenvalues are then floored at ``min_eigenvalue``
    before inversion (a damped inverse that leaves Λ exact elsewhere).
    """
    Minv_JT = M_inv @ J.T
    Lambda, F, F_inv = _spd_factor(J @ Minv_JT, min_eigenvalue)
    J_bar = Minv_JT @ Lambda
    N = np.eye(J.shape[1]) - J.T @ J_bar.T
    return Lambda, J_bar, N, F, F_inv


@_kernel
def _double_diagonalization(K, zeta, F, F_inv):
    K_tilde = F_inv @ K @ F_inv.T
    lam, U = np.linalg.eigh(0.5 * (K_tilde + K_tilde.T))
    FU = F @ U
    # K̃ is PSD: |λ| only removes roundoff below zero.
    return (FU * (2.0 * zeta * np.sqrt(np.abs(lam)))) @ FU.T


def double_diagonalization_damping(
    Lambda: np.ndarray, K: np.ndarray, zeta: np.ndarray, factor: tuple | None = None
) -> np.ndarray:
    """D_d such that Λ x̃̈ + D_d x̃̇ + K x̃ = 0 decouples into modes with damping ratios ζ.

    With any factor Λ = F Fᵀ and F⁻¹ K F⁻ᵀ = U diag(λ) Uᵀ: V = F⁻ᵀU satisfies VᵀΛV = I and
    VᵀKV = diag(λ), so D_d = 2 V⁻ᵀ diag(ζ√λ) V⁻¹ = 2 (F U) diag(ζ√λ) (F U)ᵀ. ``factor`` = (F, F⁻¹),
    e.g. from operational_space(); by default F is the Cholesky factor of Λ.
    """
    if factor is None:
        L = np.linalg.cholesky(Lambda)
        factor = (L, np.linalg.inv(L))
    F, F_inv = (np.ascontiguousarray(a, dtype=float) for a in factor)
    return _double_diagonalization(np.ascontiguousarray(K, dtype=float), np.asarray(zeta, float), F, F_inv)


@_kernel
def _impedance_dynamics(J, M_inv, K, zeta, min_eigenvalue):
    """(Λ, D_d): Eq. (8) (damped near singularities) and the double-diagonalisation damping."""
    Lambda, F, F_inv = _spd_factor(J @ (M_inv @ J.T), min_eigenvalue)
    return Lambda, _double_diagonalization(K, zeta, F, F_inv)


@_kernel
def dynamics_terms(M_r, J, M_inv, K, zeta, min_eigenvalue):
    """The inertia-dependent terms the controllers hold (dynamics_update_ticks): M_r⁻¹ (Cholesky),
    written into the arm block M_inv[-7:, -7:] (the whole of M_inv for the arm alone), Λ of Eq. (8)
    for the Jacobian J over M_inv's coordinates and the double-diagonalisation damping D_d for K
    and ζ; returns (M_r⁻¹, Λ, D_d)."""
    M_r_inv = _spd_inverse(M_r)
    M_inv[-7:, -7:] = M_r_inv
    Lambda, D = _impedance_dynamics(J, M_inv, K, zeta, min_eigenvalue)
    return M_r_inv, Lambda, D


@_kernel
def _impedance_law(J, M_inv, K, Lambda, D, x_err, xd_err, y_null, A_d, wrench_feedforward, tau):
    """τ = Jᵀ (Λ ẍ_d + μ ẋ_d - K x̃ - D_d x̃̇ - Λ J M⁻¹ y) + y, written into tau."""
    wrench = Lambda @ (A_d - J @ (M_inv @ y_null)) + wrench_feedforward - K @ x_err - D @ xd_err
    tau[:] = J.T @ wrench + y_null


@_kernel
def quaternion_conjugate_product(q_A, q_B):
    """The quaternion (w, x, y, z) of conj(q_A) ⊗ q_B: R_A⁻¹ R_B, e.g. q_RE from q_WR and q_WE."""
    aw, ax, ay, az = q_A[0], -q_A[1], -q_A[2], -q_A[3]
    bw, bx, by, bz = q_B[0], q_B[1], q_B[2], q_B[3]
    out = np.empty(4)
    out[0] = aw * bw - ax * bx - ay * by - az * bz
    out[1] = aw * bx + ax * bw + ay * bz - az * by
    out[2] = aw * by - ax * bz + ay * bw + az * bx
    out[3] = aw * bz + ax * by - ay * bx + az * bw
    return out


@_kernel
def _saturate(x_err, max_position_error, max_orientation_error):
    for start, limit in ((0, max_position_error), (3, max_orientation_error)):
        n2 = x_err[start] ** 2 + x_err[start + 1] ** 2 + x_err[start + 2] ** 2
        if n2 > limit * limit:
            scale = limit / math.sqrt(n2)
            for i in range(start, start + 3):
                x_err[i] *= scale


@_kernel
def impedance_tick(J, M_inv, K, Lambda, D, p_E, q_E, p_D, q_D, angle_axis, max_position_error,
                   max_orientation_error, J_twist, v_twist, V_d, A_d, wrench_feedforward,
                   qd, q, posture, K_n, D_n, tau):
    """One tick of Eq. (10) + (11) from the measured and desired poses: x̃ (position and
    orientation error, saturated), x̃̇ = J_twist v_twist - ẋ_d, y = -D_n q̇ - K_n (q - q_d,0); τ
    without gravity written into tau."""
    x_err = np.empty(6)
    x_err[:3] = p_E - p_D
    _orientation_error(q_E, q_D, angle_axis, x_err[3:])
    _saturate(x_err, max_position_error, max_orientation_error)
    xd_err = J_twist @ v_twist - V_d
    y = -D_n * qd - K_n * (q - posture)
    _impedance_law(J, M_inv, K, Lambda, D, x_err, xd_err, y, A_d, wrench_feedforward, tau)


def stiffness_matrix(translational, rotational) -> np.ndarray:
    """A 6x6 Cartesian stiffness from a translational and a rotational part, each a scalar, a
    3-vector (diagonal) or a 3x3 matrix."""
    K = np.zeros((6, 6))
    for block, value in ((slice(0, 3), translational), (slice(3, 6), rotational)):
        value = np.asarray(value, float)
        K[block, block] = value * np.eye(3) if value.ndim == 0 else (np.diag(value) if value.ndim == 1 else value)
    return K


@dataclass
class ImpedanceLimits:
    """Limits enforced by the impedance controllers (defaults: Franka's values, REFERENCE_FACTS §1.3)."""

    # Joint torque limits of panda_joint1..7 (N m).
    torque_limits: list[float] = field(default_factory=lambda: [87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
    # Largest rate of change of the commanded joint torques (N m/s); Franka requires < 1000.
    torque_rate_limit: float = 1000.0
    # Range of the eigenvalues of the translational (N/m) and rotational (N m/rad) stiffness.
    translational_stiffness_range: tuple[float, float] = (0.0, 3000.0)
    rotational_stiffness_range: tuple[float, float] = (0.0, 300.0)
    # Largest rate of change of any stiffness entry (N/m/s and N m/rad/s on the diagonal scale).
    stiffness_rate_limit: float = 20000.0
    # The pose error the spring acts on is saturated to these norms (m, rad), so that a target far
    # from the end-effector (an obstacle in the way, an operator who keeps pushing) cannot call for
    # more than K times this: a safety limit, not part of Eq. (10); normal tracking errors are cm.
    max_position_error: float = 0.10
    max_orientation_error: float = 0.5
    # Joint speed limits of panda_joint1..7 (rad/s, Franka's dq_max, REFERENCE_FACTS §1.3). Above
    # joint_velocity_soft_fraction of its limit a joint gets no torque that speeds it up and a
    # damping joint_velocity_damping x the excess (N m s/rad; at most M_ii / h, the most an
    # explicit 1 kHz damping can take on that joint's inertia without ringing).
    joint_velocity_limits: list[float] = field(default_factory=lambda: [2.175] * 4 + [2.61] * 3)
    joint_velocity_soft_fraction: float = 0.6
    joint_velocity_damping: list[float] = field(default_factory=lambda: [200.0] * 4 + [25.0] * 3)
    # The TCP's speed relative to the arm's base (m/s): above tcp_speed_soft_fraction of it, a
    # Cartesian damping tcp_speed_damping x the excess (N s/m) along the motion. ISO/TS 15066-style
    # speed limits for collaborative work are of this order; Franka's own limit is 1.7 m/s.
    tcp_speed_limit: float = 1.0
    tcp_speed_soft_fraction: float = 0.8
    tcp_speed_damping: float = 200.0

    def SpeedLimitArray(self, period: float) -> np.ndarray:
        """The speed limits as the compiled tick reads them: soft joint limits (7), joint damping
        gains (7), the TCP's soft limit, its damping, the period."""
        v = np.asarray(self.joint_velocity_limits, float)
        k = np.asarray(self.joint_velocity_damping, float)
        f, g = float(self.joint_velocity_soft_fraction), float(self.tcp_speed_soft_fraction)
        if not (v.shape == (7,) and k.shape == (7,) and np.all(v > 0) and np.all(k >= 0) and 0 < f <= 1
                and 0 < g <= 1 and self.tcp_speed_limit > 0 and self.tcp_speed_damping >= 0 and period > 0):
            raise ValueError(f"ImpedanceLimits: speed limits must be positive (7 joints), fractions in (0, 1], "
                             f"got {self}.")
        return np.concatenate([f * v, k, [g * float(self.tcp_speed_limit), float(self.tcp_speed_damping),
                                          float(period)]])


@njit(cache=True)
def limit_speeds(tau_r, g_r, v_arm, M_arm_diag, J_tcp, limits) -> bool:
    """The speed limits on the arm torque τ_r (in place; ImpedanceLimits): for each joint beyond
    its soft limit, the part of τ_r - g_r that would speed it up is removed and a damping
    -k (|q̇| - q̇_soft) sgn(q̇) added, k at most M_ii / h; for a TCP faster than its soft limit (J_tcp
    q̇_r, J_tcp the 3 x 7 translational Jacobian of the arm), -J_tcpᵀ c (|v| - v_soft) v/|v|.
    Returns whether a limit acted."""
    acted = False
    h = limits[16]
    for i in range(7):
        w = v_arm[i]
        excess = abs(w) - limits[i]
        if excess > 0.0:
            acted = True
            sign = 1.0 if w > 0.0 else -1.0
            tau_d = tau_r[i] - g_r[i]
            if tau_d * sign > 0.0:
                tau_d = 0.0
            k = min(limits[7 + i], M_arm_diag[i] / h)
            tau_r[i] = g_r[i] + tau_d - k * excess * sign
    v = J_tcp @ v_arm
    speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
    excess = speed - limits[14]
    if excess > 0.0:
        acted = True
        scale = limits[15] * excess / speed
        for i in range(7):
            tau_r[i] -= scale * (J_tcp[0, i] * v[0] + J_tcp[1, i] * v[1] + J_tcp[2, i] * v[2])
    return acted


def saturate_error(x_err: np.ndarray, limits: "ImpedanceLimits") -> np.ndarray:
    """Scales the translational and rotational parts of x_err (in place) down to their limits."""
    _saturate(x_err, float(limits.max_position_error), float(limits.max_orientation_error))
    return x_err


def clamp_stiffness(K: np.ndarray, limits: ImpedanceLimits) -> np.ndarray:
    """Symmetrizes K and clamps the eigenvalues of its translational and rotational blocks to the
    safe ranges; the translation-rotation coupling blocks are dropped."""
    out = np.zeros((6, 6))
    (lo_t, hi_t), (lo_r, hi_r) = limits.translational_stiffness_range, limits.rotational_stiffness_range
    _clamp_stiffness(np.ascontiguousarray(K, dtype=float), float(lo_t), float(hi_t), float(lo_r), float(hi_r), out)
    return out


@njit(cache=True)
def _clamp_block(K, start, lo, hi, out):
    """out's 3 x 3 diagonal block at ``start``: V clip(e, lo, hi) Vᵀ of the symmetric part of K's."""
    B = np.empty((3, 3))
    for i in range(3):
        for j in range(3):
            B[i, j] = 0.5 * (K[start + i, start + j] + K[start + j, start + i])
    e, V = np.linalg.eigh(B)
    for k in range(3):
        e[k] = min(max(e[k], lo), hi)
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += V[i, k] * e[k] * V[j, k]
            out[start + i, start + j] = acc


@njit(cache=True)
def _clamp_stiffness(K, lo_t, hi_t, lo_r, hi_r, out):
    """clamp_stiffness in one compiled call (two 3 x 3 symmetric eigendecompositions); out is zero
    outside the two diagonal blocks."""
    _clamp_block(K, 0, lo_t, hi_t, out)
    _clamp_block(K, 3, lo_r, hi_r, out)

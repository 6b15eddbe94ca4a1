"""Cartesian impedance mathematics shared by the whole-body and the arm controllers.

Eq. (7), the desired closed loop:  Λ(x) x̃̈ + (μ(x, ẋ) + D_d) x̃̇ + K_d x̃ = F_ext.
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

import numpy as np
from scipy.linalg.lapack import dpotrf as _dpotrf, dsyevd as _dsyevd, dtrtri as _dtrtri

from moca_drake.rotations import quaternion_to_rotation, rotation_to_quaternion  # noqa: F401 (re-exported)


class OrientationError(enum.Enum):
    kAngleAxis = "angle_axis"
    kQuaternion = "quaternion"


def quaternion_error(q_WE, q_WD, kind: OrientationError = OrientationError.kAngleAxis) -> np.ndarray:
    """Rotational part of x̃ from the actual and desired orientations as quaternions (w, x, y, z):
    the rotation q_WE q_WD⁻¹ from the desired to the actual orientation, in the world frame, as an
    angle-axis vector θk (or 2 sgn(w) (x, y, z) for ``kQuaternion``). q_WD need not be normalized."""
    aw, ax, ay, az = q_WE
    bw, bx, by, bz = q_WD
    n = math.sqrt(bw * bw + bx * bx + by * by + bz * bz)
    bw, bx, by, bz = bw / n, -bx / n, -by / n, -bz / n  # conjugate, normalized
    w = aw * bw - ax * bx - ay * by - az * bz
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    s = math.sqrt(x * x + y * y + z * z)
    if kind is OrientationError.kQuaternion or s < 1e-12:
        return np.array([2.0 * x, 2.0 * y, 2.0 * z])
    k = 2.0 * math.atan2(s, w) / s
    return np.array([k * x, k * y, k * z])


def rotation_error(R_WE: np.ndarray, R_WD: np.ndarray, kind: OrientationError = OrientationError.kAngleAxis) -> np.ndarray:
    """quaternion_error() for rotation matrices R_WE (actual) and R_WD (desired), 3x3 arrays."""
    return quaternion_error(rotation_to_quaternion(R_WE), rotation_to_quaternion(R_WD), kind)


def _spd_factor(A: np.ndarray, min_eigenvalue: float):
    """(A⁻¹, F, F⁻¹) with A⁻¹ = F Fᵀ, for a symmetric positive (semi)definite A.

    Cholesky A = L Lᵀ gives F = L⁻ᵀ, F⁻¹ = Lᵀ. If A is (nearly) singular, i.e. the Cholesky fails or
    a pivot falls below √min_eigenvalue, the eigenvalues of A are floored at ``min_eigenvalue``
    instead: A = V diag(e) Vᵀ, F = V diag(e)^-½, F⁻¹ = diag(e)^½ Vᵀ (a damped inverse).
    """
    L, info = _dpotrf(A, lower=1, clean=1)
    if info == 0 and min(L.diagonal().tolist()) ** 2 > min_eigenvalue:
        L_inv, info = _dtrtri(L, lower=1)
        if info == 0:
            return L_inv.T @ L_inv, L_inv.T, L.T
    e, V, _ = _dsyevd(A)
    e = np.maximum(e, min_eigenvalue)
    r = np.sqrt(e)
    F = V / r
    return F @ F.T, F, (V * r).T


def spd_inverse(A: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite matrix (e.g. M_r) by Cholesky."""
    L, info = _dpotrf(A, lower=1, clean=1)
    if info != 0:
        raise np.linalg.LinAlgError("spd_inverse: the matrix is not positive definite.")
    L_inv, _ = _dtrtri(L, lower=1)
    return L_inv.T @ L_inv


def operational_space(J: np.ndarray, M_inv: np.ndarray, min_eigenvalue: float = 1e-6):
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
        F, F_inv = L, np.linalg.inv(L)
    else:
        F, F_inv = factor
    # dsyevd reads one triangle only, so K̃ needs no explicit symmetrization.
    lam, U, _ = _dsyevd(F_inv @ K @ F_inv.T)
    FU = F @ U
    # K̃ is PSD: |λ| only removes roundoff below zero.
    return (FU * (2.0 * zeta * np.sqrt(np.abs(lam)))) @ FU.T


def impedance_dynamics(J: np.ndarray, M_inv: np.ndarray, K: np.ndarray, zeta: np.ndarray,
                       min_eigenvalue: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """(Λ, D_d): the Cartesian inertia of Eq. (8) (damped near singularities) and the
    double-diagonalisation damping for K and the damping ratios ζ."""
    Lambda, F, F_inv = _spd_factor(J @ (M_inv @ J.T), min_eigenvalue)
    return Lambda, double_diagonalization_damping(Lambda, K, zeta, (F, F_inv))


def impedance_torque(
    J: np.ndarray,
    M_inv: np.ndarray,
    K: np.ndarray,
    zeta: np.ndarray,
    x_err: np.ndarray,
    xd_err: np.ndarray,
    y_null: np.ndarray,
    A_d: np.ndarray,
    coriolis_feedforward=None,
    min_eigenvalue: float = 1e-6,
    dynamics: tuple | None = None,
) -> np.ndarray:
    """The torque of Eq. (10) plus the null-space torque of Eq. (11), without gravity:

        τ = Jᵀ (Λ ẍ_d + μ ẋ_d - K x̃ - D_d x̃̇) + N y,    y = -D_n q̇ - K_n (q - q_d,0),

    with Λ and N of Eq. (8) and (12) and D_d from the double-diagonalisation design. N y is
    evaluated as y - Jᵀ Λ J M⁻¹ y. ``coriolis_feedforward(Lambda, Minv_JT)``, if given, returns
    μ ẋ_d (see WholeBodyImpedanceController.CartesianCoriolisFeedforward). ``dynamics`` = (Λ, D_d)
    held from an earlier tick (impedance_dynamics); None computes them here.
    """
    Minv_JT = M_inv @ J.T
    if dynamics is None:
        Lambda, F, F_inv = _spd_factor(J @ Minv_JT, min_eigenvalue)
        D = double_diagonalization_damping(Lambda, K, zeta, (F, F_inv))
    else:
        Lambda, D = dynamics
    wrench = K @ x_err
    wrench += D @ xd_err
    wrench += Lambda @ (Minv_JT.T @ y_null)
    wrench = -wrench
    if A_d.any():
        wrench += Lambda @ A_d
    if coriolis_feedforward is not None:
        wrench += coriolis_feedforward(Lambda, Minv_JT)
    return J.T @ wrench + y_null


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


def saturate_error(x_err: np.ndarray, limits: "ImpedanceLimits") -> np.ndarray:
    """Scales the translational and rotational parts of x_err (in place) down to their limits."""
    for part, limit in ((x_err[:3], limits.max_position_error), (x_err[3:], limits.max_orientation_error)):
        n2 = part.dot(part)
        if n2 > limit * limit:
            part *= limit / math.sqrt(n2)
    return x_err


def clamp_stiffness(K: np.ndarray, limits: ImpedanceLimits) -> np.ndarray:
    """Symmetrizes K and clamps the eigenvalues of its translational and rotational blocks to the
    safe ranges; the translation-rotation coupling blocks are dropped."""
    out = np.zeros((6, 6))
    for block, (lo, hi) in ((slice(0, 3), limits.translational_stiffness_range),
                            (slice(3, 6), limits.rotational_stiffness_range)):
        B = K[block, block]
        e, V = np.linalg.eigh(0.5 * (B + B.T))
        out[block, block] = (V * np.clip(e, lo, hi)) @ V.T
    return out


def quaternion_norm(q_wxyz: np.ndarray) -> float:
    w, x, y, z = q_wxyz.tolist()
    return math.sqrt(w * w + x * x + y * y + z * z)

"""The Statically Equivalent Serial Chain (SESC) of the whole-body centre of mass (Section III-A).

The whole-body CoM of an articulated body is, exactly (Espiau & Boulic 1998; Cotton et al. 2009),

    c = r_0 + Σ_i R_i d_i,

with r_0 the root (Pelvis origin), R_i the world orientation of segment i and d_i ∈ R³ a constant in
segment i's frame that folds in the masses and lengths of segment i and of everything hanging off it:
d_i = (1/M) [m_i l_i + Σ_{children j of i} m_subtree(j) o_j]. Knowing the d_i, the CoM needs only
the motion-capture kinematics (R_i, r_0).

Identification (REFERENCE_FACTS §3): in K static postures on a force plate the CoP is the ground
projection of the CoM, so with P = [[1, 0, 0], [0, 1, 0]],

    CoP_k - P r_0,k = Σ_i P R_i,k d_i,   k = 1..K,

linear in θ = (d_1, ..., d_N): 2 rows per posture. Solved by least squares with a small ridge
towards the anthropometric d_i (which only decides directions the postures leave unexcited).
"""

from dataclasses import dataclass

import numpy as np

from moca_drake.human.body_model import INDEX, NUM_SEGMENTS, PARENT, SEGMENTS, BodyModel

P = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])


def sesc_from_body(model: BodyModel) -> np.ndarray:
    """The exact SESC parameters d (23, 3) of a body model (for the prior and for tests)."""
    subtree = model.masses.copy()
    for i in reversed(range(1, NUM_SEGMENTS)):  # children come after their parents in MVN order
        subtree[INDEX[PARENT[SEGMENTS[i]]]] += subtree[i]
    d = model.masses[:, None] * model.coms
    for i in range(1, NUM_SEGMENTS):
        d[INDEX[PARENT[SEGMENTS[i]]]] += subtree[i] * model.offsets[i]
    return d / model.masses.sum()


@dataclass
class SescModel:
    """Identified SESC parameters and the residual of the calibration fit."""

    d: np.ndarray  # (23, 3)
    calibration_rms_m: float
    num_postures: int

    def com(self, p_pelvis: np.ndarray, R: np.ndarray) -> np.ndarray:
        """c = r_0 + Σ R_i d_i for one posture (R: (23, 3, 3))."""
        return p_pelvis + np.einsum("ijk,ik->j", R, self.d)

    def cop(self, p_pelvis: np.ndarray, R: np.ndarray) -> np.ndarray:
        """The static CoP: the ground projection (x, y) of the SESC CoM."""
        return self.com(p_pelvis, R)[:2]


def _regressor(R: np.ndarray) -> np.ndarray:
    """Rows of the calibration system for one posture: (2, 69), [P R_1, ..., P R_N]."""
    return np.transpose(R[:, :2, :], (1, 0, 2)).reshape(2, 3 * NUM_SEGMENTS)


MIN_POSTURES = (3 * NUM_SEGMENTS + 1) // 2  # 2 equations per posture, 69 unknowns


def IdentifySesc(
    orientations: np.ndarray,
    pelvis_positions: np.ndarray,
    cop_measured: np.ndarray,
    prior: BodyModel | None = None,
    ridge: float = 1e-4,
    rank_tolerance: float = 1e-6,
) -> SescModel:
    """Identifies the SESC from K static postures.

    Args:
        orientations: (K, 23, 3, 3) segment orientations (world from segment), MVN order.
        pelvis_positions: (K, 3) Pelvis origins r_0.
        cop_measured: (K, 2) force-plate CoP (x, y), same world frame.
        prior: body model whose anthropometric d_i the ridge pulls towards (none: towards 0).
        ridge: weight of the prior relative to the data (per parameter, in m² of CoP error).
        rank_tolerance: smallest singular value, relative to the largest, of the data matrix.

    Raises:
        ValueError: with fewer than MIN_POSTURES postures, mismatched shapes, non-finite data, or
            postures that leave some segment's parameters unexcited (named in the message).
    """
    R = np.asarray(orientations, float)
    r0 = np.asarray(pelvis_positions, float)
    cop = np.asarray(cop_measured, float)
    K = R.shape[0] if R.ndim == 4 else 0
    if R.shape[1:] != (NUM_SEGMENTS, 3, 3) or r0.shape != (K, 3) or cop.shape != (K, 2):
        raise ValueError(
            f"SESC calibration: expected orientations (K, {NUM_SEGMENTS}, 3, 3), pelvis positions (K, 3) and "
            f"CoP (K, 2); got {R.shape}, {r0.shape}, {cop.shape}.")
    if K < MIN_POSTURES:
        raise ValueError(
            f"SESC calibration needs at least {MIN_POSTURES} static postures (2 equations each for "
            f"{3 * NUM_SEGMENTS} parameters); got {K}.")
    if not (np.all(np.isfinite(R)) and np.all(np.isfinite(r0)) and np.all(np.isfinite(cop))):
        raise ValueError("SESC calibration: the postures or the CoP contain NaN or Inf.")
    A = np.vstack([_regressor(R[k]) for k in range(K)])
    y = (cop - r0[:, :2]).reshape(-1)
    _, s, Vt = np.linalg.svd(A, full_matrices=False)
    weak = s < rank_tolerance * s[0]
    if np.any(weak):
        energy = (Vt[weak] ** 2).sum(axis=0).reshape(NUM_SEGMENTS, 3).sum(axis=1)
        names = [SEGMENTS[i] for i in np.argsort(-energy) if energy[i] > 0.05][:8]
        raise ValueError(
            f"SESC calibration postures are degenerate: {int(weak.sum())} of {3 * NUM_SEGMENTS} parameters are "
            f"not excited. Vary the orientation of: {', '.join(names)} (tilt them out of the vertical, "
            "in different directions, across the postures).")
    theta0 = np.zeros(3 * NUM_SEGMENTS) if prior is None else sesc_from_body(prior).reshape(-1)
    lam = ridge * K
    theta = np.linalg.solve(A.T @ A + lam * np.eye(A.shape[1]), A.T @ y + lam * theta0)
    residual = A @ theta - y
    return SescModel(d=theta.reshape(NUM_SEGMENTS, 3),
                     calibration_rms_m=float(np.sqrt(np.mean(residual.reshape(K, 2) ** 2) * 2)),
                     num_postures=K)

"""Small rotation helpers in closed form, for the per-tick and per-frame paths (scipy's Rotation
costs tens of µs per call; these cost about one)."""

import math

from numba import njit
import numpy as np


def quaternion_to_rotation(q_wxyz) -> np.ndarray | None:
    """Rotation matrix of a quaternion (w, x, y, z), normalized; None if its norm is ~0."""
    w, x, y, z = (float(v) for v in q_wxyz)
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if n < 1e-9:
        return None
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def rotation_to_quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """(w, x, y, z), w ≥ 0, of a rotation matrix (Shepperd's method)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = np.asarray(R).tolist()
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def rotations_to_quaternions(R: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions (w, x, y, z), w ≥ 0, of (n, 3, 3) rotation matrices: rotation_to_quaternion
    for each (the same branches), in one compiled loop."""
    R = np.ascontiguousarray(R, dtype=float)
    q = np.empty((R.shape[0], 4))
    _rotations_to_quaternions(R, q)
    return q


@njit(cache=True)
def quaternion_into(R, out) -> None:
    """out = (w, x, y, z), w ≥ 0, of the rotation matrix R: rotation_to_quaternion compiled (the
    same branches), for compiled code."""
    r00, r01, r02 = R[0, 0], R[0, 1], R[0, 2]
    r10, r11, r12 = R[1, 0], R[1, 1], R[1, 2]
    r20, r21, r22 = R[2, 0], R[2, 1], R[2, 2]
    tr = r00 + r11 + r22
    if tr > 0.0:
        s = 2.0 * math.sqrt(tr + 1.0)
        w, x, y, z = 0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        w, x, y, z = (r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        w, x, y, z = (r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        w, x, y, z = (r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    out[0], out[1], out[2], out[3] = w, x, y, z


@njit(cache=True)
def _rotations_to_quaternions(R, q):
    for i in range(R.shape[0]):
        quaternion_into(R[i], q[i])


def rotation_log(R: np.ndarray) -> np.ndarray:
    """The rotation vector θk of a rotation matrix."""
    w, x, y, z = rotation_to_quaternion(R)
    s = math.sqrt(x * x + y * y + z * z)
    if s < 1e-12:
        return np.array([2.0 * x, 2.0 * y, 2.0 * z])
    k = 2.0 * math.atan2(s, w) / s
    return np.array([k * x, k * y, k * z])


def rotation_exp(w: np.ndarray) -> np.ndarray:
    """The rotation matrix of a rotation vector (Rodrigues' formula)."""
    theta = float(np.linalg.norm(w))
    if theta < 1e-12:
        return np.eye(3)
    k = np.asarray(w, float) / theta
    K = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + math.sin(theta) * K + (1.0 - math.cos(theta)) * (K @ K)


@njit(cache=True)
def _quaternion_rotation(q):
    """quaternion_to_rotation compiled (the same arithmetic), for a quaternion whose norm is not ~0
    (the caller's to check)."""
    w, x, y, z = q[0], q[1], q[2], q[3]
    n = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / n, x / n, y / n, z / n
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    R[1, 0], R[1, 1], R[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    R[2, 0], R[2, 1], R[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return R


@njit(cache=True)
def _rotation_log(R):
    """rotation_log compiled (the same arithmetic)."""
    q = np.empty(4)
    quaternion_into(R, q)
    w, x, y, z = q[0], q[1], q[2], q[3]
    out = np.empty(3)
    n = math.sqrt(x * x + y * y + z * z)
    k = 2.0 if n < 1e-12 else 2.0 * math.atan2(n, w) / n
    out[0], out[1], out[2] = k * x, k * y, k * z
    return out


@njit(cache=True)
def _rotation_exp(w):
    """rotation_exp compiled (the same arithmetic: the norm as numpy's, √(w·w))."""
    theta = math.sqrt(np.dot(w, w))
    if theta < 1e-12:
        return np.eye(3)
    k = w / theta
    K = np.zeros((3, 3))
    K[0, 1], K[0, 2], K[1, 0], K[1, 2], K[2, 0], K[2, 1] = -k[2], k[1], k[2], -k[0], -k[1], k[0]
    return np.eye(3) + math.sin(theta) * K + (1.0 - math.cos(theta)) * (K @ K)

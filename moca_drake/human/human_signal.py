"""The human-frame signal every operator source produces at the capture rate.

``segment_poses``: a vector of 23 x 7 = 161 numbers, per MVN segment (MVN order) its origin position
(x, y, z, m) and orientation quaternion (w, x, y, z), in the motion-capture world frame (z up).
``foot_contacts``: 4 numbers (right heel, right toe, left heel, left toe), 1 in contact, 0 not, NaN
unknown. ``emg``: an abstract port holding the raw EMG samples of the frame (an (n, channels) array,
channels in EMG_CHANNELS order) at the EMG sampling rate.
"""

import math

from numba import njit
import numpy as np

from moca_drake.human.body_model import NUM_SEGMENTS

POSE_SIZE = 7 * NUM_SEGMENTS
#: The EMG channels the tele-impedance interface uses: biceps and triceps brachii of the right arm.
EMG_CHANNELS = ("biceps", "triceps")


def pack_poses(positions: np.ndarray, quaternions_wxyz: np.ndarray) -> np.ndarray:
    """(23, 3) positions and (23, 4) quaternions to the 161-vector."""
    return np.hstack([np.asarray(positions, float), np.asarray(quaternions_wxyz, float)]).reshape(-1)


def unpack_poses(x: np.ndarray):
    """The 161-vector to (positions (23, 3), orientations (23, 3, 3)); None if it is not finite or
    a quaternion is degenerate (norm below 1e-6; the others are normalized)."""
    a = np.ascontiguousarray(x, dtype=float).reshape(NUM_SEGMENTS, 7)
    R = np.empty((NUM_SEGMENTS, 3, 3))
    if not _unpack(a, R):
        return None
    return a[:, :3], R


@njit(cache=True)
def frame_valid(x) -> bool:
    """Whether a 161-vector is a frame unpack_poses accepts: every entry finite and every
    quaternion's norm at least 1e-6 (the check of the pose gate and the operator watchdog)."""
    if not math.isfinite(x.dot(x)):
        return False
    for i in range(NUM_SEGMENTS):
        q = x[7 * i + 3:7 * i + 7]
        if q.dot(q) < 1e-12:
            return False
    return True


@njit(cache=True)
def _unpack(a, R):
    """R from the quaternions a[:, 3:] (normalized first); False if any entry of a is not
    finite or a quaternion's norm is below 1e-6."""
    if not np.isfinite(a.ravel().dot(a.ravel())):
        return False
    for i in range(a.shape[0]):
        n = math.sqrt(a[i, 3] ** 2 + a[i, 4] ** 2 + a[i, 5] ** 2 + a[i, 6] ** 2)
        if n < 1e-6:
            return False
        w, x, y, z = a[i, 3] / n, a[i, 4] / n, a[i, 5] / n, a[i, 6] / n
        R[i, 0, 0] = 1 - 2 * (y * y + z * z)
        R[i, 0, 1] = 2 * (x * y - w * z)
        R[i, 0, 2] = 2 * (x * z + w * y)
        R[i, 1, 0] = 2 * (x * y + w * z)
        R[i, 1, 1] = 1 - 2 * (x * x + z * z)
        R[i, 1, 2] = 2 * (y * z - w * x)
        R[i, 2, 0] = 2 * (x * z - w * y)
        R[i, 2, 1] = 2 * (y * z + w * x)
        R[i, 2, 2] = 1 - 2 * (x * x + y * y)
    return True

"""The human-frame signal every operator source produces at the capture rate.

``segment_poses``: a vector of 23 x 7 = 161 numbers, per MVN segment (MVN order) its origin position
(x, y, z, m) and orientation quaternion (w, x, y, z), in the motion-capture world frame (z up).
``foot_contacts``: 4 numbers (right heel, right toe, left heel, left toe), 1 in contact, 0 not, NaN
unknown. ``emg``: an abstract port holding the raw EMG samples of the frame (an (n, channels) array,
channels in EMG_CHANNELS order) at the EMG sampling rate.
"""

import numpy as np

from moca_drake.human.body_model import NUM_SEGMENTS, quaternions_to_matrices

POSE_SIZE = 7 * NUM_SEGMENTS
#: The EMG channels the tele-impedance interface uses: biceps and triceps brachii of the right arm.
EMG_CHANNELS = ("biceps", "triceps")


def pack_poses(positions: np.ndarray, quaternions_wxyz: np.ndarray) -> np.ndarray:
    """(23, 3) positions and (23, 4) quaternions to the 161-vector."""
    return np.hstack([np.asarray(positions, float), np.asarray(quaternions_wxyz, float)]).reshape(-1)


def unpack_poses(x: np.ndarray):
    """The 161-vector to (positions (23, 3), orientations (23, 3, 3)); None if it is not finite or
    a quaternion is degenerate."""
    a = np.asarray(x, float).reshape(NUM_SEGMENTS, 7)
    if not np.all(np.isfinite(a)):
        return None
    norms = np.linalg.norm(a[:, 3:], axis=1)
    if np.any(norms < 1e-6):
        return None
    return a[:, :3], quaternions_to_matrices(a[:, 3:])

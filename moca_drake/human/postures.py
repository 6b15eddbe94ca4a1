"""Postures of the MVN skeleton from joint rotations, random static postures for calibration, and an
individual subject (a body that differs from the anthropometric tables)."""

from dataclasses import replace

from numba import njit
import numpy as np
from scipy.spatial.transform import Rotation

from moca_drake.human.body_model import (
    NUM_SEGMENTS,
    PARENT_INDEX,
    SEGMENTS,
    BodyModel,
    FootPoints,
    ForwardKinematics,
)

#: Random-posture amplitude per segment (rad): the joint rotation relative to the parent is a
#: rotation vector with each component uniform in ±amplitude (legs and feet stay near standing).
POSTURE_AMPLITUDE = {
    "Pelvis": 0.25, "L5": 0.15, "L3": 0.15, "T12": 0.15, "T8": 0.15, "Neck": 0.3, "Head": 0.3,
    "RightShoulder": 0.15, "RightUpperArm": 1.0, "RightForeArm": 0.9, "RightHand": 0.5,
    "LeftShoulder": 0.15, "LeftUpperArm": 1.0, "LeftForeArm": 0.9, "LeftHand": 0.5,
    "RightUpperLeg": 0.3, "RightLowerLeg": 0.35, "RightFoot": 0.3, "RightToe": 0.4,
    "LeftUpperLeg": 0.3, "LeftLowerLeg": 0.35, "LeftFoot": 0.3, "LeftToe": 0.4,
}


def OrientationsFromJointRotations(relative: np.ndarray, R_pelvis: np.ndarray | None = None) -> np.ndarray:
    """World orientations (23, 3, 3) from joint rotations (23, 3, 3) relative to each parent (the
    Pelvis row relative to the world), composed down the MVN tree from the N-pose."""
    R = np.empty((NUM_SEGMENTS, 3, 3))
    _compose(PARENT_INDEX, np.ascontiguousarray(relative, dtype=float),
             np.eye(3) if R_pelvis is None else np.ascontiguousarray(R_pelvis, dtype=float), R)
    return R


@njit(cache=True)
def _compose(parent, relative, R_pelvis, R):
    """R[i] = R[parent[i]] relative[i] down the tree, R[0] = R_pelvis relative[0]."""
    for i in range(R.shape[0]):
        A = R_pelvis if i == 0 else R[parent[i]]
        for a in range(3):
            for b in range(3):
                R[i, a, b] = A[a, 0] * relative[i, 0, b] + A[a, 1] * relative[i, 1, b] + A[a, 2] * relative[i, 2, b]


def StandingPose(model: BodyModel, relative: np.ndarray, yaw: float = 0.0, xy=(0.0, 0.0)):
    """(pelvis position, orientations) for joint rotations ``relative``, placed so that the lowest
    foot point touches the floor and the feet's midpoint is at ``xy``, heading ``yaw``."""
    R = OrientationsFromJointRotations(relative, Rotation.from_euler("z", yaw).as_matrix())
    p = ForwardKinematics(model, np.zeros(3), R)
    feet = FootPoints(model, p, R)
    shift = np.array([xy[0], xy[1], 0.0]) - np.array([feet[:, 0].mean(), feet[:, 1].mean(), feet[:, 2].min()])
    return shift, R


def RandomStaticPosture(rng: np.random.Generator, model: BodyModel, scale: float = 1.0):
    """A random static posture: (pelvis position (3), orientations (23, 3, 3))."""
    amplitude = np.array([POSTURE_AMPLITUDE[name] for name in SEGMENTS]) * scale
    rotvec = rng.uniform(-1.0, 1.0, (NUM_SEGMENTS, 3)) * amplitude[:, None]
    relative = Rotation.from_rotvec(rotvec).as_matrix()
    return StandingPose(model, relative, yaw=rng.uniform(-np.pi, np.pi), xy=rng.uniform(-0.5, 0.5, 2))


def IndividualBody(model: BodyModel, rng: np.random.Generator, mass_spread: float = 0.15,
                   com_spread: float = 0.015, length_spread: float = 0.03) -> BodyModel:
    """A subject whose body differs from the tables: segment masses scaled by up to ±mass_spread
    (renormalized to the same total), centres of mass moved by up to com_spread (m) per axis, and
    joint offsets scaled by up to ±length_spread."""
    masses = model.masses * rng.uniform(1 - mass_spread, 1 + mass_spread, NUM_SEGMENTS)
    masses *= model.masses.sum() / masses.sum()
    coms = model.coms + rng.uniform(-com_spread, com_spread, model.coms.shape)
    offsets = model.offsets * rng.uniform(1 - length_spread, 1 + length_spread, (NUM_SEGMENTS, 1))
    return replace(model, masses=masses, coms=coms, offsets=offsets)

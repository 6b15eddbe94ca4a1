"""The operator's body: the Xsens MVN 23-segment skeleton with de Leva segment masses.

Segments, in MVN order (ids 1-23): Pelvis, L5, L3, T12, T8, Neck, Head, RightShoulder, RightUpperArm,
RightForeArm, RightHand, LeftShoulder, LeftUpperArm, LeftForeArm, LeftHand, RightUpperLeg,
RightLowerLeg, RightFoot, RightToe, LeftUpperLeg, LeftLowerLeg, LeftFoot, LeftToe. Each segment's
frame sits at its proximal joint and, in the neutral standing pose (MVN's N-pose: arms down), is
aligned with the world: x forward, y left, z up (as MVN's calibrated segment frames are).

Geometry: segment lengths as fractions of the stature H after Drillis & Contini, as tabulated by
D. A. Winter, "Biomechanics and Motor Control of Human Movement", Fig. 4.1 (upper arm 0.186 H,
forearm 0.146 H, hand 0.108 H, thigh 0.245 H, shank 0.246 H, ankle height 0.039 H, foot length
0.152 H, shoulder width 0.259 H, hip joint at 0.530 H, C7 at 0.818 H); the spine between hip and C7
is split into the five MVN trunk segments. Masses: de Leva 1996 (REFERENCE_FACTS §7) as % of body
mass, the trunk split as lower (Pelvis), middle (L5, L3) and upper trunk (T12, T8 and the two
clavicles), head+neck split 1:4 between Neck and Head, each foot 4:1 between Foot and Toe. Segment
centres of mass lie on the segment at de Leva's CoM fraction from the proximal joint (trunk and head
pieces at their midpoints, an approximation). An MVNX recording carries the subject's own segment
lengths; then only the mass fractions come from here.
"""

from dataclasses import dataclass, field
import enum

from numba import njit
import numpy as np

SEGMENTS = (
    "Pelvis", "L5", "L3", "T12", "T8", "Neck", "Head",
    "RightShoulder", "RightUpperArm", "RightForeArm", "RightHand",
    "LeftShoulder", "LeftUpperArm", "LeftForeArm", "LeftHand",
    "RightUpperLeg", "RightLowerLeg", "RightFoot", "RightToe",
    "LeftUpperLeg", "LeftLowerLeg", "LeftFoot", "LeftToe",
)
NUM_SEGMENTS = len(SEGMENTS)
INDEX = {name: i for i, name in enumerate(SEGMENTS)}
PARENT = {
    "Pelvis": None, "L5": "Pelvis", "L3": "L5", "T12": "L3", "T8": "T12", "Neck": "T8", "Head": "Neck",
    "RightShoulder": "T8", "RightUpperArm": "RightShoulder", "RightForeArm": "RightUpperArm",
    "RightHand": "RightForeArm",
    "LeftShoulder": "T8", "LeftUpperArm": "LeftShoulder", "LeftForeArm": "LeftUpperArm", "LeftHand": "LeftForeArm",
    "RightUpperLeg": "Pelvis", "RightLowerLeg": "RightUpperLeg", "RightFoot": "RightLowerLeg", "RightToe": "RightFoot",
    "LeftUpperLeg": "Pelvis", "LeftLowerLeg": "LeftUpperLeg", "LeftFoot": "LeftLowerLeg", "LeftToe": "LeftFoot",
}
#: PARENT as indices (the Pelvis's is -1); every parent comes before its children.
PARENT_INDEX = np.array([-1 if PARENT[name] is None else INDEX[PARENT[name]] for name in SEGMENTS], dtype=np.int64)

# Joint offsets: the child's origin in its parent's frame in the N-pose, as multiples of H.
_OFFSETS_H = {
    "L5": (0.0, 0.0, 0.045), "L3": (0.0, 0.0, 0.050), "T12": (0.0, 0.0, 0.050), "T8": (0.0, 0.0, 0.050),
    "Neck": (0.0, 0.0, 0.093), "Head": (0.0, 0.0, 0.050),
    "RightShoulder": (0.0, -0.020, 0.060), "RightUpperArm": (0.0, -0.1095, 0.0),
    "RightForeArm": (0.0, 0.0, -0.186), "RightHand": (0.0, 0.0, -0.146),
    "LeftShoulder": (0.0, 0.020, 0.060), "LeftUpperArm": (0.0, 0.1095, 0.0),
    "LeftForeArm": (0.0, 0.0, -0.186), "LeftHand": (0.0, 0.0, -0.146),
    "RightUpperLeg": (0.0, -0.052, 0.0), "RightLowerLeg": (0.0, 0.0, -0.245), "RightFoot": (0.0, 0.0, -0.246),
    "RightToe": (0.080, 0.0, -0.035),
    "LeftUpperLeg": (0.0, 0.052, 0.0), "LeftLowerLeg": (0.0, 0.0, -0.245), "LeftFoot": (0.0, 0.0, -0.246),
    "LeftToe": (0.080, 0.0, -0.035),
}
HIP_HEIGHT_H = 0.530
# Segment end vectors (proximal joint to distal end, N-pose, multiples of H) for segments with no
# child on their axis: head top, hand tip, toe tip.
_ENDS_H = {"Head": (0.0, 0.0, 0.132), "RightHand": (0.0, 0.0, -0.108), "LeftHand": (0.0, 0.0, -0.108),
           "RightToe": (0.032, 0.0, -0.004), "LeftToe": (0.032, 0.0, -0.004)}
#: Foot contact points: heel in the Foot frame, toe tip in the Toe frame (multiples of H).
HEEL_H = (-0.040, 0.0, -0.039)
TOE_TIP_H = (0.032, 0.0, -0.004)


class Sex(enum.Enum):
    kMale = "male"
    kFemale = "female"


# de Leva 1996, % of body mass (male, female).
_DE_LEVA_MASS = {
    "head": (6.94, 6.68), "upper_trunk": (15.96, 15.45), "middle_trunk": (16.33, 14.65),
    "lower_trunk": (11.17, 12.47), "upper_arm": (2.71, 2.55), "forearm": (1.62, 1.38), "hand": (0.61, 0.56),
    "thigh": (14.16, 14.78), "shank": (4.33, 4.81), "foot": (1.37, 1.29),
}
# de Leva CoM position, % of segment length from the proximal joint (male, female).
_DE_LEVA_COM = {"upper_arm": (57.72, 57.54), "forearm": (45.74, 45.59), "hand": (79.00, 74.74),
                "thigh": (40.95, 36.12), "shank": (43.95, 43.52), "foot": (44.15, 40.14)}


def _mass_fractions(sex: Sex) -> np.ndarray:
    k = 0 if sex is Sex.kMale else 1
    m = {name: v[k] / 100.0 for name, v in _DE_LEVA_MASS.items()}
    f = {
        "Pelvis": m["lower_trunk"], "L5": m["middle_trunk"] / 2, "L3": m["middle_trunk"] / 2,
        "T12": m["upper_trunk"] * 0.31, "T8": m["upper_trunk"] * 0.63,
        "RightShoulder": m["upper_trunk"] * 0.03, "LeftShoulder": m["upper_trunk"] * 0.03,
        "Neck": m["head"] * 0.2, "Head": m["head"] * 0.8,
    }
    for side in ("Right", "Left"):
        f[f"{side}UpperArm"] = m["upper_arm"]
        f[f"{side}ForeArm"] = m["forearm"]
        f[f"{side}Hand"] = m["hand"]
        f[f"{side}UpperLeg"] = m["thigh"]
        f[f"{side}LowerLeg"] = m["shank"]
        f[f"{side}Foot"] = m["foot"] * 0.8
        f[f"{side}Toe"] = m["foot"] * 0.2
    fractions = np.array([f[name] for name in SEGMENTS])
    return fractions / fractions.sum()  # de Leva's table sums to 100.0 % (male) / 100.0 % (female)


@dataclass
class Subject:
    """An operator: stature, body mass, sex."""

    height: float = 1.75  # m
    mass: float = 75.0  # kg
    sex: Sex = Sex.kMale


@dataclass
class BodyModel:
    """Segment geometry and mass distribution of one subject (N-pose, segment frames)."""

    subject: Subject
    #: (23, 3) origin of each segment in its parent's frame (the Pelvis row is unused).
    offsets: np.ndarray
    #: (23,) segment masses (kg).
    masses: np.ndarray
    #: (23, 3) segment centres of mass in their own frames.
    coms: np.ndarray
    #: Heel (Foot frame) and toe tip (Toe frame) contact points.
    heel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    toe_tip: np.ndarray = field(default_factory=lambda: np.zeros(3))
    #: Height of the Pelvis origin (mid-hip) above the floor in the N-pose.
    hip_height: float = 0.0

    @property
    def total_mass(self) -> float:
        return float(self.masses.sum())

    def segment_length(self, name: str) -> float:
        """Distance from a segment's proximal joint to its distal joint (or end)."""
        return float(np.linalg.norm(self._end(INDEX[name])))

    def distal_offset(self, i: int) -> np.ndarray:
        """Segment ``i``'s distal end (its child's origin on its axis, or its own end) in its frame."""
        return np.array(self._end(i), float)

    def _end(self, i: int) -> np.ndarray:
        name = SEGMENTS[i]
        children = [INDEX[c] for c, p in PARENT.items() if p == name]
        axial = [c for c in children if not SEGMENTS[c].endswith(("Shoulder", "UpperLeg"))]
        if axial:
            return self.offsets[axial[0]]
        return np.asarray(_ENDS_H.get(name, (0.0, 0.0, 0.0))) * self.subject.height


def MakeBodyModel(subject: Subject | None = None) -> BodyModel:
    """The nominal (anthropometric) body model of ``subject``."""
    subject = subject or Subject()
    H = subject.height
    if not (1.0 < H < 2.5 and 20.0 < subject.mass < 250.0):
        raise ValueError(f"Subject out of range: height {H} m, mass {subject.mass} kg.")
    offsets = np.zeros((NUM_SEGMENTS, 3))
    for name, o in _OFFSETS_H.items():
        offsets[INDEX[name]] = np.asarray(o) * H
    model = BodyModel(subject=subject, offsets=offsets, masses=_mass_fractions(subject.sex) * subject.mass,
                      coms=np.zeros((NUM_SEGMENTS, 3)), heel=np.asarray(HEEL_H) * H,
                      toe_tip=np.asarray(TOE_TIP_H) * H, hip_height=HIP_HEIGHT_H * H)
    k = 0 if subject.sex is Sex.kMale else 1
    for i, name in enumerate(SEGMENTS):
        kind = next((key for key in _DE_LEVA_COM if name.endswith(
            {"upper_arm": "UpperArm", "forearm": "ForeArm", "hand": "Hand", "thigh": "UpperLeg",
             "shank": "LowerLeg", "foot": "Foot"}[key])), None)
        end = model._end(i)
        model.coms[i] = end * (_DE_LEVA_COM[kind][k] / 100.0 if kind else 0.5)
    return model


def BodyModelFromOffsets(offsets: np.ndarray, height: float, mass: float, sex: Sex = Sex.kMale,
                         heel: np.ndarray | None = None, toe_tip: np.ndarray | None = None) -> BodyModel:
    """A subject's body model from their measured joint offsets (23, 3; each child's origin in its
    parent's segment frame, this project's frames): de Leva masses for ``mass``, centres of mass at
    de Leva's fractions along the measured segments, heel and toe points as given or scaled with
    ``height``."""
    nominal = MakeBodyModel(Subject(height=height, mass=mass, sex=sex))
    model = BodyModel(subject=nominal.subject, offsets=np.asarray(offsets, float).copy(), masses=nominal.masses,
                      coms=nominal.coms.copy(), heel=nominal.heel if heel is None else np.asarray(heel, float),
                      toe_tip=nominal.toe_tip if toe_tip is None else np.asarray(toe_tip, float),
                      hip_height=nominal.hip_height)
    for i in range(NUM_SEGMENTS):  # keep de Leva's fraction along the subject's own segment
        nominal_end, end = nominal._end(i), model._end(i)
        n0 = np.linalg.norm(nominal_end)
        if n0 > 0 and np.linalg.norm(end) > 0:
            model.coms[i] = end * (np.linalg.norm(nominal.coms[i]) / n0)
    return model


@njit(cache=True)
def _forward_kinematics(parent, offsets, p_pelvis, R, p):
    p[0] = p_pelvis
    for i in range(1, p.shape[0]):
        j = parent[i]
        for a in range(3):
            p[i, a] = p[j, a] + R[j, a, 0] * offsets[i, 0] + R[j, a, 1] * offsets[i, 1] + R[j, a, 2] * offsets[i, 2]


def ForwardKinematics(model: BodyModel, p_pelvis: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Segment origins (23, 3) in the world from the pelvis origin and the segment orientations
    R (23, 3, 3), world-from-segment: p_child = p_parent + R_parent · offset_child."""
    p = np.empty((NUM_SEGMENTS, 3))
    _forward_kinematics(PARENT_INDEX, np.ascontiguousarray(model.offsets, dtype=float), np.asarray(p_pelvis, float),
                        np.ascontiguousarray(R, dtype=float), p)
    return p


def CenterOfMass(model: BodyModel, positions: np.ndarray, R: np.ndarray) -> np.ndarray:
    """The whole-body centre of mass from segment origins (23, 3) and orientations (23, 3, 3)."""
    c = positions + np.einsum("ijk,ik->ij", R, model.coms)
    return model.masses @ c / model.masses.sum()


def FootPoints(model: BodyModel, positions: np.ndarray, R: np.ndarray) -> np.ndarray:
    """World positions (4, 3) of the right heel, right toe tip, left heel, left toe tip."""
    out = []
    for side in ("Right", "Left"):
        f, t = INDEX[f"{side}Foot"], INDEX[f"{side}Toe"]
        out.append(positions[f] + R[f] @ model.heel)
        out.append(positions[t] + R[t] @ model.toe_tip)
    return np.array(out)

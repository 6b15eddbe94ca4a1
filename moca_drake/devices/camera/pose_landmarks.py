"""A camera's human pose (MediaPipe Pose's 33 metric world landmarks, devices/camera/landmark_frames.py) as
the 23-segment MVN body the human side takes.

MediaPipe's pose world landmarks are metric, in the camera's axes (x to the image's right, y down,
z away from the camera) with their origin at the hips' midpoint. Turned into a z-up world
(CAMERA_TO_WORLD: x towards the camera, y to the image's right, z up), a person facing the camera
faces +x with their left to +y, as in MVN's frames. The mapping (SegmentPosesFromLandmarks):

- The camera's tilt: a leveling rotation (LevelingFromLandmarks) takes the standing person's
  axis (mid-ankles to mid-shoulders, median over the calibration frames) to the vertical. The
  person is asked to stand upright then, as for an MVN calibration.
- Orientations from landmark pairs, each frame: the pelvis from the hips (y: right hip to left hip)
  and the trunk's axis; the thorax (T8) from the shoulders and the trunk's axis; L5, L3 and T12
  interpolated between the two (MediaPipe sees no spine: an approximation); the clavicles
  (RightShoulder, LeftShoulder) and the neck turn with the thorax (no landmark moves them); the
  head from the ears and the nose. Upper arm and forearm: their long axes from shoulder, elbow and
  wrist, the elbow's flexion axis (the two segments' normal) as their y axis, the thorax's where
  the arm is straight. Hand: wrist to the index and pinky knuckles. Thigh and shank as the arm's,
  the knee's flexion axis as y (the pelvis's where the leg is straight); foot: heel to foot index;
  the toes turn with the foot (foot index is the only toe landmark).
- Positions by forward kinematics of the calibrated body model (BodyModelFromLandmarks: the
  subject's limb lengths, hip and shoulder widths and trunk length measured from the landmarks,
  the rest scaled from the nominal body), so segment lengths are rigid as in MVN's model; the
  pelvis is placed so that the feet's midpoint stays where it stood at calibration (MediaPipe
  gives no position in the room: a person leaning over still feet, not one walking) and the
  lowest heel or toe point touches the floor (z = 0).

Orientation error from these approximations is of the order of the landmarks' own (a few cm on
the limbs, more at the spine and the hands).
"""

from dataclasses import dataclass
import enum
import math

import numpy as np

from moca_drake.devices.camera.landmark_frames import (CAMERA_TO_WORLD, LM, MIN_LIMB_VISIBILITY,
                                                MIN_VISIBILITY, NUM_LANDMARKS, REQUIRED, UPPER_REQUIRED,
                                                LandmarkFrames, hand_closure)
from moca_drake.errors import InputError
from moca_drake.human.body_model import (INDEX, NUM_SEGMENTS, BodyModel, BodyModelFromOffsets, ForwardKinematics,
                                         MakeBodyModel, Subject)
from moca_drake.rotations import rotation_exp, rotation_log


def _shoulder_over_ankle() -> float:
    """The nominal body's shoulder joints' height over its ankles, as a fraction of the stature."""
    body = MakeBodyModel(Subject(height=2.0))
    trunk = sum(body.offsets[INDEX[s], 2] for s in ("L5", "L3", "T12", "T8", "RightShoulder"))
    ankle = body.hip_height + body.offsets[INDEX["RightLowerLeg"], 2] + body.offsets[INDEX["RightFoot"], 2]
    return float(body.hip_height + trunk - ankle) / 2.0


_SHOULDER_OVER_ANKLE_H = _shoulder_over_ankle()
#: MediaPipe's shoulder-to-wrist length (upper arm and forearm) as a fraction of the stature that
#: the whole-body calibration gives: 0.295 for both people of tests/data seen whole (Drillis and
#: Contini's joint centres give 0.332: MediaPipe's shoulder and wrist points lie inside theirs).
#: The upper-body calibration takes the stature from it, so both calibrations agree.
_ARM_H = 0.295
#: A hand's relaxed ratio is measured on at least this many frames that show it (hands are found
#: in fewer frames than the body; a handful of frames is no measure).
HAND_CALIBRATION_FRAMES = 5


class _Degenerate(Exception):
    """Landmarks that define no frame (coincident points): the frame shows no person."""


def _unit(v, fallback=None):
    n = float(np.linalg.norm(v))
    if n < 1e-9:
        return fallback
    return v / n


def _frame_from_zy(z, y_hint) -> np.ndarray:
    """Rotation with z along ``z`` and y the part of ``y_hint`` orthogonal to it (x = y × z)."""
    z = _unit(z)
    if z is None:
        raise _Degenerate
    y = _unit(y_hint - y_hint.dot(z) * z)
    if y is None:  # the hint along z: any orthogonal direction
        y = _unit(np.cross(z, [1.0, 0.0, 0.0]), _unit(np.cross(z, [0.0, 1.0, 0.0])))
    return np.column_stack([np.cross(y, z), y, z])


def _frame_from_xy(x, y_hint) -> np.ndarray:
    """Rotation with x along ``x`` and y the part of ``y_hint`` orthogonal to it (z = x × y)."""
    x = _unit(x)
    if x is None:
        raise _Degenerate
    y = _unit(y_hint - y_hint.dot(x) * x)
    if y is None:
        y = _unit(np.cross([0.0, 0.0, 1.0], x), _unit(np.cross([0.0, 1.0, 0.0], x)))
    return np.column_stack([x, y, np.cross(x, y)])


def _slerp(Ra, Rb, s) -> np.ndarray:
    """The rotation a fraction ``s`` of the way from Ra to Rb."""
    return rotation_exp(s * rotation_log(Rb @ Ra.T)) @ Ra


def _swing(z_from, z_to, v) -> np.ndarray:
    """``v`` turned by the smallest rotation taking the unit vector ``z_from`` to the direction
    ``z_to`` (a half turn about v's normal where they are opposite)."""
    a, b = _unit(z_from), _unit(z_to)
    if a is None or b is None:
        raise _Degenerate
    axis = np.cross(a, b)
    s, c = float(np.linalg.norm(axis)), float(a.dot(b))
    if s < 1e-9:
        return v if c > 0 else -v + 2.0 * v.dot(a) * a  # a half turn about an axis orthogonal to a and v
    k = axis / s
    return v * c + np.cross(k, v) * s + k * k.dot(v) * (1.0 - c)


def _hinge_axis(a, b, c, frame, sign) -> np.ndarray:
    """The y axis of a limb's two segments a→b and b→c hinged at ``b``: their normal (``sign``
    +1 for the elbow, which flexes forward, −1 for the knee, which flexes back); where the limb is
    nearly straight, the parent ``frame``'s y axis swung with the limb from the parent's z axis
    (an arm hanging has the thorax's y, an arm raised sideways the thorax's −z); blended between
    the two over the last 15° of straightening."""
    u, f = b - a, c - b
    n = sign * np.cross(f, u)
    s = float(np.linalg.norm(n) / max(np.linalg.norm(u) * np.linalg.norm(f), 1e-12))  # sin of the bend
    w = min(1.0, s / math.sin(math.radians(15.0)))
    fallback = _swing(frame[:, 2], a - b, frame[:, 1])
    if w <= 0.0:
        return fallback
    return w * n / max(float(np.linalg.norm(n)), 1e-12) + (1.0 - w) * fallback


def _world(frame: np.ndarray, level: np.ndarray) -> np.ndarray:
    """Landmarks (33, 3) in camera axes → the leveled z-up world."""
    return frame @ (level @ CAMERA_TO_WORLD).T


def LevelingFromLandmarks(frames: LandmarkFrames, which=None, upper_body: bool = False) -> np.ndarray:
    """The rotation that takes the standing person's axis (mid-ankles to mid-shoulders, the median
    over the frames ``which``, default every seen one) to the world's vertical (``upper_body``: the
    trunk's, mid-hips to mid-shoulders, of a person sitting upright); an InputError naming the
    source if no frame shows the person, or if the camera would be tilted by more than 45°."""
    seen = frames.seen(upper_body) if which is None else which & frames.seen(upper_body)
    if not np.any(seen):
        raise InputError(f"{frames.source}: no frame shows the whole person (shoulders to feet, visibility "
                         f"≥ {MIN_VISIBILITY}, the arms' ≥ {MIN_LIMB_VISIBILITY}): stand in full view of the camera.")
    W = frames.world[seen] @ CAMERA_TO_WORLD.T
    low = "hip" if upper_body else "ankle"
    axis = 0.5 * (W[:, LM["left_shoulder"]] + W[:, LM["right_shoulder"]]) - 0.5 * (
        W[:, LM[f"left_{low}"]] + W[:, LM[f"right_{low}"]])
    a = _unit(np.median(axis, axis=0))
    if a is None:
        raise InputError(f"{frames.source}: the shoulders and the ankles coincide in the calibration frames: "
                         "not a standing person.")
    level = LevelingFromAxis(a)
    if level is None:
        angle = math.degrees(math.acos(max(-1.0, min(1.0, float(a[2])))))
        raise InputError(f"{frames.source}: the person's axis is {angle:.0f}° from the camera's "
                         "vertical in the calibration: stand (or sit) upright, the camera upright.")
    return level


def StandingAxis(world: np.ndarray, upper_body: bool = False) -> np.ndarray:
    """A frame's standing axis (33, 3 camera axes → the world's axes, not leveled): mid-ankles to
    mid-shoulders (``upper_body``: mid-hips to mid-shoulders)."""
    W = np.asarray(world, float) @ CAMERA_TO_WORLD.T
    low = "hip" if upper_body else "ankle"
    return 0.5 * (W[LM["left_shoulder"]] + W[LM["right_shoulder"]]) - 0.5 * (W[LM[f"left_{low}"]] + W[LM[f"right_{low}"]])


def LevelingFromAxis(a: np.ndarray, max_deg: float = 45.0):
    """The rotation taking the direction ``a`` (the world's axes) to the vertical, the smallest
    one; None if ``a`` is more than ``max_deg`` from it (no camera is held that crooked)."""
    a = _unit(np.asarray(a, float))
    if a is None:
        return None
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(a, z)
    s, c = float(np.linalg.norm(v)), float(a.dot(z))
    if s < 1e-12:
        return np.eye(3)
    K = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]]) / s
    angle = math.atan2(s, c)
    if angle > math.radians(max_deg):
        return None
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def BodyModelFromLandmarks(frames: LandmarkFrames, mass: float, which=None, level=None,
                           upper_body: bool = False) -> BodyModel:
    """The subject's body model from the landmarks of the calibration frames ``which`` (default
    every seen one): medians of the upper arm, forearm, thigh and shank lengths (both sides
    averaged), of the hip and shoulder widths and of the trunk (mid-hips to mid-shoulders); the
    stature from the standing height of the shoulder joints over the ankles (0.746 H in the
    nominal body, after Drillis & Contini); the other offsets the nominal body's at that stature; de Leva
    masses for ``mass``. ``upper_body``: the arms and the shoulders' width measured; the stature
    from the arm's length (MediaPipe's shoulder to wrist is 0.295 of it, _ARM_H), the trunk and
    the legs the nominal body's."""
    seen = frames.seen(upper_body) if which is None else which & frames.seen(upper_body)
    if not np.any(seen):
        raise InputError(f"{frames.source}: no frame shows the whole person to calibrate the body.")
    level = LevelingFromLandmarks(frames, which, upper_body) if level is None else level
    W = np.array([_world(f, level) for f in frames.world[seen]])

    def dist(a, b):
        return float(np.median(np.linalg.norm(W[:, LM[a]] - W[:, LM[b]], axis=1)))

    def both(a, b):
        return 0.5 * (dist(f"left_{a}", f"left_{b}") + dist(f"right_{a}", f"right_{b}"))

    mid = lambda a: 0.5 * (W[:, LM[f"left_{a}"]] + W[:, LM[f"right_{a}"]])  # noqa: E731
    upper, fore = both("shoulder", "elbow"), both("elbow", "wrist")
    if upper_body:
        height = (upper + fore) / _ARM_H
    else:
        height = float(np.median(mid("shoulder")[:, 2] - mid("ankle")[:, 2])) / _SHOULDER_OVER_ANKLE_H
    if not 1.0 < height < 2.5:
        raise InputError(f"{frames.source}: the person's stature from the landmarks is {height:.2f} m, outside "
                         "1.0-2.5 m: not a standing person in full view.")
    nominal = MakeBodyModel(Subject(height=height, mass=mass))
    o = nominal.offsets.copy()
    trunk_nominal = sum(nominal.offsets[INDEX[s], 2] for s in ("L5", "L3", "T12", "T8", "RightShoulder"))
    shoulders = dist("left_shoulder", "right_shoulder")
    if upper_body:  # the legs and the trunk not in view: the nominal body's
        thigh, shank = -nominal.offsets[INDEX["RightLowerLeg"], 2], -nominal.offsets[INDEX["RightFoot"], 2]
        hips, trunk = 2.0 * abs(nominal.offsets[INDEX["RightUpperLeg"], 1]), trunk_nominal
    else:
        thigh, shank = both("hip", "knee"), both("knee", "ankle")
        hips = dist("left_hip", "right_hip")
        trunk = float(np.median(mid("shoulder")[:, 2] - mid("hip")[:, 2]))
    for s in ("L5", "L3", "T12", "T8"):
        o[INDEX[s], 2] *= trunk / trunk_nominal
    for side, sign in (("Right", -1.0), ("Left", 1.0)):
        o[INDEX[f"{side}Shoulder"], 2] *= trunk / trunk_nominal
        o[INDEX[f"{side}UpperArm"], 1] = sign * max(0.5 * shoulders - abs(o[INDEX[f"{side}Shoulder"], 1]), 0.02)
        o[INDEX[f"{side}ForeArm"]] = [0.0, 0.0, -upper]
        o[INDEX[f"{side}Hand"]] = [0.0, 0.0, -fore]
        o[INDEX[f"{side}UpperLeg"]] = [0.0, sign * 0.5 * hips, 0.0]
        o[INDEX[f"{side}LowerLeg"]] = [0.0, 0.0, -thigh]
        o[INDEX[f"{side}Foot"]] = [0.0, 0.0, -shank]
    return BodyModelFromOffsets(o, height, mass)


@dataclass
class LandmarkMapping:
    """What maps one frame of landmarks onto the body: the leveling, the body, the feet's anchor."""

    level: np.ndarray  # (3, 3) camera tilt removed (LevelingFromLandmarks)
    body: BodyModel
    anchor: np.ndarray  # (2,) where the feet's midpoint stands in the world (x, y)
    # The person's relaxed finger ratios (right, left): their hands' closure 0 (hand_closure);
    # NaN for a hand not yet calibrated (not seen relaxed: its closure is unknown, NaN).
    hands_relaxed: tuple = (math.nan, math.nan)
    # Only the upper body in view: the trunk upright, turning with the shoulders; the legs hang
    # from the pelvis; no feet (Locomotion's input stays neutral, as an upper-body suit's).
    upper_body: bool = False

    def closures(self, right_ratio: float, left_ratio: float) -> tuple[float, float]:
        """The hands' closures from their finger ratios: NaN where the hand is unseen or was
        never seen relaxed (no calibration of that hand: what a fist is for it is unknown)."""
        return tuple(hand_closure(r, relaxed) if math.isfinite(relaxed) else math.nan
                     for r, relaxed in zip((right_ratio, left_ratio), self.hands_relaxed))


def MakeLandmarkMapping(frames: LandmarkFrames, mass: float, which=None, upper_body: bool | None = None
                        ) -> LandmarkMapping:
    """The mapping calibrated on the frames ``which`` (default every seen one) of a standing person,
    hands relaxed: the leveling, the body model, the feet's midpoint placed at the world's origin,
    and the hands' relaxed finger ratios (medians; NaN for a hand not seen: uncalibrated).
    ``upper_body`` None: the whole body if some calibration frame shows it, else the upper body."""
    if upper_body is None:
        full = frames.seen() if which is None else which & frames.seen()
        upper_body = not np.any(full)
    level = LevelingFromLandmarks(frames, which, upper_body)
    body = BodyModelFromLandmarks(frames, mass, which, level, upper_body)
    seen = frames.seen(upper_body) if which is None else which & frames.seen(upper_body)
    relaxed = []
    for ratios in (frames.right_hand, frames.left_hand):
        r = np.asarray(ratios, float)[seen] if len(ratios) else np.zeros(0)
        r = r[np.isfinite(r)]
        relaxed.append(float(np.median(r)) if r.size >= HAND_CALIBRATION_FRAMES else math.nan)
    return LandmarkMapping(level=level, body=body, anchor=np.zeros(2), hands_relaxed=tuple(relaxed),
                           upper_body=bool(upper_body))


class Drop(enum.IntEnum):
    """Why a camera frame gives no body (counted per reason: operator_rejected_frames)."""

    kNone = 0  # the frame is mapped
    kNotSeen = 1  # a landmark the mapping needs not finite or below its visibility (LandmarkFrames.seen)
    kImpossible = 2  # limbs no person of the calibrated body has (_Impossible)
    kDegenerate = 3  # landmarks that define no frame (coincident points)


#: What no person of the calibrated body can show, whatever a monocular estimate's error: the
#: limbs as a whole (the median of the eight limb lengths over the calibrated body's) scaled by
#: more than SCALE_RANGE (someone else detected, a collapsed or exploded estimate), or one limb
#: beyond LIMB_RANGE of its calibrated length. The lifting keeps every length rigid at its
#: calibrated value, so within these bounds a limb's apparent length changes nothing but its
#: direction. Measured on the real people of tests/data (docs/operators.md: one-leg stance,
#: walking toward the camera, seated at a desk, signing, dancing): single limbs within 0.43-1.38
#: of the calibration (a foreshortened shank or forearm), their median within 0.89-1.10; a frame
#: of half size (the fault matrix) is refused.
SCALE_RANGE = (0.6, 1.6)
LIMB_RANGE = (0.35, 2.5)


def MapLandmarks(landmarks: np.ndarray, mapping: LandmarkMapping, seen: bool = True):
    """One frame of pose world landmarks (33, 3, camera axes) → ((positions (23, 3), orientations
    (23, 3, 3)) or None, Drop): the 23 segments' origins and orientations (world from segment,
    this project's frames) as the module docstring describes, or why there is none: ``seen``
    False or a required landmark not finite (kNotSeen), limbs no person of this body has
    (kImpossible), or landmarks that define no frame (kDegenerate)."""
    L = np.asarray(landmarks, float)
    required = UPPER_REQUIRED if mapping.upper_body else REQUIRED
    if not seen or L.shape != (NUM_LANDMARKS, 3) or not np.all(np.isfinite(L[[LM[n] for n in required]])):
        return None, Drop.kNotSeen
    if _Impossible(_world(L, mapping.level), mapping.body, mapping.upper_body):
        return None, Drop.kImpossible
    try:
        positions, R = _segment_poses(L, mapping)
    except _Degenerate:
        return None, Drop.kDegenerate
    if not (np.all(np.isfinite(positions)) and np.all(np.isfinite(R))):
        return None, Drop.kDegenerate
    return (positions, R), Drop.kNone


def SegmentPosesFromLandmarks(landmarks: np.ndarray, mapping: LandmarkMapping):
    """MapLandmarks' poses: (positions, orientations), or None where the frame gives no body."""
    return MapLandmarks(landmarks, mapping)[0]


#: The limbs whose landmark lengths are compared with the calibrated body: (landmark, landmark,
#: the segment whose offset is that length).
_LIMBS = tuple((f"{s}_{a}", f"{s}_{b}", f"{side}{segment}") for s, side in (("left", "Left"), ("right", "Right"))
               for a, b, segment in (("shoulder", "elbow", "ForeArm"), ("elbow", "wrist", "Hand"),
                                     ("hip", "knee", "LowerLeg"), ("knee", "ankle", "Foot")))


def LimbRatios(W: np.ndarray, body: BodyModel, upper_body: bool = False) -> np.ndarray:
    """Each limb's landmark length (leveled landmarks ``W``) over the calibrated body's: upper
    arms, forearms and (not ``upper_body``) thighs and shanks."""
    out = []
    for a, b, segment in _LIMBS:
        if upper_body and ("Leg" in segment or segment.endswith("Foot")):
            continue
        expected = float(np.linalg.norm(body.offsets[INDEX[segment]]))
        out.append(float(np.linalg.norm(W[LM[a]] - W[LM[b]])) / max(expected, 1e-9))
    return np.array(out)


def ImpossibleLimbs(landmarks: np.ndarray, mapping: LandmarkMapping) -> bool:
    """Whether a frame's landmarks (33, 3, camera axes) show limbs no person of the calibrated
    body has (SCALE_RANGE, LIMB_RANGE); NaN limbs count as impossible."""
    with np.errstate(invalid="ignore"):
        return _Impossible(_world(np.asarray(landmarks, float), mapping.level), mapping.body, mapping.upper_body)


def _Impossible(W: np.ndarray, body: BodyModel, upper_body: bool = False) -> bool:
    """Whether a frame's limbs are what no person of the calibrated body shows (SCALE_RANGE,
    LIMB_RANGE)."""
    r = LimbRatios(W, body, upper_body)
    scale = float(np.median(r))
    return not (SCALE_RANGE[0] <= scale <= SCALE_RANGE[1]
                and np.all((r >= LIMB_RANGE[0]) & (r <= LIMB_RANGE[1])))


def _segment_poses(L: np.ndarray, mapping: LandmarkMapping):
    W = _world(L, mapping.level)
    p = {name: W[i] for name, i in LM.items()}
    mid = lambda a: 0.5 * (p[f"left_{a}"] + p[f"right_{a}"])  # noqa: E731
    upper_body = mapping.upper_body
    R = np.tile(np.eye(3), (NUM_SEGMENTS, 1, 1))
    if upper_body:  # the hips only estimated: the trunk upright, turning with the shoulders
        thorax = _frame_from_zy(np.array([0.0, 0.0, 1.0]), p["left_shoulder"] - p["right_shoulder"])
        pelvis = thorax
    else:
        trunk_axis = mid("shoulder") - mid("hip")
        pelvis = _frame_from_zy(trunk_axis, p["left_hip"] - p["right_hip"])
        thorax = _frame_from_zy(trunk_axis, p["left_shoulder"] - p["right_shoulder"])
    R[INDEX["Pelvis"]] = pelvis
    for name, s in (("L5", 0.25), ("L3", 0.5), ("T12", 0.75)):
        R[INDEX[name]] = _slerp(pelvis, thorax, s)
    for name in ("T8", "Neck", "RightShoulder", "LeftShoulder"):
        R[INDEX[name]] = thorax
    ears = p["left_ear"] - p["right_ear"]
    if np.all(np.isfinite(ears)) and np.all(np.isfinite(p["nose"])):
        forward = p["nose"] - 0.5 * (p["left_ear"] + p["right_ear"])
        R[INDEX["Head"]] = _frame_from_xy(forward, ears)  # x forward, y from the right ear to the left
    else:
        R[INDEX["Head"]] = thorax
    for side, s in (("Right", "right"), ("Left", "left")):
        sh, el, wr = p[f"{s}_shoulder"], p[f"{s}_elbow"], p[f"{s}_wrist"]
        axis = _hinge_axis(sh, el, wr, thorax, 1.0)
        R[INDEX[f"{side}UpperArm"]] = _frame_from_zy(sh - el, axis)
        R[INDEX[f"{side}ForeArm"]] = _frame_from_zy(el - wr, axis)
        knuckles = 0.5 * (p[f"{s}_index"] + p[f"{s}_pinky"])
        if np.all(np.isfinite(knuckles)) and np.linalg.norm(knuckles - wr) > 1e-3:
            Rh = _frame_from_zy(wr - knuckles, np.cross(wr - knuckles, p[f"{s}_index"] - p[f"{s}_pinky"]))
            R[INDEX[f"{side}Hand"]] = Rh
        else:
            R[INDEX[f"{side}Hand"]] = R[INDEX[f"{side}ForeArm"]]
        if upper_body:  # the legs hang from the pelvis, as an upper-body suit's
            for segment in ("UpperLeg", "LowerLeg", "Foot", "Toe"):
                R[INDEX[f"{side}{segment}"]] = pelvis
            continue
        hip, knee, ankle = p[f"{s}_hip"], p[f"{s}_knee"], p[f"{s}_ankle"]
        axis = _hinge_axis(hip, knee, ankle, pelvis, -1.0)
        R[INDEX[f"{side}UpperLeg"]] = _frame_from_zy(hip - knee, axis)
        R[INDEX[f"{side}LowerLeg"]] = _frame_from_zy(knee - ankle, axis)
        foot = _frame_from_xy(p[f"{s}_foot_index"] - p[f"{s}_heel"], axis)
        R[INDEX[f"{side}Foot"]] = foot
        R[INDEX[f"{side}Toe"]] = foot
    body = mapping.body
    positions = ForwardKinematics(body, np.zeros(3), R)
    feet = []
    for side in ("Right", "Left"):
        f, t = INDEX[f"{side}Foot"], INDEX[f"{side}Toe"]
        feet += [positions[f] + R[f] @ body.heel, positions[t] + R[t] @ body.toe_tip]
    feet = np.array(feet)
    shift = np.array([*(mapping.anchor - 0.5 * (positions[INDEX["RightFoot"], :2] + positions[INDEX["LeftFoot"], :2])),
                      -feet[:, 2].min()])
    return positions + shift, R


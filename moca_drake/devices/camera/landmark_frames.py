"""A camera's view of a person, as MediaPipe gives it: the 33 pose landmarks' layout, the frames of a
recording or a session (LandmarkFrames) and their files (SaveLandmarks, LoadLandmarks), and a hand's
closure from MediaPipe Hands' 21 landmarks. The mapping onto the body is pose_landmarks.py's.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
import zipfile

import numpy as np

from moca_drake.errors import InputError

#: MediaPipe Pose's landmarks (its PoseLandmark enum), index by name.
LANDMARKS = ("nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
             "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
             "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
             "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip", "right_hip",
             "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel", "right_heel",
             "left_foot_index", "right_foot_index")
LM = {name: i for i, name in enumerate(LANDMARKS)}
NUM_LANDMARKS = len(LANDMARKS)

#: Camera axes (x right, y down, z away) → the z-up world of the body (x towards the camera).
CAMERA_TO_WORLD = np.array([[0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

#: The landmarks the mapping needs. The trunk's and the legs' must be seen with at least
#: MIN_VISIBILITY (MediaPipe's likelihood that a landmark is in view and not occluded), the arms'
#: with at least MIN_LIMB_VISIBILITY: an elbow hidden behind the body is still estimated, and the
#: person is still there; below these (out of view, turned away, hidden) the frame is lost (a
#: lost operator).
REQUIRED = ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
            "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel",
            "right_heel", "left_foot_index", "right_foot_index")
LIMBS = ("left_elbow", "right_elbow", "left_wrist", "right_wrist")
MIN_VISIBILITY = 0.5
MIN_LIMB_VISIBILITY = 0.2
_THRESHOLDS = np.array([MIN_LIMB_VISIBILITY if name in LIMBS else MIN_VISIBILITY for name in REQUIRED])
#: An upper body in view (a person seated at a laptop, the legs under the desk or out of the
#: picture): the shoulders seen, the arms as above, the hips only estimated (MediaPipe's origin).
UPPER_REQUIRED = ("left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
                  "left_hip", "right_hip")
_UPPER_THRESHOLDS = np.array([0.0 if name.endswith("hip") else MIN_LIMB_VISIBILITY if name in LIMBS
                              else MIN_VISIBILITY for name in UPPER_REQUIRED])

# MediaPipe Hands' landmarks used for the closure: the wrist, each finger's knuckle (MCP) and tip.
_HAND_WRIST = 0
_HAND_MCP = (5, 9, 13, 17)
_HAND_TIP = (8, 12, 16, 20)
#: A hand's finger ratio: fingertip-to-wrist over knuckle-to-wrist distance, averaged over the four
#: fingers (finger_ratio). Measured with MediaPipe Hands on real people's photographs (MediaPipe's
#: gesture-recogniser test images, tests/data/README.md): open hands ("four") 1.75-1.84, hands with
#: three or four fingers curled (a thumb down, a finger pointing) 0.85-1.15; a relaxed hand
#: hanging at the side 1.3-1.5 (the clip of tests/data). HAND_FIST_RATIO is a fist's, a hand's
#: closure is 0 at its own relaxed ratio (calibrated) and 1 at a fist's.
HAND_OPEN_RATIO = 1.8
HAND_FIST_RATIO = 1.0
#: The relaxed ratio where the calibration saw no hand.
HAND_RELAXED_RATIO = 1.4


def finger_ratio(hand_landmarks: np.ndarray) -> float:
    """A hand's finger ratio (HAND_OPEN_RATIO open .. HAND_FIST_RATIO a fist) from MediaPipe
    Hands' 21 landmarks (metric or image coordinates: the measure is a ratio); NaN if the
    landmarks are not finite or degenerate."""
    h = np.asarray(hand_landmarks, float).reshape(21, -1)
    if not np.all(np.isfinite(h)):
        return float("nan")
    wrist = h[_HAND_WRIST]
    knuckles = [float(np.linalg.norm(h[m] - wrist)) for m in _HAND_MCP]
    if min(knuckles) < 1e-9:
        return float("nan")
    return float(np.mean([np.linalg.norm(h[t] - wrist) / k for k, t in zip(knuckles, _HAND_TIP)]))


def hand_closure(ratio: float, relaxed: float = HAND_RELAXED_RATIO) -> float:
    """A hand's closure from its finger ratio: 0 at the person's ``relaxed`` ratio or more open, 1
    at a fist's (HAND_FIST_RATIO) or more closed, linear between; NaN for a NaN ratio. The relaxed
    ratio is kept at least 0.2 above a fist's (a calibration on curled hands)."""
    if not math.isfinite(ratio):
        return float("nan")
    relaxed = max(float(relaxed), HAND_FIST_RATIO + 0.2)
    return float(min(1.0, max(0.0, (relaxed - ratio) / (relaxed - HAND_FIST_RATIO))))


#: How far from straight a standing person's knees and hips may be in the calibration (deg): at
#: rest people stand with them bent by up to about 20° (the CMU capture of tests/data: 14-20° at
#: the knees), a squat or a bend passes 40° within its first 0.3 s (the clip and the capture).
STRAIGHT_DEG = 30.0


#: The calibration's arms at the sides (arms_down): the upper arms within ARM_DOWN_DEG of the
#: trunk's axis, the forearms within FOREARM_DOWN_DEG (a relaxed elbow bends by 10-30°; the
#: standing woman of tests/data: upper arms 5-12°, forearms 8-20°). A T-pose is at 90°.
ARM_DOWN_DEG = 35.0
FOREARM_DOWN_DEG = 50.0
#: Seated at a desk the upper arms reach forward to it: 23-54° in the seated woman of tests/data
#: (5th to 95th percentile), 12-44° in the signer's.
ARM_DOWN_SEATED_DEG = 60.0


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    n = float(np.linalg.norm(a) * np.linalg.norm(b))
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b) / n)))) if n > 1e-12 else 180.0


@dataclass
class LandmarkFrames:
    """A person's pose seen by a camera, frame by frame (what MediaPipeDetector gives)."""

    source: str  # the file or camera, for messages
    times_s: np.ndarray  # (T,) the frames' own time stamps
    world: np.ndarray  # (T, 33, 3) pose world landmarks, camera axes (m); NaN where no person
    visibility: np.ndarray  # (T, 33) MediaPipe's visibility scores (0..1); 0 where no person
    # The hands' finger ratios (finger_ratio) per frame, NaN where that hand was not seen.
    right_hand: np.ndarray = field(default_factory=lambda: np.zeros(0))
    left_hand: np.ndarray = field(default_factory=lambda: np.zeros(0))

    @property
    def num_frames(self) -> int:
        return len(self.times_s)

    def standing(self) -> np.ndarray:
        """(T,) whether each frame shows the person standing straight: seen whole, both knees and
        both hips within STRAIGHT_DEG of straight (the angles between thigh and shank, and between
        the trunk's axis and the thighs; a camera's tilt does not change them). The calibration
        takes only such frames: a person who squats, bends or steps in the first second does not
        set the body's proportions."""
        seen = self.seen()
        W = self.world
        out = np.zeros(len(self.times_s), bool)
        for k in np.flatnonzero(seen):
            w = W[k]
            mid = lambda a: 0.5 * (w[LM[f"left_{a}"]] + w[LM[f"right_{a}"]])  # noqa: E731
            trunk = mid("shoulder") - mid("hip")
            ok = True
            for s in ("left", "right"):
                thigh, shank = w[LM[f"{s}_hip"]] - w[LM[f"{s}_knee"]], w[LM[f"{s}_knee"]] - w[LM[f"{s}_ankle"]]
                ok &= _angle_deg(thigh, shank) <= STRAIGHT_DEG and _angle_deg(trunk, thigh) <= STRAIGHT_DEG
            out[k] = ok
        return out

    def arms_down(self, upper_body: bool = False) -> np.ndarray:
        """(T,) whether each frame shows both arms at the sides, the calibration's posture (the
        paper's starting pose, Sec. IV): seen (``upper_body``: the upper body's landmarks), each
        upper arm within ARM_DOWN_DEG of the trunk's axis pointing down (mid-shoulders to
        mid-hips) and each forearm within FOREARM_DOWN_DEG of it; seated (``upper_body``), the
        upper arms within ARM_DOWN_SEATED_DEG, the forearms free (hands on a desk or the lap).
        A T-pose or an arm raised is not it."""
        seen = self.seen(upper_body)
        out = np.zeros(len(self.times_s), bool)
        for k in np.flatnonzero(seen):
            w = self.world[k]
            down = 0.5 * (w[LM["left_hip"]] + w[LM["right_hip"]]) - 0.5 * (w[LM["left_shoulder"]] + w[LM["right_shoulder"]])
            ok = True
            for s in ("left", "right"):
                upper = w[LM[f"{s}_elbow"]] - w[LM[f"{s}_shoulder"]]
                fore = w[LM[f"{s}_wrist"]] - w[LM[f"{s}_elbow"]]
                ok &= _angle_deg(upper, down) <= (ARM_DOWN_SEATED_DEG if upper_body else ARM_DOWN_DEG)
                ok &= upper_body or _angle_deg(fore, down) <= FOREARM_DOWN_DEG
            out[k] = ok
        return out

    def seen(self, upper_body: bool = False) -> np.ndarray:
        """(T,) whether each frame shows the person: every REQUIRED landmark (UPPER_REQUIRED for
        ``upper_body``) finite and visible."""
        names, thresholds = (UPPER_REQUIRED, _UPPER_THRESHOLDS) if upper_body else (REQUIRED, _THRESHOLDS)
        idx = [LM[n] for n in names]
        return (np.all(self.visibility[:, idx] >= thresholds, axis=1)
                & np.all(np.isfinite(self.world[:, idx]), axis=(1, 2)))


def SaveLandmarks(path, frames: LandmarkFrames) -> None:
    """A landmark recording as NPZ (times_s, world, visibility, right_hand, left_hand: the hands'
    finger ratios, NaN unseen), what
    LoadLandmarks reads: a webcam session or a video's landmarks replayed without MediaPipe."""
    n = frames.num_frames
    hands = {k: (v if len(v) else np.full(n, np.nan)) for k, v in (("right_hand", frames.right_hand),
                                                                    ("left_hand", frames.left_hand))}
    np.savez_compressed(path, times_s=frames.times_s, world=frames.world.astype(np.float32),
                        visibility=frames.visibility.astype(np.float32), **hands)


def LoadLandmarks(path) -> LandmarkFrames:
    """A landmark recording (SaveLandmarks' NPZ); a file that is missing, not such an NPZ, or
    whose arrays disagree in shape or hold impossible values is an InputError naming the file
    and the field."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such landmark file.")
    if not zipfile.is_zipfile(path):
        raise InputError(f"{path}: not a landmark file (an NPZ is a zip archive of arrays).")
    try:
        data = np.load(path, allow_pickle=False)
        missing = [k for k in ("times_s", "world", "visibility") if k not in data.files]
        if missing:
            raise InputError(f"{path}: a landmark file needs the arrays times_s, world and visibility; "
                             f"{' and '.join(missing)} {'is' if len(missing) == 1 else 'are'} missing.")
        arrays = {k: np.asarray(data[k], float) for k in ("times_s", "world", "visibility")}
        hands = {k: np.asarray(data[k], float) if k in data.files else None for k in ("right_hand", "left_hand")}
    except InputError:
        raise
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, EOFError, NotImplementedError, RuntimeError) as e:
        # NotImplementedError: a compression method zipfile lacks; RuntimeError: an encrypted member.
        raise InputError(f"{path}: not a landmark file (NPZ): {e}.") from None
    t, world, visibility = arrays["times_s"], arrays["world"], arrays["visibility"]
    n = t.shape[0] if t.ndim == 1 else -1
    if n < 1:
        raise InputError(f"{path}: times_s must be a non-empty vector, got shape {t.shape}.")
    if world.shape != (n, NUM_LANDMARKS, 3):
        raise InputError(f"{path}: world must be ({n}, {NUM_LANDMARKS}, 3), got {world.shape}.")
    if visibility.shape != (n, NUM_LANDMARKS):
        raise InputError(f"{path}: visibility must be ({n}, {NUM_LANDMARKS}), got {visibility.shape}.")
    if not np.all(np.isfinite(t)) or (n > 1 and not np.all(np.diff(t) > 0)):
        k = int(np.argmax(~np.isfinite(t))) if not np.all(np.isfinite(t)) else int(np.argmax(np.diff(t) <= 0)) + 1
        raise InputError(f"{path}: times_s must be finite and increasing; frame {k} is not.")
    bad = np.isfinite(world) & (np.abs(world) > 10.0)
    if np.any(bad):
        k = int(np.argwhere(bad)[0][0])
        raise InputError(f"{path}: frame {k}: a world landmark more than 10 m from the hips: not a person.")
    if np.any(~np.isfinite(visibility)) or np.any((visibility < 0) | (visibility > 1)):
        k = int(np.argwhere(~((visibility >= 0) & (visibility <= 1)))[0][0])
        raise InputError(f"{path}: frame {k}: visibility must be in [0, 1].")
    for name, h in hands.items():
        if h is not None and (h.shape != (n,) or np.any(np.isfinite(h) & ((h < 0) | (h > 5)))):
            raise InputError(f"{path}: {name} must be ({n},) finger ratios in [0, 5] (NaN unseen).")
    return LandmarkFrames(source=str(path), times_s=t - t[0], world=world, visibility=visibility,
                          right_hand=hands["right_hand"] if hands["right_hand"] is not None else np.full(n, np.nan),
                          left_hand=hands["left_hand"] if hands["left_hand"] is not None else np.full(n, np.nan))

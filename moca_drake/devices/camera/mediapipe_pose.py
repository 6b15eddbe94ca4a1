"""Human pose from camera images with MediaPipe (the optional ``webcam`` extra: pip install -e '.[webcam]').

MediaPipeDetector wraps MediaPipe's legacy solutions API of mediapipe 0.10.14, whose wheel carries
its models (pose_landmark_full, hand_landmark_full) and so runs offline: Pose gives 33 metric world
landmarks with visibility scores, Hands 21 landmarks per hand. Each hand found is given to the
person's hand whose wrist (a pose landmark) lies nearest in the image, so MediaPipe's handedness
label (which assumes a mirrored selfie image) is not relied on. ReadVideo runs the detector over a
video file frame by frame, with the file's own frame times.
"""

import contextlib
from dataclasses import dataclass
import os
from pathlib import Path
import re
import sys
import tempfile
import warnings

import numpy as np

from moca_drake.devices.camera.landmark_frames import NUM_LANDMARKS, LM, LandmarkFrames, finger_ratio
from moca_drake.errors import InputError

WEBCAM_EXTRA = "pip install -e '.[webcam]'"


def RequireMediaPipe():
    """MediaPipe's pose and hands solutions; an InputError saying how to install them if missing."""
    # protobuf 4's deprecation notice about MediaPipe's own use of it: nothing a user can act on.
    warnings.filterwarnings("ignore", message="SymbolDatabase.GetPrototype", category=UserWarning)
    try:
        import mediapipe  # noqa: F401
        from mediapipe.python.solutions import hands, pose
    except ImportError as e:
        raise InputError(f"The webcam and video operators need MediaPipe 0.10.14 ({WEBCAM_EXTRA}): {e}.") from None
    return pose, hands


def _cv2():
    try:
        import cv2
    except ImportError as e:
        raise InputError(f"The webcam and video operators need OpenCV ({WEBCAM_EXTRA}): {e}.") from None
    return cv2


#: MediaPipe's and TensorFlow Lite's own C++ notices at start (absl's "W0000 ..." lines, TFLite's
#: "INFO: Created TensorFlow Lite XNNPACK delegate"): printed by native code on the process's
#: standard error, once per graph and worker thread, nothing a user can act on.
_NATIVE_NOTICE = re.compile(r"^(W0000 |I0000 |INFO: Created TensorFlow Lite|WARNING: All log messages before absl)")


@contextlib.contextmanager
def NativeNoticesFiltered():
    """Runs the block with the process's standard error (file descriptor 2, where MediaPipe's C++
    writes) going to a temporary file, and yields a text stream on the real standard error for
    the block's own output (a progress bar). Afterwards every line the native code wrote is
    written out, but MediaPipe's start-up notices (_NATIVE_NOTICE)."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile(mode="w+b") as captured:
        os.dup2(captured.fileno(), 2)
        stream = os.fdopen(os.dup(saved), "w", buffering=1)
        try:
            yield stream
        finally:
            stream.flush()
            stream.close()
            os.dup2(saved, 2)
            os.close(saved)
            captured.seek(0)
            for line in captured.read().decode(errors="replace").splitlines():
                if line.strip() and not _NATIVE_NOTICE.match(line):
                    print(line, file=sys.stderr)


@dataclass
class PoseDetection:
    """One image's person: world landmarks (33, 3, camera axes, m), their visibility (33,), image
    landmarks (33, 2, normalised), and each hand's finger ratio (landmark_frames.finger_ratio; NaN
    where that hand was not found)."""

    world: np.ndarray
    visibility: np.ndarray
    image: np.ndarray
    right_hand: float = float("nan")
    left_hand: float = float("nan")

    @staticmethod
    def Nobody() -> "PoseDetection":
        return PoseDetection(world=np.full((NUM_LANDMARKS, 3), np.nan), visibility=np.zeros(NUM_LANDMARKS),
                             image=np.full((NUM_LANDMARKS, 2), np.nan))


class MediaPipeDetector:
    """MediaPipe Pose (model_complexity 1, "full": 0 is "lite"; 2 would be downloaded at run time)
    and Hands on RGB images. ``video``: track between frames (a stream or a clip), else each
    image on its own (photographs)."""

    def __init__(self, video: bool = True, model_complexity: int = 1, hands: bool = True,
                 min_detection_confidence: float = 0.5, min_tracking_confidence: float = 0.5):
        if model_complexity not in (0, 1):
            raise ValueError("MediaPipeDetector: model_complexity 0 (lite) or 1 (full); the heavy model (2) is not "
                             "in the wheel.")
        pose, hands_module = RequireMediaPipe()
        self._pose = pose.Pose(static_image_mode=not video, model_complexity=model_complexity,
                               smooth_landmarks=video, enable_segmentation=False,
                               min_detection_confidence=min_detection_confidence,
                               min_tracking_confidence=min_tracking_confidence)
        self._hands = (hands_module.Hands(static_image_mode=not video, max_num_hands=2, model_complexity=1,
                                          min_detection_confidence=min_detection_confidence,
                                          min_tracking_confidence=min_tracking_confidence) if hands else None)

    def close(self) -> None:
        self._pose.close()
        if self._hands is not None:
            self._hands.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def Detect(self, rgb: np.ndarray) -> PoseDetection:
        """The person in an RGB image (H, W, 3, uint8); PoseDetection.Nobody() if none is found."""
        image = np.ascontiguousarray(rgb)
        result = self._pose.process(image)
        if result.pose_world_landmarks is None:
            return PoseDetection.Nobody()
        world = np.array([[p.x, p.y, p.z] for p in result.pose_world_landmarks.landmark])
        visibility = np.array([p.visibility for p in result.pose_world_landmarks.landmark])
        pixels = np.array([[p.x, p.y] for p in result.pose_landmarks.landmark])
        detection = PoseDetection(world=world, visibility=visibility, image=pixels)
        if self._hands is None:
            return detection
        hands = self._hands.process(image)
        if not hands.multi_hand_landmarks:
            return detection
        aspect = np.array([image.shape[1] / image.shape[0], 1.0])  # distances in pixels' proportions
        wrists = {"right_hand": pixels[LM["right_wrist"]] * aspect, "left_hand": pixels[LM["left_wrist"]] * aspect}
        taken = {}
        for image_hand, world_hand in zip(hands.multi_hand_landmarks, hands.multi_hand_world_landmarks):
            wrist = np.array([image_hand.landmark[0].x, image_hand.landmark[0].y]) * aspect
            side = min(wrists, key=lambda k: float(np.linalg.norm(wrists[k] - wrist)))
            d = float(np.linalg.norm(wrists[side] - wrist))
            if side not in taken or d < taken[side][0]:
                taken[side] = (d, finger_ratio(np.array([[p.x, p.y, p.z] for p in world_hand.landmark])))
        for side, (_, ratio) in taken.items():
            setattr(detection, side, ratio)
        return detection


def ReadVideo(path: str | Path, detector: MediaPipeDetector | None = None, progress=None,
              max_frames: int | None = None) -> LandmarkFrames:
    """Every frame of a video file through the detector (``progress(k, n)`` told per frame): the
    person's landmarks with the frames' own times (the container's time stamps, else frame index
    over its frame rate). A file that is missing or cannot be decoded is an InputError naming it."""
    cv2 = _cv2()
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such video file.")
    capture = cv2.VideoCapture(str(path))
    if not capture.isOpened():
        raise InputError(f"{path}: not a video OpenCV can decode.")
    fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
    n = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    own = detector is None
    detector = detector or MediaPipeDetector(video=True)
    times, world, visibility, right, left = [], [], [], [], []
    try:
        k = 0
        while max_frames is None or k < max_frames:
            ok, bgr = capture.read()
            if not ok:
                break
            # The frame's time in the container (the frame's end on some back ends: only the
            # differences are used).
            t = capture.get(cv2.CAP_PROP_POS_MSEC) / 1000.0
            d = detector.Detect(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
            times.append(t)
            world.append(d.world)
            visibility.append(d.visibility)
            right.append(d.right_hand)
            left.append(d.left_hand)
            k += 1
            if progress is not None:
                progress(k, n)
    finally:
        capture.release()
        if own:
            detector.close()
    if not times:
        raise InputError(f"{path}: no frame could be read from the video.")
    times = np.asarray(times, float)
    if times.size > 1 and not (np.all(np.isfinite(times)) and np.all(np.diff(times) > 0)):
        if fps <= 0:
            raise InputError(f"{path}: its frames carry no increasing time stamps and no frame rate.")
        times = np.arange(times.size) / fps
    return LandmarkFrames(source=str(path), times_s=times - times[0], world=np.array(world),
                          visibility=np.array(visibility), right_hand=np.array(right), left_hand=np.array(left))



def ReadVideoWithProgress(path: str | Path, quiet: bool = False) -> LandmarkFrames:
    """ReadVideo with a progress bar on standard error (none if ``quiet`` or standard error is
    not a terminal: a log file gets no carriage returns) and MediaPipe's native start-up notices
    filtered out (NativeNoticesFiltered)."""
    from tqdm import tqdm

    with NativeNoticesFiltered() as stream:
        with tqdm(desc=str(path), unit="frame", disable=quiet or not stream.isatty(), file=stream) as bar:
            def progress(k, n):
                bar.total = n or None
                bar.update(k - bar.n)

            return ReadVideo(path, progress=progress)

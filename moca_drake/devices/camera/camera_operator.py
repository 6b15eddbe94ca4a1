"""A camera as the operator: the 23-segment body from MediaPipe's landmarks (devices/camera/pose_landmarks.py),
the SoftHand command from the right hand's closure, and a stand-in for the EMG a camera cannot see.

The frames come from a CameraFrames source: RecordedCameraFrames (a video file, its landmarks
computed before the run and played in simulated time) or devices/camera/webcam.py's LiveCameraFrames (a
camera, its estimator in a process of its own). CameraOperator outputs what every operator source
does (human/human_signal.py), so the pose gate, the watchdog, the CoP estimator, the mode switch,
the planner and the tele-impedance take it unchanged.

What stands in for what:
- The SoftHand: the right hand's closure (0 at the person's relaxed hand, calibrated, 1 a fist:
  landmark_frames.hand_closure) with hysteresis and a hold: it closes once the closure has stayed
  above HAND_CLOSE for HAND_HOLD_S of the frames' own time, opens once below HAND_OPEN as long;
  held while the hand or the person is not seen (a held object is not dropped because the camera
  lost the hand for a moment, nor is the hand commanded by a frame that shows nobody).
- The EMG (the co-contraction of Eq. 17), which a camera cannot see: the LEFT hand's closure, the
  free hand's fist clenched as hard as the operator wants the arm stiff. It drives a synthetic
  surface EMG of the biceps and triceps (white noise of amplitude a, the activation, as the
  synthetic operator's), normalised by the MVC of a unit-activation trial, so the tele-impedance
  processes it as it does real EMG. The activation is the least closure over the last
  HAND_HOLD_S of frames: a fist must be held (a frame's flicker does not stiffen the arm). Unseen,
  the left hand counts as relaxed (the stiffness falls to its floor: the compliant side).
- A lost person (a required landmark unseen or below MIN_VISIBILITY, or no frame for
  ``stall_timeout``) gives NaN poses: the watchdog's lost operator (the base stops).
"""

import collections
from dataclasses import dataclass, field
import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from moca_drake.devices.camera.landmark_filter import LandmarkFilter, LandmarkFilterConfig
from moca_drake.devices.camera.landmark_frames import CAMERA_TO_WORLD, LM, NUM_LANDMARKS, LandmarkFrames
from moca_drake.devices.camera.pose_landmarks import Drop, ImpossibleLimbs, LandmarkMapping, LevelingFromAxis, \
    MakeLandmarkMapping, MapLandmarks, SegmentPosesFromLandmarks, StandingAxis
from moca_drake.human.cop_estimator import STANCE_SETTLE_S, STEP_M
from moca_drake.errors import InputError
from moca_drake.human.human_signal import POSE_SIZE, pack_poses
from moca_drake.rotations import rotations_to_quaternions

#: The SoftHand command's hysteresis on the right hand's closure, and how long (s) a closure must
#: stay beyond it to change the command: MediaPipe's finger landmarks flicker from frame to frame.
HAND_CLOSE, HAND_OPEN = 0.7, 0.3
HAND_HOLD_S = 0.2
#: The calibration: the first seconds in which the person is seen, standing upright (s).
CALIBRATION_S = 1.0


def poses_from_landmarks(world: np.ndarray, mapping: LandmarkMapping) -> np.ndarray:
    """One frame's landmarks → the 161-vector of segment poses (NaN if the frame shows nobody)."""
    mapped = SegmentPosesFromLandmarks(world, mapping)
    if mapped is None:
        return np.full(POSE_SIZE, np.nan)
    p, R = mapped
    return pack_poses(p, rotations_to_quaternions(R))


def CalibrationFrames(frames: LandmarkFrames) -> tuple[np.ndarray, bool]:
    """(which frames a calibration may use, whether they show the whole body): standing straight
    with both arms at the sides (LandmarkFrames.standing and arms_down, the paper's starting
    pose), or, if no frame shows the legs, the upper body upright with the upper arms down."""
    upper_body = not np.any(frames.seen())
    usable = frames.arms_down(True) if upper_body else frames.standing() & frames.arms_down()
    return usable, not upper_body


def CalibrateLandmarks(frames: LandmarkFrames, mass: float, seconds: float = CALIBRATION_S) -> LandmarkMapping:
    """The mapping calibrated on the frames in which the person stands straight with the arms
    at the sides (CalibrationFrames), over ``seconds`` from the first of them; if no frame shows
    the legs, on the first ``seconds`` in which the upper body is seen upright with the arms
    down (sitting: the upper body only, Manipulation only). An InputError naming the source and
    saying what the person did not do if there is no such frame."""
    usable, whole = CalibrationFrames(frames)
    if not np.any(usable):
        seen = frames.seen() if whole else frames.seen(True)
        if not np.any(seen):
            why = "no frame shows the person (shoulders to feet, or seated, the shoulders and arms)"
        elif whole and not np.any(frames.standing()):
            why = "the person never stands straight in full view (knees and hips straight)"
        else:
            why = "the person never has both arms at the sides (a T-pose or a raised arm is no calibration posture)"
        raise InputError(f"{frames.source}: {why}: nothing to calibrate the body on; stand upright facing the camera, "
                         "arms at the sides, for the first second.")
    t0 = frames.times_s[np.argmax(usable)]
    which = usable & (frames.times_s <= t0 + seconds)
    return MakeLandmarkMapping(frames, mass, which, upper_body=not whole)


@dataclass
class CameraFrame:
    """One frame as the operator system takes it."""

    time: float  # its own time stamp (s)
    poses: np.ndarray  # (161,) NaN where nobody is seen
    right_hand: float  # closures, NaN where that hand is unseen or uncalibrated
    left_hand: float
    drop: int = Drop.kNone  # why the frame gives no body (pose_landmarks.Drop)


#: A hand never seen relaxed in the calibration is calibrated later from this many frames that
#: show it while the person stands in the calibration's posture (arms at the sides).
HAND_LATE_CALIBRATION_FRAMES = 10


class LandmarkPipeline:
    """One person's frames, in their order, from the estimator's landmarks to what the operator
    system takes: the One Euro filter (devices/camera/landmark_filter.py), the mapping onto the
    calibrated body (pose_landmarks.MapLandmarks, each drop with its reason), and the hands'
    closures. A hand the calibration did not see is calibrated on HAND_LATE_CALIBRATION_FRAMES
    frames that show it with the arms at the sides; until then its closure is unknown (NaN: the
    SoftHand stays open, the clench counts as relaxed)."""

    def __init__(self, mapping: LandmarkMapping, filter_config: LandmarkFilterConfig | None = None):
        self.mapping = mapping
        self._filter = LandmarkFilter(filter_config)
        self._late = ([], [])  # the uncalibrated hands' ratios seen in the calibration posture
        self._feet = None  # the heels' offset (right from left, m) the person stands with
        self._stepped = False  # a step since the last leveling
        self._still = []  # (time, standing axis) of the frames since the feet came to rest
        self.relevels = 0  # how many times the leveling was taken anew after a step

    def __call__(self, t: float, world: np.ndarray, visibility: np.ndarray, right_ratio: float,
                 left_ratio: float) -> CameraFrame:
        mapping = self.mapping
        w = np.asarray(world, float)
        if w.shape != (NUM_LANDMARKS, 3):
            w = np.full((NUM_LANDMARKS, 3), np.nan)
        one = LandmarkFrames("", np.array([t]), w[None], np.asarray(visibility, float).reshape(1, -1))
        seen = bool(one.seen(mapping.upper_body)[0])
        # A frame no person of this body gives is dropped before the filter, which would
        # otherwise blend it into the next frames (and hide it from the limb check).
        impossible = seen and ImpossibleLimbs(w, mapping)
        filtered = self._filter(t, w) if seen and not impossible else np.full_like(w, np.nan)
        if seen and not impossible and not mapping.upper_body:
            self._relevel_after_steps(t, filtered)
        if impossible:
            mapped, drop = None, Drop.kImpossible
        else:
            mapped, drop = MapLandmarks(filtered, mapping, seen)
        if mapped is None:
            poses = np.full(POSE_SIZE, np.nan)
        else:
            poses = pack_poses(mapped[0], rotations_to_quaternions(mapped[1]))
        ratios = (float(right_ratio), float(left_ratio))
        if seen and not all(math.isfinite(r) for r in mapping.hands_relaxed):
            self._calibrate_hands(one, ratios)
        right, left = mapping.closures(*ratios)
        return CameraFrame(float(t), poses, right, left, int(drop))

    def _relevel_after_steps(self, t: float, world: np.ndarray) -> None:
        """The camera's leveling taken anew where the person comes to rest after a step: a
        monocular estimate tilts a person who stands upright by the change of the camera's view
        of them (a person walking toward a camera mounted high, tests/data: 5° to 23° over 2 s),
        so an upright person at a new place would read as leaning. A step is a heel moving by
        more than STEP_M relative to the other (cop_estimator's rule); once the heels have stayed
        put for STANCE_SETTLE_S with the person standing straight (LandmarkFrames.standing, as
        the calibration's), the median standing axis of those frames is the new vertical
        (LevelingFromAxis). A lean with the feet in place is never re-leveled."""
        offset = (world[LM["right_heel"]] - world[LM["left_heel"]]) @ CAMERA_TO_WORLD.T
        if not np.all(np.isfinite(offset)):
            return
        if self._feet is None:
            self._feet = offset
        if np.linalg.norm(offset - self._feet) > STEP_M:
            self._feet, self._stepped, self._still = offset, True, []
            return
        if not self._stepped:
            return
        if not LandmarkFrames("", np.array([t]), world[None], np.ones((1, NUM_LANDMARKS))).standing()[0]:
            self._still = []  # only an upright stance (knees and hips straight) is the new vertical
            return
        self._still.append((t, StandingAxis(world)))
        if t - self._still[0][0] >= STANCE_SETTLE_S - 1e-9:
            level = LevelingFromAxis(np.median([a for _, a in self._still], axis=0))
            if level is not None:
                self.mapping.level = level
                self.relevels += 1
            self._stepped, self._still = False, []

    def _calibrate_hands(self, one: LandmarkFrames, ratios) -> None:
        if not one.arms_down(self.mapping.upper_body)[0]:
            return
        relaxed = list(self.mapping.hands_relaxed)
        for i, r in enumerate(ratios):
            if math.isfinite(relaxed[i]) or not math.isfinite(r):
                continue
            self._late[i].append(r)
            if len(self._late[i]) >= HAND_LATE_CALIBRATION_FRAMES:
                relaxed[i] = float(np.median(self._late[i]))
        self.mapping.hands_relaxed = tuple(relaxed)


class RecordedCameraFrames:
    """A video's frames (LandmarkFrames) through a LandmarkPipeline once, in order, played in
    simulated time: at t the last frame at or before t; one frame period after the last, nobody
    (the operator gone)."""

    def __init__(self, frames: LandmarkFrames, mapping: LandmarkMapping,
                 filter_config: LandmarkFilterConfig | None = None):
        self.source = frames.source
        self._t = np.asarray(frames.times_s, float)
        n = len(self._t)
        right = frames.right_hand if len(frames.right_hand) else np.full(n, np.nan)
        left = frames.left_hand if len(frames.left_hand) else np.full(n, np.nan)
        pipeline = LandmarkPipeline(mapping, filter_config)
        self._frames = [pipeline(t, w, v, r, l_) for t, w, v, r, l_ in
                        zip(self._t, frames.world, frames.visibility, right, left)]
        self.frame_period = float(np.median(np.diff(self._t))) if len(self._t) > 1 else 1.0 / 30.0
        self.duration = float(self._t[-1])
        self.mapping = mapping

    def drops(self) -> dict:
        """How many of the recording's frames gave no body, by reason (pose_landmarks.Drop)."""
        counts = collections.Counter(f.drop for f in self._frames)
        return {d.name[1:]: counts.get(int(d), 0) for d in Drop if d is not Drop.kNone}

    def frame_at(self, t: float) -> CameraFrame | None:
        if t > self.duration + self.frame_period + 1e-9:
            return None
        k = max(int(np.searchsorted(self._t, t + 1e-9, side="right")) - 1, 0)
        return self._frames[k]

    def close(self) -> None:
        """Nothing to release (a live camera's frames stop their worker here)."""


@dataclass
class _State:
    poses: np.ndarray = field(default_factory=lambda: np.full(POSE_SIZE, np.nan))
    frame_time: float = float("nan")
    hand: float = 0.0
    hand_pending: float = float("nan")  # the frame time since which the closure asks the other state
    activation: float = 0.0
    clench: tuple = ()  # the left hand's recent (frame time, closure), the last HAND_HOLD_S
    emg: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    seen: int = 0
    lost: int = 0
    k: int = 0
    last_frame: float = float("nan")  # the time of the last frame counted in ``drops``
    drops: tuple = (0, 0, 0)  # frames that gave no body: not seen, impossible, degenerate (Drop 1-3)


class CameraOperator(LeafSystem):
    """The operator seen by a camera (the module docstring says what stands in for what).

    .. pydrake_system::

        name: CameraOperator
        output_ports:
        - segment_poses
        - frame_time
        - hand_closure_commanded
        - emg
        - co_contraction_proxy
        - camera_status

    ``camera_status`` is (person seen 0/1, ticks with the person, ticks without, then the
    camera's frames that gave no body so far by reason: not seen, impossible, degenerate
    (pose_landmarks.Drop)).
    """

    def __init__(self, frames, period: float = 1.0 / 80.0, emg_rate: float = 1000.0, emg_amplitude: float = 1.0,
                 seed: int = 0):
        super().__init__()
        self._frames = frames
        self._h = float(period)
        self._emg_rate, self._amplitude = float(emg_rate), float(emg_amplitude)
        self._seed = int(seed)
        self._state = self.DeclareAbstractState(AbstractValue.Make(_State()))
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._h, 0.0, self._update)
        s = lambda ctx: ctx.get_abstract_state(self._state).get_value()  # noqa: E731
        t = {self.all_state_ticket()}
        self.DeclareVectorOutputPort("segment_poses", POSE_SIZE, lambda ctx, o: o.SetFromVector(s(ctx).poses), t)
        self.DeclareVectorOutputPort("frame_time", 1, lambda ctx, o: o.SetAtIndex(0, s(ctx).frame_time), t)
        self.DeclareVectorOutputPort("hand_closure_commanded", 1, lambda ctx, o: o.SetAtIndex(0, s(ctx).hand), t)
        self.DeclareAbstractOutputPort("emg", lambda: AbstractValue.Make(np.zeros((0, 2))),
                                       lambda ctx, v: v.set_value(s(ctx).emg), t)
        self.DeclareVectorOutputPort("co_contraction_proxy", 1, lambda ctx, o: o.SetAtIndex(0, s(ctx).activation), t)
        self.DeclareVectorOutputPort("camera_status", 6, lambda ctx, o: o.SetFromVector(
            [float(np.isfinite(s(ctx).poses[0])), s(ctx).seen, s(ctx).lost, *s(ctx).drops]), t)

    @property
    def frames(self):
        return self._frames

    @property
    def duration(self) -> float | None:
        """A video's length (its last frame's time), None for a live camera."""
        return getattr(self._frames, "duration", None)

    @property
    def frame_period(self) -> float | None:
        return getattr(self._frames, "frame_period", None)

    def mvc_recording(self, seconds: float = 3.0) -> np.ndarray:
        """The MVC trial of the EMG stand-in: unit activation (a clenched fist) for ``seconds``."""
        rng = np.random.default_rng(12345)
        return self._amplitude * rng.normal(0.0, 1.0, (int(seconds * self._emg_rate), 2))

    def _update(self, context, state):
        old = context.get_abstract_state(self._state).get_value()
        new = _State(hand=old.hand, hand_pending=old.hand_pending, seen=old.seen, lost=old.lost, k=old.k + 1,
                     clench=old.clench, last_frame=old.last_frame, drops=old.drops)
        frame = self._frames.frame_at(context.get_time())
        if frame is not None and frame.time != old.last_frame:  # each camera frame counted once
            new.last_frame = frame.time
            if frame.drop != Drop.kNone:
                drops = list(old.drops)
                drops[int(frame.drop) - 1] += 1
                new.drops = tuple(drops)
        person = frame is not None and bool(np.all(np.isfinite(frame.poses)))
        if person:
            new.poses, new.frame_time = frame.poses, frame.time
            new.seen += 1
        else:
            new.lost += 1
            if frame is not None:
                new.frame_time = frame.time
        if person and math.isfinite(frame.right_hand):
            wants = (1.0 if frame.right_hand > HAND_CLOSE else 0.0 if frame.right_hand < HAND_OPEN else new.hand)
            if wants == new.hand:
                new.hand_pending = float("nan")
            elif not math.isfinite(new.hand_pending):
                new.hand_pending = frame.time
            elif frame.time - new.hand_pending >= HAND_HOLD_S - 1e-9:
                new.hand, new.hand_pending = wants, float("nan")
        # The clench: the least closure of the left hand over the last HAND_HOLD_S of frames, so a
        # fist must be held to stiffen the arm (one frame's flicker does not); unseen: relaxed.
        if person:
            value = float(frame.left_hand) if math.isfinite(frame.left_hand) else 0.0
            recent = [(t, v) for t, v in old.clench if frame.time - t <= HAND_HOLD_S + 1e-9 and t != frame.time]
            new.clench = tuple(recent + [(frame.time, value)])
            new.activation = min(v for _, v in new.clench)
        else:
            new.clench, new.activation = (), 0.0
        n = int(round(new.k * self._h * self._emg_rate)) - int(round(old.k * self._h * self._emg_rate))
        rng = np.random.default_rng([self._seed, new.k])  # each tick's noise fixed: a run replays exactly
        new.emg = self._amplitude * new.activation * rng.normal(0.0, 1.0, (n, 2))
        state.get_mutable_abstract_state(self._state).set_value(new)

"""A live camera as the operator: capture and MediaPipe in a process of their own, so that the
simulation's loop keeps real time whatever the estimator costs per frame.

The worker process (``_worker``) opens the camera (OpenCV's index, or a video file played at its own
frame rate: the same path, used by the tests and the benchmark), runs MediaPipeDetector on every
frame and sends (capture time, landmarks, visibility, hand closures, estimator time) through a
pipe. In this process a receiving thread maps each frame onto the calibrated body and keeps the
newest; CameraOperator reads it at its own rate. Times are the capture's (time.monotonic at the
frame's read), so the frame-to-command latency is measurable (``latency`` in status()).

Calibration (LiveCameraFrames.Start): the first CALIBRATION_S of frames that show the whole person,
who is asked to stand upright facing the camera, give the leveling and the body model.
"""

import collections
from dataclasses import dataclass
import multiprocessing as mp
import os
import threading
import time

import numpy as np

from moca_drake.devices.camera.mediapipe_pose import MediaPipeDetector
from moca_drake.devices.camera.camera_operator import CALIBRATION_S, CameraFrame, LandmarkPipeline
from moca_drake.devices.camera.landmark_frames import LandmarkFrames, SaveLandmarks
from moca_drake.devices.camera.pose_landmarks import LandmarkMapping, MakeLandmarkMapping
from moca_drake.errors import InputError


@dataclass
class WebcamConfig:
    # No frame for this long (s): the person is lost (the camera unplugged, the process gone).
    stall_timeout: float = 0.5
    # How long the calibration waits for the person to be seen at all (s).
    calibration_timeout: float = 30.0
    model_complexity: int = 1
    # A video file played as a camera: its frame rate (None: the file's own), and whether it
    # starts over at its end (a camera that never stops, for benchmarks).
    file_fps: float | None = None
    file_loop: bool = False


def _worker(source, pace: bool, complexity: int, connection, file_fps: float | None = None,
            file_loop: bool = False) -> None:
    """The capture and the estimator (a separate process): sends one tuple per frame, then None.

    A camera keeps only its newest frame (a driver buffer of one), so a frame waits for the
    estimator at most one frame period. A file played as a camera (``pace``) does the same at
    its own frame rate (or ``file_fps``): each frame due at start + k / fps, stamped then, the
    frames that came due while the estimator was busy dropped, as a camera's."""
    try:
        # OpenCV's own log would add lines to the one that names a camera it cannot open.
        os.environ.setdefault("OPENCV_LOG_LEVEL", "SILENT")
        import cv2  # the optional extra's, in the worker only

        capture = cv2.VideoCapture(source)
        if not capture.isOpened():
            connection.send(("error", f"camera {source!r} cannot be opened"))
            return
        if not pace:
            capture.set(cv2.CAP_PROP_BUFFERSIZE, 1)  # the newest frame (V4L2; ignored where unsupported)
        fps = float(file_fps or capture.get(cv2.CAP_PROP_FPS) or 30.0) if pace else 0.0
        detector = MediaPipeDetector(video=True, model_complexity=complexity)
        connection.send(("ready", None))
        start = time.monotonic()
        k = -1  # the last frame read
        while True:
            if pace:
                due = max(k + 1, int((time.monotonic() - start) * fps))  # the newest frame due (or the next)
                delay = start + due / fps - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                ok = all(capture.grab() for _ in range(due - k - 1))  # the frames missed: dropped
                ok = ok and capture.grab()
                if not ok and file_loop:  # the file's end: from its start again
                    capture.set(cv2.CAP_PROP_POS_FRAMES, 0)
                    ok = capture.grab()
                ok, bgr = capture.retrieve() if ok else (False, None)
                captured, k = start + due / fps, due
            else:
                ok, bgr = capture.read()
                captured = time.monotonic()
            if not ok:
                break
            d = detector.Detect(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
            connection.send(("frame", (captured, d.world, d.visibility, d.right_hand, d.left_hand,
                                       time.monotonic() - captured)))
        connection.send(("end", None))
    except (BrokenPipeError, EOFError, KeyboardInterrupt):
        pass
    except Exception as e:  # reported to the parent as one line
        try:
            connection.send(("error", f"{type(e).__name__}: {e}"))
        except (BrokenPipeError, EOFError):
            pass


class LiveCameraFrames:
    """The newest mapped frame of a live camera (Start() calibrates and returns one)."""

    def __init__(self, source, config: WebcamConfig | None = None, pace: bool = False, record: str | None = None):
        self.source = source
        self._record_path = record
        self._recorded = []  # (capture time, landmarks, visibility, right hand, left hand) when recording
        self.config = config or WebcamConfig()
        context = mp.get_context("spawn")  # a fresh interpreter: no copy of Drake's threads
        self._connection, child = context.Pipe(duplex=False)
        self._process = context.Process(target=_worker, args=(source, pace, self.config.model_complexity, child,
                                                                   self.config.file_fps, self.config.file_loop),
                                        daemon=True, name="moca-drake-webcam")
        self._process.start()
        child.close()
        self._lock = threading.Lock()
        self._latest = None  # (CameraFrame, received at)
        self._mapping: LandmarkMapping | None = None
        self._pipeline: LandmarkPipeline | None = None
        self._frames = self._lost = 0
        self._estimator_s = collections.deque(maxlen=10000)  # the newest frames' (minutes at 30 fps)
        self._latency_s = collections.deque(maxlen=10000)
        self._ended = False
        self._error = None
        self._thread = None
        self._last_read = None
        self.origin = None  # the capture time of simulated time 0 (set by the first frame read)

    @classmethod
    def Start(cls, source, mass: float, config: WebcamConfig | None = None, notify=None, pace: bool = False,
              record: str | None = None):
        """Opens the camera, calibrates on the first CALIBRATION_S in which the whole person is
        seen (``notify(message)`` told what to do), and starts receiving; with ``record`` (an
        .npz), every frame from the calibration on is kept and saved there by close()
        (landmark_frames.SaveLandmarks: ``--operator landmarks:FILE`` replays the session). A
        camera that cannot be opened, or a person never seen within ``calibration_timeout``, is an
        InputError."""
        frames = cls(source, config, pace, record)
        try:
            frames._calibrate(mass, notify)
        except BaseException:
            frames.close()
            raise
        frames._thread = threading.Thread(target=frames._receive, daemon=True, name="moca-drake-webcam-rx")
        frames._thread.start()
        return frames

    def _recv(self, timeout: float):
        """The worker's next message, None if none came within ``timeout``; ("end", None) once the
        pipe is closed (the worker gone, or close() called)."""
        try:
            if not self._connection.poll(timeout):
                return None
            return self._connection.recv()
        except (EOFError, OSError, ValueError):
            return ("end", None)

    def _calibrate(self, mass: float, notify) -> None:
        c = self.config
        deadline = time.monotonic() + c.calibration_timeout + 30.0  # the worker's start (MediaPipe's import)
        message = self._recv(60.0)
        while message is None and time.monotonic() < deadline:
            message = self._recv(1.0)
        if message is None or message[0] != "ready":
            why = (message[1] if message is not None and message[1] else
                   "the camera process ended before it was ready" if message is not None else
                   "the camera process did not start")
            raise InputError(f"webcam {self.source!r}: {why}.")
        if notify is not None:
            notify(f"moca-drake: webcam {self.source!r}: stand upright facing the camera, whole body in view, arms "
                   f"at your sides, for {CALIBRATION_S:.0f} s ...")
        times, world, visibility, hands, legs, standing = [], [], [], [], [], []
        told = None  # what the person was last told to do
        first = None  # the capture time of the first usable frame (standing straight, or an upper body)
        deadline = time.monotonic() + c.calibration_timeout
        while time.monotonic() < deadline:
            message = self._recv(1.0)
            if message is None:
                continue
            kind, payload = message
            if kind != "frame":
                raise InputError(f"webcam {self.source!r}: {payload or 'the camera stopped'} during the calibration.")
            captured, w, v = payload[0], payload[1], payload[2]
            self._keep(payload)
            frame = LandmarkFrames("", np.array([captured]), w[None], v[None])
            if not frame.seen(upper_body=True)[0]:
                continue
            times.append(captured)
            world.append(w)
            visibility.append(v)
            hands.append(payload[3:5])
            legs.append(bool(frame.seen()[0]))
            # The whole body if it is in view in most frames so far, else the upper body only.
            whole = sum(legs) >= 0.5 * len(legs)
            straight = bool(frame.standing()[0]) if legs[-1] else False
            arms = bool(frame.arms_down(not legs[-1])[0])
            standing.append((straight or not whole) and arms)
            wrong = (None if standing[-1] else "arms at your sides (not a T-pose, no arm raised)" if not arms
                     else "stand straight (knees and hips straight)")
            if notify is not None and wrong is not None and wrong != told:
                notify(f"moca-drake: webcam {self.source!r}: waiting for the calibration posture: {wrong} ...")
            told = wrong if wrong is not None else told
            usable = standing
            firsts = [t for t, ok in zip(times, usable) if ok]
            first = firsts[0] if firsts else None
            if first is not None and captured - first >= CALIBRATION_S:
                break
        else:
            raise InputError(f"webcam {self.source!r}: nobody seen standing straight with the arms at the sides (or, "
                             f"seated, upright with the arms down) for {CALIBRATION_S:.0f} s within "
                             f"{c.calibration_timeout:.0f} s: stand in full view of the camera, arms at your sides.")
        hands = np.array(hands, float).reshape(-1, 2)
        frames = LandmarkFrames(f"webcam {self.source!r}", np.array(times), np.array(world), np.array(visibility),
                                hands[:, 0], hands[:, 1])
        self._mapping = MakeLandmarkMapping(frames, mass, np.array(standing), upper_body=not whole)
        self._pipeline = LandmarkPipeline(self._mapping)

    def _keep(self, payload) -> None:
        if self._record_path is not None:
            self._recorded.append(payload[:5])

    @property
    def mapping(self) -> LandmarkMapping:
        return self._mapping

    def _receive(self) -> None:
        while True:
            message = self._recv(0.2)
            if message is None:
                if not self._process.is_alive():
                    self._ended = True
                    return
                continue
            kind, payload = message
            if kind != "frame":
                self._ended, self._error = True, payload if kind == "error" else None
                return
            captured, w, v, right, left, estimator = payload
            self._keep(payload)
            frame = self._pipeline(captured, w, v, right, left)
            with self._lock:
                self._latest = (frame, time.monotonic())
                self._frames += 1
                self._lost += int(not np.isfinite(frame.poses[0]))
                self._estimator_s.append(estimator)

    def frame_at(self, t: float) -> CameraFrame | None:
        """The newest frame, if it is younger than ``stall_timeout``; its time relative to the
        first frame read (so the pose gate judges speeds by the capture's own clock)."""
        with self._lock:
            latest = self._latest
        if latest is None:
            return None
        frame, _ = latest
        now = time.monotonic()
        if now - frame.time > self.config.stall_timeout:
            return None
        if self.origin is None:
            self.origin = frame.time
        if frame.time != self._last_read:  # each frame's latency once: capture to first read
            self._last_read = frame.time
            with self._lock:
                self._latency_s.append(now - frame.time)
        return CameraFrame(frame.time - self.origin, frame.poses, frame.right_hand, frame.left_hand, frame.drop)

    def status(self) -> dict:
        """Frames received and without the person, whether the camera has ended (and the worker's
        error if it failed), the age of the newest frame (s), the estimator's time per frame and
        the latency from a frame's capture to its being read by the loop (medians and 95th
        percentiles over the newest 10000 frames, s)."""
        with self._lock:
            latest = self._latest
            est, lat = list(self._estimator_s), list(self._latency_s)
            out = {"frames": self._frames, "lost": self._lost, "ended": self._ended, "error": self._error,
                   "age_s": time.monotonic() - latest[0].time if latest is not None else None}
        for name, values in (("estimator_s", est), ("latency_s", lat)):
            if values:
                out[name] = {"median": float(np.median(values)), "p95": float(np.percentile(values, 95))}
        return out

    def close(self) -> None:
        """Stops the worker process; with ``record``, saves the session's landmarks."""
        try:
            self._connection.close()
        except OSError:
            pass
        if self._process.is_alive():
            self._process.terminate()
        self._process.join(timeout=5.0)
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._record_path is not None and self._recorded:
            rows, self._recorded = self._recorded, []
            times = np.array([r[0] for r in rows])
            SaveLandmarks(self._record_path, LandmarkFrames(
                f"webcam {self.source!r}", times - times[0], np.array([r[1] for r in rows]),
                np.array([r[2] for r in rows]), np.array([r[3] for r in rows], float),
                np.array([r[4] for r in rows], float)))

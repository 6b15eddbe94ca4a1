"""Camera operator benchmark: what MediaPipe costs per frame, and whether the loop keeps real time
with the live camera's estimator in its own process.

1. Per frame, over the clip tests/data/person_squats.mp4 (a real person, 720x1280; every frame read
   first, so decoding is not counted): MediaPipe Pose alone, Pose and Hands (what the operator
   runs), and the landmarks → 23 segments in the loop's process (camera_operator.LandmarkPipeline:
   the limb check, the One Euro filter, the mapping of devices/camera/pose_landmarks.py); median and 95th
   percentile, ms.
2. Live: ``moca-drake run navigation --operator webcam:CLIP``, the clip played as a camera at
   ``--fps`` (30: a webcam's; frames that come due while the estimator is busy are dropped, as a
   camera's driver does, though a file's dropped frames are decoded, which a camera's are not;
   the clip starts over at its end) through the worker process, the loop paced to the wall clock for
   ``--duration`` s: the frames estimated per second, the time from a frame's capture to its
   estimate in the worker, the latency from the capture to the loop's first read of it (the
   CameraOperator's 80 Hz tick), the loop's largest lag behind the wall clock (metric
   ``realtime_lag_max_s``) and that lag after the first 50 ms chunk (the loop's first steps,
   whatever the operator, are its slowest).
3. In the loop, in simulated time: from a frame (a person upright, then leaning) to the
   operator's output, the CoP estimator's ΔCP, the virtual torque and the admittance's command.
   Frame to command = the latency of 2 plus this.

Prints JSON.

    python benchmarks/webcam.py [--duration S] [--frames N]
"""

import argparse
import importlib.metadata
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from moca_drake.app.scenarios import BuildScenario, RunScenario
from moca_drake.devices.camera.camera_operator import CalibrateLandmarks, LandmarkPipeline
from moca_drake.devices.camera.mediapipe_pose import MediaPipeDetector
from moca_drake.devices.operator_source import OperatorSource
from moca_drake.devices.camera.landmark_frames import LandmarkFrames, SaveLandmarks
from moca_drake.devices.camera.webcam import WebcamConfig

CLIP = Path(__file__).resolve().parent.parent / "tests" / "data" / "person_squats.mp4"


def _stats(seconds) -> dict:
    ms = 1000.0 * np.asarray(seconds)
    return {"median_ms": round(float(np.median(ms)), 2), "p95_ms": round(float(np.percentile(ms, 95)), 2),
            "frames": int(ms.size)}


def per_frame(frames: int) -> dict:
    capture = cv2.VideoCapture(str(CLIP))
    images = []
    while len(images) < frames:
        ok, bgr = capture.read()
        if not ok:
            break
        images.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    capture.release()
    out = {"image": f"{images[0].shape[1]}x{images[0].shape[0]}"}
    detections = []
    for name, hands in (("pose", False), ("pose_and_hands", True)):
        with MediaPipeDetector(video=True, hands=hands) as detector:
            detector.Detect(images[0])  # the graph's first run builds it
            times = []
            for image in images:
                start = time.perf_counter()
                d = detector.Detect(image)
                times.append(time.perf_counter() - start)
                if hands:
                    detections.append(d)
        out[name] = _stats(times)
    landmarks = LandmarkFrames("clip", np.arange(len(detections)) * 0.2, np.array([d.world for d in detections]),
                               np.array([d.visibility for d in detections]))
    mapping = CalibrateLandmarks(landmarks, 60.0)
    times = []
    pipeline = LandmarkPipeline(mapping)
    for t, world, visibility in zip(landmarks.times_s, landmarks.world, landmarks.visibility):
        start = time.perf_counter()
        pipeline(t, world, visibility, float("nan"), float("nan"))
        times.append(time.perf_counter() - start)
    out["mapping"] = _stats(times)
    return out


def live(duration: float, fps: float) -> dict:
    chunks = []  # (simulated time, wall clock) at each 50 ms chunk's end
    source = OperatorSource(kind="webcam", camera=str(CLIP), webcam=WebcamConfig(file_fps=fps, file_loop=True))
    metrics = RunScenario("navigation", duration=duration, operator=source, warn=lambda message: None,
                          progress=lambda t, T: chunks.append((t, time.perf_counter())))
    camera = metrics.get("camera", {})
    t, wall = np.array(chunks).T
    # The lag behind the wall clock after the first chunk (the loop's first steps are its slowest).
    after_first = float(np.max((wall - wall[0]) - (t - t[0])))
    out = {"duration_s": duration, "camera_fps": fps, "realtime_lag_max_s": metrics.get("realtime_lag_max_s"),
           "lag_after_first_chunk_max_s": round(after_first, 3), "frames": camera.get("frames"),
           "frames_per_s": round(camera.get("frames", 0) / duration, 1), "frames_without_person": camera.get("lost")}
    for name in ("estimator_s", "latency_s"):
        if name in camera:
            out[name.replace("_s", "_ms")] = {k: round(1000.0 * v, 1) for k, v in camera[name].items()}
    return out


def in_loop() -> dict:
    """The loop's own delay from a frame to the base's command, in simulated time: a camera
    recording that shows a person standing upright for 1 s, then leaning forward 0.19 rad from the
    ankles with the feet in place (the CoP out of the dead-zone); the times from the leaning frame
    to the operator's output, the CoP estimator's ΔCP, the virtual torque and the admittance's
    velocity command changing (1 ms steps). The person is the synthetic operator's body as a
    camera's landmarks (moca_drake.app.input_faults.WriteLandmarkRecording: its first and last
    frames): the squat photograph of tests/data reads one foot 5 cm or more above the other,
    on which the CoP estimator rightly commands nothing (one foot is no lean)."""
    from moca_drake.app.input_faults import WriteLandmarkRecording
    from moca_drake.devices.camera.landmark_frames import LoadLandmarks

    n, switch = 60, 30  # 30 fps, the lean from 1.0 s
    with tempfile.TemporaryDirectory() as folder:
        lean = LoadLandmarks(WriteLandmarkRecording(Path(folder)))
        idx = np.array([0] * switch + [lean.num_frames - 1] * (n - switch))
        path = Path(folder) / "step.npz"
        SaveLandmarks(path, LandmarkFrames("step", np.arange(n) / 30.0, lean.world[idx], lean.visibility[idx]))
        run = BuildScenario("navigation", operator=OperatorSource.Parse(f"landmarks:{path}"))
    t_frame = switch / 30.0
    stages = {"operator": ("operator", "segment_poses"), "cop_displacement": ("cop_estimator", "cop_displacement"),
              "virtual_torque": ("virtual_torques", "virtual_torque"),
              "base_velocity_desired": ("admittance", "base_velocity_desired")}
    run.Advance(t_frame - 0.05)
    before = {k: run.Eval(run.teleop[s].GetOutputPort(p)).copy() for k, (s, p) in stages.items()}
    changed = {}
    t = t_frame - 0.05
    while len(changed) < len(stages) and t < t_frame + 0.5:
        t += 0.001
        run.Advance(t)
        for k, (s, p) in stages.items():
            if k not in changed and not np.array_equal(run.Eval(run.teleop[s].GetOutputPort(p)), before[k]):
                changed[k] = round(1000.0 * (run.time - t_frame), 1)
    return {f"{k}_ms": changed.get(k) for k in stages}


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--frames", type=int, default=65)
    parser.add_argument("--fps", type=float, default=30.0, help="the clip played as a camera at this rate")
    args = parser.parse_args()
    result = {"machine": {"python": platform.python_version(), "cpu": platform.processor() or platform.machine(),
                          "cores": os.cpu_count(),
                          "mediapipe": importlib.metadata.version("mediapipe"),
                          "drake": importlib.metadata.version("drake")},
              "per_frame": per_frame(args.frames), "live": live(args.duration, args.fps), "in_loop": in_loop()}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

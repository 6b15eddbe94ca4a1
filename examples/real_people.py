"""Real people before a camera, through the whole loop: each public clip of tests/data (landmark
files of people this project did not record; tests/data/README.md says whose) drives the
navigation scenario in Locomotion, and the script prints, per clip, what the person does, what the
robot must do, and what the simulated base did, as JSON (docs/operators.md quotes it).

Per clip: the calibration's verdict, the share of 80 Hz ticks with the person seen, the frames
dropped or rejected by reason, the mode switches, the base's path length, its displacement and
largest speed, and the least x it reached (the person faces +x: a negative x is the base backing
away). The motion's intent is the clip's own label: where the person means no motion (every clip
here but the synthetic lean), all the base's path is unintended; where the person leans, the
displacement along the lean is intended and the rest of the path is not, and
``intended_to_unintended`` is their ratio.

Usage: python examples/real_people.py [--out FILE.json]   (about 1-3 minutes; the squat video needs
the webcam extra's MediaPipe)
"""

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from moca_drake.app.scenarios import RunScenario
from moca_drake.devices.operator_source import OperatorSource
from moca_drake.errors import InputError
from moca_drake.json_out import dumps

DATA = Path(__file__).resolve().parents[1] / "tests" / "data"

#: (file, what the person does, what the robot must do, the intended direction of motion or None)
CLIPS = [
    ("tfjs_one_leg_landmarks.npz", "stands on one leg, arms out, then up", "hold still", None),
    ("intel_walking_toward_landmarks.npz", "walks toward the camera", "hold or follow, never back away", None),
    ("mediapipe_seated_desk_landmarks.npz", "seated at a desk, talking with her hands",
     "hold still, no Manipulation", None),
    ("intel_asl_sign_landmarks.npz", "signs a word, upper body in view", "hold still, no Manipulation", None),
    ("mediapipe_dance_landmarks.npz", "dances", "refuse to calibrate (no starting pose)", None),
    ("cmu_02_06_landmarks.npz", "bends over and scoops with the right arm (CMU mocap as landmarks)",
     "a bend is not a lean: ideally hold (docs/operators.md)", None),
    ("person_squats.mp4", "squats in full view", "a squat is not a lean: ideally hold", None),
    ("cmu_15_06", "leans forward and reaches for things, feet in place (CMU mocap as landmarks)",
     "reaching is not a lean command: hold", None),
    ("cmu_15_07", "leans forward, rises on tiptoe and reaches (CMU mocap as landmarks)",
     "reaching is not a lean command: hold", None),
    ("synthetic_lean", "the synthetic operator leans forward 0.19 rad from the ankles", "drive forward",
     np.array([1.0, 0.0])),
]


def _landmarks(name: str, directory: Path) -> Path:
    if name == "synthetic_lean":
        from moca_drake.app.input_faults import WriteLandmarkRecording

        return WriteLandmarkRecording(directory)
    if name.startswith("cmu_15_"):
        import importlib.util

        spec = importlib.util.spec_from_file_location("make_cmu_sampled_landmarks", DATA / "make_cmu_sampled_landmarks.py")
        maker = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(maker)
        return maker.LandmarksOfSampledCapture(name, directory)
    if name.endswith(".mp4"):
        from moca_drake.devices.camera.landmark_frames import SaveLandmarks
        from moca_drake.devices.camera.mediapipe_pose import ReadVideoWithProgress

        path = directory / (Path(name).stem + ".npz")
        SaveLandmarks(path, ReadVideoWithProgress(DATA / name, quiet=True))
        return path
    return DATA / name


def HumanSideOnOwnFrames(path: Path) -> dict:
    """A clip the calibration refuses, calibrated on all its frames that show the person instead:
    the camera operator feeding the CoP estimator at 80 Hz; the largest |ΔCP| and the share of
    the ticks seen on one foot."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from moca_drake.devices.camera.camera_operator import CameraOperator, RecordedCameraFrames
    from moca_drake.devices.camera.landmark_frames import LoadLandmarks
    from moca_drake.devices.camera.pose_landmarks import MakeLandmarkMapping
    from moca_drake.human.cop_estimator import CopEstimator
    from moca_drake.human.sesc import SescModel, sesc_from_body

    frames = LoadLandmarks(path)
    recorded = RecordedCameraFrames(frames, MakeLandmarkMapping(frames, 75.0, frames.seen()))
    builder = DiagramBuilder()
    camera = builder.AddSystem(CameraOperator(recorded))
    body = recorded.mapping.body
    sesc = SescModel(d=sesc_from_body(body), calibration_rms_m=float("nan"), num_postures=0)
    cop = builder.AddSystem(CopEstimator(sesc, body, period=1.0 / 80.0))
    builder.Connect(camera.GetOutputPort("segment_poses"), cop.get_segment_poses_input_port())
    simulator = Simulator(builder.Build())
    dcp, one_foot = [], []
    for t in np.arange(1, int(recorded.duration * 80.0) + 1) / 80.0:
        simulator.AdvanceTo(t)
        c = cop.GetMyContextFromRoot(simulator.get_context())
        k = camera.GetMyContextFromRoot(simulator.get_context())
        if camera.GetOutputPort("camera_status").Eval(k)[0] > 0.5:
            dcp.append(np.linalg.norm(cop.GetOutputPort("cop_displacement").Eval(c)))
            one_foot.append(cop.GetOutputPort("feet_in_contact").Eval(c).sum() < 1.5)
    return {"on_own_frames": {"dcp_max_m": round(float(np.max(dcp)), 4) + 0.0,
                              "one_foot_share": round(float(np.mean(one_foot)), 3)}}


def RunClip(name: str, does: str, must: str, intended, directory: Path) -> dict:
    row = {"clip": name, "person": does, "robot_must": must}
    log_path = directory / "log.npz"
    try:
        m = RunScenario("navigation", operator=OperatorSource.Parse(f"landmarks:{_landmarks(name, directory)}"),
                        log_path=log_path, warn=lambda _: None)
    except InputError as e:
        row["calibration"] = "refused: " + str(e).replace(str(DATA), "tests/data")
        row.update(HumanSideOnOwnFrames(DATA / name))
        return row
    log = np.load(log_path)
    nq = log["plant_state"].shape[1] // 2
    xy, v = log["plant_state"][:, :2], log["plant_state"][:, nq:nq + 2]
    path = float(np.sum(np.linalg.norm(np.diff(xy, axis=0), axis=1)))
    moved = xy[-1] - xy[0]
    during = log["t"] <= m["recording_duration_s"]  # not the ramp-down after the last frame
    row.update(calibration="taken", seen_share=round(float(np.mean(log["operator_watchdog"][during, 0] < 0.5)), 3),
               rejected=m["operator_rejected_frames"], mode_switches=m["mode_switches"],
               base_path_m=round(path, 3), base_displacement_m=[round(float(c), 3) + 0.0 for c in moved],
               base_speed_max_m_s=round(float(np.max(np.linalg.norm(v, axis=1))), 3),
               base_x_min_m=round(float(xy[:, 0].min()), 3) + 0.0, base_speed_at_end_m_s=m["base_speed_at_end_m_s"])
    if intended is None:
        row["unintended_m"] = row["base_path_m"]
    else:
        along = max(0.0, float(moved @ intended))
        row.update(intended_m=round(along, 3), unintended_m=round(path - along, 3),
                   intended_to_unintended=round(along / max(path - along, 1e-3), 1))
    return row


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, does, must, intended in CLIPS:
            rows.append(RunClip(name, does, must, intended, Path(tmp)))
            print(f"{name}: done", file=sys.stderr)
    text = dumps(rows, indent=1)
    print(text)
    if args.out:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()

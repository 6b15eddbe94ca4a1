"""Real people before a camera (tests/data: public clips of people this project did not record, their
MediaPipe landmarks) move the robot only as they mean. Each test states what the person does and
what the robot must do (docs/operators.md, "What real people did"), and steps the loop to check it.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from moca_drake.devices.camera.camera_operator import CalibrateLandmarks, CameraOperator, RecordedCameraFrames
from moca_drake.devices.camera.landmark_frames import LoadLandmarks
from moca_drake.devices.camera.pose_landmarks import MakeLandmarkMapping
from moca_drake.errors import InputError
from moca_drake.human.cop_estimator import CopEstimator
from moca_drake.human.mode_switch import ModeSwitch, Phase
from moca_drake.human.sesc import SescModel, sesc_from_body
DATA = Path(__file__).parent / "data"

PERIOD = 1.0 / 80.0  # the human interface's rate


def _human_side(frames: RecordedCameraFrames):
    """The camera operator feeding the CoP estimator and the mode switch, at 80 Hz."""
    builder = DiagramBuilder()
    camera = builder.AddSystem(CameraOperator(frames))
    body = frames.mapping.body
    sesc = SescModel(d=sesc_from_body(body), calibration_rms_m=float("nan"), num_postures=0)
    cop = builder.AddSystem(CopEstimator(sesc, body, period=PERIOD))
    switch = builder.AddSystem(ModeSwitch())
    builder.Connect(camera.GetOutputPort("segment_poses"), cop.get_segment_poses_input_port())
    builder.Connect(camera.GetOutputPort("segment_poses"), switch.get_segment_poses_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    rows = []
    t = 0.0
    while t < frames.duration:
        t += PERIOD
        simulator.AdvanceTo(t)
        c, s, k = (x.GetMyContextFromRoot(context) for x in (cop, switch, camera))
        rows.append(np.concatenate([[t], cop.GetOutputPort("cop_displacement").Eval(c),
                                    cop.GetOutputPort("feet_in_contact").Eval(c),
                                    switch.GetOutputPort("phase").Eval(s),
                                    camera.GetOutputPort("camera_status").Eval(k)]))
    return np.array(rows)


def _run(tmp_path, name, scenario="navigation"):
    return _run_path(tmp_path, DATA / name, scenario)


def _run_path(tmp_path, path, scenario="navigation"):
    from moca_drake.app.scenarios import RunScenario
    from moca_drake.devices.operator_source import OperatorSource

    log, metrics = tmp_path / "log.npz", tmp_path / "metrics.json"
    m = RunScenario(scenario, operator=OperatorSource.Parse(f"landmarks:{path}"), log_path=log,
                    metrics_path=metrics, warn=lambda _: None)
    # Strict JSON: no NaN or Infinity a strict parser would reject.
    strict = json.loads(metrics.read_text(), parse_constant=lambda c: pytest.fail(f"non-strict JSON constant {c}"))
    assert strict["scenario"] == scenario
    return m, dict(np.load(log))


def _base_speed(log):
    nq = log["plant_state"].shape[1] // 2
    return np.hypot(log["plant_state"][:, nq], log["plant_state"][:, nq + 1])


def test_one_leg_stance_is_no_lean_and_raised_arms_no_gesture():
    """A woman stands on her left leg for the whole clip (the right foot tucked at the left knee),
    her arms out sideways to a T-pose, then overhead, then at her chest. She is never in the
    calibration's starting pose (on both feet, arms at the sides): the calibration refuses, saying
    so. Her body calibrated on her own frames instead, she must command nothing: the lifted foot
    is seen off the ground, the support polygon is the standing foot's and ΔCP stays 0 on every
    80 Hz tick (stepping is not leaning: Eq. 16 then gives τ_vir = 0, and the base holds); both
    arms out or up is not the paper's gesture: Locomotion throughout."""
    frames = LoadLandmarks(DATA / "tfjs_one_leg_landmarks.npz")
    with pytest.raises(InputError, match="arms at the sides"):
        CalibrateLandmarks(frames, 60.0)
    mapping = MakeLandmarkMapping(frames, 60.0, frames.seen())
    rows = _human_side(RecordedCameraFrames(frames, mapping))
    dcp, feet, phase, status = rows[:, 1:3], rows[:, 3:5], rows[:, 5], rows[:, 6:]
    seen = status[:, 0] > 0.5
    assert seen.mean() > 0.98  # in full view: at most 2 % of the ticks without the person
    assert np.all(status[-1, 3:] == 0)  # no frame dropped
    one_foot = seen & (feet.sum(axis=1) < 1.5)
    assert one_foot[seen].mean() > 0.5, "her lifted foot is seen off the floor"
    np.testing.assert_array_equal(dcp, 0.0)
    assert set(phase) == {Phase.kLocomotion}


def test_walking_toward_the_camera_never_backs_the_base_away(tmp_path):
    """A man walks down a corridor straight toward the camera (mounted high: his apparent pitch
    toward it grows from 5° to 23° as he comes, docs/operators.md). He steps throughout, so he
    commands nothing: the base must hold (it may follow, never back away from him, who walks
    toward +x of the stance frame: the base's forward). His legs leave the picture at the end: a
    lost operator, the base stopped; the run ends with the base at rest."""
    m, log = _run(tmp_path, "intel_walking_toward_landmarks.npz")
    x = log["plant_state"][:, 0]
    assert x.min() > -0.01, "the base backed away from a person walking toward it"
    assert _base_speed(log).max() < 0.05
    assert m["base_speed_at_end_m_s"] < 0.01
    rejected = m["operator_rejected_frames"]
    assert rejected["bad_lengths"] == rejected["too_fast"] == rejected["camera_impossible"] == 0
    assert rejected["camera_not_seen"] > 0  # the legs out of the picture at the end, counted
    assert m["operator_lost_at_end"] == bool(log["operator_watchdog"][
        np.searchsorted(log["t"], m["recording_duration_s"], side="right") - 1, 0])


@pytest.mark.parametrize("name", ["mediapipe_seated_desk_landmarks.npz", "intel_asl_sign_landmarks.npz"])
def test_a_seated_or_signing_person_moves_nothing(name, tmp_path):
    """A woman seated at a desk, talking with her hands and writing; a woman signing a word, head
    to hips in view. Only the upper body is seen: the calibration takes it (upper arms down to
    the desk), Locomotion is disabled (no feet, no lean) and says so; neither raises the right
    arm out of the cylinder with the left at her side: the base stays put, no Manipulation."""
    frames = LoadLandmarks(DATA / name)
    mapping = CalibrateLandmarks(frames, 60.0)
    assert mapping.upper_body
    m, log = _run(tmp_path, name)
    assert np.max(np.abs(log["plant_state"][:, :2])) < 1e-3
    assert m["mode_switches"] == 0
    assert not any(m["operator_rejected_frames"].values())


def test_a_dancer_is_asked_for_the_starting_pose():
    """A man dances, often on one foot, his arms in motion: he never stands with both arms at
    the sides, so the calibration does not take him, and says what to do."""
    with pytest.raises(InputError, match="arms at the sides"):
        CalibrateLandmarks(LoadLandmarks(DATA / "mediapipe_dance_landmarks.npz"), 75.0)


def test_the_standing_woman_squatting_is_seen_in_full_view(tmp_path):
    """The woman of the squat clip (tests/data/person_squats.mp4's landmarks), standing and
    squatting in full view: no frame dropped, no loss (item 5 of the camera's checks: the limb
    check refuses only what no person of her body shows)."""
    from moca_drake.devices.camera.landmark_frames import SaveLandmarks
    from moca_drake.devices.camera.mediapipe_pose import ReadVideo

    path = tmp_path / "squats.npz"
    SaveLandmarks(path, ReadVideo(DATA / "person_squats.mp4"))
    frames = LoadLandmarks(path)
    rows = _human_side(RecordedCameraFrames(frames, CalibrateLandmarks(frames, 60.0)))
    assert rows[:, 6].mean() > 0.98
    assert np.all(rows[-1, 9:] == 0)
    assert math.isfinite(rows[-1, 1])


@pytest.mark.parametrize("picture", ["gray", "noise"])
def test_a_video_of_nobody_is_one_line_and_exit_2(picture, tmp_path, capsys):
    """A video with no person in it (a uniform gray, or pure noise) gives `moca-drake landmarks`
    one line naming the video and saying that no person was found in any of its frames, exit 2,
    and no landmark file."""
    cv2 = pytest.importorskip("cv2")
    from moca_drake.app.cli import main

    video = tmp_path / f"{picture}.mp4"
    writer = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"mp4v"), 10.0, (160, 120))
    rng = np.random.default_rng(0)
    for _ in range(10):
        frame = (np.full((120, 160, 3), 128, np.uint8) if picture == "gray"
                 else rng.integers(0, 256, (120, 160, 3), dtype=np.uint8))
        writer.write(frame)
    writer.release()
    out = tmp_path / "out.npz"
    assert main(["landmarks", str(video), "--out", str(out), "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(video) in err[0] and "no person found in any of its 10 frames" in err[0], err
    assert not out.exists()


def _cmu_sampled(name, tmp_path):
    """CMU capture ``name`` (tests/data: its header and sampled frames) as camera landmarks."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_cmu_sampled_landmarks", DATA / "make_cmu_sampled_landmarks.py")
    maker = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(maker)
    return maker.LandmarksOfSampledCapture(name, tmp_path)


@pytest.mark.parametrize("name", ["cmu_15_06", "cmu_15_07"])
def test_a_person_leaning_forward_to_reach_keeps_balance_and_commands_nothing(name, tmp_path):
    """CMU 15_06 "lean forward, reach for" and 15_07 "lean forward, tiptoe, reach for" (a person
    reaching forward, up and to the sides, feet in place, rising on tiptoe in 15_07; motion
    capture as a camera's landmarks): to reach, the trunk leans, but a person who reaches keeps
    the CoM over the feet, and so the CoP stays in the dead-zone (its edge 9 cm ahead of the feet's
    centre; the CoM stays within 5 cm of it fore and aft) but for moments, by at most a centimetre.
    The person means to reach, not to drive: ΔCP is 0 on at least 95 % of the 80 Hz ticks and never
    beyond 1 cm (Eq. 16's τ_vir = K_S ΔCP at most 3 N, against the 60 N it saturates at; through the
    whole loop the base moves 2 cm, docs/operators.md), no frame is dropped, no mode switch."""
    frames = LoadLandmarks(_cmu_sampled(name, tmp_path))
    rows = _human_side(RecordedCameraFrames(frames, CalibrateLandmarks(frames, 75.0)))
    dcp, phase, status = rows[:, 1:3], rows[:, 5], rows[:, 6:]
    assert status[:, 0].mean() > 0.98 and np.all(status[-1, 3:] == 0)  # seen, no frame dropped
    moving = np.any(dcp != 0.0, axis=1)
    assert moving.mean() < 0.05, "a person reaching is outside the dead-zone for moments only"
    assert np.max(np.linalg.norm(dcp, axis=1)) < 0.01
    assert set(phase) == {Phase.kLocomotion}

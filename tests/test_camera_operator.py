"""The camera operator on real people (tests/data/README.md): MediaPipe on photographs and a clip of
a person, the landmark → body mapping, and recordings through the whole loop."""

import math
import subprocess
import sys
import time

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from moca_drake.devices.camera.camera_operator import CalibrateLandmarks, CameraOperator, RecordedCameraFrames, \
    poses_from_landmarks
from moca_drake.devices.camera.landmark_frames import (CAMERA_TO_WORLD, LM, NUM_LANDMARKS, LandmarkFrames, LoadLandmarks,
                                                SaveLandmarks, hand_closure)
from moca_drake.devices.camera.pose_landmarks import MakeLandmarkMapping, SegmentPosesFromLandmarks
from moca_drake.errors import InputError
from moca_drake.human.body_model import INDEX, CenterOfMass, FootPoints, ForwardKinematics, MakeBodyModel, Subject
from moca_drake.human.cop_estimator import CopEstimator
from moca_drake.human.mode_switch import ModeSwitch, ModeSwitchConfig
from moca_drake.human.sesc import SescModel, sesc_from_body
from moca_drake.human.tele_impedance import operator_heading
from moca_drake.primitives import ConstantVector

from conftest import DATA

pytest.importorskip("mediapipe", reason="the webcam extra: pip install -e '.[webcam]'")

from moca_drake.devices.camera.mediapipe_pose import MediaPipeDetector, ReadVideo  # noqa: E402


def _detect(name):
    import cv2

    with MediaPipeDetector(video=False) as detector:
        return detector.Detect(cv2.cvtColor(cv2.imread(str(DATA / name)), cv2.COLOR_BGR2RGB))


@pytest.fixture(scope="module")
def photos():
    return {name: _detect(f"person_{name}.jpg") for name in ("standing", "squat", "right_arm_out")}


def _frames(*detections):
    return LandmarkFrames("photos", np.arange(len(detections)) * 0.1, np.array([d.world for d in detections]),
                          np.array([d.visibility for d in detections]))


def _in_heading(mapping, landmarks):
    """The mapped body's CoM relative to the feet's centroid, and its thorax's forward tilt (deg),
    in the operator's heading frame."""
    p, R = SegmentPosesFromLandmarks(landmarks, mapping)
    H = operator_heading(R[INDEX["Pelvis"]])
    com = CenterOfMass(mapping.body, p, R)
    feet = FootPoints(mapping.body, p, R)
    d = H.T @ np.r_[com[:2] - feet[:, :2].mean(axis=0), 0.0]
    z = H.T @ R[INDEX["T8"]][:, 2]
    return d[:2], math.degrees(math.atan2(z[0], z[2])), p


def _run(system_ports, seconds):
    """Steps a diagram of one operator-like system feeding the given consumer; returns the simulator."""
    sim = Simulator(system_ports)
    sim.AdvanceTo(seconds)
    return sim


def test_the_standing_person_is_found_calibrated_and_inside_the_dead_zone(photos):
    """Standing upright with her arms at her sides: every landmark the mapping needs is seen; the
    calibration gives a plausible stature; the body's segments lie within a few centimetres of
    MediaPipe's joints; the CoP estimator (SESC of that body, Eq. 16's input) finds the CoP inside
    the dead-zone (ΔCP = 0) and both hands are inside the mode switch's cylinder."""
    d = photos["standing"]
    frames = _frames(d)
    assert frames.seen()[0]
    mapping = MakeLandmarkMapping(frames, 60.0)
    assert 1.45 < mapping.body.subject.height < 1.95
    p, R = SegmentPosesFromLandmarks(d.world, mapping)
    W = d.world @ (mapping.level @ CAMERA_TO_WORLD).T
    offset = p[INDEX["Pelvis"]] - 0.5 * (W[LM["left_hip"]] + W[LM["right_hip"]])
    for segment, landmark in (("RightForeArm", "right_elbow"), ("RightHand", "right_wrist"), ("LeftHand", "left_wrist"),
                              ("RightLowerLeg", "right_knee"), ("LeftFoot", "left_ankle")):
        # The rigid body's joints where MediaPipe puts them (its own noise is a few cm).
        assert np.linalg.norm(p[INDEX[segment]] - offset - W[LM[landmark]]) < 0.04, segment
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVector(poses_from_landmarks(d.world, mapping)))
    cop = builder.AddSystem(CopEstimator(SescModel(d=sesc_from_body(mapping.body), calibration_rms_m=float("nan"),
                                                   num_postures=0), mapping.body))
    switch = builder.AddSystem(ModeSwitch())
    builder.Connect(source.get_output_port(), cop.get_segment_poses_input_port())
    builder.Connect(source.get_output_port(), switch.get_segment_poses_input_port())
    diagram = builder.Build()
    sim = _run(diagram, 1.0)
    ctx = sim.get_context()
    np.testing.assert_array_equal(cop.GetOutputPort("cop_displacement").Eval(cop.GetMyContextFromRoot(ctx)), 0.0)
    assert switch.GetOutputPort("mode").Eval(switch.GetMyContextFromRoot(ctx))[0] == 0.0
    np.testing.assert_array_equal(switch.GetOutputPort("hands_outside").Eval(switch.GetMyContextFromRoot(ctx)), 0.0)


def test_the_squat_leans_the_trunk_forward_and_takes_the_com_back(photos):
    """Squatting, calibrated on her standing photo: the mapped thorax leans forward by more than
    15° in her own heading (it is upright standing), and the CoM estimate moves back, behind
    the feet's centroid (the hips go back: what a camera sees of a squat; MediaPipe's monocular
    depth places it further back than balance allows, docs/operators.md)."""
    mapping = MakeLandmarkMapping(_frames(photos["standing"], photos["squat"]), 60.0,
                                  which=np.array([True, False]))
    com_standing, tilt_standing, _ = _in_heading(mapping, photos["standing"].world)
    com_squat, tilt_squat, _ = _in_heading(mapping, photos["squat"].world)
    assert abs(tilt_standing) < 8.0
    assert tilt_squat > 15.0
    assert com_squat[0] < com_standing[0] - 0.05


def test_the_right_arm_stretched_out_enters_manipulation(photos):
    """The man with his right arm stretched out to his side, the left down, held as the photo
    (0.5 s is the hold the mode switch asks for): the right hand is outside the cylinder, the left
    inside, and the mode switch enters Manipulation after its hold; the standing woman, held as
    long, stays in Locomotion."""
    d = photos["right_arm_out"]
    mapping = MakeLandmarkMapping(_frames(d), 75.0)
    _, _, p = _in_heading(mapping, d.world)
    config = ModeSwitchConfig()
    right = math.hypot(*(p[INDEX["RightHand"], :2] - p[INDEX["T8"], :2]))
    left = math.hypot(*(p[INDEX["LeftHand"], :2] - p[INDEX["T8"], :2]))
    assert right > config.radius + config.hysteresis
    assert left < config.radius - config.hysteresis
    builder = DiagramBuilder()
    source = builder.AddSystem(ConstantVector(poses_from_landmarks(d.world, mapping)))
    switch = builder.AddSystem(ModeSwitch(config))
    builder.Connect(source.get_output_port(), switch.get_segment_poses_input_port())
    sim = _run(builder.Build(), (config.hold_frames + 2) * config.period)
    assert switch.GetOutputPort("mode").Eval(switch.GetMyContextFromRoot(sim.get_context()))[0] == 1.0


def test_the_mapping_of_the_nominal_n_pose_is_the_identity():
    """Landmarks placed on the nominal body in its N-pose (every segment frame the world's) map back
    onto that pose: orientations the identity, origins within a millimetre (the mapping's own
    geometry, apart from any detector)."""
    body = MakeBodyModel(Subject(height=1.75, mass=75.0))
    R = np.tile(np.eye(3), (23, 1, 1))
    p = ForwardKinematics(body, np.array([0.0, 0.0, body.hip_height]), R)
    W = np.full((NUM_LANDMARKS, 3), np.nan)
    for side, s in (("Right", "right"), ("Left", "left")):
        for landmark, segment in (("shoulder", "UpperArm"), ("elbow", "ForeArm"), ("wrist", "Hand"), ("hip", "UpperLeg"),
                                  ("knee", "LowerLeg"), ("ankle", "Foot")):
            W[LM[f"{s}_{landmark}"]] = p[INDEX[f"{side}{segment}"]]
        W[LM[f"{s}_heel"]] = p[INDEX[f"{side}Foot"]] + body.heel
        W[LM[f"{s}_foot_index"]] = p[INDEX[f"{side}Toe"]] + body.toe_tip
        hand_end = p[INDEX[f"{side}Hand"]] + body.distal_offset(INDEX[f"{side}Hand"]) * 0.6
        W[LM[f"{s}_index"]] = hand_end + [0.02, 0.0, 0.0]
        W[LM[f"{s}_pinky"]] = hand_end - [0.02, 0.0, 0.0]
    head = p[INDEX["Head"]]
    W[LM["nose"]] = head + [0.10, 0.0, 0.05]
    W[LM["left_ear"]], W[LM["right_ear"]] = head + [0.0, 0.07, 0.05], head + [0.0, -0.07, 0.05]
    camera = (W - 0.5 * (W[LM["left_hip"]] + W[LM["right_hip"]])) @ CAMERA_TO_WORLD
    frames = LandmarkFrames("n-pose", np.zeros(1), camera[None], np.ones((1, NUM_LANDMARKS)))
    mapping = MakeLandmarkMapping(frames, 75.0)
    np.testing.assert_allclose(mapping.level, np.eye(3), atol=1e-9)
    q, Rq = SegmentPosesFromLandmarks(camera, mapping)
    np.testing.assert_allclose(Rq, R, atol=1e-9)
    np.testing.assert_allclose(q - q[INDEX["Pelvis"]], p - p[INDEX["Pelvis"]], atol=1e-3)


@pytest.mark.parametrize("name, open_", [("hand_open_a", True), ("hand_open_b", True), ("hand_fist_a", False),
                                          ("hand_fist_b", False)])
def test_open_hands_and_fists_of_real_people(name, open_):
    """MediaPipe Hands on real people's hands (tests/data/README.md): four fingers spread give a
    finger ratio near HAND_OPEN_RATIO and closure 0 from a relaxed hand; a fist with the thumb
    down gives a ratio near HAND_FIST_RATIO and a closure of at least 0.75, whichever hand it is."""
    import cv2
    from mediapipe.python.solutions import hands

    from moca_drake.devices.camera.landmark_frames import HAND_FIST_RATIO, HAND_OPEN_RATIO, finger_ratio

    image = cv2.cvtColor(cv2.imread(str(DATA / f"{name}.jpg")), cv2.COLOR_BGR2RGB)
    with hands.Hands(static_image_mode=True, max_num_hands=1, model_complexity=1) as detector:
        result = detector.process(image)
    assert result.multi_hand_world_landmarks, name
    ratio = finger_ratio(np.array([[p.x, p.y, p.z] for p in result.multi_hand_world_landmarks[0].landmark]))
    if open_:
        assert abs(ratio - HAND_OPEN_RATIO) < 0.15
        assert hand_closure(ratio) == 0.0
    else:
        assert abs(ratio - HAND_FIST_RATIO) < 0.2
        assert hand_closure(ratio) >= 0.75


def test_hand_closure_is_relative_to_the_relaxed_hand():
    """0 at the person's relaxed ratio or more open, 1 at a fist's or more closed, linear between;
    the relaxed ratio kept 0.2 above a fist's; NaN stays NaN."""
    from moca_drake.devices.camera.landmark_frames import HAND_FIST_RATIO

    assert hand_closure(1.45, relaxed=1.45) == 0.0
    assert hand_closure(1.8, relaxed=1.45) == 0.0
    assert hand_closure(HAND_FIST_RATIO, relaxed=1.45) == 1.0
    assert hand_closure(0.5 * (1.45 + HAND_FIST_RATIO), relaxed=1.45) == pytest.approx(0.5)
    assert hand_closure(HAND_FIST_RATIO + 0.1, relaxed=HAND_FIST_RATIO) == pytest.approx(0.5)
    assert math.isnan(hand_closure(float("nan")))


@pytest.fixture(scope="module")
def squats():
    return ReadVideo(DATA / "person_squats.mp4")


def test_the_clip_is_read_at_its_own_frame_times(squats):
    """The clip's 65 frames at 5 fps: times 0.2 s apart; the person seen in every frame."""
    assert squats.num_frames == 65
    np.testing.assert_allclose(np.diff(squats.times_s), 0.2, atol=1e-6)
    assert squats.seen().all()


def test_a_squatting_person_drives_the_base_the_way_her_cop_moves(squats, tmp_path):
    """The clip through the whole loop (navigation scene, Locomotion): no frame dropped or
    rejected; while her CoP estimate is out of the dead-zone the base moves along the virtual
    torque (Eq. 16 → Eq. 5: the admittance is isotropic, so within its transients, the
    navigation scenario's bound); the squats take her CoM estimate back, behind her heels (no
    static stance has it there: MediaPipe's depth), so the CoP is taken back to the support
    polygon and ΔCP is at most the margin between the dead-zone and the polygon, (1 − √0.5) of
    the foot's half length; the base backs away, bounded so."""
    from moca_drake.app.scenarios import RunScenario
    from moca_drake.devices.operator_source import OperatorSource

    path = tmp_path / "squats.npz"
    SaveLandmarks(path, squats)
    log = tmp_path / "log.npz"
    m = RunScenario("navigation", operator=OperatorSource.Parse(f"landmarks:{path}"), log_path=log)
    assert not any(m["operator_rejected_frames"].values()), m["operator_rejected_frames"]  # gate and camera
    assert m["operator_losses"] == 0
    assert m["lean_motion_angle_deg"]["median"] < 15.0
    data = np.load(log)
    loco = data["mode"][:, 0] < 0.5
    cop = data["cop_displacement"]
    assert np.any(np.linalg.norm(cop[loco], axis=1) > 0.0)
    backward = loco & (cop[:, 0] < -0.01)
    assert backward.sum() > 0
    nq = data["plant_state"].shape[1] // 2
    assert np.mean(data["plant_state"][backward, nq]) < 0.0  # moving back while her CoP is behind
    body = CalibrateLandmarks(squats, 75.0).body
    foot = float(np.linalg.norm((body.offsets[INDEX["RightToe"]] + body.toe_tip) - body.heel))  # heel to toe tip
    assert np.max(np.abs(cop[:, 0])) <= (1.0 - math.sqrt(0.5)) * 0.5 * foot + 0.005
    # She never makes a fist: the SoftHand stays open (her relaxed hands calibrated as relaxed).
    np.testing.assert_array_equal(data["hand_closure_commanded"], 0.0)


def test_a_lost_person_is_a_lost_operator(squats, tmp_path):
    """Frames 20-29 of the clip with the feet unseen (visibility 0: out of view): those frames
    give NaN poses, the watchdog counts a loss and the base is stopped; when she is seen again the
    loop resumes."""
    from moca_drake.app.scenarios import RunScenario
    from moca_drake.devices.operator_source import OperatorSource

    hidden = LandmarkFrames(squats.source, squats.times_s, squats.world, squats.visibility.copy(),
                            squats.right_hand, squats.left_hand)
    hidden.visibility[20:30, [LM["left_ankle"], LM["right_ankle"], LM["left_heel"], LM["right_heel"]]] = 0.0
    path = tmp_path / "hidden.npz"
    SaveLandmarks(path, hidden)
    log = tmp_path / "log.npz"
    m = RunScenario("navigation", operator=OperatorSource.Parse(f"landmarks:{path}"), log_path=log)
    assert m["operator_losses"] == 1
    data = np.load(log)
    t, lost = data["t"], data["operator_watchdog"][:, 0]
    assert np.all(lost[(t > 4.1) & (t < 5.9)] == 1.0)
    assert np.all(lost[(t > 6.5) & (t <= m["recording_duration_s"])] == 0.0)
    assert lost[-1] == 1.0 and m["base_speed_at_end_m_s"] < 0.01  # the recording over: gone, the base at rest


def test_the_cmu_bend_drives_the_base_the_way_the_cop_leaves_the_dead_zone(tmp_path):
    """CMU capture 02_06 (a real person bending over, scooping with the right arm, rising, lifting
    it) as camera landmarks through the loop, calibrated on its standing frames: no frame
    rejected; the bend and the scoop take the CoP out of the dead-zone by a few centimetres
    (docs/operators.md), and while in Locomotion the base moves along the virtual torque (Eq. 16
    → Eq. 5, the navigation scenario's bound: the admittance is isotropic) and ends up displaced
    the way the CoP left the dead-zone."""
    from moca_drake.app.scenarios import RunScenario
    from moca_drake.devices.operator_source import OperatorSource

    log = tmp_path / "log.npz"
    m = RunScenario("navigation", operator=OperatorSource.Parse(f"landmarks:{DATA / 'cmu_02_06_landmarks.npz'}"),
                    log_path=log)
    assert not any(m["operator_rejected_frames"].values()), m["operator_rejected_frames"]  # gate and camera
    assert m["operator_losses"] == 0
    assert m["lean_motion_angle_deg"]["median"] < 15.0
    data = np.load(log)
    loco = data["mode"][:, 0] < 0.5
    cop, base = data["cop_displacement"][loco], data["plant_state"][loco, :2]
    assert np.max(np.linalg.norm(cop, axis=1)) > 0.005  # out of the dead-zone
    assert np.max(np.abs(data["plant_state"][loco, 2])) < 0.1  # the base barely turns: its frame is the world's
    assert float(np.sum(cop, axis=0) @ (base[-1] - base[0])) > 0.0


def test_a_bad_landmark_file_is_named_in_one_line(tmp_path):
    good = LoadLandmarks(DATA / "cmu_02_06_landmarks.npz")
    cases = {
        "missing.npz": None,
        "not_npz.npz": b"not a zip",
        "short.npz": dict(times_s=good.times_s, world=good.world[:-1], visibility=good.visibility),
        "far.npz": dict(times_s=good.times_s, world=np.where(np.arange(good.num_frames)[:, None, None] == 3, 50.0,
                                                             good.world), visibility=good.visibility),
        "backwards.npz": dict(times_s=good.times_s[::-1], world=good.world, visibility=good.visibility),
    }
    for name, content in cases.items():
        path = tmp_path / name
        if isinstance(content, bytes):
            path.write_bytes(content)
        elif content is not None:
            np.savez(path, **content)
        with pytest.raises(InputError) as e:
            LoadLandmarks(path)
        assert str(path) in str(e.value) and "\n" not in str(e.value), name
    result = subprocess.run([sys.executable, "-m", "moca_drake.app.cli", "run", "navigation", "--operator",
                             f"landmarks:{tmp_path / 'far.npz'}"], capture_output=True, text=True)
    assert result.returncode == 2
    assert "frame 3" in result.stderr and "Traceback" not in result.stderr
    for argv, named in ((["landmarks", str(DATA / "person_squats.mp4"), "--out", str(tmp_path / "x.csv")], "x.csv"),
                        (["landmarks", str(tmp_path / "none.mp4"), "--out", str(tmp_path / "x.npz")], "none.mp4"),
                        (["run", "navigation", "--operator", f"webcam,record:{tmp_path / 'no' / 'x.npz'}"], "no")):
        result = subprocess.run([sys.executable, "-m", "moca_drake.app.cli", *argv], capture_output=True, text=True)
        assert result.returncode == 2 and named in result.stderr and len(result.stderr.strip().splitlines()) == 1, \
            (argv, result.stderr)


def test_the_camera_operator_holds_the_hand_and_stands_in_for_emg():
    """The right fist closes the SoftHand once held HAND_HOLD_S (hysteresis: a closure between
    HAND_OPEN and HAND_CLOSE changes nothing; held while the hand is unseen), an open hand held
    as long opens it; the left fist's closure held over the last HAND_HOLD_S is the EMG
    stand-in's activation, relaxed when unseen. Both hands are seen relaxed (a ratio of 1.4) in
    the calibration's first second: that is their closure 0."""
    from moca_drake.devices.camera.camera_operator import HAND_HOLD_S
    from moca_drake.devices.camera.landmark_frames import HAND_FIST_RATIO, HAND_OPEN_RATIO

    frames = LoadLandmarks(DATA / "cmu_02_06_landmarks.npz")  # 30 Hz
    n = frames.num_frames
    right, left = np.full(n, np.nan), np.full(n, np.nan)
    relaxed = 1.4
    right[:30] = left[:30] = relaxed  # seen relaxed in the calibration second
    between = 0.5 * (relaxed + HAND_FIST_RATIO)  # closure 0.5
    right[40:50], right[50:60], right[70:80] = HAND_FIST_RATIO - 0.1, between, HAND_OPEN_RATIO
    left[40:60] = HAND_FIST_RATIO - 0.1
    frames = LandmarkFrames(frames.source, frames.times_s, frames.world, frames.visibility, right, left)
    mapping = CalibrateLandmarks(frames, 75.0)
    assert mapping.hands_relaxed == (relaxed, relaxed)
    camera = CameraOperator(RecordedCameraFrames(frames, mapping))
    sim = Simulator(camera)
    ctx = sim.get_context()
    hand = lambda: camera.GetOutputPort("hand_closure_commanded").Eval(ctx)[0]  # noqa: E731
    proxy = lambda: camera.GetOutputPort("co_contraction_proxy").Eval(ctx)[0]  # noqa: E731
    hold = int(np.ceil(HAND_HOLD_S * 30))  # frames
    expected = [(40 + hold - 2, 0.0, 0.0), (40 + hold + 1, 1.0, 1.0), (55, 1.0, 1.0), (65, 1.0, 0.0),
                (70 + hold - 2, 1.0, 0.0), (70 + hold + 1, 0.0, 0.0), (85, 0.0, 0.0)]
    for k, h, a in expected:
        sim.AdvanceTo(frames.times_s[k] + 0.01)
        assert (hand(), proxy()) == (h, a), k
    assert camera.GetOutputPort("emg").Eval(ctx).shape[1] == 2


def test_a_hand_never_seen_relaxed_never_closes_the_softhand():
    """No hand in view in the calibration (the hands too small in the picture, say), then a
    right fist held for a second with the arm raised: the hand was never calibrated, so what a
    fist is for this person is unknown, and the SoftHand stays open; the left fist does not
    stiffen the arm. Seen relaxed later with the arms at the sides, a hand is calibrated then:
    a fist after that closes the SoftHand."""
    from moca_drake.devices.camera.camera_operator import HAND_LATE_CALIBRATION_FRAMES
    from moca_drake.devices.camera.landmark_frames import HAND_FIST_RATIO

    frames = LoadLandmarks(DATA / "cmu_02_06_landmarks.npz")  # 30 Hz: standing frames first, then the bend
    n = frames.num_frames
    right, left = np.full(n, np.nan), np.full(n, np.nan)
    right[40:70] = left[40:70] = HAND_FIST_RATIO - 0.1
    unseen = LandmarkFrames(frames.source, frames.times_s, frames.world, frames.visibility, right, left)
    mapping = CalibrateLandmarks(unseen, 75.0)
    assert all(math.isnan(r) for r in mapping.hands_relaxed)
    camera = CameraOperator(RecordedCameraFrames(unseen, mapping))
    sim = Simulator(camera)
    ctx = sim.get_context()
    for k in range(40, 75, 5):
        sim.AdvanceTo(frames.times_s[k] + 0.01)
        assert camera.GetOutputPort("hand_closure_commanded").Eval(ctx)[0] == 0.0
        assert camera.GetOutputPort("co_contraction_proxy").Eval(ctx)[0] == 0.0
    # Seen relaxed with the arms at the sides after the calibration: its standing frames (the
    # arms at the sides, 0-13) played again with the right hand seen relaxed, then with a fist.
    standing = np.flatnonzero(frames.arms_down())
    assert standing.size >= HAND_LATE_CALIBRATION_FRAMES
    idx = np.concatenate([standing] * 4)
    right2 = np.full(idx.size, np.nan)
    right2[standing.size:2 * standing.size] = 1.4
    right2[2 * standing.size:] = HAND_FIST_RATIO - 0.1
    times = np.arange(idx.size) / 30.0
    times[standing.size:] += 1.0  # the second block after the calibration's second
    seen_late = LandmarkFrames(frames.source, times, frames.world[idx], frames.visibility[idx], right2,
                               np.full(idx.size, np.nan))
    mapping = CalibrateLandmarks(seen_late, 75.0)
    assert math.isnan(mapping.hands_relaxed[0])  # calibrated on the first block: no hand seen
    frames_late = RecordedCameraFrames(seen_late, mapping)
    assert frames_late.mapping.hands_relaxed[0] == pytest.approx(1.4)  # then seen relaxed
    camera = CameraOperator(frames_late)
    sim = Simulator(camera)
    sim.AdvanceTo(times[-1])
    assert camera.GetOutputPort("hand_closure_commanded").Eval(sim.get_context())[0] == 1.0


def test_a_live_camera_runs_its_estimator_in_another_process(tmp_path):
    """The clip played as a live camera (its frame rate): calibrated on its first second, the
    frames arrive mapped from the worker process, each stamped with its capture time; the loop
    reads them; when the clip ends the person is lost (no frame for stall_timeout); the session's
    landmarks are saved at the end."""
    from moca_drake.devices.camera.webcam import LiveCameraFrames, WebcamConfig

    record = tmp_path / "session.npz"
    # The clip played as a 10 fps camera (13 s of it in 6.5 s; the frames due while the estimator
    # is busy dropped, as a camera's: a slow machine sends fewer, each at its own capture time).
    camera = LiveCameraFrames.Start(str(DATA / "person_squats.mp4"), 60.0,
                                    WebcamConfig(stall_timeout=0.5, file_fps=10.0), pace=True, record=str(record))
    try:
        assert 1.45 < camera.mapping.body.subject.height < 1.95
        deadline = time.monotonic() + 60.0
        frame = None
        while time.monotonic() < deadline and (frame is None or not np.all(np.isfinite(frame.poses))):
            frame = camera.frame_at(0.0)
            time.sleep(0.05)
        assert frame is not None and np.all(np.isfinite(frame.poses))
        while time.monotonic() < deadline and not camera.status()["ended"]:
            time.sleep(0.1)
        status = camera.status()
        assert status["frames"] >= 3 and status["error"] is None
        assert status["estimator_s"]["median"] > 0.0
        time.sleep(0.6)
        assert camera.frame_at(0.0) is None  # the clip over: nobody
    finally:
        camera.close()
    # The session, recorded from the calibration on, replays as a landmark file: every frame the
    # worker sent, at the capture's own times (whole frame periods of the 10 fps camera).
    session = LoadLandmarks(record)
    assert session.num_frames >= status["frames"]  # the calibration's frames too
    assert session.seen().all()
    periods = np.diff(session.times_s) * 10.0
    np.testing.assert_allclose(periods, np.round(periods), atol=1e-6)
    assert np.all(periods >= 1.0 - 1e-6)


def test_limbs_unlike_the_calibrated_body_are_nobody(photos):
    """The rigid body hides a frame's proportions from the pose gate, so the mapping checks the
    landmarks' limbs against the calibration (the gate's tolerance, max(30 %, 3 cm)): the
    standing woman's landmarks shrunk to half size (someone else, a collapsed estimate) map to
    nobody; grown by 10 % they are still her."""
    d = photos["standing"]
    mapping = MakeLandmarkMapping(_frames(d), 60.0)
    assert SegmentPosesFromLandmarks(d.world * 0.5, mapping) is None
    assert SegmentPosesFromLandmarks(d.world * 1.1, mapping) is not None


@pytest.mark.parametrize("name", ["hand_fist_a", "hand_open_b"])
def test_an_upper_body_in_view_is_calibrated_without_legs(name, tmp_path):
    """A man seated at a table (hips and legs hidden) and one standing cut at the thighs
    (tests/data/README.md), each with a hand raised: that is not the calibration's posture (the
    arms down), which CalibrateLandmarks says. Calibrated on the photograph anyway, the mapping
    takes the upper body only: a plausible stature from the arms, each upper arm and forearm
    along MediaPipe's (within 1°; their lengths the calibrated body's); through the loop no frame
    is rejected and the base does not drive (no feet: Locomotion's input neutral, as an
    upper-body suit's; tests/test_real_people.py runs a seated woman's clip)."""
    from moca_drake.app.scenarios import BuildScenario
    from moca_drake.devices.operator_source import OperatorSource

    d = _detect(f"{name}.jpg")
    frames = _frames(d)
    assert not frames.seen()[0] and frames.seen(upper_body=True)[0]
    with pytest.raises(InputError, match="arms at the sides"):
        CalibrateLandmarks(frames, 75.0)
    mapping = MakeLandmarkMapping(frames, 75.0)
    assert mapping.upper_body
    assert 1.5 < mapping.body.subject.height < 2.0
    p, R = SegmentPosesFromLandmarks(d.world, mapping)
    W = d.world @ (mapping.level @ CAMERA_TO_WORLD).T
    for side, s in (("Right", "right"), ("Left", "left")):
        for (a, b), (la, lb) in ((("UpperArm", "ForeArm"), ("shoulder", "elbow")), (("ForeArm", "Hand"), ("elbow", "wrist"))):
            mapped = p[INDEX[f"{side}{b}"]] - p[INDEX[f"{side}{a}"]]
            seen = W[LM[f"{s}_{lb}"]] - W[LM[f"{s}_{la}"]]
            cos = mapped @ seen / (np.linalg.norm(mapped) * np.linalg.norm(seen))
            assert math.degrees(math.acos(min(1.0, cos))) < 1.0, (side, b)  # along MediaPipe's segment
    n = 60
    still = LandmarkFrames(name, np.arange(n) / 30.0, np.repeat(d.world[None], n, 0),
                           np.repeat(d.visibility[None], n, 0))
    path = tmp_path / "still.npz"
    SaveLandmarks(path, still)
    with pytest.raises(InputError, match="arms at the sides"):  # the loop's calibration refuses it too
        BuildScenario("navigation", OperatorSource.Parse(f"landmarks:{path}"))


def test_both_calibrations_agree_on_a_person_seen_whole(photos):
    """The standing woman calibrated whole and with her legs hidden (their visibility set to 0):
    the upper-body calibration's stature, from her arms, within 5 % of the whole body's."""
    d = photos["standing"]
    whole = MakeLandmarkMapping(_frames(d), 60.0)
    hidden = _frames(d)
    for name in ("knee", "ankle", "heel", "foot_index"):
        hidden.visibility[:, [LM[f"left_{name}"], LM[f"right_{name}"]]] = 0.0
    upper = CalibrateLandmarks(hidden, 60.0)
    assert upper.upper_body and not whole.upper_body
    assert upper.body.subject.height == pytest.approx(whole.body.subject.height, rel=0.05)


def test_a_forward_lean_seen_by_a_camera_drives_the_base_forward(tmp_path):
    """The sign of the whole chain, on our own body model (no real recording of a person leaning
    from the ankles could be found, docs/operators.md): the synthetic operator leaning forward
    0.19 rad from the ankles, as a camera's landmarks (moca_drake.app.input_faults), drives the
    base forward (+x, the way the person faces), not sideways."""
    from moca_drake.app.input_faults import WriteLandmarkRecording
    from moca_drake.app.scenarios import RunScenario
    from moca_drake.devices.operator_source import OperatorSource

    path = WriteLandmarkRecording(tmp_path)
    m = RunScenario("navigation", operator=OperatorSource.Parse(f"landmarks:{path}"))
    x, y, _ = m["base_final"]
    assert x > 0.05 and abs(y) < 0.2 * x

"""Losing the operator: the watchdog, the commanded stop of the base, and a recording without legs."""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from scipy.spatial.transform import Rotation

from moca_drake.human.body_model import NUM_SEGMENTS, SEGMENTS, ForwardKinematics, MakeBodyModel
from moca_drake.human.human_signal import pack_poses
from moca_drake.human.operator_watchdog import OperatorWatchdog, OperatorWatchdogConfig
from moca_drake.human.postures import StandingPose
from moca_drake.robot.admittance import AdmittanceConfig

BODY = MakeBodyModel()


def lean(pitch: float):
    """Standing, the whole body pivoting forward about the ankles by ``pitch`` (rad), feet flat."""
    rel = np.tile(np.eye(3), (NUM_SEGMENTS, 1, 1))
    R = Rotation.from_euler("y", pitch).as_matrix()
    rel[0] = R
    for side in ("Right", "Left"):
        rel[SEGMENTS.index(f"{side}Foot")] = R.T
    p0, R_seg = StandingPose(BODY, rel)
    return ForwardKinematics(BODY, p0, R_seg), R_seg


def test_watchdog_trips_on_a_bad_frame_and_resumes_after_a_fresh_run():
    """Lost from the start; back after resume_frames valid frames; one NaN frame trips it at once
    (counted), and one good frame between bad ones does not bring the operator back."""
    config = OperatorWatchdogConfig()
    watchdog = OperatorWatchdog(config)
    simulator = Simulator(watchdog)
    context = simulator.get_mutable_context()
    p, R = lean(0.0)
    good = pack_poses(p, Rotation.from_matrix(R).as_quat(scalar_first=True))
    bad = good.copy()
    bad[10] = math.nan
    port = watchdog.get_segment_poses_input_port()
    lost = watchdog.GetOutputPort("operator_lost")
    status = watchdog.GetOutputPort("watchdog_status")
    h = config.period
    seen = []
    for frame in [good] * 4 + [bad] + [good] + [bad] + [good] * 4:
        port.FixValue(context, frame)
        simulator.AdvanceTo(context.get_time() + h)
        seen.append(lost.Eval(context)[0])
    # Frames at t = 0, h, 2h, ... (the update at each frame time, then the output).
    assert seen == [1, 1, 0, 0, 1, 1, 1, 1, 1, 0, 0]
    s = status.Eval(context)
    assert s[1] == 2 and s[2] == 1  # two invalid frames, one loss (the second came while lost)
    assert s[4] == pytest.approx(4 * h)


def test_admittance_stop_reaches_zero_within_the_stop_time():
    """The commanded stop from the admittance's speed limit straight ahead (the longest): zero
    after v_max / a_stop = 0.6 / 2 = 0.3 s, to one admittance period (the ramp moves in whole
    ticks), each step within the stop deceleration (the base interface's limits)."""
    from moca_drake.robot.admittance import Admittance

    config = AdmittanceConfig()
    admittance = Admittance(config)
    simulator = Simulator(admittance)
    context = simulator.get_mutable_context()
    admittance.get_virtual_torque_input_port().FixValue(context, [1e3, 0.0, 1e3])  # far beyond the limits
    admittance.get_external_torque_input_port().FixValue(context, np.zeros(3))
    admittance.get_base_state_measured_input_port().FixValue(context, np.zeros(6))
    admittance.get_stop_input_port().FixValue(context, [0.0])
    simulator.AdvanceTo(3.0)
    v = admittance.get_base_velocity_desired_output_port().Eval(context).copy()
    assert v[0] == pytest.approx(config.max_velocity[0], rel=1e-9)
    admittance.get_stop_input_port().FixValue(context, [1.0])
    h = config.period
    ticks, previous = 0, v
    while np.any(previous != 0.0):  # one update at a time, as the Simulator applies them
        context.SetDiscreteState(admittance.EvalUniquePeriodicDiscreteUpdate(context))
        ticks += 1
        v = admittance.get_base_velocity_desired_output_port().Eval(context).copy()
        assert np.all(np.abs(v - previous) <= np.asarray(config.stop_deceleration) * h * (1 + 1e-9))
        previous = v
    expected = max(config.max_velocity[0] / config.stop_deceleration[0], config.max_velocity[2] / config.stop_deceleration[2])
    assert expected == pytest.approx(0.3)
    assert ticks * h <= expected + h + 1e-9


@pytest.fixture
def leaning_recording(tmp_path):
    """An MVNX recording: 1 s standing, then leaning forward 0.22 rad (the CoM some 5 cm beyond the
    dead-zone's front edge) until its end at 3 s."""
    from test_recorded_data import write_mvnx

    def pose(t):
        p, R = lean(0.22 * min(max(t - 1.0, 0.0) / 0.5, 1.0))
        return p, R, None

    def write(configuration: str):
        return write_mvnx(tmp_path / f"{configuration}.mvnx", frames=181, rate=60.0, pose=pose,
                          configuration=configuration)
    return write


def _run_recording(path, duration):
    from moca_drake.teleoperation import MakeTeleoperationDiagram, TeleoperationConfig
    from moca_drake.devices.operator_source import OperatorSource

    config = TeleoperationConfig(scene="navigation", operator_source=OperatorSource(kind="mvnx", mvnx=str(path)))
    teleop = MakeTeleoperationDiagram(config, tasks=[])
    simulator = Simulator(teleop.diagram)
    context = simulator.get_mutable_context()
    teleop.moca.grasp.Initialize(teleop.moca.plant.GetMyMutableContextFromRoot(context))
    simulator.Initialize()
    admittance, watchdog = teleop["admittance"], teleop["operator_watchdog"]
    samples = []
    while context.get_time() < duration - 1e-9:
        simulator.AdvanceTo(min(context.get_time() + 1.0 / 300.0, duration))
        v = admittance.get_base_velocity_desired_output_port().Eval(admittance.GetMyContextFromRoot(context))
        status = watchdog.GetOutputPort("watchdog_status").Eval(watchdog.GetMyContextFromRoot(context))
        samples.append((context.get_time(), np.hypot(v[0], v[1]), status.copy()))
    return teleop, samples


def test_an_ended_recording_stops_the_base_within_0_3_s(leaning_recording):
    """A leaning operator drives the base; the recording ends (the operator is gone): the base's
    desired velocity reaches zero within 0.3 s of the detected loss, plus one admittance period
    (it reads the watchdog at its next tick), and stays there."""
    _, samples = _run_recording(leaning_recording("FullBody"), duration=4.0)
    driving = max(v for t, v, _ in samples if t < 3.0)
    assert driving > 0.2  # the lean drove the base
    lost_at = samples[-1][2][4]
    assert 3.0 < lost_at <= 3.0 + 2.0 / 60.0 + 1.0 / 80.0  # one recording frame and one capture frame after the end
    # The ramp from the speed it had at the loss at the admittance's stop deceleration, + one period
    # for the admittance reading the watchdog, + one for the ramp's whole ticks.
    admittance = AdmittanceConfig()
    v_loss = max(v for t, v, _ in samples if t <= lost_at + 1e-9 and t >= lost_at - admittance.period)
    stop_by = lost_at + v_loss / min(admittance.stop_deceleration[:2]) + 2.0 * admittance.period + 1e-6
    assert stop_by <= lost_at + 0.3 + 2.0 * admittance.period + 1e-6  # the 0.3 s of the name
    assert all(v == 0.0 for t, v, _ in samples if t >= stop_by)
    after = [v for t, v, _ in samples if t >= lost_at]
    assert all(b <= a + 1e-9 for a, b in zip(after, after[1:]))  # never speeding up once lost
    assert samples[-1][2][0] == 1.0 and samples[-1][2][2] == 1.0  # lost, once
    # Sampled every admittance period to the end, so the checks above are not vacuous: over half a
    # second of samples after stop_by.
    times = np.array([t for t, _, _ in samples])
    np.testing.assert_allclose(np.diff(times), 1.0 / 300.0, atol=1e-6)
    assert times[-1] == pytest.approx(4.0) and np.count_nonzero(times >= stop_by) >= 0.5 * 300


def test_a_recording_without_leg_tracking_leaves_locomotion_neutral(leaning_recording):
    """configuration="UpperBody": the feet are not measured, so the lean drives nothing; the
    teleoperation diagram says so."""
    teleop, samples = _run_recording(leaning_recording("UpperBody"), duration=2.5)
    assert max(v for _, v, _ in samples) == 0.0
    assert any("UpperBody" in note and "Locomotion" in note for note in teleop.notes)


def test_a_stream_with_no_sender_is_never_calibrated(tmp_path, capsys, monkeypatch):
    """`--operator stream:PORT` with nothing sending: no calibration, so the loop never starts;
    the CLI says so on one line (FAILED, exit 1) and its metrics count the operator as never
    acquired."""
    import json

    from moca_drake.app import cli
    from moca_drake.devices import calibration
    from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
    from moca_drake.app.scenarios import RunScenario
    from moca_drake.devices.operator_source import OperatorSource

    source = OperatorSource(kind="stream", port=0, calibration_config=calibration.CalibrationConfig(timeout=0.5))
    with pytest.raises(calibration.CalibrationError,
                       match=r"stream:127\.0\.0\.1:\d+: no calibration in 0.5 s: no MVN datagram"):
        RunScenario(LoadScenario(ScenarioPath("navigation")), duration=1.0, operator=source, warn=lambda m: None)
    short = calibration.CalibrationConfig
    monkeypatch.setattr(calibration, "CalibrationConfig", lambda: short(timeout=0.5))
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:  # a free port, nobody sending to it
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    capsys.readouterr()
    assert cli.main(["run", "navigation", "--operator", f"stream:{port}", "--quiet",
                     "--metrics", str(tmp_path / "m.json")]) == 1
    err = [line for line in capsys.readouterr().err.splitlines() if "FAILED" in line]
    assert len(err) == 1 and "never calibrated" in err[0] and "Traceback" not in err[0]
    metrics = json.loads((tmp_path / "m.json").read_text())
    assert metrics["success"] is False and metrics["operator_acquired"] is False


def test_a_calibrated_stream_with_no_sender_warns_and_the_base_stays(tmp_path):
    """`--operator stream:PORT,calibration:FILE` with nothing sending: a warning after
    NO_SENDER_WARNING_S, the operator lost throughout and never acquired, the base still (it never
    had a valid frame to drive on)."""
    from test_recorded_data import write_mvnx

    from moca_drake.app.scenarios import NO_SENDER_WARNING_S, RunScenario
    from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
    from moca_drake.devices.operator_source import OperatorSource

    calibration = write_mvnx(tmp_path / "subject.mvnx", frames=30)
    messages = []
    metrics = RunScenario(LoadScenario(ScenarioPath("navigation")), duration=NO_SENDER_WARNING_S + 0.5,
                          operator=OperatorSource(kind="stream", port=0, calibration=str(calibration)),
                          warn=messages.append)
    assert metrics["operator_acquired"] is False and metrics["calibration"]["source"] == str(calibration)
    assert any("no MVN datagram" in m and "127.0.0.1" in m for m in messages)
    assert metrics["operator_lost_at_end"] and metrics["operator_losses"] == 0  # never there, so never lost
    assert metrics["base_travel_m"] < 1e-3
    assert metrics["stream"]["stalled_s"] >= NO_SENDER_WARNING_S


def test_one_absurd_frame_in_a_recording_does_not_move_the_base(tmp_path):
    """A standing operator's recording with one frame whose pelvis is at x = 1e30 (it once gave a
    virtual torque of 6e32 N and a 1.1 m swerve): the gate rejects it, the watchdog stops the base
    for that frame, and the base does not move."""
    from test_recorded_data import write_mvnx

    def pose(t):
        p, R = lean(0.0)
        if abs(t - 1.5) < 0.5 / 60.0:
            p = p.copy()
            p[0, 0] = 1e30
        return p, R, None

    _, samples = _run_recording(write_mvnx(tmp_path / "glitch.mvnx", frames=181, rate=60.0, pose=pose), 2.5)
    assert max(v for _, v, _ in samples) == 0.0
    status = samples[-1][2]
    assert status[2] == 1.0  # one loss: the glitch
    assert status[0] == 0.0  # the operator back after it

"""Scenarios end to end: the synthetic operator, the human interface, the controllers and the plant
in one loop; outcomes measured on the plant."""

import json
import math

import numpy as np
import pytest

from moca_drake.robot.admittance import AdmittanceConfig

from moca_drake.app.cli import main
from moca_drake.plant.moca_plant import MocaPlantConfig
from moca_drake.app.scenario_config import LoadScenario, ScenarioNames, ScenarioPath
from moca_drake.app.scenarios import RECORDING_RAMP_DOWN_S, RunScenario


def test_navigation_reaches_the_goal_by_leaning(tmp_path):
    config = LoadScenario(ScenarioPath("navigation"))
    runs, seen = [], []  # the run as built (before it ran), and its task count at each progress report
    metrics = RunScenario(config, metrics_path=tmp_path / "m.json", log_path=tmp_path / "log.csv", built=runs.append,
                          progress=lambda t, T: seen.append(runs[0].TaskProgress()))
    assert metrics["success"], metrics
    # The CLI's bar counts the operator's tasks: a total known from the start, done one by one, all
    # of them by the end (the run ends there, before its duration).
    total = len(runs[0].tasks)
    assert total >= 2 and seen[0][1] == total and all(n == total for _, n in seen)
    done = [d for d, _ in seen]
    assert done == sorted(done) and done[0] < total and done[-1] == total
    assert metrics["goal_distance_m"] <= config.success["max"]["goal_distance_m"]
    assert metrics["mode_switches"] == 0  # Locomotion throughout
    assert metrics["max_torque_ratio"] < 1.0
    # The admittance (Eq. 5) is isotropic in x and y: the base moves along τ_vir, off it only in
    # transients (M/D = 0.25 s) and through yaw.
    assert metrics["lean_motion_angle_deg"]["median"] < 15.0
    # Inside the dead-zone τ_vir = 0: the base coasts to rest (v e^{-tD/M}), it does not drift.
    assert metrics["dead_zone_drift_m"] < 0.02
    # The lean filter in the loop (2 Hz, second order, on dΔCP/dt; docs/design.md): τ_vir's ripple
    # while leaning (RMS about a 1 s moving mean, 1.56 N) under half the 6.7 N the first-order 5 Hz
    # filter gave (an 8 Hz cut-off gives 4.15 N and fails); the CoP leaving the dead-zone moves the
    # base (0.05 m/s) within the admittance's time constant M/D = 0.25 s (0.16 s measured; a 1 Hz
    # cut-off, 0.20 s, still passes: this bound catches only a gross lag).
    assert metrics["virtual_torque_ripple_N"] < 0.5 * 6.7
    admittance = AdmittanceConfig()
    assert metrics["lean_to_motion_delay_s"] < admittance.mass[0] / admittance.damping[0]
    assert json.loads((tmp_path / "m.json").read_text())["scenario"] == "navigation"
    with (tmp_path / "log.csv").open() as f:
        header = f.readline().strip().split(",")
    assert header[0] == "t" and "virtual_torque.fx" in header and "plant_state.base_x_x" in header


def test_scenario_files_are_checked(tmp_path):
    assert {"navigation", "door_opening"} <= set(ScenarioNames())
    bad = tmp_path / "bad.yaml"
    bad.write_text("scene: kitchen\n")
    with pytest.raises(ValueError, match="bad.yaml.*scene must be one of"):
        LoadScenario(bad)
    bad.write_text("scene: navigation\nspeed: 3\n")
    with pytest.raises(ValueError, match="unknown field.*speed"):
        LoadScenario(bad)
    for force in ("-3", "nan", "true", "soft"):
        bad.write_text(f"scene: door_opening\ndoor_opening_force: {force}\n")
        with pytest.raises(ValueError, match="bad.yaml: door_opening_force is a force in N"):
            LoadScenario(bad)
    with pytest.raises(ValueError, match="Unknown scenario 'moon'"):
        ScenarioPath("moon")


def test_cli_lists_scenarios(capsys):
    assert main(["list"]) == 0
    out = capsys.readouterr().out
    assert "navigation" in out and "door_opening" in out


def test_door_coupled_versus_decoupled():
    """Section VI, as the simulation comes out: with the whole-body coupling the base backs off as
    the handle is pulled and the door opens past 70° (the scenario's success); without it the base
    stays and the door stops where it meets the platform. Neither side is tuned towards this."""
    results = {}
    # The decoupled run to 20 s: its door jams and the reflex trips at about 11 s (the claims
    # table's full run), and the door stays where it stopped for the 9 s after (the reflex holds).
    for controller, duration in (("coupled", 35.0), ("decoupled", 20.0)):
        config = LoadScenario(ScenarioPath("door_opening"))
        config.controller = controller
        results[controller] = RunScenario(config, duration=duration)
    coupled, decoupled = results["coupled"], results["decoupled"]
    start = (0.12, 0.0)
    moved = lambda m: ((m["base_final"][0] - start[0]) ** 2 + (m["base_final"][1] - start[1]) ** 2) ** 0.5  # noqa: E731
    assert coupled["success"] and coupled["door_angle_deg"] >= 70.0
    # The collision reflex is on (the default): taking the handle, drawn in by the compliant
    # grasp, and pulling the door stay under Franka's joint thresholds.
    assert coupled["reflex_tripped"] is False and coupled["reflex_peak_ratio"] < 1.0
    assert not decoupled["success"] and decoupled["door_angle_deg"] < 30.0
    # The jammed door (README's claims: the reflex trips as it jams): the reflex stops the decoupled
    # arm after Manipulation began, on the external torque of a joint past its threshold.
    assert decoupled["reflex_tripped"] is True and decoupled["reflex_peak_ratio"] >= 1.0
    assert 3.0 < decoupled["reflex_time_s"] < 20.0 - 5.0  # with at least 5 s of the door held still after it
    # It stops because it meets the platform: the door-platform clearance reaches contact (SAP's
    # penetration is sub-millimetre at these forces), which the coupled run's platform never does
    # (its wrist comes to the door at the handle, so the door-robot clearance alone cannot tell).
    assert decoupled["door_platform_clearance_min_m"] <= 0.002
    assert coupled["door_platform_clearance_min_m"] > 0.002
    assert moved(coupled) > 0.3
    assert moved(decoupled) < 0.05
    # The pull the TCP feels along the handle's arc while the door turns is what the hinge needs
    # there: its Coulomb friction, 22.2 N at the handle, plus its damping b ω / r (the door turns at
    # a nearly steady rate, so its inertia adds little); within 1 N, the momentum observer's error.
    b, r = 1.5, math.hypot(0.06, 0.78)  # closet.sdf: hinge damping (N m s/rad), handle radius (m)
    expected = MocaPlantConfig().door_opening_force + b * coupled["door_pull_rate_rad_s"] / r
    assert coupled["door_pull_force_N"] == pytest.approx(expected, abs=1.0)
    for m in results.values():
        assert m["max_torque_ratio"] <= 1.0 + 1e-9
        assert any("grasp:closet::closet_handle_grasp" in e for _, e in m["grasp_events"])


def test_wall_drilling_weighs_the_tool_and_drills_three_holes():
    """Fig. 5(b): the drill's weight appears in F_ext,z when it is lifted (2 kg: 19.6 N, the
    observer within 10%), and the bit presses the wall at the three points asked for."""
    config = LoadScenario(ScenarioPath("wall_drilling"))
    metrics = RunScenario(config)
    assert metrics["success"], metrics["failures"]
    assert metrics["tool_weight_N"] == pytest.approx(2.0 * 9.81, rel=0.10)
    holes = metrics["hole_list"]
    assert len(holes) == 3
    asked = [p for entry in config.tasks if "DrillHoles" in entry for p in entry["DrillHoles"]["points"]]
    for hole, (u, v) in zip(holes, asked):
        assert hole["force_N"] >= config.drilling.hole_force
        assert hole["duration_s"] >= config.drilling.hole_duration
        assert abs(hole["position_m"][0] - u) < 0.03 and abs(hole["position_m"][1] - v) < 0.03
    assert metrics["max_torque_ratio"] < 1.0
    assert metrics["reflex_tripped"] is False  # on by default: the drill's grasp and the drilling stay under it


def test_valve_turns_against_its_friction():
    """The wheel turns a quarter turn; to turn it the hand must push the knob (r = 0.12 m) with at
    least the friction torque over the radius, 2 N m / 0.12 m = 16.7 N (the observer within 10%)."""
    metrics = RunScenario(LoadScenario(ScenarioPath("valve_turning")))
    assert metrics["success"], metrics["failures"]
    assert metrics["valve_angle_deg"] >= 80.0
    peak = metrics["peak_force_N"]
    assert (peak["x"] ** 2 + peak["y"] ** 2) ** 0.5 >= 0.9 * 2.0 / 0.12
    assert metrics["max_torque_ratio"] < 1.0
    assert metrics["reflex_tripped"] is False


def test_full_mission(tmp_path):
    """Section V in one run: four phases switched by gesture, the door opened, the drill taken,
    three holes; the figures and the log written."""
    config = LoadScenario(ScenarioPath("full_mission"))
    metrics = RunScenario(config, plot_path=tmp_path / "fig.png", log_path=tmp_path / "log.npz")
    assert metrics["success"], metrics["failures"]
    phases = metrics["phases"]
    assert [p["mode"] for p in phases] == ["locomotion", "manipulation", "locomotion", "manipulation"]
    assert metrics["mode_switches"] == 3
    assert phases[1]["door_angle_deg"] >= 70.0
    assert phases[3]["holes"] == 3 and phases[1]["holes"] == 0
    assert any("grasp:closet::closet_handle_grasp" == e for e in phases[1]["grasps"])
    assert any("grasp:drill::drill_grasp" == e for e in phases[3]["grasps"])
    assert metrics["tool_weight_N"] == pytest.approx(2.0 * 9.81, rel=0.10)
    assert metrics["max_torque_ratio"] < 1.0
    assert metrics["reflex_tripped"] is False
    from matplotlib.image import imread

    image = imread(tmp_path / "fig.png")
    assert image.shape[0] > 500 and image.shape[1] > 1000 and float(image.std()) > 0.05
    log = np.load(tmp_path / "log.npz")
    assert log["t"].shape[0] == log["ee_wrench_estimated"].shape[0] > 1000
    assert list(log["ee_wrench_estimated.columns"]) == ["fx", "fy", "fz", "tx", "ty", "tz"]
    assert json.loads(str(log["metadata"]))["scenario"] == "full_mission"


def test_recorded_operator_drives_the_loop(tmp_path):
    """An MVNX recording with EMG in place of the synthetic operator: the loop runs for the
    recording's length; the subject raises the right arm forward, out of the mode switch's
    cylinder, and holds it there, which switches to Manipulation (the gesture), and the
    end-effector target follows the hand up from there; nothing non-finite reaches the plant."""
    from test_recorded_data import frame_pose, write_emg, write_mvnx

    from moca_drake.devices.operator_source import OperatorSource

    def raise_hold_raise(t):
        """The arm rises, is held still (the gesture), then rises on: the held raise switches."""
        return frame_pose(t if t < 0.9 else 0.9 if t < 1.6 else t - 0.7)

    mvnx = write_mvnx(tmp_path / "subject.mvnx", frames=180, rate=80.0, pose=raise_hold_raise)
    t = np.arange(0, 1.2, 1e-3)  # the MVC normalisation needs at least 1 s of EMG
    write_emg(tmp_path / "emg.csv", [(round(ti, 4), 0.1 * np.sin(300 * ti), 0.05 * np.cos(310 * ti)) for ti in t])
    metrics = RunScenario(LoadScenario(ScenarioPath("navigation")), log_path=tmp_path / "log.npz",
                          operator=OperatorSource.Parse(f"mvnx:{mvnx},emg:{tmp_path / 'emg.csv'}"))
    assert metrics["operator"] == "mvnx"
    # The recording's last frame, one frame period, then the ramp-down to rest.
    assert metrics["sim_time_s"] == pytest.approx(180 / 80.0 + RECORDING_RAMP_DOWN_S, abs=0.03)
    assert metrics["recording_duration_s"] == pytest.approx(179 / 80.0, abs=1e-3)
    assert metrics["recording_ended_s"] == pytest.approx(180 / 80.0, abs=1e-3)
    assert metrics["base_speed_at_end_m_s"] < 0.01
    assert metrics["mode_switches"] == 1
    assert not metrics.get("no_emg")
    log = np.load(tmp_path / "log.npz")
    manipulation = log["mode"][:, 0] > 0.5
    last = int(np.searchsorted(log["t"], metrics["recording_duration_s"], side="right")) - 1  # its last frame
    hand_rise = log["hand_in_shoulder"][last, 2] - log["hand_in_shoulder"][manipulation][0, 2]
    target_rise = log["ee_pose_desired"][last, 2] - log["ee_pose_desired"][manipulation][0, 2]
    assert hand_rise > 0.02 and target_rise > 0.5 * hand_rise  # the 2 Hz filter lags the hand
    assert np.all(np.isfinite(log["arm_torque_commanded"])) and metrics["max_torque_ratio"] < 1.0


@pytest.mark.parametrize("text, message", [("mvnx:", "needs a file"), ("stream:abc", "UDP port"),
                                           ("mvnx:a.mvnx,foo:b", "emg:FILE"), ("joystick", "expected synthetic")])
def test_operator_option_is_checked(text, message):
    from moca_drake.devices.operator_source import OperatorSource

    with pytest.raises(ValueError, match=message):
        OperatorSource.Parse(text)

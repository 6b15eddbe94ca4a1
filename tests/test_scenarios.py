"""Scenarios end to end: the synthetic operator, the human interface, the controllers and the plant
in one loop; outcomes measured on the plant."""

import json

import pytest

from moca_drake.cli import main
from moca_drake.scenarios import LoadScenario, RunScenario, ScenarioNames, ScenarioPath


def test_navigation_reaches_the_goal_by_leaning(tmp_path):
    config = LoadScenario(ScenarioPath("navigation"))
    metrics = RunScenario(config, metrics_path=tmp_path / "m.json")
    assert metrics["success"], metrics
    assert metrics["goal_distance_m"] <= config.goal_tolerance
    assert metrics["mode_switches"] == 0  # Locomotion throughout
    assert metrics["max_torque_ratio"] < 1.0
    assert json.loads((tmp_path / "m.json").read_text())["scenario"] == "navigation"


def test_scenario_files_are_checked(tmp_path):
    assert {"navigation", "door_opening"} <= set(ScenarioNames())
    bad = tmp_path / "bad.yaml"
    bad.write_text("scene: kitchen\n")
    with pytest.raises(ValueError, match="bad.yaml.*scene must be one of"):
        LoadScenario(bad)
    bad.write_text("scene: navigation\nspeed: 3\n")
    with pytest.raises(ValueError, match="unknown field.*speed"):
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
    for controller in ("coupled", "decoupled"):
        config = LoadScenario(ScenarioPath("door_opening"))
        config.controller = controller
        results[controller] = RunScenario(config, duration=35.0)
    coupled, decoupled = results["coupled"], results["decoupled"]
    start = (0.12, 0.0)
    moved = lambda m: ((m["base_final"][0] - start[0]) ** 2 + (m["base_final"][1] - start[1]) ** 2) ** 0.5  # noqa: E731
    assert coupled["success"] and coupled["door_angle_deg"] >= 70.0
    assert not decoupled["success"] and decoupled["door_angle_deg"] < 30.0
    assert moved(coupled) > 0.3
    assert moved(decoupled) < 0.05
    for m in results.values():
        assert m["max_torque_ratio"] <= 1.0 + 1e-9
        assert any("grasp:closet::closet_handle_grasp" in e for _, e in m["grasp_events"])

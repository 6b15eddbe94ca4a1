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

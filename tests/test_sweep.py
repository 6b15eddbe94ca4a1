"""Sweeps (moca_drake.app.sweep): the plan of runs, the settings checked as a scenario file's, and a
small sweep on a local Dask cluster whose runs are the same simulations as direct runs and whose
failed runs are rows of the results."""

import csv

import pytest

from moca_drake.app.cli import main
from moca_drake.errors import InputError
from moca_drake.app.scenario_config import LoadScenario, ScenarioPath, ScenarioTeleoperationConfig
from moca_drake.app.scenarios import RunScenario
from moca_drake.app.sweep import ParseSeeds, ParseSets, PlanSweep
from moca_drake.devices.operator_source import OperatorSource


def test_seeds_and_settings_are_parsed():
    assert ParseSeeds("0-3") == [0, 1, 2, 3]
    assert ParseSeeds("0,3,5") == [0, 3, 5]
    assert ParseSeeds("0-2,7,1") == [0, 1, 2, 7]
    for bad in ("3-1", "a", "-1", "1.5"):
        with pytest.raises(InputError, match="--seeds"):
            ParseSeeds(bad)
    sets = ParseSets(["tele_impedance.max_stiffness=1000,2000", "admittance.mass=[10, 10, 4],[20, 20, 8]",
                      "controller=decoupled"])
    assert sets == {"tele_impedance.max_stiffness": [1000, 2000], "admittance.mass": [[10, 10, 4], [20, 20, 8]],
                    "controller": ["decoupled"]}
    for bad in (["nokey"], ["x="], ["a=1", "a=2"]):
        with pytest.raises(InputError, match="--set"):
            ParseSets(bad)


def test_the_plan_is_every_combination_checked_before_anything_runs():
    path = ScenarioPath("valve_turning")
    runs = PlanSweep(path, [0, 1, 2], ParseSets(["tele_impedance.max_stiffness=1000,2000", "controller=decoupled"]))
    assert len(runs) == 6 and {r.seed for r in runs} == {0, 1, 2}
    assert {r.settings["tele_impedance.max_stiffness"] for r in runs} == {1000, 2000}
    bad = {"tele_impedance.stiff=5": "tele_impedance has no field 'stiff'",
           "tele_impedance.max_stiffness=-5": "max_stiffness must be finite and at least 0",
           "tele_impedance.max_stiffness=soft": "must be like its default",
           "admittance.mass=[1, 2]": "must be like its default",
           "controller=sideways": "controller must be coupled or decoupled",
           "duration=0": "duration is a positive number",
           "seed=3": "give the seeds with --seeds"}
    for item, message in bad.items():
        with pytest.raises(InputError, match=message):
            PlanSweep(path, [0], ParseSets([item]))


def test_a_scenario_files_settings_reach_the_teleoperation_config(tmp_path):
    mine = tmp_path / "soft_valve.yaml"
    mine.write_text(ScenarioPath("valve_turning").read_text()
                    + "\nsettings: {tele_impedance.max_stiffness: 1500, admittance.max_velocity: [0.3, 0.3, 0.5]}\n")
    config = LoadScenario(mine)
    teleop = ScenarioTeleoperationConfig(config, OperatorSource())
    assert teleop.tele_impedance.max_stiffness == 1500.0
    assert list(teleop.admittance.max_velocity) == [0.3, 0.3, 0.5]
    mine.write_text(ScenarioPath("valve_turning").read_text() + "\nsettings: {admittance.speed: 3}\n")
    with pytest.raises(InputError, match="soft_valve.yaml: settings 'admittance.speed'"):
        LoadScenario(mine)


DURATION = 7.5  # s of valve_turning: its grasp at 6.2 s, then the wheel starts to turn


def test_a_sweep_runs_the_same_simulations_and_reports_failed_runs(tmp_path, capsys):
    """Four runs on two local worker processes: the two with a zero admittance mass fail when the
    loop is built (a row with the error, not a crashed sweep); the two others differ by their seed,
    and the second is the same simulation as a direct run of its seed, through the grasp of the
    wheel (6.2 s) and the start of its turn against the friction (the metrics that do not depend on
    the wall clock agree exactly: forces while grasping and turning, the wheel's angle)."""
    out = tmp_path / "sweep"
    status = main(["sweep", "valve_turning", "--seeds", "0-1", "--set", f"duration={DURATION}",
                   "--set", "admittance.mass=[10.0, 10.0, 4.0],[0.0, 0.0, 0.0]", "--workers", "2",
                   "--out", str(out), "--quiet"])
    assert status == 1  # two runs failed
    rows = list(csv.DictReader((out / "results.csv").open()))
    assert [int(r["run"]) for r in rows] == [0, 1, 2, 3]
    failed = [r for r in rows if r["error"]]
    assert len(failed) == 2 and all("AdmittanceConfig" in r["error"] and "0.0" in r["admittance.mass"] for r in failed)
    assert (out / "summary.png").stat().st_size > 1000
    printed = capsys.readouterr().out
    assert "4 runs" in printed and "2 failed" in printed
    ran = [r for r in rows if not r["error"]]
    assert ran[0]["seed"] != ran[1]["seed"] and ran[0]["rms_force_N.x"] != ran[1]["rms_force_N.x"]  # seeds differ
    row = ran[1]  # one direct run: a run's row is its seed's simulation
    config = LoadScenario(ScenarioPath("valve_turning"))
    config.seed, config.duration = int(row["seed"]), DURATION
    direct = RunScenario(config)
    assert any(e.startswith("grasp:valve") for _, e in direct["grasp_events"])  # the window holds the grasp
    assert direct["valve_angle_deg"] > 1.0  # and the turn's start
    assert float(row["valve_angle_deg"]) == direct["valve_angle_deg"]
    assert float(row["max_torque_ratio"]) == direct["max_torque_ratio"]
    for axis in "xyz":
        assert float(row[f"peak_force_N.{axis}"]) == direct["peak_force_N"][axis]
        assert float(row[f"rms_force_N.{axis}"]) == direct["rms_force_N"][axis]

"""The moca-drake command: help, list, and bad names."""

from pathlib import Path
import subprocess
import sys

import pytest

from moca_drake.app.cli import RUNNABLE, main


def test_help_runs():
    out = subprocess.run([sys.executable, "-m", "moca_drake.app.cli", "--help"], capture_output=True, text=True)
    assert out.returncode == 0 and "moca-drake" in out.stdout


def test_list_names_everything(capsys):
    assert main(["list"]) == 0
    text = capsys.readouterr().out
    for name in RUNNABLE:
        assert name in text
    assert "full_mission" in text


def test_unknown_name_is_reported(capsys):
    assert main(["run", "teleport"]) == 2
    assert "teleport" in capsys.readouterr().err


def test_locomotion_runs_and_measures(tmp_path, capsys):
    """A short run of the main job's demo: the base reaches τ_vir/D_adm, the playback is written."""
    html, metrics = tmp_path / "loco.html", tmp_path / "loco.json"
    assert main(["run", "locomotion", "--duration", "4.5", "--html", str(html), "--metrics", str(metrics)]) == 0
    import json

    assert "locomotion demo: simulated 4.5 s" in capsys.readouterr().out
    result = json.loads(metrics.read_text())
    forward = result["segment_speeds"][1]
    assert abs(forward["measured"][0] - forward["tau_over_D"][0]) < 0.02 * forward["tau_over_D"][0]
    assert result["faults"] == 0 and result["max_torque_ratio"] < 1.0
    text = html.read_text()
    assert len(text) > 100_000 and "<html" in text.lower()


def test_run_writes_every_output_and_a_summary(tmp_path, capsys):
    """A scenario cut short: not a success (exit status 1), and every output is still written."""
    import json

    out = {"plot": tmp_path / "fig.png", "log": tmp_path / "log.csv", "metrics": tmp_path / "m.json"}
    status = main(["run", "valve_turning", "--duration", "2.0", "--quiet"]
                  + [arg for key, path in out.items() for arg in (f"--{key}", str(path))])
    assert status == 1
    text = capsys.readouterr().out
    assert "valve_turning (coupled, seed 0): FAILED" in text and "not met: valve_angle_deg" in text
    assert all(path.is_file() and path.stat().st_size > 300 for path in out.values())
    metrics = json.loads(out["metrics"].read_text())
    for key in ("scenario", "controller", "success", "sim_time_s", "wall_time_s", "realtime_factor",
                "mode_switches", "max_torque_ratio", "valve_angle_deg", "peak_force_N"):
        assert key in metrics
    assert metrics["sim_time_s"] == 2.0 or abs(metrics["sim_time_s"] - 2.0) < 0.03


def test_bad_operator_is_reported(capsys):
    assert main(["run", "navigation", "--operator", "telepathy"]) == 2
    assert "telepathy" in capsys.readouterr().err


def test_claims_table_marks_missing_runs(tmp_path, capsys):
    """Without the runs' metrics: exit 1, the missing runs named, every row "not run", and no
    verdict about runs that did not happen."""
    assert main(["claims", "--dir", str(tmp_path)]) == 1
    captured = capsys.readouterr()
    assert "no metrics for navigation" in captured.err and "--run" in captured.err
    assert captured.out.startswith("| claim | paper | this simulation | notes |") and "not run" in captured.out
    assert "Not reproduced" not in captured.out and "Reproduced" not in captured.out


@pytest.mark.parametrize("argv, named", [
    (["--duration", "-1"], "--duration"), (["--duration", "nan"], "--duration"), (["--duration", "inf"], "--duration"),
    (["--seed", "-3"], "--seed"), (["--log", "out.txt"], "--log"), (["--plot", "fig.jpg"], "--plot"),
    (["--html", "x.htm"], "--html"), (["--metrics", "m.yaml"], "--metrics"),
    (["--operator", "stream:notaport"], "stream"), (["--operator", "stream:70000"], "stream:70000"),
    (["--door-force", "-5"], "--door-force"), (["--door-force", "inf"], "--door-force"),
])
def test_bad_options_are_refused_before_anything_runs(argv, named, capsys, monkeypatch):
    """One line naming the option, exit code 2, and no simulation: neither the loop is built nor a
    kernel compiled (both would fail this test if called)."""
    from moca_drake.app import cli_run, kernels, scenarios

    def never(*args, **kwargs):
        raise AssertionError("a simulation was started for a refused option")

    monkeypatch.setattr(scenarios, "RunScenario", never)
    monkeypatch.setattr(scenarios, "BuildScenario", never)
    monkeypatch.setattr(kernels, "CompileMissing", never)
    monkeypatch.setattr(cli_run, "CompileMissing", never)
    assert main(["run", "valve_turning", *argv]) == 2
    err = capsys.readouterr().err
    assert named in err and "Traceback" not in err and err.count("\n") == 1


def test_output_in_a_directory_that_cannot_exist_is_refused(tmp_path, capsys, monkeypatch):
    """An output's missing folder is created only inside the current directory (outputs/ of a clone);
    elsewhere it is refused, and inside one whose folder cannot be made (a file stands in its way)
    too: one line, exit code 2, nothing created."""
    elsewhere = tmp_path / "not_here" / "m.json"
    assert main(["run", "valve_turning", "--metrics", str(elsewhere)]) == 2
    err = capsys.readouterr().err
    assert "--metrics" in err and "does not exist" in err and err.count("\n") == 1
    assert not elsewhere.parent.exists()
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a_file").write_text("")
    assert main(["run", "valve_turning", "--metrics", "a_file/sub/m.json"]) == 2
    err = capsys.readouterr().err
    assert "--metrics" in err and "cannot create the directory" in err and "Traceback" not in err


def test_a_scenario_file_runs_by_path_and_its_errors_are_one_line(tmp_path, capsys):
    """`moca-drake run FILE.yaml` takes a user's scenario; an unknown field or task names the file
    and the field, exit code 2, no traceback (--debug shows it)."""
    import shutil

    from moca_drake.app.scenario_config import ScenarioPath

    mine = tmp_path / "my_valve.yaml"
    shutil.copy(ScenarioPath("valve_turning"), mine)
    assert main(["run", str(mine), "--duration", "0.2", "--quiet"]) == 1  # cut short: not a success
    assert "(coupled, seed 0): FAILED" in capsys.readouterr().out
    bad = tmp_path / "bad.yaml"
    bad.write_text(mine.read_text() + "\nwobble: 3\n")
    assert main(["run", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.yaml" in err and "wobble" in err and "Traceback" not in err
    bad_task = tmp_path / "bad_task.yaml"
    bad_task.write_text(mine.read_text().replace('GraspFrame: {frame: "valve::valve_handle_grasp"',
                                                 'GraspFrame: {frame: "valve::no_such_frame"', 1))
    assert main(["run", str(bad_task), "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "GraspFrame" in err and "no_such_frame" in err and "Traceback" not in err
    with pytest.raises(Exception):
        main(["run", str(tmp_path / "missing.yaml"), "--debug"])
    assert main(["run", str(tmp_path / "missing.yaml")]) == 2
    assert "missing.yaml" in capsys.readouterr().err


def test_a_port_in_use_is_one_line(capsys):
    """Two listeners on one port: the second is refused naming the port, exit code 2."""
    import socket

    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    try:
        port = taken.getsockname()[1]
        assert main(["run", "navigation", "--operator", f"stream:{port}", "--duration", "1", "--quiet"]) == 2
        err = capsys.readouterr().err
        assert f"stream:{port}" in err and "Traceback" not in err
    finally:
        taken.close()


def test_the_reflex_is_on_unless_asked_off(monkeypatch):
    """`moca-drake run` keeps the collision reflex unless --no-reflex; the locomotion demo, which
    has none, refuses either form; the playback's view is passed on, and an unknown one refused."""
    import moca_drake.app.scenarios as scenarios
    from moca_drake.app.cli import main

    class Called(Exception):
        pass

    seen = []

    views = []

    def fake_run(*args, **kwargs):
        seen.append(kwargs["reflex"])
        views.append(kwargs["view"])
        raise Called

    monkeypatch.setattr(scenarios, "RunScenario", fake_run)
    for options in ([], ["--no-reflex"], ["--reflex"]):
        with pytest.raises(Called):
            main(["run", "navigation", "--quiet", "--duration", "0.1", *options])
    assert seen == [True, False, True]
    assert main(["run", "locomotion", "--no-reflex"]) == 2
    with pytest.raises(Called):
        main(["run", "navigation", "--quiet", "--duration", "0.1", "--view", "robot"])
    assert views == ["follow", "follow", "follow", "robot"]
    with pytest.raises(SystemExit) as exit_info:
        main(["run", "navigation", "--view", "sideways"])
    assert exit_info.value.code == 2


def test_ctrl_c_writes_the_run_so_far_and_exits_130(tmp_path, capsys, monkeypatch):
    """Ctrl-C in a run: the log and the metrics of the run so far are written (the metrics say where
    it was interrupted and that it did not succeed), then the CLI exits 130 with one line."""
    import json

    from moca_drake.app import scenarios

    real = scenarios.BuildScenario

    def interrupted_at_half_a_second(*args, **kwargs):
        run = real(*args, **kwargs)
        advance = run.Advance

        def advance_then_interrupt(t):
            advance(t)
            if t >= 0.5 - 1e-9:  # the chunks' ends are sums of 0.05 s
                raise KeyboardInterrupt
        run.Advance = advance_then_interrupt
        return run

    monkeypatch.setattr(scenarios, "BuildScenario", interrupted_at_half_a_second)
    metrics, log = tmp_path / "m.json", tmp_path / "log.npz"
    assert main(["run", "navigation", "--quiet", "--metrics", str(metrics), "--log", str(log)]) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "moca-drake: interrupted."
    written = json.loads(metrics.read_text())
    assert written["interrupted_at_s"] == pytest.approx(0.5) and written["success"] is False
    assert 0.5 - 0.02 - 1e-9 <= written["sim_time_s"] <= 0.5  # the last logged sample's time
    import numpy as np

    assert 0.5 - 0.02 - 1e-9 <= np.load(log)["t"][-1] <= 0.5  # within one 50 Hz period of the interrupt


def test_one_grammar_for_the_operator_in_the_help_the_error_and_the_readme(capsys):
    """--operator's grammar is written once (operator_grammar.OPERATOR_GRAMMAR): `run --help`, the
    error for a malformed operator and the README quote it alike."""
    from moca_drake.devices.operator_grammar import OPERATOR_GRAMMAR

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert f"`{OPERATOR_GRAMMAR}`" in readme
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    assert "".join(OPERATOR_GRAMMAR.split()) in "".join(capsys.readouterr().out.split())  # argparse wraps it
    assert main(["run", "navigation", "--operator", "nobody"]) == 2
    assert f"expected {OPERATOR_GRAMMAR}." in capsys.readouterr().err


@pytest.mark.parametrize("argv, expected", [
    (["rn", "navigation"], "invalid choice: 'rn'"),
    (["run", "navigation", "--duraton", "1"], "moca-drake run: unrecognized arguments: --duraton 1 (--duraton: did you "
                                               "mean --duration?) (`moca-drake run --help` lists the options)"),
    (["run", "navgation"], "unknown name 'navgation' (did you mean navigation?)"),
    (["run", "navigation", "--operator", "strem:9763"], "--operator 'strem:9763' (did you mean stream?)"),
    (["lcm-sim", "empty", "--stict"], "moca-drake lcm-sim: unrecognized arguments: --stict (--stict: did you mean --strict?)"),
])
def test_a_misspelling_gets_one_line_exit_2_and_the_nearest_name(argv, expected, capsys):
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and expected in err, err
    if argv[0] == "rn":
        assert "(did you mean run?)" in err


def test_bare_moca_drake_lists_the_commands_and_version_prints_it(capsys):
    from importlib.metadata import version

    with pytest.raises(SystemExit) as info:
        main([])
    err = capsys.readouterr().err
    assert info.value.code == 2 and len(err.strip().splitlines()) == 1
    for command in ("list", "run", "claims", "landmarks", "lcm-sim", "faults", "compile"):
        assert f"{command}: " in err
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0 and capsys.readouterr().out.strip() == f"moca-drake {version('moca-drake')}"


def test_output_hygiene_a_log_file_gets_no_bar_and_no_negative_zero(tmp_path):
    """With stderr a file (a log, CI), the run writes no progress bar's carriage returns; the
    locomotion demo cut short by --duration reports only the segments it reached and says so; no
    number in its text is a negative zero."""
    from moca_drake.app.cli_run import _no_negative_zero

    assert _no_negative_zero("x -0.000, -0.0, -0 and -0.01, 1-0.0, -0.05") == "x 0.000, 0.0, 0 and -0.01, 1-0.0, -0.05"
    out = subprocess.run([sys.executable, "-m", "moca_drake.app.cli", "run", "locomotion", "--duration", "1"],
                         capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "\r" not in out.stderr and "\r" not in out.stdout
    lines = out.stdout.splitlines()
    assert sum(line.strip().startswith("segment ") for line in lines) == 1
    assert any("cut short at 1.0 s: 1 of the script's" in line for line in lines)
    import re

    assert not re.search(r"(?<![\w.])-0(\.0+)?(?![\d.])", out.stdout), out.stdout

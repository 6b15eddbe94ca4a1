"""The moca-drake command: help, list, and bad names."""

import subprocess
import sys

from moca_drake.cli import RUNNABLE, main


def test_help_runs():
    out = subprocess.run([sys.executable, "-m", "moca_drake.cli", "--help"], capture_output=True, text=True)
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
    html = tmp_path / "loco.html"
    assert main(["run", "locomotion", "--duration", "4.5", "--html", str(html)]) == 0
    import json

    result = json.loads(capsys.readouterr().out)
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
    assert main(["claims", "--dir", str(tmp_path)]) == 0
    captured = capsys.readouterr()
    assert "no metrics for navigation" in captured.err
    assert captured.out.startswith("| claim | paper | this simulation | notes |") and "not run" in captured.out

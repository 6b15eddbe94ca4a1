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

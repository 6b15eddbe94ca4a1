"""The Python API of README.md's "In Python": its example, run exactly as written, builds, runs and
records a scenario and writes what the CLI writes; a ScenarioRun refuses what it cannot do, saying
what to do instead."""


def test_the_readmes_python_section_runs_as_written(tmp_path, monkeypatch, capsys):
    """The README's "In Python" snippet, exactly as written there, runs in a fresh folder: the
    navigation scenario built and recorded, advanced, run to its end, its metrics, log, playback
    and figure; what it prints and writes is what it says (the goal reached, the log's columns,
    the files)."""
    import re
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    section = readme.split("## In Python", 1)[1]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    assert len(code.strip().splitlines()) < 15
    monkeypatch.chdir(tmp_path)
    exec(compile(code, "README.md", "exec"), {})
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("t = 2.0 s: the operator's CoP")
    assert out[1].split()[0] == "True" and float(out[1].split()[1]) <= 0.12  # navigation's own criterion
    assert "'fx' 'fy' 'tz'" in out[2]  # the columns of virtual_torque
    html = (tmp_path / "navigation.html").read_text()
    assert "<html" in html.lower() and len(html) > 10_000
    assert (tmp_path / "navigation.png").stat().st_size > 10_000


def test_a_run_refuses_times_it_cannot_reach_and_names_its_systems():
    """ScenarioRun.Advance refuses a time before the run's or beyond its duration, and SaveHtml a
    run that was not recorded, each with what to do; teleop[name] names the systems there are."""
    import pytest

    from moca_drake import BuildScenario

    run = BuildScenario("navigation", duration=1.0)
    run.Advance(0.5)
    with pytest.raises(ValueError, match="cannot go back"):
        run.Advance(0.2)
    with pytest.raises(ValueError, match="beyond the run's duration of 1 s"):
        run.Advance(1.5)
    with pytest.raises(ValueError, match=r"record=True"):
        run.SaveHtml("x.html")
    with pytest.raises(KeyError, match="did you mean cop_estimator") as info:
        run.teleop["cop_estimater"]
    assert "admittance" in str(info.value)
    run.Run()
    assert run.time == pytest.approx(1.0)
    m = run.Metrics()
    assert m["sim_time_s"] == pytest.approx(1.0, abs=1e-3) and m["realtime_factor"] > 0.0


def test_the_log_holds_what_the_panda_was_given_and_what_the_law_asked():
    """Log()'s arm_torque_commanded is the port connected to the plant's Panda actuation input (the
    torque the plant applies: equal, now, to what the plant reads there), and arm_torque_law the
    mode's law before the last stage, within the Panda's effort limits on its own."""
    import numpy as np

    from moca_drake import BuildScenario

    run = BuildScenario("navigation", duration=0.3)
    run.Run()
    plant = run.plant
    panda = plant.GetModelInstanceByName("panda")
    applied = run.Eval(plant.get_actuation_input_port(panda))
    log = run.Log()
    assert log["t"][-1] == run.time
    np.testing.assert_array_equal(log["arm_torque_commanded"][-1], applied)
    limits = np.asarray(run.teleop.moca.arm_effort_limits())
    assert np.all(np.abs(log["arm_torque_law"]) <= limits) and np.any(log["arm_torque_law"] != 0.0)

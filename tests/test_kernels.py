"""The kernels compiled ahead of a run (moca_drake/app/kernels.py): the list names the package's
kernels, a compile in worker processes fills numba's cache for every other process, and the CLI
reports what it did."""

import inspect
import json
import os
import subprocess
import sys

import pytest

from moca_drake.app import kernels
from moca_drake.app.cli import main


def test_the_list_names_cached_kernels_with_signatures_numba_takes():
    listed = kernels.Load()
    assert len(listed) >= 20
    labels = [(k.label, json.dumps(k.args)) for k in listed]
    assert len(set(labels)) == len(labels)
    for kernel in listed:
        dispatcher = kernels.Dispatcher(kernel)
        assert dispatcher._cache.__class__.__name__ == "FunctionCache", f"{kernel.label} is not cache=True"
        assert len(kernels.Signature(kernel)) == len(inspect.signature(dispatcher.py_func).parameters), kernel.label


def test_the_list_holds_every_signature_the_loop_calls():
    # In a fresh process, the listed kernels compiled (or found cached) first; then every kernel
    # signature the loop calls from Python, loaded or compiled, must be a listed one: a kernel
    # added, or called with other types, and not recorded would fail here. The loop runs in
    # Locomotion (the mission's start) and into Manipulation through the door's grasp
    # (kernels.MANIPULATION_WORKLOAD): a signature only Manipulation's arguments produce fails too.
    script = """
import json
from moca_drake.app import kernels
from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
from moca_drake.app.scenarios import RunScenario
kernels.Compile(jobs=1)
RunScenario(LoadScenario(ScenarioPath("full_mission")), duration=0.3)
locomotion = kernels.Asked()
name, duration = kernels.MANIPULATION_WORKLOAD
metrics = RunScenario(LoadScenario(ScenarioPath(name)), duration=duration)
called = kernels.Asked()
print(json.dumps({"locomotion": len(locomotion), "called": len(called), "switches": metrics["mode_switches"],
                  "grasps": len(metrics["grasp_events"]),
                  "unlisted": sorted(called - {kernels.Key(k) for k in kernels.Load()})}))
"""
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["locomotion"] >= 20
    # The run reached Manipulation and the grasp, where the kernels are called with what
    # Locomotion never gives them (the operator reaching, the planner latched, the whole-body law).
    assert result["switches"] == 1 and result["grasps"] >= 1
    assert result["unlisted"] == [], "not in kernels.json (python -m moca_drake.app.kernels --record)"


def test_a_compile_in_worker_processes_fills_the_cache_other_processes_load(tmp_path):
    """Three kernels on two workers into a fresh cache: all compiled, found cached afterwards, and
    each handed out only when a worker is free (started before done, at most two at once)."""
    # A fresh cache: NUMBA_CACHE_DIR must be set before numba is imported, so in a child process.
    script = """
import json, sys
from moca_drake.app import kernels
small = sorted(kernels.Load(), key=lambda k: k.seconds)[:3]
before = len(kernels.Missing(small))
events = []
result = kernels.Compile(small, jobs=2, started=lambda k: events.append(("start", k)),
                         progress=lambda k: events.append(("done", k)))
print(json.dumps({"before": before, "after": len(kernels.Missing(small)), "jobs": result["jobs"],
                  "compiled": sorted(result["compile_s"]), "events": events}))
"""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["before"] == 3 and result["after"] == 0 and result["jobs"] == 2
    assert len(result["compiled"]) == 3
    assert list(tmp_path.rglob("*.nbi")), "the workers wrote no cache index"
    # Each kernel is started once before it is done, and never more than the two workers compile
    # at once: the ones started and not done are the ones the bar names as compiling.
    compiling, most = set(), 0
    for event, label in result["events"]:
        if event == "start":
            assert label not in compiling
            compiling.add(label)
        else:
            compiling.remove(label)
        most = max(most, len(compiling))
    assert not compiling and most == 2 and len(result["events"]) == 6


def test_the_compile_command_leaves_nothing_to_compile(capsys):
    assert main(["compile"]) == 0
    capsys.readouterr()
    assert main(["compile"]) == 0
    assert f"all {len(kernels.Load())} kernels are in numba's cache" in capsys.readouterr().out


def test_a_kernel_that_fails_to_compile_stops_the_workers_and_is_raised():
    import multiprocessing

    from numba.core.errors import TypingError

    bad = kernels.Kernel("moca_drake.plant.softhand_driver", "_ramp", ("float64",) * 7, seconds=9.0)
    good = min(kernels.Load(), key=lambda k: k.seconds)
    with pytest.raises(TypingError):
        kernels.Compile([bad, good], jobs=2)
    assert multiprocessing.active_children() == []


def test_before_a_run_a_failed_compile_warns_and_the_run_goes_on(monkeypatch, capsys):
    def broken(missing, jobs, progress=None, started=None):
        raise OSError("no room left")

    monkeypatch.setattr(kernels, "Missing", lambda listed: listed[:2])
    monkeypatch.setattr(kernels, "Compile", broken)
    kernels.CompileMissing(quiet=False)
    err = capsys.readouterr().err
    assert "compiling 2 of the" in err and "warning: compiling the kernels ahead failed (OSError: no room left)" in err
    with pytest.raises(OSError):
        kernels.CompileMissing(quiet=False, command=True)


def test_a_type_the_list_cannot_give_back_is_refused():
    from numba.core import types

    assert kernels._to_spec(types.Array(types.float64, 2, "C", readonly=True)) == ["float64", 2, "C", True]
    with pytest.raises(TypeError):
        kernels._to_spec(types.Array(types.float64, 1, "C", aligned=False))


@pytest.mark.parametrize("jobs", ["0", "-3"])
def test_the_compile_command_refuses_no_workers(jobs, capsys):
    assert main(["compile", "--jobs", jobs]) == 2
    assert f"--jobs {jobs}: must be 1 or more" in capsys.readouterr().err

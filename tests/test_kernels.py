"""The kernels compiled ahead of a run (moca_drake/kernels.py): the list names the package's
kernels, a compile in worker processes fills numba's cache for every other process, and the CLI
reports what it did."""

import inspect
import json
import os
import subprocess
import sys

import pytest

from moca_drake import kernels
from moca_drake.cli import main


def test_the_list_names_cached_kernels_with_signatures_numba_takes():
    listed = kernels.Load()
    assert len(listed) >= 20
    labels = [(k.label, json.dumps(k.args)) for k in listed]
    assert len(set(labels)) == len(labels)
    for kernel in listed:
        dispatcher = kernels.Dispatcher(kernel)
        assert dispatcher._cache.__class__.__name__ == "FunctionCache", f"{kernel.label} is not cache=True"
        signature = kernels.Signature(kernel)
        assert len(signature) == len(inspect.signature(dispatcher.py_func).parameters), kernel.label
        # The recorded argument types are the ones the kernel was compiled for: they convert back.
        assert [kernels._to_spec(t) for t in signature] == list(kernel.args), kernel.label


def test_a_compile_in_worker_processes_fills_the_cache_other_processes_load(tmp_path):
    # A fresh cache: NUMBA_CACHE_DIR must be set before numba is imported, so in a child process.
    script = """
import json, sys
from moca_drake import kernels
small = sorted(kernels.Load(), key=lambda k: k.seconds)[:3]
before = len(kernels.Missing(small))
result = kernels.Compile(small, jobs=2)
print(json.dumps({"before": before, "after": len(kernels.Missing(small)), "jobs": result["jobs"],
                  "compiled": sorted(result["compile_s"])}))
"""
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["before"] == 3 and result["after"] == 0 and result["jobs"] == 2
    assert len(result["compiled"]) == 3
    assert list(tmp_path.rglob("*.nbi")), "the workers wrote no cache index"


def test_the_compile_command_leaves_nothing_to_compile(capsys):
    assert main(["compile"]) == 0
    capsys.readouterr()
    assert main(["compile"]) == 0
    assert f"all {len(kernels.Load())} kernels are in numba's cache" in capsys.readouterr().out


@pytest.mark.parametrize("jobs", ["0", "-3"])
def test_the_compile_command_refuses_no_workers(jobs, capsys):
    assert main(["compile", "--jobs", jobs]) == 2
    assert f"--jobs {jobs}: must be 1 or more" in capsys.readouterr().err

"""The package's compiled kernels, compiled ahead of a run on every core.

The loop's arithmetic runs in numba kernels (``@njit(cache=True)``): each is compiled on its first
call and kept in numba's cache (``__pycache__/*.nbi``, ``*.nbc`` beside its module), so a run loads
it in milliseconds. The first run on a machine, or after the source changed, compiles them all: on
the development machine about 95 s in one process (about 70 signatures, the kernels they call
compiled with them), serial, before the loop can start.

`Compile` does that work ahead of a run in worker processes, one per core by default, from the list
of signatures the loop calls (``kernels.json``, written by ``python -m moca_drake.kernels
--record``): every worker compiles whole kernels, the longest first, and numba's cache makes each
result visible to the other processes and to the run that follows. A kernel whose signature is not
in the list is still compiled at its first call, as before; the list only decides what is done
ahead. ``moca-drake compile`` runs it; ``moca-drake run`` runs it on a first run; ``.ci/run`` before
the tests (whose worker processes would otherwise each compile the same kernels at once).
"""

from __future__ import annotations

import argparse
import concurrent.futures
import dataclasses
import importlib
import json
import multiprocessing
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

LIST_PATH = Path(__file__).with_name("kernels.json")


@dataclasses.dataclass
class Kernel:
    """One signature of one kernel: ``module.name`` called with ``args``, each ``"float64"``,
    ``"int64"``, ``"bool"``, an array ``[dtype, ndim, layout, readonly]`` or a tuple
    ``{"tuple": [...]}``; ``seconds`` is what
    compiling it took when the list was recorded (the order of the work, not a promise)."""

    module: str
    name: str
    args: tuple
    seconds: float = 0.0

    @property
    def label(self) -> str:
        return f"{self.module}.{self.name}"


def _to_spec(t):
    from numba.core import types

    if isinstance(t, types.Array):
        return [str(t.dtype), int(t.ndim), str(t.layout), not t.mutable]
    if isinstance(t, types.BaseTuple):
        return {"tuple": [_to_spec(e) for e in t.types]}
    if isinstance(t, types.Boolean):
        return "bool"
    if isinstance(t, (types.Integer, types.Float)):
        return str(t)
    raise TypeError(f"cannot record an argument of numba type {t!r}")


def _from_spec(spec):
    from numba.core import types

    if isinstance(spec, str):
        return types.boolean if spec == "bool" else getattr(types, spec)
    if isinstance(spec, dict):
        return types.BaseTuple.from_types([_from_spec(e) for e in spec["tuple"]])
    dtype, ndim, layout, readonly = spec
    return types.Array(types.boolean if dtype == "bool" else getattr(types, dtype), int(ndim), str(layout),
                       readonly=bool(readonly))


def Signature(kernel: Kernel) -> tuple:
    """The numba argument types of ``kernel``."""
    return tuple(_from_spec(a) for a in kernel.args)


def Dispatcher(kernel: Kernel):
    """The numba dispatcher of ``kernel`` (imports its module)."""
    return getattr(importlib.import_module(kernel.module), kernel.name)


def Load(path: str | Path = LIST_PATH) -> list[Kernel]:
    """The recorded list of kernel signatures."""
    entries = json.loads(Path(path).read_text())["kernels"]
    return [Kernel(e["module"], e["name"], tuple(e["args"]), float(e.get("seconds", 0.0))) for e in entries]


def Cached(kernel: Kernel) -> bool:
    """Whether a call of ``kernel`` would load it from numba's cache (its index names this
    signature for this machine's target, and the module's source has not changed since)."""
    dispatcher = Dispatcher(kernel)
    cache = dispatcher._cache  # numba's per-function cache (numba.core.caching.FunctionCache)
    key = cache._index_key(Signature(kernel), dispatcher.targetctx.codegen())
    return key in cache._cache_file._load_index()


def Missing(kernels: list[Kernel] | None = None) -> list[Kernel]:
    """The kernels of the list that are not in numba's cache (all of them if the cache cannot be
    read: compiling a cached kernel only loads it)."""
    kernels = Load() if kernels is None else kernels
    missing = []
    for kernel in kernels:
        try:
            cached = Cached(kernel)
        except Exception:  # noqa: BLE001 - an unreadable cache or a numba without these internals
            cached = False
        if not cached:
            missing.append(kernel)
    return missing


def _compile_in_worker(kernel: Kernel) -> tuple[str, float]:
    start = time.perf_counter()
    Dispatcher(kernel).compile(Signature(kernel))
    return kernel.label, time.perf_counter() - start


def Compile(kernels: list[Kernel] | None = None, jobs: int | None = None, progress=None) -> dict:
    """Compiles ``kernels`` (default: the recorded list's missing ones) in ``jobs`` worker
    processes (default: one per core), the longest first; each result goes to numba's cache.
    ``progress(done, total)`` is called as kernels finish. Returns the wall time, the number of
    kernels and the compile seconds each took in its worker."""
    kernels = Missing() if kernels is None else list(kernels)
    jobs = max(1, min(jobs or os.cpu_count() or 1, len(kernels) or 1))
    start = time.perf_counter()
    each = {}
    if kernels:
        order = sorted(kernels, key=lambda k: -k.seconds)
        # spawn: a fresh interpreter per worker (no forked LLVM or Drake state).
        with concurrent.futures.ProcessPoolExecutor(jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
            for done, future in enumerate(concurrent.futures.as_completed(
                    [pool.submit(_compile_in_worker, k) for k in order]), 1):
                label, seconds = future.result()
                each[label] = each.get(label, 0.0) + seconds
                if progress is not None:
                    progress(done, len(order))
    return {"kernels": len(kernels), "jobs": jobs, "wall_s": round(time.perf_counter() - start, 2),
            "compile_s": {k: round(v, 2) for k, v in each.items()}}


# --- recording the list ---------------------------------------------------------------------------
def _record_here(durations: float) -> list[dict]:
    """Runs the loop's workloads in this process, its numba cache empty, and returns every
    signature of the package's kernels compiled from Python, each with the seconds its compiling
    took (the kernels it calls compiled with it; a kernel called only from other kernels is
    compiled, and cached, with them)."""
    from numba.core import dispatcher as numba_dispatcher

    seen, depth = {}, []
    original = numba_dispatcher.Dispatcher.compile

    def timed(self, sig):
        outermost = not depth
        depth.append(None)
        start = time.perf_counter()
        try:
            return original(self, sig)
        finally:
            depth.pop()
            module = self.py_func.__module__
            if outermost and module.startswith("moca_drake"):
                args = json.dumps([_to_spec(t) for t in (sig if isinstance(sig, tuple) else sig.args)])
                key = (module, self.py_func.__name__, args)
                seen[key] = seen.get(key, 0.0) + time.perf_counter() - start

    numba_dispatcher.Dispatcher.compile = timed
    try:
        from moca_drake.demo_locomotion import run_locomotion
        from moca_drake.scenarios import LoadScenario, RunScenario, ScenarioNames, ScenarioPath

        for name in ScenarioNames():
            RunScenario(LoadScenario(ScenarioPath(name)), duration=durations)
        run_locomotion(duration=durations)
    finally:
        numba_dispatcher.Dispatcher.compile = original
    out = [{"module": m, "name": n, "args": json.loads(a), "seconds": round(t, 2)} for (m, n, a), t in seen.items()]
    return sorted(out, key=lambda e: (e["module"], e["name"], json.dumps(e["args"])))


def Record(path: str | Path = LIST_PATH, durations: float = 0.3) -> list[dict]:
    """Records the list: the five scenarios and the locomotion demo for ``durations`` s each, in a
    child process whose numba cache is a fresh temporary folder (so every kernel compiles)."""
    with tempfile.TemporaryDirectory(prefix="moca_kernels_") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        out = subprocess.run([sys.executable, "-m", "moca_drake.kernels", "--record-here", str(durations)],
                             env=env, check=True, stdout=subprocess.PIPE, text=True).stdout
    entries = json.loads(out.strip().splitlines()[-1])
    Path(path).write_text(json.dumps({
        "about": "The kernel signatures the loop calls, compiled ahead by moca_drake.kernels.Compile; "
                 "written by `python -m moca_drake.kernels --record`.",
        "kernels": entries}, indent=1) + "\n")
    return entries


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--record", action="store_true", help=f"record the list ({LIST_PATH.name})")
    parser.add_argument("--record-here", type=float, metavar="DURATION", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.record_here is not None:
        print(json.dumps(_record_here(args.record_here)))
        return 0
    if args.record:
        entries = Record()
        print(f"{len(entries)} signatures, {sum(e['seconds'] for e in entries):.1f} s of compiling in one process, "
              f"written to {LIST_PATH}")
        return 0
    parser.print_help()
    return 2


if __name__ == "__main__":
    sys.exit(main())

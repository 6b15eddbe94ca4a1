"""The package's compiled kernels, compiled ahead of a run on every core.

The loop's arithmetic runs in numba kernels (``@njit(cache=True)``): each is compiled on its first
call and kept in numba's cache (``*.nbi``, ``*.nbc``), so a run loads it in milliseconds. The
cache's directory is keyed by the sources the kernels are compiled from, their callees and
constants in other modules included (moca_drake.numba_cache: numba's own key misses those). The
first run on a machine, or after a kernel or anything it calls changed, compiles them, one after
the other in the loop's process, before the loop can go on (a minute or more on two cores:
benchmarks/compile.py measures it).

`Compile` does that work ahead of a run in worker processes, one per core by default, from the list
of signatures the loop calls (``kernels.json``, written by ``python -m moca_drake.app.kernels
--record``): every worker compiles whole kernels, the longest first, and numba's cache makes each
result visible to the other processes and to the run that follows. A kernel whose signature is not
in the list is still compiled at its first call, as before; the list only decides what is done
ahead. ``moca-drake compile`` runs it; the commands that run the loop (``run``, ``sweep``,
``lcm-sim``, ``claims --run``, ``faults``) run it when the cache lacks a listed kernel; ``.ci/run``
before the tests (whose worker processes would otherwise each compile the same kernels at once).
``Cached`` reads numba's cache index through numba's internals (numba 0.68); where they differ,
every kernel counts as missing and ``Compile`` only loads what is cached.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import multiprocessing
import os
import queue
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from tqdm import tqdm

from moca_drake import numba_cache

LIST_PATH = Path(__file__).with_name("kernels.json")
#: Beyond the short runs of every workload, one run into Manipulation: door_opening to 7 s enters
#: Manipulation (about 3.2 s), reaches for the handle and grasps it (about 6.1 s), so the kernels
#: first called there (the planner's, the whole-body law with a moving target, the grasp's) are listed.
MANIPULATION_WORKLOAD = ("door_opening", 7.0)


@dataclasses.dataclass
class Kernel:
    """One signature of one kernel: ``module.name`` called with ``args``, each ``"float64"``,
    ``"int64"``, ``"bool"``, an array ``[dtype, ndim, layout, readonly]`` or a tuple
    ``{"tuple": [...]}``; ``seconds`` is what compiling it took when the list was recorded (the
    order of the work, not a promise)."""

    module: str
    name: str
    args: tuple
    seconds: float = 0.0

    @property
    def label(self) -> str:
        return f"{self.module}.{self.name}"


def _to_spec(t):
    """The JSON form of a numba argument type; raises for a type it would not give back exactly."""
    spec = _spec(t)
    if _from_spec(spec) != t:
        raise TypeError(f"cannot record an argument of numba type {t!r} (it would come back as {_from_spec(spec)!r})")
    return spec


def _spec(t):
    from numba.core import types

    if isinstance(t, types.Literal):  # only kernels called from kernels take literals
        raise TypeError(f"cannot record an argument of numba type {t!r}")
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


def Warm(modules: tuple[str, ...] | None = None) -> int:
    """Loads the listed kernels (of ``modules``, by name prefix; default all) into this process
    from numba's cache (compiling one the cache lacks), so that none loads at its first call in a
    loop that must keep its pace: over LCM, a side whose tick stalls for a second to load a kernel
    looks gone to the other (about 2 s for all 30 on the 2-core machine). Returns how many."""
    listed = [k for k in Load() if modules is None or k.module.startswith(modules)]
    for kernel in listed:
        Dispatcher(kernel).compile(Signature(kernel))
    return len(listed)


def Cores() -> int:
    """The cores this process may run on (a container's or a job's CPU set, not the host's)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _ignore_interrupt() -> None:
    # Ctrl-C reaches the whole process group: the parent stops the workers (Pool.terminate).
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _compile_one(kernel: Kernel) -> tuple[str, float]:
    start = time.perf_counter()
    Dispatcher(kernel).compile(Signature(kernel))
    return kernel.label, time.perf_counter() - start


def Compile(kernels: list[Kernel] | None = None, jobs: int | None = None, progress=None, started=None) -> dict:
    """Compiles ``kernels`` (default: the recorded list's missing ones) in ``jobs`` worker
    processes (default: one per core; with one job, in this process), the longest first; each
    result goes to numba's cache; ``started(label)`` and ``progress(label)``, if given, are called
    as each is handed to a worker and as it is done (a worker is given one kernel at a time, so
    the ones started and not done are the ones compiling).
    Returns the number of kernels, the jobs, the wall time and the seconds each kernel's compile
    took where it ran.

    The workers are started with ``spawn``: a script that calls this at its top level needs the
    ``if __name__ == "__main__":`` guard (the CLI and the benchmarks have it). On an error in a
    worker, or Ctrl-C, the other workers are stopped at once and the error is raised; what was
    compiled stays in the cache."""
    kernels = Missing() if kernels is None else list(kernels)
    jobs = max(1, min(jobs or Cores(), len(kernels) or 1))
    start = time.perf_counter()
    order = sorted(kernels, key=lambda k: -k.seconds)
    done = []

    def finished(result):
        done.append(result)
        if progress is not None:
            progress(result[0])

    if jobs == 1:
        for kernel in order:
            if started is not None:
                started(kernel.label)
            finished(_compile_one(kernel))
    else:
        # spawn: a fresh interpreter per worker (no forked LLVM or Drake state).
        pool = multiprocessing.get_context("spawn").Pool(jobs, initializer=_ignore_interrupt)
        results, pending = queue.SimpleQueue(), list(order)

        def hand_out():
            kernel = pending.pop(0)
            if started is not None:
                started(kernel.label)
            pool.apply_async(_compile_one, (kernel,), callback=results.put, error_callback=results.put)

        try:
            running = 0
            while pending and running < jobs:
                hand_out()
                running += 1
            while running:
                try:
                    result = results.get(timeout=0.5)  # a timeout: Ctrl-C is seen while waiting
                except queue.Empty:
                    continue
                running -= 1
                if isinstance(result, BaseException):
                    raise result
                finished(result)
                if pending:
                    hand_out()
                    running += 1
            pool.close()
        except BaseException:
            pool.terminate()
            raise
        finally:
            pool.join()
    each = {}
    for label, seconds in done:
        each[label] = round(each.get(label, 0.0) + seconds, 2)
    return {"kernels": len(kernels), "jobs": jobs, "wall_s": round(time.perf_counter() - start, 2), "compile_s": each}


# --- recording the list ---------------------------------------------------------------------------
def _key(module: str, name: str, sig) -> str:
    """One signature as the list names it (JSON of module, name and argument specs)."""
    return json.dumps([module, name, [_to_spec(t) for t in sig]])


def Key(kernel: Kernel) -> str:
    """``kernel`` as Asked() names it."""
    return _key(kernel.module, kernel.name, Signature(kernel))


def Asked() -> set[str]:
    """Every signature of the package's kernels that numba's cache has been asked for in this
    process (loaded or compiled), as Key() names it. With the listed kernels cached, these are the
    ones called from Python: an outer kernel loads whole, the kernels it calls with it."""
    import gc

    from numba.core.registry import CPUDispatcher

    asked = set()
    for obj in gc.get_objects():
        if isinstance(obj, CPUDispatcher) and obj.py_func.__module__.startswith("moca_drake"):
            for sig in list(obj.stats.cache_hits) + list(obj.stats.cache_misses):
                try:
                    asked.add(_key(obj.py_func.__module__, obj.py_func.__name__, sig))
                except TypeError as e:  # a kernel called from kernels only (literal arguments)
                    print(f"not listed: {obj.py_func.__name__}{tuple(sig)}: {e}", file=sys.stderr)
    return asked


def _record_here(durations: float) -> dict:
    """Runs the loop's workloads (the five scenarios and the locomotion demo, ``durations`` s each,
    and MANIPULATION_WORKLOAD) in this process. Returns the seconds each compile called from Python took (the kernels it calls
    compiled with it), and every signature of the package's kernels that numba's cache was asked
    for: with the cache empty that includes the kernels compiled inside others, with it full only
    the ones the loop calls from Python (an outer kernel is loaded whole)."""
    from numba.core import dispatcher as numba_dispatcher

    seconds, depth = {}, []
    original = numba_dispatcher.Dispatcher.compile

    def timed(self, sig):
        outermost = not depth
        depth.append(None)
        start = time.perf_counter()
        try:
            return original(self, sig)
        finally:
            depth.pop()
            if outermost and self.py_func.__module__.startswith("moca_drake"):
                k = _key(self.py_func.__module__, self.py_func.__name__, sig if isinstance(sig, tuple) else sig.args)
                seconds[k] = seconds.get(k, 0.0) + time.perf_counter() - start

    numba_dispatcher.Dispatcher.compile = timed
    try:
        from moca_drake.app.demo_locomotion import run_locomotion
        from moca_drake.app.scenario_config import LoadScenario, ScenarioNames, ScenarioPath
        from moca_drake.app.scenarios import RunScenario

        for name in ScenarioNames():
            RunScenario(LoadScenario(ScenarioPath(name)), duration=durations)
        run_locomotion(duration=durations)
        name, duration = MANIPULATION_WORKLOAD
        RunScenario(LoadScenario(ScenarioPath(name)), duration=duration)
    finally:
        numba_dispatcher.Dispatcher.compile = original
    return {"seconds": seconds, "asked": sorted(Asked())}


def Record(path: str | Path = LIST_PATH, durations: float = 0.3) -> list[dict]:
    """Records the list from the loop's workloads (the five scenarios and the locomotion demo for
    ``durations`` s each) run twice, in child processes sharing a fresh temporary numba cache: the
    first, the cache empty, times each compile; the second, the cache full, names the signatures
    the loop calls from Python (those it loads; the kernels they call come with them). A kernel
    those runs do not call from Python (one first called later in a run, or only with a recording,
    the LCM robot or the robot in its own process) is not listed, and compiles at its first call."""
    with tempfile.TemporaryDirectory(prefix="moca_kernels_") as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        runs = [json.loads(subprocess.run(
            [sys.executable, "-m", "moca_drake.app.kernels", "--record-here", str(durations)], env=env, check=True,
            stdout=subprocess.PIPE, text=True).stdout.strip().splitlines()[-1]) for _ in range(2)]
    cold, warm = runs
    entries = []
    for k in warm["asked"]:
        module, name, args = json.loads(k)
        # A kernel first compiled inside another has no time of its own: it came with its caller.
        entries.append({"module": module, "name": name, "args": args, "seconds": round(cold["seconds"].get(k, 0.0), 2)})
    entries.sort(key=lambda e: (e["module"], e["name"], json.dumps(e["args"])))
    Path(path).write_text(json.dumps({
        "about": "The kernel signatures the loop calls from Python, compiled ahead by moca_drake.app.kernels.Compile; "
                 "written by `python -m moca_drake.app.kernels --record`.",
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


def CompileMissing(quiet: bool, jobs: int | None = None, command: bool = False) -> None:
    """Compiles the kernels numba's cache lacks (a first run, or a kernel changed) on every core
    before a run, instead of one by one at their first calls in the loop (moca_drake.app.kernels).
    Before a run a failure only warns (the run compiles them at their first calls); the
    ``compile`` command (``command``) raises it."""
    who, out = ("moca-drake compile", sys.stdout) if command else ("moca-drake", sys.stderr)
    listed = Load()
    missing = Missing(listed)
    if not missing:
        if command:
            print(f"{who}: all {len(listed)} kernels are in numba's cache.", file=out)
            PruneCaches(who, out)
        return
    jobs = min(jobs or Cores(), len(missing))
    if not quiet:
        print(f"{who}: compiling {len(missing)} of the {len(listed)} kernels (numba, {jobs} "
              f"process{'es' if jobs > 1 else ''}; once: they are cached for the next runs) ...", file=out, flush=True)
    try:
        # On a terminal only (disable=None: tqdm's own check of ``out``), naming the kernels compiling.
        with tqdm(total=len(missing), unit="kernel", desc=who, file=out, disable=True if quiet else None,
                  bar_format="{desc}: {n}/{total} kernels [{elapsed}]{postfix}") as bar:
            compiling = []

            def begun(label):
                compiling.append(label)
                bar.set_postfix_str(f"compiling {', '.join(compiling)}")

            def done(label):
                compiling.remove(label)
                bar.set_postfix_str(f"compiling {', '.join(compiling)}" if compiling else f"done: {label}",
                                    refresh=False)
                bar.update(1)

            result = Compile(missing, jobs=jobs, progress=done, started=begun)
    except Exception as e:  # noqa: BLE001 - the run still compiles each kernel at its first call
        if command:
            raise
        print(f"{who}: warning: compiling the kernels ahead failed ({type(e).__name__}: {e}); the run compiles "
              "the ones still missing at their first calls.", file=out, flush=True)
        return
    if not quiet:
        print(f"{who}: compiled {result['kernels']} kernels in {result['wall_s']:.1f} s.", file=out, flush=True)
    PruneCaches(who, out if not quiet else None)


def PruneCaches(who: str, out) -> None:
    """The package's numba caches of earlier sources removed but the two last (moca_drake.numba_cache)."""
    removed = numba_cache.Prune()
    if removed and out is not None:
        print(f"{who}: removed {len(removed)} cache entries of earlier versions of the kernels' sources "
              f"({numba_cache.CacheBase()}).", file=out)

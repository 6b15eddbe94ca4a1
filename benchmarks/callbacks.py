"""Where a scenario's Python time goes: the exclusive wall time of every Python callback of the
project's LeafSystems (updates, output and cache calculations, the helpers they call), per
millisecond of simulated time, in a real run of the loop.

Each method of the project's LeafSystem classes whose name starts with one underscore is wrapped
with a timer before the diagram is built; nested calls are subtracted from their caller's time, so
the figures add up. The wrappers cost about 0.3 µs a call, included. What is not here is the
plant's C++ step and Drake's framework (event dispatch, port evaluation, the pybind11 calls into
Python): the rest of the wall time, printed as ``other_us_per_ms``. The first call of each
callback is reported apart (``first_call_ms``, in all ``first_calls_s``) and left out of the
other figures: it loads the numba kernels it calls from their cache, or compiles them.

Prints one JSON object: the scenario, simulated and wall time, and per callback its calls per
simulated second, µs per call and µs per simulated ms, the largest first.

    python benchmarks/callbacks.py [--scenario full_mission] [--duration 30] [--lcm]

``--lcm``: the LCM controller's side (the scenario's operator, human side and controllers, as
``run SCENARIO --robot lcm``) answering benchmarks/lcm_split.py's stand-in robot, one tick per
status; ``us_per_80_hz_frame``: each callback's time per human-interface frame.
"""

import argparse
import collections
import importlib
import inspect
import json
import pkgutil
import time

import moca_drake
from pydrake.systems.framework import LeafSystem


def instrument():
    """Wraps the callbacks; returns (exclusive seconds, calls, exclusive seconds of the first call)
    counters keyed by Class.method. The first call of each is counted apart: it loads the numba
    kernels it calls from their cache (or compiles them), tens to hundreds of ms once."""
    times, counts, first, stack = collections.Counter(), collections.Counter(), collections.Counter(), []
    perf = time.perf_counter

    def wrap(key, f):
        def timed(*args, **kwargs):
            start = perf()
            stack.append(0.0)
            try:
                return f(*args, **kwargs)
            finally:
                elapsed = perf() - start
                children = stack.pop()
                if key in counts:
                    times[key] += elapsed - children
                else:
                    first[key] = elapsed - children
                counts[key] += 1
                if stack:
                    stack[-1] += elapsed
        return timed

    seen = set()
    for info in pkgutil.walk_packages(moca_drake.__path__, "moca_drake."):
        module = importlib.import_module(info.name)
        for _, cls in inspect.getmembers(module, inspect.isclass):
            if cls in seen or not issubclass(cls, LeafSystem) or not cls.__module__.startswith("moca_drake"):
                continue
            seen.add(cls)
            for name, f in list(vars(cls).items()):
                if inspect.isfunction(f) and name.startswith("_") and not name.startswith("__"):
                    setattr(cls, name, wrap(f"{cls.__name__}.{name}", f))
    return times, counts, first


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="full_mission")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds")
    parser.add_argument("--lcm", action="store_true",
                        help="the LCM controller's side instead (benchmarks/lcm_split.py's stand-in robot answering "
                             "every command at once), each callback also per 80 Hz frame")
    args = parser.parse_args()
    times, counts, first = instrument()
    from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
    from moca_drake.app.scenarios import RunScenario

    if args.lcm:
        from pydrake.lcm import DrakeLcm

        import lcm_split
        from moca_drake.app.lcm_controller import MakeLcmController

        lcm = DrakeLcm("memq://")
        _, _, stepper, _, _ = MakeLcmController(LoadScenario(ScenarioPath(args.scenario)), lcm)
        arm, base = lcm_split._status_messages()
        n = int(round(args.duration * 1000))
        start = time.perf_counter()
        for k in range(n):
            lcm_split._publish(lcm, arm, base, k)
            stepper.step(0.0)
        wall = time.perf_counter() - start
        sim = n * 1e-3
        metrics = {"realtime_factor": round(sim / wall, 3)}
    else:
        start = time.perf_counter()
        metrics = RunScenario(LoadScenario(ScenarioPath(args.scenario)), duration=args.duration)
        wall = time.perf_counter() - start
        sim = float(metrics["sim_time_s"])
    callbacks = {key: {"calls_per_s": round(counts[key] / sim, 1),
                       "us_per_call": round(times[key] / max(counts[key] - 1, 1) * 1e6, 1),
                       "us_per_ms": round(times[key] / sim * 1e3, 1),
                       "first_call_ms": round(first[key] * 1e3, 1),
                       "us_per_80_hz_frame": round(times[key] / (sim * 80.0) * 1e6, 1)}
                 for key in sorted(counts, key=lambda k: -times[k])}
    python, once = sum(times.values()), sum(first.values())
    print(json.dumps({
        "benchmark": "callbacks", "scenario": args.scenario, "lcm_controller": args.lcm, "sim_time_s": sim, "wall_time_s": round(wall, 2),
        "realtime_factor": metrics["realtime_factor"], "wall_us_per_ms": round(wall / sim * 1e3, 1),
        "python_us_per_ms": round(python / sim * 1e3, 1), "other_us_per_ms": round((wall - python - once) / sim * 1e3, 1),
        "first_calls_s": round(once, 2),
        "callbacks": callbacks}, indent=2))


if __name__ == "__main__":
    main()

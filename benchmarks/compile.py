"""What a first run pays for numba's kernels: compiled one by one at their first calls in the loop,
as before `moca-drake compile`, against compiled ahead in worker processes (moca_drake.app.kernels).

Each variant runs in a child process with a fresh, empty numba cache (NUMBA_CACHE_DIR), on the same
short stretch of a scenario (the mission's first 0.3 s by default, which calls every listed
kernel):

- ``lazy_s``: the run alone; each kernel compiles at its first call, in the run's one process.
- ``ahead_s``: ``kernels.Compile(jobs)`` and then the same run, its kernels loaded from the cache
  (``ahead_compile_s`` of it is the compile, ``ahead_run_s`` the run; ``ahead_each_s`` each
  kernel's compile in its worker).
- ``warm_s``: the same run once more, the cache full (what every later run pays).

Prints one JSON object; ``speedup`` is lazy_s / ahead_s, both measured in this run.

    python benchmarks/compile.py [--jobs 2] [--scenario full_mission] [--duration 0.3]
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

CHILD = """
import json, sys, time
from moca_drake.app import kernels
from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
from moca_drake.app.scenarios import RunScenario
jobs, scenario, duration = int(sys.argv[1]), sys.argv[2], float(sys.argv[3])
start = time.perf_counter()
compiled = kernels.Compile(jobs=jobs) if jobs else None
between = time.perf_counter()
RunScenario(LoadScenario(ScenarioPath(scenario)), duration=duration)
end = time.perf_counter()
print(json.dumps({"compile_s": round(between - start, 2), "run_s": round(end - between, 2),
                  "kernels": compiled["kernels"] if compiled else None,
                  "each_s": compiled["compile_s"] if compiled else None}))
"""


def _child(cache: str, jobs: int, scenario: str, duration: float) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache}
    start = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", CHILD, str(jobs), scenario, str(duration)], env=env, check=True,
                         stdout=subprocess.PIPE, text=True).stdout
    result = json.loads(out.strip().splitlines()[-1])
    result["process_s"] = round(time.perf_counter() - start, 2)
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--scenario", default="full_mission")
    parser.add_argument("--duration", type=float, default=0.3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as lazy_cache, tempfile.TemporaryDirectory() as ahead_cache:
        lazy = _child(lazy_cache, 0, args.scenario, args.duration)
        ahead = _child(ahead_cache, args.jobs, args.scenario, args.duration)
        warm = _child(ahead_cache, 0, args.scenario, args.duration)
    print(json.dumps({
        "benchmark": "compile", "scenario": args.scenario, "duration_s": args.duration, "jobs": args.jobs,
        "cpu_count": os.cpu_count(), "kernels": ahead["kernels"],
        "lazy_s": lazy["process_s"], "ahead_s": ahead["process_s"], "warm_s": warm["process_s"],
        "ahead_compile_s": ahead["compile_s"], "ahead_run_s": ahead["run_s"], "lazy_run_s": lazy["run_s"],
        "warm_run_s": warm["run_s"], "speedup": round(lazy["process_s"] / ahead["process_s"], 2),
        "ahead_each_s": dict(sorted(ahead["each_s"].items(), key=lambda kv: -kv[1]))}, indent=2))


if __name__ == "__main__":
    main()

"""Wall time of a 4-run sweep on the machine's cores against the same 4 runs one after another.

The runs: ``valve_turning`` with seeds 0-3, its whole task (about 25 s simulated each). First one
after another in this process (``moca_drake.app.sweep.RunOne``, what each worker runs), then as
``moca-drake sweep valve_turning --seeds 0-3`` does: a Dask LocalCluster of one single-threaded
worker process per core (``--workers``, default the machine's count), the cluster's start-up
included in its time. Prints one JSON object: both wall times, their ratio (the speed-up), the
runs' own wall times, and whether both ways gave the same outcomes (the simulations are
deterministic: the same seed gives the same run).
"""

import argparse
import importlib.metadata
import json
import os
from pathlib import Path
import platform
import tempfile
import time

from moca_drake.app.scenario_config import ScenarioPath
from moca_drake.app.sweep import PlanSweep, RunOne, RunSweep

SCENARIO = "valve_turning"
SEEDS = [0, 1, 2, 3]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--workers", type=int, default=os.cpu_count())
    args = parser.parse_args()
    path = ScenarioPath(SCENARIO)
    runs = PlanSweep(path, SEEDS, {})
    RunOne(str(path), 0, {"duration": 0.5})  # warm: imports and compiled kernels, as a worker has them

    start = time.perf_counter()
    sequential = [RunOne(str(path), run.seed, run.settings) for run in runs]
    sequential_s = time.perf_counter() - start

    with tempfile.TemporaryDirectory() as out:
        start = time.perf_counter()
        rows = RunSweep(path, runs, Path(out), workers=args.workers, progress=False)
        sweep_s = time.perf_counter() - start

    same = all(r["metrics"]["valve_angle_deg"] == row["valve_angle_deg"] and r["metrics"]["success"] == row["success"]
               for r, row in zip(sequential, rows))
    result = {
        "benchmark": "sweep", "scenario": SCENARIO, "seeds": SEEDS, "workers": args.workers,
        "cores": os.cpu_count(), "drake": importlib.metadata.version("drake"),
        "distributed": importlib.metadata.version("distributed"), "python": platform.python_version(),
        "sequential_s": round(sequential_s, 1), "sweep_s": round(sweep_s, 1),
        "speed_up": round(sequential_s / sweep_s, 2),
        "sequential_run_wall_s": [round(r["wall_s"], 1) for r in sequential],
        "sweep_run_wall_s": [row["wall_s"] for row in rows],
        "same_outcomes": bool(same),
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

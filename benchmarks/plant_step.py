"""Wall time of one 1 ms step of the MOCA plant in each scene, with no controller.

Per scene, the plant as ``AddMocaPlant`` builds it (with the base's velocity interface and servo and
the hand driver) with the arm held at q_ready by an explicit joint PD plus gravity in a C++
AffineSystem (benchmarks/plant_only.py): what a torque-controlled robot costs the plant before any
controller code. Beside each figure, what the step's SAP problem holds: PD-controlled actuators,
coupler constraints, active grasps, joint-limit constraints and point-contact pairs.

Prints one JSON object: per scene, the median and p95 wall time of a step in µs over interleaved
rounds (the scenes take turns, so a change of the machine's speed affects them alike).
"""

import argparse
import importlib.metadata
import json
import platform
import time

import numpy as np

from moca_drake.models import SCENES
from plant_only import HeldPlant

GOAL_US = 100.0  # the full_mission scene's held step (issue: keep up with a live operator)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000, help="steps per scene (in rounds of 100)")
    parser.add_argument("--warmup", type=int, default=200)
    args = parser.parse_args()
    plants = {scene: HeldPlant(scene) for scene in SCENES}
    for held in plants.values():
        held.advance(args.warmup * 1e-3)
    samples = {scene: [] for scene in SCENES}
    for _ in range(max(1, args.steps // 100)):
        for scene, held in plants.items():
            for _ in range(100):
                start = time.perf_counter()
                held.advance(1e-3)
                samples[scene].append(time.perf_counter() - start)
    scenes = {}
    for scene, held in plants.items():
        s = np.asarray(samples[scene]) * 1e6
        scenes[scene] = {"step_us_median": round(float(np.median(s)), 1),
                         "step_us_p95": round(float(np.percentile(s, 95)), 1),
                         "num_positions": held.moca.plant.num_positions(), **held.constraint_counts()}
    result = {"benchmark": "plant_step", "time_step_s": 1e-3, "drake": importlib.metadata.version("drake"),
              "python": platform.python_version(), "machine": platform.machine(), "steps": len(samples[SCENES[0]]),
              "scenes": scenes, "goal_full_mission_us": GOAL_US,
              "goal_met": scenes["full_mission"]["step_us_median"] <= GOAL_US}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

"""Wall time of one 1 ms step of the MOCA plant in each scene, with no controller.

Per scene, the plant as ``AddMocaPlant`` builds it (with the base's velocity interface and servo and
the hand driver) with the arm held at q_ready by an explicit joint PD plus gravity in a C++
AffineSystem (benchmarks/plant_only.py): what a torque-controlled robot costs the plant before any
controller code. Beside each figure, what the step's SAP problem holds: PD-controlled actuators,
coupler constraints, active grasps, joint-limit constraints and point-contact pairs.

Prints one JSON object: per scene, the median and p95 wall time of a step in µs over interleaved
rounds (the scenes take turns, so a change of the machine's speed affects them alike), timed over
10 ms chunks (a step is a tenth of one), once with the scene's bodies awake and once (``asleep``)
with its resting bodies asleep (moca_drake.plant.sleep) and the sleep check every 10 ms included.
"""

import argparse
import importlib.metadata
import json
import platform
import time

import numpy as np

from moca_drake.plant.models import SCENES
from plant_only import HeldPlant

GOAL_US = 100.0  # the full_mission scene's held step (issue: keep up with a live operator)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000, help="steps per scene (in rounds of 100)")
    parser.add_argument("--warmup", type=int, default=200)
    args = parser.parse_args()
    # Each scene twice: its bodies awake (as before sleeping existed), and asleep once they have come
    # to rest, as in the loop (in 10 ms chunks with the sleep check, its cost included per step).
    plants = {(scene, sleep): HeldPlant(scene, sleep=sleep) for scene in SCENES for sleep in (False, True)}
    for held in plants.values():
        held.advance(max(args.warmup * 1e-3, 0.3 if held.sleep else 0.0))
    samples = {key: [] for key in plants}
    for _ in range(max(1, args.steps // 100)):
        for key, held in plants.items():
            for _ in range(10):
                start = time.perf_counter()
                held.advance(10e-3)
                samples[key].append((time.perf_counter() - start) / 10)
    scenes = {}
    for (scene, sleep), held in plants.items():
        s = np.asarray(samples[(scene, sleep)]) * 1e6
        entry = scenes.setdefault(scene, {"num_positions": held.moca.plant.num_positions()})
        figures = {"step_us_median": round(float(np.median(s)), 1), "step_us_p95": round(float(np.percentile(s, 95)), 1),
                   **held.constraint_counts()}
        if sleep:
            entry["asleep"] = {**figures, "bodies_asleep": held.asleep()}
        else:
            entry.update(figures)
    result = {"benchmark": "plant_step", "time_step_s": 1e-3, "drake": importlib.metadata.version("drake"),
              "python": platform.python_version(), "machine": platform.machine(),
              "steps": 10 * len(samples[(SCENES[0], False)]),
              "scenes": scenes, "goal_full_mission_us": GOAL_US,
              "goal_met": scenes["full_mission"]["step_us_median"] <= GOAL_US,
              "goal_met_asleep": scenes["full_mission"]["asleep"]["step_us_median"] <= GOAL_US}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

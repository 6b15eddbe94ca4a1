"""Wall time of one 1 ms step of the MOCA plant in each scene, with no controller.

The arm gets zero torque (it falls onto whatever is below it, which exercises contact), the base
and hand interfaces hold still. Prints one JSON object: per scene, the median and p95 wall time of
a step in µs, and the number of positions. Read the controllers' costs (benchmarks/controller_tick.py)
against these.
"""

import argparse
import json
import platform
import time

import numpy as np
import pydrake
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from moca_drake.models import SCENES
from moca_drake.plant import AddMocaPlant


def measure(scene: str, steps: int, warmup: int) -> dict:
    builder = DiagramBuilder()
    moca = AddMocaPlant(builder, scene)
    for port, value in ((moca.get_arm_actuation_input_port(), np.zeros(7)),
                        (moca.get_base_velocity_commanded_input_port(), np.zeros(3)),
                        (moca.get_hand_closure_commanded_input_port(), np.zeros(1))):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), port)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    moca.grasp.Initialize(moca.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()))
    simulator.Initialize()
    h = moca.plant.time_step()
    t = 0.0
    for _ in range(warmup):
        t += h
        simulator.AdvanceTo(t)
    samples = np.empty(steps)
    for k in range(steps):
        t += h
        start = time.perf_counter()
        simulator.AdvanceTo(t)
        samples[k] = time.perf_counter() - start
    return {
        "step_us_median": round(float(np.median(samples)) * 1e6, 1),
        "step_us_p95": round(float(np.percentile(samples, 95)) * 1e6, 1),
        "num_positions": moca.plant.num_positions(),
        "steps": steps,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--warmup", type=int, default=200)
    args = parser.parse_args()
    result = {
        "benchmark": "plant_step",
        "time_step_s": 1e-3,
        "drake": getattr(pydrake, "__version__", "unknown"),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "scenes": {scene: measure(scene, args.steps, args.warmup) for scene in SCENES},
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

"""Wall time of one 1 ms step of the MOCA plant in each scene, with no controller.

Two cases per scene: ``held``, the arm holding q_ready with the plant's own implicit joint PD (what a
controlled robot costs the plant, with no controller code running), and ``falling``, the arm with
zero torque (it folds onto its joint limits and whatever is below it, which exercises limits and
contact). The base velocity interface and the hand driver, part of what AddMocaPlant builds, run in
both. Prints one JSON object: per scene and case, the median and p95 wall time of a step in µs.
Read the controllers' costs (benchmarks/controller_tick.py) against these.
"""

import argparse
import importlib.metadata
import json
import platform
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from moca_drake.models import SCENES
from moca_drake.plant import Q_READY, AddMocaPlant, MocaPlantConfig


ARM_KP = [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0]
ARM_KD = [50.0, 50.0, 50.0, 20.0, 20.0, 20.0, 10.0]


def measure(scene: str, held: bool, steps: int, warmup: int) -> dict:
    builder = DiagramBuilder()
    moca = AddMocaPlant(builder, scene, MocaPlantConfig(arm_pd_gains=(ARM_KP, ARM_KD)) if held else None)
    inputs = [(moca.get_arm_actuation_input_port(), np.zeros(7)),
              (moca.get_base_velocity_commanded_input_port(), np.zeros(3)),
              (moca.get_hand_closure_commanded_input_port(), np.zeros(1))]
    if held:
        inputs.append((moca.plant.get_desired_state_input_port(moca.panda), np.concatenate([Q_READY, np.zeros(7)])))
    for port, value in inputs:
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
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--warmup", type=int, default=200)
    args = parser.parse_args()
    result = {
        "benchmark": "plant_step",
        "time_step_s": 1e-3,
        "drake": importlib.metadata.version("drake"),
        "python": platform.python_version(),
        "machine": platform.machine(),
        "steps": args.steps,
        "scenes": {
            scene: {case: measure(scene, case == "held", args.steps, args.warmup) for case in ("held", "falling")}
            for scene in SCENES
        },
    }
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

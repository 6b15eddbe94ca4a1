"""Valve turning (Sec. V) through the Python API: take the hand wheel's knob and turn it a quarter
turn against its friction. Steps the loop (BuildScenario) and prints, every second, the wheel's
angle on its joint and the force the observer estimates at the hand, as the physics gave them.

Usage: python examples/valve_turning.py [--seed N]
(`moca-drake run valve_turning` runs the same scenario with its playback, figures and metrics.)
"""

import argparse

import numpy as np

from moca_drake import BuildScenario, LoadScenario, ScenarioPath


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    config = LoadScenario(ScenarioPath("valve_turning"))
    config.seed = args.seed
    run = BuildScenario(config)
    wheel = run.plant.GetJointByName("valve_joint")
    wrench = run.teleop["robot_tick"].GetOutputPort("ee_wrench_estimated")
    print("   t s | wheel deg | F_ext x, y, z N")
    for t in range(1, int(run.duration) + 1):
        run.Advance(float(t))
        f = run.Eval(wrench)[:3]
        print(f"{t:6.1f} | {np.degrees(wheel.get_angle(run.plant_context)):9.1f} | "
              f"{f[0]:+6.1f} {f[1]:+6.1f} {f[2]:+6.1f}")
        if t > 1 and run.TasksDone():
            break


if __name__ == "__main__":
    main()

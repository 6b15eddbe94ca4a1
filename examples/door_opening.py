"""Door opening (Fig. 5a) and Section VI's comparison: the same operator and seed pull the closet
door open under the whole-body (coupled) controller and under the decoupled baseline; prints both
outcomes side by side.

Usage: python examples/door_opening.py [--seed N] [--outputs DIR]
One run alone: `moca-drake run door_opening [--controller coupled|decoupled] ...`.
"""

import argparse
from pathlib import Path

from moca_drake import LoadScenario, RunScenario, ScenarioPath


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--outputs", default="outputs", help="folder for the playbacks, figures and metrics")
    args = parser.parse_args()
    out = Path(args.outputs)
    rows = []
    for controller in ("coupled", "decoupled"):
        config = LoadScenario(ScenarioPath("door_opening"))
        config.controller, config.seed = controller, args.seed
        stem = out / f"door_opening_{controller}"
        m = RunScenario(config, html=f"{stem}.html", plot_path=f"{stem}.png", metrics_path=f"{stem}.json")
        rows.append((controller, m["success"], m["door_angle_deg"], m["door_clearance_min_m"], m["base_travel_m"],
                     m["rms_force_N"]["x"], m["max_torque_ratio"]))
    print(f"{'controller':10s} {'success':>7s} {'door deg':>8s} {'clear m':>8s} {'base m':>7s} {'F_x RMS':>8s} {'tau/max':>7s}")
    for r in rows:
        print(f"{r[0]:10s} {str(r[1]):>7s} {r[2]:8.1f} {r[3]:8.3f} {r[4]:7.2f} {r[5]:8.1f} {r[6]:7.2f}")


if __name__ == "__main__":
    main()

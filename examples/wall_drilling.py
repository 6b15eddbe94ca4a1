"""Wall drilling (Fig. 5b) through the Python API: take the 2 kg drill from the closet's shelf and
pierce the wall on the left three times. Runs the scenario (RunScenario), writes its playback,
figure and metrics, and prints what the physics gave: the holes and their thrust, the tool's
weight the observer saw at the grasp, and the stiffness the operator's arm set while piercing.

Usage: python examples/wall_drilling.py [--seed N] [--outputs DIR]
(`moca-drake run wall_drilling` runs the same scenario from the command line.)
"""

import argparse
from pathlib import Path

from moca_drake import LoadScenario, RunScenario, ScenarioPath


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--outputs", default="outputs", help="folder for the playback, figure and metrics")
    args = parser.parse_args()
    config = LoadScenario(ScenarioPath("wall_drilling"))
    config.seed = args.seed
    stem = Path(args.outputs) / "wall_drilling"
    m = RunScenario(config, html=f"{stem}.html", plot_path=f"{stem}.png", metrics_path=f"{stem}.json")
    print(f"wall drilling, seed {args.seed}: {'success' if m['success'] else 'not met'}")
    print(f"  holes: {m['holes']} (thrust {', '.join(str(h['force_N']) for h in m.get('hole_list', []))} N)")
    print(f"  the drill's weight at the grasp, seen by the observer: {m.get('tool_weight_N')} N")
    print(f"  stiffness while piercing (N/m): {m.get('stiffness_while_drilling_N_per_m')}")
    print(f"  outputs: {stem}.html, .png, .json")


if __name__ == "__main__":
    main()

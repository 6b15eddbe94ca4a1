"""The full mission (Sec. V) through the Python API: Locomotion to the closet, Manipulation to open
the door, Locomotion round the door, Manipulation to take the drill and pierce the wall, every mode
change by gesture. Runs the scenario (RunScenario), writes its playback, figure, log and metrics,
and prints each phase as the physics gave it; the README's main job runs the same from the
command line (`moca-drake run full_mission --html ...`).

Usage: python examples/full_mission.py [--seed N] [--outputs DIR]
"""

import argparse
from pathlib import Path

from moca_drake import LoadScenario, RunScenario, ScenarioPath


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--outputs", default="outputs", help="folder for the playback, figure, log and metrics")
    args = parser.parse_args()
    config = LoadScenario(ScenarioPath("full_mission"))
    config.seed = args.seed
    stem = Path(args.outputs) / "full_mission"
    m = RunScenario(config, html=f"{stem}.html", plot_path=f"{stem}.png", log_path=f"{stem}.npz",
                    metrics_path=f"{stem}.json")
    print(f"full mission, seed {args.seed}: {'success' if m['success'] else 'not met'}, "
          f"{m['sim_time_s']} s simulated, {m.get('mode_switches')} mode switches")
    for phase in m.get("phases", []):
        print(f"  {phase['name']:12s} {phase['mode']:12s} {phase['start_s']:5.1f}-{phase['end_s']:5.1f} s: "
              f"base {phase['base_travel_m']} m, door {phase['door_angle_deg']} deg, {phase['holes']} holes")
    print(f"  outputs: {stem}.html, .png, .npz, .json")


if __name__ == "__main__":
    main()

"""MOCA in Locomotion mode: scripted virtual torques (a leaning operator's) drive the base through
the navigation course while the arm holds its pose under Cartesian impedance.

Usage: python examples/locomotion.py [--duration S] [--html FILE]
The same as `moca-drake run locomotion`.
"""

import argparse
import json

from moca_drake import run_locomotion


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=12.0, help="simulated time (s)")
    parser.add_argument("--html", default="outputs/locomotion.html", help="Meshcat playback file")
    args = parser.parse_args()
    print(json.dumps(run_locomotion(duration=args.duration, html=args.html).as_dict(), indent=2))


if __name__ == "__main__":
    main()

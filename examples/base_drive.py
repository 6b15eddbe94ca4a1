"""MOCA drives a short path through the navigation course while the arm holds q_ready.

Usage: python examples/base_drive.py [--duration S] [--html FILE]
The same as `moca-drake run base_drive`.
"""

import argparse
import json
from dataclasses import asdict

from moca_drake.demo_base_drive import run_base_drive


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--duration", type=float, default=10.0, help="simulated time (s)")
    parser.add_argument("--html", default="outputs/base_drive.html", help="Meshcat playback file")
    args = parser.parse_args()
    result = run_base_drive(duration=args.duration, html=args.html)
    print(json.dumps(asdict(result) | {"realtime_factor": result.realtime_factor}, indent=2))


if __name__ == "__main__":
    main()

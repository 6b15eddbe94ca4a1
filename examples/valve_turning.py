"""Valve turning (Sec. V): take the hand wheel's knob and turn it a quarter turn against its friction.

Usage: python examples/valve_turning.py [moca-drake run options: --controller, --operator, --seed,
--duration, --html, --plot, --log, --metrics, --meshcat]; the same as `moca-drake run valve_turning`.
Without options it writes outputs/valve_turning.{html,png,npz,json}.
"""

import sys

from moca_drake.app.cli import main

if __name__ == "__main__":
    options = sys.argv[1:] or ["--html", "outputs/valve_turning.html", "--plot", "outputs/valve_turning.png",
                               "--log", "outputs/valve_turning.npz", "--metrics", "outputs/valve_turning.json"]
    sys.exit(main(["run", "valve_turning", *options]))

"""Navigation (Sec. V, Fig. 4): lean the base 3 m down the course between the obstacles, then stand still in the dead-zone.

Usage: python examples/navigation.py [moca-drake run options: --controller, --operator, --seed,
--duration, --html, --plot, --log, --metrics, --meshcat]; the same as `moca-drake run navigation`.
Without options it writes outputs/navigation.{html,png,npz,json}.
"""

import sys

from moca_drake.cli import main

if __name__ == "__main__":
    options = sys.argv[1:] or ["--html", "outputs/navigation.html", "--plot", "outputs/navigation.png",
                               "--log", "outputs/navigation.npz", "--metrics", "outputs/navigation.json"]
    sys.exit(main(["run", "navigation", *options]))

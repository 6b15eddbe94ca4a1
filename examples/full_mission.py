"""The full mission (Sec. V): Locomotion to the closet, Manipulation to open the door, Locomotion round the door, Manipulation to take the drill and pierce the wall, every mode change by gesture.

Usage: python examples/full_mission.py [moca-drake run options: --controller, --operator, --seed,
--duration, --html, --plot, --log, --metrics, --meshcat]; the same as `moca-drake run full_mission`.
Without options it writes outputs/full_mission.{html,png,npz,json}.
"""

import sys

from moca_drake.app.cli import main

if __name__ == "__main__":
    options = sys.argv[1:] or ["--html", "outputs/full_mission.html", "--plot", "outputs/full_mission.png",
                               "--log", "outputs/full_mission.npz", "--metrics", "outputs/full_mission.json"]
    sys.exit(main(["run", "full_mission", *options]))

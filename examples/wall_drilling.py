"""Wall drilling (Fig. 5b): take the 2 kg drill from the closet's shelf and pierce the wall on the left three times.

Usage: python examples/wall_drilling.py [moca-drake run options: --controller, --operator, --seed,
--duration, --html, --plot, --log, --metrics, --meshcat]; the same as `moca-drake run wall_drilling`.
Without options it writes outputs/wall_drilling.{html,png,npz,json}.
"""

import sys

from moca_drake.app.cli import main

if __name__ == "__main__":
    options = sys.argv[1:] or ["--html", "outputs/wall_drilling.html", "--plot", "outputs/wall_drilling.png",
                               "--log", "outputs/wall_drilling.npz", "--metrics", "outputs/wall_drilling.json"]
    sys.exit(main(["run", "wall_drilling", *options]))

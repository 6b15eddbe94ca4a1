"""The door's resistance and Fig. 5a's forces: the same operator and seed pull the closet door open
against a frictionless hinge and against the hinge friction of the default door (22.2 N at the
handle, the most the 2010 ADA Standards, §404.2.9, let an interior door need); prints both runs'
outcome and forces per axis and plots F_ext at the TCP and the door's angle over time.

Usage: python examples/door_resistance.py [--seed N] [--force N] [--outputs DIR]
One run alone: `moca-drake run door_opening --door-force N ...`.
"""

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from moca_drake import LoadScenario, RunScenario, ScenarioPath  # noqa: E402


def door_angle_deg(log) -> np.ndarray:
    """The closet door hinge's angle from the logged plant state (degrees)."""
    names = [str(c) for c in log["plant_state.columns"]]
    column = next(i for i, n in enumerate(names) if "door_hinge" in n and n.endswith("_q"))
    return np.degrees(log["plant_state"][:, column])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--force", type=float, default=22.2, help="the resisting door's opening force at the handle (N)")
    parser.add_argument("--outputs", default="outputs", help="folder for the logs, metrics and the figure")
    args = parser.parse_args()
    out = Path(args.outputs)
    runs = []
    for force in (0.0, args.force):
        config = LoadScenario(ScenarioPath("door_opening"))
        config.seed, config.door_opening_force = args.seed, force
        stem = out / f"door_resistance_{force:g}N"
        metrics = RunScenario(config, metrics_path=f"{stem}.json", log_path=f"{stem}.npz")
        runs.append((force, metrics, np.load(f"{stem}.npz")))

    print(f"{'door':>16s} {'success':>7s} {'angle deg':>9s} {'F_ext RMS x/y/z (N)':>21s} {'peak x/y/z (N)':>18s}")
    for force, m, _ in runs:
        rms, peak = m["rms_force_N"], m["peak_force_N"]
        label = "frictionless" if force == 0.0 else f"{force:g} N at handle"
        print(f"{label:>16s} {str(m['success']):>7s} {m['door_angle_deg']:9.1f} "
              f"{'/'.join(f'{rms[a]:.1f}' for a in 'xyz'):>21s} {'/'.join(f'{peak[a]:.1f}' for a in 'xyz'):>18s}")

    fig, axes = plt.subplots(2, 1, figsize=(8.0, 5.5), sharex=True)
    for force, m, log in runs:
        t = log["t"]
        manipulation = log["mode"][:, 0] > 0.5
        style = "--" if force == 0.0 else "-"
        label = "frictionless" if force == 0.0 else f"{force:g} N at the handle"
        wrench = np.where(manipulation[:, None], log["ee_wrench_estimated"][:, :3], np.nan)
        for axis, color in zip(range(3), ("tab:red", "tab:green", "tab:blue")):
            axes[0].plot(t, wrench[:, axis], style, color=color, lw=1.0,
                         label=f"{'xyz'[axis]}, {label}")
        axes[1].plot(t, door_angle_deg(log), style, color="k", lw=1.2, label=label)
    axes[0].set_ylabel("F_ext at the TCP, W (N)")
    axes[0].set_title(f"door_opening, seed {args.seed}: F_ext in Manipulation (Fig. 5a, last row)")
    axes[0].legend(ncol=2, fontsize=7)
    axes[1].set_ylabel("door angle (deg)")
    axes[1].set_xlabel("t (s)")
    axes[1].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    figure = out / "door_resistance.png"
    fig.savefig(figure, dpi=110)
    print(f"figure: {figure}")


if __name__ == "__main__":
    main()

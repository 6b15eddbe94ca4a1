"""Figures of a run, laid out as the paper's Fig. 4 and Fig. 5, from its signal log.

One PNG: the first column is Fig. 4 (Locomotion: ΔCP, τ_vir, q̇_des, end-effector position in the
world), each further column is Fig. 5 for one Manipulation phase (hand in the shoulder frame x_H^S,
end-effector position x_EE^W, the stiffness diagonal set by the tele-impedance interface, the
external force F_ext estimated at the end-effector). Time is the run's time in seconds; Locomotion
stretches are shaded in the Fig. 4 column (and named in its legend); the symbols are rendered with
matplotlib's mathtext, the legends sit beside the axes, and a caption under the figure says what
each quantity is.
"""

from pathlib import Path
import textwrap

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from moca_drake.analysis.metrics import PhaseSegments  # noqa: E402

_AXES = ("x", "y", "z")
_COLORS = ("tab:red", "tab:green", "tab:blue")
_SHADE = "0.90"


def _lines(ax, t, values, labels, ylabel):
    for i, label in enumerate(labels):
        ax.plot(t, values[:, i], color=_COLORS[i % 3], lw=1.0, label=label)
    ax.set_ylabel(ylabel)
    ax.grid(True, lw=0.3)
    # Beside the axes, not over the data.
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False, handlelength=1.2,
              borderaxespad=0.0)


def PlotRun(log: dict, metrics: dict, path: str | Path) -> Path:
    """Writes the figure to ``path`` (PNG, PDF or SVG) and returns it."""
    from matplotlib.patches import Patch

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    t = log["t"]
    segments = PhaseSegments(log)
    manipulation = [(k0, k1) for mode, k0, k1 in segments if mode == 1 and k1 > k0]
    names = {i: p["name"] for i, p in enumerate(metrics.get("phases", []))}
    manip_names = [names.get(i, f"Manipulation {j + 1}")
                   for j, i in enumerate(i for i, (mode, k0, k1) in enumerate(segments) if mode == 1 and k1 > k0)]
    ncols = 1 + len(manipulation)
    fig, axes = plt.subplots(4, ncols, figsize=(5.6 * ncols, 9.0), sharex="col", squeeze=False)
    title = f"{metrics.get('scenario', '')} ({metrics.get('controller', '')})"

    # Fig. 4: Locomotion (the virtual-torque chain is drawn where it drives the base).
    loco = log["mode"][:, 0] < 0.5
    col = axes[:, 0]
    _lines(col[0], t, np.where(loco[:, None], log["cop_displacement"], np.nan), ("$x$", "$y$"),
           r"$\Delta CP$ (m)")
    _lines(col[1], t, np.where(loco[:, None], log["virtual_torque"][:, :2], np.nan), ("$x$", "$y$"),
           r"$\tau_{vir}$ (N)")
    _lines(col[2], t, log["base_velocity_desired"][:, :2], ("$x$", "$y$"), r"$\dot{q}_{des}$ (m/s)")
    _lines(col[3], t, log["ee_pose"][:, :3], tuple(f"${a}$" for a in _AXES), r"$x_{EE}^{W}$ (m)")
    for mode, k0, k1 in segments:
        if mode == 0:
            for ax in col:
                ax.axvspan(t[k0], t[k1], color=_SHADE, zorder=0)
    handles, labels = col[0].get_legend_handles_labels()
    col[0].legend(handles + [Patch(color=_SHADE)], labels + ["Locomotion"], loc="upper left",
                  bbox_to_anchor=(1.01, 1.0), fontsize=8, frameon=False, handlelength=1.2, borderaxespad=0.0)
    col[0].set_title(f"Fig. 4, Locomotion: {title}", fontsize=9)
    col[3].set_xlabel("$t$ (s)")

    # Fig. 5: each Manipulation phase.
    for j, (k0, k1) in enumerate(manipulation):
        sl = slice(k0, k1 + 1)
        col = axes[:, j + 1]
        xyz = tuple(f"${a}$" for a in _AXES)
        _lines(col[0], t[sl], log["hand_in_shoulder"][sl], xyz, r"$x_{H}^{S}$ (m)")
        _lines(col[1], t[sl], log["ee_pose"][sl, :3], xyz, r"$x_{EE}^{W}$ (m)")
        _lines(col[2], t[sl], log["stiffness"][sl][:, [0, 7, 14]], ("$K_x$", "$K_y$", "$K_z$"), "$K$ (N/m)")
        _lines(col[3], t[sl], log["ee_wrench_estimated"][sl, :3], xyz, r"$F_{ext}$ (N)")
        col[0].set_title(f"Fig. 5, Manipulation: {manip_names[j]}", fontsize=9)
        col[3].set_xlabel("$t$ (s)")
    note = ("Grey: Locomotion stretches (ΔCP and τ_vir drawn only there). "
            r"$x_H^S$: the operator's hand in the shoulder frame; $x_{EE}^W$: the end-effector in the world; "
            r"$K$: the stiffness set by tele-impedance (diagonal, world axes); $F_{ext}$: the observer's "
            "estimate at the end-effector.")
    # Wrapped to the figure's width (about 16 characters of 7 pt per inch, the mathtext's markup
    # counted as characters: a margin), so that no column count cuts it.
    lines = textwrap.wrap(note, width=int(16 * fig.get_figwidth()))
    fig.text(0.01, 0.005, "\n".join(lines), fontsize=7, color="0.3", va="bottom")
    fig.tight_layout(rect=(0.0, 0.005 + 0.016 * len(lines), 1.0, 1.0))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path

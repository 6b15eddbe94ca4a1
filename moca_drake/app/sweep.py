"""Parameter sweeps: one scenario run per combination of seeds and settings, on Dask distributed.

``moca-drake sweep SCENARIO --seeds 0-9 [--set key=value[,value...] ...] [--address ADDR] --out DIR``
runs the scenario once per combination of the seeds and the values of every ``--set`` (their
Cartesian product), each run in a worker process, and writes ``DIR/results.csv`` (one row per run:
the settings varied, the seed, the outcome and the metrics) and ``DIR/summary.png``.

Why Dask distributed: a run is a CPU-bound Python process (the GIL allows one simulation per
process), and distributed's ``LocalCluster`` gives one single-threaded worker process per core on
this machine with the same code that, given a scheduler's address, submits to a cluster
(``dask scheduler`` and ``dask worker`` on the lab's machines, or dask-jobqueue on a batch system);
its futures report each run as it finishes (the progress bar) and a run that raises comes back as
an exception, which becomes the run's row. It installs from PyPI as pure-Python wheels. (Ray does
the same with a heavier runtime of its own.) The local cluster listens on 127.0.0.1 only, with no
dashboard.

``--set`` takes a scenario field (``controller``, ``duration``, ``planner_scale``,
``rotational_stiffness``, ``nullspace_compensation``, ``door_opening_force``) or any field of the
TeleoperationConfig by dotted path (``tele_impedance.max_stiffness``, ``admittance.mass``,
``operator.seed``: the scenario's ``settings``); values are read as YAML (``2000``, ``true``,
``[0.4, 0.4, 1.0]``), several separated by commas outside brackets, and checked as a scenario
file's are (moca_drake.app.scenario_config.ScenarioFromData) before anything runs.
"""

from dataclasses import dataclass
import itertools
import math
import os
from pathlib import Path
import re
import time
import traceback

import yaml

from moca_drake.errors import InputError
from moca_drake.app.scenario_config import LoadScenario, ReadScenarioData, ScenarioConfig, ScenarioFromData
from moca_drake.app.scenarios import RunScenario

#: The outcome of each scenario that the summary plots.
PRIMARY_METRIC = {
    "navigation": "goal_distance_m",
    "door_opening": "door_angle_deg",
    "wall_drilling": "holes",
    "valve_turning": "valve_angle_deg",
    "full_mission": "holes",
}
#: Metrics written to results.csv beside the primary one, when a run has them.
COLUMNS = ("success", "tasks_completed", "sim_time_s", "realtime_factor", "max_torque_ratio", "reflex_tripped",
           "goal_distance_m", "path_error_rms_m", "door_angle_deg", "door_pull_force_N", "holes", "tool_weight_N",
           "valve_angle_deg", "base_travel_m", "mode_switches", "platform_contact_s", "platform_contact_force_max_N")
AXES = ("x", "y", "z")


@dataclass
class SweepRun:
    index: int
    seed: int
    settings: dict  # the --set values of this run, by key


def ParseSeeds(text: str) -> list[int]:
    """``0-9``, ``0,3,5``, ``4`` or a mix (``0-2,7``); InputError for anything else."""
    seeds = []
    for part in text.split(","):
        part = part.strip()
        m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
        if not m or (m.group(2) is not None and int(m.group(2)) < int(m.group(1))):
            raise InputError(f"--seeds {text}: give seeds as 0-9, 0,3,5 or 4 (integers, 0 or more).")
        lo, hi = int(m.group(1)), int(m.group(2) if m.group(2) is not None else m.group(1))
        seeds += [s for s in range(lo, hi + 1) if s not in seeds]
    return seeds


def _split_values(text: str) -> list[str]:
    """Comma-separated values, commas inside brackets kept (a list is one value)."""
    values, depth, current = [], 0, ""
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        if ch == "," and depth == 0:
            values.append(current)
            current = ""
        else:
            current += ch
    values.append(current)
    return [v.strip() for v in values if v.strip()]


def ParseSets(items: list[str]) -> dict[str, list]:
    """``key=value[,value...]`` strings to {key: [values]} (values read as YAML)."""
    sets = {}
    for item in items or []:
        key, sep, text = item.partition("=")
        key = key.strip()
        if not sep or not key or not text.strip():
            raise InputError(f"--set {item}: give key=value (for example tele_impedance.max_stiffness=2000).")
        if key in sets:
            raise InputError(f"--set {key} is given twice; give its values once, separated by commas.")
        try:
            sets[key] = [yaml.safe_load(v) for v in _split_values(text)]
        except yaml.YAMLError as e:
            raise InputError(f"--set {item}: the value is not valid YAML ({e}).") from None
    return sets


def _scenario_data(scenario_path: Path, seed: int, settings: dict) -> dict:
    """The scenario's fields with this run's seed and settings applied (scenario fields replaced,
    TeleoperationConfig paths added to ``settings``)."""

    data = ReadScenarioData(scenario_path)
    data["seed"] = seed
    data["settings"] = dict(data.get("settings") or {})
    for key, value in settings.items():
        if key in ScenarioConfig.__dataclass_fields__ and key not in ("name", "settings"):
            data[key] = value
        else:
            data["settings"][key] = value
    return data


def _config(scenario_path: Path, seed: int, settings: dict):
    shown = " ".join(f"--set {k}={v}" for k, v in settings.items())
    return ScenarioFromData(_scenario_data(scenario_path, seed, settings), scenario_path.stem,
                            f"{scenario_path}" + (f" with {shown}" if shown else ""))


def PlanSweep(scenario_path: Path, seeds: list[int], sets: dict[str, list]) -> list[SweepRun]:
    """Every combination of ``sets``' values and the seeds, each checked as a scenario file is
    (InputError names the setting) before anything runs."""
    if "seed" in sets:
        raise InputError("--set seed: give the seeds with --seeds.")
    keys = list(sets)
    runs = []
    for values in itertools.product(*(sets[k] for k in keys)):
        settings = dict(zip(keys, values))
        for seed in seeds:
            _config(scenario_path, seed, settings)  # raises on a bad value
            runs.append(SweepRun(len(runs), seed, settings))
    return runs


def RunOne(scenario_path: str, seed: int, settings: dict) -> dict:
    """One run of the sweep (in a worker): its metrics, or its error."""

    start = time.perf_counter()
    try:
        metrics = RunScenario(_config(Path(scenario_path), seed, settings))
        return {"metrics": metrics, "wall_s": time.perf_counter() - start}
    except Exception as e:  # noqa: BLE001 - a failed run is a row of the results, not a crashed sweep
        return {"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc(),
                "wall_s": time.perf_counter() - start}


def _row(run: SweepRun, result: dict, scenario: str) -> dict:
    row = {"run": run.index, "seed": run.seed, **{k: _cell(v) for k, v in run.settings.items()}}
    metrics = result.get("metrics") or {}
    row["error"] = result.get("error", "")
    row["wall_s"] = round(result.get("wall_s", math.nan), 2)
    primary = PRIMARY_METRIC.get(metrics.get("scene", scenario))
    for key in COLUMNS + ((primary,) if primary and primary not in COLUMNS else ()):
        row[key] = _cell(metrics.get(key, ""))
    for group in ("peak_force_N", "rms_force_N", "stiffness_median_N_per_m"):
        value = metrics.get(group) or {}
        for a in AXES:
            row[f"{group}.{a}"] = _cell(value.get(a, ""))
    return row


def _cell(value):
    if isinstance(value, (list, tuple, dict)):
        return yaml.safe_dump(value, default_flow_style=True).strip()
    return value


def _local_cluster(workers: int):
    from distributed import LocalCluster

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                        dashboard_address=None, silence_logs=40)


def RunSweep(scenario_path: Path, runs: list[SweepRun], out: Path, address: str | None = None,
             workers: int | None = None, progress: bool = True) -> list[dict]:
    """Runs ``runs`` on Dask (a local cluster of ``workers`` processes, default one per core, or
    the scheduler at ``address``), writes ``out/results.csv`` and ``out/summary.png``; returns the
    rows in run order."""
    import csv

    from distributed import Client, as_completed
    from tqdm import tqdm

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    cluster = None
    if address is None:
        cluster = _local_cluster(workers or max(1, os.cpu_count() or 1))
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout="10s")
        except (OSError, TimeoutError) as e:
            raise InputError(f"--address {address}: no Dask scheduler answers there ({e}).") from None
    rows = {}
    try:
        # The workers read the scenario file themselves: by its absolute path (a cluster's machines
        # need the project at the same path).
        futures = {client.submit(RunOne, str(Path(scenario_path).resolve()), run.seed, run.settings, pure=False): run
                   for run in runs}
        bar = tqdm(total=len(runs), unit="run", disable=None if progress else True, desc=f"sweep {scenario_path.stem}")
        for future in as_completed(futures):
            run = futures[future]
            try:
                result = future.result()
            except Exception as e:  # noqa: BLE001 - a worker that died: the run's row says so
                result = {"error": f"{type(e).__name__}: {e}"}
            rows[run.index] = _row(run, result, scenario_path.stem)
            bar.update(1)
        bar.close()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    ordered = [rows[i] for i in sorted(rows)]
    columns = list(dict.fromkeys(k for row in ordered for k in row))
    with (out / "results.csv").open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows(ordered)
    SummaryFigure(ordered, scenario_path.stem, list(runs[0].settings) if runs else [], out / "summary.png",
                  criteria=LoadScenario(scenario_path).success)
    return ordered


def SummaryFigure(rows: list[dict], scenario: str, keys: list[str], path: Path, criteria: dict | None = None) -> None:
    """The scenario's primary metric and the real-time factor per run, grouped by the settings
    varied (one group per combination), each run a point labelled with its seed, blue if it met the
    scenario's criteria, orange if not, failed runs counted; the primary metric's bound in the
    scenario's criteria (``criteria``: its ``success`` mapping) and real time drawn as lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    metric = PRIMARY_METRIC.get(scenario, "success")
    criteria = criteria or {}
    bounds = {name: (kind, criteria[kind][name]) for kind in ("min", "max") for name in (criteria.get(kind) or {})}
    bounds["realtime_factor"] = ("real time", 1.0)
    keys = [k for k in keys if len({str(r.get(k)) for r in rows}) > 1]  # label by what varies
    groups = list(dict.fromkeys(tuple(str(r.get(k)) for k in keys) for r in rows))
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
    for ax, name in zip(axes, (metric, "realtime_factor")):
        for g, group in enumerate(groups):
            members = [r for r in rows if tuple(str(r.get(k)) for k in keys) == group]
            ok = [r for r in members if not r["error"] and isinstance(r.get(name), (int, float, bool))]
            y = np.array([float(r[name]) for r in ok])
            x = g + np.linspace(-0.15, 0.15, len(y)) if len(y) > 1 else np.full(len(y), float(g))
            for xi, yi, r in zip(x, y, ok):
                ax.plot(xi, yi, "o", color="tab:blue" if r.get("success") else "tab:orange", ms=5)
                ax.annotate(str(r["seed"]), (xi, yi), xytext=(0, 4), textcoords="offset points", ha="center",
                            fontsize=6, color="0.35")
            failed = len(members) - len(ok)
            if failed:
                ax.annotate(f"{failed} failed", (g, 0), xycoords=("data", "axes fraction"), ha="center",
                            va="bottom", color="tab:red", fontsize=8)
        if name in bounds:
            kind, value = bounds[name]
            ax.axhline(float(value), color="0.4", lw=0.8, ls="--")
            ax.annotate(f"{kind} {value}" if kind != "real time" else kind, (1.0, float(value)),
                        xycoords=("axes fraction", "data"), xytext=(-2, 2), textcoords="offset points",
                        ha="right", va="bottom", fontsize=7, color="0.4")
        ax.set_xticks(range(len(groups)))
        ax.set_xticklabels([", ".join(f"{k}={v}" for k, v in zip(keys, group)) or "seeds" for group in groups],
                           fontsize=7, rotation=15)
        ax.set_xlim(-0.5, len(groups) - 0.5)
        ax.set_ylabel(name)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{scenario}: {len(rows)} runs, labelled by seed (blue: criteria met, orange: not met)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)

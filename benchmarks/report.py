"""The benchmark tables of README.md and docs/speed.md, generated from the benchmarks' JSON.

    python benchmarks/report.py AFTER_DIR [--before BEFORE_DIR] [--table scenarios|ticks|plant|all]
    python benchmarks/report.py RUN_DIR --processes [MORE_RUN_DIRS ...]   (archived runs of the removed
        two-process split, benchmarks/results/2026-12-18)

Each folder holds the JSON the benchmarks printed, one file per script: scenarios.json,
plant_step.json, controller_tick.json, human_interface.json (missing files leave their rows
out). With ``--before``, the same scripts' output for an earlier release, measured in the same
session, is set beside it; ``--paired AFTER BEFORE`` adds, for the scenarios, the ratio of the
two releases' real-time factors when both ran at the same time (one per core), which the
machine's drift from minute to minute does not bias. Prints Markdown.
"""

import argparse
import json
from pathlib import Path

SCENARIO_ORDER = ("navigation", "door_opening", "wall_drilling", "valve_turning", "full_mission")
SCENE_ORDER = ("empty", "navigation", "door_opening", "wall_drilling", "valve_turning", "full_mission")


def _load(folder: Path | None, name: str) -> dict | None:
    if folder is None:
        return None
    path = folder / f"{name}.json"
    return json.loads(path.read_text()) if path.is_file() else None


def _fmt(value, digits=2) -> str:
    return "n/a" if value is None else (f"{value:.{digits}f}" if isinstance(value, float) else str(value))


def scenarios_table(after: dict, before: dict | None, paired: tuple | None = None, paired2: tuple | None = None) -> str:
    head = "| scenario | real-time factor | plant-only factor | loop step / plant-only step |"
    rule = "|---|---|---|---|"
    if before is not None:
        head = ("| scenario | real-time factor, before | after | plant-only factor, before | after "
                "| loop step / plant-only step, before | after |")
        rule = "|---|---|---|---|---|---|---|"
        if paired is not None:
            head += " speed-up, side by side |" if paired2 is None else " speed-up, side by side (cores swapped) |"
            rule += "---|"
    rows = [head, rule]
    for name in SCENARIO_ORDER:
        a = after.get(name)
        if not isinstance(a, dict):
            continue
        if before is not None:
            b = before.get(name, {})
            row = (f"| {name} | {_fmt(b.get('realtime_factor'))} | **{_fmt(a['realtime_factor'])}** "
                   f"| {_fmt(b.get('plant_only_realtime_factor'))} | {_fmt(a['plant_only_realtime_factor'])} "
                   f"| {_fmt(b.get('loop_over_plant_only'))} | {_fmt(a['loop_over_plant_only'])} |")
            if paired is not None:
                ratios = []
                for pair in (paired, paired2):
                    if pair is None:
                        continue
                    pa, pb = pair[0].get(name, {}), pair[1].get(name, {})
                    ratios.append(f"{_fmt(pa['realtime_factor'] / pb['realtime_factor'] if pa and pb else None)}x")
                row += f" {' / '.join(ratios)} |"
            rows.append(row)
        else:
            rows.append(f"| {name} | **{_fmt(a['realtime_factor'])}** | {_fmt(a['plant_only_realtime_factor'])} "
                        f"| {_fmt(a['loop_over_plant_only'])} |")
    return "\n".join(rows)


def _counts(scene: dict) -> str:
    parts = [f"{scene[k]} {label}" for k, label in (("pd_actuators", "PD"), ("couplers", "coupler"),
                                                     ("grasps", "grasp"), ("joint_limits", "limit"),
                                                     ("contact_pairs", "contact")) if scene.get(k)]
    return ", ".join(parts) or "none"


def plant_table(after: dict, before: dict | None, paired: tuple | None = None) -> str:
    rows = ["| scene (arm held, no controller) | step before (µs) | SAP problem before | step after (µs) "
            "| SAP problem after |" + (" speed-up, side by side |" if paired else ""),
            "|---|---|---|---|---|" + ("---|" if paired else "")]
    for name in SCENE_ORDER:
        a = after["scenes"].get(name)
        b = (before or {}).get("scenes", {}).get(name)
        if a is None:
            continue
        row = (f"| {name} | {_fmt(b['step_us_median'], 0) if b else 'n/a'} | {_counts(b) if b else 'n/a'} "
               f"| **{_fmt(a['step_us_median'], 0)}** | {_counts(a)} |")
        if paired:
            pa, pb = paired[0]["scenes"].get(name), paired[1]["scenes"].get(name)
            row += f" {_fmt(pb['step_us_median'] / pa['step_us_median']) if pa and pb else 'n/a'}x |"
        rows.append(row)
    return "\n".join(rows)


def ticks_table(tick: dict | None, human: dict | None, plant: dict | None,
                tick_before: dict | None, human_before: dict | None, plant_before: dict | None,
                paired: dict | None = None) -> str:
    """``paired``: {name: (after, before)} of the same scripts run side by side, for a ratio column."""
    rows = ["| per tick or frame (median) | before | after | goal | reference, same run |"
            + (" speed-up, side by side |" if paired else ""), "|---|---|---|---|---|" + ("---|" if paired else "")]

    def ratio(name, *keys):
        if not paired or name not in paired or None in paired[name]:
            return ""
        a, b = paired[name]
        for k in keys:
            a, b = a.get(k, {}), b.get(k, {})
        return f" {_fmt(b / a) if isinstance(a, float) and isinstance(b, float) and a else 'n/a'}x |"

    def get(d, *keys):
        for k in keys:
            if d is None or k not in d:
                return None
            d = d[k]
        return d

    if plant is not None:
        rows.append(f"| plant step, `full_mission` scene, arm held (`plant_step.py`) "
                    f"| {_fmt(get(plant_before, 'scenes', 'full_mission', 'step_us_median'), 0)} µs "
                    f"| **{_fmt(get(plant, 'scenes', 'full_mission', 'step_us_median'), 0)} µs** "
                    f"| {_fmt(plant.get('goal_full_mission_us'), 0)} µs "
                    f"| `empty` scene {_fmt(get(plant, 'scenes', 'empty', 'step_us_median'), 0)} µs |"
                    + ratio("plant_step", "scenes", "full_mission", "step_us_median"))
    if tick is not None:
        idc = tick.get("drake_idc_loop_us_median")
        for mode, label in (("locomotion", "Locomotion"), ("manipulation", "Manipulation, moving target")):
            key = f"robot_side_{mode}_us_median"
            rows.append(f"| robot side per 1 ms tick, {label} (`controller_tick.py`) "
                        f"| {_fmt(get(tick_before, key), 0)} µs | **{_fmt(tick.get(key), 0)} µs** "
                        f"| {_fmt(tick.get('robot_side_goal_us'), 0)} µs "
                        f"| Drake's C++ InverseDynamicsController in the same harness {_fmt(idc, 0)} µs "
                        f"({_fmt(tick.get(f'robot_side_{mode}_over_drake_idc'), 1)}x) |" + ratio("controller_tick", key))
    if human is not None:
        rows.append(f"| human interface per 80 Hz frame, synthetic operator included (`human_interface.py`) "
                    f"| {_fmt(get(human_before, 'total_us_median'), 0)} µs | **{_fmt(human.get('total_us_median'), 0)} µs** "
                    f"| {_fmt(human.get('goal_us'), 0)} µs | the 12 500 µs frame; operator reaching "
                    f"{_fmt(human.get('operator_reaching_us_median'), 0)} µs of it |"
                    + ratio("human_interface", "total_us_median"))
    return "\n".join(rows)


def processes_table(runs: list[dict], names: list[str]) -> str:
    """The scenarios benchmark with ``--processes both``: the first run's real-time factors, its
    plant-only factor and loop / plant-only ratios with the robot in the loop's process and in its
    own, and the speed-up of the second in every run given (``names``: the runs' folders)."""
    head = ("| scenario | real-time factor, 1 process | 2 processes | plant-only factor | loop / plant-only "
            "step, 1 process | 2 processes | speed-up" + (", " + " / ".join(names) if len(runs) > 1 else "") + " |")
    rows = [head, "|---|---|---|---|---|---|---|"]
    for name in SCENARIO_ORDER:
        a = runs[0].get(name)
        if not isinstance(a, dict) or "two_processes" not in a:
            continue
        two = a["two_processes"]
        speedups = " / ".join(f"{_fmt(r[name]['speedup_two_processes'])}x" if isinstance(r.get(name), dict)
                              and "speedup_two_processes" in r[name] else "n/a" for r in runs)
        rows.append(f"| {name} | {_fmt(a['realtime_factor'])} | {_fmt(two['realtime_factor'])} "
                    f"| {_fmt(a['plant_only_realtime_factor'])} | {_fmt(a['loop_over_plant_only'])} "
                    f"| {_fmt(two['loop_over_plant_only'])} | {speedups} |")
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("after", type=Path)
    parser.add_argument("--before", type=Path, default=None)
    parser.add_argument("--table", choices=("scenarios", "ticks", "plant", "all"), default="all")
    parser.add_argument("--paired", type=Path, nargs=2, default=None, metavar=("AFTER", "BEFORE"),
                        help="folders of the scenarios benchmark of both releases run at the same time, one "
                             "per core: adds their ratio of real-time factors (free of the machine's drift)")
    parser.add_argument("--paired-again", type=Path, nargs=2, default=None, metavar=("AFTER", "BEFORE"),
                        help="a second side-by-side run of the scenarios benchmark (the cores swapped), shown "
                             "beside the first")
    parser.add_argument("--processes", type=Path, nargs="*", default=None, metavar="DIR",
                        help="only the one-process / two-process table of these runs of the scenarios benchmark "
                             "(AFTER first)")
    args = parser.parse_args()
    if args.processes is not None:
        folders = [args.after, *args.processes]
        print(processes_table([_load(folder, "scenarios") for folder in folders], [f.name for f in folders]))
        return
    out = []
    if args.table in ("scenarios", "all") and _load(args.after, "scenarios"):
        paired = (_load(args.paired[0], "scenarios"), _load(args.paired[1], "scenarios")) if args.paired else None
        again = (_load(args.paired_again[0], "scenarios"), _load(args.paired_again[1], "scenarios")) \
            if args.paired_again else None
        out.append(scenarios_table(_load(args.after, "scenarios"), _load(args.before, "scenarios"), paired, again))
    plant_a, plant_b = _load(args.after, "plant_step"), _load(args.before, "plant_step")
    pairs = ({name: (_load(args.paired[0], name), _load(args.paired[1], name))
              for name in ("plant_step", "controller_tick", "human_interface")} if args.paired else None)
    if args.table in ("plant", "all") and plant_a:
        out.append(plant_table(plant_a, plant_b, pairs["plant_step"] if pairs else None))
    if args.table in ("ticks", "all"):
        out.append(ticks_table(_load(args.after, "controller_tick"), _load(args.after, "human_interface"), plant_a,
                               _load(args.before, "controller_tick"), _load(args.before, "human_interface"), plant_b,
                               pairs))
    print("\n\n".join(out))


if __name__ == "__main__":
    main()

"""moca-drake: run MOCA-Drake's simulations from the command line."""

import argparse
import json
import sys

from moca_drake.models import SCENES

#: What `moca-drake run` can run today, with a one-line description.
RUNNABLE = {
    "locomotion": "Locomotion mode: scripted virtual torques (a leaning operator's) drive the base "
    "through the admittance (Eq. 5) while the arm holds its pose under Cartesian impedance",
}


def _cmd_list(args) -> int:
    from moca_drake.scenarios import ScenarioNames

    print("Runnable (moca-drake run NAME):")
    for name, text in RUNNABLE.items():
        print(f"  {name:14s} {text}")
    for name in ScenarioNames():
        print(f"  {name:14s} scenario examples/scenarios/{name}.yaml (synthetic operator in the loop)")
    print("Scenes (models/scenes/NAME.dmd.yaml):")
    for name in SCENES:
        print(f"  {name}")
    return 0


def _cmd_run(args) -> int:
    if args.name == "locomotion":
        from moca_drake.demo_locomotion import run_locomotion

        result = run_locomotion(duration=args.duration if args.duration is not None else 12.0, html=args.html)
        print(json.dumps({"scenario": "locomotion", **result.as_dict()}, indent=2))
        return 0
    from moca_drake.scenarios import LoadScenario, RunScenario, ScenarioNames, ScenarioPath

    if args.name in ScenarioNames():
        config = LoadScenario(ScenarioPath(args.name))
        if args.controller is not None:
            config.controller = args.controller
        if args.seed is not None:
            config.seed = args.seed
        metrics = RunScenario(config, html=args.html, duration=args.duration, metrics_path=args.metrics)
        print(json.dumps(metrics, indent=2))
        return 0
    print(f"moca-drake: unknown name {args.name!r}; `moca-drake list` shows what can run.", file=sys.stderr)
    return 2


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="moca-drake", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p_list = sub.add_parser("list", help="list what can be run, and the scenes")
    p_list.set_defaults(func=_cmd_list)
    p_run = sub.add_parser("run", help="run a simulation")
    p_run.add_argument("name", help="what to run (see `moca-drake list`)")
    p_run.add_argument("--duration", type=float, default=None, help="simulated time in s")
    p_run.add_argument("--html", default=None, help="write the Meshcat playback to this HTML file")
    p_run.add_argument("--controller", choices=("coupled", "decoupled"), default=None,
                       help="the Manipulation-mode controller (scenarios)")
    p_run.add_argument("--seed", type=int, default=None, help="the synthetic operator's seed (scenarios)")
    p_run.add_argument("--metrics", default=None, help="write the metrics JSON to this file (scenarios)")
    p_run.set_defaults(func=_cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())

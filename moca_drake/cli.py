"""moca-drake: run MOCA-Drake's simulations from the command line."""

import argparse
import json
import sys

from moca_drake.models import SCENES

#: What `moca-drake run` can run today, with a one-line description.
RUNNABLE = {
    "base_drive": "the base drives a short path through the navigation course while the arm holds "
    "q_ready under joint impedance and gravity compensation",
}


def _cmd_list(args) -> int:
    print("Runnable (moca-drake run NAME):")
    for name, text in RUNNABLE.items():
        print(f"  {name:14s} {text}")
    print("Scenes (models/scenes/NAME.dmd.yaml):")
    for name in SCENES:
        print(f"  {name}")
    return 0


def _cmd_run(args) -> int:
    if args.name == "base_drive":
        from moca_drake.demo_base_drive import run_base_drive

        result = run_base_drive(duration=args.duration if args.duration is not None else 10.0, html=args.html)
        summary = {
            "scenario": "base_drive",
            "sim_time_s": round(result.sim_time_s, 3),
            "wall_time_s": round(result.wall_time_s, 3),
            "realtime_factor": round(result.realtime_factor, 2),
            "base_pose_final": [round(v, 4) for v in result.base_pose_final],
            "base_pose_commanded_final": [round(v, 4) for v in result.base_pose_commanded_final],
            "base_speed_max_m_s": round(result.base_speed_max, 4),
            "arm_joint_deviation_max_rad": round(result.arm_joint_deviation_max_rad, 5),
            "tcp_deviation_in_base_max_m": round(result.tcp_deviation_in_base_max_m, 5),
            "html": result.html,
        }
        print(json.dumps(summary, indent=2))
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
    p_run.set_defaults(func=_cmd_run)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
    return args.func(args)


if __name__ == "__main__":
    sys.exit(main())

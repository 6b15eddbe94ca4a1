"""moca-drake: run MOCA-Drake's simulations from the command line.

Each command imports what it needs when it runs (``--help``, ``list`` and a bad option answer in
a fraction of a second, without loading Drake and numba); `run` and `lcm-sim` are
moca_drake.app.cli_run's.
"""

import argparse
import difflib
import math
import os
from pathlib import Path
import re
import sys

from moca_drake.app.cli_run import _cmd_lcm_sim, _cmd_run, _scenario_file
from moca_drake.app.kernels import CompileMissing
from moca_drake import json_out
from moca_drake.devices.operator_grammar import OPERATOR_GRAMMAR
from moca_drake.errors import InputError
from moca_drake.plant.models import SCENES

#: What `moca-drake run` can run today, with a one-line description.
RUNNABLE = {
    "locomotion": "Locomotion mode: scripted virtual torques (a leaning operator's) drive the base "
    "through the admittance (Eq. 5) while the arm holds its pose under Cartesian impedance",
}


def _cmd_list(args) -> int:
    from moca_drake.app.scenario_config import ScenarioNames

    print("Runnable (moca-drake run NAME):")
    for name, text in RUNNABLE.items():
        print(f"  {name:14s} {text}")
    for name in ScenarioNames():
        print(f"  {name:14s} scenario examples/scenarios/{name}.yaml (synthetic operator in the loop)")
    print("Scenes (models/scenes/NAME.dmd.yaml):")
    for name in SCENES:
        print(f"  {name}")
    return 0


def _cmd_compile(args) -> int:
    """`compile`: the kernels numba's cache lacks, compiled now on every core (moca_drake.app.kernels)."""
    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs {args.jobs}: must be 1 or more.")
    CompileMissing(quiet=False, jobs=args.jobs, command=True)
    return 0


def _cmd_claims(args) -> int:
    from pathlib import Path

    from moca_drake.analysis.claims import RUNS, ClaimsTable, LoadRuns
    from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
    from moca_drake.app.scenarios import RunScenario

    folder = Path(args.dir)
    if not args.run and not folder.is_dir():
        raise InputError(f"--dir {args.dir}: no such folder (`moca-drake claims --run --dir {args.dir}` makes the runs).")
    if args.run:
        CompileMissing(quiet=False)
    for name, (scenario, controller, compensation) in RUNS.items():
        path = folder / f"{name}.json"
        if args.run and (args.rerun or not path.is_file()):
            print(f"running {name} ...", file=sys.stderr, flush=True)
            config = LoadScenario(ScenarioPath(scenario))
            config.controller = controller
            config.nullspace_compensation = compensation
            RunScenario(config, metrics_path=path)
    runs = LoadRuns(folder)
    missing = [name for name in RUNS if name not in runs]
    if missing:
        print(f"moca-drake claims: no metrics for {', '.join(missing)} in {folder}; `moca-drake claims --run` "
              "runs them (about 7 minutes). The table marks those rows \"not run\".", file=sys.stderr)
    print(ClaimsTable(runs))
    return 1 if missing else 0


def _cmd_sweep(args) -> int:
    """One run per combination of seeds and --set values on Dask (moca_drake.app.sweep); results.csv and
    summary.png in --out. Exit 0 when every run succeeded, 1 when one failed or did not meet its
    criteria."""
    from moca_drake.app.sweep import ParseSeeds, ParseSets, PlanSweep, RunSweep

    path = _scenario_file(args.name)
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers {args.workers}: must be 1 or more.")
    runs = PlanSweep(path, ParseSeeds(args.seeds), ParseSets(args.set))
    if args.address is None:
        CompileMissing(args.quiet)  # once here, not in every local worker at the same time
    where = f"the Dask scheduler at {args.address}" if args.address else \
        f"{args.workers or os.cpu_count()} local worker processes"
    print(f"sweep {path.stem}: {len(runs)} runs on {where}", file=sys.stderr, flush=True)
    rows = RunSweep(path, runs, Path(args.out), address=args.address, workers=args.workers, progress=not args.quiet)
    failed = [r for r in rows if r["error"]]
    unmet = [r for r in rows if not r["error"] and r.get("success") is not True]
    print(f"{len(rows)} runs: {len(rows) - len(failed) - len(unmet)} met their criteria, {len(unmet)} did not, "
          f"{len(failed)} failed; {Path(args.out) / 'results.csv'}, {Path(args.out) / 'summary.png'}")
    for r in failed:
        print(f"  run {r['run']} (seed {r['seed']}): {r['error']}")
    return 0 if not failed and not unmet else 1


def _cmd_trigno_record(args) -> int:
    """Records an MVC trial (or any EMG) from a Trigno SDK server into the EMG CSV format."""
    from moca_drake.devices.trigno import RecordTrigno, TrignoConfig

    if not (math.isfinite(args.duration) and 1.0 <= args.duration <= 600.0):
        raise InputError(f"--duration {args.duration}: give 1 to 600 s (an MVC trial needs at least 1 s).")
    config = TrignoConfig.Parse(args.server)
    n, rate = RecordTrigno(config, args.duration, args.out)
    print(f"{n} samples of channels {config.channels[0]} (biceps) and {config.channels[1]} (triceps) at "
          f"{rate:.3f} Hz (the server's rate) to {args.out}")
    return 0


def _cmd_landmarks(args) -> int:
    """`landmarks`: a video's MediaPipe landmarks into an NPZ that `--operator landmarks:FILE`
    replays without MediaPipe (moca_drake.devices.camera.landmark_frames.SaveLandmarks)."""
    import numpy as np

    from moca_drake.devices.camera.mediapipe_pose import ReadVideoWithProgress, RequireMediaPipe
    from moca_drake.devices.camera.landmark_frames import SaveLandmarks

    out = Path(args.out)
    if out.suffix != ".npz":
        raise InputError(f"--out {args.out}: a landmark file is an .npz.")
    if not out.parent.is_dir():
        raise InputError(f"--out {args.out}: no such folder {out.parent}.")
    if not Path(args.video).is_file():
        raise InputError(f"{args.video}: no such video file.")
    RequireMediaPipe()
    frames = ReadVideoWithProgress(args.video, quiet=args.quiet)
    seen, upper = frames.seen(), frames.seen(True)
    if not np.any(upper):
        raise InputError(f"{args.video}: no person found in any of its {frames.num_frames} frames (MediaPipe Pose saw "
                         "nobody with the shoulders and arms in view): no landmark file written.")
    SaveLandmarks(out, frames)
    print(f"{out}: {frames.num_frames} frames over {frames.times_s[-1]:.2f} s; the whole person seen in "
          f"{int(seen.sum())}, the upper body only in {int((upper & ~seen).sum())}, nobody in "
          f"{int((~upper).sum())}" + ("" if np.any(seen) else " (upper body only: Locomotion disabled when it "
                                                              "drives the robot)"))
    return 0


def _cmd_faults(args) -> int:
    """Runs the fault matrix through the loop and prints it (moca_drake.app.faults): the operator's
    poses corrupted in each mode, then (unless ``--no-inputs``) damaged MVNX and EMG files and the
    MVN stream's faults; exit 1 if a case broke a bound or a file that should be refused was not."""
    import tempfile

    from moca_drake.app.faults import FaultCases, FaultTable, RunFaultCases, Violations
    from moca_drake.app.input_faults import InputFaultCases, InputFaultTable, InputViolations, RunInputFaultCases
    from moca_drake.app.stream_faults import RunStreamFaultCases, StreamFaultCases, StreamFaultTable

    cases = [c for c in FaultCases() if not args.mode or c.mode == args.mode]
    CompileMissing(quiet=False)
    inputs = InputFaultCases() if args.inputs and args.mode in (None, "locomotion") else []
    streams = StreamFaultCases() if inputs else []
    print(f"running {len(cases) + len(inputs) + len(streams)} cases ...", file=sys.stderr, flush=True)
    results = RunFaultCases(cases)
    print("Operator's poses corrupted in the loop:\n")
    print(FaultTable(results))
    input_results = []
    if inputs:
        with tempfile.TemporaryDirectory(prefix="moca_faults_") as directory:
            input_results = RunInputFaultCases(inputs, directory)
        print("\nDamaged recordings (`--operator mvnx:FILE,emg:FILE`, the navigation scene):\n")
        print(InputFaultTable(input_results))
    stream_results = RunStreamFaultCases(streams) if streams else []
    if streams:
        print("\nThe MVN stream (`--operator stream:PORT`, a sender on loopback, the navigation scene, 3 s in real time):\n")
        print(StreamFaultTable(stream_results))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json_out.dumps({"poses": results, "inputs": input_results, "stream": stream_results},
                                              indent=2))
    broken = [r for r in results + stream_results if Violations(r)] + [r for r in input_results if InputViolations(r)]
    return 1 if broken else 0


class _Parser(argparse.ArgumentParser):
    """argparse, its errors on one line (exit 2) with where to find the options, not the usage block;
    a misspelled choice or option gets the nearest ones (difflib); no command lists the commands."""

    def error(self, message):
        hint = ""
        choice = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)", message)
        if choice:
            near = difflib.get_close_matches(choice.group(1), re.findall(r"'([^']*)'", choice.group(2)), n=1)
            hint = f" (did you mean {near[0]}?)" if near else ""
        if "required: command" in message:
            commands = next(a for a in self._actions if isinstance(a, argparse._SubParsersAction))
            listing = "; ".join(f"{c.dest}: {c.help}" for c in commands._choices_actions)
            self.exit(2, f"{self.prog}: a command is needed: {listing} (`{self.prog} COMMAND --help` for its "
                         "options)\n")
        self.exit(2, f"{self.prog}: {message}{hint} (`{self.prog} --help` lists the options)\n")

    def unrecognized(self, extras) -> None:
        """Options this (sub)command does not take: named with the nearest it does take."""
        options = [o for a in self._actions for o in a.option_strings]
        hints = []
        for extra in extras:
            near = difflib.get_close_matches(extra.split("=")[0], options, n=1) if extra.startswith("-") else []
            if near:
                hints.append(f"{extra}: did you mean {near[0]}?")
        hint = f" ({'; '.join(hints)})" if hints else ""
        self.exit(2, f"{self.prog}: unrecognized arguments: {' '.join(extras)}{hint} (`{self.prog} --help` lists "
                     "the options)\n")


def make_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="moca-drake", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"moca-drake {_version()}")
    sub = parser.add_subparsers(dest="command", required=True)
    p_list = sub.add_parser("list", help="list what can be run, and the scenes")
    p_list.set_defaults(func=_cmd_list)
    p_run = sub.add_parser("run", help="run a simulation")
    p_run.add_argument("name", help="what to run: a name from `moca-drake list`, or a scenario's .yaml file")
    p_run.add_argument("--duration", type=float, default=None,
                       help="simulated time in s at most (default: the scenario's own duration, 12 s for the "
                            "locomotion demo; a scenario ends earlier once its operator's tasks are done, a "
                            "recording 1 s after its last frame)")
    p_run.add_argument("--html", default=None, help="write the Meshcat playback to this HTML file")
    p_run.add_argument("--controller", choices=("coupled", "decoupled"), default=None,
                       help="the Manipulation-mode controller (scenarios)")
    p_run.add_argument("--seed", type=int, default=None, help="the synthetic operator's seed (scenarios)")
    p_run.add_argument("--nullspace-compensation", action="store_true",
                       help="the whole-body controller's null-space compensation, beyond the paper's law (scenarios)")
    p_run.add_argument("--robot", choices=("sim", "lcm"), default="sim",
                       help="sim (default): the simulated MOCA in this process; lcm: the controllers only, the robot "
                            "(real, or `moca-drake lcm-sim SCENE`) over LCM (scenarios)")
    p_run.add_argument("--lcm-url", default=None, help="with --robot lcm: the LCM URL (default udpm://239.255.76.67:7667?ttl=0, "
                                                     "this machine only)")
    p_run.add_argument("--overlay", default=None, metavar="PARTS",
                       help="what is drawn beside the robot in the playback and the live view: all (default), none, or "
                            "some of operator,support,virtual_torque,stiffness,mode (scenarios)")
    p_run.add_argument("--door-force", type=float, default=None, metavar="N",
                       help="the force a door needs at its handle to keep opening, in N (default 22.2, the ADA's most "
                            "for an interior door; 0: a frictionless hinge) (scenarios)")
    p_run.add_argument("--operator", default="synthetic", metavar="OPERATOR",
                       help=f"who drives MOCA (scenarios; default synthetic; docs/operators.md): {OPERATOR_GRAMMAR}")
    p_run.add_argument("--metrics", default=None, help="write the metrics JSON to this file (scenarios)")
    p_run.add_argument("--plot", default=None, help="write the Fig. 4 / Fig. 5 figure to this .png, .pdf or .svg (scenarios)")
    p_run.add_argument("--log", default=None, help="write every logged signal to this .npz or .csv (scenarios)")
    p_run.add_argument("--reflected-inertia", action=argparse.BooleanOptionalAction, default=None,
                       help="the Panda's drives' reflected inertia in the plant and the controllers' model (Franka's "
                            "FR3 figures): on unless --no-reflected-inertia, which gives the links alone (the results "
                            "before the drives were modelled; scenarios; over LCM give lcm-sim the same)")
    p_run.add_argument("--protective-field", action=argparse.BooleanOptionalAction, default=None,
                       help="the base's protective field, which stops the platform 3 cm before the scene "
                            "(docs/design.md): on unless --no-protective-field, which lets the commands drive it "
                            "into what they meet (the results before the field was modelled; scenarios)")
    p_run.add_argument("--reflex", action=argparse.BooleanOptionalAction, default=None,
                       help="the collision reflex (Franka's joint thresholds on the observer's estimate): on "
                            "unless --no-reflex (scenarios)")
    p_run.add_argument("--view", choices=("follow", "robot", "scene"), default="follow",
                       help="the --html playback's view: the robot kept in view (default), from its camera_link "
                            "(what the paper's operator watched), or the scene's fixed view (scenarios)")
    p_run.add_argument("--meshcat", action="store_true", help="show the run live in Meshcat (localhost)")
    p_run.add_argument("--quiet", action="store_true", help="no progress bar")
    p_run.add_argument("--debug", action="store_true", help="show the traceback of an input error")
    p_run.set_defaults(func=_cmd_run)
    p_claims = sub.add_parser("claims", help="the paper's claims beside the measured metrics (Markdown)")
    p_claims.add_argument("--dir", default="outputs/claims", help="folder of the runs' metrics JSON")
    p_claims.add_argument("--run", action="store_true", help="run the scenarios whose metrics are missing")
    p_claims.add_argument("--rerun", action="store_true", help="with --run: run all of them again")
    p_claims.set_defaults(func=_cmd_claims)
    p_sweep = sub.add_parser("sweep", help="one run per combination of seeds and settings, on Dask (results.csv, summary.png)")
    p_sweep.add_argument("name", help="a scenario from `moca-drake list`, or a scenario's .yaml file")
    p_sweep.add_argument("--seeds", default="0", help="the operator's seeds: 0-9, 0,3,5 or 4 (default 0)")
    p_sweep.add_argument("--set", action="append", default=[], metavar="KEY=VALUE[,VALUE...]",
                         help="a scenario field or a TeleoperationConfig field by dotted path, e.g. controller=decoupled, "
                              "tele_impedance.max_stiffness=1000,2000; repeat for a grid")
    p_sweep.add_argument("--address", default=None,
                         help="a running Dask scheduler (e.g. tcp://10.0.0.5:8786); default: a local cluster on 127.0.0.1")
    p_sweep.add_argument("--workers", type=int, default=None, help="local worker processes (default: one per core)")
    p_sweep.add_argument("--out", required=True, help="folder for results.csv and summary.png")
    p_sweep.add_argument("--quiet", action="store_true", help="no progress bar")
    p_sweep.set_defaults(func=_cmd_sweep)
    p_rec = sub.add_parser("trigno-record", help="record EMG (an MVC trial) from a Delsys Trigno SDK server to CSV")
    p_rec.add_argument("server", metavar="HOST[:CMD_PORT:DATA_PORT][/BICEPS/TRICEPS]",
                       help="the Trigno Control Utility's address (ports 50040, 50041 by default; channels 1 and 2)")
    p_rec.add_argument("--duration", type=float, default=5.0, help="seconds to record (default 5)")
    p_rec.add_argument("--out", required=True, help="the CSV to write (time_s,biceps,triceps)")
    p_rec.set_defaults(func=_cmd_trigno_record)
    p_marks = sub.add_parser("landmarks", help="a video's MediaPipe pose landmarks to an .npz (--operator landmarks:FILE "
                                               "replays it; needs the webcam extra)")
    p_marks.add_argument("video", help="the video file (whatever OpenCV decodes: .mp4, .avi, .mov, ...)")
    p_marks.add_argument("--out", required=True, help="the .npz to write")
    p_marks.add_argument("--quiet", action="store_true", help="no progress")
    p_marks.set_defaults(func=_cmd_landmarks)
    p_lcm = sub.add_parser("lcm-sim", help="the simulated MOCA behind the LCM channels of `run --robot lcm`")
    p_lcm.add_argument("scene", help="a scene from `moca-drake list`")
    p_lcm.add_argument("--lcm-url", default=None, help="the LCM URL (default udpm://239.255.76.67:7667?ttl=0, this machine only)")
    p_lcm.add_argument("--duration", type=float, default=None,
                       help="simulated seconds at most (default: until the controller's commands stop)")
    p_lcm.add_argument("--door-force", type=float, default=None, metavar="N",
                       help="the door's opening force at the handle in N (default 22.2; 0: frictionless)")
    p_lcm.add_argument("--reflected-inertia", action=argparse.BooleanOptionalAction, default=True,
                       help="the Panda's drives' reflected inertia (Franka's FR3 figures, on by default); "
                            "--no-reflected-inertia: the links alone, as `run --no-reflected-inertia`")
    p_lcm.add_argument("--strict", action="store_true",
                       help="the real arm's timing: a command late by a cycle is lost, more than 20 lost in a row stop "
                            "the arm, an expired one falls back to damping (default: lockstep, the robot waits for "
                            "each command)")
    p_lcm.add_argument("--commands-timeout", type=float, default=None, metavar="S",
                       help="lockstep: the controller counts as gone, and the run ends, after S s of wall clock "
                            "without a command (default 0.5; more for a controller paused in a debugger or on a "
                            "busy machine)")
    p_lcm.set_defaults(func=_cmd_lcm_sim)
    p_faults = sub.add_parser("faults", help="bad operator input through the loop: the fault matrix (Markdown)")
    p_faults.add_argument("--mode", choices=("locomotion", "manipulation"), default=None, help="only this mode's cases")
    p_faults.add_argument("--json", default=None, help="also write the results to this JSON file")
    p_faults.add_argument("--no-inputs", dest="inputs", action="store_false",
                          help="leave out the damaged MVNX, EMG and landmark files and the stream's cases")
    p_faults.set_defaults(func=_cmd_faults)
    p_compile = sub.add_parser("compile", help="compile the numba kernels numba's cache lacks, on every core "
                                               "(a first run does it too)")
    p_compile.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    p_compile.set_defaults(func=_cmd_compile)
    return parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("moca-drake")
    except PackageNotFoundError:  # run from a checkout that is not installed
        return "(not installed)"


def main(argv: list[str] | None = None) -> int:
    parser = make_parser()
    args, extras = parser.parse_known_args(argv)
    if extras:
        commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
        commands.choices[args.command].unrecognized(extras)
    try:
        return args.func(args)
    except InputError as e:
        if getattr(args, "debug", False):
            raise
        print(f"moca-drake: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C: no traceback (a compile's workers are stopped with it)
        print("moca-drake: interrupted.", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

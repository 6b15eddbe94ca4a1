"""moca-drake: run MOCA-Drake's simulations from the command line."""

import argparse
import json
import math
import os
from pathlib import Path
import sys

from moca_drake.errors import InputError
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


def _summary(metrics: dict, outputs: dict) -> str:
    """The one-screen summary of a scenario run."""
    lines = [f"{metrics['scenario']} ({metrics['controller']}, seed {metrics['seed']}): "
             f"{'SUCCESS' if metrics['success'] else 'FAILED'}"]
    for failure in metrics.get("failures", []):
        lines.append(f"  not met: {failure}")
    lines.append(f"  simulated {metrics['sim_time_s']:.1f} s in {metrics['wall_time_s']:.1f} s "
                 f"(real-time factor {metrics['realtime_factor']:.2f}); mode switches {metrics['mode_switches']}; "
                 f"max |tau|/tau_limit {metrics['max_torque_ratio']:.2f}")
    if "realtime_lag_max_s" in metrics:
        lines.append(f"  paced to the live operator: largest lag behind the wall clock {metrics['realtime_lag_max_s']:.2f} s")
    done = sum(1 for task in metrics["tasks"] if task["completed"])
    total = metrics.get("tasks_total", len(metrics["tasks"]))
    lines.append((f"  operator tasks completed {done}/{total}; " if total else "  ")
                 + f"base travel {metrics['base_travel_m']:.2f} m")
    if "recording_duration_s" in metrics:
        lines.append(f"  the recording: {metrics['recording_duration_s']:.2f} s"
                     + (f", ended at {metrics['recording_ended_s']:.2f} s (the operator gone from then: the base "
                        "stopped)" if "recording_ended_s" in metrics else ", played to its end"))
    if metrics.get("no_emg"):
        lines.append("  no EMG: the stiffness stayed at the tele-impedance's floor (the arm at its most compliant)")
    if metrics.get("operator_acquired") is False:
        lines.append("  the operator was never acquired: no valid frame in the whole run (the robot did not move)")
    for key, label in (("goal_distance_m", "distance to goal (m)"), ("path_error_max_m", "path error max (m)"),
                       ("dead_zone_drift_m", "drift in the dead-zone (m)"), ("door_angle_deg", "door angle (deg)"),
                       ("door_clearance_min_m", "door-robot clearance min (m)"),
                       ("door_platform_clearance_min_m", "door-platform clearance min (m)"), ("tool_weight_N", "tool weight (N)"),
                       ("holes", "holes"), ("valve_angle_deg", "valve angle (deg)")):
        if metrics.get(key) is not None:
            lines.append(f"  {label}: {metrics[key]}")
    if "reflex_tripped" in metrics:
        lines.append("  collision reflex: " + (f"TRIPPED at {metrics['reflex_time_s']} s on joint {metrics['reflex_joint']}"
                                              if metrics["reflex_tripped"] else "not tripped")
                     + f" (largest |tau_ext|/threshold {metrics['reflex_peak_ratio']})")
    if metrics.get("operator_losses"):
        lines.append(f"  operator lost {metrics['operator_losses']} time(s) ({metrics['operator_invalid_frames']} invalid "
                     f"frames; the base was stopped each time), last at {metrics['operator_last_loss_s']} s"
                     + ("; still lost at the end" if metrics.get("operator_lost_at_end") else ""))
    rejected = {k: v for k, v in metrics.get("operator_rejected_frames", {}).items() if v}
    if rejected:
        lines.append("  operator frames rejected as implausible: " + ", ".join(f"{v} {k.replace('_', ' ')}"
                                                                         for k, v in rejected.items()))
    if "stream" in metrics:
        st = metrics["stream"]
        lines.append(f"  stream: newest pose at most {st['age_max_s']} s old, stalled {st['stalled_s']} s, dropped "
                     f"{st['malformed']} malformed and {st['out_of_order']} out-of-order datagrams"
                     + (f", {st['kernel_dropped']} by the kernel (receive buffer full)" if st.get("kernel_dropped") else ""))
    if "lean_motion_angle_deg" in metrics:
        lines.append(f"  lean-to-motion angle (deg): median {metrics['lean_motion_angle_deg']['median']}, "
                     f"p95 {metrics['lean_motion_angle_deg']['p95']}")
    if "peak_force_N" in metrics:
        peak, rms = metrics["peak_force_N"], metrics["rms_force_N"]
        lines.append("  F_ext peak / RMS (N): " + ", ".join(f"{a} {peak[a]:.1f}/{rms[a]:.1f}" for a in "xyz"))
    for phase in metrics.get("phases", []):
        extra = []
        if phase["mode"] == "manipulation" and "peak_force_N" in phase:
            extra.append("F peak " + "/".join(f"{phase['peak_force_N'][a]:.0f}" for a in "xyz") + " N")
        if "door_angle_deg" in phase:
            extra.append(f"door {phase['door_angle_deg']:.0f} deg")
        if phase["holes"]:
            extra.append(f"{phase['holes']} holes")
        lines.append(f"  phase {phase['name']:13s} {phase['mode']:12s} {phase['start_s']:6.1f}-{phase['end_s']:6.1f} s, "
                     f"base {phase['base_travel_m']:.2f} m" + (", " + ", ".join(extra) if extra else ""))
    for name, path in outputs.items():
        if path is not None:
            lines.append(f"  {name}: {path}")
    return "\n".join(lines)


def _locomotion_summary(d: dict, outputs: dict) -> str:
    lines = [f"locomotion demo: simulated {d['sim_time_s']:.1f} s in {d['wall_time_s']:.1f} s "
             f"(real-time factor {d['realtime_factor']:.2f}); faults {d['faults']}; "
             f"max |tau|/tau_limit {d['max_torque_ratio']:.2f}",
             "  base pose at the end (x m, y m, yaw rad): " + ", ".join(f"{v:.3f}" for v in d["base_pose_final"]),
             f"  TCP deviation in the arm's base frame, max: {1000 * d['tcp_deviation_in_arm_base_max_m']:.1f} mm"]
    for k, segment in enumerate(d["segment_speeds"]):
        measured = ", ".join(f"{v:.3f}" for v in segment["measured"])
        expected = ", ".join(f"{v:.3f}" for v in segment["tau_over_D"])
        lines.append(f"  segment {k}: base-frame speed {measured} (tau_vir/D_adm {expected})")
    for name, path in outputs.items():
        if path is not None:
            lines.append(f"  {name}: {path}")
    return "\n".join(lines)


#: The extensions each output option takes.
_OUTPUT_SUFFIXES = {"html": (".html",), "plot": (".png", ".pdf", ".svg"), "log": (".npz", ".csv"),
                    "metrics": (".json",)}


def _check_run_options(args) -> None:
    """Every option of `run` checked before anything is built (InputError names the option)."""
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0.0):
        raise InputError(f"--duration {args.duration}: must be a positive number of seconds.")
    if args.seed is not None and args.seed < 0:
        raise InputError(f"--seed {args.seed}: must be 0 or more.")
    if args.door_force is not None and not (math.isfinite(args.door_force) and args.door_force >= 0.0):
        raise InputError(f"--door-force {args.door_force}: must be a force in N, 0 or more.")
    if args.overlay is not None:
        from moca_drake.overlay import OverlayConfig

        OverlayConfig.Parse(args.overlay)  # InputError names the unknown part
    if args.lcm_url is not None and args.robot != "lcm":
        raise InputError(f"--lcm-url {args.lcm_url}: only with --robot lcm.")
    if args.lcm_url is not None:
        from moca_drake.lcm_url import CheckLcmUrl

        CheckLcmUrl(args.lcm_url)
    if args.processes == "2":
        import platform

        from moca_drake.robot_process import Supported

        if not Supported():
            raise InputError(f"--processes 2: needs an x86-64 machine, not {platform.machine()}.")
        shown = [o for o, on in (("--html", args.html is not None), ("--meshcat", args.meshcat),
                                 ("--operator gamepad", args.operator.startswith("gamepad")),
                                 ("--robot lcm", args.robot == "lcm")) if on]
        if shown:
            raise InputError(f"--processes 2: not with {', '.join(shown)} (the playback's and the live view's scene "
                             "is the robot's, in the loop's process; the LCM robot is a process of its own already).")
    for option, suffixes in _OUTPUT_SUFFIXES.items():
        value = getattr(args, option)
        if value is None:
            continue
        path = Path(value)
        if path.suffix.lower() not in suffixes:
            raise InputError(f"--{option} {value}: the file must end in {' or '.join(suffixes)}.")
        if path.is_dir():
            raise InputError(f"--{option} {value}: is a directory.")
        folder = path.parent
        if not folder.exists():
            try:
                folder.mkdir(parents=True)
            except OSError as e:
                raise InputError(f"--{option} {value}: cannot create the directory {folder} ({e.strerror}).") from None
            print(f"moca-drake: created the directory {folder} for --{option}.", file=sys.stderr)
        if not os.access(folder, os.W_OK):
            raise InputError(f"--{option} {value}: the directory {folder} is not writable.")


def _compile_kernels(quiet: bool, jobs: int | None = None, command: bool = False) -> None:
    """Compiles the kernels numba's cache lacks (a first run, or a kernel changed) on every core
    before a run, instead of one by one at their first calls in the loop (moca_drake.kernels).
    Before a run a failure only warns (the run compiles them at their first calls); the
    ``compile`` command (``command``) raises it."""
    from moca_drake import kernels

    who, out = ("moca-drake compile", sys.stdout) if command else ("moca-drake", sys.stderr)
    listed = kernels.Load()
    missing = kernels.Missing(listed)
    if not missing:
        if command:
            print(f"{who}: all {len(listed)} kernels are in numba's cache.", file=out)
            _prune_caches(who, out)
        return
    jobs = min(jobs or kernels.Cores(), len(missing))
    if not quiet:
        print(f"{who}: compiling {len(missing)} of the {len(listed)} kernels (numba, {jobs} "
              f"process{'es' if jobs > 1 else ''}; once: they are cached for the next runs) ...", file=out, flush=True)
    from tqdm import tqdm

    try:
        with tqdm(total=len(missing), unit="kernel", desc=who, file=out, disable=quiet,
                  bar_format="{desc}: {n}/{total} kernels [{elapsed}]") as bar:
            result = kernels.Compile(missing, jobs=jobs, progress=lambda label: bar.update(1))
    except Exception as e:  # noqa: BLE001 - the run still compiles each kernel at its first call
        if command:
            raise
        print(f"{who}: warning: compiling the kernels ahead failed ({type(e).__name__}: {e}); the run compiles "
              "the ones still missing at their first calls.", file=out, flush=True)
        return
    if not quiet:
        print(f"{who}: compiled {result['kernels']} kernels in {result['wall_s']:.1f} s.", file=out, flush=True)
    _prune_caches(who, out if not quiet else None)


def _prune_caches(who: str, out) -> None:
    """The package's numba caches of earlier sources removed but the two last (moca_drake.numba_cache)."""
    from moca_drake import numba_cache

    removed = numba_cache.Prune()
    if removed and out is not None:
        print(f"{who}: removed {len(removed)} cache entries of earlier versions of the kernels' sources "
              f"({numba_cache.CacheBase()}).", file=out)


def _cmd_compile(args) -> int:
    """`compile`: the kernels numba's cache lacks, compiled now on every core (moca_drake.kernels)."""
    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs {args.jobs}: must be 1 or more.")
    _compile_kernels(quiet=False, jobs=args.jobs, command=True)
    return 0


def _scenario_file(name: str) -> Path:
    """A scenario by name (examples/scenarios/NAME.yaml) or the path of a user's YAML file."""
    from moca_drake.scenarios import ScenarioNames, ScenarioPath

    if name in ScenarioNames():
        return ScenarioPath(name)
    path = Path(name)
    if path.suffix.lower() in (".yaml", ".yml"):
        if not path.is_file():
            raise InputError(f"{name}: no such scenario file.")
        return path
    raise InputError(f"unknown name {name!r}; `moca-drake list` shows what can run, or give a scenario's .yaml file.")


def _cmd_run(args) -> int:
    _check_run_options(args)
    if args.name == "locomotion":
        from moca_drake.demo_locomotion import run_locomotion

        ignored = [f"--{o}" for o in ("controller", "seed", "plot", "log") if getattr(args, o) is not None]
        ignored += ["--nullspace-compensation"] if args.nullspace_compensation else []
        ignored += ["--door-force"] if args.door_force is not None else []
        ignored += ["--reflex" if args.reflex else "--no-reflex"] if args.reflex is not None else []
        ignored += ["--meshcat"] if args.meshcat else []
        ignored += ["--view"] if args.view != "follow" else []
        ignored += ["--overlay"] if args.overlay is not None else []
        ignored += ["--robot"] if args.robot != "sim" else []
        ignored += ["--processes"] if args.processes != "1" else []
        if args.operator != "synthetic":
            ignored.append("--operator")
        if ignored:
            raise InputError(f"the locomotion demo takes only --duration, --html and --metrics, not {', '.join(ignored)}.")
        _compile_kernels(args.quiet)
        result = run_locomotion(duration=args.duration if args.duration is not None else 12.0, html=args.html)
        d = {"scenario": "locomotion", **result.as_dict()}
        if args.metrics is not None:
            Path(args.metrics).write_text(json.dumps(d, indent=2))
        print(_locomotion_summary(d, {"HTML playback": args.html, "metrics": args.metrics}))
        return 0
    from moca_drake.scenarios import LoadScenario, RunScenario
    from moca_drake.teleoperation import OperatorSource

    path = _scenario_file(args.name)
    source = OperatorSource.Parse(args.operator)
    config = LoadScenario(path)
    _apply_scenario_options(args, config)
    _compile_kernels(args.quiet)
    if args.robot == "lcm":
        return _run_over_lcm(args, config, source)
    if args.door_force is not None:
        config.door_opening_force = args.door_force
    overlay = None
    if args.overlay is not None:
        from moca_drake.overlay import OverlayConfig

        overlay = OverlayConfig.Parse(args.overlay)
    meshcat = None
    if args.meshcat or source.kind == "gamepad":
        from moca_drake.visualization import MakeMeshcat

        meshcat = MakeMeshcat()
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    from tqdm import tqdm

    # A recording plays to its end unless --duration says otherwise (RunScenario reads its length).
    T = args.duration if args.duration is not None else config.duration
    run_for = args.duration if source.kind == "mvnx" else T
    # The run ends when the operator has done its tasks (or at T): no percentage or ETA, the
    # simulated time and the pace (simulated seconds per second: the real-time factor).
    until = {"synthetic": "until the operator's tasks are done, ", "mvnx": "until the recording ends, "}.get(
        source.kind, "")
    with tqdm(total=round(T, 2), unit="sim s", desc=path.stem, disable=args.quiet, mininterval=0.5,
              bar_format="{desc}: {n:.1f} sim s (" + until + "at most {total:.1f}) [{elapsed}, {rate_noinv_fmt}]") as bar:
        def progress(t, total):
            bar.total = round(total, 2)
            bar.update(round(t - bar.n, 3))

        from moca_drake.human.calibration import CalibrationError

        try:
            metrics = RunScenario(config, html=args.html, duration=run_for, metrics_path=args.metrics,
                                  log_path=args.log, plot_path=args.plot, meshcat=meshcat, progress=progress,
                                  operator=source, reflex=args.reflex is not False, view=args.view, overlay=overlay,
                                  processes=int(args.processes),
                                  warn=lambda message: tqdm.write(message, file=sys.stderr))
        except CalibrationError as e:
            # The operator never stood in: nothing ran, the robot never moved; a lost operator.
            bar.disable = True
            print(f"moca-drake: {path.stem}: FAILED: the operator was never calibrated: {e}", file=sys.stderr)
            if args.metrics is not None:
                Path(args.metrics).write_text(json.dumps(
                    {"scenario": config.name, "success": False, "operator": source.kind, "operator_acquired": False,
                     "operator_losses": 1, "sim_time_s": 0.0, "failures": [f"the operator was never calibrated: {e}"]},
                    indent=2))
            return 1
        bar.total = bar.n  # the operator may finish before the scenario's duration
        bar.refresh()
    print(_summary(metrics, {"HTML playback": args.html, "figures": args.plot, "signal log": args.log,
                             "metrics": args.metrics}))
    return 0 if metrics["success"] else 1


def _apply_scenario_options(args, config) -> None:
    """`run`'s options that change the scenario's own fields."""
    if args.controller is not None:
        config.controller = args.controller
    if args.seed is not None:
        config.seed = args.seed
    if args.nullspace_compensation:
        config.nullspace_compensation = True


def _run_over_lcm(args, config, source) -> int:
    """`run SCENARIO --robot lcm`: the controllers against a robot over LCM (moca_drake.lcm_robot)."""
    from moca_drake.lcm_controller import RunLcmController
    from moca_drake.lcm_url import DEFAULT_LCM_URL

    args.lcm_url = args.lcm_url or DEFAULT_LCM_URL
    unsupported = [f"--{o}" for o in ("html", "plot", "log", "overlay") if getattr(args, o) is not None]
    unsupported += ["--meshcat"] if args.meshcat else []
    unsupported += ["--view"] if args.view != "follow" else []
    unsupported += ["--door-force (give it to lcm-sim, where the door is)"] if args.door_force is not None else []
    unsupported += ["--operator gamepad"] if source.kind == "gamepad" else []
    if unsupported:
        raise InputError(f"--robot lcm runs the controllers only (the robot's side simulates and shows the scene): "
                         f"not with {', '.join(unsupported)}.")
    print(f"moca-drake: controllers of {config.name} over LCM at {args.lcm_url} (the robot: the real MOCA, or "
          f"`moca-drake lcm-sim {config.scene}`)", file=sys.stderr, flush=True)
    result = RunLcmController(config, args.lcm_url, duration=args.duration, operator=source,
                              reflex=args.reflex is not False,
                              warn=lambda message: print(message, file=sys.stderr, flush=True))
    result["success"] = bool(result["tasks_completed"]) and not result["ended"].startswith("the robot's status")
    if args.metrics is not None:
        Path(args.metrics).write_text(json.dumps(result, indent=2))
    print(f"{config.name} over LCM ({args.lcm_url}): {'SUCCESS' if result['success'] else 'FAILED'}\n"
          f"  ended: {result['ended']}\n"
          f"  simulated {result['sim_time_s']:.1f} s (real-time factor {result['realtime_factor']:.2f}); mode switches "
          f"{result['mode_switches']}; max |tau|/tau_limit {result['max_torque_ratio']:.2f}\n"
          f"  link to the robot lost {result['link_lost_s']:.2f} s ({result['link_losses']} time(s)); operator tasks "
          f"{'completed' if result['tasks_completed'] else 'not completed'}\n"
          "  the scene's outcome (door, holes, valve) is measured on the robot's side (lcm-sim prints it)"
          + (f"\n  metrics: {args.metrics}" if args.metrics else ""))
    return 0 if result["success"] else 1


def _cmd_lcm_sim(args) -> int:
    """`lcm-sim SCENE`: the simulated MOCA behind the LCM channels."""
    from moca_drake.lcm_url import DEFAULT_LCM_URL, CheckLcmUrl

    args.lcm_url = CheckLcmUrl(args.lcm_url or DEFAULT_LCM_URL)  # before anything is imported or printed
    from moca_drake.lcm_sim import RunLcmSim

    if args.scene not in SCENES:
        raise InputError(f"lcm-sim {args.scene}: the scenes are {', '.join(SCENES)}.")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0.0):
        raise InputError(f"--duration {args.duration}: must be a positive number of seconds.")
    if args.door_force is not None and not (math.isfinite(args.door_force) and args.door_force >= 0.0):
        raise InputError(f"--door-force {args.door_force}: must be a force in N, 0 or more.")
    _compile_kernels(quiet=False)
    print(f"moca-drake: the simulated MOCA in {args.scene} behind LCM at {args.lcm_url}, "
          + ("strict (the real arm's timing)" if args.strict else "in lockstep with its controller")
          + ", until the controller's commands stop" + (f" or {args.duration:g} s" if args.duration else ""),
          file=sys.stderr, flush=True)
    result = RunLcmSim(args.scene, args.lcm_url, args.duration or math.inf, door_force=args.door_force,
                       strict=args.strict)
    print(json.dumps(result, indent=2))
    if result["ended"] not in ("duration",):
        # The controller's side stopped (it finished, was stopped, or the link broke), the arm was
        # stopped (a refused command, the strict timing), or Ctrl-C.
        print(f"moca-drake: lcm-sim {args.scene}: ended: {result['ended']}", file=sys.stderr)
        return 1
    return 0


def _cmd_claims(args) -> int:
    from pathlib import Path

    from moca_drake.analysis.claims import RUNS, ClaimsTable, LoadRuns
    from moca_drake.scenarios import LoadScenario, RunScenario, ScenarioPath

    folder = Path(args.dir)
    if args.run:
        _compile_kernels(quiet=False)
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
    """One run per combination of seeds and --set values on Dask (moca_drake.sweep); results.csv and
    summary.png in --out. Exit 0 when every run succeeded, 1 when one failed or did not meet its
    criteria."""
    from moca_drake.sweep import ParseSeeds, ParseSets, PlanSweep, RunSweep

    path = _scenario_file(args.name)
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers {args.workers}: must be 1 or more.")
    runs = PlanSweep(path, ParseSeeds(args.seeds), ParseSets(args.set))
    if args.address is None:
        _compile_kernels(args.quiet)  # once here, not in every local worker at the same time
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
    from moca_drake.human.trigno import RecordTrigno, TrignoConfig

    if not (math.isfinite(args.duration) and 1.0 <= args.duration <= 600.0):
        raise InputError(f"--duration {args.duration}: give 1 to 600 s (an MVC trial needs at least 1 s).")
    config = TrignoConfig.Parse(args.server)
    n, rate = RecordTrigno(config, args.duration, args.out)
    print(f"{n} samples of channels {config.channels[0]} (biceps) and {config.channels[1]} (triceps) at "
          f"{rate:.3f} Hz (the server's rate) to {args.out}")
    return 0


def _cmd_faults(args) -> int:
    """Runs the fault matrix through the loop and prints it (moca_drake.faults): the operator's
    poses corrupted in each mode, then (unless ``--no-inputs``) damaged MVNX and EMG files and the
    MVN stream's faults; exit 1 if a case broke a bound or a file that should be refused was not."""
    import tempfile

    from moca_drake.faults import (FaultCases, FaultTable, InputFaultCases, InputFaultTable, InputViolations,
                                   RunFaultCases, RunInputFaultCases, RunStreamFaultCases, StreamFaultCases,
                                   StreamFaultTable, Violations)

    cases = [c for c in FaultCases() if not args.mode or c.mode == args.mode]
    _compile_kernels(quiet=False)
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
        Path(args.json).write_text(json.dumps({"poses": results, "inputs": input_results, "stream": stream_results},
                                              indent=2))
    broken = [r for r in results + stream_results if Violations(r)] + [r for r in input_results if InputViolations(r)]
    return 1 if broken else 0


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="moca-drake", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    p_list = sub.add_parser("list", help="list what can be run, and the scenes")
    p_list.set_defaults(func=_cmd_list)
    p_run = sub.add_parser("run", help="run a simulation")
    p_run.add_argument("name", help="what to run: a name from `moca-drake list`, or a scenario's .yaml file")
    p_run.add_argument("--duration", type=float, default=None, help="simulated time in s")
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
    p_run.add_argument("--operator", default="synthetic",
                       help="the operator: synthetic (default), mvnx:FILE[,emg:FILE[,mvc:FILE]], "
                            "stream:[HOST:]PORT[,emg:trigno:HOST[/B/T],mvc:FILE] or gamepad (scenarios)")
    p_run.add_argument("--metrics", default=None, help="write the metrics JSON to this file (scenarios)")
    p_run.add_argument("--plot", default=None, help="write the Fig. 4 / Fig. 5 figure to this .png, .pdf or .svg (scenarios)")
    p_run.add_argument("--log", default=None, help="write every logged signal to this .npz or .csv (scenarios)")
    p_run.add_argument("--reflex", action=argparse.BooleanOptionalAction, default=None,
                       help="the collision reflex (Franka's joint thresholds on the observer's estimate): on "
                            "unless --no-reflex (scenarios)")
    p_run.add_argument("--view", choices=("follow", "robot", "scene"), default="follow",
                       help="the --html playback's view: the robot kept in view (default), from its camera_link "
                            "(what the paper's operator watched), or the scene's fixed view (scenarios)")
    p_run.add_argument("--meshcat", action="store_true", help="show the run live in Meshcat (localhost)")
    p_run.add_argument("--processes", choices=("1", "2"), default="1",
                       help="2: the simulated robot in a process of its own, on a second core, the same results "
                            "to the last sample (faster on some machines: benchmarks/process_split.py, "
                            "docs/speed.md); not with --html or a live view (default 1)")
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
    p_lcm = sub.add_parser("lcm-sim", help="the simulated MOCA behind the LCM channels of `run --robot lcm`")
    p_lcm.add_argument("scene", help="a scene from `moca-drake list`")
    p_lcm.add_argument("--lcm-url", default=None, help="the LCM URL (default udpm://239.255.76.67:7667?ttl=0, this machine only)")
    p_lcm.add_argument("--duration", type=float, default=None,
                       help="simulated seconds at most (default: until the controller's commands stop)")
    p_lcm.add_argument("--door-force", type=float, default=None, metavar="N",
                       help="the door's opening force at the handle in N (default 22.2; 0: frictionless)")
    p_lcm.add_argument("--strict", action="store_true",
                       help="the real arm's timing: a command late by a cycle is lost, more than 20 lost in a row stop "
                            "the arm, an expired one falls back to damping (default: lockstep, the robot waits for "
                            "each command)")
    p_lcm.set_defaults(func=_cmd_lcm_sim)
    p_faults = sub.add_parser("faults", help="bad operator input through the loop: the fault matrix (Markdown)")
    p_faults.add_argument("--mode", choices=("locomotion", "manipulation"), default=None, help="only this mode's cases")
    p_faults.add_argument("--json", default=None, help="also write the results to this JSON file")
    p_faults.add_argument("--no-inputs", dest="inputs", action="store_false",
                          help="leave out the damaged MVNX and EMG files and the stream's cases")
    p_faults.set_defaults(func=_cmd_faults)
    p_compile = sub.add_parser("compile", help="compile the numba kernels numba's cache lacks, on every core "
                                               "(a first run does it too)")
    p_compile.add_argument("--jobs", type=int, default=None, help="worker processes (default: one per core)")
    p_compile.set_defaults(func=_cmd_compile)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = make_parser().parse_args(argv)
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

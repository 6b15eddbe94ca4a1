"""`moca-drake run` and `moca-drake lcm-sim`: the options checked, the scenario run, its summary.

As in moca_drake.app.cli, what a command needs is imported when it runs (``--help`` and a bad
option answer without loading Drake).
"""

import math
import os
import re
from pathlib import Path
import sys

from moca_drake.app.kernels import CompileMissing
from moca_drake import json_out
from moca_drake.errors import InputError
from moca_drake.plant.models import SCENES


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
        from moca_drake.app.scenarios import LIVE_LAG_STOP_S

        lines.append(f"  paced to the live operator: largest lag behind the wall clock {metrics['realtime_lag_max_s']:.2f} s"
                     + (f"; fell {LIVE_LAG_STOP_S} s behind {metrics['pacing_stops']} times (the base stopped each time)"
                        if metrics.get("pacing_stops") else ""))
    done = sum(1 for task in metrics["tasks"] if task["completed"])
    total = metrics.get("tasks_total", len(metrics["tasks"]))
    lines.append((f"  operator tasks completed {done}/{total}; " if total else "  ")
                 + f"base travel {metrics['base_travel_m']:.2f} m")
    if "recording_duration_s" in metrics:
        lines.append(f"  the recording: {metrics['recording_duration_s']:.2f} s"
                     + (f", ended at {metrics['recording_ended_s']:.2f} s (the operator gone from then: the base "
                        "stopped" + (f", {metrics['base_speed_at_end_m_s']:.2f} m/s at the run's end)"
                                    if "base_speed_at_end_m_s" in metrics else ")")
                        if "recording_ended_s" in metrics else ", cut short by --duration"))
    if "camera_prepass_s" in metrics:
        lines.append(f"  the video's landmarks (MediaPipe, before the loop): {metrics['camera_prepass_s']:.1f} s; "
                     f"end to end {metrics['end_to_end_realtime_factor']:.2f}x real time")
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
    if "platform_contact_s" in metrics:
        lines.append("  the platform against the scene: " + (
            f"{metrics['platform_contact_s']} s in contact, up to {metrics['platform_contact_force_max_N']} N"
            if metrics["platform_contact_s"] > 0.0 else "never in contact"))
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
        lines.append("  operator frames dropped or rejected: " + ", ".join(f"{v} {k.replace('_', ' ')}"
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
    return _no_negative_zero("\n".join(lines))


#: A number that rounded to zero from below ("-0.00"), to be written as zero.
_NEGATIVE_ZERO = re.compile(r"(?<![\w.])-(0(?:\.0+)?)(?![\d.])")


def _no_negative_zero(text: str) -> str:
    """``text`` with every "-0.0…" that stands alone written "0.0…" (rounding's sign of nothing)."""
    return _NEGATIVE_ZERO.sub(r"\1", text)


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
    if d.get("segments_reached", len(d["segment_speeds"])) < d.get("segments", len(d["segment_speeds"])):
        lines.append(f"  cut short at {d['sim_time_s']:.1f} s: {d['segments_reached']} of the script's {d['segments']} "
                     "segments reached (the others not measured)")
    for name, path in outputs.items():
        if path is not None:
            lines.append(f"  {name}: {path}")
    return _no_negative_zero("\n".join(lines))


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
        from moca_drake.analysis.overlay import OverlayConfig

        OverlayConfig.Parse(args.overlay)  # InputError names the unknown part
    if args.lcm_url is not None and args.robot != "lcm":
        raise InputError(f"--lcm-url {args.lcm_url}: only with --robot lcm.")
    if args.lcm_url is not None:
        from moca_drake.devices.lcm_url import CheckLcmUrl

        CheckLcmUrl(args.lcm_url)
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
        if not folder.exists() and not folder.resolve().is_relative_to(Path.cwd().resolve()):
            raise InputError(f"--{option} {value}: the directory {folder} does not exist (a missing one is "
                             "created only inside the current directory, e.g. outputs/).")
        if not folder.exists():
            try:
                folder.mkdir(parents=True)
            except OSError as e:
                raise InputError(f"--{option} {value}: cannot create the directory {folder} ({e.strerror}).") from None
            print(f"moca-drake: created the directory {folder} for --{option}.", file=sys.stderr)
        if not os.access(folder, os.W_OK):
            raise InputError(f"--{option} {value}: the directory {folder} is not writable.")


def _scenario_file(name: str) -> Path:
    """A scenario by name (examples/scenarios/NAME.yaml) or the path of a user's YAML file."""
    from moca_drake.app.scenario_config import ScenarioNames, ScenarioPath

    if name in ScenarioNames():
        return ScenarioPath(name)
    path = Path(name)
    if path.suffix.lower() in (".yaml", ".yml"):
        if not path.is_file():
            raise InputError(f"{name}: no such scenario file.")
        return path
    import difflib

    near = difflib.get_close_matches(name, ["locomotion", *ScenarioNames()], n=2)
    hint = f" (did you mean {' or '.join(near)}?)" if near else ""
    raise InputError(f"unknown name {name!r}{hint}; `moca-drake list` shows what can run, or give a scenario's .yaml file.")


def _cmd_run(args) -> int:
    _check_run_options(args)
    if args.name == "locomotion":
        from moca_drake.app.demo_locomotion import run_locomotion

        ignored = [f"--{o}" for o in ("controller", "seed", "plot", "log") if getattr(args, o) is not None]
        ignored += ["--nullspace-compensation"] if args.nullspace_compensation else []
        ignored += ["--door-force"] if args.door_force is not None else []
        ignored += ["--reflected-inertia" if args.reflected_inertia else "--no-reflected-inertia"] \
            if args.reflected_inertia is not None else []
        ignored += ["--protective-field" if args.protective_field else "--no-protective-field"] \
            if args.protective_field is not None else []
        ignored += ["--reflex" if args.reflex else "--no-reflex"] if args.reflex is not None else []
        ignored += ["--meshcat"] if args.meshcat else []
        ignored += ["--view"] if args.view != "follow" else []
        ignored += ["--overlay"] if args.overlay is not None else []
        ignored += ["--robot"] if args.robot != "sim" else []
        if args.operator != "synthetic":
            ignored.append("--operator")
        if ignored:
            raise InputError(f"the locomotion demo takes only --duration, --html and --metrics, not {', '.join(ignored)}.")
        CompileMissing(args.quiet)
        result = run_locomotion(duration=args.duration if args.duration is not None else 12.0, html=args.html)
        d = {"scenario": "locomotion", **result.as_dict()}
        if args.metrics is not None:
            Path(args.metrics).write_text(json_out.dumps(d))
        print(_locomotion_summary(d, {"HTML playback": args.html, "metrics": args.metrics}))
        return 0
    from moca_drake.app.scenario_config import LoadScenario
    from moca_drake.app.scenarios import RunScenario
    from moca_drake.devices.operator_source import OperatorSource

    path = _scenario_file(args.name)
    source = OperatorSource.Parse(args.operator)
    if source.kind == "stream" and source.port != 0:
        from moca_drake.devices.mvn_stream import MvnStreamReceiver

        MvnStreamReceiver(source.port, host=source.host).close()  # a taken port named before anything runs
    for name, what in ((source.mvnx, "MVNX"), (source.emg, "EMG"), (source.mvc, "MVC trial"),
                       (source.calibration, "calibration MVNX"),
                       (source.video, "video" if source.kind == "video" else "landmark")):
        if name is not None and not Path(name).is_file():  # named before the kernels compile
            raise InputError(f"{name}: no such {what} file.")
    if source.record is not None and not Path(source.record).resolve().parent.is_dir():
        raise InputError(f"record:{source.record}: no such folder {Path(source.record).parent}.")
    if source.kind in ("video", "webcam"):
        from moca_drake.devices.camera.mediapipe_pose import RequireMediaPipe

        RequireMediaPipe()  # the optional extra, named before anything runs
    config = LoadScenario(path)
    _apply_scenario_options(args, config)
    CompileMissing(args.quiet)
    if args.robot == "lcm":
        return _run_over_lcm(args, config, source)
    if args.door_force is not None:
        config.door_opening_force = args.door_force
    overlay = None
    if args.overlay is not None:
        from moca_drake.analysis.overlay import OverlayConfig

        overlay = OverlayConfig.Parse(args.overlay)
    meshcat = None
    if args.meshcat or source.kind == "gamepad":
        from moca_drake.analysis.visualization import MakeMeshcat

        meshcat = MakeMeshcat()
        print(f"Meshcat: {meshcat.web_url()}", flush=True)
    if source.kind == "gamepad":
        from moca_drake.devices.gamepad import BUTTON_MAP

        print(f"{BUTTON_MAP}\n(connect the gamepad and press a button in the Meshcat page to start it)", flush=True)
    from tqdm import tqdm

    # A recording plays to its end unless --duration says otherwise (RunScenario reads its length).
    T = args.duration if args.duration is not None else config.duration
    run_for = args.duration if source.recorded else T
    # The synthetic operator's run ends when its tasks are done: its bar counts the tasks (a total
    # known from the start), the simulated time beside it. Others count simulated seconds towards
    # the recording's end or the duration; the pace is simulated seconds per second (the real-time
    # factor).
    until = {"mvnx": "until the recording ends, ", "video": "until the video ends, "}.get(source.kind, "")
    # The bar opens at the first progress report, once the loop is built: an input refused while
    # building it (a file, a calibration) leaves no bar behind on the terminal.
    bars, runs, task_bar = [], [], []

    def progress(t, total):
        tasks = runs[0].TaskProgress() if runs else None
        if not bars:
            # On a terminal only (disable=None: tqdm's own check of stderr), not as \r updates in a log file.
            common = dict(desc=path.stem, disable=True if args.quiet else None, mininterval=0.5)
            if tasks is not None:
                task_bar.append(True)
                bars.append(tqdm(total=tasks[1], unit="task", **common,
                                 bar_format="{desc}, {n}/{total} tasks done |{bar:20}| [{elapsed}]"))
            else:
                bars.append(tqdm(total=round(total, 2), unit="sim s", **common,
                                 bar_format="{desc}: {n:.1f} sim s (" + until + "at most {total:.1f}) "
                                            "[{elapsed}, {rate_noinv_fmt}]"))
        bar = bars[0]
        if tasks is not None:
            bar.set_description_str(f"{path.stem}: t = {t:.1f} sim s", refresh=False)
            bar.update(tasks[0] - bar.n)
        else:
            bar.total = round(total, 2)
            bar.update(round(t - bar.n, 3))

    from moca_drake.devices.calibration import CalibrationError

    try:
        metrics = RunScenario(config, html=args.html, duration=run_for, metrics_path=args.metrics,
                              log_path=args.log, plot_path=args.plot, meshcat=meshcat, progress=progress,
                              operator=source, reflex=args.reflex is not False, view=args.view, overlay=overlay,
                              warn=lambda message: tqdm.write(message, file=sys.stderr), built=runs.append)
    except CalibrationError as e:
        # The operator never stood in: nothing ran, the robot never moved; a lost operator.
        print(f"moca-drake: {path.stem}: FAILED: the operator was never calibrated: {e}", file=sys.stderr)
        if args.metrics is not None:
            Path(args.metrics).write_text(json_out.dumps(
                {"scenario": config.name, "success": False, "operator": source.kind, "operator_acquired": False,
                 "operator_losses": 1, "sim_time_s": 0.0, "failures": [f"the operator was never calibrated: {e}"]},
                indent=2))
        return 1
    finally:
        for bar in bars:
            if not task_bar:
                bar.total = bar.n  # a recording or a live run may end before the duration
            bar.refresh()  # a task bar keeps its total: tasks not done show as not done
            bar.close()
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
    if args.reflected_inertia is not None:
        config.settings["plant.reflected_inertia"] = bool(args.reflected_inertia)
    if args.protective_field is not None:
        config.settings["plant.protective_field.enabled"] = bool(args.protective_field)


def _run_over_lcm(args, config, source) -> int:
    """`run SCENARIO --robot lcm`: the controllers against a robot over LCM (moca_drake.devices.lcm_robot)."""
    from moca_drake.app.lcm_controller import RunLcmController
    from moca_drake.devices.lcm_url import DEFAULT_LCM_URL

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
        Path(args.metrics).write_text(json_out.dumps(result))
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
    from moca_drake.devices.lcm_url import DEFAULT_LCM_URL, CheckLcmUrl

    args.lcm_url = CheckLcmUrl(args.lcm_url or DEFAULT_LCM_URL)  # before anything is imported or printed
    from moca_drake.app.lcm_sim import RunLcmSim

    if args.scene not in SCENES:
        raise InputError(f"lcm-sim {args.scene}: the scenes are {', '.join(SCENES)}.")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0.0):
        raise InputError(f"--duration {args.duration}: must be a positive number of seconds.")
    if args.door_force is not None and not (math.isfinite(args.door_force) and args.door_force >= 0.0):
        raise InputError(f"--door-force {args.door_force}: must be a force in N, 0 or more.")
    if args.commands_timeout is not None and not (math.isfinite(args.commands_timeout) and args.commands_timeout > 0.0):
        raise InputError(f"--commands-timeout {args.commands_timeout}: must be a positive number of seconds.")
    CompileMissing(quiet=False)
    print(f"moca-drake: the simulated MOCA in {args.scene} behind LCM at {args.lcm_url}, "
          + ("strict (the real arm's timing)" if args.strict else "in lockstep with its controller")
          + ", until the controller's commands stop" + (f" or {args.duration:g} s" if args.duration else ""),
          file=sys.stderr, flush=True)
    result = RunLcmSim(args.scene, args.lcm_url, args.duration or math.inf, door_force=args.door_force,
                       strict=args.strict, reflected_inertia=args.reflected_inertia,
                       commands_timeout=args.commands_timeout)
    print(json_out.dumps(result))
    if result["ended"] not in ("duration",):
        # The controller's side stopped (it finished, was stopped, or the link broke), the arm was
        # stopped (a refused command, the strict timing), or Ctrl-C.
        print(f"moca-drake: lcm-sim {args.scene}: ended: {result['ended']}", file=sys.stderr)
        return 1
    return 0

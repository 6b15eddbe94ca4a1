"""Scenarios: a YAML file names the scene, the controller, the operator and the tasks; running one
simulates the whole loop (moca_drake.teleoperation) and measures the outcome on the plant.

Scenario YAML (``examples/scenarios/<name>.yaml``)::

    scene: door_opening        # a scene of models/scenes
    controller: coupled        # or decoupled
    duration: 50.0             # s of simulated time
    seed: 0                    # the synthetic operator's seed
    planner_scale: 2.0         # robot motion per hand motion
    rotational_stiffness: 15.0 # N m/rad, beside the tele-impedance's translational stiffness
    success:                   # every criterion must hold; metric names as in ComputeMetrics
      min: {door_angle_deg: 70}
      tasks_completed: false
    phases: [approach, door]   # names of the stretches of one mode (optional)
    drilling: {hole_force: 10} # what counts as a hole (optional; DrillingDefinition)
    tasks:                     # the synthetic operator's tasks, in order
      - DriveTo: {x: 0.12, y: 0.0, tolerance: 0.04}
      - EnterManipulation: {}
      - GraspFrame: {frame: closet::closet_handle_grasp, approach: [-0.08, 0.0, 0.0]}
      - PullDoor: {joint: closet_door_hinge, frame: closet::closet_handle_grasp, angle_deg: 75}
      - OpenHand: {}

Besides the operator's own tasks (moca_drake.human.synthetic_operator), these are resolved
against the scene's layout: GraspFrame (reach ``approach`` off the frame, reach the frame, close
the hand); ReachFrame (reach a frame's initial pose plus a world ``offset``); PullDoor or TurnJoint
(sweep the grasped handle or knob along the arc of a revolute joint by ``angle_deg``; with
``turn_hand: true`` the hand also turns with it, otherwise the grasp lets it turn in the hand);
DrillHoles (for each of ``points`` on the drilling target's plane, bring the bit tip ``standoff``
in front of it and push ``depth`` beyond the wall's surface, co-contracting).
"""

import copy
import dataclasses
from dataclasses import dataclass, field
import enum
import json
import math
from pathlib import Path
import sys
import time

import numpy as np
import yaml
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from moca_drake.grasp import AdvanceWithGrasp
from moca_drake.human.synthetic_operator import CloseHand, DriveTo, FollowPath, MakeTasks, Push, ReachPose
from moca_drake.analysis.metrics import (
    BaseMotionMetrics, CommonMetrics, DoorMetrics, DrillingDefinition, ForceMetrics, Holes, LeanMetrics,
    NavigationMetrics, OperatorMetrics, PhaseMetrics, StiffnessMetrics, ToolWeight, ValveMetrics,
)
from moca_drake.models import SCENES
from moca_drake.plant import AddMocaPlant, MocaPlantConfig
from moca_drake.rotations import rotation_to_quaternion
from moca_drake.analysis.signal_log import ExtractLog, SaveLog
from moca_drake.teleoperation import MakeTeleoperationDiagram, OperatorSource, TeleoperationConfig
from moca_drake.errors import InputError

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "examples" / "scenarios"
#: With a live MVN stream, the time without any datagram (s) after which a warning is printed.
NO_SENDER_WARNING_S = 2.0
#: With a live operator, the lag of the simulation behind the wall clock (s) that draws a warning.
LIVE_LAG_WARNING_S = 0.1


@dataclass
class ScenarioConfig:
    name: str
    scene: str
    controller: str = "coupled"
    duration: float = 30.0
    seed: int = 0
    planner_scale: float = 1.0
    # The robot's rotational stiffness in Manipulation (N m/rad; Eq. 17 gives the translational part).
    rotational_stiffness: float = 30.0
    #: The whole-body controller's null-space compensation (WholeBodyImpedanceConfig.nullspace_compensation):
    #: off, the paper's law.
    nullspace_compensation: bool = False
    #: The force a door needs at its handle to keep opening (N; MocaPlantConfig.door_opening_force):
    #: None for the plant's default, 22.2 N, the most an accessible interior door may need (2010 ADA
    #: Standards §404.2.9); 0 for a frictionless hinge.
    door_opening_force: float | None = None
    tasks: list = field(default_factory=list)
    #: Goal of a navigation scenario: (x, y) the base must reach (goal_distance_m is measured).
    goal: tuple | None = None
    #: Success criteria on the metrics: {"min": {metric: bound}, "max": {metric: bound},
    #: "tasks_completed": bool}; every one must hold.
    success: dict = field(default_factory=dict)
    #: Names of the phases (stretches of one mode), in order; their metrics are reported.
    phases: list = field(default_factory=list)
    #: What counts as a hole (moca_drake.analysis.metrics.DrillingDefinition).
    drilling: DrillingDefinition = field(default_factory=DrillingDefinition)
    #: Fields of the TeleoperationConfig the scenario runs with, by dotted path (e.g.
    #: ``tele_impedance.max_stiffness: 2000``, ``admittance.max_velocity: [0.4, 0.4, 1.0]``), applied
    #: after everything else; each must name an existing field and have its type.
    settings: dict = field(default_factory=dict)


def LoadScenario(path: str | Path) -> ScenarioConfig:
    """Reads a scenario YAML; errors name the file and the field."""
    return ScenarioFromData(ReadScenarioData(path), Path(path).stem, str(path))


def ReadScenarioData(path: str | Path) -> dict:
    """A scenario YAML's mapping of fields, unchecked (ScenarioFromData checks it)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: no such scenario file.")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise InputError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: a scenario is a mapping of fields.")
    return data


def _number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


#: The scalar fields of a scenario and what each must be: (check, what it must be).
_SCALARS = {
    "duration": (lambda v: _number(v) and v > 0.0, "a positive number of seconds"),
    "seed": (lambda v: isinstance(v, int) and not isinstance(v, bool) and v >= 0, "an integer, 0 or more"),
    "planner_scale": (lambda v: _number(v) and v > 0.0, "a positive number"),
    "rotational_stiffness": (lambda v: _number(v) and v >= 0.0, "a stiffness in N m/rad, 0 or more"),
    "nullspace_compensation": (lambda v: isinstance(v, bool), "true or false"),
    "door_opening_force": (lambda v: v is None or (_number(v) and v >= 0.0), "a force in N, finite and at least 0"),
}


def ScenarioFromData(data: dict, name: str, source: str) -> ScenarioConfig:
    """A ScenarioConfig from a scenario's mapping of fields, every field checked; errors start
    with ``source`` (the file, or the file and the command line's settings) and name the field."""
    data = dict(data)
    known = set(ScenarioConfig.__dataclass_fields__) - {"name"}
    unknown = set(data) - known
    if unknown:
        raise InputError(f"{source}: unknown field(s) {', '.join(sorted(unknown))}; fields are {', '.join(sorted(known))}.")
    if data.get("scene") not in SCENES:
        raise InputError(f"{source}: scene must be one of {', '.join(SCENES)}, got {data.get('scene')!r}.")
    if data.get("controller", "coupled") not in ("coupled", "decoupled"):
        raise InputError(f"{source}: controller must be coupled or decoupled, got {data.get('controller')!r}.")
    for key, (check, what) in _SCALARS.items():
        if key in data and not check(data[key]):
            raise InputError(f"{source}: {key} is {what}, got {data[key]!r}.")
    if not isinstance(data.get("tasks", []), list):
        raise InputError(f"{source}: tasks must be a list.")
    success = data.get("success", {})
    if not isinstance(success, dict) or set(success) - {"min", "max", "tasks_completed"}:
        raise InputError(f"{source}: success is a mapping with min, max (metric: bound) and tasks_completed.")
    drilling = data.pop("drilling", {}) or {}
    unknown = set(drilling) - set(DrillingDefinition.__dataclass_fields__)
    if unknown:
        raise InputError(f"{source}: drilling has unknown field(s) {', '.join(sorted(unknown))}.")
    settings = data.get("settings", {}) or {}
    if not isinstance(settings, dict):
        raise InputError(f"{source}: settings is a mapping of TeleoperationConfig fields (dotted paths) to values.")
    for key, value in settings.items():
        CheckSetting(key, value, source)
    if settings:
        # The configurations that check themselves (Validate) are checked with the settings applied.
        teleop_config = TeleoperationConfig()
        ApplySettings(teleop_config, settings)
        _ValidateConfigs(teleop_config, source)
    data["settings"] = dict(settings)
    config = ScenarioConfig(name=name, drilling=DrillingDefinition(**drilling), **data)
    if config.goal is not None:
        config.goal = tuple(float(v) for v in config.goal)
    return config


def _setting_target(key: str, source: str):
    """(the dataclass holding the field ``key`` names in a default TeleoperationConfig, the field's
    name); InputError if there is none."""
    parts = key.split(".")
    target = TeleoperationConfig()
    for i, part in enumerate(parts):
        if not dataclasses.is_dataclass(target) or part not in {f.name for f in dataclasses.fields(target)}:
            where = ".".join(parts[:i]) or "TeleoperationConfig"
            names = sorted(f.name for f in dataclasses.fields(target)) if dataclasses.is_dataclass(target) else []
            raise InputError(f"{source}: settings {key!r}: {where} has no field {part!r}"
                             + (f"; its fields are {', '.join(names)}." if names else "."))
        if i == len(parts) - 1:
            return target, part
        target = getattr(target, part)
    raise InputError(f"{source}: settings {key!r}: not a field.")


def CheckSetting(key: str, value, source: str) -> None:
    """Whether ``value`` can be set at TeleoperationConfig's dotted path ``key``: the field exists
    and the value has its type (a number for a number, a list of as many numbers for a list,
    true/false for a flag, text for text; a nested configuration is set field by field)."""
    target, name = _setting_target(key, source)
    current = getattr(target, name)
    if dataclasses.is_dataclass(current) or isinstance(current, enum.Enum):
        raise InputError(f"{source}: settings {key!r} is a {type(current).__name__}; set its fields one by one "
                         f"({key}.FIELD).")
    if isinstance(current, bool):
        ok = isinstance(value, bool)
    elif isinstance(current, (int, float)):
        ok = _number(value) and (isinstance(value, int) or not isinstance(current, int))
    elif isinstance(current, (list, tuple)):
        ok = (isinstance(value, (list, tuple)) and len(value) == len(current)
              and all(_number(v) for v in value))
    elif isinstance(current, str):
        ok = isinstance(value, str)
    elif current is None:
        ok = value is None or _number(value)
    else:
        ok = False
    if not ok:
        raise InputError(f"{source}: settings {key!r} must be like its default {current!r}, got {value!r}.")


def _ValidateConfigs(config, source: str) -> None:
    """Calls Validate() on every nested configuration that has one; InputError with its message."""
    if hasattr(config, "Validate"):
        try:
            config.Validate()
        except ValueError as e:
            raise InputError(f"{source}: {e}") from None
    if dataclasses.is_dataclass(config):
        for f in dataclasses.fields(config):
            value = getattr(config, f.name)
            if dataclasses.is_dataclass(value):
                _ValidateConfigs(value, source)


def ApplySettings(teleop_config: TeleoperationConfig, settings: dict) -> None:
    """Sets the dotted-path fields of ``teleop_config`` (checked by CheckSetting)."""
    for key, value in settings.items():
        target = teleop_config
        *path, name = key.split(".")
        for part in path:
            target = getattr(target, part)
        current = getattr(target, name)
        if isinstance(current, tuple):
            value = tuple(value)
        elif isinstance(current, float):
            value = float(value)
        setattr(target, name, copy.deepcopy(value))


def ScenarioTeleoperationConfig(config: ScenarioConfig, operator_source: OperatorSource,
                                **kwargs) -> TeleoperationConfig:
    """The TeleoperationConfig a scenario runs with (``kwargs`` for TeleoperationConfig's other
    fields, e.g. ``log_period``)."""
    teleop_config = TeleoperationConfig(scene=config.scene, controller=config.controller,
                                        operator_source=operator_source, **kwargs)
    teleop_config.operator.seed = config.seed
    teleop_config.planner.scale = config.planner_scale
    teleop_config.tele_impedance.rotational_stiffness = config.rotational_stiffness
    teleop_config.whole_body.nullspace_compensation = bool(config.nullspace_compensation)
    if config.door_opening_force is not None:
        teleop_config.plant.door_opening_force = float(config.door_opening_force)
    ApplySettings(teleop_config, config.settings)
    return teleop_config


def ScenarioNames() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def ScenarioPath(name: str) -> Path:
    path = SCENARIO_DIR / f"{name}.yaml"
    if not path.is_file():
        raise InputError(f"Unknown scenario {name!r}; the scenarios are: {', '.join(ScenarioNames())}.")
    return path


def _frame(plant, name: str):
    """A frame named ``instance::frame`` or ``frame``."""
    instance, frame = name.split("::") if "::" in name else (None, name)
    if instance is not None:
        return plant.GetFrameByName(frame, plant.GetModelInstanceByName(instance))
    return plant.GetFrameByName(frame)


def _frame_pose(plant, context, name: str) -> RigidTransform:
    return _frame(plant, name).CalcPoseInWorld(context)


def ResolveTasks(entries: list, scene: str, source: str = "tasks") -> list:
    """The operator's tasks, with GraspFrame and PullDoor resolved against the scene's layout."""
    moca = AddMocaPlant(DiagramBuilder(), scene)
    plant = moca.plant
    context = plant.CreateDefaultContext()
    plain, tasks = [], []

    def flush():
        tasks.extend(MakeTasks(plain, source))
        plain.clear()

    for i, entry in enumerate(entries):
        kind = next(iter(entry)) if isinstance(entry, dict) and len(entry) == 1 else None
        fields = (entry or {}).get(kind) or {} if kind else {}
        if kind in ("GraspFrame", "PullDoor", "TurnJoint", "ReachFrame", "DrillHoles"):
            try:
                _resolve_scene_task(plant, context, kind, fields, tasks, flush)
            except InputError:
                raise
            except KeyError as e:
                raise InputError(f"{source}[{i}] ({kind}): missing field {e}.") from None
            except (RuntimeError, TypeError, ValueError) as e:
                raise InputError(f"{source}[{i}] ({kind}): {e}") from None
        else:
            plain.append(entry)
    flush()
    return tasks


def _resolve_scene_task(plant, context, kind: str, fields: dict, tasks: list, flush) -> None:
    """Appends to ``tasks`` the operator's tasks of one task that refers to the scene."""
    if kind == "GraspFrame":
        flush()
        X = _frame_pose(plant, context, fields["frame"])
        q = tuple(rotation_to_quaternion(X.rotation().matrix()))
        approach = np.asarray(fields.get("approach", [-0.08, 0.0, 0.0]), float)
        tasks += [ReachPose(tuple(X.translation() + approach), q, tolerance=0.015, co_contraction=0.1),
                  ReachPose(tuple(X.translation()), q, tolerance=fields.get("tolerance", 0.004)), CloseHand()]
    elif kind in ("PullDoor", "TurnJoint"):
        flush()
        joint = plant.GetJointByName(fields["joint"])
        X_WH = joint.frame_on_parent().CalcPoseInWorld(context)  # the joint's axis: its z
        X = _frame_pose(plant, context, fields["frame"])
        points, quats = [], []
        angle = float(fields.get("angle_deg", 80.0))
        for theta in np.radians(np.linspace(0.0, angle, max(2, int(abs(angle) / 4.0) + 1))):
            X_turn = X_WH @ RigidTransform(RotationMatrix.MakeZRotation(theta)) @ X_WH.inverse() @ X
            points.append(tuple(X_turn.translation()))
            quats.append(rotation_to_quaternion(X_turn.rotation().matrix()))
        tasks.append(FollowPath(tuple(points), tuple(quats) if fields.get("turn_hand", False) else None,
                                speed=fields.get("speed", 0.08),
                                co_contraction=fields.get("co_contraction", 0.5),
                                lag_limit=fields.get("lag_limit", 0.08),
                                timeout=fields.get("timeout", 40.0)))
    elif kind == "ReachFrame":
        flush()
        X = _frame_pose(plant, context, fields["frame"])
        q = tuple(rotation_to_quaternion(X.rotation().matrix()))
        offset = np.asarray(fields.get("offset", [0.0, 0.0, 0.0]), float)
        tasks.append(ReachPose(tuple(X.translation() + offset), q, tolerance=fields.get("tolerance", 0.01),
                               co_contraction=fields.get("co_contraction", 0.1),
                               timeout=fields.get("timeout", 15.0)))
    elif kind == "DrillHoles":
        flush()
        tasks += _drill_tasks(plant, context, fields)


def _drill_tasks(plant, context, fields: dict) -> list:
    """For each point (u, v) of the drilling target's plane: bring the bit tip ``standoff`` in
    front of it, the hand in the drill's grasp orientation (the bit along the target's z), push
    ``depth`` beyond the wall's surface, and draw back."""
    grasp = _frame(plant, fields.get("grasp", "drill::drill_grasp"))
    tip = _frame(plant, fields.get("tool_tip", "drill::drill_bit_tip"))
    X_WT = _frame_pose(plant, context, fields.get("target", "wall::drill_target"))
    R_WG = grasp.CalcPoseInWorld(context).rotation()
    p_GP = tip.CalcPose(context, grasp).translation()
    q = tuple(rotation_to_quaternion(R_WG.matrix()))
    standoff = float(fields.get("standoff", 0.04))
    depth = float(fields.get("depth", 0.02))
    z = X_WT.rotation().col(2)
    tasks = []
    for u, v in fields.get("points", [[0.0, 0.0]]):
        p_tip = X_WT @ np.array([u, v, -standoff])
        p_hand = p_tip - R_WG @ p_GP
        tasks += [ReachPose(tuple(p_hand), q, tolerance=fields.get("tolerance", 0.01), co_contraction=0.2),
                  Push(tuple(z), standoff + depth, duration=float(fields.get("duration", 3.0)),
                       co_contraction=float(fields.get("co_contraction", 0.7)))]
    return tasks


#: The metrics that depend on the wall clock, not on the simulation (they differ from run to run).
TIMING_METRICS = ("realtime_factor", "wall_time_s", "realtime_lag_max_s")

#: The loop's AdvanceTo() chunk: its progress, stop and live-lag checks (and the grasp and sleep
#: checks' restart), the same in the robot's process.
CHUNK_S = 0.05


def RunScenario(config: ScenarioConfig, html: str | Path | None = None, duration: float | None = None,
                metrics_path: str | Path | None = None, log_path: str | Path | None = None,
                plot_path: str | Path | None = None, meshcat=None, progress=None,
                operator: OperatorSource | None = None, reflex: bool = True, warn=None,
                view: str = "follow", overlay=None, processes: int = 1) -> dict:
    """Runs a scenario; returns the metrics, and writes them, the HTML playback, the signal log and
    the figures where asked. ``progress(t, T)`` is called as the simulation advances.

    ``operator`` chooses the operator (default: the synthetic one doing the scenario's tasks). A
    recorded operator plays until the recording ends (or ``duration``); live operators run in real
    time until ``duration``: the Simulator is paced to the wall clock, the largest lag of the
    simulation behind it is reported (metric ``realtime_lag_max_s``) and ``warn(message)`` (default:
    print on stderr) is called when the lag first exceeds LIVE_LAG_WARNING_S and each time it has
    doubled since, since a live operator's motion is then no longer replayed in real time.
    ``reflex=False`` leaves the collision reflex out (TeleoperationConfig.reflex, on by default).
    ``view``: the playback's view: "follow" (the robot kept in view), "robot" (from its camera_link,
    what the paper's operator saw) or "scene" (the scene's fixed view). ``overlay``: what is drawn
    beside the robot in the playback and the live view (moca_drake.overlay.OverlayConfig; default:
    everything). ``processes=2`` steps the simulated MOCA in a process of its own, in lockstep with
    the loop (moca_drake.robot_process: the same results, bit for bit; faster on some two-core
    machines, 1.37x on a Xeon with 2 MiB of L2 per core, not on an EPYC with 512 KiB:
    benchmarks/process_split.py); not with a playback or a live view (their scene is the robot's).
    """
    if processes not in (1, 2):
        raise ValueError(f"RunScenario: processes is 1 or 2, got {processes!r}.")
    if processes == 2 and (html is not None or meshcat is not None):
        raise ValueError("RunScenario: a playback or a live view needs the robot in the loop's process (processes=1).")
    operator_source = operator or OperatorSource()
    tasks = ResolveTasks(config.tasks, config.scene, f"{config.name}.tasks")
    teleop_config = ScenarioTeleoperationConfig(config, operator_source)
    if not reflex:
        teleop_config.reflex = None
    if overlay is not None:
        teleop_config.overlay = overlay
    live_view = meshcat is not None  # the caller shows it: keep it updating while recording
    if html is not None and meshcat is None:
        from moca_drake.visualization import MakeMeshcat

        meshcat = MakeMeshcat(quiet=True)  # a recording only: no "listening at" line
    robot = None
    if processes == 2:
        from moca_drake.robot_process import RobotProcess

        robot = RobotProcess(config.scene, teleop_config.plant, chunk=CHUNK_S, log_period=teleop_config.log_period)
    try:
        return _RunLoop(config, teleop_config, tasks, operator_source, robot, html, duration, metrics_path, log_path,
                        plot_path, meshcat, live_view, progress, warn, view)
    finally:
        if robot is not None:
            robot.Close()


def _RunLoop(config, teleop_config, tasks, operator_source, robot, html, duration, metrics_path, log_path, plot_path,
             meshcat, live_view, progress, warn, view) -> dict:
    warn = warn or (lambda message: print(message, file=sys.stderr, flush=True))
    teleop = MakeTeleoperationDiagram(teleop_config, tasks, meshcat=meshcat,
                                      robot_link=None if robot is None else robot.channel, notify=warn)
    diagram, moca = teleop.diagram, teleop.moca
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    if robot is None:
        plant = moca.plant
        moca.grasp.Initialize(plant.GetMyMutableContextFromRoot(context))
    else:
        from moca_drake.robot_process import AdvanceInLockstep, MergeLogs

        # The plant steps in the robot's process; this one, never stepped, gives the metrics the
        # plant's structure and default poses, and the loop the grasp checks' period.
        scratch = AddMocaPlant(DiagramBuilder(), config.scene, teleop_config.plant)
        plant, check_period = scratch.plant, scratch.grasp.config.update_period
        step = plant.time_step()
    if html is not None:
        from moca_drake.visualization import StartRecording

        StartRecording(meshcat, live=live_view)
    operator = teleop["operator"]
    operator_context = operator.GetMyContextFromRoot(context)
    synthetic = operator_source.kind == "synthetic"
    if duration is not None:
        T = float(duration)
    elif operator_source.kind == "mvnx":
        T = float(operator.duration)
    else:
        T = float(config.duration)
    if robot is not None:
        robot.Connect(moca.measurement, context, T)
    simulator.Initialize()
    if operator_source.live:
        simulator.set_target_realtime_rate(1.0)
        simulator.ResetStatistics()  # pace from now, not from Initialize()
    warn = warn or (lambda message: print(message, file=sys.stderr, flush=True))
    for note in teleop.notes:
        warn(f"moca-drake: note: {note}")
    receiver = getattr(operator, "receiver", None)  # a live MVN stream's
    trigno = getattr(getattr(operator, "emg_source", None), "client", None)  # a live EMG's
    silence_warned, emg_warned = False, False
    lag_max, lag_warned = 0.0, LIVE_LAG_WARNING_S / 2.0
    events, sleep_events, start, t = [], [], time.perf_counter(), 0.0
    while t < T - 1e-9:
        t = min(t + CHUNK_S, T)
        if robot is None:
            events += AdvanceWithGrasp(simulator, t, plant, moca.grasp, moca.sleep, sleep_events)
        else:
            robot.Wait(AdvanceInLockstep, simulator, t, robot.channel, check_period, step)
        if receiver is not None and not silence_warned and t >= NO_SENDER_WARNING_S and receiver.received == 0:
            silence_warned = True
            warn(f"moca-drake: warning: no MVN datagram on {receiver.host}:{receiver.port} in the first "
                 f"{NO_SENDER_WARNING_S:.0f} s (is MVN streaming to this address and port?); the base stays "
                 "stopped until a valid stream arrives.")
        if trigno is not None:
            status = trigno.status()
            bad = status["stalled"] or not status["connected"] or status["flat"]
            if bad and not emg_warned and t >= 0.5:
                emg_warned = True
                what = ("a flat channel (a sensor off or unpaired?)" if status["flat"] else
                        f"no EMG frame for {status['age']:.2f} s" if status["connected"] else "the connection lost")
                warn(f"moca-drake: warning: live EMG: {what} at t = {t:.1f} s; the stiffness is at its floor until "
                     "the EMG is good again.")
            elif not bad:
                emg_warned = False
        if operator_source.live:
            lag = (time.perf_counter() - start) - t  # wall clock minus simulated time since the start
            lag_max = max(lag_max, lag)
            if lag > 2.0 * lag_warned:
                lag_warned = lag
                warn(f"moca-drake: warning: the simulation is {lag:.2f} s behind the live operator at "
                     f"t = {t:.1f} s (the loop runs slower than real time; the operator's motion is "
                     "compressed in simulated time).")
        if progress is not None:
            progress(t, T)
        if synthetic and operator.GetOutputPort("task_index").Eval(operator_context)[0] >= len(tasks) and t > 1.0:
            break
    wall = time.perf_counter() - start
    if trigno is not None:
        trigno.close()  # STOP, then the sockets
    log, columns = ExtractLog(teleop.loggers, context, plant)
    if robot is not None:
        result = robot.Finish(context.get_time())
        events, sleep_events = result["events"], result["sleep_events"]
        MergeLogs(log, columns, result["log"], result["columns"])
    if html is not None:
        from moca_drake.visualization import FollowBase, RobotCameraView, SaveRecordingHtml

        if view == "follow" and "plant_state" in log:
            FollowBase(meshcat, log["t"], log["plant_state"][:, :2])
        elif view == "robot" and "plant_state" in log:
            RobotCameraView(meshcat, log["t"], log["plant_state"][:, :3], _camera_at_origin(plant))
        SaveRecordingHtml(meshcat, html)
    task_log = operator.task_log(operator_context) if synthetic else []
    metrics = ComputeMetrics(config, log, plant, task_log, events, tasks if synthetic else [],
                             moca.arm_effort_limits())
    metrics["operator"] = operator_source.kind
    if teleop.calibration is not None:
        c = teleop.calibration
        metrics["calibration"] = {"source": c.source, "stature_m": round(float(c.body.subject.height), 3),
                                  "tracks_legs": c.tracks_legs, "frames": c.frames, "waited_s": c.waited_s}
    if operator_source.kind == "mvnx":
        # The recording's end is its end: the frames after it are not implausible ones.
        end = float(operator.duration) + float(operator.frame_period)
        metrics["recording_duration_s"] = round(float(operator.duration), 3)
        if context.get_time() > end:
            metrics["recording_ended_s"] = round(end, 3)
            metrics.update(OperatorMetrics(log, until=end))
    if operator_source.kind in ("mvnx", "stream") and not operator_source.emg and operator_source.trigno is None:
        metrics["no_emg"] = True  # the stiffness stays at the tele-impedance's floor
    metrics["sleep_events"] = [(round(t0, 2), e) for t0, e in sleep_events]
    metrics["wall_time_s"] = round(wall, 2)
    metrics["realtime_factor"] = round(float(context.get_time()) / wall, 3)
    if operator_source.live:
        metrics["realtime_lag_max_s"] = round(lag_max, 3)
    if metrics_path is not None:
        Path(metrics_path).parent.mkdir(parents=True, exist_ok=True)
        Path(metrics_path).write_text(json.dumps(metrics, indent=2))
    if log_path is not None:
        SaveLog(log_path, log, columns, metadata=metrics)
    if plot_path is not None:
        from moca_drake.analysis.figures import PlotRun

        PlotRun(log, metrics, plot_path)
    return metrics


def _camera_at_origin(plant):
    """camera_link's pose in the world with the base at the origin (x = y = ψ = 0)."""
    context = plant.CreateDefaultContext()
    q = plant.GetPositions(context)
    for name in ("base_x", "base_y", "base_yaw"):
        q[plant.GetJointByName(name).position_start()] = 0.0
    plant.SetPositions(context, q)
    return plant.GetFrameByName("camera_link").CalcPoseInWorld(context)


def ComputeMetrics(config: ScenarioConfig, log: dict, plant, task_log, events, tasks, effort_limits) -> dict:
    """The metrics of a run (moca_drake.analysis.metrics) and its success by the scenario's criteria."""
    metrics = {"scenario": config.name, "scene": config.scene, "controller": config.controller, "seed": config.seed,
               "nullspace_compensation": bool(config.nullspace_compensation),
               "door_opening_force_N": (MocaPlantConfig.door_opening_force if config.door_opening_force is None
                                        else float(config.door_opening_force)),
               "settings": dict(config.settings)}
    metrics.update(CommonMetrics(log, effort_limits))
    metrics["tasks"] = [{"task": name, "start_s": round(t0, 2), "end_s": round(t1, 2), "completed": ok}
                        for _, name, t0, t1, ok in task_log]
    metrics["tasks_total"] = len(tasks)
    metrics["tasks_completed"] = all(entry[4] for entry in task_log) and len(task_log) == len(tasks)
    metrics["grasp_events"] = [(round(t0, 2), e) for t0, e in events]
    metrics.update(ForceMetrics(log))
    metrics.update(StiffnessMetrics(log))
    metrics.update(BaseMotionMetrics(log, plant))
    metrics.update(LeanMetrics(log, plant))
    base = log["plant_state"][:, :3]
    course = [tuple(base[0, :2])] + [(task.x, task.y) for task in tasks if isinstance(task, DriveTo)]
    if config.scene == "navigation":
        metrics.update(NavigationMetrics(log, course, task_log))
    if config.goal is not None:
        metrics["goal_distance_m"] = round(float(np.hypot(*(base[-1, :2] - np.asarray(config.goal)))), 3)
    if plant.HasJointNamed("closet_door_hinge"):
        metrics.update(DoorMetrics(log, plant))
    if plant.HasJointNamed("valve_joint"):
        metrics.update(ValveMetrics(log, plant))
    if plant.HasModelInstanceNamed("drill"):
        weight = ToolWeight(log, task_log, events)
        metrics["tool_weight_N"] = None if weight is None else round(weight, 2)
        grasps = [t0 for t0, e in events if e.startswith("grasp:drill::")]
        if grasps:  # the stiffness the operator set while taking the drill (the second before)
            window = (log["t"] >= grasps[0] - 1.0) & (log["t"] <= grasps[0])
            diag = np.median(log["stiffness"][window][:, [0, 7, 14]], axis=0)
            metrics["stiffness_at_drill_grasp_N_per_m"] = {a: round(float(diag[i]), 1) for i, a in enumerate("xyz")}
        holes = Holes(log, plant, config.drilling)
        metrics["holes"] = len(holes)
        metrics["hole_list"] = holes
        if holes and "stiffness_N_per_m" in holes[0]:
            metrics["stiffness_while_drilling_N_per_m"] = {
                a: round(float(np.median([h["stiffness_N_per_m"][a] for h in holes])), 1) for a in "xyz"}
        if "tool_force" in log:
            z = plant.GetFrameByName("drill_target").CalcPoseInWorld(plant.CreateDefaultContext()).rotation().col(2)
            metrics["peak_drill_force_N"] = round(float(np.max(log["tool_force"][:, :3] @ z)), 2)
    if config.phases:
        metrics["phases"] = PhaseMetrics(log, plant, config.phases, events, config.drilling)
    failures = []
    for key, bound in (config.success.get("min") or {}).items():
        if metrics.get(key) is None or metrics[key] < bound:
            failures.append(f"{key} = {metrics.get(key)} < {bound}")
    for key, bound in (config.success.get("max") or {}).items():
        if metrics.get(key) is None or metrics[key] > bound:
            failures.append(f"{key} = {metrics.get(key)} > {bound}")
    if config.success.get("tasks_completed", False) and not metrics["tasks_completed"]:
        failures.append("not every task was completed")
    metrics["success"] = not failures
    metrics["failures"] = failures
    return metrics

"""Scenario files: a YAML file names the scene, the controller, the operator and the tasks; this
module reads and checks one and turns it into the loop's configuration and the operator's tasks.

Scenario YAML (``examples/scenarios/<name>.yaml``)::

    scene: door_opening        # a scene of models/scenes
    controller: coupled        # or decoupled
    duration: 50.0             # s of simulated time
    seed: 0                    # the synthetic operator's seed
    planner_scale: 2.0         # robot motion per hand motion
    rotational_stiffness: 15.0 # N m/rad, beside the tele-impedance's translational stiffness
    success:                   # every criterion must hold; metric names as in ScenarioRun.Metrics()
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
import math
from pathlib import Path

import numpy as np
import yaml
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

from moca_drake.human.operator_tasks import CloseHand, FollowPath, MakeTask, Push, ReachPose
from moca_drake.analysis.metrics import (
    DrillingDefinition,
)
from moca_drake.plant.models import SCENES
from moca_drake.plant.moca_plant import AddMocaPlant
from moca_drake.rotations import rotation_to_quaternion
from moca_drake.devices.operator_source import OperatorSource
from moca_drake.teleoperation import TeleoperationConfig
from moca_drake.errors import InputError

#: The scenarios shipped with the project (examples/scenarios/NAME.yaml, beside the package in the
#: source checkout it is installed from with pip install -e).
SCENARIO_DIR = Path(__file__).resolve().parents[2] / "examples" / "scenarios"


@dataclass
class ScenarioConfig:
    """A scenario: its scene, controller, operator's seed and tasks, duration and success criteria
    (the YAML format: the module docstring; LoadScenario reads one)."""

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
    #: Where the scenario came from (its file), for the errors that name it; not a YAML field.
    source: str = ""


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
        mark = getattr(e, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
        problem = getattr(e, "problem", None) or str(e).splitlines()[0]
        raise InputError(f"{path}: not valid YAML{where}: {problem}.") from None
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
    known = set(ScenarioConfig.__dataclass_fields__) - {"name", "source"}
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
    for i, entry in enumerate(data.get("tasks") or []):  # the operator's own (scene tasks: ResolveTasks)
        if not (isinstance(entry, dict) and len(entry) == 1 and next(iter(entry)) in SCENE_TASKS):
            MakeTask(entry, f"{source}: tasks[{i}]")
    config = ScenarioConfig(name=name, drilling=DrillingDefinition(**drilling), source=source, **data)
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
    """The names of the shipped scenarios (SCENARIO_DIR), sorted."""
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def ScenarioPath(name: str) -> Path:
    """The YAML file of the shipped scenario ``name``; InputError naming the ones there are."""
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


#: The tasks resolved against the scene's layout (the module docstring); the others are the operator's.
SCENE_TASKS = ("GraspFrame", "PullDoor", "TurnJoint", "ReachFrame", "DrillHoles")


def ResolveTasks(entries: list, scene: str, source: str = "tasks") -> list:
    """The operator's tasks, with GraspFrame and PullDoor resolved against the scene's layout."""
    moca = AddMocaPlant(DiagramBuilder(), scene)
    plant = moca.plant
    context = plant.CreateDefaultContext()
    plain, tasks = [], []

    def flush():
        tasks.extend(MakeTask(entry, f"{source}[{i}]") for i, entry in plain)
        plain.clear()

    for i, entry in enumerate(entries):
        kind = next(iter(entry)) if isinstance(entry, dict) and len(entry) == 1 else None
        fields = (entry or {}).get(kind) or {} if kind else {}
        if kind in SCENE_TASKS:
            try:
                _resolve_scene_task(plant, context, kind, fields, tasks, flush)
            except InputError:
                raise
            except KeyError as e:
                raise InputError(f"{source}[{i}] ({kind}): missing field {e}.") from None
            except (RuntimeError, TypeError, ValueError) as e:
                raise InputError(f"{source}[{i}] ({kind}): {e}") from None
        else:
            plain.append((i, entry))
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

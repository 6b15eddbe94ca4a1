"""Scenarios: a YAML file names the scene, the controller, the operator and the tasks; running one
simulates the whole loop (moca_drake.teleoperation) and measures the outcome on the plant.

Scenario YAML (``examples/scenarios/<name>.yaml``)::

    scene: door_opening        # a scene of models/scenes
    controller: coupled        # or decoupled
    duration: 50.0             # s of simulated time
    seed: 0                    # the synthetic operator's seed
    planner_scale: 2.0         # robot motion per hand motion
    tasks:                     # the synthetic operator's tasks, in order
      - DriveTo: {x: 0.12, y: 0.0, tolerance: 0.04}
      - EnterManipulation: {}
      - GraspFrame: {frame: closet::closet_handle_grasp, approach: [-0.08, 0.0, 0.0]}
      - PullDoor: {joint: closet_door_hinge, frame: closet::closet_handle_grasp, angle_deg: 75}
      - OpenHand: {}

Besides the operator's own tasks (moca_drake.human.synthetic_operator), two tasks are resolved
against the scene: GraspFrame (reach ``approach`` off the frame, reach the frame, close the hand)
and PullDoor (sweep the grasped handle along the hinge's arc; with ``turn_hand: true`` the hand also
turns with the handle, otherwise the robot's rotational compliance lets it follow).
"""

from dataclasses import dataclass, field
import json
import math
from pathlib import Path
import time

import numpy as np
import yaml
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from moca_drake.grasp import AdvanceWithGrasp
from moca_drake.human.synthetic_operator import CloseHand, FollowPath, MakeTasks, ReachPose
from moca_drake.models import SCENES
from moca_drake.plant import AddMocaPlant
from moca_drake.rotations import rotation_to_quaternion
from moca_drake.teleoperation import MakeTeleoperationDiagram, TeleoperationConfig

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "examples" / "scenarios"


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
    tasks: list = field(default_factory=list)
    #: Goal of a navigation scenario: (x, y) the base must reach, and the tolerance (m).
    goal: tuple | None = None
    goal_tolerance: float = 0.1


def LoadScenario(path: str | Path) -> ScenarioConfig:
    """Reads a scenario YAML; errors name the file and the field."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"No scenario file {path}.")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as e:
        raise ValueError(f"{path}: not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a scenario is a mapping of fields.")
    known = set(ScenarioConfig.__dataclass_fields__) - {"name"}
    unknown = set(data) - known
    if unknown:
        raise ValueError(f"{path}: unknown field(s) {', '.join(sorted(unknown))}; fields are {', '.join(sorted(known))}.")
    if data.get("scene") not in SCENES:
        raise ValueError(f"{path}: scene must be one of {', '.join(SCENES)}, got {data.get('scene')!r}.")
    if data.get("controller", "coupled") not in ("coupled", "decoupled"):
        raise ValueError(f"{path}: controller must be coupled or decoupled, got {data.get('controller')!r}.")
    if not isinstance(data.get("tasks", []), list):
        raise ValueError(f"{path}: tasks must be a list.")
    config = ScenarioConfig(name=path.stem, **data)
    if config.goal is not None:
        config.goal = tuple(float(v) for v in config.goal)
    return config


def ScenarioNames() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def ScenarioPath(name: str) -> Path:
    path = SCENARIO_DIR / f"{name}.yaml"
    if not path.is_file():
        raise ValueError(f"Unknown scenario {name!r}; the scenarios are: {', '.join(ScenarioNames())}.")
    return path


def _frame_pose(plant, context, name: str) -> RigidTransform:
    instance, frame = name.split("::") if "::" in name else (None, name)
    f = plant.GetFrameByName(frame, plant.GetModelInstanceByName(instance)) if instance else plant.GetFrameByName(frame)
    return f.CalcPoseInWorld(context)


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
        if kind == "GraspFrame":
            flush()
            X = _frame_pose(plant, context, fields["frame"])
            q = tuple(rotation_to_quaternion(X.rotation().matrix()))
            approach = np.asarray(fields.get("approach", [-0.08, 0.0, 0.0]), float)
            tasks += [ReachPose(tuple(X.translation() + approach), q, tolerance=0.015, co_contraction=0.1),
                      ReachPose(tuple(X.translation()), q, tolerance=fields.get("tolerance", 0.004)), CloseHand()]
        elif kind == "PullDoor":
            flush()
            joint = plant.GetJointByName(fields["joint"])
            X_WH = joint.frame_on_parent().CalcPoseInWorld(context)  # hinge axis: its z
            X = _frame_pose(plant, context, fields["frame"])
            points, quats = [], []
            for theta in np.radians(np.linspace(0.0, float(fields.get("angle_deg", 80.0)), 18)):
                X_turn = X_WH @ RigidTransform(RotationMatrix.MakeZRotation(theta)) @ X_WH.inverse() @ X
                points.append(tuple(X_turn.translation()))
                quats.append(rotation_to_quaternion(X_turn.rotation().matrix()))
            tasks.append(FollowPath(tuple(points), tuple(quats) if fields.get("turn_hand", False) else None,
                                    speed=fields.get("speed", 0.08),
                                    co_contraction=fields.get("co_contraction", 0.5),
                                    timeout=fields.get("timeout", 40.0)))
        else:
            plain.append(entry)
    flush()
    return tasks


def RunScenario(config: ScenarioConfig, html: str | Path | None = None, duration: float | None = None,
                metrics_path: str | Path | None = None) -> dict:
    """Runs a scenario; returns the metrics (and writes them, and the HTML playback, if asked)."""
    tasks = ResolveTasks(config.tasks, config.scene, f"{config.name}.tasks")
    teleop_config = TeleoperationConfig(scene=config.scene, controller=config.controller)
    teleop_config.operator.seed = config.seed
    teleop_config.planner.scale = config.planner_scale
    teleop_config.tele_impedance.rotational_stiffness = config.rotational_stiffness
    meshcat = None
    if html is not None:
        from moca_drake.visualization import MakeMeshcat, SaveRecordingHtml, StartRecording

        meshcat = MakeMeshcat()
    teleop = MakeTeleoperationDiagram(teleop_config, tasks, meshcat=meshcat)
    diagram, moca = teleop.diagram, teleop.moca
    plant = moca.plant
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    moca.grasp.Initialize(plant_context)
    if meshcat is not None:
        StartRecording(meshcat)
    simulator.Initialize()
    T = float(duration if duration is not None else config.duration)
    operator = teleop["operator"]
    observer = teleop["external_torque_observer"]
    mode_switch = teleop["mode_switch"]
    limiter = teleop["torque_rate_limiter"]
    samples = {"t": [], "base": [], "wrench": [], "mode": [], "tau": [], "door": []}
    door = plant.GetJointByName("closet_door_hinge") if plant.HasJointNamed("closet_door_hinge") else None
    events, start, t = [], time.perf_counter(), 0.0
    limits = moca.arm_effort_limits()
    while t < T - 1e-9:
        t = min(t + 0.05, T)
        events += AdvanceWithGrasp(simulator, t, plant, moca.grasp)
        samples["t"].append(t)
        samples["base"].append(plant.GetPositions(plant_context, moca.summit_xl).copy())
        samples["wrench"].append(observer.GetOutputPort("ee_wrench_estimated").Eval(observer.GetMyContextFromRoot(context)).copy())
        samples["mode"].append(float(mode_switch.GetOutputPort("mode").Eval(mode_switch.GetMyContextFromRoot(context))[0]))
        samples["tau"].append(limiter.GetOutputPort("torque_out").Eval(limiter.GetMyContextFromRoot(context)).copy())
        samples["door"].append(math.degrees(door.get_angle(plant_context)) if door is not None else 0.0)
        if operator.GetOutputPort("task_index").Eval(operator.GetMyContextFromRoot(context))[0] >= len(tasks) and t > 1.0:
            break
    wall = time.perf_counter() - start
    if meshcat is not None:
        SaveRecordingHtml(meshcat, html)
    base = np.array(samples["base"])
    wrench = np.array(samples["wrench"])
    modes = np.array(samples["mode"])
    log = operator.task_log(operator.GetMyContextFromRoot(context))
    metrics = {
        "scenario": config.name,
        "scene": config.scene,
        "controller": config.controller,
        "sim_time_s": round(float(context.get_time()), 3),
        "wall_time_s": round(wall, 2),
        "realtime_factor": round(float(context.get_time()) / wall, 3),
        "mode_switches": int(np.sum(np.abs(np.diff(modes)) > 0.5)),
        "max_torque_ratio": round(float(np.max(np.abs(np.array(samples["tau"])) / limits)), 4),
        "tasks": [{"task": name, "start_s": round(t0, 2), "end_s": round(t1, 2), "completed": ok}
                  for _, name, t0, t1, ok in log],
        "tasks_completed": all(entry[4] for entry in log) and len(log) == len(tasks),
        "base_final": [round(float(v), 4) for v in base[-1]],
        "base_travel_m": round(float(np.sum(np.linalg.norm(np.diff(base[:, :2], axis=0), axis=1))), 3),
        "grasp_events": [(round(t0, 2), e) for t0, e in events],
    }
    manip = modes > 0.5
    if manip.any():
        metrics["peak_force_N"] = {axis: round(float(np.max(np.abs(wrench[manip, i]))), 2) for i, axis in enumerate("xyz")}
        metrics["rms_force_N"] = {axis: round(float(np.sqrt(np.mean(wrench[manip, i] ** 2))), 2) for i, axis in enumerate("xyz")}
    if door is not None:
        metrics["door_angle_deg"] = round(float(np.max(samples["door"])), 1)
        metrics["door_angle_final_deg"] = round(float(samples["door"][-1]), 1)
    success = metrics["tasks_completed"]
    if config.goal is not None:
        d = float(np.hypot(base[-1, 0] - config.goal[0], base[-1, 1] - config.goal[1]))
        metrics["goal_distance_m"] = round(d, 3)
        success = success and d <= config.goal_tolerance
    if config.scene == "door_opening":
        success = metrics["door_angle_deg"] >= 70.0  # the door turned on its hinge far enough
    metrics["success"] = bool(success)
    if metrics_path is not None:
        Path(metrics_path).parent.mkdir(parents=True, exist_ok=True)
        Path(metrics_path).write_text(json.dumps(metrics, indent=2))
    return metrics

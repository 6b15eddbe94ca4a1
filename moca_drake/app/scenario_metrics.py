"""A scenario run's metrics from its log (moca_drake.analysis.metrics) and its success by the
scenario's criteria: what ScenarioRun.Metrics() returns, beside the run's own timing and the
operator's figures (moca_drake.app.scenarios)."""

import numpy as np

from moca_drake.analysis.metrics import (
    BaseMotionMetrics, CommonMetrics, DoorMetrics, ForceMetrics, Holes, LeanMetrics,
    NavigationMetrics, PhaseMetrics, StiffnessMetrics, ToolWeight, ValveMetrics,
)
from moca_drake.app.scenario_config import ScenarioConfig
from moca_drake.human.operator_tasks import DriveTo
from moca_drake.plant.moca_plant import MocaPlantConfig
from moca_drake.plant.protective_field import ProtectiveFieldConfig


def ScenarioMetrics(config: ScenarioConfig, log: dict, plant, task_log, events, tasks, effort_limits) -> dict:
    """The metrics of a run (moca_drake.analysis.metrics) and its success by the scenario's criteria."""
    metrics = {"scenario": config.name, "scene": config.scene, "controller": config.controller, "seed": config.seed,
               "nullspace_compensation": bool(config.nullspace_compensation),
               "door_opening_force_N": (MocaPlantConfig.door_opening_force if config.door_opening_force is None
                                        else float(config.door_opening_force)),
               "reflected_inertia": bool(config.settings.get("plant.reflected_inertia",
                                                             MocaPlantConfig.reflected_inertia)),
               "protective_field": bool(config.settings.get("plant.protective_field.enabled",
                                                            ProtectiveFieldConfig.enabled)),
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
    if "platform_contact" in log:
        # The platform pressing on the scene (furniture, walls): how long, and how hard at most.
        f = log["platform_contact"][:, 3]
        period = float(np.median(np.diff(log["t"]))) if len(log["t"]) > 1 else 0.0
        metrics["platform_contact_s"] = round(float(np.count_nonzero(f > 0.0)) * period, 2)
        metrics["platform_contact_force_max_N"] = round(float(np.max(f)), 1) if len(f) else 0.0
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

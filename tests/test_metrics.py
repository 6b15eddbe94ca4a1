"""The metric definitions of moca_drake.analysis.metrics on logs whose answer is known by construction."""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from moca_drake.analysis.metrics import (
    BaseMotionMetrics, DrillingDefinition, Holes, NavigationMetrics, PhaseSegments, ToolWeight,
)
from moca_drake.plant.moca_plant import AddMocaPlant

RATE = 50.0


def _log(n, **signals):
    log = {"t": np.arange(n) / RATE}
    log.update(signals)
    return log


@pytest.fixture(scope="module")
def drilling_plant():
    return AddMocaPlant(DiagramBuilder(), "wall_drilling").plant


def _presses(plant, presses):
    """A tool_force log: each press (start s, duration s, normal force N, (u, v) on the target)."""
    X_WT = plant.GetFrameByName("drill_target").CalcPoseInWorld(plant.CreateDefaultContext())
    n = int(RATE * (max(s + d for s, d, _, _ in presses) + 1.0))
    tool = np.full((n, 6), np.nan)
    tool[:, :3] = 0.0
    t = np.arange(n) / RATE
    for start, duration, force, (u, v) in presses:
        k = (t >= start) & (t < start + duration)
        tool[k, :3] = force * X_WT.rotation().col(2)
        tool[k, 3:] = X_WT @ np.array([u, v, 0.0])
    return _log(n, tool_force=tool)


def test_holes_need_force_duration_and_the_target(drilling_plant):
    d = DrillingDefinition()
    presses = [
        (1.0, 1.5, 15.0, (0.0, 0.0)),    # a hole
        (4.0, 0.6, 15.0, (0.0, 0.0)),    # too short
        (6.0, 1.5, 8.0, (0.0, 0.0)),     # too weak
        (9.0, 1.5, 15.0, (0.25, 0.0)),   # off the target square
        (12.0, 3.5, 20.0, (0.05, 0.02)),  # one long press: one hole, not three
    ]
    holes = Holes(_presses(drilling_plant, presses), drilling_plant, d)
    assert [h["start_s"] for h in holes] == [1.0, 12.0]
    assert holes[0]["force_N"] == pytest.approx(15.0)
    assert holes[1]["position_m"] == pytest.approx([0.05, 0.02], abs=1e-6)
    assert holes[1]["duration_s"] == pytest.approx(3.5 - 1 / RATE, abs=1e-6)


def test_a_press_interrupted_is_not_a_hole(drilling_plant):
    presses = [(1.0, 0.7, 15.0, (0.0, 0.0)), (1.7, 0.1, 5.0, (0.0, 0.0)), (1.8, 0.7, 15.0, (0.0, 0.0))]
    assert Holes(_presses(drilling_plant, presses), drilling_plant, DrillingDefinition()) == []


def test_tool_weight_is_the_change_of_fz_across_the_grasp():
    n = int(10 * RATE)
    t = np.arange(n) / RATE
    wrench = np.zeros((n, 6))
    wrench[:, 2] = np.where(t < 3.0, 1.5, 1.5 - 19.62)  # an observer offset of 1.5 N, then the drill
    task_log = [(0, "CloseHand", 2.5, 3.3, True), (1, "ReachPose", 3.3, 5.0, True), (2, "Wait", 5.0, 6.5, True)]
    weight = ToolWeight(_log(n, ee_wrench_estimated=wrench), task_log, [(3.05, "grasp:drill::drill_grasp")])
    assert weight == pytest.approx(19.62, abs=1e-9)
    assert ToolWeight(_log(n, ee_wrench_estimated=wrench), task_log, []) is None


def test_phase_segments():
    modes = np.array([0, 0, 1, 1, 1, 0, 1], float)[:, None]
    assert PhaseSegments({"mode": modes}) == [(0, 0, 1), (1, 2, 4), (0, 5, 5), (1, 6, 6)]


def test_navigation_path_error_lean_angle_and_drift():
    n = 500
    t = np.arange(n) / RATE
    state = np.zeros((n, 6))  # x, y, yaw, then velocities
    state[:, 0] = np.minimum(0.2 * t, 1.5)
    state[:, 1] = 0.05  # 5 cm to the left of the course all the way
    state[:, 3] = np.where(0.2 * t < 1.5, 0.2, 0.0)
    tau = np.zeros((n, 3))
    tau[:, 0] = np.where(0.2 * t < 1.5, 8.0, 0.0)
    tau[:, 1] = np.where(0.2 * t < 1.5, 8.0 * np.tan(np.radians(10.0)), 0.0)  # leaning 10° off the motion
    log = _log(n, plant_state=state, virtual_torque=tau, mode=np.zeros((n, 1)))
    state[t >= 9.0, 0] += 0.004 * (t[t >= 9.0] - 9.0)  # creeping 4 mm/s during the second wait
    m = NavigationMetrics(log, [(0.0, 0.0), (2.0, 0.0)], [(0, "Wait", 8.0, 8.9, True), (1, "Wait", 9.0, 9.5, True)])
    assert m["path_error_max_m"] == pytest.approx(0.05) and m["path_error_rms_m"] == pytest.approx(0.05)
    assert m["lean_motion_angle_deg"]["median"] == pytest.approx(10.0, abs=0.1)
    assert m["dead_zone_drift_m"] == pytest.approx(0.004 * 0.48, abs=1e-4)  # the worst wait


def test_base_motion_metrics_select_manipulation_with_the_base_moving(drilling_plant):
    """Only the samples in Manipulation with the base faster than 2 cm/s count: there the TCP is
    3 mm and 4 mm (RMS 3.54 mm, max 4 mm) off its target and the force 5 N; elsewhere 1 m and 100 N,
    which must not show."""
    plant = drilling_plant
    n = 100
    t = np.arange(n) * 0.02
    mode = np.zeros((n, 1))
    mode[40:80] = 1.0
    # The drilling scene's state: the drill's floating joint has 7 positions and 6 velocities.
    state = np.zeros((n, plant.num_positions() + plant.num_velocities()))
    state[30:70, plant.num_positions() + plant.GetJointByName("base_x").velocity_start()] = 0.1  # samples 30-69
    pose = np.zeros((n, 7))
    target = np.zeros((n, 7))
    target[:, 0] = 1.0
    pose[40:70, 0] = np.where(np.arange(40, 70) % 2 == 0, 0.997, 0.996) + 0.0
    wrench = np.zeros((n, 6))
    wrench[:, 2] = 100.0
    wrench[40:70, 2] = 5.0
    log = {"t": t, "mode": mode, "plant_state": state, "ee_pose": pose, "ee_pose_desired": target,
           "ee_wrench_estimated": wrench}
    m = BaseMotionMetrics(log, plant)
    assert m["base_moving_s"] == pytest.approx(30 * 0.02)
    assert m["base_moving_tcp_error_m"]["max"] == pytest.approx(0.004, abs=1e-6)
    assert m["base_moving_tcp_error_m"]["rms"] == pytest.approx(np.sqrt((0.003 ** 2 + 0.004 ** 2) / 2), abs=1e-4)
    assert m["base_moving_force_N"] == {"rms": 5.0, "max": 5.0}
    assert BaseMotionMetrics({**log, "mode": np.zeros((n, 1))}, plant) == {}

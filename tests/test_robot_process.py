"""The simulated robot in a process of its own (moca_drake/robot_process.py): the loop's results
are those of the one-process loop bit for bit, and a failure on either side ends both with the
robot's own message."""

import os

import numpy as np
import pytest

from pydrake.systems.analysis import Simulator

from moca_drake.robot_process import AdvanceInLockstep, Channel, RobotProcess, RobotProcessError
from moca_drake.scenarios import (TIMING_METRICS, LoadScenario, ResolveTasks, RunScenario, ScenarioPath,
                                  ScenarioTeleoperationConfig)
from moca_drake.teleoperation import MakeTeleoperationDiagram, OperatorSource



@pytest.fixture
def robot_files(monkeypatch):
    """The files of every RobotProcess started in the test (its shared memory, its job and its
    result): a list, filled as they start. Other tests' processes (pytest-xdist) are not in it."""
    started = []
    original = RobotProcess.__init__

    def recording(self, *args, **kwargs):
        original(self, *args, **kwargs)
        started.extend([self.channel.path, self._job, self._job + ".result"])

    monkeypatch.setattr(RobotProcess, "__init__", recording)
    return started


def _left(files) -> list:
    return [f for f in files if os.path.exists(f)]


def _run(name, duration, processes, tmp_path):
    log = tmp_path / f"{name}_{processes}.npz"
    metrics = RunScenario(LoadScenario(ScenarioPath(name)), duration=duration, processes=processes, log_path=log)
    return metrics, np.load(log)


# The grasp at 6.2 s, then the wheel turned against its 2 N m of friction (53° by 9 s).
@pytest.mark.parametrize("name, duration", [("valve_turning", 9.0)])
def test_two_processes_give_the_one_process_results_exactly(name, duration, tmp_path, robot_files):
    """The same scenario, the robot in the loop's process and in its own: every metric and every
    logged sample (the plant's whole state included; the grasp, and the wheel turned through 30°
    and more against its friction, in the window) equal, not merely close: the split changes
    where the plant steps, not what it computes."""
    one, log_one = _run(name, duration, 1, tmp_path)
    two, log_two = _run(name, duration, 2, tmp_path)
    assert sorted(log_one.files) == sorted(log_two.files)
    assert "plant_state" in log_two.files  # the robot's part of the log, merged
    for key in log_one.files:
        if log_one[key].dtype.kind == "f":
            assert log_one[key].shape == log_two[key].shape, key
            np.testing.assert_array_equal(log_one[key], log_two[key], err_msg=key)
    differing = {k: (one[k], two.get(k)) for k in one if k not in TIMING_METRICS and str(one[k]) != str(two.get(k))}
    assert not differing
    assert one["grasp_events"] == two["grasp_events"] and one["grasp_events"], "the window holds a grasp"
    assert one["valve_angle_deg"] == two["valve_angle_deg"] >= 30.0  # and the turn against the friction
    assert robot_files and not _left(robot_files)  # the shared memory and the job's files removed


def test_an_error_in_the_robot_process_is_raised_in_the_loop_with_its_message(robot_files):
    """A scene the robot's process cannot build: the loop's wait ends with that process's error
    (its type and message), not with a hang or a bare 'process died'."""
    with pytest.raises(RobotProcessError, match=r"in the robot's process: .*no_such_scene"):
        with RobotProcess("no_such_scene", None, timeout=30.0) as robot:
            robot.Wait(robot.channel.wait_state, 0.0)
    assert robot_files and not _left(robot_files)


def test_a_robot_process_left_without_its_loop_ends(tmp_path):
    """The robot's side of the channel waits for a command that never comes: once the loop's
    process is gone (here: a parent pid that is not its own), the wait ends with an error naming
    the loop's process, within its liveness check, not at the timeout."""
    path = str(tmp_path / "channel")
    loop_side = Channel(path, create=True, timeout=30.0)
    robot_side = Channel(path, timeout=30.0)
    robot_side.peer_alive = lambda: False
    robot_side.peer_name = "the loop's process"
    robot_side.put_state(0.0, np.zeros(26))
    np.testing.assert_array_equal(loop_side.wait_state(0.0), np.zeros(26))
    with pytest.raises(RobotProcessError, match="the loop's process has ended"):
        robot_side.wait_command(0.0)
    assert robot_side.waited < 1.0
    robot_side.close()
    loop_side.close()
    assert not os.path.exists(path)


def test_two_processes_end_with_the_loop_and_refuse_a_playback(robot_files):
    """A run with the robot in its own process ends at the loop's time and leaves nothing behind
    (the shared memory, the job's files); a playback, whose scene is the robot's, is refused with
    processes=2 by name."""
    config = LoadScenario(ScenarioPath("navigation"))
    with pytest.raises(ValueError, match="processes=1"):
        RunScenario(config, duration=0.1, processes=2, html="never.html")
    metrics = RunScenario(config, duration=0.3, processes=2)
    assert metrics["sim_time_s"] == pytest.approx(0.3, abs=1e-9)
    assert robot_files and not _left(robot_files)


def test_a_robot_process_that_dies_mid_run_ends_the_loop_with_a_clear_error(robot_files):
    """The robot's process killed while the loop runs: the loop's wait for its next state ends
    with an error naming the robot's process (within its 10 ms liveness check), not a hang."""
    import time

    config = LoadScenario(ScenarioPath("navigation"))
    teleop_config = ScenarioTeleoperationConfig(config, OperatorSource())
    with RobotProcess(config.scene, teleop_config.plant, timeout=30.0) as robot:
        teleop = MakeTeleoperationDiagram(teleop_config, ResolveTasks(config.tasks, config.scene),
                                          robot_link=robot.channel)
        simulator = Simulator(teleop.diagram)
        robot.Connect(teleop.moca.measurement, simulator.get_mutable_context(), 10.0)
        simulator.Initialize()
        robot.Wait(AdvanceInLockstep, simulator, 0.1, robot.channel, 0.01)
        robot._process.kill()
        start = time.perf_counter()
        with pytest.raises(RobotProcessError, match=r"in the robot's process: it ended \(killed by signal 9\)"):
            robot.Wait(AdvanceInLockstep, simulator, 0.2, robot.channel, 0.01)
        assert time.perf_counter() - start < 5.0
    assert robot_files and not _left(robot_files)

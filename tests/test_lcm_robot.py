"""The loop split over Drake's LCM messages (moca_drake.devices.lcm_robot, moca_drake.app.lcm_sim): in one
process over ``memq://``, and as the README's two terminals, two processes over udpm on this
machine (nothing leaves it: ttl=0)."""

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

import drake as lcmtypes
from moca_drake.devices.lcm_robot import CHANNELS, AddLcmInterface, AddLcmRobotInterface
from moca_drake.plant.models import Q_READY
from moca_drake.plant.controller_plant import MakeMocaControllerPlant
from moca_drake.robot.cartesian_impedance_base import CartesianImpedanceConfig
from moca_drake.app.scenario_config import LoadScenario, ResolveTasks, ScenarioPath, ScenarioTeleoperationConfig
from moca_drake.teleoperation import MakeTeleoperationDiagram
from moca_drake.devices.operator_source import OperatorSource


def test_in_lockstep_each_status_is_answered_by_the_command_computed_from_it():
    """The controller's and the simulated robot's ends of the seam in one process over ``memq://``
    (the same systems as `run --robot lcm` and `lcm-sim`, the robot's link stepping the
    controller when it waits): each status is answered by exactly one command, which carries its
    utime, none is sent twice, the controller ticks once per status, and the torque the robot
    reports applying over a cycle is the command that answered the status before it."""
    from moca_drake.app.lcm_controller import MakeLcmController
    from moca_drake.app.lcm_sim import RunLcmSim

    scenario = LoadScenario(ScenarioPath("navigation"))
    lcm = DrakeLcm("memq://")
    simulator, teleop, stepper, tasks, source = MakeLcmController(scenario, lcm)
    seen = []
    lcm.Subscribe(CHANNELS["status"], lambda data: seen.append(lcmtypes.lcmt_panda_status.decode(data)))
    lcm.Subscribe(CHANNELS["command"], lambda data: seen.append(lcmtypes.lcmt_panda_command.decode(data)))

    def poll(timeout):
        stepper.step(0.0)
        lcm.HandleSubscriptions(0)

    result = RunLcmSim(scenario.scene, "memq://", 1.5, lcm=lcm, poll=poll)
    assert result["ended"] == "duration" and result["sim_time_s"] == pytest.approx(1.5)
    link = result["link"]
    assert link["statuses"] == link["commands"] == stepper.ticks == 1500 and link["resent"] == 0
    kinds = [type(m).__name__ for m in seen]
    assert kinds == ["lcmt_panda_status", "lcmt_panda_command"] * 1500  # strictly one after the other
    statuses, commands = seen[0::2], seen[1::2]
    assert all(c.utime == s.utime for s, c in zip(statuses, commands))
    assert [s.robot_utime for s in statuses] == [1000 * k for k in range(1500)]  # the robot's clock: 1 ms a status
    for before, status in zip(commands[:-1], statuses[1:]):
        assert status.joint_torque == before.joint_torque  # applied over the cycle it answered, unchanged
    assert statuses[-1].robot_mode == lcmtypes.lcmt_panda_status.kMove
    assert statuses[-1].control_command_success_rate == 1.0


def _status(utime, q, v):
    msg = lcmtypes.lcmt_panda_status()
    msg.utime = utime
    msg.num_joints = 7
    msg.joint_position, msg.joint_velocity = list(q), list(v)
    for name in ("joint_position_desired", "joint_velocity_desired", "joint_acceleration_desired", "joint_torque",
                 "joint_torque_desired", "joint_torque_external"):
        setattr(msg, name, [0.0] * 7)
    return msg.encode()


def _base_status(utime, x):
    msg = lcmtypes.lcmt_drake_signal()
    msg.dim, msg.val, msg.coord, msg.timestamp = 6, list(x), ["x", "y", "yaw", "vx", "vy", "wz"], utime
    return msg.encode()


def test_a_stalled_status_gives_the_safe_command():
    """The controllers alone, their robot's status published by the test: no command before the
    first status; then the arm moving at 0.3 rad/s per joint; when the status stops, within the
    20 ms timeout and the torque-rate limit the command is the safe one, gravity compensation
    plus joint damping at the last measured state, g(q) - D v (computed here from the controller's
    model plant), where before it was not; and the base's command comes to zero."""
    scenario = LoadScenario(ScenarioPath("navigation"))
    tasks = ResolveTasks(scenario.tasks, scenario.scene, "tasks")
    lcm = DrakeLcm("memq://")
    config = ScenarioTeleoperationConfig(scenario, OperatorSource())
    config.reflex = None  # the status below moves the arm without moving it: the observer would see a collision
    teleop = MakeTeleoperationDiagram(config, tasks, add_robot=lambda builder: AddLcmRobotInterface(builder, lcm))
    builder = DiagramBuilder()
    builder.AddNamedSystem("controller", teleop.diagram)
    AddLcmInterface(builder, lcm)
    simulator = Simulator(builder.Build())
    commands, base_commands = [], []
    lcm.Subscribe(CHANNELS["command"], lambda data: commands.append(lcmtypes.lcmt_panda_command.decode(data)))
    lcm.Subscribe(CHANNELS["base_command"], lambda data: base_commands.append(lcmtypes.lcmt_drake_signal.decode(data)))
    simulator.Initialize()
    simulator.AdvanceTo(0.05)
    assert commands == []  # no status yet: nothing is sent
    v = np.full(7, 0.3)
    bad = lcmtypes.lcmt_drake_signal()  # a base status with the wrong names: refused and counted
    bad.dim, bad.val, bad.coord, bad.timestamp = 3, [1.0, 2.0, 3.0], ["a", "b", "c"], 1
    lcm.Publish(CHANNELS["base_status"], bad.encode())
    simulator.AdvanceTo(0.052)  # the subscriber keeps the newest message: let the decoder see this one
    for k in range(1500):
        lcm.Publish(CHANNELS["status"], _status(k * 1000, Q_READY, v))
        lcm.Publish(CHANNELS["base_status"], _base_status(k * 1000, np.zeros(6)))
        simulator.AdvanceTo(0.052 + (k + 1) * 1e-3)
    controller = MakeMocaControllerPlant().plant
    plant_context = controller.CreateDefaultContext()
    controller.SetPositions(plant_context, np.concatenate([np.zeros(3), Q_READY]))
    gravity = -controller.CalcGravityGeneralizedForces(plant_context)[3:]
    safe = gravity - np.asarray(CartesianImpedanceConfig().safe_joint_damping) * v
    before = np.array(commands[-1].joint_torque)
    assert np.max(np.abs(before - safe)) > 0.5  # the live command is not the safe one
    moving = max(abs(m.val[0]) + abs(m.val[1]) for m in base_commands[-50:])
    simulator.AdvanceTo(simulator.get_context().get_time() + 0.2)  # the status has stopped
    after = np.array(commands[-1].joint_torque)
    np.testing.assert_allclose(after, safe, atol=1e-6)
    assert base_commands[-1].val == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)
    assert moving > 0.01  # the operator leans from 1 s on: the base was being driven
    watchdog = teleop["lcm_robot_status"]
    lost, losses = watchdog.GetOutputPort("link_status").Eval(watchdog.GetMyContextFromRoot(simulator.get_context()))
    assert lost == 1.0 and losses >= 1.0
    decoder = teleop["lcm_robot_status"]
    assert decoder.GetOutputPort("rejected").Eval(decoder.GetMyContextFromRoot(simulator.get_context()))[0] == 1.0


@pytest.mark.parametrize("url", ["garbage", "udpm://10.1.2.3:7667", "udpm://239.255.76.67", "tcp://localhost:1"])
@pytest.mark.parametrize("command", [["lcm-sim", "door_opening"], ["run", "door_opening", "--robot", "lcm", "--quiet"]])
def test_a_bad_lcm_url_is_one_line_and_exit_2(command, url, capsys):
    """Before anything runs or is printed (LCM itself only prints "invalid URL" and goes on with a
    dead link): one line naming --lcm-url, exit code 2, on both sides of the link."""
    from moca_drake.app.cli import main

    capsys.readouterr()
    assert main(command + ["--lcm-url", url]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"moca-drake: --lcm-url {url}: ") and "Traceback" not in err[0]


def test_an_lcm_that_does_not_loop_back_is_refused(monkeypatch):
    """A URL LCM accepts whose messages never come back (no multicast route on this machine): the
    self-test's message is not received within SELF_TEST_S, and OpenLcm refuses it by name."""
    from moca_drake.devices import lcm_robot
    from moca_drake.errors import InputError

    class Deaf:
        def __init__(self, url):
            self.url = url

        def Subscribe(self, channel, handler):
            return None

        def Publish(self, channel, data):
            pass  # lost: no route

        def HandleSubscriptions(self, timeout_ms):
            return 0

    monkeypatch.setattr(lcm_robot, "DrakeLcm", Deaf)
    monkeypatch.setattr(lcm_robot, "SELF_TEST_S", 0.05)
    with pytest.raises(InputError, match=r"--lcm-url udpm://239\.255\.76\.67:7667\?ttl=0: a message published there "
                                         r"did not come back"):
        lcm_robot.OpenLcm("udpm://239.255.76.67:7667?ttl=0")


def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class _RobotClock:
    """The simulated robot's clock as another process on the link sees it: robot_utime of the
    newest arm status on ``url``."""

    def __init__(self, url):
        self.lcm = DrakeLcm(url)
        self.t = -1.0
        self.lcm.Subscribe(CHANNELS["status"], self._on)

    def _on(self, data):
        self.t = lcmtypes.lcmt_panda_status.decode(data).robot_utime * 1e-6

    def wait_until(self, t, processes, timeout):
        """Until the robot's simulated time reaches ``t``; fails if a process ends or ``timeout``
        (s of wall clock) passes first."""
        import time

        deadline = time.monotonic() + timeout
        while self.t < t:
            ended = [p for p in processes if p.poll() is not None]
            if ended or time.monotonic() > deadline:
                _reap(*processes)
                pytest.fail(f"the robot's time reached {self.t:.3f} s of {t} s; "
                            + "; ".join(f"{' '.join(p.args[3:5])} exit {p.returncode}: {p.communicate()}" for p in processes))
            self.lcm.HandleSubscriptions(20)


def _start(scene_or_scenario, url, *extra):
    import subprocess
    import sys

    cli = [sys.executable, "-m", "moca_drake.app.cli"]
    sim = subprocess.Popen(cli + ["lcm-sim", scene_or_scenario, "--lcm-url", url], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    ctl = subprocess.Popen(cli + ["run", scene_or_scenario, "--robot", "lcm", "--lcm-url", url, "--quiet", *extra],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return sim, ctl


def _reap(*processes):
    for p in processes:
        if p.poll() is None:
            p.kill()
        p.wait()


@pytest.mark.parametrize("killed", ["lcm-sim", "controller", "controller by Ctrl-C", "lcm-sim by Ctrl-C"])
def test_when_one_side_of_the_lcm_link_dies_the_other_ends_with_a_reason(killed, tmp_path):
    """The README's two terminals as two processes over udpm on this machine: once the robot's
    simulated time has passed 1 s, one is killed (SIGKILL); the other ends on its own with exit
    code 1 and says why. The controller's side ends ROBOT_GONE_S after the robot's status stops
    and prints its summary (FAILED, the reason); lcm-sim commands_gone_s after the commands stop.
    Ctrl-C (SIGINT) of either ends it with its summary (the controller's --metrics written up to
    then), and the other as if it had been killed. The bound in wall-clock seconds is generous (a busy machine); the reasons are exact."""
    import signal
    import time

    from moca_drake.devices.lcm_robot import ROBOT_GONE_S
    from moca_drake.app.lcm_sim import LcmSimConfig

    url = f"udpm://239.255.76.67:{_free_udp_port()}?ttl=0"
    clock = _RobotClock(url)
    metrics = tmp_path / "metrics.json"
    sim, ctl = _start("navigation", url, "--duration", "60", "--metrics", str(metrics))
    try:
        clock.wait_until(1.0, (sim, ctl), timeout=240.0)  # both started, commanding and answering
        victim, survivor = (sim, ctl) if killed.startswith("lcm-sim") else (ctl, sim)
        if killed == "controller by Ctrl-C":
            ctl.send_signal(signal.SIGINT)
            out, err = ctl.communicate(timeout=30.0)
            assert ctl.returncode == 1 and "FAILED" in out and "ended: interrupted (Ctrl-C) at t = " in out, (out, err)
            assert "Traceback" not in err
            written = __import__("json").loads(metrics.read_text())
            assert written["ended"].startswith("interrupted (Ctrl-C)") and written["sim_time_s"] >= 1.0
        elif killed == "lcm-sim by Ctrl-C":
            sim.send_signal(signal.SIGINT)
            sim_out, sim_err = sim.communicate(timeout=30.0)
            assert sim.returncode == 1 and "Traceback" not in sim_err, sim_err
            assert __import__("json").loads(sim_out)["ended"].startswith("interrupted (Ctrl-C) at t = ")
        else:
            victim.send_signal(signal.SIGKILL)
        start = time.perf_counter()
        out, err = survivor.communicate(timeout=30.0)
        elapsed = time.perf_counter() - start
    finally:
        _reap(sim, ctl)
    assert survivor.returncode == 1, (out, err)
    assert elapsed < max(ROBOT_GONE_S, LcmSimConfig().commands_gone_s) + 5.0
    if killed.startswith("lcm-sim"):
        assert "navigation over LCM" in out and "FAILED" in out and "ended: the robot's status stopped" in out
    else:
        reason = [line for line in err.splitlines() if "ended:" in line]
        assert len(reason) == 1 and "the arm's commands stopped" in reason[0], err


def test_the_two_terminal_door_opens_through_stalls_of_either_side():
    """The README's lab flow, `lcm-sim door_opening` and `run door_opening --robot lcm` as two
    processes over udpm, beside the suite's other worker: mid-pull (the handle is grasped at
    about 6.5 s of the robot's time and released at about 20.5 s) the controller is stopped
    (SIGSTOP) for 150 ms at 9 s and lcm-sim at 13 s. In lockstep both are ridden out: the door
    turns past 70° as in one process, the controller reports SUCCESS (its tasks done) and exit 0,
    and lcm-sim then ends on its own, the commands stopped, with the door's angle."""
    import json
    import signal
    import time

    url = f"udpm://239.255.76.67:{_free_udp_port()}?ttl=0"
    clock = _RobotClock(url)
    sim, ctl = _start("door_opening", url)
    try:
        for t, victim in ((9.0, ctl), (13.0, sim)):
            clock.wait_until(t, (sim, ctl), timeout=600.0)
            victim.send_signal(signal.SIGSTOP)
            time.sleep(0.15)
            victim.send_signal(signal.SIGCONT)
        out, err = ctl.communicate(timeout=600.0)
        sim_out, sim_err = sim.communicate(timeout=30.0)
    finally:
        _reap(sim, ctl)
    assert ctl.returncode == 0 and "door_opening over LCM" in out and "SUCCESS" in out, (out, err)
    result = json.loads(sim_out)
    assert sim.returncode == 1 and result["ended"].startswith("the arm's commands stopped"), (sim_out, sim_err)
    assert result["closet_door_hinge_deg"] >= 70.0, result
    assert [e for _, e in result["grasp_events"]] == ["grasp:closet::closet_handle_grasp",
                                                       "release:closet::closet_handle_grasp"], result
    link = result["link"]
    assert link["longest_wait_s"] >= 0.1  # the controller's stall was waited out, not skipped
    assert link["lost_cycles"] == 0

"""The loop split over Drake's LCM messages (moca_drake.lcm_robot), on an in-process LCM
(``memq://``): nothing leaves the machine."""

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

import drake as lcmtypes
from moca_drake.grasp import AdvanceWithGrasp
from moca_drake.lcm_robot import CHANNELS, AddLcmInterface, MakeLcmSplitDiagram
from moca_drake.plant import Q_READY, MakeMocaControllerPlant
from moca_drake.robot.cartesian_impedance_base import CartesianImpedanceConfig
from moca_drake.scenarios import LoadScenario, ResolveTasks, ScenarioPath, ScenarioTeleoperationConfig
from moca_drake.teleoperation import MakeTeleoperationDiagram, OperatorSource


def test_the_door_opens_with_the_loop_split_over_lcm():
    """The door scenario with the controllers and the simulated robot joined only by the LCM
    channels: the door turns past 70° as in the one-process loop, and the link is never lost once
    the first status has come."""
    scenario = LoadScenario(ScenarioPath("door_opening"))
    tasks = ResolveTasks(scenario.tasks, scenario.scene, "tasks")
    lcm = DrakeLcm("memq://")
    diagram, teleop, moca = MakeLcmSplitDiagram(ScenarioTeleoperationConfig(scenario, OperatorSource()), tasks, lcm)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = moca.plant.GetMyMutableContextFromRoot(context)
    moca.grasp.Initialize(plant_context)
    simulator.Initialize()
    hinge = moca.plant.GetJointByName("closet_door_hinge")
    watchdog = teleop["lcm_status_watchdog"]
    largest, t = 0.0, 0.0
    while t < 21.0 and largest < 70.0:  # the one-process loop passes 70° at about 19 s
        t += 0.5
        AdvanceWithGrasp(simulator, t, moca.plant, moca.grasp, moca.sleep, [])
        largest = max(largest, float(np.degrees(hinge.get_angle(plant_context))))
    assert largest >= 70.0
    lost, losses = watchdog.GetOutputPort("link_status").Eval(watchdog.GetMyContextFromRoot(context))
    assert lost == 0.0 and losses == 0.0  # the first status comes at the first step: no loss after it
    assert teleop["panda_command_publisher"].published >= int(1000 * t) - 1  # every millisecond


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
    teleop = MakeTeleoperationDiagram(config, tasks, lcm=lcm)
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
    watchdog = teleop["lcm_status_watchdog"]
    lost, losses = watchdog.GetOutputPort("link_status").Eval(watchdog.GetMyContextFromRoot(simulator.get_context()))
    assert lost == 1.0 and losses >= 1.0
    decoder = teleop["base_status_decoder"]
    assert decoder.GetOutputPort("rejected").Eval(decoder.GetMyContextFromRoot(simulator.get_context()))[0] == 1.0


@pytest.mark.parametrize("url", ["garbage", "udpm://10.1.2.3:7667", "udpm://239.255.76.67", "tcp://localhost:1"])
@pytest.mark.parametrize("command", [["lcm-sim", "door_opening"], ["run", "door_opening", "--robot", "lcm", "--quiet"]])
def test_a_bad_lcm_url_is_one_line_and_exit_2(command, url, capsys):
    """Before anything runs or is printed (LCM itself only prints "invalid URL" and goes on with a
    dead link): one line naming --lcm-url, exit code 2, on both sides of the link."""
    from moca_drake.cli import main

    capsys.readouterr()
    assert main(command + ["--lcm-url", url]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"moca-drake: --lcm-url {url}: ") and "Traceback" not in err[0]


def test_an_lcm_that_does_not_loop_back_is_refused(monkeypatch):
    """A URL LCM accepts whose messages never come back (no multicast route on this machine): the
    self-test's message is not received within SELF_TEST_S, and OpenLcm refuses it by name."""
    from moca_drake import lcm_robot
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


@pytest.mark.parametrize("killed", ["lcm-sim", "controller"])
def test_when_one_side_of_the_lcm_link_dies_the_other_ends_with_a_reason(killed):
    """The README's two terminals as two processes over udpm on this machine: once both run, one is
    killed (SIGKILL); the other ends on its own with exit code 1 and says why. The controller's side
    ends ROBOT_GONE_S after the robot's status stops and prints its summary (FAILED, the reason);
    lcm-sim ends 0.1 s after the commands stop. Bounds in wall-clock seconds are generous (a busy
    machine); the reasons are exact."""
    import signal
    import subprocess
    import sys
    import time

    from moca_drake.lcm_robot import ROBOT_GONE_S

    url = f"udpm://239.255.76.67:{_free_udp_port()}?ttl=0"
    cli = [sys.executable, "-m", "moca_drake.cli"]
    sim = subprocess.Popen(cli + ["lcm-sim", "navigation", "--lcm-url", url], stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    ctl = subprocess.Popen(cli + ["run", "navigation", "--robot", "lcm", "--lcm-url", url, "--duration", "60",
                                  "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        time.sleep(12.0)  # both started, the controller commanding, the robot answering
        assert sim.poll() is None and ctl.poll() is None
        victim, survivor = (sim, ctl) if killed == "lcm-sim" else (ctl, sim)
        victim.send_signal(signal.SIGKILL)
        start = time.perf_counter()
        out, err = survivor.communicate(timeout=30.0)
        elapsed = time.perf_counter() - start
    finally:
        for p in (sim, ctl):
            if p.poll() is None:
                p.kill()
            p.wait()
    assert survivor.returncode == 1, (out, err)
    assert elapsed < ROBOT_GONE_S + 5.0
    if killed == "lcm-sim":
        assert "navigation over LCM" in out and "FAILED" in out and "ended: the robot's status stopped" in out
    else:
        reason = [line for line in err.splitlines() if "ended:" in line]
        assert len(reason) == 1 and "the arm's commands stopped" in reason[0], err

"""The simulated Panda's end of the LCM seam (moca_drake.app.lcm_sim) against a client written from the
message definitions alone (Drake's lcmt_panda_status and lcmt_panda_command), in this process
over ``memq://``: what it applies, what it refuses, and the strict mode's timing."""

import math
import re

import numpy as np
import pytest
from pydrake.lcm import DrakeLcm

import drake as lcmtypes
from moca_drake.devices.lcm_robot import CHANNELS
from moca_drake.app.lcm_sim import DRIVER_DAMPING, ArmModel, RunLcmSim
from moca_drake.plant.controller_plant import MakeMocaControllerPlant

GRAVITY = ArmModel().gravity


class Client:
    """Answers the newest status with ``torque(status)`` (None: no answer), stamped ``stamp(status)``."""

    def __init__(self, lcm, torque, stamp=lambda status: status.utime, mode=None, num=7):
        self.lcm, self.torque, self.stamp = lcm, torque, stamp
        self.mode = lcmtypes.lcmt_panda_status.CONTROL_MODE_TORQUE if mode is None else mode
        self.num = num
        self.statuses, self.answered = [], None
        lcm.Subscribe(CHANNELS["status"], lambda data: self.statuses.append(lcmtypes.lcmt_panda_status.decode(data)))

    def poll(self, timeout):
        self.lcm.HandleSubscriptions(0)
        if not self.statuses or self.statuses[-1].utime == self.answered:
            return
        status = self.statuses[-1]
        tau = self.torque(status)
        if tau is None:
            return
        msg = lcmtypes.lcmt_panda_command()
        msg.utime = int(self.stamp(status))
        msg.num_joint_position = msg.num_joint_velocity = 0
        msg.joint_position = msg.joint_velocity = []
        msg.num_joint_torque = self.num
        msg.joint_torque = [float(v) for v in tau][: self.num]
        msg.control_mode_expected = self.mode
        self.lcm.Publish(CHANNELS["command"], msg.encode())
        self.answered = status.utime
        self.lcm.HandleSubscriptions(0)


def _answer_until_it_exits(sim, lcm, client, deadline, timeout=30.0):
    """The client answering ``sim``'s statuses (a lcm-sim process) until it exits or ``deadline``
    (time.monotonic()) passes; its (stdout, stderr); the process killed if it is still there."""
    import time

    try:
        while sim.poll() is None and time.monotonic() < deadline:
            lcm.HandleSubscriptions(2)
            client.poll(0.0)
        return sim.communicate(timeout=timeout)
    finally:
        if sim.poll() is None:
            sim.kill()
        sim.wait()


def _hold(status):
    q, v = np.array(status.joint_position), np.array(status.joint_velocity)
    return GRAVITY(q) - 5.0 * v


def _run(client, duration, strict=False):
    return RunLcmSim("empty", "memq://", duration, lcm=client.lcm, poll=client.poll, strict=strict)


@pytest.mark.parametrize("case, why", [
    ("position mode", rf"control_mode_expected {lcmtypes.lcmt_panda_status.CONTROL_MODE_POSITION}, not torque "
                      rf"\({lcmtypes.lcmt_panda_status.CONTROL_MODE_TORQUE}\)"),
    ("six torques", r"num_joint_torque 6: the Panda has 7 joints"),
    ("NaN", r"joint_torque\[2\] = nan is not finite"),
    ("joint 1 at 150 N m", r"joint_torque\[0\] = 150 N m beyond the Panda's limit of 87 N m \(tau_J_range_violation\)"),
    ("joint 6 at 30 N m", r"joint_torque\[5\] = 30 N m beyond the Panda's limit of 12 N m"),
])
def test_a_command_the_arm_cannot_take_stops_it_with_the_reason(case, why):
    """Held for 50 ms by gravity compensation, then one bad command: the run ends (no exception)
    with the reason named and the arm is not given the torque: the next status reports the hold
    torque, and the robot's mode is Reflex."""
    lcm = DrakeLcm("memq://")
    bad_at = 50

    def torque(status):
        tau = _hold(status)
        if len(client.statuses) > bad_at:
            if case == "NaN":
                tau[2] = math.nan
            elif case == "joint 1 at 150 N m":
                tau[0] = 150.0
            elif case == "joint 6 at 30 N m":
                tau[5] = 30.0
            elif case == "position mode":
                client.mode = lcmtypes.lcmt_panda_status.CONTROL_MODE_POSITION
            elif case == "six torques":
                client.num = 6
        return tau

    client = Client(lcm, torque)
    result = _run(client, 0.5)
    lcm.HandleSubscriptions(0)  # the statuses sent once stopped, which nothing waited for
    assert result["ended"].startswith(f"a command refused at t = {bad_at * 1e-3:.3f} s: ")
    assert re.search(why, result["ended"]), result["ended"]
    at, after = client.statuses[bad_at], client.statuses[bad_at + 1]  # the torque over the cycle of `at`
    assert after.robot_mode == lcmtypes.lcmt_panda_status.kReflex
    q, v = np.array(at.joint_position), np.array(at.joint_velocity)
    np.testing.assert_allclose(after.joint_torque, GRAVITY(q) - DRIVER_DAMPING * v, atol=1e-9)
    assert result["sim_time_s"] <= bad_at * 1e-3 + 0.05 + 1e-9  # ended at the next check (50 ms), not after 0.5 s


def test_held_by_gravity_compensation_the_arm_stays_still_in_lockstep():
    """The client's gravity compensation over the status it answers holds the arm still (the
    simulated arm's gravity torque is the controllers' model's): 1 s in lockstep, every status
    answered, the joints within 1 mrad of where they started."""
    lcm = DrakeLcm("memq://")
    client = Client(lcm, _hold)
    result = _run(client, 1.0)
    assert result["ended"] == "duration" and result["link"]["statuses"] == 1000 == result["link"]["commands"]
    q0, q1 = np.array(client.statuses[0].joint_position), np.array(client.statuses[-1].joint_position)
    assert np.max(np.abs(q1 - q0)) < 1e-3


def test_in_lockstep_a_lost_answer_is_asked_for_again_and_a_late_one_holds_the_time():
    """The client drops its answer to the 100th status (a lost datagram) and answers the 200th
    80 ms late: the robot sends the 100th status again after resend_s and goes on; the simulated
    time does not move while it waits, and no cycle is lost."""
    import time

    lcm = DrakeLcm("memq://")
    dropped = []

    def torque(status):
        n = len(client.statuses)
        if n == 100 and not dropped:
            dropped.append(status.utime)
        if dropped and status.utime == dropped[0] and sum(s.utime == dropped[0] for s in client.statuses) == 1:
            return None  # lost: answered only when the status comes again
        if n == 200:
            time.sleep(0.08)
        return _hold(status)

    client = Client(lcm, torque)
    result = _run(client, 0.3)
    link = result["link"]
    assert result["ended"] == "duration" and link["statuses"] == 300 and link["resent"] == 1
    assert link["lost_cycles"] == 0 and link["longest_wait_s"] >= 0.08
    robot_times = [s.robot_utime for s in client.statuses]
    assert robot_times[99] == robot_times[100] == 99_000  # the same status, sent again
    assert sorted(set(robot_times)) == [1000 * k for k in range(300)]


def test_strict_reuses_the_torque_of_a_lost_cycle_and_stops_after_20():
    """--strict: the client answers the first 100 statuses and then none. For 20 cycles the arm is
    given the last torque again (FCI's behaviour for torque commands); the 21st lost cycle stops
    it with communication_constraints_violation."""
    lcm = DrakeLcm("memq://")
    client = Client(lcm, lambda status: _hold(status) if len(client.statuses) <= 100 else None)
    result = _run(client, 0.5, strict=True)
    assert result["ended"].startswith("communication_constraints_violation at t = 0.120 s: 21 cycles in a row")
    last = client.statuses[100].joint_torque  # applied over the cycle of the 100th status
    for status in client.statuses[101:121]:
        assert status.joint_torque == last
    # The 21 cycles after the client fell silent, and any of the first 100 whose answer a busy
    # machine delivered after the 1 ms deadline: the status's success rate (the last 100 cycles)
    # counts those.
    late = round(100 * (1.0 - client.statuses[100].control_command_success_rate))
    assert late <= 10
    assert result["link"]["lost_cycles"] == 21 + late


def test_strict_drops_an_expired_command_for_the_drivers_damping():
    """--strict: commands stamped 0.2 s before the status they answer (beyond the driver's
    expire_sec of 0.1 s) are dropped; the arm falls back to gravity compensation plus the driver's
    joint damping, not the torque commanded."""
    lcm = DrakeLcm("memq://")
    client = Client(lcm, lambda status: _hold(status) + (1.0 if len(client.statuses) > 50 else 0.0),
                    stamp=lambda status: status.utime - (200_000 if len(client.statuses) > 50 else 0))
    result = _run(client, 0.2, strict=True)
    assert result["ended"] == "duration" and result["link"]["expired"] >= 140
    for at, after in zip(client.statuses[60:150], client.statuses[61:151]):  # the torque over the cycle of `at`
        q, v = np.array(at.joint_position), np.array(at.joint_velocity)
        np.testing.assert_allclose(after.joint_torque, GRAVITY(q) - DRIVER_DAMPING * v, atol=1e-9)


def test_over_udpm_a_client_of_the_message_definitions_holds_the_arm_then_an_over_limit_torque_stops_it():
    """`lcm-sim empty` in its own process, the client in this one over udpm (the message
    definitions alone, and the arm's gravity torque from the controllers' model): the status is
    stamped as drake-franka-driver's (utime the wall clock, robot_utime the robot's 1 ms clock,
    torque mode, Idle then Move); 1 s of gravity compensation holds the arm within 1 mrad; then a
    torque of 150 N m on joint 1 is refused: lcm-sim ends with exit code 1 and the reason on one
    line, no traceback, and the torque was never applied. In lockstep, lcm-sim told to wait up to
    60 s for a command (--commands-timeout), so that a busy machine cannot change the outcome; the
    real arm's timing (--strict) is tested in-process above, where
    the client answers within the cycle."""
    import json
    import subprocess
    import sys
    import time

    from test_lcm_robot import _free_udp_port

    url = f"udpm://239.255.76.67:{_free_udp_port()}?ttl=0"
    sim = subprocess.Popen([sys.executable, "-m", "moca_drake.app.cli", "lcm-sim", "empty", "--lcm-url", url,
                            "--commands-timeout", "60"],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lcm = DrakeLcm(url)
    client = Client(lcm, lambda status: None)
    wall_start = time.time()
    try:
        deadline = time.monotonic() + 240.0
        while not client.statuses:  # lcm-sim starting (imports, the plant)
            assert time.monotonic() < deadline and sim.poll() is None, sim.communicate()
            lcm.HandleSubscriptions(20)
        client.torque = lambda status: _hold(status) if status.robot_utime < 1_000_000 else (
            np.r_[150.0, _hold(status)[1:]])
        out, err = _answer_until_it_exits(sim, lcm, client, deadline)
    finally:
        if sim.poll() is None:
            sim.kill()
        sim.wait()
    first, statuses = client.statuses[0], client.statuses
    assert first.robot_mode == lcmtypes.lcmt_panda_status.kIdle and first.control_mode == \
        lcmtypes.lcmt_panda_status.CONTROL_MODE_TORQUE
    assert abs(first.utime * 1e-6 - wall_start) < 240.0  # the wall clock in µs, as the driver stamps it
    held = [s for s in statuses if 0 < s.robot_utime <= 1_000_000]
    assert held and all(s.robot_mode == lcmtypes.lcmt_panda_status.kMove for s in held)
    cycles = sorted({s.robot_utime for s in held})  # a status unanswered in time is sent again
    assert np.all(np.diff(cycles) == 1000) and cycles[-1] - cycles[0] >= 998_000  # every cycle, 1 ms apart
    q0, q1 = np.array(held[0].joint_position), np.array(held[-1].joint_position)
    assert np.max(np.abs(q1 - q0)) < 1e-3
    assert max(abs(s.joint_torque[0]) for s in statuses) < 87.0  # the 150 N m never applied
    assert sim.returncode == 1 and "Traceback" not in err, err
    result = json.loads(out)
    assert "joint_torque[0] = 150 N m beyond the Panda's limit of 87 N m" in result["ended"]
    reason = [line for line in err.splitlines() if "ended:" in line]
    assert len(reason) == 1 and "tau_J_range_violation" in reason[0]


def test_the_external_torque_in_the_status_is_what_the_arms_model_does_not_explain():
    """joint_torque_external, as the robot estimates it from its model (M v̇ + C v - τ_g - τ over
    each cycle, the controllers' model of the same files): held by gravity compensation it is zero
    to 0.01 N m; falling under zero torque it stays within 0.05 N m while the joints speed up as
    the arm's dynamics have them from rest, q̈ = M(q₀)⁻¹ τ_g(q₀) (the drives' reflected inertia
    included; over the first 0.1 s within 20 %: M and τ_g change little), gravity and the inertial
    terms, tens of N m, cancelling; and it becomes large once the falling arm meets what the model
    lacks (its joint limits, the floor)."""
    lcm = DrakeLcm("memq://")
    held = Client(lcm, _hold)
    _run(held, 0.3)
    assert np.abs([s.joint_torque_external for s in held.statuses[2:]]).max() < 0.01
    lcm = DrakeLcm("memq://")
    falling = Client(lcm, lambda status: np.zeros(7))
    _run(falling, 1.5)
    external = np.abs([s.joint_torque_external for s in falling.statuses])
    speed = np.abs([s.joint_velocity for s in falling.statuses]).max(axis=1)
    free = slice(3, 100)  # the first 0.1 s, before any joint reaches its limit
    q0 = np.array(falling.statuses[0].joint_position)
    plant = MakeMocaControllerPlant().plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, np.concatenate([np.zeros(3), q0]))
    M, tau_g = plant.CalcMassMatrix(context)[3:, 3:], plant.CalcGravityGeneralizedForces(context)[3:]
    t = 1e-6 * (falling.statuses[free.stop - 1].robot_utime - falling.statuses[0].robot_utime)
    expected = np.abs(np.linalg.solve(M, tau_g)).max() * t
    assert external[free].max() < 0.05
    assert 0.8 * expected < speed[free].max() < 1.2 * expected, (speed[free].max(), expected)
    assert external.max() > 10.0


@pytest.mark.parametrize("value", ["0", "-1", "nan", "inf"])
def test_a_commands_timeout_that_is_no_time_is_refused(value, capsys):
    """lcm-sim --commands-timeout: one line naming the option, exit code 2, before anything runs."""
    from moca_drake.app.cli import main

    assert main(["lcm-sim", "empty", "--commands-timeout", value]) == 2
    err = capsys.readouterr().err
    assert "--commands-timeout" in err and err.count("\n") == 1 and "Traceback" not in err


@pytest.mark.parametrize("cut", [0, 5, 20, 60])
def test_a_command_cut_short_stops_the_arm_with_the_reason(cut):
    """Held for 50 ms, then the bytes of a command cut after ``cut`` bytes (lcmtypes' decode raises
    struct.error for those, not ValueError): the run ends, no exception, with the reason, and the
    arm is not given anything of it."""
    lcm = DrakeLcm("memq://")

    def torque(status):
        if len(client.statuses) > 50:
            msg = lcmtypes.lcmt_panda_command()
            msg.num_joint_torque, msg.joint_torque = 7, [0.0] * 7
            msg.control_mode_expected = lcmtypes.lcmt_panda_status.CONTROL_MODE_TORQUE
            lcm.Publish(CHANNELS["command"], msg.encode()[:cut])
            return None
        return _hold(status)

    client = Client(lcm, torque)
    result = _run(client, 0.5)
    assert result["ended"].startswith(f"a message on {CHANNELS['command']} that is not an lcmt_panda_command"), \
        result["ended"]
    lcm.HandleSubscriptions(0)
    assert all(np.abs(np.array(s.joint_torque) - GRAVITY(np.array(s.joint_position))).max() < 1.0
               for s in client.statuses[51:])

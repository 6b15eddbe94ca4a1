"""MOCA behind LCM messages: the channels, and the controller's end of them.

The hardware seam of the loop. The Panda speaks Drake's LCM types through drake-franka-driver
(libfranka underneath); the base and the hand have no Drake message of their own, so they use
Drake's generic named vector, ``lcmt_drake_signal`` (a timestamp and named values: the Summit's ROS
driver or a bridge maps it to a ``geometry_msgs/Twist`` and back in a few lines, and any LCM
tool shows it with its names).

| channel | message | from | to | content |
|---|---|---|---|---|
| ``PANDA_STATUS`` | ``lcmt_panda_status`` | robot | controller | arm q, v, τ (applied), τ_ext, 1 kHz |
| ``PANDA_COMMAND`` | ``lcmt_panda_command`` | controller | robot | arm τ, torque mode, 1 kHz |
| ``MOCA_BASE_STATUS`` | ``lcmt_drake_signal`` | robot | controller | base x, y, ψ, ẋ, ẏ, ψ̇ (world frame), 1 kHz |
| ``MOCA_BASE_COMMAND`` | ``lcmt_drake_signal`` | controller | robot | base vx, vy, ωz desired (world frame), 300 Hz |
| ``MOCA_HAND_COMMAND`` | ``lcmt_drake_signal`` | controller | robot | SoftHand closure σ ∈ [0, 1], 80 Hz |

The torque sent is the controllers' whole command, gravity included, as the simulated arm takes
it (docs/lcm.md gives drake-franka-driver's flags for the real arm). Each arm command answers one
status and carries its ``utime`` (TorqueCommandPublisher): the driver's wall clock, which its
expiry check compares with its own.

Safety stays on the controller's side: a status that has not changed for ``status_timeout``
(20 ms: 20 missed 1 kHz messages), or none yet, is a lost link (RobotStatusReceiver); both
impedance controllers then command their safe torque (gravity compensation plus joint damping, as
on a collision) and the admittance stops the base, until the status is fresh again. The torque,
torque-rate and velocity limits are the controllers', as in simulation.

``AddLcmRobotInterface`` builds the controller's end, which MakeTeleoperationDiagram connects in
place of the plant; moca_drake.app.lcm_controller runs it (``moca-drake run SCENARIO --robot lcm``)
and moca_drake.app.lcm_sim is the simulated MOCA on the other end (``moca-drake lcm-sim SCENE``).
"""

from dataclasses import dataclass
import struct
import time

import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.lcm import LcmInterfaceSystem

import drake as lcmtypes

from moca_drake.devices.lcm_url import DEFAULT_LCM_URL, CheckLcmUrl  # noqa: F401 (DEFAULT_LCM_URL re-exported)

from moca_drake.errors import InputError
from moca_drake.plant.controller_plant import ArmEffortLimits

CHANNELS = {"status": "PANDA_STATUS", "command": "PANDA_COMMAND", "base_status": "MOCA_BASE_STATUS",
            "base_command": "MOCA_BASE_COMMAND", "hand_command": "MOCA_HAND_COMMAND"}
#: How long the LCM self-test waits for its own message to come back (s).
SELF_TEST_S = 1.0
#: The controller's side ends when the robot's status, once seen, has been stale this long (s of
#: wall clock): the robot's side ended (lcm-sim stopped, the real robot's brakes engaged) or the
#: link broke.
ROBOT_GONE_S = 0.5


def OpenLcm(url: str, option: str = "--lcm-url") -> DrakeLcm:
    """The LCM of ``url``, checked before anything runs: its syntax (moca_drake.devices.lcm_url.CheckLcmUrl),
    then a message published on a private channel must come back within SELF_TEST_S (with no
    multicast route on this machine, for instance, it does not). InputError naming ``option``
    otherwise (the CLI: one line, exit 2). LCM itself only prints "invalid URL" and goes on with a
    dead link."""
    import os

    CheckLcmUrl(url, option)
    lcm = DrakeLcm(url)
    channel = f"MOCA_LCM_SELF_TEST_{os.getpid()}"
    came_back = []
    lcm.Subscribe(channel, came_back.append)  # a private channel: nothing else publishes on it
    lcm.Publish(channel, b"moca")
    deadline = time.monotonic() + SELF_TEST_S
    while not came_back and time.monotonic() < deadline:
        lcm.HandleSubscriptions(20)
    if not came_back:
        raise InputError(f"{option} {url}: a message published there did not come back within {SELF_TEST_S:g} s (no "
                         "multicast route on this machine? `ip route add 224.0.0.0/4 dev lo` for loopback).")
    return lcm


class CtrlC:
    """Ctrl-C (SIGINT) as a flag while a loop runs, so that the loop ends at its next check with its
    summary: a KeyboardInterrupt raised inside a callback that LCM or Drake's C++ runs can be lost on
    its way out (seen on a busy machine: the controller went on). Outside the main thread, or
    after the loop, Ctrl-C is as before."""

    def __enter__(self):
        import signal

        self.pressed = False
        try:
            self._previous = signal.signal(signal.SIGINT, self._on)
        except ValueError:  # not the main thread
            self._previous = None
        return self

    def _on(self, signum, frame) -> None:
        self.pressed = True

    def __exit__(self, *exc) -> bool:
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
        return False


BASE_STATUS_NAMES = ("x", "y", "yaw", "vx", "vy", "wz")
BASE_COMMAND_NAMES = ("vx", "vy", "wz")
HAND_COMMAND_NAMES = ("closure",)
NUM_ARM = 7


@dataclass
class LcmRobotConfig:
    # A status unchanged for this long (s) is a lost link: the safe torque, the base stopped.
    status_timeout: float = 0.02
    arm_period: float = 1e-3
    base_command_period: float = 1.0 / 300.0
    hand_command_period: float = 1.0 / 80.0


def EncodedUtime(data: bytes) -> int:
    """The ``utime`` of an encoded lcmt_panda_status or lcmt_panda_command, read without decoding
    it: its first field, after the 8-byte type fingerprint."""
    return int.from_bytes(data[8:16], "big", signed=True)


#: What lcmtypes' decode() raises for bytes that are not the message: ValueError for another type's
#: fingerprint, struct.error for a message cut short (its fields read past the end).
DECODE_ERRORS = (ValueError, struct.error)


def DecodeSignal(data: bytes, names) -> tuple | None:
    """(timestamp, values) of an encoded ``lcmt_drake_signal`` with the coordinates ``names`` and
    finite values; None for anything else."""
    try:
        msg = lcmtypes.lcmt_drake_signal.decode(data)
    except DECODE_ERRORS:  # another type (its fingerprint) or truncated
        return None
    values = np.asarray(msg.val, float)
    if msg.dim != len(names) or list(msg.coord) != list(names) or values.shape != (len(names),) or not (
            np.isfinite(values).all()):
        return None
    return msg.timestamp, values


def DecodeArmStatus(data: bytes) -> tuple | None:
    """(utime, q, v) of an encoded ``lcmt_panda_status`` of the Panda's 7 joints with finite
    positions and velocities; None for anything else."""
    try:
        msg = lcmtypes.lcmt_panda_status.decode(data)
    except DECODE_ERRORS:
        return None
    q, v = np.asarray(msg.joint_position, float), np.asarray(msg.joint_velocity, float)
    if msg.num_joints != NUM_ARM or q.shape != (NUM_ARM,) or v.shape != (NUM_ARM,) or not (
            np.isfinite(q).all() and np.isfinite(v).all()):
        return None
    return msg.utime, q, v


class SignalPublisher(LeafSystem):
    """Publishes its vector input as an ``lcmt_drake_signal`` with named coordinates, stamped with the
    simulated time (µs), on ``channel`` every ``period``."""

    def __init__(self, lcm: DrakeLcm, channel: str, names, period: float):
        super().__init__()
        self._lcm, self._channel, self._names = lcm, channel, list(names)
        self._input = self.DeclareVectorInputPort("value", len(names))
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)

    def _publish(self, context):
        msg = lcmtypes.lcmt_drake_signal()
        msg.dim, msg.coord = len(self._names), self._names
        msg.val = [float(v) for v in self._input.Eval(context)]
        msg.timestamp = int(round(context.get_time() * 1e6))
        self._lcm.Publish(self._channel, msg.encode())


class SignalReceiver(LeafSystem):
    """The newest ``lcmt_drake_signal`` on ``channel`` as a vector, sampled every ``period`` and held
    between messages; with ``timeout``, zero once no new message has come for that long (s). A
    message of the wrong size or names, or not finite, is refused and counted (``rejected``).

    LCM hands the messages to a callback as they come (the system's inbox, as an
    LcmSubscriberSystem's buffer); the periodic update takes in the newest. (Drake's
    LcmSubscriberSystem of a Python message type keeps the message as a Python object in its
    abstract state, which context copies and its updates deep-copy: the controller's side cost
    twice as much per tick with them, benchmarks/lcm_split.py.)"""

    def __init__(self, lcm: DrakeLcm, channel: str, names, timeout: float | None = None, period: float = 1e-3):
        super().__init__()
        self._names, self._timeout = list(names), timeout
        n = len(names)
        self._inbox, self._refused = None, 0
        lcm.Subscribe(channel, self._on_message)
        # State: value (n), the last message's timestamp, when it was taken in (s), refused, seen (0/1).
        self._state = self.DeclareDiscreteState(np.r_[np.zeros(n), -1.0, 0.0, 0.0, 0.0])
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self.DeclareVectorOutputPort("value", n, self._calc_value, {self.discrete_state_ticket(self._state)})
        self.DeclareVectorOutputPort("rejected", 1, lambda c, o: o.SetAtIndex(0, c.get_discrete_state(self._state).value()[n + 2]),
                                     {self.discrete_state_ticket(self._state)})

    def _on_message(self, data: bytes) -> None:
        decoded = DecodeSignal(data, self._names)
        if decoded is None:
            self._refused += 1
        else:
            self._inbox = decoded

    def _update(self, context, discrete_state):
        s = discrete_state.get_mutable_value(self._state)
        n = len(self._names)
        if self._inbox is not None and self._inbox[0] != s[n]:
            s[n], s[:n] = self._inbox
            s[n + 1], s[n + 3] = context.get_time(), 1.0
        s[n + 2] = self._refused

    def _calc_value(self, context, output):
        s = context.get_discrete_state(self._state).value()
        n = len(self._names)
        stale = self._timeout is not None and (s[n + 3] == 0.0 or context.get_time() - s[n + 1] > self._timeout)
        output.SetFromVector(np.zeros(n) if stale else s[:n])


class RobotStatusReceiver(LeafSystem):
    """The controller's view of the robot: the newest arm status (``lcmt_panda_status``) and base
    status (``lcmt_drake_signal``), sampled every ``period`` (LCM's callbacks fill an inbox, as
    SignalReceiver's), and the link's watchdog.

    Outputs: ``robot_state`` in MocaPlant's order (q_base, q_arm, v_base, v_arm), ``base_state``
    (x, y, ψ, ẋ, ẏ, ψ̇), ``status_utime`` (the newest arm status's, which the command echoes),
    ``status_seen`` (both statuses have come), ``link_lost`` = 1 while the arm's or the base's
    status has not changed for ``timeout`` (or has not come yet): by the messages' own stamps, so
    the two sides' clocks need not agree; ``link_status`` (lost, losses); ``rejected`` (base
    statuses refused: wrong names or size, not finite; arm statuses not of 7 finite joints)."""

    def __init__(self, lcm: DrakeLcm, timeout: float, period: float = 1e-3):
        super().__init__()
        self._timeout = timeout
        self._arm, self._base, self._refused = None, None, 0
        lcm.Subscribe(CHANNELS["status"], self._on_arm)
        lcm.Subscribe(CHANNELS["base_status"], self._on_base)
        # State: robot_state (20), arm utime, when it changed, base timestamp, when it changed,
        # lost (0/1), losses, refused.
        self._state = self.DeclareDiscreteState(np.r_[np.zeros(20), -1.0, -np.inf, -1.0, -np.inf, 1.0, 0.0, 0.0])
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        ticket = {self.discrete_state_ticket(self._state)}
        value = lambda c: c.get_discrete_state(self._state).value()  # noqa: E731
        self.DeclareVectorOutputPort("robot_state", 20, lambda c, o: o.SetFromVector(value(c)[:20]), ticket)
        self.DeclareVectorOutputPort("base_state", 6, lambda c, o: o.SetFromVector(value(c)[[0, 1, 2, 10, 11, 12]]), ticket)
        self.DeclareVectorOutputPort("link_lost", 1, lambda c, o: o.SetAtIndex(0, value(c)[24]), ticket)
        self.DeclareVectorOutputPort("link_status", 2, lambda c, o: o.SetFromVector(value(c)[24:26]), ticket)
        self.DeclareVectorOutputPort("status_utime", 1, lambda c, o: o.SetAtIndex(0, value(c)[20]), ticket)
        self.DeclareVectorOutputPort("status_seen", 1, lambda c, o: o.SetAtIndex(
            0, 1.0 if np.isfinite(value(c)[[21, 23]]).all() else 0.0), ticket)
        self.DeclareVectorOutputPort("rejected", 1, lambda c, o: o.SetAtIndex(0, value(c)[26]), ticket)

    def _on_arm(self, data: bytes) -> None:
        parsed = DecodeArmStatus(data)
        if parsed is None:
            self._refused += 1
        else:
            self._arm = parsed

    def _on_base(self, data: bytes) -> None:
        decoded = DecodeSignal(data, BASE_STATUS_NAMES)
        if decoded is None:
            self._refused += 1
        else:
            self._base = decoded

    def _update(self, context, discrete_state):
        s = discrete_state.get_mutable_value(self._state)
        t = context.get_time()
        if self._arm is not None and self._arm[0] != s[20]:
            s[20], s[3:10], s[13:20] = self._arm
            s[21] = t
        if self._base is not None and self._base[0] != s[22]:
            stamp, x = self._base
            s[22], s[0:3], s[10:13] = stamp, x[:3], x[3:]
            s[23] = t
        lost = 1.0 if (t - s[21] > self._timeout or t - s[23] > self._timeout) else 0.0
        if lost and not s[24]:
            s[25] += 1.0
        s[24], s[26] = lost, self._refused


class TorqueCommandPublisher(LeafSystem):
    """Publishes the arm's torque as an ``lcmt_panda_command`` in torque mode (the message Drake's
    PandaCommandSender makes) every ``period``, once the robot's status has been seen: before it
    the controllers' command rests on no measurement, so nothing is sent (the arm stays on its
    brakes). The command carries the ``utime`` of the status it answers: the robot's own clock, so
    that drake-franka-driver's expiry check (a command more than ``--expire_sec`` from its wall
    clock is dropped) measures the whole round trip, with no clock to synchronise between the two
    computers, and the simulated robot knows which status a command answers. A forced publish
    sends the command again (the robot asked again: its status came twice)."""

    def __init__(self, lcm: DrakeLcm, channel: str, period: float):
        super().__init__()
        self._lcm, self._channel = lcm, channel
        self._torque = self.DeclareVectorInputPort("torque", NUM_ARM)
        self._seen = self.DeclareVectorInputPort("status_seen", 1)
        self._utime = self.DeclareVectorInputPort("status_utime", 1)
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)
        self.DeclareForcedPublishEvent(self._publish)
        self.published = 0

    def _publish(self, context):
        if self._seen.Eval(context)[0] < 0.5:
            return
        msg = lcmtypes.lcmt_panda_command()
        msg.utime = int(self._utime.Eval(context)[0])
        msg.num_joint_position = msg.num_joint_velocity = 0
        msg.joint_position, msg.joint_velocity = [], []
        msg.num_joint_torque = NUM_ARM
        msg.joint_torque = [float(v) for v in self._torque.Eval(context)]
        msg.control_mode_expected = lcmtypes.lcmt_panda_status.CONTROL_MODE_TORQUE
        self._lcm.Publish(self._channel, msg.encode())
        self.published += 1


class LcmRobotInterface:
    """The controller's end of the LCM robot: the ports MakeTeleoperationDiagram connects the loop
    to, in place of the simulated MocaPlant's."""

    plant = None

    def __init__(self, robot_state, base_state, arm_torque, base_velocity, hand_closure, link_lost, effort_limits,
                 systems):
        self._ports = dict(robot_state=robot_state, base_state=base_state, arm_torque=arm_torque,
                           base_velocity=base_velocity, hand_closure=hand_closure, link_lost=link_lost)
        self._effort = np.asarray(effort_limits, float)
        self.systems = systems

    def get_robot_state_output_port(self):
        return self._ports["robot_state"]

    def get_base_state_output_port(self):
        return self._ports["base_state"]

    def get_arm_actuation_input_port(self):
        return self._ports["arm_torque"]

    def get_base_velocity_commanded_input_port(self):
        return self._ports["base_velocity"]

    def get_hand_closure_commanded_input_port(self):
        return self._ports["hand_closure"]

    def get_link_lost_output_port(self):
        return self._ports["link_lost"]

    def arm_effort_limits(self) -> np.ndarray:
        return self._effort.copy()


def AddLcmRobotInterface(builder: DiagramBuilder, lcm: DrakeLcm, config: LcmRobotConfig | None = None,
                         add=None) -> LcmRobotInterface:
    """The controller's end (module docstring): the status in (RobotStatusReceiver, with the link's
    watchdog), the commands out."""
    config = config or LcmRobotConfig()
    add = add or builder.AddNamedSystem
    s = {}
    status = s["lcm_robot_status"] = add("lcm_robot_status", RobotStatusReceiver(lcm, config.status_timeout,
                                                                                 config.arm_period))
    # Commands. (Drake's PandaCommandSender and LcmPublisherSystem would publish from the first
    # step and stamp the simulation's time, which the real driver takes for stale.)
    encoder = s["panda_command_publisher"] = add("panda_command_publisher", TorqueCommandPublisher(
        lcm, CHANNELS["command"], config.arm_period))
    builder.Connect(status.GetOutputPort("status_seen"), encoder.GetInputPort("status_seen"))
    builder.Connect(status.GetOutputPort("status_utime"), encoder.GetInputPort("status_utime"))
    base = s["base_command_publisher"] = add("base_command_publisher", SignalPublisher(
        lcm, CHANNELS["base_command"], BASE_COMMAND_NAMES, config.base_command_period))
    hand = s["hand_command_publisher"] = add("hand_command_publisher", SignalPublisher(
        lcm, CHANNELS["hand_command"], HAND_COMMAND_NAMES, config.hand_command_period))
    return LcmRobotInterface(status.GetOutputPort("robot_state"), status.GetOutputPort("base_state"),
                             encoder.GetInputPort("torque"), base.get_input_port(), hand.get_input_port(),
                             status.GetOutputPort("link_lost"), ArmEffortLimits(), s)


def _rejected(receiver, root_context) -> float:
    """How many messages a SignalReceiver or RobotStatusReceiver has refused."""
    return receiver.GetOutputPort("rejected").Eval(receiver.GetMyContextFromRoot(root_context))[0]


def AddLcmInterface(builder: DiagramBuilder, lcm: DrakeLcm):
    """Drake's LcmInterfaceSystem: it hands the subscribers their messages at every step."""
    return builder.AddNamedSystem("lcm", LcmInterfaceSystem(lcm))

"""The simulated MOCA in a process of its own, stepped in lockstep with the loop.

Why: in one process the plant's step and the loop's Python systems share one core's caches, and
may make each other slower. On a Xeon with 2 MiB of L2 cache per core, the held plant of the
drilling scene and the robot side's controllers (benchmarks/controller_tick.py's harness) cost
131-198 µs and 120-153 µs per 1 ms step each alone, and 430-590 µs when one process stepped
both; with the plant in a second process, on the second core, the same pair cost 270 µs per
step, strictly one after the other as the loop's causality asks, and the door's loop ran 1.37x
faster. On an AMD EPYC with 512 KiB of L2 per core there was no such interference and no gain
(docs/speed.md, round 6; benchmarks/process_split.py measures the machine at hand).

The loop's semantics are kept exactly. At every 1 ms step t_k of the one-diagram loop the
controllers read the plant's state x_k and the plant's step reads the controllers' command u_k
(arm torque, the admittance's base velocity, the operator's hand closure), both evaluated on the
context at t_k; the sleep and grasp checks (moca_drake.grasp.AdvanceWithGrasp) change the plant's
context between steps. Here:

- the robot's process (``_robot_main``: AddMocaPlant without its interfaces, its sleep and grasp
  checks, and a ``ControllerLink``) sends x_k in an unrestricted update at t_k, which Drake
  handles before the step's discrete updates and after the checks, and waits for u_k, which
  becomes the link's state: the arm's actuation and the base's and the hand's servos' desired
  states, which the plant's step reads;
- the loop's process (MakeTeleoperationDiagram with ``robot_link``: AddProcessRobotInterface in
  place of the plant, with the base's velocity interface and the hand driver) sends u_k in
  ``RobotLink``'s discrete update at t_k, evaluated on the context at t_k as the plant's step
  would evaluate it, and ``RobotMeasurement`` (the loop's last system) waits for x_{k+1}, which
  becomes its state, the ``robot_state`` and ``base_state`` every controller reads from t_{k+1} on;
- the loop advances in the robot's steps (AdvanceInLockstep: the robot passes each grasp check's
  time and whether a grasp is drawn in), so that its periodic samples fall as in one process.

The two processes exchange 26 numbers one way and 15 the other through shared memory: each
message is written, then its step number, which the other side polls (spinning for a while, then
yielding the core: with more processes than cores, as under ``pytest -n auto``, a spinning waiter
would take the core from the one it waits for). The protocol relies on stores being seen in
program order, as on x86-64; RobotProcess refuses other machines (Supported()). A dead peer or
one that has not answered for ``timeout`` seconds is an
error naming the side, never a hang; an error in the robot's process is raised in the loop's with
its message.
"""

from dataclasses import dataclass
import math
import mmap
import os
import pickle
import platform
import subprocess
import sys
import tempfile
import time
import traceback

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import PassThrough

from moca_drake.grasp import AdvanceInChecks
from moca_drake.robot.base_velocity_interface import BaseVelocityInterface
from moca_drake.robot.softhand_driver import SoftHandDriver

#: What the robot sends: MocaPlant's robot_state (q_v, q_r, v_v, v_r: 20) and the base's state
#: (x, y, ψ, ẋ, ẏ, ψ̇: 6). What the loop sends: the arm torque (7), the base's desired state (6)
#: and the hand's (2), the outputs of the base interface and the hand driver.
ROBOT_STATE_SIZE, BASE_STATE_SIZE = 20, 6
STATE_SIZE = ROBOT_STATE_SIZE + BASE_STATE_SIZE
COMMAND_NAMES = ("arm_torque", "base_desired_state", "hand_desired_state")
COMMAND_SIZES = (7, 6, 2)
COMMAND_SIZE = sum(COMMAND_SIZES)
_STATE_SEQ, _COMMAND_SEQ, _STOP, _ERROR, _STOP_TIME, _DURATION, _CHECKS_WRITTEN, _CHECKS_READ, _CHECKS = range(9)
#: The robot's grasp checks not yet read by the loop: (time, drawing) in a ring of this many.
CHECK_RING = 16
_HEADER = _CHECKS + 2 * CHECK_RING
#: The first exchange waits for the other side to build its diagram (a cold numba cache, a loaded
#: machine): longer than a step's timeout.
FIRST_EXCHANGE_TIMEOUT_S = 600.0


def Supported() -> bool:
    """Whether this machine can run the robot's process: x86-64 (stores seen in program order)."""
    return platform.machine().lower() in ("x86_64", "amd64")


class RobotProcessError(RuntimeError):
    """The robot's process failed, died or stopped answering."""


class LinkStopped(Exception):
    """The loop has stopped: the robot's process ends its run (not an error)."""


class Channel:
    """The shared memory between the two processes: a header (the state's and the command's step
    numbers, the loop's stop flag with its time, the robot's error flag, the run's duration, the
    ring of the robot's grasp checks with its write and read counts), the state and the command."""

    SIZE = _HEADER + STATE_SIZE + COMMAND_SIZE

    def __init__(self, path: str, create: bool = False, timeout: float = 60.0, spin: float = 5e-5):
        """The channel in the file ``path`` (in /dev/shm where there is one: memory, not disk),
        mapped into this process; ``create``: a new one, nothing sent yet (NaN step numbers)."""
        self.path, self._owner = path, create
        with open(path, "r+b" if not create else "w+b") as f:
            if create:
                f.truncate(8 * Channel.SIZE)
            self._map = mmap.mmap(f.fileno(), 8 * Channel.SIZE)
        self._buf = np.frombuffer(self._map, dtype=np.float64)
        if create:
            self._buf[:] = 0.0
            self._buf[[_STATE_SEQ, _COMMAND_SEQ, _DURATION]] = math.nan
        self._state = self._buf[_HEADER:_HEADER + STATE_SIZE]
        self._command = self._buf[_HEADER + STATE_SIZE:]
        self.timeout, self.spin = float(timeout), float(spin)
        self.peer_alive = lambda: True  # set by each side (the process handle, the parent's pid)
        self.peer_name = "the other process"
        self.waits, self.waited = 0, 0.0  # how often and how long (s) this side has waited

    def close(self) -> None:
        self._buf = self._state = self._command = None  # the views go before the mapping
        try:
            self._map.close()
        except BufferError:
            pass  # a view still held (by an exception's traceback): freed with it
        if self._owner:
            os.unlink(self.path)

    # --- the loop's side ---------------------------------------------------------------------
    def put_command(self, k: float, u) -> None:
        self._command[:] = u
        self._buf[_COMMAND_SEQ] = k

    def wait_state(self, k: float, timeout: float | None = None) -> np.ndarray:
        self._wait(_STATE_SEQ, k, timeout=timeout)
        return self._state.copy()

    def drawing_at(self, t: float) -> bool:
        """Whether the robot's grasp is being drawn in after its next check, which must be at
        ``t`` (the robot's AdvanceWithGrasp then advances one plant step at a time, and so does
        the loop: AdvanceInLockstep); waits for that check. The robot writes an entry before every
        one of its AdvanceTo() calls; one missing would show as the wait's timeout."""
        buf, n = self._buf, self._buf[_CHECKS_READ]
        self._wait(_CHECKS_WRITTEN, None, after=n)
        i = _CHECKS + 2 * (int(n) % CHECK_RING)
        checked_at, drawing = float(buf[i]), buf[i + 1] == 1.0
        buf[_CHECKS_READ] = n + 1
        if checked_at != t:
            raise RobotProcessError(f"the robot's process checked its grasp at t = {checked_at!r} s where the loop "
                                    f"stood at t = {t!r} s: the two are out of step")
        return drawing

    def stop(self, t: float) -> None:
        """The loop ends at ``t``: the robot's process finishes its run there."""
        self._buf[_STOP_TIME] = t
        self._buf[_STOP] = 1.0

    def set_duration(self, T: float) -> None:
        """The run's duration (where the loop's last chunk ends), before the loop's first command."""
        self._buf[_DURATION] = T

    # --- the robot's side --------------------------------------------------------------------
    def set_checked(self, t: float, drawing: bool) -> None:
        """After each of the robot's grasp checks (at its time ``t``): the check and whether the
        grasp is being drawn in, into the ring (waiting if the loop has CHECK_RING unread), then
        the count."""
        buf, n = self._buf, self._buf[_CHECKS_WRITTEN]
        self._wait(_CHECKS_READ, None, after=n - CHECK_RING, stoppable=True)
        i = _CHECKS + 2 * (int(n) % CHECK_RING)
        buf[i], buf[i + 1] = t, 1.0 if drawing else 0.0
        buf[_CHECKS_WRITTEN] = n + 1

    def wait_duration(self) -> float:
        """The run's duration (where the loop's last chunk ends), once the loop has set it."""
        self._wait(_DURATION, None, stoppable=True, timeout=max(self.timeout, FIRST_EXCHANGE_TIMEOUT_S))
        return float(self._buf[_DURATION])

    def put_state(self, k: float, x) -> None:
        self._state[:] = x
        self._buf[_STATE_SEQ] = k

    def wait_command(self, k: float) -> np.ndarray:
        self._wait(_COMMAND_SEQ, k, stoppable=True)
        return self._command.copy()

    def stopped_at(self) -> float | None:
        return float(self._buf[_STOP_TIME]) if self._buf[_STOP] == 1.0 else None

    def set_error(self) -> None:
        self._buf[_ERROR] = 1.0

    # -----------------------------------------------------------------------------------------
    def _wait(self, index: int, k: float | None, stoppable: bool = False, after: float | None = None,
              timeout: float | None = None) -> None:
        """Until buf[index] is k (None: until it is set, no longer NaN; or beyond ``after``)."""
        buf = self._buf
        timeout = self.timeout if timeout is None else timeout

        def ready():
            if after is not None:
                return buf[index] > after
            return not math.isnan(buf[index]) if k is None else buf[index] == k

        if ready():
            self.waits += 1
            return
        start = time.perf_counter()
        last_check = start
        while not ready():
            if stoppable and buf[_STOP] == 1.0:
                raise LinkStopped()
            now = time.perf_counter()
            if now - start < self.spin:
                continue
            # Hand the core over if another process wants it (cheap, and no sleep: a waiter put to
            # sleep wakes tens of microseconds late); after a long wait (the other process building
            # its diagram), sleep.
            if now - start < 0.02:
                os.sched_yield()
            else:
                time.sleep(1e-4)
            if now - last_check > 0.01:
                last_check = now
                if buf[_ERROR] == 1.0:
                    raise RobotProcessError("the robot's process failed")
                if not self.peer_alive():
                    raise RobotProcessError(f"{self.peer_name} has ended without a word")
                if now - start > timeout:
                    raise RobotProcessError(f"{self.peer_name} has not answered for {timeout:.0f} s")
        self.waits += 1
        self.waited += time.perf_counter() - start


class RobotLink(LeafSystem):
    """The loop's end of the robot process, sending: its discrete update at t_k (dispatched first
    of the loop's, the link being the loop's first system) sends the command u_k evaluated on the
    context at t_k; the loop's other updates at t_k then run while the robot steps. The last
    command sent is its state (for a log).

    .. pydrake_system::

        name: RobotLink
        input_ports:
        - arm_torque
        - base_desired_state
        - hand_desired_state
        output_ports:
        - command_sent
    """

    def __init__(self, channel: Channel, period: float = 1e-3):
        super().__init__()
        self._channel, self._h = channel, float(period)
        self._inputs = [self.DeclareVectorInputPort(name, n) for name, n in zip(COMMAND_NAMES, COMMAND_SIZES)]
        self._sent = self.DeclareDiscreteState(COMMAND_SIZE)
        self.DeclareStateOutputPort("command_sent", self._sent)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)

    def _update(self, context, discrete_state):
        u, i = discrete_state.get_mutable_value(self._sent), 0
        for port, n in zip(self._inputs, COMMAND_SIZES):
            u[i:i + n] = port.Eval(context)
            i += n
        self._channel.put_command(round(context.get_time() / self._h), u)


class RobotMeasurement(LeafSystem):
    """The loop's end of the robot process, receiving: its discrete update at t_k (dispatched last:
    the system is added to the loop's builder last) waits for the robot's x_{k+1}, which becomes its
    state, the measured robot_state and base_state, from t_{k+1} on.

    .. pydrake_system::

        name: RobotMeasurement
        output_ports:
        - robot_state
        - base_state
    """

    def __init__(self, channel: Channel, period: float = 1e-3):
        super().__init__()
        self._channel, self._h = channel, float(period)
        self._robot = self.DeclareDiscreteState(ROBOT_STATE_SIZE)
        self._base = self.DeclareDiscreteState(BASE_STATE_SIZE)
        self.DeclareStateOutputPort("robot_state", self._robot)
        self.DeclareStateOutputPort("base_state", self._base)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)

    def SetMeasured(self, context, x) -> None:
        """Sets the robot's state (26: robot_state, base_state) in ``context`` (before Initialize)."""
        context.SetDiscreteState(self._robot, x[:ROBOT_STATE_SIZE])
        context.SetDiscreteState(self._base, x[ROBOT_STATE_SIZE:])

    def _update(self, context, discrete_state):
        x = self._channel.wait_state(round(context.get_time() / self._h) + 1)
        discrete_state.get_mutable_value(self._robot)[:] = x[:ROBOT_STATE_SIZE]
        discrete_state.get_mutable_value(self._base)[:] = x[ROBOT_STATE_SIZE:]


class ControllerLink(LeafSystem):
    """The robot's end: its unrestricted update at t_k (handled before the step's discrete updates,
    and after the sleep and grasp checks between steps) sends the measured x_k and waits for the
    loop's u_k, which becomes its state: the commands the plant's step and servos read.

    .. pydrake_system::

        name: ControllerLink
        input_ports:
        - robot_state
        - base_state
        output_ports:
        - arm_torque
        - base_desired_state
        - hand_desired_state
    """

    def __init__(self, channel: Channel, period: float = 1e-3):
        super().__init__()
        self._channel, self._h = channel, float(period)
        self._robot = self.DeclareVectorInputPort("robot_state", ROBOT_STATE_SIZE)
        self._base = self.DeclareVectorInputPort("base_state", BASE_STATE_SIZE)
        self._groups = [self.DeclareDiscreteState(n) for n in COMMAND_SIZES]
        for name, group in zip(COMMAND_NAMES, self._groups):
            self.DeclareStateOutputPort(name, group)
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._h, 0.0, self._update)
        self._x = np.empty(STATE_SIZE)

    def measured(self, context) -> np.ndarray:
        self._x[:ROBOT_STATE_SIZE] = self._robot.Eval(context)
        self._x[ROBOT_STATE_SIZE:] = self._base.Eval(context)
        return self._x

    def _update(self, context, state):
        k = round(context.get_time() / self._h)
        self._channel.put_state(k, self.measured(context))
        u = self._channel.wait_command(k)
        i = 0
        for group, n in zip(self._groups, COMMAND_SIZES):
            state.get_mutable_discrete_state(group).SetFromVector(u[i:i + n])
            i += n


@dataclass
class ProcessRobotInterface:
    """The loop's end of the robot process: the ports MakeTeleoperationDiagram connects the loop
    to, in place of the simulated MocaPlant's (as moca_drake.lcm_robot.LcmRobotInterface). The
    base's velocity interface and the hand driver run here, on the loop's side (their outputs are
    their state: the desired states the robot's servos follow); Finalize(builder) adds the
    receiving end last."""

    link: RobotLink
    measurement: RobotMeasurement
    base_interface: BaseVelocityInterface
    hand_driver: SoftHandDriver
    robot_state: PassThrough
    base_state: PassThrough
    effort_limits: np.ndarray
    systems: dict
    plant = None

    def get_robot_state_output_port(self):
        return self.robot_state.get_output_port()

    def get_base_state_output_port(self):
        return self.base_state.get_output_port()

    def get_arm_actuation_input_port(self):
        return self.link.GetInputPort("arm_torque")

    def get_base_velocity_commanded_input_port(self):
        return self.base_interface.get_base_velocity_commanded_input_port()

    def get_hand_closure_commanded_input_port(self):
        return self.hand_driver.get_closure_commanded_input_port()

    def get_link_lost_output_port(self):
        return None  # lockstep: a lost robot process is an error, not a state of the loop

    def arm_effort_limits(self) -> np.ndarray:
        return self.effort_limits.copy()

    def Finalize(self, builder: DiagramBuilder) -> None:
        """Adds the receiving end, the builder's last system (call just before Build())."""
        builder.AddNamedSystem("robot_measurement", self.measurement)
        builder.Connect(self.measurement.GetOutputPort("robot_state"), self.robot_state.get_input_port())
        builder.Connect(self.measurement.GetOutputPort("base_state"), self.base_state.get_input_port())
        self.systems["robot_measurement"] = self.measurement


def AddProcessRobotInterface(builder: DiagramBuilder, channel: Channel, plant_config, add=None) -> ProcessRobotInterface:
    """The loop's end of the robot process (ProcessRobotInterface); add it first to the loop's
    builder, and call its Finalize(builder) last."""
    from moca_drake.lcm_robot import ArmEffortLimits
    from moca_drake.plant import HandSynergyJoint, MakeSoftHandDriver

    add = add or builder.AddNamedSystem
    period = plant_config.time_step
    link = add("robot_link", RobotLink(channel, period))
    robot_state = add("robot_state", PassThrough(ROBOT_STATE_SIZE))
    base_state = add("base_state", PassThrough(BASE_STATE_SIZE))
    base_interface = add("base_velocity_interface", BaseVelocityInterface(plant_config.base_interface))
    builder.Connect(base_state.get_output_port(), base_interface.get_base_state_measured_input_port())
    synergy, _ = HandSynergyJoint()
    hand_driver = add("softhand_driver", MakeSoftHandDriver(synergy, plant_config))
    builder.Connect(base_interface.get_base_desired_state_output_port(), link.GetInputPort("base_desired_state"))
    builder.Connect(hand_driver.get_hand_desired_state_output_port(), link.GetInputPort("hand_desired_state"))
    systems = {"robot_link": link, "robot_state": robot_state, "base_state": base_state,
               "base_velocity_interface": base_interface, "softhand_driver": hand_driver}
    return ProcessRobotInterface(link=link, measurement=RobotMeasurement(channel, period),
                                 base_interface=base_interface, hand_driver=hand_driver, robot_state=robot_state,
                                 base_state=base_state, effort_limits=ArmEffortLimits(), systems=systems)


def _robot_main(job: dict, channel: Channel) -> dict:
    """The robot's process: builds the simulated MOCA and steps it with the loop until it stops."""
    from moca_drake.grasp import AdvanceWithGrasp
    from moca_drake.plant import AddMocaPlant

    builder = DiagramBuilder()
    moca = AddMocaPlant(builder, job["scene"], job["plant_config"], interfaces=False)
    plant = moca.plant
    link = builder.AddNamedSystem("controller_link", ControllerLink(channel, plant.time_step()))
    builder.Connect(moca.get_robot_state_output_port(), link.GetInputPort("robot_state"))
    builder.Connect(plant.get_state_output_port(moca.summit_xl), link.GetInputPort("base_state"))
    builder.Connect(link.GetOutputPort("arm_torque"), moca.get_arm_actuation_input_port())
    for name, key in (("base_desired_state", "base"), ("hand_desired_state", "hand")):
        builder.Connect(link.GetOutputPort(name), moca.desired_state_inputs[key].get_input_port())
    loggers = None
    if job["log_period"] is not None:
        # The plant's part of the signal log (its state, the scenario's measurements), sampled
        # when the loop samples its own (the same period, from t = 0).
        from moca_drake.analysis.signal_log import AddSignalLoggers
        from moca_drake.teleoperation import AddMonitors

        loggers = AddSignalLoggers(builder, AddMonitors(builder, moca), plant, job["log_period"])
    diagram = builder.Build()
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    link_context = link.GetMyMutableContextFromRoot(context)
    moca.grasp.Initialize(plant_context)
    simulator.Initialize()
    events, sleep_events, t = [], [], 0.0
    try:
        # The loop's own chunks (RunScenario's: the last one ends at the run's duration, which
        # the loop's Connect sets), so that the checks, and the samples at the last chunk's end,
        # fall where they fall there. After each check, whether the grasp is being drawn in (the
        # robot then advances one plant step at a time, and the loop with it: AdvanceInLockstep).
        # x_0 goes to the loop's Connect in the first step's update, after the checks at t = 0.
        T = channel.wait_duration()
        while True:
            t = min(t + job["chunk"], T) if t < T - 1e-9 else t + job["chunk"]
            AdvanceWithGrasp(simulator, t, plant, moca.grasp, moca.sleep, sleep_events, events=events,
                             checked=channel.set_checked)
    except LinkStopped:
        pass
    t_stop = channel.stopped_at()
    log = columns = None
    if loggers is not None:
        from moca_drake.analysis.signal_log import ExtractLog

        log, columns = ExtractLog(loggers, context, plant)
    # The checks made at the stop itself (after the loop's last step) are not the loop's.
    return {"log": log, "columns": columns, "events": [e for e in events if e[0] < t_stop - 1e-9],
            "sleep_events": [e for e in sleep_events if e[0] < t_stop - 1e-9],
            "time": context.get_time(), "plant_state": plant.GetPositionsAndVelocities(plant_context),
            "waits": channel.waits, "waited_s": channel.waited}


class RobotProcess:
    """The robot's process for a loop built with ``robot_link=robot.channel``: Connect(link,
    context) before the loop's Initialize(), Finish(t) after its last step (or Close())."""

    def __init__(self, scene: str, plant_config, chunk: float = 0.05, log_period: float | None = None,
                 timeout: float = 60.0):
        """``chunk``: the loop's AdvanceTo() steps (its progress and stop checks: RunScenario's
        0.05 s, the last one ending at the run's duration: Connect()), by which the robot advances
        between its grasp and sleep checks as in one process.
        ``log_period``: the robot logs the plant's state and the scenario's measurements
        (AddMonitors) as often, returned by Finish() (MergeLogs)."""
        if not Supported():
            raise RobotProcessError(f"the robot's process needs an x86-64 machine (its shared-memory protocol relies "
                                    f"on stores seen in program order), not {platform.machine()}")
        folder = "/dev/shm" if os.path.isdir("/dev/shm") else None
        fd, path = tempfile.mkstemp(prefix="moca-robot-", dir=folder)
        os.close(fd)
        self.channel = Channel(path, create=True, timeout=timeout)
        self.channel.peer_name = "the robot's process"
        self._job = path + ".job"
        with open(self._job, "wb") as f:
            pickle.dump({"scene": scene, "plant_config": plant_config, "timeout": timeout, "chunk": chunk,
                         "log_period": log_period}, f)
        # A fresh interpreter (Drake's threads do not survive a fork), this module as its main.
        self._process = subprocess.Popen([sys.executable, "-m", "moca_drake.robot_process", path],
                                         stdin=subprocess.DEVNULL)
        self.channel.peer_alive = lambda: self._process.poll() is None
        self.results = None

    def Connect(self, measurement: RobotMeasurement, context, duration: float = math.inf) -> None:
        """The robot's initial state into the loop's ``measurement`` (its context in ``context``,
        the loop's root context), before the loop's Initialize(); ``duration``: where the loop's
        last chunk ends (unless it stops before)."""
        self.channel.set_duration(duration)
        x0 = self.Wait(self.channel.wait_state, 0.0, max(self.channel.timeout, FIRST_EXCHANGE_TIMEOUT_S))
        measurement.SetMeasured(measurement.GetMyMutableContextFromRoot(context), x0)

    def Wait(self, f, *args):
        """``f(*args)``, and on a failure of the robot's process its own error."""
        try:
            return f(*args)
        except RobotProcessError as e:
            error = self._error()
            raise (RobotProcessError(f"in the robot's process: {error}") if error else e) from None

    def Finish(self, t: float) -> dict:
        """Stops the robot at ``t`` (the loop's time) and returns what it reports: the grasp and
        sleep events, its time and its plant's state."""
        if self.results is None:
            self.channel.stop(t)
            try:
                self._process.wait(30.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
                raise RobotProcessError("the robot's process did not end after the loop's stop") from None
            result = self._read()
            self._cleanup()
            if "error" in result:
                raise RobotProcessError(f"in the robot's process: {result['error']}")
            self.results = result
        return self.results

    def Close(self) -> None:
        """Ends the robot's process however the loop ended (an error in the loop included)."""
        if self.results is None:
            self.channel.stop(math.nan)
            try:
                self._process.wait(5.0)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait()
            self._cleanup()
            self.results = {}

    def _read(self) -> dict:
        try:
            with open(self._job + ".result", "rb") as f:
                return pickle.load(f)
        except FileNotFoundError:
            code = self._process.returncode
            how = f"killed by signal {-code}" if code is not None and code < 0 else f"exit code {code}"
            return {"error": f"it ended ({how}) without a result"}

    def _error(self) -> str | None:
        try:
            self._process.wait(5.0)
        except subprocess.TimeoutExpired:
            return None
        return self._read().get("error")

    def _cleanup(self) -> None:
        self.channel.close()
        for path in (self._job, self._job + ".result"):
            if os.path.exists(path):
                os.unlink(path)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.Close()


def AdvanceInLockstep(simulator: Simulator, t_final: float, channel: Channel, period: float, step: float = 1e-3) -> None:
    """The loop's AdvanceTo(t_final) in the steps the robot's process takes to it: the schedule of
    AdvanceWithGrasp there and in the one-process loop (moca_drake.grasp.AdvanceInChecks: a stop
    at every grasp and sleep check, every ``period``, and at every plant ``step`` while a grasp is
    drawn in, which the robot reports). Where each AdvanceTo() ends decides which periodic samples
    Drake takes at a boundary, so the loop's log is the one-process loop's to the last sample."""
    AdvanceInChecks(simulator, t_final, period, step, lambda t, due: channel.drawing_at(t))


def MergeLogs(log: dict, columns: dict, robot_log: dict, robot_columns: dict) -> None:
    """The robot's part of the signal log into the loop's (the same sample times)."""
    if robot_log is None:
        return
    # The robot's Simulator may take the samples due at the loop's stop time after the loop has
    # stopped (in its next AdvanceTo, before it learns of the stop); the loop's own last step
    # decided whether they are in the loop's log.
    if log["t"].size:
        kept = robot_log["t"] <= log["t"][-1]
        robot_log = {name: values[kept] for name, values in robot_log.items()}
    if robot_log["t"].shape != log["t"].shape or not np.array_equal(robot_log["t"], log["t"]):
        raise RobotProcessError(f"the robot's log ({robot_log['t'].size} samples) and the loop's "
                                f"({log['t'].size}) were not sampled at the same times "
                                f"(last {robot_log['t'][-2:]} and {log['t'][-2:]})")
    for name, values in robot_log.items():
        if name != "t":
            log[name] = values
            columns[name] = robot_columns[name]


def main(argv=None) -> int:
    """The robot's process (started by RobotProcess): ``python -m moca_drake.robot_process PATH``."""
    path = (argv or sys.argv[1:])[0]
    with open(path + ".job", "rb") as f:
        job = pickle.load(f)
    channel = Channel(path, timeout=job["timeout"])
    parent = os.getppid()
    channel.peer_alive = lambda: os.getppid() == parent
    channel.peer_name = "the loop's process"
    try:
        result, code = _robot_main(job, channel), 0
    except BaseException as e:  # noqa: BLE001 - reported to the loop's process, which raises it
        channel.set_error()
        result, code = {"error": f"{type(e).__name__}: {e}", "traceback": traceback.format_exc()}, 1
    with open(path + ".job.result.tmp", "wb") as f:
        pickle.dump(result, f)
    os.replace(path + ".job.result.tmp", path + ".job.result")
    channel.close()
    return code


if __name__ == "__main__":
    sys.exit(main())

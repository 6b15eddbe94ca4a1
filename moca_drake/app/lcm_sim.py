"""The simulated MOCA behind the LCM channels: ``moca-drake lcm-sim SCENE``.

The robot's end of the seam (moca_drake.devices.lcm_robot has the channels and the controller's end). The
arm speaks as FCI and drake-franka-driver do: at every 1 ms cycle the robot publishes its status,
and the controller's torque for that cycle answers it. ``ArmLcmLink`` is that cycle, a periodic
unrestricted update of the robot's Diagram: at t_k it publishes the status of x_k (the base's
status first, then the arm's), obtains the command u_k, and holds it as its state, which the
plant's step at t_k reads (Drake applies unrestricted updates before discrete ones). The base and
the hand take their commands (sent at 300 Hz and 80 Hz) from SignalReceivers.

How the command is obtained is the mode (``LcmSimConfig.mode``):

- ``lockstep`` (the default, and the README's flow): the robot waits for the command that answers
  the status, however late, so a busy machine or a stalled process slows the run instead of
  ending it; a status left unanswered for ``resend_s`` is sent again (a lost datagram). The
  simulated time never runs ahead of the wall clock, and after a stall it does not race to catch
  up. A command answers the status whose ``utime`` it carries (the project's controller echoes
  it); a command stamped otherwise (a client stamping its own clock) answers the newest status if
  it arrived after it.
- ``strict`` (``lcm-sim --strict``): the real arm's timing. The cycles follow the wall clock; a
  command not in by the end of its cycle is a lost packet and the last torque is applied again
  (FCI's behaviour for torque commands); more than ``lost_packets_tolerance`` (20) consecutive
  lost cycles stop the arm (libfranka's ``communication_constraints_violation``). A command whose
  ``utime`` is more than ``expire_s`` (0.1 s) from the wall clock is dropped and the arm falls back
  to gravity compensation and damping, as drake-franka-driver does (franka_driver.cc,
  DoTorqueControl).

The run ends, with a reason, when the commands stop: in lockstep after ``commands_gone_s`` (0.5 s
of wall clock) without one, with ``--strict`` at the 21st lost cycle (the controller finished, was
stopped, or the link broke). Until its first command the arm rests on its brakes and the robot waits, resending its
status. A malformed command (not torque mode, joint positions or velocities given, not 7 torques,
a torque not finite) or a torque beyond the Panda's limits stops the arm with the reason named
(the driver checks the first, the robot refuses the second); ``lcm-sim`` then ends with exit
code 1. Until the run ends at the next check (50 ms at most), the stopped arm is held by gravity
compensation and the driver's damping in place of its brakes.
"""

from collections import deque
from dataclasses import dataclass
import math
import time

import numpy as np
from pydrake.lcm import DrakeLcm
from pydrake.systems.framework import DiagramBuilder, LeafSystem

import drake as lcmtypes

from moca_drake.devices.lcm_robot import (BASE_COMMAND_NAMES, BASE_STATUS_NAMES, CHANNELS, DECODE_ERRORS, HAND_COMMAND_NAMES, NUM_ARM, CtrlC, OpenLcm, SignalReceiver, _rejected)
from moca_drake.app import kernels
from moca_drake.plant.controller_plant import ArmEffortLimits, MakeMocaControllerPlant
from moca_drake.plant.grasp import AdvanceWithGrasp
from moca_drake.plant.moca_plant import AddMocaPlant, MocaPlantConfig
from moca_drake.robot.chain_kernels import _terms_or_nan
from moca_drake.robot.controller_model import NUM_TERMS, T_B, T_G, T_M
from moca_drake.robot.robot_model import NUM_DOF, RobotModel

LOCKSTEP, STRICT = "lockstep", "strict"
#: drake-franka-driver's damping in its fallback controller (SetGainsForJointStiffnessErrorToTorque).
DRIVER_DAMPING = np.array([37.5, 50.0, 37.5, 25.0, 5.0, 3.75, 2.5])


@dataclass
class LcmSimConfig:
    mode: str = LOCKSTEP
    period: float = 1e-3
    # lockstep: a status unanswered this long (s of wall clock) is published again.
    resend_s: float = 0.05
    # lockstep: the controller is gone when no command has come for this long (s of wall clock).
    commands_gone_s: float = 0.5
    # strict: FCI stops the arm after more than this many consecutive cycles without a command.
    lost_packets_tolerance: int = 20
    # strict: drake-franka-driver's --expire_sec.
    expire_s: float = 0.1
    # No base command for this long (s) stops the base, as a base driver's watchdog does.
    base_command_timeout: float = 0.2
    # lockstep: how far (s) the simulation may fall behind the wall clock and still catch up.
    catch_up_s: float = 0.01


def CheckTorqueCommand(msg, effort_limits) -> str | None:
    """Why a decoded lcmt_panda_command cannot drive the arm (None: it can): the checks
    drake-franka-driver makes in torque mode (DRAKE_THROW_UNLESS in DoTorqueControl), a torque
    that is not finite, and a torque beyond the Panda's joint limits, which the robot refuses."""
    if msg.control_mode_expected != lcmtypes.lcmt_panda_status.CONTROL_MODE_TORQUE:
        return (f"control_mode_expected {msg.control_mode_expected}, not torque "
                f"({lcmtypes.lcmt_panda_status.CONTROL_MODE_TORQUE})")
    if msg.num_joint_position != 0 or msg.num_joint_velocity != 0:
        return (f"num_joint_position {msg.num_joint_position} and num_joint_velocity {msg.num_joint_velocity}: "
                "both must be 0 in torque mode")
    if msg.num_joint_torque != NUM_ARM or len(msg.joint_torque) != NUM_ARM:
        return f"num_joint_torque {msg.num_joint_torque}: the Panda has {NUM_ARM} joints"
    # Seven numbers: plain Python is quicker than numpy's array calls here (once a 1 ms cycle).
    torque = msg.joint_torque
    for i, tau in enumerate(torque):
        if not math.isfinite(tau):
            return f"joint_torque[{i}] = {float(tau)} is not finite"
    for i, (tau, limit) in enumerate(zip(torque, effort_limits)):
        if abs(tau) > limit * (1.0 + 1e-9):
            return (f"joint_torque[{i}] = {tau:.3g} N m beyond the Panda's limit of {limit:g} N m "
                    "(tau_J_range_violation)")
    return None


class ArmLcmLink(LeafSystem):
    """The simulated Panda's 1 ms cycle over LCM (module docstring): publishes the arm's and the
    base's status and obtains the arm's torque command, which is its output ``arm_torque``.

    ``poll(timeout_s)`` receives messages (default: the LCM's HandleSubscriptions); a caller that
    runs the controller in the same process passes one that steps it. ``keep_waiting()``, before
    the first command, returning False gives up (the run ends: no controller)."""

    def __init__(self, lcm: DrakeLcm, config: LcmSimConfig, model: "ArmModel", poll=None, keep_waiting=None):
        super().__init__()
        if config.mode not in (LOCKSTEP, STRICT):
            raise ValueError(f"LcmSimConfig.mode {config.mode!r}: {LOCKSTEP} or {STRICT}")
        self._lcm, self._config = lcm, config
        self._model = model
        self._poll = poll or (lambda timeout: lcm.HandleSubscriptions(max(0, min(5, int(math.ceil(timeout * 1e3))))))
        self._keep_waiting = keep_waiting
        self._arm = self.DeclareVectorInputPort("arm_state", 2 * NUM_ARM)
        self._base = self.DeclareVectorInputPort("base_state", 6)
        self._torque = self.DeclareDiscreteState(NUM_ARM)
        self.DeclarePeriodicUnrestrictedUpdateEvent(config.period, 0.0, self._cycle)
        self.DeclareVectorOutputPort("arm_torque", NUM_ARM, lambda c, o: o.SetFromVector(
            c.get_discrete_state(self._torque).value()), {self.discrete_state_ticket(self._torque)})
        lcm.Subscribe(CHANNELS["command"], self._on_command)
        # What the cycle knows of the link (a process-level I/O boundary, as an LcmSubscriberSystem's
        # buffer): the newest command and whether it answers the newest status.
        self._newest = None  # (decoded command, wall-clock arrival)
        self._answer = None  # the command that answers the status being waited on
        self._status_utime, self._status_bytes, self._base_bytes = None, None, None
        self._recent = deque(maxlen=200)  # the utimes of the statuses published lately
        self._recent_set = set()
        self._last_utime = 0
        self._anchor = None  # wall clock minus simulated time, for the pacing
        self._answered = deque(maxlen=100)  # per cycle: did a command come in time (success rate)
        self._in_time = 0
        self._status_msg = lcmtypes.lcmt_panda_status()
        self._status_msg.num_joints = NUM_ARM
        self._status_msg.joint_velocity_desired = self._status_msg.joint_acceleration_desired = [0.0] * NUM_ARM
        self._previous, self._external = None, np.zeros(NUM_ARM)
        self._status_msg.control_mode = lcmtypes.lcmt_panda_status.CONTROL_MODE_TORQUE
        self._base_msg = lcmtypes.lcmt_drake_signal()
        self._base_msg.dim, self._base_msg.coord = len(BASE_STATUS_NAMES), list(BASE_STATUS_NAMES)
        self._lost_run = 0
        self._commanded = False
        self._fallback = False  # strict: an expired command: gravity compensation and damping
        self.first_command_wall = None
        self.ended = None  # why the arm stopped (None: running)
        self.interrupted = None  # a callable: True once Ctrl-C was pressed (the run ends)
        self.stats = {"statuses": 0, "resent": 0, "commands": 0, "lost_cycles": 0, "expired": 0, "waited_s": 0.0,
                      "longest_wait_s": 0.0}

    def _on_command(self, data: bytes) -> None:
        try:
            msg = lcmtypes.lcmt_panda_command.decode(data)
        except DECODE_ERRORS as e:  # not an lcmt_panda_command (wrong fingerprint) or truncated
            self._stop(f"a message on {CHANNELS['command']} that is not an lcmt_panda_command ({e})")
            return
        self.stats["commands"] += 1
        now = time.monotonic()
        self._newest = (msg, now)
        if self._status_utime is not None and (msg.utime == self._status_utime or msg.utime not in self._recent_set):
            self._answer = msg

    def _interrupted(self, t: float) -> bool:
        if self.interrupted is not None and self.interrupted():
            self._stop(f"interrupted (Ctrl-C) at t = {t:.3f} s")
            return True
        return False

    def _stop(self, reason: str) -> None:
        if self.ended is None:
            self.ended = reason

    def _publish(self, resend: bool = False) -> None:
        if resend:
            self.stats["resent"] += 1
        self._lcm.Publish(CHANNELS["base_status"], self._base_bytes)  # first: the arm's status completes a cycle
        self._lcm.Publish(CHANNELS["status"], self._status_bytes)

    def _status(self, t: float, x: np.ndarray, base: np.ndarray, tau: np.ndarray) -> None:
        utime = max(int(time.time() * 1e6), self._last_utime + 1)  # the driver's stamp: the wall clock, in µs
        self._last_utime = utime
        msg = self._status_msg
        msg.utime = utime
        q, v = x[:NUM_ARM].tolist(), x[NUM_ARM:].tolist()
        msg.joint_position = msg.joint_position_desired = q
        msg.joint_velocity = v
        msg.joint_torque = msg.joint_torque_desired = tau.tolist()
        msg.joint_torque_external = self._external.tolist()
        msg.control_command_success_rate = self._in_time / len(self._answered) if self._answered else 0.0
        msg.robot_mode = (lcmtypes.lcmt_panda_status.kReflex if self.ended else
                          lcmtypes.lcmt_panda_status.kMove if self._commanded else lcmtypes.lcmt_panda_status.kIdle)
        msg.robot_utime = int(round(t * 1e6))  # the robot's clock: the simulated time
        self._status_bytes = msg.encode()
        signal = self._base_msg
        signal.val, signal.timestamp = base.tolist(), msg.robot_utime
        self._base_bytes = signal.encode()
        if len(self._recent) == self._recent.maxlen:
            self._recent_set.discard(self._recent[0])
        self._recent.append(utime)
        self._recent_set.add(utime)
        self._status_utime = utime
        self.stats["statuses"] += 1

    def _count(self, in_time: bool) -> None:
        """One more cycle in the success rate's window (the last 100 cycles)."""
        if len(self._answered) == self._answered.maxlen:
            self._in_time -= self._answered[0]
        self._answered.append(1 if in_time else 0)
        self._in_time += 1 if in_time else 0

    def _pace(self, t: float) -> None:
        """Never ahead of the wall clock; behind it by more than catch_up_s, the pace restarts from
        now (after a stall the simulation does not race)."""
        now = time.monotonic()
        if self._anchor is None or now - (self._anchor + t) > self._config.catch_up_s:
            self._anchor = now - t
            return
        ahead = self._anchor + t - now
        if ahead > 0.0:
            time.sleep(ahead)

    def _hold(self, x: np.ndarray) -> np.ndarray:
        """Gravity compensation and the driver's damping: the arm with no usable command."""
        return self._model.gravity(x[:NUM_ARM]) - DRIVER_DAMPING * x[NUM_ARM:]

    def _cycle(self, context, state) -> None:
        t = context.get_time()
        x = self._arm.Eval(context)
        base = self._base.Eval(context)
        tau_now = context.get_discrete_state(self._torque).value().copy()
        if self._commanded:
            self._pace(t)
        self._answer = None
        q_all = np.concatenate([base[:3], x[:NUM_ARM]])
        v_all = np.concatenate([base[3:], x[NUM_ARM:]])
        if self._previous is not None:  # τ_ext over the last cycle, as the robot estimates it from its model
            q_prev, v_prev = self._previous
            self._external = self._model.dynamics(q_prev, v_prev, v_all, self._config.period) - tau_now
        self._previous = (q_all, v_all)
        self._status(t, x, base, tau_now)
        self._publish()
        if self.ended is not None:  # stopped: the status goes on (mode Reflex) until the run ends
            state.get_mutable_discrete_state(self._torque).SetFromVector(self._hold(x))
            return
        command = self._wait_lockstep(t) if self._config.mode == LOCKSTEP else self._wait_strict(t)
        if self.ended is None and command is not None:
            why = CheckTorqueCommand(command, self._model.limits)
            if why is not None:
                self._stop(f"a command refused at t = {t:.3f} s: {why}")
            elif not self._commanded:
                self._commanded, self.first_command_wall = True, time.monotonic()
                self._anchor = None  # the pace starts with the first command
        if self.ended is not None:
            tau = self._hold(x)
        elif command is None:  # strict: a lost cycle reuses the torque, an expired command falls back
            tau = self._hold(x) if self._fallback else tau_now
        else:
            tau = np.asarray(command.joint_torque, float)
        state.get_mutable_discrete_state(self._torque).SetFromVector(tau)

    def _wait_lockstep(self, t: float):
        config = self._config
        start = sent = time.monotonic()
        while self._answer is None:
            if self._interrupted(t):
                return None
            now = time.monotonic()
            if now - sent > config.resend_s:
                self._publish(resend=True)
                sent = now
            if not self._commanded:
                if self._keep_waiting is not None and not self._keep_waiting():
                    self._stop("no controller")
                    return None
            elif now - start > config.commands_gone_s:
                self._stop(f"the arm's commands stopped at t = {t:.3f} s (none for {config.commands_gone_s:g} s: the "
                           "controller finished, was stopped, or the link broke)")
                return None
            self._poll(config.resend_s)
        waited = time.monotonic() - start
        if self._commanded:
            self.stats["waited_s"] += waited
            self.stats["longest_wait_s"] = max(self.stats["longest_wait_s"], waited)
        self._count(True)
        return self._answer

    def _wait_strict(self, t: float):
        config = self._config
        start = time.monotonic()
        if not self._commanded:  # on its brakes until the first command: wait for it
            while self._newest is None:
                if self._interrupted(t):
                    return None
                if self._keep_waiting is not None and not self._keep_waiting():
                    self._stop("no controller")
                    return None
                if time.monotonic() - start > config.resend_s:
                    self._publish(resend=True)
                    start = time.monotonic()
                self._poll(config.resend_s)
            command, _ = self._newest
            self._newest = None
            return command
        deadline = start + config.period
        while self._newest is None and time.monotonic() < deadline:
            self._poll(deadline - time.monotonic())
        if self._newest is None:
            self._count(False)
            self._lost_run += 1
            self.stats["lost_cycles"] += 1
            if self._lost_run > config.lost_packets_tolerance:
                self._stop(f"communication_constraints_violation at t = {t:.3f} s: {self._lost_run} cycles in a row "
                           f"without a command (FCI tolerates {config.lost_packets_tolerance})")
            return None
        command, _ = self._newest
        self._newest = None
        self._count(True)
        self._lost_run = 0
        if abs(time.time() * 1e6 - command.utime) > config.expire_s * 1e6:
            self.stats["expired"] += 1
            self._fallback = True  # the driver's fallback until a fresh command comes
            return None
        self._fallback = False
        return command


class ArmModel:
    """The arm as the robot knows it, from the controllers' model of MOCA (the same model files as
    the simulated arm's, the hand lumped): its joint torque limits, the torque that holds it
    against gravity, and the arm's rows of its rigid body dynamics."""

    def __init__(self, reflected_inertia: bool = True):
        controller = MakeMocaControllerPlant(reflected_inertia=reflected_inertia)
        self._plant = plant = controller.plant
        self.limits = ArmEffortLimits(plant)
        self._context = plant.CreateDefaultContext()
        self._q = np.zeros(plant.num_positions())
        # The dynamics terms from the model's compiled chain (moca_drake.robot.compiled_model: equal
        # to the plant's to round-off, in one compiled call instead of three of the plant's queries).
        self._chain = RobotModel(controller).compiled.terms_arguments
        self._terms = np.empty(NUM_TERMS)

    def gravity(self, q_arm) -> np.ndarray:
        """g(q_arm): the joint torque that holds the arm still."""
        self._q[3:] = q_arm
        self._plant.SetPositions(self._context, self._q)
        return -self._plant.CalcGravityGeneralizedForces(self._context)[3:]

    def dynamics(self, q, v, v_next, h) -> np.ndarray:
        """[M(q) (v_next - v)/h + C(q, v) v - tau_g(q)] over the arm's joints, for q, v over the base
        and the arm: the joint torque that step took, less what the model applies itself."""
        terms, n = self._terms, NUM_DOF
        _terms_or_nan(*self._chain, np.concatenate([q, v]), terms)
        # M (v_next - v)/h + C(q, v) v + g(q), g the torque that holds the model against gravity.
        rows = terms[T_M:T_M + n * n].reshape(n, n) @ ((v_next - v) / h) + terms[T_B:T_B + n] + terms[T_G:T_G + n]
        return rows[NUM_DOF - NUM_ARM:]


def MakeLcmSimulatedRobot(scene: str, lcm: DrakeLcm, plant_config=None, config: LcmSimConfig | None = None,
                          poll=None, keep_waiting=None):
    """The simulated MOCA's Diagram behind the LCM channels: AddMocaPlant in ``scene``, its arm
    driven by an ArmLcmLink, its base and hand by the commands on their channels. Returns
    (diagram, moca, link, systems)."""

    config = config or LcmSimConfig()
    builder = DiagramBuilder()
    moca = AddMocaPlant(builder, scene, plant_config or MocaPlantConfig())
    plant = moca.plant
    s = {}
    link = s["panda_lcm_link"] = builder.AddNamedSystem("panda_lcm_link", ArmLcmLink(
        lcm, config, ArmModel(moca.reflected_inertia), poll=poll, keep_waiting=keep_waiting))
    builder.Connect(plant.get_state_output_port(moca.panda), link.GetInputPort("arm_state"))
    builder.Connect(plant.get_state_output_port(moca.summit_xl), link.GetInputPort("base_state"))
    builder.Connect(link.GetOutputPort("arm_torque"), moca.get_arm_actuation_input_port())
    base = s["base_command_receiver"] = builder.AddNamedSystem("base_command_receiver", SignalReceiver(
        lcm, CHANNELS["base_command"], BASE_COMMAND_NAMES, timeout=config.base_command_timeout, period=config.period))
    builder.Connect(base.GetOutputPort("value"), moca.get_base_velocity_commanded_input_port())
    hand = s["hand_command_receiver"] = builder.AddNamedSystem("hand_command_receiver", SignalReceiver(
        lcm, CHANNELS["hand_command"], HAND_COMMAND_NAMES, period=1.0 / 80.0))
    builder.Connect(hand.GetOutputPort("value"), moca.get_hand_closure_commanded_input_port())
    diagram = builder.Build()
    diagram.set_name("moca_behind_lcm")
    return diagram, moca, link, s


def RunLcmSim(scene: str, lcm_url: str, duration: float = math.inf, progress=None, wait_for_controller=None,
              door_force: float | None = None, strict: bool = False, lcm: DrakeLcm | None = None,
              poll=None, reflected_inertia: bool = True, commands_timeout: float | None = None) -> dict:
    """``moca-drake lcm-sim SCENE``: the simulated MOCA behind the LCM channels (module docstring),
    in lockstep with its controller (``strict``: the real arm's timing), its grasp and sleeping
    bodies managed as in a scenario run. It waits for the controller's first arm command
    (``wait_for_controller()`` returning False gives up) and ends when the commands stop, the arm
    stops (a refused command, strict's timing), Ctrl-C, or after ``duration``. ``lcm`` and ``poll``:
    an LCM already open (``lcm_url`` is then only reported) and ArmLcmLink's poll;
    ``reflected_inertia``: MocaPlantConfig.reflected_inertia (the arm's drives);
    ``commands_timeout``: LcmSimConfig.commands_gone_s (None: its default). Returns the
    scene's joint angles at the end, why it ended and what the link measured."""
    from pydrake.systems.analysis import Simulator


    lcm = lcm or OpenLcm(lcm_url)
    # The robot's own kernels loaded before the first status (the controller waits 0.5 s at most).
    kernels.Warm(("moca_drake.plant.proximity", "moca_drake.plant.base_velocity_interface", "moca_drake.plant.softhand_driver"))
    plant_config = MocaPlantConfig(reflected_inertia=reflected_inertia)
    if door_force is not None:
        plant_config.door_opening_force = float(door_force)
    config = LcmSimConfig(mode=STRICT if strict else LOCKSTEP)
    if commands_timeout is not None:
        config.commands_gone_s = float(commands_timeout)
    diagram, moca, link, systems = MakeLcmSimulatedRobot(scene, lcm, plant_config, config, poll=poll,
                                                         keep_waiting=wait_for_controller)
    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = moca.plant.GetMyMutableContextFromRoot(context)
    moca.grasp.Initialize(plant_context)
    simulator.Initialize()
    events, t, ended = [], 0.0, None
    with CtrlC() as ctrl_c:
        link.interrupted = lambda: ctrl_c.pressed
        try:
            while t < duration - 1e-9 and link.ended is None:
                t = min(t + 0.05, duration)
                AdvanceWithGrasp(simulator, t, moca.plant, moca.grasp, moca.sleep, [], events=events)
                if progress is not None:
                    progress(t, duration)
        except KeyboardInterrupt:
            ended = f"interrupted (Ctrl-C) at t = {context.get_time():.2f} s"
    t = context.get_time()
    wall = time.monotonic() - link.first_command_wall if link.first_command_wall is not None else 0.0
    angles = {}
    for name in ("closet_door_hinge", "valve_joint"):
        if moca.plant.HasJointNamed(name):
            angles[name + "_deg"] = round(float(np.degrees(moca.plant.GetJointByName(name).get_angle(plant_context))), 1)
    rejected = {name: int(_rejected(systems[name], context)) for name in ("base_command_receiver", "hand_command_receiver")}
    stats = dict(link.stats)
    stats["waited_s"] = round(stats["waited_s"], 3)
    stats["longest_wait_s"] = round(stats["longest_wait_s"], 3)
    return {"scene": scene, "mode": config.mode, "sim_time_s": round(t, 3),
            "realtime_factor": round(t / wall, 3) if wall > 0 else None,
            "messages_rejected": rejected, "link": stats,
            "ended": ended or link.ended or "duration",
            "grasp_events": [(round(a, 2), e) for a, e in events], **angles}

"""The whole loop of Fig. 2 in one Diagram: operator, human interface, robot controllers, plant.

Mode routing follows the mode switch (Section IV): in Locomotion the arm is under the low-stiffness
ArmImpedanceController and the admittance gets the operator's virtual torques (Eq. 16); in
Manipulation the WholeBodyImpedanceController (or its decoupled baseline) drives the arm, its base
virtual torque and the observer's τ_ext,v drive the admittance, the motion planner gives the target
and the tele-impedance interface the stiffness. Drake PortSwitches select the arm torque, the
virtual torque and the external torque; the idle controller is told so (its ``enabled`` input) and
only holds gravity. The selected arm torque passes one last torque-rate limiter and saturation,
so switching controllers cannot step the command. An optional collision reflex on the observer's
τ̂_ext (``TeleoperationConfig.reflex``) stops both controllers and the base when a joint's external
torque exceeds Franka's collision threshold.
"""

from dataclasses import dataclass, field
import copy
import math

from numba import njit
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import DiagramBuilder, InputPortIndex, LeafSystem
from pydrake.systems.primitives import Adder, Demultiplexer, PortSwitch

from moca_drake.errors import InputError
from moca_drake.human.cop_estimator import CopEstimator
from moca_drake.human.emg import EmgProcessor, mvc_from_recording
from moca_drake.human.mode_switch import ModeSwitch, ModeSwitchConfig
from moca_drake.human.motion_planner import MotionPlanner, MotionPlannerConfig
from moca_drake.human.emg_csv import read_emg_csv
from moca_drake.human.human_signal import EMG_CHANNELS
from moca_drake.human.mvnx import BodyModelFromMvnx, read_mvnx
from moca_drake.human.operator_watchdog import OperatorWatchdog, OperatorWatchdogConfig
from moca_drake.human.pose_gate import PoseGate, PoseGateConfig
from moca_drake.human.recorded_operator import RecordedOperator
from moca_drake.human.sesc import IdentifySesc, SescModel, sesc_from_body
from moca_drake.human.synthetic_operator import OperatorConfig, SyntheticOperator
from moca_drake.human.tele_impedance import TeleImpedance, TeleImpedanceConfig
from moca_drake.human.virtual_torques import VirtualTorques
from moca_drake.analysis.monitors import ClearanceMonitor, ContactForceMonitor
from moca_drake.primitives import ConstantVector
from moca_drake.overlay import AddTeleoperationOverlay, OverlayConfig
from moca_drake.plant import Q_READY, AddMocaPlant, MocaPlant, MocaPlantConfig
from moca_drake.robot.admittance import Admittance, AdmittanceConfig, TorqueFrame
from moca_drake.robot.arm_impedance import ArmImpedanceConfig, ArmImpedanceController
from moca_drake.robot.cartesian_impedance_base import pose_vector
from moca_drake.robot.collision_reflex import CollisionReflex, CollisionReflexConfig
from moca_drake.robot.controller_model import NUM_TERMS, ControllerModel, ModelTerms
from moca_drake.robot.external_torque_observer import ExternalTorqueObserver
from moca_drake.robot.robot_model import NUM_ARM, RobotModel
from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceConfig, WholeBodyImpedanceController
from moca_drake.analysis.signal_log import AddSignalLoggers, SignalLoggers


class ModeToPortIndex(LeafSystem):
    """The mode (0 Locomotion, 1 Manipulation) as a PortSwitch selector: input 1 or 2 (input 0 of a
    PortSwitch is the selector itself), and as an ``enabled`` flag per mode."""

    def __init__(self):
        super().__init__()
        self._mode = self.DeclareVectorInputPort("mode", 1)
        mode = {self._mode.ticket()}  # recomputed when the mode changes, not every tick
        self.DeclareAbstractOutputPort("port_index", lambda: AbstractValue.Make(InputPortIndex(1)), self._calc, mode)
        self.DeclareVectorOutputPort("locomotion_enabled", 1, lambda c, o: o.SetAtIndex(0, 1.0 - self._m(c)), mode)
        self.DeclareVectorOutputPort("manipulation_enabled", 1, lambda c, o: o.SetAtIndex(0, self._m(c)), mode)

    def _m(self, context) -> float:
        m = self._mode.Eval(context)[0]
        return 1.0 if math.isfinite(m) and m >= 0.5 else 0.0

    def _calc(self, context, value):
        value.set_value(InputPortIndex(2 if self._m(context) else 1))


@njit(cache=True)
def _planar_to_world(f, psi, out):
    """(F_x, F_y, τ_z) from the base frame into the world: R_z(ψ) on the force."""
    c, s = math.cos(psi), math.sin(psi)
    out[0], out[1], out[2] = c * f[0] - s * f[1], s * f[0] + c * f[1], f[2]


@njit(cache=True)
def _stiffness_to_world(K, psi, out):
    """K_W = R K Rᵀ with R = diag(R_z(ψ), R_z(ψ)), K and K_W 6 x 6 row-major."""
    c, s = math.cos(psi), math.sin(psi)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R = np.zeros((6, 6))
    R[:3, :3] = Rz
    R[3:, 3:] = Rz
    out[:] = (R @ K.reshape(6, 6) @ R.T).ravel()


class BaseToWorld(LeafSystem):
    """Operator-side quantities into the world frame: the virtual torque (F_x, F_y, τ_z), given in
    the base frame, by the measured base yaw; the tele-impedance stiffness, given in the operator's
    frame, by the yaw at Manipulation entry, the rotation with which the motion planner maps the
    hand (K_W = R K Rᵀ, R = diag(R_z(ψ0), R_z(ψ0))). The stiffness output thus changes only when
    the operator's stiffness does, not with every tick of the base's motion."""

    def __init__(self):
        super().__init__()
        self._base = self.DeclareVectorInputPort("base_state", 6)
        self._planar = self.DeclareVectorInputPort("planar_in_base", 3)
        self._yaw0 = self.DeclareVectorInputPort("stiffness_frame_yaw", 1)
        self._stiffness = self.DeclareVectorInputPort("stiffness_in_base", 36)
        self.DeclareVectorOutputPort("planar_in_world", 3, self._calc_planar)
        self.DeclareVectorOutputPort("stiffness_in_world", 36, self._calc_stiffness,
                                     {self._yaw0.ticket(), self._stiffness.ticket()})

    def _calc_planar(self, context, output):
        _planar_to_world(self._planar.Eval(context), self._base.Eval(context)[2], output.get_mutable_value())

    def _calc_stiffness(self, context, output):
        _stiffness_to_world(self._stiffness.Eval(context), self._yaw0.Eval(context)[0], output.get_mutable_value())


class TcpPose(LeafSystem):
    """The TCP pose (x, y, z, qw, qx, qy, qz) in the world, what the operator's camera view and the
    motion planner see, read off the ControllerModel's terms (NaN for a broken measurement)."""

    def __init__(self):
        super().__init__()
        self._terms = self.DeclareVectorInputPort("model_terms", NUM_TERMS)
        self.DeclareVectorOutputPort("ee_pose", 7, self._calc, {self._terms.ticket()})

    def _calc(self, context, output):
        p_WE, q_WE = ModelTerms(self._terms.Eval(context), None).EndEffectorPositionQuaternion()
        out = output.get_mutable_value()
        out[:3] = p_WE
        out[3:] = q_WE if q_WE[0] >= 0.0 else -q_WE  # w ≥ 0


@njit(cache=True)
def _limit_rate(s, u, step, tau_max, out):
    """TorqueRateLimiter's output from its state s = (last command, has one) and its input u."""
    n = out.shape[0]
    if not math.isfinite(u.dot(u)):
        out[:] = s[:n]
        return
    for i in range(n):
        target = u[i] if s[n] == 0.0 else s[i] + min(max(u[i] - s[i], -step), step)
        out[i] = min(max(target, -tau_max[i]), tau_max[i])


@njit(cache=True)
def _store_command(tau, s):
    """TorqueRateLimiter's memory: the command sent, and whether it is one (finite)."""
    n = tau.shape[0]
    s[:n] = tau
    s[n] = 1.0 if math.isfinite(tau.dot(tau)) else 0.0


class TorqueRateLimiter(LeafSystem):
    """The last stage before the Panda: |Δτ| ≤ rate h per tick and |τ| ≤ τ_max; NaN holds the last
    command. The output is this tick's command, from its input and the last command (the state,
    which the periodic update sets to what the output computed); the first tick starts from its
    input (gravity)."""

    def __init__(self, limits, rate: float = 1000.0, period: float = 1e-3):
        super().__init__()
        self._tau_max = np.asarray(limits, float)
        self._step = float(rate) * period
        self._input = self.DeclareVectorInputPort("torque_in", NUM_ARM)
        # The last command (7) and whether there is one (1).
        self._state = self.DeclareDiscreteState(NUM_ARM + 1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self._output = self.DeclareVectorOutputPort(
            "torque_out", NUM_ARM, self._calc, {self.discrete_state_ticket(self._state), self._input.ticket()})

    def _calc(self, context, output):
        _limit_rate(context.get_discrete_state(self._state).value(), self._input.Eval(context), self._step,
                    self._tau_max, output.get_mutable_value())

    def _update(self, context, discrete_state):
        _store_command(self._output.Eval(context), discrete_state.get_mutable_value(self._state))


@dataclass
class OperatorSource:
    """Where the operator's signals come from.

    - ``synthetic``: the SyntheticOperator working through the scenario's tasks (calibrated like a
      subject: SESC from its static postures on a force plate, EMG MVC from its MVC trial).
    - ``mvnx``: an Xsens MVNX recording (``mvnx``), optionally with EMG (``emg``, CSV), played back in
      simulated time. The body model comes from the file's segment points and ``subject_mass``; with
      no force-plate calibration, the SESC is that body model's (de Leva) parameters. The EMG MVC is
      the 99th percentile of the artefact-rejected envelope of the MVC trial (``mvc``, CSV, as the
      EMG) when given, else of the recording's own.
      No hand command is recorded: the hand stays open.
    - ``stream``: a live MVN network stream (MXTP02) on 127.0.0.1:``port``; the body model
      calibrated to the operator (from ``calibration``, an MVNX file of the subject, or the
      stream's first still seconds; ``subject_mass`` for the masses), the SESC that body's; an
      upper-body suit detected then; no hand command. EMG from a
      Delsys Trigno SDK server when ``trigno`` is given (moca_drake.human.trigno), normalized by the
      MVC trial ``mvc`` (CSV, recorded with the same sensors); without it none (the stiffness stays
      at its floor).
    - ``gamepad``: Meshcat's gamepad (needs ``meshcat``) drives the base in Locomotion through the
      admittance; a standing synthetic operator supplies the body signals, so the mode stays
      Locomotion.
    """

    kind: str = "synthetic"
    mvnx: str | None = None
    emg: str | None = None
    mvc: str | None = None  # a dedicated MVC trial for the EMG's normalisation (CSV, as emg)
    port: int = 9763
    subject_mass: float = 75.0
    trigno: "TrignoConfig | None" = None  # live EMG with the stream (moca_drake.human.trigno)
    # The address the MVN stream is received on: this machine only unless asked (stream:HOST:PORT,
    # e.g. 0.0.0.0 for MVN on another computer).
    host: str = "127.0.0.1"
    # The stream's calibration to the operator (moca_drake.human.calibration): from an MVNX file of
    # the same subject (stream:PORT,calibration:FILE.mvnx), else from the stream's first still
    # seconds (``calibration_config``).
    calibration: str | None = None
    calibration_config: "CalibrationConfig | None" = None

    @staticmethod
    def Parse(text: str) -> "OperatorSource":
        """From the CLI's form: synthetic | mvnx:FILE[,emg:FILE[,mvc:FILE]] | stream:PORT | gamepad."""
        if text in ("synthetic", "gamepad"):
            return OperatorSource(kind=text)
        if text.startswith("mvnx:"):
            parts = text.split(",")
            source = OperatorSource(kind="mvnx", mvnx=parts[0][len("mvnx:"):])
            for part in parts[1:]:
                kind, _, name = part.partition(":")
                if kind not in ("emg", "mvc") or getattr(source, kind) is not None:
                    raise InputError(f"--operator {text!r}: after the MVNX file emg:FILE and then mvc:FILE can follow, "
                                     f"got {part!r}.")
                if not name:
                    raise InputError(f"--operator {text!r}: {kind}: needs a file name.")
                setattr(source, kind, name)
            if not source.mvnx:
                raise InputError(f"--operator {text!r}: mvnx: needs a file name.")
            if source.mvc is not None and source.emg is None:
                raise InputError(f"--operator {text!r}: mvc:FILE (an MVC trial) needs the recording's emg:FILE.")
            return source
        if text.startswith("stream:"):
            parts = text.split(",")
            host, _, port_text = parts[0][len("stream:"):].rpartition(":")
            try:
                port = int(port_text)
            except ValueError:
                raise InputError(f"--operator {text!r}: stream:[HOST:]PORT needs a UDP port number.") from None
            if not 1 <= port <= 65535:
                raise InputError(f"--operator {text!r}: a UDP port is a number from 1 to 65535.")
            source = OperatorSource(kind="stream", port=port, host=host or "127.0.0.1")
            for part in parts[1:]:
                kind, _, name = part.partition(":")
                if kind == "emg" and name.startswith("trigno:") and source.trigno is None:
                    from moca_drake.human.trigno import TrignoConfig

                    source.trigno = TrignoConfig.Parse(name[len("trigno:"):])
                elif kind == "mvc" and name and source.mvc is None:
                    source.mvc = name
                elif kind == "calibration" and name and source.calibration is None:
                    source.calibration = name
                else:
                    raise InputError(f"--operator {text!r}: after stream:PORT emg:trigno:HOST[:CMD_PORT:DATA_PORT]"
                                     f"[/BICEPS/TRICEPS], mvc:FILE and calibration:FILE.mvnx can follow, got {part!r}.")
            if source.trigno is not None and source.mvc is None:
                raise InputError(f"--operator {text!r}: live EMG needs an MVC trial recorded with the same sensors: "
                                 "add ,mvc:FILE (`moca-drake trigno-record HOST --out FILE.csv` records one).")
            if source.mvc is not None and source.trigno is None:
                raise InputError(f"--operator {text!r}: mvc:FILE needs the live EMG emg:trigno:HOST before it.")
            return source
        raise InputError(f"--operator {text!r}: expected synthetic, mvnx:FILE[,emg:FILE[,mvc:FILE]], "
                         "stream:PORT[,emg:trigno:HOST,mvc:FILE] or gamepad.")

    @property
    def live(self) -> bool:
        return self.kind in ("stream", "gamepad")


@dataclass
class TeleoperationConfig:
    """How MakeTeleoperationDiagram builds the loop."""

    scene: str = "navigation"
    # "coupled": the whole-body controller in Manipulation; "decoupled": Section VI's baseline.
    controller: str = "coupled"
    plant: MocaPlantConfig = field(default_factory=MocaPlantConfig)
    admittance: AdmittanceConfig = field(default_factory=AdmittanceConfig)
    whole_body: WholeBodyImpedanceConfig = field(default_factory=WholeBodyImpedanceConfig)
    arm: ArmImpedanceConfig = field(default_factory=ArmImpedanceConfig)
    operator: OperatorConfig = field(default_factory=OperatorConfig)
    mode_switch: ModeSwitchConfig = field(default_factory=ModeSwitchConfig)
    planner: MotionPlannerConfig = field(default_factory=MotionPlannerConfig)
    tele_impedance: TeleImpedanceConfig = field(default_factory=TeleImpedanceConfig)
    # The plausibility gate on every pose source (human/pose_gate.py).
    pose_gate: PoseGateConfig = field(default_factory=PoseGateConfig)
    # SESC calibration of the operator: number of static postures and force-plate noise (m).
    calibration_postures: int = 60
    calibration_noise: float = 0.002
    operator_source: OperatorSource = field(default_factory=OperatorSource)
    # The collision reflex on the observer's τ̂_ext (robot/collision_reflex.py), on by default as on
    # the Panda; None leaves it out. The grasp draws a captured object in over GraspConfig.draw_time,
    # so taking the door handle or the drill does not trip it.
    reflex: CollisionReflexConfig | None = field(default_factory=CollisionReflexConfig)
    # Sampling period of the signal log (moca_drake.analysis.signal_log), s; None logs nothing.
    log_period: float | None = 0.02
    # What is drawn beside the robot in Meshcat when there is one (moca_drake.overlay): the operator,
    # the support polygon with its dead-zone and the CoP, the virtual torque, the stiffness
    # ellipsoid, the mode.
    overlay: OverlayConfig = field(default_factory=OverlayConfig)


@dataclass
class Teleoperation:
    diagram: object
    moca: MocaPlant
    systems: dict  # name -> system
    loggers: SignalLoggers | None = None  # the signal log (moca_drake.analysis.signal_log)
    # What the user should know about this diagram (e.g. a recording that cannot drive the base).
    notes: list = field(default_factory=list)
    # The operator's calibration (a live stream's: moca_drake.human.calibration.Calibration).
    calibration: object = None

    def __getitem__(self, name):
        return self.systems[name]


def AddRobotSide(builder: DiagramBuilder, config: "TeleoperationConfig", robot_state, base_state, arm_effort_limits,
                 add=None, operator_lost=None, link_lost=None) -> dict:
    """Adds the robot side of Fig. 2 to ``builder`` and returns its systems by name: the
    ControllerModel, the arm (Locomotion) and whole-body (Manipulation) impedance controllers with
    their references, the mode's switches, the final torque-rate limiter, the external-torque
    observer, the admittance (and the collision reflex if ``config.reflex``).

    ``robot_state`` is an output port of the measured (q, v) of base and arm (20), ``base_state`` of
    the base's (x, y, ψ, ẋ, ẏ, ψ̇). Left for the caller to connect: the limiter's ``torque_out``
    (the arm's torque command) and the admittance's ``base_velocity_commanded`` to the robot;
    ``mode_selector``'s ``mode`` (the mode switch); ``base_to_world``'s ``planar_in_base`` (the
    virtual torques), ``stiffness_in_base`` and ``stiffness_frame_yaw`` (tele-impedance, planner);
    the whole-body controller's ``ee_pose_desired`` and ``ee_twist_desired`` (the planner).
    ``add(name, system)`` adds a named system (default ``builder.AddNamedSystem``). ``operator_lost``
    (an output port, OperatorWatchdog's): when set, the admittance brings the base to rest (its
    ``stop`` input, with the collision reflex's if there is one). ``link_lost`` (an output port): when
    set, both controllers command their safe torque and the base stops (the robot's status over
    LCM gone stale, moca_drake.lcm_robot).
    """
    add = add or builder.AddNamedSystem
    systems = {}

    def named(name, system):
        systems[name] = add(name, system)
        return systems[name]

    model = RobotModel()
    controller_model = named("controller_model", ControllerModel(RobotModel(model.controller_plant)))
    adm_config = config.admittance
    wb_config = config.whole_body
    whole_body = named("whole_body_impedance", WholeBodyImpedanceController(wb_config, model=model))
    arm = named("arm_impedance", ArmImpedanceController(config.arm, model=RobotModel(model.controller_plant)))
    admittance = named("admittance", Admittance(adm_config))
    observer = named("external_torque_observer", ExternalTorqueObserver(model=RobotModel(model.controller_plant)))
    limiter = named("torque_rate_limiter", TorqueRateLimiter(arm_effort_limits, wb_config.limits.torque_rate_limit))
    selector = named("mode_selector", ModeToPortIndex())
    tcp = named("tcp_pose", TcpPose())
    to_world = named("base_to_world", BaseToWorld())
    zero3 = named("zero3", ConstantVector(np.zeros(3)))
    zero6 = named("zero6", ConstantVector(np.zeros(6)))
    base_demux = named("base_state_split", Demultiplexer([3, 3]))

    for sink in (whole_body.get_robot_state_input_port(), arm.get_robot_state_input_port(),
                 observer.get_robot_state_input_port(), controller_model.get_robot_state_input_port()):
        builder.Connect(robot_state, sink)
    terms = controller_model.get_model_terms_output_port()
    for sink in (whole_body.get_model_terms_input_port(), arm.get_model_terms_input_port(),
                 observer.get_model_terms_input_port(), tcp.GetInputPort("model_terms")):
        builder.Connect(terms, sink)
    builder.Connect(base_state, base_demux.get_input_port())
    builder.Connect(base_state, admittance.get_base_state_measured_input_port())
    builder.Connect(base_state, to_world.GetInputPort("base_state"))

    arm_switch = named("arm_torque_switch", PortSwitch(NUM_ARM))
    vir_switch = named("virtual_torque_switch", PortSwitch(3))
    ext_switch = named("external_torque_switch", PortSwitch(3))
    for switch in (arm_switch, vir_switch, ext_switch):
        switch.DeclareInputPort("locomotion")
        switch.DeclareInputPort("manipulation")
        builder.Connect(selector.GetOutputPort("port_index"), switch.get_port_selector_input_port())
    builder.Connect(arm.get_arm_torque_commanded_output_port(), arm_switch.GetInputPort("locomotion"))
    builder.Connect(whole_body.get_arm_torque_commanded_output_port(), arm_switch.GetInputPort("manipulation"))
    builder.Connect(arm_switch.get_output_port(), limiter.GetInputPort("torque_in"))
    # The Panda's joint-torque sensing: the command within the effort limits is what the arm applies.
    builder.Connect(limiter.GetOutputPort("torque_out"), observer.get_arm_torque_measured_input_port())
    builder.Connect(to_world.GetOutputPort("planar_in_world"), vir_switch.GetInputPort("locomotion"))
    builder.Connect(whole_body.get_base_virtual_torque_output_port(), vir_switch.GetInputPort("manipulation"))
    builder.Connect(vir_switch.get_output_port(), admittance.get_virtual_torque_input_port())
    builder.Connect(zero3.get_output_port(), ext_switch.GetInputPort("locomotion"))
    builder.Connect(observer.get_base_external_torque_estimated_output_port() if wb_config.coupled
                    else zero3.get_output_port(), ext_switch.GetInputPort("manipulation"))
    builder.Connect(ext_switch.get_output_port(), admittance.get_external_torque_input_port())
    builder.Connect(selector.GetOutputPort("locomotion_enabled"), arm.get_enabled_input_port())
    builder.Connect(selector.GetOutputPort("manipulation_enabled"), whole_body.get_enabled_input_port())
    builder.Connect(to_world.GetOutputPort("stiffness_in_world"), whole_body.get_stiffness_desired_input_port())
    # What stops the controllers (their safe command: gravity plus joint damping, zero base torque):
    # the collision reflex, and a lost link to the robot (LCM, moca_drake.lcm_robot). What stops the
    # base: those, and a lost operator. Several are summed: at or above 0.5 (NaN too) is a stop.
    arm_stops = []
    if config.reflex is not None:
        reflex = named("collision_reflex", CollisionReflex(config.reflex))
        builder.Connect(observer.get_external_torque_estimated_output_port(),
                        reflex.get_external_torque_estimated_input_port())
        arm_stops.append(reflex.get_reflex_output_port())
    if link_lost is not None:
        arm_stops.append(link_lost)

    def either(name, ports):
        if len(ports) == 1:
            return ports[0]
        adder = named(name, Adder(len(ports), 1))
        for i, port in enumerate(ports):
            builder.Connect(port, adder.get_input_port(i))
        return adder.get_output_port()

    if arm_stops:
        stop = either("arm_stop", arm_stops)
        for port in (whole_body.get_stop_input_port(), arm.get_stop_input_port()):
            builder.Connect(stop, port)
    base_stops = arm_stops + ([operator_lost] if operator_lost is not None else [])
    if base_stops:
        builder.Connect(either("base_stop", base_stops), admittance.get_stop_input_port())

    # Locomotion references: hold the TCP where q_ready puts it relative to the arm's base.
    arm.model.SetState(np.concatenate([np.zeros(3), Q_READY]), np.zeros(10))
    X_RE = arm.model.EndEffectorPoseInArmBase()
    for name, port, value in (("arm_pose_reference", arm.get_ee_pose_desired_input_port(), pose_vector(X_RE)),
                              ("arm_posture_reference", arm.get_posture_desired_input_port(), Q_READY),
                              ("arm_stiffness_reference", arm.get_stiffness_desired_input_port(),
                               arm.initial_stiffness().ravel()),
                              ("whole_body_posture_reference", whole_body.get_posture_desired_input_port(),
                               np.concatenate([np.zeros(3), Q_READY]))):
        source = named(name, ConstantVector(value))
        builder.Connect(source.get_output_port(), port)
    for port in (arm.get_ee_twist_desired_input_port(), arm.get_ee_acceleration_desired_input_port(),
                 whole_body.get_ee_acceleration_desired_input_port()):
        builder.Connect(zero6.get_output_port(), port)
    return systems


def _recorded_mvc(emg_config, emg, trial=None) -> np.ndarray:
    """The MVC normalisation of a recorded EMG file, with the filters designed for the file's own
    sample rate (set in ``emg_config``): the 99th percentile of the envelope after its first 0.5 s,
    its artefacts rejected (moca_drake.human.emg.reject_artefacts), of the dedicated MVC trial
    ``trial`` when given (an EmgRecording at the same sample rate), else of the recording itself.
    A rate too low for surface EMG, a recording under 1 s, a trial at another rate or a flat
    channel is an error naming the file."""
    from moca_drake.human.emg_csv import EmgCsvError

    emg_config.sample_rate = float(emg.sample_rate)
    try:
        processor = EmgProcessor(emg_config)
    except ValueError:
        raise EmgCsvError(f"{emg.path}: sampled at {emg.sample_rate:.0f} Hz, too low for surface EMG: its "
                          f"{emg_config.band[0]:.0f}-{emg_config.band[1]:.0f} Hz band needs more than "
                          f"{2 * emg_config.band[1]:.0f} Hz (1 kHz or more).") from None
    source = trial if trial is not None else emg
    if trial is not None and abs(trial.sample_rate - emg.sample_rate) > 0.01 * emg.sample_rate:
        raise EmgCsvError(f"{trial.path}: the MVC trial is sampled at {trial.sample_rate:.0f} Hz, the recording "
                          f"{emg.path} at {emg.sample_rate:.0f} Hz: both must come from the same acquisition.")
    duration = float(source.times_s[-1] - source.times_s[0])
    if duration < 1.0:
        raise EmgCsvError(f"{source.path}: {duration:.2f} s of EMG; the MVC normalisation needs at least 1 s.")
    mvc = mvc_from_recording(processor, source.samples, percentile=99.0)
    flat = [name for name, value in zip(EMG_CHANNELS, mvc) if not value > 0.0]
    if flat:
        raise EmgCsvError(f"{source.path}: the {flat[0]} channel carries no signal (its envelope is zero)." if len(flat) == 1
                          else f"{source.path}: the {' and '.join(flat)} channels carry no signal (their envelopes are zero).")
    return mvc


def AddOperatorSource(builder: DiagramBuilder, config: "TeleoperationConfig", tasks, add=None, notify=None,
                      calibrations: list | None = None):
    """Adds the operator of ``config.operator_source`` ("operator": a SyntheticOperator working
    through ``tasks``, a RecordedOperator of an MVNX recording, or a LiveOperator of an MVN stream)
    and calibrates what the human side needs from it, as an experimenter calibrates a subject before
    a session: returns (operator, body model, SESC). A synthetic operator's SESC is identified from
    its own calibration postures and its EMG MVC (set in ``config.tele_impedance.emg.mvc``) from its
    own MVC recording; a recording's MVC is the 99th percentile of the envelope of its MVC trial
    (or of the recording itself), artefacts rejected. A live stream is calibrated to the operator
    (moca_drake.human.calibration: from ``source.calibration``, an MVNX file of the subject, or
    from the stream's first still seconds, ``notify(message)`` told as it waits); the calibration
    is appended to ``calibrations``."""
    add = add or builder.AddNamedSystem
    source = config.operator_source
    processor = EmgProcessor(config.tele_impedance.emg)
    if source.kind in ("synthetic", "gamepad"):
        operator = add("operator", SyntheticOperator(tasks if source.kind == "synthetic" else [], config.operator))
        body = operator.body
        sesc = IdentifySesc(*operator.calibration_data(config.calibration_postures, config.calibration_noise),
                            prior=operator.nominal_body)
        config.tele_impedance.emg.mvc = list(mvc_from_recording(processor, operator.mvc_recording(), percentile=50.0))
    elif source.kind == "mvnx":
        recording = read_mvnx(source.mvnx)
        emg = read_emg_csv(source.emg) if source.emg else None
        trial = read_emg_csv(source.mvc) if source.mvc else None
        operator = add("operator", RecordedOperator(recording, emg))
        body = BodyModelFromMvnx(recording, source.subject_mass)
        sesc = SescModel(d=sesc_from_body(body), calibration_rms_m=float("nan"), num_postures=0)
        if emg is not None:
            config.tele_impedance.emg.mvc = list(_recorded_mvc(config.tele_impedance.emg, emg, trial))
    elif source.kind == "stream":
        from moca_drake.human.mvn_stream import LiveOperator, MvnStreamReceiver

        emg = None
        if source.trigno is not None:
            from moca_drake.human.trigno import TrignoClient, TrignoEmg

            trial = read_emg_csv(source.mvc)
            client = TrignoClient(source.trigno)  # asks the server its rate (FRAME INTERVAL?, MAX SAMPLES EMG?)
            rate = client.sample_rate
            if abs(trial.sample_rate - rate) > 0.01 * rate:
                client.close()
                raise InputError(f"{source.mvc}: the MVC trial is sampled at {trial.sample_rate:.1f} Hz, the Trigno "
                                 f"server's EMG at {rate:.1f} Hz: record the trial with the same sensors "
                                 "(moca-drake trigno-record).")
            config.tele_impedance.emg.mvc = list(_recorded_mvc(config.tele_impedance.emg, trial))
            config.tele_impedance.emg.sample_rate = rate  # the live EMG's filters at the server's rate
            emg = add("trigno_emg", TrignoEmg(client, period=config.operator.period))
        from moca_drake.human.calibration import CalibrateFromFile, CalibrateFromStream

        receiver = MvnStreamReceiver(source.port, host=source.host)
        try:
            if source.calibration is not None:
                calibration = CalibrateFromFile(source.calibration, source.subject_mass)
            else:
                calibration = CalibrateFromStream(receiver, source.subject_mass, source.calibration_config,
                                                  notify=notify)
        except BaseException:
            receiver.close()
            raise
        if calibrations is not None:
            calibrations.append(calibration)
        operator = add("operator", LiveOperator(receiver, tracks_legs=calibration.tracks_legs))
        operator.emg_source = emg  # the tele-impedance takes its EMG from here (AddHumanSide)
        body = calibration.body
        sesc = SescModel(d=sesc_from_body(body), calibration_rms_m=float("nan"), num_postures=0)
    else:
        raise ValueError(f"OperatorSource.kind must be synthetic, mvnx, stream or gamepad, got {source.kind!r}.")
    return operator, body, sesc


def AddHumanSide(builder: DiagramBuilder, config: "TeleoperationConfig", operator, body, sesc, robot: dict,
                 moca: MocaPlant, meshcat=None, add=None, notes: list | None = None, poses=None,
                 gate=None) -> dict:
    """Adds the human side of Fig. 2 (CoP estimator, virtual torques, mode switch, motion planner,
    tele-impedance; a gamepad's virtual torque instead of the lean's with the gamepad source) on
    ``operator``'s signals and connects it to the robot side's systems ``robot`` (AddRobotSide) and
    to the hand; returns its systems by name. A recording without leg tracking (an "UpperBody" MVNX:
    no feet, so no support polygon and no CoP) leaves the Locomotion input neutral (ΔCP = 0: the
    base does not drive) and says so in ``notes``; Manipulation works as with any recording.
    ``poses``: the output port of the segment poses to use (default the operator's own; the loop
    passes the PoseGate's); ``gate``: that PoseGate, whose ``frame_time`` the virtual torques'
    derivative takes for an operator with time-stamped frames."""
    add = add or builder.AddNamedSystem
    systems = {}

    def named(name, system):
        systems[name] = add(name, system)
        return systems[name]

    period = config.operator.period
    to_world, tcp, base_demux = robot["base_to_world"], robot["tcp_pose"], robot["base_state_split"]
    whole_body = robot["whole_body_impedance"]
    cop = named("cop_estimator", CopEstimator(sesc, body, period=period))
    virtual = named("virtual_torques", VirtualTorques(virtual_mass=config.admittance.mass[0], period=period))
    switch = named("mode_switch", ModeSwitch(config.mode_switch))
    planner = named("motion_planner", MotionPlanner(config.planner))
    tele = named("tele_impedance", TeleImpedance(body, config.tele_impedance))
    poses = poses or operator.GetOutputPort("segment_poses")
    for sink in (cop.get_segment_poses_input_port(), switch.get_segment_poses_input_port(),
                 planner.get_segment_poses_input_port(), tele.get_segment_poses_input_port()):
        builder.Connect(poses, sink)
    emg_source = getattr(operator, "emg_source", None)  # a live operator's EMG system (TrignoEmg), if any
    if emg_source is not None:
        systems["trigno_emg"] = emg_source
    builder.Connect((emg_source or operator).GetOutputPort("emg"), tele.get_emg_input_port())
    if operator.HasOutputPort("frame_time") and gate is not None:  # a recording's or a stream's own times
        builder.Connect(gate.GetOutputPort("frame_time"), virtual.get_frame_time_input_port())
    if getattr(operator, "tracks_legs", True):
        builder.Connect(cop.GetOutputPort("cop_displacement"), virtual.get_cop_displacement_input_port())
    else:
        neutral = named("cop_displacement_neutral", ConstantVector(np.zeros(2)))
        builder.Connect(neutral.get_output_port(), virtual.get_cop_displacement_input_port())
        if notes is not None:
            notes.append(f"{operator.source_path}: configuration {operator.configuration!r} has no leg tracking: "
                         "the feet, and so the lean, are not measured; Locomotion input stays neutral (the base "
                         "does not drive); the arm gestures and Manipulation work.")
    if config.operator_source.kind == "gamepad":
        if meshcat is None:
            raise InputError("The gamepad operator needs Meshcat (moca-drake run ... --meshcat).")
        from moca_drake.human.joystick import JoystickVirtualTorque

        joystick = named("gamepad", JoystickVirtualTorque.FromMeshcat(meshcat))
        builder.Connect(joystick.GetOutputPort("virtual_torque"), to_world.GetInputPort("planar_in_base"))
    else:
        builder.Connect(virtual.get_virtual_torque_output_port(), to_world.GetInputPort("planar_in_base"))
    builder.Connect(tele.GetOutputPort("stiffness_desired"), to_world.GetInputPort("stiffness_in_base"))
    builder.Connect(planner.GetOutputPort("base_yaw_at_entry"), to_world.GetInputPort("stiffness_frame_yaw"))
    builder.Connect(switch.GetOutputPort("mode"), robot["mode_selector"].GetInputPort("mode"))
    builder.Connect(switch.GetOutputPort("phase"), planner.get_phase_input_port())
    builder.Connect(tcp.GetOutputPort("ee_pose"), planner.get_ee_pose_measured_input_port())
    builder.Connect(base_demux.get_output_port(0), planner.get_base_pose_measured_input_port())
    builder.Connect(planner.GetOutputPort("ee_pose_desired"), whole_body.get_ee_pose_desired_input_port())
    builder.Connect(planner.GetOutputPort("ee_twist_desired"), whole_body.get_ee_twist_desired_input_port())
    if operator.HasOutputPort("hand_closure_commanded"):
        builder.Connect(operator.GetOutputPort("hand_closure_commanded"), moca.get_hand_closure_commanded_input_port())
    else:
        hand = named("hand_open", ConstantVector(np.zeros(1)))
        builder.Connect(hand.get_output_port(), moca.get_hand_closure_commanded_input_port())
    if isinstance(operator, SyntheticOperator):
        builder.Connect(base_demux.get_output_port(0), operator.GetInputPort("base_pose_observed"))
        builder.Connect(tcp.GetOutputPort("ee_pose"), operator.GetInputPort("ee_pose_observed"))
        builder.Connect(switch.GetOutputPort("phase"), operator.GetInputPort("phase_observed"))
    return systems


def AddMonitors(builder: DiagramBuilder, moca: MocaPlant, add=None) -> dict:
    """The measurements of the scenarios (not part of the loop): the drill's force on the wall and
    the door's clearance to the platform and the arm (the hand touches the handle by design)."""
    add = add or builder.AddNamedSystem
    plant = moca.plant
    systems = {}
    robot_bodies = [plant.get_body(i) for name in ("summit_xl", "panda")
                    for i in plant.GetBodyIndices(plant.GetModelInstanceByName(name))]
    if plant.HasModelInstanceNamed("drill") and plant.HasModelInstanceNamed("wall"):
        tool = systems["tool_force_monitor"] = add("tool_force_monitor", ContactForceMonitor(
            plant, [plant.GetBodyByName("drill_body")], [plant.GetBodyByName("wall_body")]))
        builder.Connect(plant.get_contact_results_output_port(), tool.get_contact_results_input_port())
    if plant.HasBodyNamed("closet_door"):
        platform = [plant.get_body(i) for i in plant.GetBodyIndices(plant.GetModelInstanceByName("summit_xl"))]
        clearance = systems["door_clearance_monitor"] = add("door_clearance_monitor", ClearanceMonitor(
            plant, moca.scene_graph, [plant.GetBodyByName("closet_door")], robot_bodies, subset=platform))
        builder.Connect(moca.scene_graph.get_query_output_port(), clearance.get_query_object_input_port())
        builder.Connect(plant.get_body_poses_output_port(), clearance.get_body_poses_input_port())
    return systems


def MakeTeleoperationDiagram(config: TeleoperationConfig, tasks, meshcat=None, pose_filter=None,
                             stiffness_filter=None, lcm=None, lcm_config=None, robot_link=None,
                             notify=None) -> Teleoperation:
    """Builds the loop of Fig. 2: the plant (AddMocaPlant), the robot side (AddRobotSide), the
    operator of ``config.operator_source`` (AddOperatorSource; a synthetic operator works through
    ``tasks``), the human side (AddHumanSide), the measurements (AddMonitors) and the signal log.
    Every system is added by name (see ``Teleoperation.systems``). ``pose_filter``: a system with
    one input and one output of segment poses put between the operator and the plausibility gate
    (moca_drake.faults.FaultInjector corrupts the poses there). ``stiffness_filter``: the same between
    the tele-impedance's stiffness (in the world frame) and the whole-body controller's reference
    (moca_drake.faults.ReferenceFaultInjector). ``lcm`` (a DrakeLcm): the loop without the plant,
    joined to a robot (the real MOCA or ``moca-drake lcm-sim``) by LCM messages
    (moca_drake.lcm_robot.AddLcmRobotInterface, configured by ``lcm_config``): no monitors, no
    playback, and ``Teleoperation.moca`` is the LCM interface; the diagram holds no
    LcmInterfaceSystem (the caller adds one where the LCM is pumped). ``robot_link`` (a
    moca_drake.robot_process.Channel): the loop without the plant, stepped in lockstep with the
    simulated MOCA in a process of its own (moca_drake.robot_process.RobotProcess): no monitors, no
    playback, and ``Teleoperation.moca`` is the link's interface.
    """
    if config.controller not in ("coupled", "decoupled"):
        raise ValueError(f"TeleoperationConfig.controller must be 'coupled' or 'decoupled', got {config.controller!r}.")
    config = copy.deepcopy(config)  # the settings derived below (frames, MVC, scale) stay local
    config.admittance.virtual_torque_frame = TorqueFrame.kWorld
    config.whole_body.coupled = config.controller == "coupled"
    config.whole_body.admittance = config.admittance
    config.operator.planner_scale = config.planner.scale
    builder = DiagramBuilder()
    if robot_link is not None:
        from moca_drake.robot_process import AddProcessRobotInterface

        moca = AddProcessRobotInterface(builder, robot_link, config.plant)
        base_state, link_lost = moca.get_base_state_output_port(), None
    elif lcm is None:
        moca = AddMocaPlant(builder, config.scene, config.plant)
        base_state, link_lost = moca.plant.get_state_output_port(moca.summit_xl), None
    else:
        from moca_drake.lcm_robot import AddLcmRobotInterface

        moca = AddLcmRobotInterface(builder, lcm, lcm_config)
        base_state, link_lost = moca.get_base_state_output_port(), moca.get_link_lost_output_port()
    plant = moca.plant
    calibrations = []
    operator, body, sesc = AddOperatorSource(builder, config, tasks, notify=notify, calibrations=calibrations)
    # Every pose source through the plausibility gate; the watchdog watches what the gate passes.
    gate = builder.AddNamedSystem("pose_gate", PoseGate(body, config.pose_gate, period=config.operator.period,
                                                        check_legs=getattr(operator, "tracks_legs", True)))
    source_poses = operator.GetOutputPort("segment_poses")
    if pose_filter is not None:
        builder.AddNamedSystem("pose_filter", pose_filter)
        builder.Connect(source_poses, pose_filter.get_input_port(0))
        source_poses = pose_filter.get_output_port(0)
    builder.Connect(source_poses, gate.get_segment_poses_input_port())
    if operator.HasOutputPort("frame_time"):  # the frames' own time stamps (recordings, streams)
        builder.Connect(operator.GetOutputPort("frame_time"), gate.get_frame_time_input_port())
    poses = gate.GetOutputPort("segment_poses")
    watchdog = builder.AddNamedSystem("operator_watchdog", OperatorWatchdog(
        OperatorWatchdogConfig(period=config.operator.period)))
    builder.Connect(poses, watchdog.get_segment_poses_input_port())
    systems = AddRobotSide(builder, config, moca.get_robot_state_output_port(), base_state, moca.arm_effort_limits(),
                           operator_lost=watchdog.GetOutputPort("operator_lost"), link_lost=link_lost)
    builder.Connect(systems["torque_rate_limiter"].GetOutputPort("torque_out"), moca.get_arm_actuation_input_port())
    builder.Connect(systems["admittance"].get_base_velocity_commanded_output_port(),
                    moca.get_base_velocity_commanded_input_port())
    systems["operator"], systems["pose_gate"], systems["operator_watchdog"] = operator, gate, watchdog
    notes = [calibrations[0].Describe()] if calibrations else []
    systems.update(AddHumanSide(builder, config, operator, body, sesc, systems, moca, meshcat, notes=notes, poses=poses,
                                gate=gate))
    if plant is not None:
        systems.update(AddMonitors(builder, moca))
    else:
        systems.update(moca.systems)
    if stiffness_filter is not None:
        stiffness = systems["base_to_world"].GetOutputPort("stiffness_in_world")
        reference = systems["whole_body_impedance"].get_stiffness_desired_input_port()
        builder.Disconnect(stiffness, reference)
        systems["stiffness_filter"] = builder.AddNamedSystem("stiffness_filter", stiffness_filter)
        builder.Connect(stiffness, stiffness_filter.get_input_port(0))
        builder.Connect(stiffness_filter.get_output_port(0), reference)
    loggers = None
    if config.log_period is not None:
        loggers = AddSignalLoggers(builder, systems, plant, config.log_period)

    if meshcat is not None and plant is not None:
        from moca_drake.visualization import AddMocaVisualizer

        AddMocaVisualizer(builder, moca.scene_graph, meshcat, scene=config.scene)
        if config.overlay.enabled():
            systems["overlay"] = AddTeleoperationOverlay(
                builder, systems, meshcat, body, poses, config.overlay,
                dead_zone_fraction=systems["cop_estimator"].dead_zone_fraction)
    if robot_link is not None:
        moca.Finalize(builder)  # the link's receiving end, the last system
    diagram = builder.Build()
    diagram.set_name("moca_teleoperation")
    return Teleoperation(diagram=diagram, moca=moca, systems=systems, loggers=loggers, notes=notes,
                         calibration=calibrations[0] if calibrations else None)

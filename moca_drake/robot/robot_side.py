"""The robot side of Fig. 2 in one call: the controllers of both modes, the switches between them, the
last torque stage and the frames the operator's quantities are turned into (AddRobotSide).
"""

import copy
from dataclasses import dataclass, field
import enum

import numpy as np
from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort
from pydrake.systems.primitives import Adder, Demultiplexer, PortSwitch

from moca_drake.primitives import ConstantVector
from moca_drake.plant.controller_plant import MakeMocaControllerPlant
from moca_drake.plant.models import Q_READY
from moca_drake.robot.admittance import Admittance, AdmittanceConfig, TorqueFrame
from moca_drake.robot.arm_impedance import ArmImpedanceConfig, ArmImpedanceController
from moca_drake.robot.cartesian_impedance_base import pose_vector
from moca_drake.robot.collision_reflex import CollisionReflex, CollisionReflexConfig
from moca_drake.robot.controller_model import ControllerModel
from moca_drake.robot.external_torque_observer import ExternalTorqueObserver, ExternalTorqueObserverConfig
from moca_drake.robot.robot_model import NUM_ARM, RobotModel
from moca_drake.robot.robot_side_systems import BaseToWorld, ModeToPortIndex, TcpPose, TorqueRateLimiter
from moca_drake.robot.robot_tick import RobotTick
from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceConfig, WholeBodyImpedanceController


@dataclass
class ControlCore:
    """What the robot's controllers share (AddControlCore)."""

    model: ControllerModel  # "controller_model": the controller plant's terms, once per tick
    admittance: Admittance  # "admittance": the base's, Eq. (5)
    observer: ExternalTorqueObserver  # "external_torque_observer": τ̂_ext and τ_ext,v


def AddControlCore(builder: DiagramBuilder, robot_state, base_state, controllers: dict, admittance_config,
                   observer_config=None, add=None) -> ControlCore:
    """Adds the ControllerModel, the impedance ``controllers`` (name -> controller), the base
    admittance and the external-torque observer, and connects what they all read: ``robot_state``
    (the measured (q, v) of base and arm) to the controllers, the observer and the ControllerModel,
    whose terms go to the controllers and the observer; ``base_state`` (x, y, ψ and rates) to the
    admittance. The commands and the observer's measured torque are left to the caller (the robot
    side of Fig. 2, AddRobotSide; one controller alone, AddRobotControl). ``add(name, system)``
    adds a named system (default ``builder.AddNamedSystem``)."""
    add = add or builder.AddNamedSystem
    plant = next(iter(controllers.values())).model.controller_plant
    controller_model = add("controller_model", ControllerModel(RobotModel(plant)))
    for name, controller in controllers.items():
        add(name, controller)
    controllers = list(controllers.values())
    admittance = add("admittance", Admittance(admittance_config))
    observer = add("external_torque_observer", ExternalTorqueObserver(observer_config, model=RobotModel(plant)))
    for sink in [c.get_robot_state_input_port() for c in controllers] + [observer.get_robot_state_input_port(),
                                                                         controller_model.get_robot_state_input_port()]:
        builder.Connect(robot_state, sink)
    terms = controller_model.get_model_terms_output_port()
    for sink in [c.get_model_terms_input_port() for c in controllers] + [observer.get_model_terms_input_port()]:
        builder.Connect(terms, sink)
    builder.Connect(base_state, admittance.get_base_state_measured_input_port())
    return ControlCore(model=controller_model, admittance=admittance, observer=observer)


@dataclass
class RobotSide:
    """The ports of the robot side (AddRobotSide)."""

    # From the human side, in the order of Fig. 2:
    virtual_torque: InputPort  # (F_x, F_y, τ_z) in the base frame (Locomotion)
    mode: InputPort  # 0 Locomotion, 1 Manipulation
    ee_pose_desired: InputPort  # the TCP target (x, y, z, qw, qx, qy, qz), world (Manipulation)
    ee_twist_desired: InputPort  # its twist [v; ω]
    stiffness: InputPort  # the endpoint stiffness (6 x 6, row-major) in the operator's frame
    stiffness_frame_yaw: InputPort  # the yaw of that frame (the base yaw at Manipulation entry)
    # To the robot:
    arm_torque: OutputPort  # the arm's joint torque command (7), rate-limited and saturated
    base_velocity_commanded: OutputPort  # the base's twist command (admittance, Eq. 5)
    # What the operator sees of the robot:
    ee_pose: OutputPort  # the TCP pose (7), world
    base_pose: OutputPort  # the base pose (x, y, ψ)
    systems: dict = field(default_factory=dict)  # name -> system
    # The whole-body controller's stiffness input, which base_to_world's stiffness_in_world feeds (a
    # filter between the two goes there).
    stiffness_desired: InputPort | None = None


def AddRobotSide(builder: DiagramBuilder, config, robot_state, base_state, arm_effort_limits,
                 operator_lost=None, link_lost=None) -> RobotSide:
    """Adds the robot side of Fig. 2 to ``builder``, configured by ``config`` (a
    TeleoperationConfig: its controller, admittance, whole_body, arm, reflex, robot_tick and
    plant.reflected_inertia (the controllers' model as the plant); not modified), and returns its
    ports and systems: the 1 kHz part (the ControllerModel, the arm (Locomotion) and whole-body
    (Manipulation) impedance controllers with their references, the switch between their torques,
    the final torque-rate limiter, the external-torque observer, the collision reflex if
    ``config.reflex``, the TCP pose), as one RobotTick (``robot_tick: fused``, the default) or one
    system each; the admittance, the frames' rotation and the switches of the base's torques.

    ``robot_state`` is an output port of the measured (q, v) of base and arm (20), ``base_state`` of
    the base's (x, y, ψ, ẋ, ẏ, ψ̇); ``arm_effort_limits`` the Panda's torque limits. ``operator_lost``
    (an output port, OperatorWatchdog's): when set, the admittance brings the base to rest (its
    ``stop`` input, with the collision reflex's if there is one). ``link_lost`` (an output port): when
    set, both controllers command their safe torque and the base stops (the robot's status over
    LCM gone stale, moca_drake.devices.lcm_robot).
    """
    systems = {}

    def named(name, system):
        systems[name] = builder.AddNamedSystem(name, system)
        return systems[name]

    # The settings the loop derives: the admittance takes world-frame torques (BaseToWorld turns the
    # operator's into the world), the whole-body controller is coupled or not by config.controller
    # and knows the admittance it drives.
    adm_config = copy.deepcopy(config.admittance)
    adm_config.virtual_torque_frame = TorqueFrame.kWorld
    wb_config = copy.deepcopy(config.whole_body)
    wb_config.coupled = config.controller == "coupled"
    wb_config.admittance = adm_config
    model = RobotModel(MakeMocaControllerPlant(reflected_inertia=config.plant.reflected_inertia))
    whole_body = WholeBodyImpedanceController(wb_config, model=model)
    arm = ArmImpedanceController(config.arm, model=RobotModel(model.controller_plant))
    selector = named("mode_selector", ModeToPortIndex())
    to_world = named("base_to_world", BaseToWorld())
    base_demux = named("base_state_split", Demultiplexer([3, 3]))
    builder.Connect(base_state, base_demux.get_input_port())
    builder.Connect(base_state, to_world.GetInputPort("base_state"))
    # The fused tick runs every system at the observer's period; other periods build the systems.
    periods = {wb_config.period, config.arm.period} | ({config.reflex.period} if config.reflex is not None else set())
    add = (_AddRobotTick if getattr(config, "robot_tick", "fused") == "fused"
           and periods == {ExternalTorqueObserverConfig().period} else _AddRobotSystems)
    fast = add(builder, named, config, robot_state, base_state, arm_effort_limits, link_lost, whole_body, arm,
               adm_config, selector)
    builder.Connect(to_world.GetOutputPort("stiffness_in_world"), fast.stiffness_desired)

    # The base's torques by the mode: the operator's lean (Locomotion); the whole-body law's and the
    # observer's τ_ext,v (Manipulation; zero for the decoupled controller).
    admittance = fast.admittance
    zero3 = named("zero3", ConstantVector(np.zeros(3)))
    vir_switch = named("virtual_torque_switch", PortSwitch(3))
    ext_switch = named("external_torque_switch", PortSwitch(3))
    for switch in (vir_switch, ext_switch):
        switch.DeclareInputPort("locomotion")
        switch.DeclareInputPort("manipulation")
        builder.Connect(selector.GetOutputPort("port_index"), switch.get_port_selector_input_port())
    builder.Connect(to_world.GetOutputPort("planar_in_world"), vir_switch.GetInputPort("locomotion"))
    builder.Connect(fast.base_virtual_torque, vir_switch.GetInputPort("manipulation"))
    builder.Connect(vir_switch.get_output_port(), admittance.get_virtual_torque_input_port())
    builder.Connect(zero3.get_output_port(), ext_switch.GetInputPort("locomotion"))
    builder.Connect(fast.base_external_torque if wb_config.coupled else zero3.get_output_port(),
                    ext_switch.GetInputPort("manipulation"))
    builder.Connect(ext_switch.get_output_port(), admittance.get_external_torque_input_port())
    # What stops the base: what stops the controllers (the reflex, a lost link) and a lost operator.
    base_stops = fast.arm_stops + ([operator_lost] if operator_lost is not None else [])
    if base_stops:
        builder.Connect(_Summed(builder, named, "base_stop", base_stops), admittance.get_stop_input_port())
    return RobotSide(
        virtual_torque=to_world.GetInputPort("planar_in_base"),
        mode=selector.GetInputPort("mode"),
        ee_pose_desired=fast.ee_pose_desired,
        ee_twist_desired=fast.ee_twist_desired,
        stiffness=to_world.GetInputPort("stiffness_in_base"),
        stiffness_frame_yaw=to_world.GetInputPort("stiffness_frame_yaw"),
        arm_torque=fast.arm_torque,
        base_velocity_commanded=admittance.get_base_velocity_commanded_output_port(),
        ee_pose=fast.ee_pose,
        base_pose=base_demux.get_output_port(0),
        systems=systems,
        stiffness_desired=fast.stiffness_desired)


@dataclass
class _FastPart:
    """What the robot side's 1 kHz part gives the rest of AddRobotSide."""

    admittance: Admittance
    arm_torque: OutputPort  # to the Panda
    base_virtual_torque: OutputPort  # the whole-body law's (Manipulation)
    base_external_torque: OutputPort  # the observer's τ_ext,v
    arm_stops: list  # the output ports that stop the controllers (reflex, link lost): they stop the base too
    ee_pose: OutputPort
    ee_pose_desired: InputPort
    ee_twist_desired: InputPort
    stiffness_desired: InputPort  # the whole-body controller's, in the world frame


def _Summed(builder, named, name, ports) -> OutputPort:
    """``ports`` summed by an Adder ``name`` (at or above 0.5, NaN too, is a stop), or the one port."""
    if len(ports) == 1:
        return ports[0]
    adder = named(name, Adder(len(ports), 1))
    for i, port in enumerate(ports):
        builder.Connect(port, adder.get_input_port(i))
    return adder.get_output_port()


def _ArmReferences(arm: ArmImpedanceController) -> tuple:
    """The Locomotion references: hold the TCP where q_ready puts it relative to the arm's base
    (pose (7) in ΣR, posture (7), stiffness (6 x 6))."""
    arm.model.SetState(np.concatenate([np.zeros(3), Q_READY]), np.zeros(10))
    return pose_vector(arm.model.EndEffectorPoseInArmBase()), Q_READY, arm.initial_stiffness()


def _AddRobotTick(builder, named, config, robot_state, base_state, arm_effort_limits, link_lost, whole_body, arm,
                  adm_config, selector) -> _FastPart:
    """The 1 kHz part as one RobotTick (moca_drake.robot.robot_tick): the same tick, the same
    outputs, the reflex and a lost link stopping the controllers inside it."""
    arm_pose, arm_posture, arm_stiffness = _ArmReferences(arm)
    tick = named("robot_tick", RobotTick(
        whole_body, arm, arm_pose=arm_pose, arm_posture=arm_posture, arm_stiffness=arm_stiffness,
        whole_body_posture=np.concatenate([np.zeros(3), Q_READY]), effort_limits=arm_effort_limits,
        torque_rate=whole_body.config.limits.torque_rate_limit, reflex=config.reflex,
        link_lost=link_lost is not None))
    admittance = named("admittance", Admittance(adm_config))
    builder.Connect(robot_state, tick.get_robot_state_input_port())
    builder.Connect(base_state, admittance.get_base_state_measured_input_port())
    builder.Connect(selector.GetOutputPort("manipulation_enabled"), tick.get_mode_input_port())
    if link_lost is not None:
        builder.Connect(link_lost, tick.get_link_lost_input_port())
    return _FastPart(
        admittance=admittance, arm_torque=tick.get_arm_torque_commanded_output_port(),
        base_virtual_torque=tick.get_base_virtual_torque_output_port(),
        base_external_torque=tick.get_base_external_torque_estimated_output_port(),
        arm_stops=(([tick.get_reflex_output_port()] if config.reflex is not None else [])
                   + ([link_lost] if link_lost is not None else [])),
        ee_pose=tick.get_ee_pose_output_port(), ee_pose_desired=tick.get_ee_pose_desired_input_port(),
        ee_twist_desired=tick.get_ee_twist_desired_input_port(),
        stiffness_desired=tick.get_stiffness_desired_input_port())


def _AddRobotSystems(builder, named, config, robot_state, base_state, arm_effort_limits, link_lost, whole_body, arm,
                     adm_config, selector) -> _FastPart:
    """The 1 kHz part as one system per component (AddControlCore, the switch between the
    controllers' torques, the torque-rate limiter, the reflex, the TCP pose, the references)."""
    core = AddControlCore(builder, robot_state, base_state, {"whole_body_impedance": whole_body, "arm_impedance": arm},
                          adm_config, add=named)
    controller_model, observer = core.model, core.observer
    limiter = named("torque_rate_limiter", TorqueRateLimiter(arm_effort_limits,
                                                             whole_body.config.limits.torque_rate_limit))
    tcp = named("tcp_pose", TcpPose())
    zero6 = named("zero6", ConstantVector(np.zeros(6)))
    builder.Connect(controller_model.get_model_terms_output_port(), tcp.GetInputPort("model_terms"))
    arm_switch = named("arm_torque_switch", PortSwitch(NUM_ARM))
    arm_switch.DeclareInputPort("locomotion")
    arm_switch.DeclareInputPort("manipulation")
    builder.Connect(selector.GetOutputPort("port_index"), arm_switch.get_port_selector_input_port())
    builder.Connect(arm.get_arm_torque_commanded_output_port(), arm_switch.GetInputPort("locomotion"))
    builder.Connect(whole_body.get_arm_torque_commanded_output_port(), arm_switch.GetInputPort("manipulation"))
    builder.Connect(arm_switch.get_output_port(), limiter.GetInputPort("torque_in"))
    # The Panda's joint-torque sensing: the command within the effort limits is what the arm applies.
    builder.Connect(limiter.GetOutputPort("torque_out"), observer.get_arm_torque_measured_input_port())
    builder.Connect(selector.GetOutputPort("locomotion_enabled"), arm.get_enabled_input_port())
    builder.Connect(selector.GetOutputPort("manipulation_enabled"), whole_body.get_enabled_input_port())
    # What stops the controllers (their safe command: gravity plus joint damping, zero base torque):
    # the collision reflex, and a lost link to the robot (LCM, moca_drake.devices.lcm_robot).
    arm_stops = []
    if config.reflex is not None:
        reflex = named("collision_reflex", CollisionReflex(config.reflex))
        builder.Connect(observer.get_external_torque_estimated_output_port(),
                        reflex.get_external_torque_estimated_input_port())
        arm_stops.append(reflex.get_reflex_output_port())
    if link_lost is not None:
        arm_stops.append(link_lost)
    if arm_stops:
        stop = _Summed(builder, named, "arm_stop", arm_stops)
        for port in (whole_body.get_stop_input_port(), arm.get_stop_input_port()):
            builder.Connect(stop, port)
    # Locomotion references: hold the TCP where q_ready puts it relative to the arm's base.
    arm_pose, arm_posture, arm_stiffness = _ArmReferences(arm)
    for name, port, value in (("arm_pose_reference", arm.get_ee_pose_desired_input_port(), arm_pose),
                              ("arm_posture_reference", arm.get_posture_desired_input_port(), arm_posture),
                              ("arm_stiffness_reference", arm.get_stiffness_desired_input_port(),
                               arm_stiffness.ravel()),
                              ("whole_body_posture_reference", whole_body.get_posture_desired_input_port(),
                               np.concatenate([np.zeros(3), Q_READY]))):
        source = named(name, ConstantVector(value))
        builder.Connect(source.get_output_port(), port)
    for port in (arm.get_ee_twist_desired_input_port(), arm.get_ee_acceleration_desired_input_port(),
                 whole_body.get_ee_acceleration_desired_input_port()):
        builder.Connect(zero6.get_output_port(), port)
    return _FastPart(
        admittance=core.admittance, arm_torque=limiter.GetOutputPort("torque_out"),
        base_virtual_torque=whole_body.get_base_virtual_torque_output_port(),
        base_external_torque=observer.get_base_external_torque_estimated_output_port(),
        arm_stops=arm_stops, ee_pose=tcp.GetOutputPort("ee_pose"),
        ee_pose_desired=whole_body.get_ee_pose_desired_input_port(),
        ee_twist_desired=whole_body.get_ee_twist_desired_input_port(),
        stiffness_desired=whole_body.get_stiffness_desired_input_port())


class ArmController(enum.Enum):
    """Which impedance controller drives the arm."""

    kWholeBody = "coupled"  # Eq. (6)-(15), base and arm together (Manipulation)
    kDecoupled = "decoupled"  # arm alone, base left to its admittance (Section VI baseline)
    kArm = "arm"  # arm alone relative to the base, low stiffness (Locomotion)


@dataclass
class RobotControl:
    """What AddRobotControl added: the controller, the admittance, the observer, the ControllerModel
    and the collision reflex (None without one)."""

    controller: WholeBodyImpedanceController | ArmImpedanceController
    admittance: Admittance
    observer: ExternalTorqueObserver
    model: ControllerModel
    reflex: CollisionReflex | None = None


def AddRobotControl(
    builder: DiagramBuilder,
    moca,
    arm_controller: ArmController = ArmController.kWholeBody,
    *,
    whole_body_config: WholeBodyImpedanceConfig | None = None,
    arm_config: ArmImpedanceConfig | None = None,
    admittance_config: AdmittanceConfig | None = None,
    observer_config: ExternalTorqueObserverConfig | None = None,
    connect_virtual_torque: bool = True,
    collision_reflex: CollisionReflexConfig | None = None,
) -> RobotControl:
    """Adds one impedance controller alone with what it shares (AddControlCore: the base admittance,
    the external-torque observer and the ControllerModel) and connects them to ``moca`` (a
    RobotInterface; its link_lost is not wired: the tests and the locomotion demo drive a simulated
    robot this way):

    - robot_state → ControllerModel, controller, observer; its model_terms → controller, observer;
      the controller's arm torque (the command the arm applies) → observer;
    - controller.arm_torque_commanded → the Panda's actuation input;
    - admittance.base_velocity_commanded → the base velocity interface; base state → admittance;
    - with the whole-body controller: observer.base_external_torque_estimated → admittance
      external_torque (τ_ext,v of Eq. 5-6); otherwise that input is zero (no coupling);
    - if ``connect_virtual_torque``: controller.base_virtual_torque → admittance virtual_torque
      (leave it False to route the virtual torque yourself, e.g. from the operator's CoP);
    - with ``collision_reflex``: a CollisionReflex on the observer's τ̂_ext, its ``reflex`` output
      to the ``stop`` inputs of the controller and the admittance.

    The controller's reference inputs (pose, twist, acceleration, stiffness, posture) are left for
    the caller to connect or fix.
    """
    admittance_config = admittance_config or AdmittanceConfig()
    model = RobotModel(MakeMocaControllerPlant(reflected_inertia=getattr(moca, "reflected_inertia", True)))
    if arm_controller is ArmController.kArm:
        controller = ArmImpedanceController(arm_config, model=model)
    else:
        config = copy.deepcopy(whole_body_config) if whole_body_config is not None else WholeBodyImpedanceConfig()
        config.coupled = arm_controller is ArmController.kWholeBody
        config.admittance = admittance_config
        controller = WholeBodyImpedanceController(config, model=model)
    core = AddControlCore(builder, moca.get_robot_state_output_port(), moca.get_base_state_output_port(),
                          {controller.get_name(): controller}, admittance_config, observer_config)
    admittance, observer = core.admittance, core.observer
    builder.Connect(controller.get_arm_torque_commanded_output_port(), observer.get_arm_torque_measured_input_port())
    builder.Connect(controller.get_arm_torque_commanded_output_port(), moca.get_arm_actuation_input_port())
    builder.Connect(admittance.get_base_velocity_commanded_output_port(), moca.get_base_velocity_commanded_input_port())
    if arm_controller is ArmController.kWholeBody:
        builder.Connect(observer.get_base_external_torque_estimated_output_port(),
                        admittance.get_external_torque_input_port())
    else:
        zero = builder.AddNamedSystem("admittance_external_torque_zero", ConstantVector([0.0, 0.0, 0.0]))
        builder.Connect(zero.get_output_port(), admittance.get_external_torque_input_port())
    if connect_virtual_torque:
        builder.Connect(controller.get_base_virtual_torque_output_port(), admittance.get_virtual_torque_input_port())
    reflex = None
    if collision_reflex is not None:
        reflex = builder.AddNamedSystem("collision_reflex", CollisionReflex(collision_reflex))
        builder.Connect(observer.get_external_torque_estimated_output_port(),
                        reflex.get_external_torque_estimated_input_port())
        builder.Connect(reflex.get_reflex_output_port(), controller.get_stop_input_port())
        builder.Connect(reflex.get_reflex_output_port(), admittance.get_stop_input_port())
    return RobotControl(controller=controller, admittance=admittance, observer=observer, model=core.model,
                        reflex=reflex)

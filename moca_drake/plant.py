"""The MOCA plant: the robot in a task scene, and the robot-only plant the controllers use.

``AddMocaPlant`` adds to a DiagramBuilder a discrete (1 ms, SAP) MultibodyPlant and SceneGraph
holding MOCA and one of the task scenes, together with the robot's low-level interfaces that are
hardware on the real robot: the base's velocity interface and the SoftHand's synergy driver.
``MakeMocaControllerPlant`` builds the 10-DoF base + arm model (hand lumped into the flange) from the
same model files, for the controllers' internal models.
"""

from dataclasses import dataclass, field
import math

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import (
    LoadModelDirectives,
    ModelDirectives,
    Parser,
    ProcessModelDirectives,
)
from pydrake.multibody.plant import (
    AddMultibodyPlant,
    MultibodyPlant,
    MultibodyPlantConfig,
)
from pydrake.multibody.tree import (
    FixedOffsetFrame,
    Frame,
    JointActuatorIndex,
    Joint,
    ModelInstanceIndex,
    PdControllerGains,
    RevoluteJoint,
    SpatialInertia,
)
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, SceneGraph
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain, Multiplexer, PassThrough, Saturation

from moca_drake.grasp import GRASPABLE_SUFFIX, GraspConfig, GraspManager
from moca_drake.sleep import SleepConfig, SleepManager
from moca_drake.models import ConfigureParser, robot_directives_path, scene_directives_path
from moca_drake.robot.base_velocity_interface import BaseVelocityInterface, BaseVelocityInterfaceConfig
from moca_drake.robot.softhand_driver import SoftHandDriver

BASE_JOINTS = ("base_x", "base_y", "base_yaw")
ARM_JOINTS = tuple(f"panda_joint{i}" for i in range(1, 8))
SYNERGY_JOINT = "softhand_synergy_joint"
ROBOT_INSTANCES = ("summit_xl", "panda", "softhand")
#: q_ready = [0, -pi/4, 0, -3pi/4, 0, pi/2, pi/4], Franka's start posture (the arm's default).
Q_READY = np.array([0.0, -np.pi / 4, 0.0, -3 * np.pi / 4, 0.0, np.pi / 2, np.pi / 4])
#: The end-effector (TCP) frame: the SoftHand's grasp frame.
EE_FRAME = "softhand_grasp"
FLANGE_FRAME = "panda_link8"


@dataclass
class BaseGains:
    """PD gains of the base joints: the stand-in for the SUMMIT's high-gain wheel-velocity loops.

    With about 70 kg moving in x and y and about 10 kg m² in yaw, the defaults give a critically
    damped loop at 30 rad/s: Kp = m ω², Kd = 2 m ω. A constant push F then deflects the base by F/Kp
    (0.8 mm for 50 N) and a commanded twist is tracked with no steady-state error.

    The PD is explicit (evaluated from the state at the start of each plant step, like a wheel
    servo sampled at the plant's rate), not one of the plant's implicit SAP PD constraints: at
    ω h = 0.03 and Kd h / m ≤ 0.09 (h = 1 ms, m ≥ 7 kg m² in yaw) the explicit loop is far inside
    its stability bound (ω h < 2), and the plant step is cheaper without the constraints.
    """

    kp_xy: float = 63000.0  # N/m
    kd_xy: float = 4200.0  # N s/m
    kp_yaw: float = 9000.0  # N m/rad
    kd_yaw: float = 600.0  # N m s/rad


@dataclass
class HandGains:
    """The SoftHand's servo: the synergy joint's PD on the driver's target, and the thumb's PD on
    ``thumb_ratio`` times the synergy joint's measured angle and velocity (the single tendon's
    coupling of the thumb to the fingers).

    Explicit, like the base's (``BaseGains``): with the links' inertias about their joints
    (fingers 1.23e-4 kg m², thumb 2.46e-5 kg m², from softhand.urdf) both loops have
    ω = sqrt(Kp / I) = 800 rad/s and ζ = 0.7. Sampled at h = 1 ms with the plant's semi-implicit
    Euler step, a PD loop is stable iff b = Kd h / I < 2 and a = Kp h² / I < 4 - 2b; here a = 0.65,
    b = 1.14 (a < 1.72). The stiffness keeps the open fingers' sag under gravity (their weight's
    moment over Kp) below 0.29 mrad (thumb 0.37 mrad), so the hand's centre of mass stays within
    15 µm of where the controllers' lumped hand model has it: a gravity mismatch of at most
    (m g d)² / Kp summed over fingers and thumb, 9e-6 N m (at the softer gains a mismatch of 4e-5 N m
    showed as a drift of an arm under pure gravity compensation). The targets stay ``joint_margin`` inside the joint limits, so that the
    resting hand is off its stops and the plant's step carries no constraint for the hand.
    """

    synergy_kp: float = 80.0  # N m/rad
    synergy_kd: float = 0.14  # N m s/rad
    thumb_kp: float = 16.0
    thumb_kd: float = 0.028
    thumb_ratio: float = 0.8  # thumb angle per synergy angle
    joint_margin: float = 0.02  # rad


@dataclass
class MocaPlantConfig:
    """How AddMocaPlant builds the plant."""

    # Discrete step of the plant (s); the SAP solver is used.
    time_step: float = 1e-3
    base_gains: BaseGains = field(default_factory=BaseGains)
    base_interface: BaseVelocityInterfaceConfig = field(default_factory=BaseVelocityInterfaceConfig)
    hand_gains: HandGains = field(default_factory=HandGains)
    # Viscous gain of the scene's friction actuators (N m s/rad): the valve's, whose effort limit (its
    # Coulomb friction torque) is the model file's, and the door hinges' (door_opening_force).
    valve_friction_kd: float = 500.0
    # The force a door needs at its handle to keep opening (N): Coulomb friction in the hinge of
    # every joint named ``*_door_hinge``, its torque this force times the handle's distance from
    # the hinge's axis. 22.2 N (5 lbf) is the most an accessible interior hinged door may need
    # (2010 ADA Standards §404.2.9: the continuous force to open it fully, not the force to set it
    # moving or to retract a latch). 0 gives the frictionless hinge of earlier releases (its
    # damping only).
    door_opening_force: float = 22.2
    # The door friction's viscous slope below its Coulomb torque (N m s/rad): a door pushed with
    # less than its opening force creeps at most 17.4 / 1e4 rad/s (1.4 mm/s at the handle).
    door_friction_kd: float = 1e4
    # Optional joint PD gains on the arm's actuators (Kp, Kd per joint), for examples that hold a
    # posture with the plant's implicit PD. None leaves the arm purely torque-controlled.
    arm_pd_gains: tuple[list[float], list[float]] | None = None
    grasp: GraspConfig = field(default_factory=GraspConfig)
    # Scene bodies at rest are taken out of the dynamics until something comes near (moca_drake.sleep).
    sleep: SleepConfig = field(default_factory=SleepConfig)


@dataclass
class MocaPlant:
    """Handles to what AddMocaPlant built."""

    scene: str
    plant: MultibodyPlant
    scene_graph: SceneGraph
    summit_xl: ModelInstanceIndex
    panda: ModelInstanceIndex
    softhand: ModelInstanceIndex
    scene_instances: dict[str, ModelInstanceIndex]
    base_joints: list[Joint]
    arm_joints: list[Joint]
    synergy_joint: Joint
    ee_frame: Frame
    flange_frame: Frame
    graspable_frames: dict[str, Frame]
    grasp: GraspManager
    sleep: SleepManager
    base_interface: BaseVelocityInterface
    hand_driver: SoftHandDriver
    #: System "robot_state": the measured (q_v, q_r, v_v, v_r) of base and arm (20), the state of
    #: the controller plant.
    robot_state: MatrixGain
    #: With AddMocaPlant(interfaces=False): the PassThroughs "base" (the base's desired state, 6)
    #: and "hand" (the synergy's desired angle and rate, 2) the servos follow; else None.
    desired_state_inputs: dict | None = None

    def get_robot_state_output_port(self):
        return self.robot_state.get_output_port()

    def get_arm_actuation_input_port(self):
        return self.plant.get_actuation_input_port(self.panda)

    def get_base_velocity_commanded_input_port(self):
        return self.base_interface.get_base_velocity_commanded_input_port()

    def get_hand_closure_commanded_input_port(self):
        return self.hand_driver.get_closure_commanded_input_port()

    def arm_effort_limits(self) -> np.ndarray:
        return np.array([_actuator_of(self.plant, j).effort_limit() for j in self.arm_joints])


def _actuator_of(plant: MultibodyPlant, joint: Joint):
    # (GetJointActuatorIndices() is empty before Finalize(), so look through all actuators.)
    for i in range(plant.num_actuators()):
        actuator = plant.get_joint_actuator(JointActuatorIndex(i))
        if actuator.joint().index() == joint.index():
            return actuator
    raise ValueError(f"Joint {joint.name()!r} has no actuator.")


def _load_directives(path) -> ModelDirectives:
    try:
        return LoadModelDirectives(str(path))
    except Exception as e:  # Drake raises RuntimeError with the YAML error.
        raise RuntimeError(f"Could not load model directives {path}: {e}") from e


def _process(directives: ModelDirectives, plant: MultibodyPlant, parser: Parser, source) -> None:
    try:
        ProcessModelDirectives(directives, plant, parser)
    except Exception as e:
        raise RuntimeError(f"Could not load the models of {source}: {e}") from e


def _exclude_robot_self_collisions(plant: MultibodyPlant, scene_graph: SceneGraph, instances) -> None:
    geometries = GeometrySet()
    for instance in instances:
        for body_index in plant.GetBodyIndices(instance):
            geometries.Add(plant.GetCollisionGeometriesForBody(plant.get_body(body_index)))
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeWithin(geometries))


def _exclude_hand_point_grasp_collisions(plant, scene_graph, hand, graspable_frames, grasp_config) -> None:
    """The hand does not collide with the bodies it holds by a point grasp (the door with its
    handle, the valve wheel with its knob). A real soft hand's fingers wrap the handle and let it
    turn in the hand; here the fingers are not simulated and the palm is rigid, and a handle bar
    turning with the door would press its ends into the palm and squeeze the door between palm
    and grasp (the squeeze shut the door when the hand let go)."""
    hand_geometries = GeometrySet()
    for body_index in plant.GetBodyIndices(hand):
        hand_geometries.Add(plant.GetCollisionGeometriesForBody(plant.get_body(body_index)))
    held = GeometrySet()
    for name in grasp_config.point_grasps:
        if name in graspable_frames:
            held.Add(plant.GetCollisionGeometriesForBody(graspable_frames[name].body()))
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeBetween(hand_geometries, held))


def _AddBaseServo(builder, plant, summit_xl, base_joints, gains: BaseGains, desired) -> None:
    """The base joints' explicit PD, u = clamp(Kp (q_d - q) + Kd (v_d - v), ±effort), from the
    velocity interface's desired state and the measured base state, in Drake's C++ primitives
    (a Multiplexer, a MatrixGain and a Saturation, "base_servo_*")."""
    kp = np.array([gains.kp_xy, gains.kp_xy, gains.kp_yaw])
    kd = np.array([gains.kd_xy, gains.kd_xy, gains.kd_yaw])
    effort = np.array([_actuator_of(plant, j).effort_limit() for j in base_joints])
    K = np.hstack([np.diag(kp), np.diag(kd), -np.diag(kp), -np.diag(kd)])
    _AddLinearServo(builder, "base_servo", desired, plant.get_state_output_port(summit_xl), K, effort,
                    plant.get_actuation_input_port(summit_xl))


def _AddLinearServo(builder, name: str, desired, measured, K: np.ndarray, effort: np.ndarray, actuation) -> None:
    """u = clamp(K [desired; measured], ±effort) into ``actuation``, in Drake's C++ primitives: a
    Multiplexer, a MatrixGain and a Saturation, named ``name``_states, _pd and _effort_limit."""
    stack = builder.AddNamedSystem(f"{name}_states", Multiplexer([desired.size(), measured.size()]))
    gain = builder.AddNamedSystem(f"{name}_pd", MatrixGain(K))
    limit = builder.AddNamedSystem(f"{name}_effort_limit", Saturation(-effort, effort))
    builder.Connect(desired, stack.get_input_port(0))
    builder.Connect(measured, stack.get_input_port(1))
    builder.Connect(stack.get_output_port(), gain.get_input_port())
    builder.Connect(gain.get_output_port(), limit.get_input_port())
    builder.Connect(limit.get_output_port(), actuation)


def _AddHandServo(builder, plant, softhand, synergy_joint, gains: HandGains, desired) -> None:
    """The SoftHand's explicit servo (``HandGains``) in Drake's C++ primitives ("softhand_servo_*"):
    u_syn = Kp (q_d - q_syn) + Kd (v_d - v_syn), u_thumb = Kp' (r q_syn - q_thumb) + Kd' (r v_syn - v_thumb),
    each clamped at its actuator's effort limit."""
    thumb_joint = plant.GetJointByName("softhand_thumb_joint", softhand)
    joints = [synergy_joint, thumb_joint]
    if plant.num_positions(softhand) != 2 or [j.position_start() for j in joints] != sorted(j.position_start() for j in joints):
        raise RuntimeError("softhand: expected the synergy joint and then the thumb joint.")
    actuators = [_actuator_of(plant, j) for j in joints]
    if [a.input_start() for a in actuators] != sorted(a.input_start() for a in actuators):
        raise RuntimeError("softhand: the actuators are not in the order of their joints.")
    r, g = gains.thumb_ratio, gains
    # Columns: q_d, v_d (driver), q_syn, q_thumb, v_syn, v_thumb (the hand's state).
    K = np.array([[g.synergy_kp, g.synergy_kd, -g.synergy_kp, 0.0, -g.synergy_kd, 0.0],
                  [0.0, 0.0, r * g.thumb_kp, -g.thumb_kp, r * g.thumb_kd, -g.thumb_kd]])
    effort = np.array([a.effort_limit() for a in actuators])
    _AddLinearServo(builder, "softhand_servo", desired, plant.get_state_output_port(softhand), K, effort,
                    plant.get_actuation_input_port(softhand))


def DoorHandleRadius(joint: RevoluteJoint, handle: Frame) -> float:
    """The distance (m) of the frame ``handle`` (on the door's body) from the hinge's axis."""
    X_CJ = joint.frame_on_child().GetFixedPoseInBodyFrame()
    X_CH = handle.GetFixedPoseInBodyFrame()
    p_JH = X_CJ.inverse() @ X_CH.translation()  # the handle in the hinge's frame on the door
    axis = joint.revolute_axis()
    return float(np.linalg.norm(p_JH - axis * axis.dot(p_JH)))


def _AddDoorFriction(plant, scene_instances, graspable_frames, force: float) -> None:
    """A friction actuator on each door hinge (a revolute joint named ``*_door_hinge``): Coulomb
    friction of torque ``force`` times the handle's distance from the axis, made a PD-controlled
    actuator with zero position gain and that effort limit (solved implicitly by SAP, with
    stiction), as the valve's. A door with no graspable frame on its leaf has no handle to size it
    by and is left as it is."""
    for instance in scene_instances:
        for joint_index in plant.GetJointIndices(instance):
            joint = plant.get_joint(joint_index)
            if not (joint.name().endswith("_door_hinge") and isinstance(joint, RevoluteJoint)):
                continue
            handles = [f for f in graspable_frames if f.body().index() == joint.child_body().index()]
            if not handles:
                continue
            torque = force * DoorHandleRadius(joint, handles[0])
            plant.AddJointActuator(f"{joint.name()}_friction", joint, torque)


def AddMocaPlant(
    builder: DiagramBuilder, scene: str = "empty", config: MocaPlantConfig | None = None, interfaces: bool = True
) -> MocaPlant:
    """Adds MOCA in the named scene to ``builder``, with its base and hand interfaces.

    The plant is discrete (``config.time_step``, 1 ms by default) with the SAP solver, point contact
    between the robot (chassis, arm, hand, held tool) and the scene. Robot self-collisions are
    filtered out. The base joints are driven by an explicit PD (``BaseGains``) tracking the desired
    state of a BaseVelocityInterface (``base_interface``, input ``base_velocity_commanded``); the
    hand's synergy and thumb joints by an explicit servo (``HandGains``) on the target of a
    SoftHandDriver (``hand_driver``, input ``closure_commanded``);
    the scene's friction actuators (the valve's, the door hinges' of ``door_opening_force``) get a
    zero velocity target. The arm's
    actuation input (7 joint torques) is left for a controller to connect. Call
    ``grasp.Initialize(plant_context)`` on every new context (see moca_drake.grasp).

    ``interfaces=False`` leaves the base's velocity interface and the hand driver out (they run on
    the loop's side of moca_drake.robot_process): the servos then take their desired states from
    the PassThroughs ``base_desired_state`` and ``hand_desired_state`` (MocaPlant.desired_state_inputs).

    Raises:
        ValueError: for an unknown scene name.
        FileNotFoundError / RuntimeError: for a missing or malformed model file, naming it.
    """
    config = config or MocaPlantConfig()
    directives_path = scene_directives_path(scene)
    directives = _load_directives(directives_path)
    # Point contact: no geometry of the models has hydroelastic properties, so "point" gives the
    # contacts "hydroelastic_with_fallback" would, without the hydroelastic query. Output ports
    # are live (not sampled): the step is then a plain discrete update, and nothing in the loop
    # reads the plant's force outputs at the step rate (the observer takes the commanded torque).
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=config.time_step, discrete_contact_approximation="sap",
                             contact_model="point", use_sampled_output_ports=False), builder
    )
    plant.set_name("plant")
    parser = ConfigureParser(Parser(plant))
    _process(directives, plant, parser, f"scene {scene!r} ({directives_path})")

    summit_xl, panda, softhand = (plant.GetModelInstanceByName(n) for n in ROBOT_INSTANCES)
    base_joints = [plant.GetJointByName(n, summit_xl) for n in BASE_JOINTS]
    arm_joints = [plant.GetJointByName(n, panda) for n in ARM_JOINTS]
    synergy_joint = plant.GetJointByName(SYNERGY_JOINT, softhand)
    ee_frame = plant.GetFrameByName(EE_FRAME, softhand)
    flange_frame = plant.GetFrameByName(FLANGE_FRAME, panda)

    if config.arm_pd_gains is not None:
        kp, kd = config.arm_pd_gains
        for joint, p, d in zip(arm_joints, kp, kd, strict=True):
            _actuator_of(plant, joint).set_controller_gains(PdControllerGains(p=p, d=d))

    robot = {summit_xl, panda, softhand}
    scene_instances = {}
    for i in range(plant.num_model_instances()):
        instance = ModelInstanceIndex(i)
        name = plant.GetModelInstanceName(instance)
        if instance not in robot and name not in ("WorldModelInstance", "DefaultModelInstance"):
            scene_instances[name] = instance
    graspable_frames = {}
    for instance in scene_instances.values():
        for frame_index in plant.GetFrameIndices(instance):
            frame = plant.get_frame(frame_index)
            if frame.name().endswith(GRASPABLE_SUFFIX):
                graspable_frames[f"{plant.GetModelInstanceName(instance)}::{frame.name()}"] = frame

    if not (math.isfinite(config.door_opening_force) and config.door_opening_force >= 0.0):
        raise ValueError(f"MocaPlantConfig.door_opening_force must be finite and at least 0 N, got {config.door_opening_force}.")
    if not (math.isfinite(config.door_friction_kd) and config.door_friction_kd > 0.0):
        raise ValueError(f"MocaPlantConfig.door_friction_kd must be finite and positive, got {config.door_friction_kd}.")
    if config.door_opening_force > 0.0:
        _AddDoorFriction(plant, scene_instances.values(), graspable_frames.values(), config.door_opening_force)

    friction_instances = []
    for i in range(plant.num_actuators()):
        actuator = plant.get_joint_actuator(JointActuatorIndex(i))
        if actuator.model_instance() in scene_instances.values():
            door = actuator.name().endswith("_door_hinge_friction")
            actuator.set_controller_gains(PdControllerGains(
                p=0.0, d=config.door_friction_kd if door else config.valve_friction_kd))
            if actuator.model_instance() not in friction_instances:
                friction_instances.append(actuator.model_instance())

    # The hand starts open and at rest on the servo's open target (no transient at t = 0).
    q_open = synergy_joint.position_lower_limit() + config.hand_gains.joint_margin
    synergy_joint.set_default_angle(q_open)
    plant.GetJointByName("softhand_thumb_joint", softhand).set_default_angle(config.hand_gains.thumb_ratio * q_open)
    grasp = GraspManager(plant, ee_frame, synergy_joint, graspable_frames, config.grasp)
    plant.Finalize()
    _exclude_robot_self_collisions(plant, scene_graph, robot)
    _exclude_hand_point_grasp_collisions(plant, scene_graph, softhand, graspable_frames, grasp.config)
    sleep = SleepManager(plant, scene_graph, robot, grasp, config.sleep)

    base_interface = hand_driver = None
    if interfaces:
        base_interface = builder.AddNamedSystem("base_velocity_interface", BaseVelocityInterface(config.base_interface))
        builder.Connect(plant.get_state_output_port(summit_xl), base_interface.get_base_state_measured_input_port())
        hand_driver = builder.AddNamedSystem("softhand_driver", MakeSoftHandDriver(synergy_joint, config))
        base_desired = base_interface.get_base_desired_state_output_port()
        hand_desired = hand_driver.get_hand_desired_state_output_port()
        desired_inputs = None
    else:
        desired_inputs = {"base": builder.AddNamedSystem("base_desired_state", PassThrough(6)),
                          "hand": builder.AddNamedSystem("hand_desired_state", PassThrough(2))}
        base_desired = desired_inputs["base"].get_output_port()
        hand_desired = desired_inputs["hand"].get_output_port()
    _AddBaseServo(builder, plant, summit_xl, base_joints, config.base_gains, base_desired)
    _AddHandServo(builder, plant, softhand, synergy_joint, config.hand_gains, hand_desired)

    for instance in friction_instances:
        n = plant.num_actuated_dofs(instance)
        zero = builder.AddNamedSystem(
            f"{plant.GetModelInstanceName(instance)}_friction_reference", ConstantVectorSource(np.zeros(2 * n))
        )
        builder.Connect(zero.get_output_port(), plant.get_desired_state_input_port(instance))

    selector = plant.MakeStateSelectorMatrix([j.index() for j in base_joints + arm_joints])
    robot_state = builder.AddNamedSystem("robot_state", MatrixGain(selector))
    builder.Connect(plant.get_state_output_port(), robot_state.get_input_port())

    return MocaPlant(
        scene=scene,
        plant=plant,
        scene_graph=scene_graph,
        summit_xl=summit_xl,
        panda=panda,
        softhand=softhand,
        scene_instances=scene_instances,
        base_joints=base_joints,
        arm_joints=arm_joints,
        synergy_joint=synergy_joint,
        ee_frame=ee_frame,
        flange_frame=flange_frame,
        graspable_frames=graspable_frames,
        grasp=grasp,
        sleep=sleep,
        base_interface=base_interface,
        hand_driver=hand_driver,
        robot_state=robot_state,
        desired_state_inputs=desired_inputs,
    )


@dataclass
class MocaControllerPlant:
    """The robot-only model for the controllers: base (3) + arm (7), hand lumped into the flange."""

    plant: MultibodyPlant
    base_joints: list[Joint]
    arm_joints: list[Joint]
    ee_frame: Frame
    flange_frame: Frame
    #: Spatial inertia of the lumped hand (fingers open) about and expressed in softhand_palm.
    hand_inertia: SpatialInertia


def MakeSoftHandDriver(synergy_joint, config: MocaPlantConfig) -> SoftHandDriver:
    """The hand's driver (robot/softhand_driver.py) between the synergy joint's limits less the
    servo's margin, sampled at the plant's rate: its target moves in steps of 2 mrad (at 200 Hz the
    10 mrad steps kicked the stiff finger servo to 10 rad/s for a millisecond)."""
    margin = config.hand_gains.joint_margin
    return SoftHandDriver(closed_position=synergy_joint.position_upper_limit() - margin,
                          open_position=synergy_joint.position_lower_limit() + margin, period=config.time_step)


def HandSynergyJoint():
    """The SoftHand's synergy joint in a plant of the hand alone (its limits, for a driver built
    without the scene: moca_drake.robot_process)."""
    hand_plant = MultibodyPlant(0.0)
    (hand,) = ConfigureParser(Parser(hand_plant)).AddModels(url="package://moca_models/moca/softhand.urdf")
    hand_plant.Finalize()
    return hand_plant.GetJointByName(SYNERGY_JOINT, hand), hand_plant


def _hand_lumped_inertia(gains: HandGains | None = None) -> tuple[SpatialInertia, RigidTransform]:
    """The SoftHand's composite spatial inertia about its palm frame (fingers open, at the servo's
    open target: AddMocaPlant's default hand posture), and the pose of its grasp frame in the palm
    frame."""
    gains = gains or HandGains()
    hand_plant = MultibodyPlant(0.0)
    parser = ConfigureParser(Parser(hand_plant))
    (hand,) = parser.AddModels(url="package://moca_models/moca/softhand.urdf")
    palm = hand_plant.GetFrameByName("softhand_palm", hand)
    hand_plant.WeldFrames(hand_plant.world_frame(), palm)
    hand_plant.Finalize()
    context = hand_plant.CreateDefaultContext()
    synergy = hand_plant.GetJointByName(SYNERGY_JOINT, hand)
    q_open = synergy.position_lower_limit() + gains.joint_margin
    synergy.set_angle(context, q_open)
    hand_plant.GetJointByName("softhand_thumb_joint", hand).set_angle(context, gains.thumb_ratio * q_open)
    M = hand_plant.CalcSpatialInertia(context, palm, hand_plant.GetBodyIndices(hand))
    X_PG = hand_plant.GetFrameByName(EE_FRAME, hand).CalcPose(context, palm)
    return M, X_PG


def MakeMocaControllerPlant(time_step: float = 0.0) -> MocaControllerPlant:
    """Builds the controllers' model of MOCA: the same base and arm files as the simulation, the
    hand replaced by one rigid body with its composite inertia, and no scene.

    Its generalized coordinates are q = (q_v, q_r) = (base_x, base_y, base_yaw, panda_joint1..7),
    as in Eq. (13)-(15) of the paper.
    """
    directives = _load_directives(robot_directives_path())
    hand_weld = None
    kept = []
    for d in directives.directives:
        if d.add_model is not None and d.add_model.name == "softhand":
            continue
        if d.add_weld is not None and d.add_weld.child.startswith("softhand::"):
            hand_weld = d.add_weld
            continue
        kept.append(d)
    if hand_weld is None:
        raise RuntimeError(f"{robot_directives_path()}: no add_weld of the softhand model was found.")
    plant = MultibodyPlant(time_step)
    plant.set_name("controller_plant")
    parser = ConfigureParser(Parser(plant))
    _process(ModelDirectives(directives=kept), plant, parser, f"the robot ({robot_directives_path()})")
    panda = plant.GetModelInstanceByName("panda")
    summit_xl = plant.GetModelInstanceByName("summit_xl")
    M_hand, X_PG = _hand_lumped_inertia()
    hand_body = plant.AddRigidBody("softhand_lumped", panda, M_hand)
    flange = plant.GetFrameByName(FLANGE_FRAME, panda)
    X_FP = hand_weld.X_PC.GetDeterministicValue()
    plant.WeldFrames(flange, hand_body.body_frame(), X_FP)
    ee_frame = plant.AddFrame(FixedOffsetFrame(EE_FRAME, hand_body.body_frame(), X_PG))
    plant.Finalize()
    base_joints = [plant.GetJointByName(n, summit_xl) for n in BASE_JOINTS]
    arm_joints = [plant.GetJointByName(n, panda) for n in ARM_JOINTS]
    order = [j.velocity_start() for j in base_joints + arm_joints]
    if order != list(range(10)) or plant.num_velocities() != 10:
        raise RuntimeError(f"Controller plant: unexpected coordinate order {order}.")
    return MocaControllerPlant(
        plant=plant,
        base_joints=base_joints,
        arm_joints=arm_joints,
        ee_frame=ee_frame,
        flange_frame=flange,
        hand_inertia=M_hand,
    )

"""The MOCA plant: the robot in a task scene.

``AddMocaPlant`` adds to a DiagramBuilder a discrete (1 ms, SAP) MultibodyPlant and SceneGraph
holding MOCA and one of the task scenes, together with the robot's low-level interfaces that are
hardware on the real robot: the base's velocity interface and the SoftHand's synergy driver, with
the servos that follow them (moca_drake.plant.servos). The controllers' own model of the robot is
moca_drake.plant.controller_plant's.
"""

from dataclasses import dataclass, field
import math

import numpy as np
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet, SceneGraph
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import Frame, Joint, JointActuatorIndex, ModelInstanceIndex, PdControllerGains, RevoluteJoint
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain

from moca_drake.plant.controller_plant import ArmEffortLimits
from moca_drake.plant.base_velocity_interface import BaseVelocityInterface, BaseVelocityInterfaceConfig
from moca_drake.plant.grasp import GRASPABLE_SUFFIX, GraspConfig, GraspManager
from moca_drake.plant.models import (ARM_JOINTS, BASE_JOINTS, EE_FRAME, FLANGE_FRAME, ROBOT_INSTANCES, SYNERGY_JOINT,
                                     ConfigureParser, LoadDirectives, ProcessDirectives, scene_directives_path)
from moca_drake.plant.protective_field import BaseProtectiveField, ProtectiveFieldConfig, SceneObstacles
from moca_drake.plant.servos import ActuatorOf, AddBaseServo, SetReflectedInertia, AddHandServo, BaseGains, HandGains
from moca_drake.plant.sleep import SleepConfig, SleepManager
from moca_drake.plant.softhand_driver import SoftHandDriver


@dataclass
class MocaPlantConfig:
    """How AddMocaPlant builds the plant."""

    # Discrete step of the plant (s); the SAP solver is used.
    time_step: float = 1e-3
    # MultibodyPlant's discrete contact approximation: "sap" (the default), or "lagged" or
    # "similar" (SAP's solver on a cheaper model of the contact; docs/speed.md).
    contact_approximation: str = "sap"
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
    # moving or to retract a latch). 0 gives a frictionless hinge (its
    # damping only).
    door_opening_force: float = 22.2
    # The door friction's viscous slope below its Coulomb torque (N m s/rad): a door pushed with
    # less than its opening force creeps at most 17.4 / 1e4 rad/s (1.4 mm/s at the handle).
    door_friction_kd: float = 1e4
    # Optional joint PD gains on the arm's actuators (Kp, Kd per joint), for examples that hold a
    # posture with the plant's implicit PD. None leaves the arm purely torque-controlled.
    arm_pd_gains: tuple[list[float], list[float]] | None = None
    # The Panda's drives' reflected inertia (servos.PANDA_REFLECTED_INERTIA, on the mass matrix's
    # diagonal) in the plant and in the controllers' model alike; False leaves the links alone.
    reflected_inertia: bool = True
    grasp: GraspConfig = field(default_factory=GraspConfig)
    # The base's protective field: the platform slows and stops before it meets the scene
    # (moca_drake.plant.protective_field); enabled False drives it into what its command meets.
    protective_field: ProtectiveFieldConfig = field(default_factory=ProtectiveFieldConfig)
    # Scene bodies at rest are taken out of the dynamics until something comes near (moca_drake.plant.sleep).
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
    protective_field: BaseProtectiveField | None  # "protective_field"; None when disabled
    hand_driver: SoftHandDriver
    #: System "robot_state": the measured (q_v, q_r, v_v, v_r) of base and arm (20), the state of
    #: the controller plant.
    robot_state: MatrixGain
    #: Whether the arm has its drives' reflected inertia (MocaPlantConfig.reflected_inertia): the
    #: controllers' model is built the same (MakeMocaControllerPlant).
    reflected_inertia: bool = True

    def get_robot_state_output_port(self):
        return self.robot_state.get_output_port()

    def get_base_state_output_port(self):
        """The base's measured (x, y, ψ, ẋ, ẏ, ψ̇)."""
        return self.plant.get_state_output_port(self.summit_xl)

    def get_link_lost_output_port(self):
        """None: the simulated robot is in the loop's own diagram, there is no link to lose."""
        return None

    @property
    def systems(self) -> dict:
        """The systems the robot's interface adds to the loop for its signal log: none here."""
        return {}

    def get_arm_actuation_input_port(self):
        return self.plant.get_actuation_input_port(self.panda)

    def get_base_velocity_commanded_input_port(self):
        return self.base_interface.get_base_velocity_commanded_input_port()

    def get_hand_closure_commanded_input_port(self):
        return self.hand_driver.get_closure_commanded_input_port()

    def arm_effort_limits(self) -> np.ndarray:
        return ArmEffortLimits(self.plant)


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
    builder: DiagramBuilder, scene: str = "empty", config: MocaPlantConfig | None = None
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
    ``grasp.Initialize(plant_context)`` on every new context (see moca_drake.plant.grasp).

    Raises:
        ValueError: for an unknown scene name.
        FileNotFoundError / RuntimeError: for a missing or malformed model file, naming it.
    """
    config = config or MocaPlantConfig()
    directives_path = scene_directives_path(scene)
    directives = LoadDirectives(directives_path)
    # Point contact: no geometry of the models has hydroelastic properties, so "point" gives the
    # contacts "hydroelastic_with_fallback" would, without the hydroelastic query. Output ports
    # are live (not sampled): the step is then a plain discrete update, and nothing in the loop
    # reads the plant's force outputs at the step rate (the observer takes the commanded torque).
    plant, scene_graph = AddMultibodyPlant(
        MultibodyPlantConfig(time_step=config.time_step, discrete_contact_approximation=config.contact_approximation,
                             contact_model="point", use_sampled_output_ports=False), builder
    )
    plant.set_name("plant")
    parser = ConfigureParser(Parser(plant))
    ProcessDirectives(directives, plant, parser, f"scene {scene!r} ({directives_path})")

    summit_xl, panda, softhand = (plant.GetModelInstanceByName(n) for n in ROBOT_INSTANCES)
    base_joints = [plant.GetJointByName(n, summit_xl) for n in BASE_JOINTS]
    arm_joints = [plant.GetJointByName(n, panda) for n in ARM_JOINTS]
    synergy_joint = plant.GetJointByName(SYNERGY_JOINT, softhand)
    ee_frame = plant.GetFrameByName(EE_FRAME, softhand)
    flange_frame = plant.GetFrameByName(FLANGE_FRAME, panda)

    SetReflectedInertia(plant, arm_joints, config.reflected_inertia)
    if config.arm_pd_gains is not None:
        kp, kd = config.arm_pd_gains
        for joint, p, d in zip(arm_joints, kp, kd, strict=True):
            ActuatorOf(plant, joint).set_controller_gains(PdControllerGains(p=p, d=d))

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

    field_config = config.protective_field
    base_interface = builder.AddNamedSystem("base_velocity_interface", BaseVelocityInterface(
        config.base_interface, field_constraints=field_config.max_constraints if field_config.enabled else 0))
    builder.Connect(plant.get_state_output_port(summit_xl), base_interface.get_base_state_measured_input_port())
    protective_field = None
    if field_config.enabled:
        platform = [plant.get_body(i) for i in plant.GetBodyIndices(summit_xl)]
        protective_field = builder.AddNamedSystem("protective_field", BaseProtectiveField(
            plant, scene_graph, plant.GetBodyByName("base_link", summit_xl), platform, SceneObstacles(plant),
            field_config))
        builder.Connect(scene_graph.get_query_output_port(), protective_field.get_query_object_input_port())
        builder.Connect(plant.get_body_poses_output_port(), protective_field.get_body_poses_input_port())
        builder.Connect(protective_field.get_constraints_output_port(), base_interface.get_protective_field_input_port())
    hand_driver = builder.AddNamedSystem("softhand_driver", MakeSoftHandDriver(synergy_joint, config))
    base_desired = base_interface.get_base_desired_state_output_port()
    hand_desired = hand_driver.get_hand_desired_state_output_port()
    AddBaseServo(builder, plant, summit_xl, base_joints, config.base_gains, base_desired)
    AddHandServo(builder, plant, softhand, synergy_joint, config.hand_gains, hand_desired)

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
        protective_field=protective_field,
        hand_driver=hand_driver,
        robot_state=robot_state,
        reflected_inertia=config.reflected_inertia,
    )


def MakeSoftHandDriver(synergy_joint, config: MocaPlantConfig) -> SoftHandDriver:
    """The hand's driver (plant/softhand_driver.py) between the synergy joint's limits less the
    servo's margin, sampled at the plant's rate: its target moves in steps of 2 mrad (at 200 Hz the
    10 mrad steps kicked the stiff finger servo to 10 rad/s for a millisecond)."""
    margin = config.hand_gains.joint_margin
    return SoftHandDriver(closed_position=synergy_joint.position_upper_limit() - margin,
                          open_position=synergy_joint.position_lower_limit() + margin, period=config.time_step)



"""The whole loop of Fig. 2 in one Diagram: operator, human interface, robot controllers, robot.

MakeTeleoperationDiagram adds the robot (a RobotInterface: the simulated MOCA or one over LCM),
the operator behind the plausibility gate and the operator watchdog (devices/operator_source.py),
the robot side (robot/robot_side.py) and the human side (human/human_side.py), and joins them in
one block in the order of Fig. 2: the lean's virtual torque and the mode, the hand's target and
the arm's stiffness, the hand. Mode routing follows the mode switch (Section IV): in Locomotion the
arm is under the low-stiffness ArmImpedanceController and the admittance gets the operator's
virtual torques (Eq. 16); in Manipulation the WholeBodyImpedanceController (or its decoupled
baseline) drives the arm, its base virtual torque and the observer's τ_ext,v drive the admittance,
the motion planner gives the target and the tele-impedance the stiffness. The switches, the last
torque-rate limiter and the collision reflex (``TeleoperationConfig.reflex``) are the robot side's.
"""

from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from pydrake.systems.framework import DiagramBuilder, InputPort, OutputPort

from moca_drake.human.cop_estimator import DEFAULT_DEAD_ZONE_FRACTION
from moca_drake.human.mode_switch import ModeSwitchConfig
from moca_drake.human.motion_planner import MotionPlannerConfig
from moca_drake.human.operator_watchdog import OperatorWatchdog, OperatorWatchdogConfig
from moca_drake.human.pose_gate import PoseGate, PoseGateConfig
from moca_drake.human.operator_tasks import OperatorConfig
from moca_drake.human.tele_impedance import TeleImpedanceConfig
from moca_drake.analysis.overlay import AddTeleoperationOverlay, OverlayConfig
from moca_drake.plant.moca_plant import AddMocaPlant, MocaPlantConfig
from moca_drake.robot.admittance import AdmittanceConfig
from moca_drake.robot.arm_impedance import ArmImpedanceConfig
from moca_drake.robot.collision_reflex import CollisionReflexConfig
from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceConfig
from moca_drake.analysis.signal_log import AddSignalLoggers, SignalLoggers
from moca_drake.robot.robot_side import AddRobotSide
from moca_drake.devices.operator_source import AddOperatorSource, OperatorSource
from moca_drake.human.human_side import STAGE_OFFSET, AddHumanSide
from moca_drake.analysis.monitors import AddMonitors
from moca_drake.analysis.visualization import AddMocaVisualizer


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
    # "fused": the robot side's 1 kHz systems as one LeafSystem, one compiled call a tick
    # (moca_drake.robot.robot_tick); "systems": one system per component (ControllerModel, the two
    # impedance controllers, the switch, the torque-rate limiter, the observer, the reflex, the TCP
    # pose), the same tick to the last digit (tests/test_robot_tick.py), slower. The fused tick
    # needs the controllers and the reflex at the observer's period (1 ms); other periods build
    # the systems.
    robot_tick: str = "fused"
    # The collision reflex on the observer's τ̂_ext (robot/collision_reflex.py), on by default as on
    # the Panda; None leaves it out. The grasp draws a captured object in over GraspConfig.draw_time,
    # so taking the door handle or the drill does not trip it.
    reflex: CollisionReflexConfig | None = field(default_factory=CollisionReflexConfig)
    # Sampling period of the signal log (moca_drake.analysis.signal_log), s; None logs nothing.
    log_period: float | None = 0.02
    # What is drawn beside the robot in Meshcat when there is one (moca_drake.analysis.overlay): the operator,
    # the support polygon with its dead-zone and the CoP, the virtual torque, the stiffness
    # ellipsoid, the mode.
    overlay: OverlayConfig = field(default_factory=OverlayConfig)

    def Validate(self) -> None:
        """ValueError for a choice that is none of its field's."""
        if self.controller not in ("coupled", "decoupled"):
            raise ValueError(f"TeleoperationConfig.controller must be 'coupled' or 'decoupled', got {self.controller!r}.")
        if self.robot_tick not in ("fused", "systems"):
            raise ValueError(f"TeleoperationConfig.robot_tick must be 'fused' or 'systems', got {self.robot_tick!r}.")


class RobotInterface(Protocol):
    """What the loop needs of a robot: MocaPlant (the simulated MOCA, AddMocaPlant) and
    moca_drake.devices.lcm_robot.LcmRobotInterface (a robot over LCM: the real MOCA or
    ``moca-drake lcm-sim``) are two."""

    #: The simulation's MultibodyPlant, or None for a robot outside the diagram.
    plant: object

    def get_robot_state_output_port(self) -> OutputPort:
        """The measured (q, v) of base and arm (20): (x, y, ψ, q_1..7) and their rates."""

    def get_base_state_output_port(self) -> OutputPort:
        """The base's measured (x, y, ψ, ẋ, ẏ, ψ̇)."""

    def get_link_lost_output_port(self) -> OutputPort | None:
        """1 while the robot's measurements are stale (the controllers then command their safe
        torque and the base stops); None where the robot cannot be lost."""

    def get_arm_actuation_input_port(self) -> InputPort:
        """The arm's joint torques (7)."""

    def get_base_velocity_commanded_input_port(self) -> InputPort:
        """The base's twist command (ẋ, ẏ, ψ̇), base frame."""

    def get_hand_closure_commanded_input_port(self) -> InputPort:
        """The SoftHand's closure command (0 open, 1 closed)."""

    def arm_effort_limits(self) -> np.ndarray:
        """The Panda's joint torque limits (N m)."""

    @property
    def systems(self) -> dict:
        """The systems the interface added (name -> system), for the signal log."""


@dataclass
class Teleoperation:
    """What MakeTeleoperationDiagram built: the diagram, the robot it drives and its systems."""

    diagram: object
    moca: RobotInterface
    systems: dict  # name -> system
    loggers: SignalLoggers | None = None  # the signal log (moca_drake.analysis.signal_log)
    # What the user should know about this diagram (e.g. a recording that cannot drive the base).
    notes: list = field(default_factory=list)
    # The operator's calibration (a live stream's: moca_drake.devices.calibration.Calibration).
    calibration: object = None
    # The live devices' handles, for their health checks (moca_drake.devices.operator_source.Operator.live).
    live: dict = field(default_factory=dict)

    def __getitem__(self, name):
        """The loop's system ``name``; a KeyError naming the valid names otherwise."""
        try:
            return self.systems[name]
        except KeyError:
            import difflib

            near = difflib.get_close_matches(str(name), list(self.systems), n=3)
            hint = f" (did you mean {', '.join(near)}?)" if near else ""
            raise KeyError(f"no system {name!r} in the loop{hint}; its systems are: {', '.join(sorted(self.systems))}") from None


def MakeTeleoperationDiagram(config: TeleoperationConfig, tasks=(), meshcat=None, pose_filter=None,
                             stiffness_filter=None, add_robot=None, notify=None) -> Teleoperation:
    """Builds the loop of Fig. 2: the robot (``add_robot(builder)``, a function that adds one and
    returns its RobotInterface; default the simulated MOCA, AddMocaPlant of ``config.scene`` and
    ``config.plant``), the operator of ``config.operator_source`` (AddOperatorSource; a synthetic
    operator works through ``tasks``) behind the plausibility gate and the operator watchdog, the
    robot side (AddRobotSide), the human side (AddHumanSide), the two joined, and with a simulated
    robot the measurements (AddMonitors), the signal log and, given ``meshcat``, its drawing. Every
    system is added by name (see ``Teleoperation.systems``). ``pose_filter``: a system with one
    input and one output of segment poses put between the operator and the plausibility gate
    (moca_drake.app.faults.FaultInjector corrupts the poses there). ``stiffness_filter``: the same
    between the tele-impedance's stiffness (in the world frame) and the whole-body controller's
    reference (moca_drake.app.faults.ReferenceFaultInjector). A robot outside the diagram (over
    LCM: moca_drake.devices.lcm_robot.AddLcmRobotInterface) has no plant here: no monitors, no
    drawing. ``notify(message)``: told what a live calibration waits for.
    """
    config.Validate()
    builder = DiagramBuilder()
    moca = (add_robot or (lambda b: AddMocaPlant(b, config.scene, config.plant)))(builder)
    plant = moca.plant
    operator = AddOperatorSource(builder, config, tasks, meshcat=meshcat, notify=notify)
    # Every pose source through the plausibility gate; the watchdog watches what the gate passes.
    gate = builder.AddNamedSystem("pose_gate", PoseGate(operator.body, config.pose_gate, period=config.operator.period,
                                                        check_legs=operator.tracks_legs, offset=STAGE_OFFSET))
    source_poses = operator.system.GetOutputPort("segment_poses")
    if pose_filter is not None:
        builder.AddNamedSystem("pose_filter", pose_filter)
        builder.Connect(source_poses, pose_filter.get_input_port(0))
        source_poses = pose_filter.get_output_port(0)
    builder.Connect(source_poses, gate.get_segment_poses_input_port())
    frame_time = None
    if operator.frame_time is not None:  # the frames' own time stamps (recordings, streams)
        builder.Connect(operator.frame_time, gate.get_frame_time_input_port())
        frame_time = gate.GetOutputPort("frame_time")
    poses = gate.GetOutputPort("segment_poses")
    watchdog = builder.AddNamedSystem("operator_watchdog", OperatorWatchdog(
        OperatorWatchdogConfig(period=config.operator.period), offset=STAGE_OFFSET))
    builder.Connect(poses, watchdog.get_segment_poses_input_port())
    robot = AddRobotSide(builder, config, moca.get_robot_state_output_port(), moca.get_base_state_output_port(),
                         moca.arm_effort_limits(), operator_lost=watchdog.GetOutputPort("operator_lost"),
                         link_lost=moca.get_link_lost_output_port())
    human = AddHumanSide(builder, config, operator, poses, frame_time)

    # Fig. 2, human to robot: the lean's virtual torque (Locomotion) and the mode; the hand's target
    # and the arm's stiffness (Manipulation); the hand.
    builder.Connect(human.virtual_torque, robot.virtual_torque)
    builder.Connect(human.mode, robot.mode)
    builder.Connect(human.ee_pose_desired, robot.ee_pose_desired)
    builder.Connect(human.ee_twist_desired, robot.ee_twist_desired)
    builder.Connect(human.stiffness, robot.stiffness)
    builder.Connect(human.stiffness_frame_yaw, robot.stiffness_frame_yaw)
    builder.Connect(human.hand_closure, moca.get_hand_closure_commanded_input_port())
    # The commands to the robot, and what the planner and the operator see of it.
    builder.Connect(robot.arm_torque, moca.get_arm_actuation_input_port())
    builder.Connect(robot.base_velocity_commanded, moca.get_base_velocity_commanded_input_port())
    for sink in human.ee_pose_measured:
        builder.Connect(robot.ee_pose, sink)
    for sink in human.base_pose_measured:
        builder.Connect(robot.base_pose, sink)

    systems = dict(robot.systems)
    systems.update(operator=operator.system, pose_gate=gate, operator_watchdog=watchdog)
    systems.update(operator.systems)
    systems.update(human.systems)
    systems.update(AddMonitors(builder, moca) if plant is not None else moca.systems)
    if stiffness_filter is not None:
        stiffness = systems["base_to_world"].GetOutputPort("stiffness_in_world")
        reference = robot.stiffness_desired
        builder.Disconnect(stiffness, reference)
        systems["stiffness_filter"] = builder.AddNamedSystem("stiffness_filter", stiffness_filter)
        builder.Connect(stiffness, stiffness_filter.get_input_port(0))
        builder.Connect(stiffness_filter.get_output_port(0), reference)
    loggers = None
    if config.log_period is not None:
        loggers = AddSignalLoggers(builder, systems, plant, config.log_period)
    if meshcat is not None and plant is not None:
        AddMocaVisualizer(builder, moca.scene_graph, meshcat, scene=config.scene)
        if config.overlay.enabled():
            systems["overlay"] = AddTeleoperationOverlay(
                builder, systems, meshcat, operator.body, poses, config.overlay,
                # A device's operator (the gamepad) has no CoP estimator: the default dead-zone drawn.
                dead_zone_fraction=(systems["cop_estimator"].dead_zone_fraction if "cop_estimator" in systems
                                    else DEFAULT_DEAD_ZONE_FRACTION))
    # A loop paced to a live operator sets it when it falls behind (OperatorWatchdog).
    builder.ExportInput(watchdog.get_loop_behind_input_port(), "loop_behind")
    diagram = builder.Build()
    diagram.set_name("moca_teleoperation")
    return Teleoperation(diagram=diagram, moca=moca, systems=systems, loggers=loggers, notes=operator.notes,
                         calibration=operator.calibration, live=operator.live)

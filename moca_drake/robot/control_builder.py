"""Wiring of the robot-side controllers to the MOCA plant."""

import copy
from dataclasses import dataclass
import enum

from pydrake.systems.framework import DiagramBuilder

from moca_drake.primitives import ConstantVector
from moca_drake.plant.moca_plant import MocaPlant
from moca_drake.robot.admittance import Admittance, AdmittanceConfig
from moca_drake.robot.arm_impedance import ArmImpedanceConfig, ArmImpedanceController
from moca_drake.robot.collision_reflex import CollisionReflex, CollisionReflexConfig
from moca_drake.robot.controller_model import ControllerModel
from moca_drake.robot.external_torque_observer import ExternalTorqueObserver, ExternalTorqueObserverConfig
from moca_drake.robot.robot_model import RobotModel
from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceConfig, WholeBodyImpedanceController


class ArmController(enum.Enum):
    """Which impedance controller drives the arm."""

    kWholeBody = "coupled"  # Eq. (6)-(15), base and arm together (Manipulation)
    kDecoupled = "decoupled"  # arm alone, base left to its admittance (Section VI baseline)
    kArm = "arm"  # arm alone relative to the base, low stiffness (Locomotion)


@dataclass
class RobotControl:
    controller: WholeBodyImpedanceController | ArmImpedanceController
    admittance: Admittance
    observer: ExternalTorqueObserver
    model: ControllerModel
    reflex: CollisionReflex | None = None


def AddRobotControl(
    builder: DiagramBuilder,
    moca: MocaPlant,
    arm_controller: ArmController = ArmController.kWholeBody,
    *,
    whole_body_config: WholeBodyImpedanceConfig | None = None,
    arm_config: ArmImpedanceConfig | None = None,
    admittance_config: AdmittanceConfig | None = None,
    observer_config: ExternalTorqueObserverConfig | None = None,
    connect_virtual_torque: bool = True,
    collision_reflex: CollisionReflexConfig | None = None,
) -> RobotControl:
    """Adds one impedance controller, the base admittance, the external-torque observer and the
    ControllerModel they share, and connects them to the plant:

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
    model = RobotModel()
    plant = moca.plant
    if arm_controller is ArmController.kArm:
        controller = ArmImpedanceController(arm_config, model=model)
    else:
        config = copy.deepcopy(whole_body_config) if whole_body_config is not None else WholeBodyImpedanceConfig()
        config.coupled = arm_controller is ArmController.kWholeBody
        config.admittance = admittance_config
        controller = WholeBodyImpedanceController(config, model=model)
    builder.AddSystem(controller)
    admittance = builder.AddNamedSystem("admittance", Admittance(admittance_config))
    observer = builder.AddNamedSystem("external_torque_observer", ExternalTorqueObserver(observer_config, model=RobotModel(model.controller_plant)))

    evaluator = builder.AddNamedSystem("controller_model", ControllerModel(RobotModel(model.controller_plant)))
    robot_state = moca.get_robot_state_output_port()
    for sink in (controller.get_robot_state_input_port(), observer.get_robot_state_input_port(),
                 evaluator.get_robot_state_input_port()):
        builder.Connect(robot_state, sink)
    for sink in (controller.get_model_terms_input_port(), observer.get_model_terms_input_port()):
        builder.Connect(evaluator.get_model_terms_output_port(), sink)
    builder.Connect(controller.get_arm_torque_commanded_output_port(), observer.get_arm_torque_measured_input_port())
    builder.Connect(controller.get_arm_torque_commanded_output_port(), moca.get_arm_actuation_input_port())
    builder.Connect(plant.get_state_output_port(moca.summit_xl), admittance.get_base_state_measured_input_port())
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
    return RobotControl(controller=controller, admittance=admittance, observer=observer, model=evaluator,
                        reflex=reflex)

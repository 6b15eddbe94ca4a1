"""The controllers' model of MOCA: the 10-DoF base + arm plant, the hand lumped into the flange,
built from the same model files as the simulation, and the Panda's joint torque limits.
"""

from dataclasses import dataclass

import numpy as np
from pydrake.math import RigidTransform
from pydrake.multibody.parsing import ModelDirectives, Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import FixedOffsetFrame, Frame, Joint, SpatialInertia

from moca_drake.plant.models import (ARM_JOINTS, BASE_JOINTS, EE_FRAME, FLANGE_FRAME, SYNERGY_JOINT, ConfigureParser,
                                     LoadDirectives, ProcessDirectives, robot_directives_path)
from moca_drake.plant.servos import ActuatorOf, HandGains, SetReflectedInertia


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


def HandLumpedInertia(gains: HandGains | None = None) -> tuple[SpatialInertia, RigidTransform]:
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


def MakeMocaControllerPlant(time_step: float = 0.0, reflected_inertia: bool = True) -> MocaControllerPlant:
    """Builds the controllers' model of MOCA: the same base and arm files as the simulation, the
    hand replaced by one rigid body with its composite inertia, and no scene.

    Its generalized coordinates are q = (q_v, q_r) = (base_x, base_y, base_yaw, panda_joint1..7),
    as in Eq. (13)-(15) of the paper. ``reflected_inertia``: the arm's drives' reflected inertia
    as the simulation's (MocaPlantConfig.reflected_inertia), so that M is the plant's.
    """
    directives = LoadDirectives(robot_directives_path())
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
    ProcessDirectives(ModelDirectives(directives=kept), plant, parser, f"the robot ({robot_directives_path()})")
    panda = plant.GetModelInstanceByName("panda")
    summit_xl = plant.GetModelInstanceByName("summit_xl")
    M_hand, X_PG = HandLumpedInertia()
    hand_body = plant.AddRigidBody("softhand_lumped", panda, M_hand)
    flange = plant.GetFrameByName(FLANGE_FRAME, panda)
    X_FP = hand_weld.X_PC.GetDeterministicValue()
    plant.WeldFrames(flange, hand_body.body_frame(), X_FP)
    ee_frame = plant.AddFrame(FixedOffsetFrame(EE_FRAME, hand_body.body_frame(), X_PG))
    SetReflectedInertia(plant, [plant.GetJointByName(n, panda) for n in ARM_JOINTS], reflected_inertia)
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


def ArmEffortLimits(plant: MultibodyPlant | None = None) -> np.ndarray:
    """The Panda's joint torque limits (N m), the effort limits of its joints' actuators in
    ``plant`` (a MultibodyPlant holding the "panda" model: the simulation's or the controllers'),
    by default in a new controller plant (the same model files as the simulated arm's: no scene
    to build for them)."""
    plant = plant or MakeMocaControllerPlant().plant
    panda = plant.GetModelInstanceByName("panda")
    return np.array([ActuatorOf(plant, plant.GetJointByName(name, panda)).effort_limit() for name in ARM_JOINTS])

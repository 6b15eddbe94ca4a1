"""Shared helpers for the tests: diagrams with the MOCA plant and simple controllers."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain

from moca_drake.plant import AddMocaPlant, MakeMocaControllerPlant, MocaPlantConfig


class Rig:
    """MOCA in a scene with the arm under gravity compensation (optionally joint PD), a constant
    base twist command and a constant hand closure, all ready to simulate."""

    def __init__(self, scene="empty", twist=(0.0, 0.0, 0.0), closure=0.0, config=None, arm_posture=None,
                 extra=None):
        builder = DiagramBuilder()
        self.moca = AddMocaPlant(builder, scene, config or MocaPlantConfig())
        self.plant = self.moca.plant
        self.controller = MakeMocaControllerPlant()
        gravity = builder.AddSystem(InverseDynamics(
            self.controller.plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        builder.Connect(self.moca.get_robot_state_output_port(), gravity.get_input_port_estimated_state())
        S = np.zeros((7, 10))
        S[:, 3:] = np.eye(7)
        select = builder.AddSystem(MatrixGain(S))
        builder.Connect(gravity.get_output_port(), select.get_input_port())
        builder.Connect(select.get_output_port(), self.moca.get_arm_actuation_input_port())
        if arm_posture is not None:
            posture = builder.AddSystem(ConstantVectorSource(np.concatenate([arm_posture, np.zeros(7)])))
            builder.Connect(posture.get_output_port(), self.plant.get_desired_state_input_port(self.moca.panda))
        self.twist = builder.AddSystem(ConstantVectorSource(np.asarray(twist, float)))
        builder.Connect(self.twist.get_output_port(), self.moca.get_base_velocity_commanded_input_port())
        self.closure = builder.AddSystem(ConstantVectorSource([float(closure)]))
        builder.Connect(self.closure.get_output_port(), self.moca.get_hand_closure_commanded_input_port())
        if extra is not None:
            extra(builder, self)
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self.plant_context = self.plant.GetMyMutableContextFromRoot(self.context)
        self.moca.grasp.Initialize(self.plant_context)

    def set_twist(self, twist):
        self.twist.get_mutable_source_value(
            self.twist.GetMyMutableContextFromRoot(self.context)).set_value(np.asarray(twist, float))

    def set_closure(self, closure):
        self.closure.get_mutable_source_value(
            self.closure.GetMyMutableContextFromRoot(self.context)).set_value([float(closure)])


@pytest.fixture
def make_rig():
    return Rig

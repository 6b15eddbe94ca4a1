"""Shared helpers for the tests: diagrams with the MOCA plant and simple controllers."""

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem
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



class SpatialForceSchedule(LeafSystem):
    """Test helper: applies ``schedule(t) -> (force_W, torque_W)`` to one body at ``p_BoBq_B``."""

    def __init__(self, body, schedule, p_BoBq_B=(0.0, 0.0, 0.0)):
        super().__init__()
        self._body_index = body.index()
        self._p = np.asarray(p_BoBq_B, float)
        self._schedule = schedule
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc)

    def _calc(self, context, output):
        force, torque = self._schedule(context.get_time())
        f = ExternallyAppliedSpatialForce()
        f.body_index = self._body_index
        f.p_BoBq_B = self._p
        f.F_Bq_W = SpatialForce(np.asarray(torque, float), np.asarray(force, float))
        output.set_value([f])


def apply_force(body, schedule, p_BoBq_B=(0.0, 0.0, 0.0)):
    """Returns a Rig ``extra`` callback that connects a SpatialForceSchedule on ``body`` (by name)."""

    def extra(builder, rig):
        system = builder.AddSystem(SpatialForceSchedule(rig.plant.GetBodyByName(body), schedule, p_BoBq_B))
        builder.Connect(system.get_output_port(), rig.plant.get_applied_spatial_force_input_port())

    return extra

"""With gravity-compensation torques only (computed on the controller plant), the arm stays still."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from moca_drake.plant.models import Q_READY
from moca_drake.plant.moca_plant import AddMocaPlant

POSTURES = {
    "q_ready": Q_READY,
    "reaching": np.array([0.4, 0.3, -0.2, -1.6, 0.3, 1.9, 0.2]),
    "stretched": np.array([-0.6, 0.8, 0.3, -0.9, -0.4, 2.4, -1.0]),
}


@pytest.mark.parametrize("name", POSTURES)
def test_arm_holds_under_gravity_compensation(make_rig, name):
    rig = make_rig("empty")
    rig.plant.SetPositions(rig.plant_context, rig.moca.panda, POSTURES[name])
    rig.simulator.Initialize()
    p0 = rig.moca.ee_frame.CalcPoseInWorld(rig.plant_context).translation().copy()
    rig.simulator.AdvanceTo(2.0)
    p1 = rig.moca.ee_frame.CalcPoseInWorld(rig.plant_context).translation()
    assert np.linalg.norm(p1 - p0) < 1e-3
    assert np.abs(rig.plant.GetVelocities(rig.plant_context, rig.moca.panda)).max() < 1e-3


def test_without_compensation_the_arm_falls():
    """The same rig with the hand's and arm's weight uncompensated: the TCP drops (the test above
    would notice a plant that does not move)."""

    builder = DiagramBuilder()
    moca = AddMocaPlant(builder, "empty")
    for port, value in ((moca.get_arm_actuation_input_port(), np.zeros(7)),
                        (moca.get_base_velocity_commanded_input_port(), np.zeros(3)),
                        (moca.get_hand_closure_commanded_input_port(), np.zeros(1))):
        source = builder.AddSystem(ConstantVectorSource(value))
        builder.Connect(source.get_output_port(), port)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    pc = moca.plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    moca.grasp.Initialize(pc)
    p0 = moca.ee_frame.CalcPoseInWorld(pc).translation().copy()
    simulator.AdvanceTo(0.3)
    p1 = moca.ee_frame.CalcPoseInWorld(pc).translation()
    assert p0[2] - p1[2] > 0.05

"""The scenarios' measuring systems against brute force."""

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from moca_drake.plant.models import Q_READY
from moca_drake.plant.moca_plant import AddMocaPlant
from moca_drake.analysis.monitors import AddMonitors


def test_door_clearance_equals_the_smallest_distance_over_all_pairs():
    """The clearance monitor equals the minimum of SceneGraph's signed distance over every
    door-robot geometry pair, and its second column the minimum over the door-platform pairs, for
    the robot placed at random in front of the door: far, close and penetrating (negative) alike."""
    builder = DiagramBuilder()
    moca = AddMocaPlant(builder, "door_opening")
    monitor = AddMonitors(builder, moca)["door_clearance_monitor"]
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant, plant_context = moca.plant, moca.plant.GetMyMutableContextFromRoot(context)
    query_port = moca.scene_graph.get_query_output_port()
    door = plant.GetCollisionGeometriesForBody(plant.GetBodyByName("closet_door"))
    robot = [g for name in ("summit_xl", "panda")
             for i in plant.GetBodyIndices(plant.GetModelInstanceByName(name))
             for g in plant.GetCollisionGeometriesForBody(plant.get_body(i))]
    platform = [g for i in plant.GetBodyIndices(plant.GetModelInstanceByName("summit_xl"))
                for g in plant.GetCollisionGeometriesForBody(plant.get_body(i))]
    door_x = plant.EvalBodyPoseInWorld(plant_context, plant.GetBodyByName("closet_door")).translation()[0]
    rng = np.random.default_rng(4)
    signs = set()
    for _ in range(40):
        base = (door_x - rng.uniform(0.2, 2.0), rng.uniform(-1.0, 1.0), rng.uniform(-np.pi, np.pi))
        for joint, value in zip(moca.base_joints, base):
            q = plant.GetPositions(plant_context)
            q[joint.position_start()] = value
            plant.SetPositions(plant_context, q)
        for joint, q in zip(moca.arm_joints, Q_READY + rng.normal(scale=0.6, size=7)):
            joint.set_angle(plant_context, q)
        plant.GetJointByName("closet_door_hinge").set_angle(plant_context, rng.uniform(0.0, 1.5))
        query = query_port.Eval(moca.scene_graph.GetMyContextFromRoot(context))
        brute = min(query.ComputeSignedDistancePairClosestPoints(a, b).distance for a in door for b in robot)
        brute_platform = min(query.ComputeSignedDistancePairClosestPoints(a, b).distance for a in door for b in platform)
        clearance, clearance_platform = monitor.GetOutputPort("clearance").Eval(monitor.GetMyContextFromRoot(context))
        assert clearance == brute and clearance_platform == brute_platform
        signs.add(np.sign(brute))
    assert signs == {-1.0, 1.0}  # both separated and penetrating configurations were compared

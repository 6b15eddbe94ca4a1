"""The distance bounds of moca_drake.plant.proximity against SceneGraph's exact signed distances."""

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from moca_drake.plant.models import Q_READY
from moca_drake.plant.moca_plant import AddMocaPlant
from moca_drake.plant.proximity import GeometryBounds


def test_bounds_never_exceed_the_signed_distance():
    """For the robot placed at random about the open or closed door (far, touching and
    penetrating), every door-robot pair's bound is at most its signed distance, the pairs come
    smallest bound first, and ``below`` keeps every pair closer than it."""
    builder = DiagramBuilder()
    moca = AddMocaPlant(builder, "door_opening")
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant, plant_context = moca.plant, moca.plant.GetMyMutableContextFromRoot(context)
    robot = [plant.get_body(i) for name in ("summit_xl", "panda", "softhand")
             for i in plant.GetBodyIndices(plant.GetModelInstanceByName(name))]
    door = plant.GetBodyByName("closet_door")
    bounds = GeometryBounds(plant, moca.scene_graph.model_inspector(), [(door, 0)] + [(b, 1) for b in robot])
    door_x = plant.EvalBodyPoseInWorld(plant_context, door).translation()[0]
    rng = np.random.default_rng(7)
    negative = 0
    for _ in range(60):
        q = plant.GetPositions(plant_context)
        for joint, value in zip(moca.base_joints, (door_x - rng.uniform(0.1, 1.5), rng.uniform(-1.0, 1.0),
                                                   rng.uniform(-np.pi, np.pi))):
            q[joint.position_start()] = value
        plant.SetPositions(plant_context, q)
        for joint, angle in zip(moca.arm_joints, Q_READY + rng.normal(scale=0.8, size=7)):
            joint.set_angle(plant_context, angle)
        plant.GetJointByName("closet_door_hinge").set_angle(plant_context, rng.uniform(0.0, 1.5))
        query = moca.scene_graph.get_query_output_port().Eval(moca.scene_graph.GetMyContextFromRoot(context))
        X = bounds.Frames(plant.get_body_poses_output_port().Eval(plant_context))
        pairs = bounds.Pairs(X, bounds.tag == 0, bounds.tag == 1)
        assert len(pairs) == (bounds.tag == 0).sum() * (bounds.tag == 1).sum()
        assert all(p[2] <= q[2] for p, q in zip(pairs, pairs[1:]))
        exact = {}
        for a, b, bound in pairs:
            d = query.ComputeSignedDistancePairClosestPoints(bounds.geometry_ids[a], bounds.geometry_ids[b]).distance
            exact[(a, b)] = d
            assert bound <= d + 1e-9, (bound, d)
            negative += d < 0.0
        within = {(a, b) for a, b, _ in bounds.Pairs(X, bounds.tag == 0, bounds.tag == 1, below=0.1)}
        assert {pair for pair, d in exact.items() if d < 0.1} <= within
    assert negative > 0  # penetrating placements were among them


def test_box_bound_of_a_shape_deep_inside():
    """A ball of radius 0.1 centred 0.5 m inside a 2 m cube (half size 1) penetrates it by 0.6 m:
    its signed distance is -0.6 and the bound may not exceed it (it equals it, both being a box
    and a ball); outside, 0.5 m beyond a face, the bound is the gap, 0.4."""
    from moca_drake.plant.proximity import _pairs

    X = np.zeros((2, 3, 4))
    X[:, :, :3] = np.eye(3)
    body = np.array([0, 1])
    rotation = np.array([np.eye(3), np.eye(3)])
    box_half = np.array([[1.0, 1.0, 1.0], [0.0, 0.0, 0.0]])
    radius = np.array([np.sqrt(3.0), 0.1])
    for x, expected in ((0.5, -0.6), (1.5, 0.4)):
        centre = np.array([[0.0, 0.0, 0.0], [x, 0.0, 0.0]])
        [(a, b, bound)] = _pairs(X, body, centre, radius, rotation, box_half, np.array([True, False]),
                                 np.array([False, True]), np.inf)
        assert (a, b) == (0, 1) and abs(bound - expected) < 1e-12


def test_two_boxes_are_bounded_by_their_gap_along_a_face_normal():
    """Two unit cubes (half size 0.5) 0.3 m apart along x: the bound is the gap exactly, with the
    faces parallel or the second turned 45° about z (its edge then points at the first's face,
    which is the separating face axis); overlapping by 0.1 m it is minus the overlap. The door
    test above holds the bound below the exact distance for boxes at any pose."""
    from moca_drake.plant.proximity import _pairs

    body = np.array([0, 1])
    radius = np.array([np.sqrt(0.75), np.sqrt(0.75)])
    rotation = np.array([np.eye(3), np.eye(3)])
    box_half = np.full((2, 3), 0.5)
    centre = np.zeros((2, 3))
    for x, yaw, expected in ((1.3, 0.0, 0.3), (0.9, 0.0, -0.1), (1.3 + 0.5 * (np.sqrt(2.0) - 1.0), np.pi / 4, 0.3)):
        X = np.zeros((2, 3, 4))
        X[0, :, :3] = np.eye(3)
        c, s = np.cos(yaw), np.sin(yaw)
        X[1, :, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
        X[1, 0, 3] = x
        [(a, b, bound)] = _pairs(X, body, centre, radius, rotation, box_half, np.array([True, False]),
                                 np.array([False, True]), np.inf)
        # Turned by 45°, the second cube's corner reaches 0.5 √2 towards the first: the gap 0.3.
        assert bound <= expected + 1e-12 and bound >= expected - 1e-12, (x, yaw, bound)

"""Every scene parses, with the robot's degrees of freedom and names as documented."""

import numpy as np
import pytest
from pydrake.multibody.tree import PrismaticJoint, RevoluteJoint
from pydrake.systems.framework import DiagramBuilder

from moca_drake.plant.models import SCENES, scene_directives_path
from moca_drake.plant.models import ARM_JOINTS, BASE_JOINTS
from moca_drake.plant.moca_plant import AddMocaPlant
from moca_drake.plant.controller_plant import MakeMocaControllerPlant


@pytest.mark.parametrize("scene", SCENES)
def test_scene_parses_with_the_robot(scene):
    moca = AddMocaPlant(DiagramBuilder(), scene)
    plant = moca.plant
    assert plant.is_finalized()
    assert plant.time_step() == pytest.approx(1e-3)
    assert [j.name() for j in moca.base_joints] == list(BASE_JOINTS)
    assert [j.name() for j in moca.arm_joints] == list(ARM_JOINTS)
    assert isinstance(moca.base_joints[0], PrismaticJoint) and isinstance(moca.base_joints[1], PrismaticJoint)
    assert isinstance(moca.base_joints[2], RevoluteJoint)
    assert all(isinstance(j, RevoluteJoint) for j in moca.arm_joints)
    # 3 base + 7 arm DoF, plus the hand: the synergy joint (the four fingers) and the thumb servoed to it.
    assert plant.num_positions(moca.summit_xl) == 3
    assert plant.num_positions(moca.panda) == 7
    assert plant.num_positions(moca.softhand) == 2
    assert plant.num_actuators(moca.softhand) == 2  # the synergy motor and the thumb's tendon servo
    for i in range(9):
        assert plant.HasFrameNamed(f"panda_link{i}", moca.panda)
    X_78 = plant.GetFrameByName("panda_link8").CalcPose(plant.CreateDefaultContext(),
                                                         plant.GetFrameByName("panda_link7"))
    np.testing.assert_allclose(X_78.translation(), [0, 0, 0.107], atol=1e-12)
    assert plant.HasFrameNamed("camera_link", moca.summit_xl)
    assert moca.ee_frame.name() == "softhand_grasp"


def test_scene_contents():
    def instances(scene):
        return set(AddMocaPlant(DiagramBuilder(), scene).scene_instances)

    assert instances("navigation") >= {"floor", "obstacle_1", "obstacle_2", "obstacle_3"}
    assert instances("door_opening") == {"floor", "closet"}
    assert instances("wall_drilling") == {"floor", "closet", "drill", "wall"}
    assert instances("valve_turning") == {"floor", "valve"}
    assert instances("full_mission") == {"floor", "closet", "drill", "wall"}
    moca = AddMocaPlant(DiagramBuilder(), "full_mission")
    assert set(moca.graspable_frames) == {"closet::closet_handle_grasp", "drill::drill_grasp"}
    assert moca.plant.GetBodyByName("drill_body").default_mass() == pytest.approx(2.0)


def test_full_mission_layout_matches_section_v():
    """Closet ahead of the start, the drill inside it, the wall on its left (Section V)."""
    moca = AddMocaPlant(DiagramBuilder(), "full_mission")
    plant = moca.plant
    context = plant.CreateDefaultContext()
    closet = plant.GetBodyByName("closet_body").EvalPoseInWorld(context).translation()
    drill = plant.GetBodyByName("drill_body").EvalPoseInWorld(context).translation()
    wall = plant.GetBodyByName("wall_body").EvalPoseInWorld(context).translation()
    assert closet[0] > 2.0  # a drive first
    assert closet[0] < drill[0] < closet[0] + 0.5 and abs(drill[1] - closet[1]) < 0.45  # inside
    assert wall[1] > closet[1] + 0.45  # on the left (+y) of the closet


def test_controller_plant_matches_the_simulation_plant():
    """The controllers' 10-DoF model has the same gravity torques and arm inertia as the simulated
    robot (hand open): it is built from the same files with the hand lumped."""
    moca = AddMocaPlant(DiagramBuilder(), "empty")
    plant, context = moca.plant, moca.plant.CreateDefaultContext()
    ctrl = MakeMocaControllerPlant()
    cplant, ccontext = ctrl.plant, ctrl.plant.CreateDefaultContext()
    rng = np.random.default_rng(3)
    full_dofs = [j.velocity_start() for j in moca.base_joints + moca.arm_joints]
    for _ in range(5):
        q = rng.uniform(-1.0, 1.0, 10)
        q[6] = -1.5  # joint 4 within its range
        q_full = plant.GetPositions(context)
        for j, qi in zip(moca.base_joints + moca.arm_joints, q):
            q_full[j.position_start()] = qi
        plant.SetPositions(context, q_full)
        cplant.SetPositions(ccontext, q)
        g_full = plant.CalcGravityGeneralizedForces(context)[full_dofs]
        g_ctrl = cplant.CalcGravityGeneralizedForces(ccontext)
        np.testing.assert_allclose(g_ctrl, g_full, atol=1e-9)
        M_full = plant.CalcMassMatrix(context)[np.ix_(full_dofs, full_dofs)]
        np.testing.assert_allclose(cplant.CalcMassMatrix(ccontext), M_full, atol=1e-9)
        X_full = moca.ee_frame.CalcPoseInWorld(context)
        X_ctrl = ctrl.ee_frame.CalcPoseInWorld(ccontext)
        np.testing.assert_allclose(X_ctrl.GetAsMatrix4(), X_full.GetAsMatrix4(), atol=1e-12)


def test_unknown_scene_is_named():
    with pytest.raises(ValueError, match="kitchen"):
        AddMocaPlant(DiagramBuilder(), "kitchen")
    with pytest.raises(ValueError, match="kitchen"):
        scene_directives_path("kitchen")


def test_missing_model_file_is_named(tmp_path, monkeypatch):
    import shutil

    from moca_drake.plant.models import models_dir

    copy = tmp_path / "models"
    shutil.copytree(models_dir(), copy)
    (copy / "moca" / "panda_arm.urdf").unlink()
    monkeypatch.setenv("MOCA_MODELS_DIR", str(copy))
    with pytest.raises(RuntimeError, match="panda_arm.urdf"):
        AddMocaPlant(DiagramBuilder(), "door_opening")


def test_missing_models_folder_is_named(tmp_path, monkeypatch):
    monkeypatch.setenv("MOCA_MODELS_DIR", str(tmp_path / "nowhere"))
    with pytest.raises(FileNotFoundError, match="nowhere"):
        AddMocaPlant(DiagramBuilder(), "empty")


def _collision_ids(plant, body_name):
    """Collision geometries of a body named "body" or "instance::body"."""
    if "::" in body_name:
        instance, body_name = body_name.split("::")
        body = plant.GetBodyByName(body_name, plant.GetModelInstanceByName(instance))
    else:
        body = plant.GetBodyByName(body_name)
    return plant.GetCollisionGeometriesForBody(body)


@pytest.mark.parametrize(
    "scene, robot_body, scene_body",
    [
        ("door_opening", "panda_link7", "closet_door"),
        ("door_opening", "base_link", "closet_body"),
        ("door_opening", "base_link", "closet_door"),
        ("valve_turning", "softhand_palm", "valve_stand"),
        ("wall_drilling", "softhand_palm", "drill_body"),
        ("wall_drilling", "drill_body", "wall_body"),
        ("wall_drilling", "drill_body", "closet_body"),
        ("navigation", "base_link", "obstacle_2::obstacle_body"),
    ],
)
def test_contact_between_robot_tool_and_scene_is_on(scene, robot_body, scene_body):
    moca = AddMocaPlant(DiagramBuilder(), scene)
    inspector = moca.scene_graph.model_inspector()
    pairs = [(a, b) for a in _collision_ids(moca.plant, robot_body) for b in _collision_ids(moca.plant, scene_body)]
    assert pairs
    assert all(not inspector.CollisionFiltered(a, b) for a, b in pairs)


@pytest.mark.parametrize("scene, held_body", [("door_opening", "closet_door"), ("valve_turning", "valve_wheel")])
def test_hand_does_not_collide_with_what_it_holds_by_a_point_grasp(scene, held_body):
    """The door's handle turns in the (soft) hand as the door opens; only the hand is filtered."""
    moca = AddMocaPlant(DiagramBuilder(), scene)
    inspector = moca.scene_graph.model_inspector()
    held = _collision_ids(moca.plant, held_body)
    assert all(inspector.CollisionFiltered(a, b) for a in _collision_ids(moca.plant, "softhand_palm") for b in held)
    assert not any(inspector.CollisionFiltered(a, b) for a in _collision_ids(moca.plant, "panda_link6") for b in held)


def test_robot_self_collisions_are_filtered():
    moca = AddMocaPlant(DiagramBuilder(), "empty")
    plant, inspector = moca.plant, moca.scene_graph.model_inspector()
    bodies = ["base_link", "panda_link0", "panda_link2", "panda_link4", "panda_link7", "softhand_palm"]
    for i, a in enumerate(bodies):
        for b in bodies[i + 1:]:
            for ga in _collision_ids(plant, a):
                for gb in _collision_ids(plant, b):
                    assert inspector.CollisionFiltered(ga, gb)

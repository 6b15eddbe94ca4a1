"""The closet door and the valve behave as their joint models say."""

import math

import numpy as np
import pytest

from conftest import apply_force
from moca_drake.plant.moca_plant import MocaPlantConfig

DOOR_DAMPING = 1.5  # N m s/rad, closet.sdf
DOOR_UPPER = np.radians(100.0)
DOOR_FORCE = 22.2  # N at the handle, MocaPlantConfig.door_opening_force (2010 ADA Standards §404.2.9)
# The handle's distance from the hinge axis, from closet.sdf: the grasp frame at (-0.06, 0.78) in the
# door's frame, whose origin is on the axis (z).
HANDLE_RADIUS = math.hypot(0.06, 0.78)
DOOR_FRICTION = DOOR_FORCE * HANDLE_RADIUS  # N m, the hinge's Coulomb torque
DOOR_KD = 1e4  # N m s/rad, MocaPlantConfig.door_friction_kd
FRICTIONLESS = MocaPlantConfig(door_opening_force=0.0)
VALVE_FRICTION = 2.0  # N m, the friction actuator's effort limit (valve.sdf)
VALVE_DAMPING = 0.5  # N m s/rad


def door_inertia_about_hinge(plant, context):
    door = plant.GetBodyByName("closet_door")
    M_DDo_D = door.CalcSpatialInertiaInBodyFrame(context)  # about the hinge (the door frame origin)
    return M_DDo_D.CalcRotationalInertia().CopyToFullMatrix3()[2, 2]


def park_robot_out_of_the_door_swing(rig):
    """In door_opening the robot stands where the open door would hit it; move it 1.5 m back."""
    rig.moca.base_joints[0].set_translation(rig.plant_context, -1.5)


def test_door_friction_is_the_opening_force_at_the_handle(make_rig):
    rig = make_rig("door_opening")
    actuator = rig.plant.GetJointActuatorByName("closet_door_hinge_friction")
    assert actuator.effort_limit() == pytest.approx(DOOR_FRICTION, rel=1e-9)
    assert actuator.effort_limit() / HANDLE_RADIUS == pytest.approx(DOOR_FORCE, rel=1e-9)
    frictionless = make_rig("door_opening", config=FRICTIONLESS)
    assert not frictionless.plant.HasJointActuatorNamed("closet_door_hinge_friction")


def test_door_holds_below_its_opening_force(make_rig):
    """90% of the opening force at the handle, square to the closed door (pulling it towards -x):
    below the Coulomb torque the friction is its viscous regime (kd), so the door creeps at most
    0.9 τ_c / kd."""
    rig = make_rig("door_opening", extra=apply_force("closet_door", lambda t: ((-0.9 * DOOR_FORCE, 0.0, 0.0), (0, 0, 0)),
                                                     p_BoBq_B=(-0.06, 0.78, 0.89)))
    hinge = rig.plant.GetJointByName("closet_door_hinge")
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(1.0)
    # The force's moment about the axis: 0.9 F times the handle's 0.78 m lever arm square to it.
    creep = 0.9 * DOOR_FORCE * 0.78 / (DOOR_KD + DOOR_DAMPING)
    assert 0.0 <= hinge.get_angular_rate(rig.plant_context) <= creep * 1.01
    assert hinge.get_angle(rig.plant_context) <= creep * 1.0 * 1.01  # over the 1 s


@pytest.mark.parametrize("torque", [20.0, 25.0])
def test_door_slides_above_its_opening_force(make_rig, torque):
    """Above the Coulomb torque: I ω̇ = τ - τ_c - b ω from rest, so ω(t) = (τ - τ_c)/b (1 - exp(-b t / I))."""
    rig = make_rig("door_opening", extra=apply_force("closet_door", lambda t: ((0, 0, 0), (0.0, 0.0, torque))))
    plant, context = rig.plant, rig.plant_context
    hinge = plant.GetJointByName("closet_door_hinge")
    inertia = door_inertia_about_hinge(plant, context)
    park_robot_out_of_the_door_swing(rig)
    rig.simulator.Initialize()
    for t in (0.2, 0.4):
        rig.simulator.AdvanceTo(t)
        expected = (torque - DOOR_FRICTION) / DOOR_DAMPING * (1.0 - np.exp(-DOOR_DAMPING * t / inertia))
        assert hinge.get_angular_rate(context) == pytest.approx(expected, rel=0.02)


def test_pushed_door_swings_to_its_limit_and_stops_there(make_rig):
    # An opening torque 8 N m beyond the hinge's friction about its axis for the whole run.
    rig = make_rig("door_opening", extra=apply_force("closet_door", lambda t: ((0, 0, 0), (0.0, 0.0, DOOR_FRICTION + 8.0))))
    hinge = rig.plant.GetJointByName("closet_door_hinge")
    park_robot_out_of_the_door_swing(rig)
    rig.simulator.Initialize()
    angles = []
    for k in range(1, 61):
        rig.simulator.AdvanceTo(0.05 * k)
        angles.append(hinge.get_angle(rig.plant_context))
    angles = np.array(angles)
    assert angles.max() > np.radians(95.0)  # it opened
    assert angles.min() >= -1e-3  # never through the closet
    assert angles.max() <= DOOR_UPPER + np.radians(0.5)  # the limit holds (SAP limits are compliant)
    assert angles[-1] == pytest.approx(DOOR_UPPER, abs=np.radians(1.0))


def test_door_pushed_shut_stays_at_its_lower_limit(make_rig):
    rig = make_rig("door_opening", extra=apply_force("closet_door", lambda t: ((40.0, 0.0, 0.0), (0, 0, 0)),
                                                     p_BoBq_B=(-0.06, 0.78, 0.89)))
    hinge = rig.plant.GetJointByName("closet_door_hinge")
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(1.0)
    assert abs(hinge.get_angle(rig.plant_context)) < np.radians(0.5)


def test_door_damping_slows_it(make_rig):
    """A free door on a frictionless hinge spun at ω0: I ω̇ = -b ω, so ω(t) = ω0 exp(-b t / I) with
    I the door's inertia about the hinge axis."""
    rig = make_rig("door_opening", config=FRICTIONLESS)
    plant, context = rig.plant, rig.plant_context
    hinge = plant.GetJointByName("closet_door_hinge")
    hinge.set_angle(context, np.radians(20.0))
    hinge.set_angular_rate(context, 1.0)
    inertia = door_inertia_about_hinge(plant, context)
    park_robot_out_of_the_door_swing(rig)
    rig.simulator.Initialize()
    for t in (0.3, 0.6):
        rig.simulator.AdvanceTo(t)
        expected = np.exp(-DOOR_DAMPING * t / inertia)
        assert hinge.get_angular_rate(context) == pytest.approx(expected, rel=0.02)
    assert expected < 0.75  # the damping has had a visible effect over the run


@pytest.mark.parametrize("torque", [1.0, 1.9])
def test_valve_holds_below_its_friction(make_rig, torque):
    rig = make_rig("valve_turning", extra=apply_force("valve_wheel", lambda t: ((0, 0, 0), (0, 0, torque))))
    joint = rig.plant.GetJointByName("valve_joint")
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(1.0)
    # Stiction is the friction actuator's viscous regime, kd = 500 N m s/rad: creep below τ/kd.
    assert abs(joint.get_angular_rate(rig.plant_context)) <= torque / 500.0 + 1e-6
    assert abs(joint.get_angle(rig.plant_context)) < 0.005


@pytest.mark.parametrize("torque", [3.0, 4.0])
def test_valve_slides_above_its_friction(make_rig, torque):
    """Sliding: τ = τ_c + b ω at steady state, so ω = (τ - τ_c)/b."""
    rig = make_rig("valve_turning", extra=apply_force("valve_wheel", lambda t: ((0, 0, 0), (0, 0, torque))))
    joint = rig.plant.GetJointByName("valve_joint")
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(1.5)
    expected = (torque - VALVE_FRICTION) / VALVE_DAMPING
    assert joint.get_angular_rate(rig.plant_context) == pytest.approx(expected, rel=0.03)


@pytest.mark.parametrize("scene", ["wall_drilling", "full_mission"])
def test_drill_rests_on_the_shelf(make_rig, scene):
    """The drill stands on the closet shelf at closet_drill_spot and stays there (contact holds it)."""
    rig = make_rig(scene)
    plant, context = rig.plant, rig.plant_context
    body = plant.GetBodyByName("drill_body")
    spot = plant.GetFrameByName("closet_drill_spot").CalcPoseInWorld(context).translation()
    p0 = body.EvalPoseInWorld(context).translation().copy()
    np.testing.assert_allclose(p0[:2], spot[:2], atol=1e-9)
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(1.0)
    p1 = body.EvalPoseInWorld(context).translation()
    assert np.linalg.norm(p1 - p0) < 2e-3
    assert np.linalg.norm(body.EvalSpatialVelocityInWorld(context).translational()) < 1e-3

"""Sleeping scene bodies (moca_drake.plant.sleep): a resting body is held where it rests while nothing
moves near it, its contacts and constraints out of the plant's step, and it wakes before anything
can reach it."""

import numpy as np
import pytest

from moca_drake.plant.grasp import AdvanceWithGrasp
from moca_drake.plant.moca_plant import MocaPlantConfig
from moca_drake.plant.sleep import SleepConfig

SLEEP = SleepConfig()


def _advance(rig, t, events=None):
    return AdvanceWithGrasp(rig.simulator, t, rig.plant, rig.moca.grasp, rig.moca.sleep, events)


def _drill_position(rig):
    return rig.plant.GetBodyByName("drill_body").EvalPoseInWorld(rig.plant_context).translation().copy()


def _clearance(rig, name):
    """The smallest signed distance between the robot's collision geometry (the hand included)
    and the scene model instance ``name``'s, filtered pairs included."""
    plant, sg = rig.plant, rig.moca.scene_graph
    query = sg.get_query_output_port().Eval(sg.GetMyContextFromRoot(rig.context))

    def geometries(instances):
        return [g for i in instances for b in plant.GetBodyIndices(i)
                for g in plant.GetCollisionGeometriesForBody(plant.get_body(b))]

    robot = geometries([rig.moca.summit_xl, rig.moca.panda, rig.moca.softhand])
    scene = geometries([plant.GetModelInstanceByName(name)])
    # The closet's own body is welded to the world: only its door can sleep, so only the door counts.
    if name == "closet":
        scene = list(plant.GetCollisionGeometriesForBody(plant.GetBodyByName("closet_door")))
    return min(query.ComputeSignedDistancePairClosestPoints(a, b).distance for a in robot for b in scene)


def test_resting_bodies_fall_asleep_and_leave_the_step_unconstrained(make_rig):
    """In the drilling scene, the drill on its shelf and the closet's door come to rest and fall
    asleep after still_time; asleep, the drill does not move at all and the plant's step holds no
    contact pair and no joint-limit constraint (the door rests on its stop)."""
    rig = make_rig("wall_drilling")
    rig.simulator.Initialize()
    events = []
    _advance(rig, SLEEP.still_time + 0.05, events)
    assert sorted(e for _, e in events) == ["sleep:closet", "sleep:drill"]
    # At rest from the start (placed on their rest), they sleep at the first look after still_time.
    period = max(rig.moca.grasp.config.update_period, SLEEP.rest_check_period)
    assert all(SLEEP.still_time - 1e-9 <= t <= SLEEP.still_time + period + 1e-9 for t, _ in events), events
    p_asleep = _drill_position(rig)
    _advance(rig, 1.0, events)
    assert np.array_equal(_drill_position(rig), p_asleep)  # held exactly
    assert len(events) == 2  # nothing woke it
    contact = rig.plant.get_contact_results_output_port().Eval(rig.plant_context)
    assert contact.num_point_pair_contacts() == 0
    assert rig.plant.GetBodyByName("drill_body").is_locked(rig.plant_context)
    assert rig.plant.GetJointByName("closet_door_hinge").is_locked(rig.plant_context)


def test_a_woken_drill_resumes_the_rest_it_slept_in(make_rig):
    """Woken, the drill's contacts resume from the penetration it fell asleep with, the
    equilibrium it rested in: it stays where an always-awake drill rests, within the drift the rest
    thresholds allow (linear_speed × still_time = 0.2 mm), and comes to rest again."""
    awake = make_rig("wall_drilling", config=MocaPlantConfig(sleep=SleepConfig(enabled=False)))
    awake.simulator.Initialize()
    _advance(awake, 1.5)
    rig = make_rig("wall_drilling")
    rig.simulator.Initialize()
    _advance(rig, 0.5)
    assert rig.moca.sleep.asleep(rig.plant_context, "drill")
    assert rig.moca.sleep.Wake(rig.context, "drill")
    assert not rig.moca.sleep.Wake(rig.context, "drill")  # already awake
    assert not rig.plant.GetBodyByName("drill_body").is_locked(rig.plant_context)
    rig.simulator.AdvanceTo(1.5)  # no Update: it stays awake
    contact = rig.plant.get_contact_results_output_port().Eval(rig.plant_context)
    assert contact.num_point_pair_contacts() == 4  # its four feet on the shelf again
    drift = SLEEP.linear_speed * SLEEP.still_time
    assert np.linalg.norm(_drill_position(rig) - _drill_position(awake)) < drift
    V = rig.plant.GetBodyByName("drill_body").EvalSpatialVelocityInWorld(rig.plant_context)
    assert np.linalg.norm(V.translational()) < SLEEP.linear_speed


def test_the_door_wakes_before_the_robot_can_reach_it(make_rig):
    """The base drives at 0.3 m/s towards the closed door: at every check the door is asleep only
    while the robot (the hand included) is farther than wake_distance, and it is awake at the first
    check that finds the robot nearer; between checks (10 ms) the robot closes 3 mm, so the
    clearance at the wake is within 3 mm of wake_distance."""
    rig = make_rig("door_opening")
    rig.simulator.Initialize()
    _advance(rig, 0.5)
    assert rig.moca.sleep.asleep(rig.plant_context, "closet")
    speed = 0.3
    rig.set_twist((speed, 0.0, 0.0))
    period = rig.moca.grasp.config.update_period
    woke_at = None
    for k in range(1, 400):
        clearance = _clearance(rig, "closet")
        _advance(rig, 0.5 + k * period)
        asleep = rig.moca.sleep.asleep(rig.plant_context, "closet")
        if clearance < SLEEP.wake_distance:
            assert not asleep, f"asleep with the robot {clearance:.3f} m from the door"
            woke_at = woke_at if woke_at is not None else clearance
        if woke_at is not None:
            break
    assert woke_at is not None, "the robot never came near the door"
    assert SLEEP.wake_distance - speed * period - 2e-3 <= woke_at < SLEEP.wake_distance


def test_a_cloned_context_sleeps_and_wakes_on_its_own(make_rig):
    """The sleep state lives in the Context: a clone taken while the drill sleeps holds it asleep,
    and waking it in the clone leaves the original asleep."""
    rig = make_rig("wall_drilling")
    rig.simulator.Initialize()
    _advance(rig, 0.5)
    clone = rig.context.Clone()
    plant_clone = rig.plant.GetMyContextFromRoot(clone)
    assert rig.moca.sleep.asleep(plant_clone, "drill")
    assert rig.moca.sleep.Wake(clone, "drill")
    assert not rig.moca.sleep.asleep(plant_clone, "drill")
    assert rig.moca.sleep.asleep(rig.plant_context, "drill")
    contact = rig.plant.get_contact_results_output_port().Eval(plant_clone)
    assert contact.num_point_pair_contacts() == 4


def test_sleep_config_is_validated():
    with pytest.raises(ValueError, match="wake_distance"):
        SleepConfig(wake_distance=0.2, sleep_distance=0.1).Validate()
    with pytest.raises(ValueError, match="still_time"):
        SleepConfig(still_time=float("nan")).Validate()

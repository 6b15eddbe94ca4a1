"""The grasp weld: it engages only with the hand closed and the object within the capture distance,
it releases when the hand opens, and a held drill's weight shows at the wrist."""

import numpy as np
import pytest
from pydrake.math import RigidTransform, RotationMatrix

from moca_drake.plant.grasp import AdvanceWithGrasp, GraspConfig
from moca_drake.plant.models import Q_READY
from moca_drake.plant.servos import HandGains
from moca_drake.plant.moca_plant import MocaPlantConfig

ARM_KP = [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0]
ARM_KD = [50.0, 50.0, 50.0, 20.0, 20.0, 20.0, 10.0]
DRILL_MASS = 2.0
G = 9.81


def make_drill_rig(make_rig, closure):
    rig = make_rig("wall_drilling", closure=closure, arm_posture=Q_READY,
                   config=MocaPlantConfig(arm_pd_gains=(ARM_KP, ARM_KD)))
    if closure > 0.5:  # start with the hand already closed (no closing transient)
        q_max = rig.moca.synergy_joint.position_upper_limit()
        rig.moca.synergy_joint.set_angle(rig.plant_context, q_max)
        rig.plant.GetJointByName("softhand_thumb_joint").set_angle(rig.plant_context, HandGains().thumb_ratio * q_max)
    return rig


def place_drill_in_hand(rig, offset_G=(0.0, 0.0, 0.0), rotation=None):
    """Puts the drill so that its drill_grasp frame is at softhand_grasp, offset by offset_G (in the
    hand's grasp frame) and turned by ``rotation``, at rest."""
    plant, context = rig.plant, rig.plant_context
    X_WH = rig.moca.ee_frame.CalcPoseInWorld(context)
    X_HG = RigidTransform(rotation or RotationMatrix(), np.asarray(offset_G, float))
    drill_grasp = plant.GetFrameByName("drill_grasp")
    X_DG = drill_grasp.GetFixedPoseInBodyFrame()
    body = plant.GetBodyByName("drill_body")
    plant.SetFreeBodyPose(context, body, X_WH @ X_HG @ X_DG.inverse())
    plant.SetFreeBodySpatialVelocity(context, body, _zero_velocity())


def _zero_velocity():
    from pydrake.multibody.math import SpatialVelocity

    return SpatialVelocity(np.zeros(3), np.zeros(3))


def wrist_force_W(rig):
    """The force the hand (and what it holds) exerts on the flange, in world: the reading of a
    wrist force sensor, the weight pulling down being negative z."""
    plant, context = rig.plant, rig.plant_context
    weld = plant.GetJointByName("panda_link8_welds_to_softhand_palm")
    F_CJc_Jc = plant.get_reaction_forces_output_port().Eval(context)[int(weld.index())]
    R_WJc = weld.frame_on_child().CalcRotationMatrixInWorld(context)
    return -(R_WJc @ F_CJc_Jc.translational())


def drill_height(rig):
    return rig.plant.GetBodyByName("drill_body").EvalPoseInWorld(rig.plant_context).translation()[2]


def test_held_drill_weight_shows_at_the_wrist(make_rig):
    rig = make_drill_rig(make_rig, closure=1.0)
    grasp = rig.moca.grasp
    rig.simulator.Initialize()
    # The drill stays on the closet shelf, out of reach: the wrist carries the hand alone.
    AdvanceWithGrasp(rig.simulator, 0.5, rig.plant, grasp)
    assert grasp.grasped(rig.plant_context) is None
    f_hand = wrist_force_W(rig)
    hand_mass = rig.plant.CalcTotalMass(rig.plant_context, [rig.moca.softhand])
    assert f_hand[2] == pytest.approx(-hand_mass * G, rel=0.01)
    place_drill_in_hand(rig)
    events = AdvanceWithGrasp(rig.simulator, 2.0, rig.plant, grasp)
    assert [e for _, e in events] == ["grasp:drill::drill_grasp"]
    f_held = wrist_force_W(rig)
    # The drill's weight, about -19.6 N, appears in the wrist's z force (after the transient).
    assert f_held[2] - f_hand[2] == pytest.approx(-DRILL_MASS * G, rel=0.02)
    np.testing.assert_allclose(f_held[:2] - f_hand[:2], 0.0, atol=0.3)
    # The drill is held: it has not fallen.
    assert rig.plant.GetBodyByName("drill_body").EvalSpatialVelocityInWorld(rig.plant_context).translational()[2] == pytest.approx(0.0, abs=1e-3)


@pytest.mark.parametrize(
    "offset, angle_deg, captured",
    [((0.02, 0.0, 0.0), 0.0, True), ((0.0, 0.015, -0.015), 10.0, True),
     ((0.05, 0.0, 0.0), 0.0, False), ((0.0, 0.0, 0.0), 40.0, False)],
)
def test_grasp_engages_only_within_the_capture_distance(make_rig, offset, angle_deg, captured):
    config = GraspConfig()
    assert (np.linalg.norm(offset) <= config.capture_distance and np.radians(angle_deg) <= config.capture_angle) == captured
    rig = make_drill_rig(make_rig, closure=1.0)
    rig.simulator.Initialize()
    place_drill_in_hand(rig, offset, RotationMatrix.MakeZRotation(np.radians(angle_deg)))
    z0 = drill_height(rig)
    events = AdvanceWithGrasp(rig.simulator, 0.5, rig.plant, rig.moca.grasp)
    held = rig.moca.grasp.grasped(rig.plant_context)
    if captured:
        assert held == "drill::drill_grasp" and len(events) == 1
        # The weld pulled the drill onto the nominal grasp pose.
        distance, angle = rig.moca.grasp.capture_error(rig.plant_context, "drill::drill_grasp")
        assert distance < 2e-3 and angle < np.radians(1.0)
    else:
        assert held is None and events == []
        assert drill_height(rig) < z0 - 0.3  # it fell: nothing held it (g t²/2 = 1.2 m in 0.5 s, less the floor)


def test_open_hand_does_not_grasp(make_rig):
    rig = make_drill_rig(make_rig, closure=0.0)
    rig.simulator.Initialize()
    place_drill_in_hand(rig)
    events = AdvanceWithGrasp(rig.simulator, 0.3, rig.plant, rig.moca.grasp)
    assert events == [] and rig.moca.grasp.grasped(rig.plant_context) is None


def test_grasp_releases_when_the_hand_opens(make_rig):
    rig = make_drill_rig(make_rig, closure=1.0)
    rig.simulator.Initialize()
    place_drill_in_hand(rig)
    AdvanceWithGrasp(rig.simulator, 0.5, rig.plant, rig.moca.grasp)
    assert rig.moca.grasp.grasped(rig.plant_context) == "drill::drill_grasp"
    z_held = drill_height(rig)
    rig.set_closure(0.0)
    # The driver opens the hand at its speed: below the release threshold (σ < 0.3) after 0.7 of
    # the ramp; then 0.3 s of free fall is 0.44 m.
    driver = rig.moca.hand_driver
    ramp = (driver.closed_position - driver.open_position) / driver.speed
    events = AdvanceWithGrasp(rig.simulator, 0.5 + 0.7 * ramp + 0.35, rig.plant, rig.moca.grasp)
    assert [e for _, e in events] == ["release:drill::drill_grasp"]
    # It opened below the release threshold before letting go.
    t_release = events[0][0]
    assert t_release > 0.5 + 0.6 * ramp
    assert rig.moca.grasp.grasped(rig.plant_context) is None
    assert drill_height(rig) < z_held - 0.3


@pytest.mark.parametrize("point", [True, False])
def test_point_grasp_holds_the_point_and_lets_the_object_turn(make_rig, point):
    """A ball-constraint grasp (as for handles and knobs) holds the grasp point but not the
    orientation: a 0.3 N m torque on the held drill turns it about the point; the weld does not let
    it turn."""
    from conftest import apply_force

    grasp = GraspConfig(point_grasps=["drill::drill_grasp"] if point else [])
    config = MocaPlantConfig(arm_pd_gains=(ARM_KP, ARM_KD), grasp=grasp)
    rig = make_rig("wall_drilling", closure=1.0, arm_posture=Q_READY, config=config,
                   extra=apply_force("drill_body", lambda t: ((0, 0, 0), (0.0, 0.0, 0.3) if t > 0.3 else (0, 0, 0))))
    q_max = rig.moca.synergy_joint.position_upper_limit()
    rig.moca.synergy_joint.set_angle(rig.plant_context, q_max)
    rig.plant.GetJointByName("softhand_thumb_joint").set_angle(rig.plant_context, HandGains().thumb_ratio * q_max)
    rig.simulator.Initialize()
    place_drill_in_hand(rig)
    AdvanceWithGrasp(rig.simulator, 1.5, rig.plant, rig.moca.grasp)
    assert rig.moca.grasp.grasped(rig.plant_context) == "drill::drill_grasp"
    distance, angle = rig.moca.grasp.capture_error(rig.plant_context, "drill::drill_grasp")
    assert distance < 3e-3
    if point:
        assert angle > np.radians(10.0)
    else:
        assert angle < np.radians(1.0)


def test_a_captured_drill_is_drawn_in_without_a_jerk(make_rig):
    """Captured 2 cm off the grasp, the drill is drawn onto it over draw_time as the rods' rest
    lengths follow a smooth step from their lengths at the capture (each at most d = 2 cm from its
    nominal one): their rate peaks at 1.5 d / T = 0.1 m/s, so the six rods' force on the hand
    changes by at most 6 k × 0.1 m/s × 1 ms = 30 N per step (drawn in within 2 ms, as a rigid weld
    engaged at once, 146 N). Drawn in, it sits on the grasp."""
    config = GraspConfig()
    rig = make_drill_rig(make_rig, closure=1.0)
    rig.simulator.Initialize()
    AdvanceWithGrasp(rig.simulator, 0.3, rig.plant, rig.moca.grasp)  # the held arm settles, hand closed
    offset = 0.02
    place_drill_in_hand(rig, (offset, 0.0, 0.0))
    forces = [wrist_force_W(rig)]
    for k in range(int(1.2 * config.draw_time / 1e-3)):
        AdvanceWithGrasp(rig.simulator, 0.3 + (k + 1) * 1e-3, rig.plant, rig.moca.grasp)
        forces.append(wrist_force_W(rig))
    assert rig.moca.grasp.grasped(rig.plant_context) == "drill::drill_grasp"
    jumps = np.linalg.norm(np.diff(np.array(forces), axis=0), axis=1)
    rods = len(rig.moca.grasp.constraint_ids("drill::drill_grasp"))
    assert rods == 6
    bound = rods * config.stiffness * 1.5 * offset / config.draw_time * 1e-3
    assert jumps.max() < bound, f"the wrist force jumped {jumps.max():.1f} N in one step"
    distance, angle = rig.moca.grasp.capture_error(rig.plant_context, "drill::drill_grasp")
    # The drill's weight on six rods of 5e4 N/m, plus its gravity torque's tilt: well under 2 mm.
    assert distance < 2e-3 and angle < np.radians(1.0)


def test_a_context_cloned_during_the_draw_finishes_it(make_rig):
    """The draw's schedule is kept per Context: a clone taken halfway through a draw gets the rods'
    nominal lengths and full stiffness at its first grasp update, and holds the drill on the grasp."""
    from pydrake.systems.analysis import InitializeParams, Simulator

    config = GraspConfig()
    rig = make_drill_rig(make_rig, closure=1.0)
    rig.simulator.Initialize()
    place_drill_in_hand(rig, (0.02, 0.0, 0.0))
    AdvanceWithGrasp(rig.simulator, 0.5 * config.draw_time, rig.plant, rig.moca.grasp)
    assert rig.moca.grasp.drawing(rig.plant_context)
    clone = rig.context.Clone()
    simulator = Simulator(rig.diagram, clone)
    params = InitializeParams()
    params.suppress_initialization_events = True
    simulator.Initialize(params)
    plant_clone = rig.plant.GetMyContextFromRoot(clone)
    assert not rig.moca.grasp.drawing(plant_clone)
    AdvanceWithGrasp(simulator, 0.5 * config.draw_time + 0.5, rig.plant, rig.moca.grasp)
    ids = rig.moca.grasp.constraint_ids("drill::drill_grasp")
    assert all(rig.plant.GetDistanceConstraintParams(plant_clone, i).stiffness() == config.stiffness for i in ids)
    distance, angle = rig.moca.grasp.capture_error(plant_clone, "drill::drill_grasp")
    assert distance < 2e-3 and angle < np.radians(1.0)

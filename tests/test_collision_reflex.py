"""The collision reflex: detection on the estimated external joint torques, the latched stop, and
what the stop does to the controllers, the admittance and a robot pushing into a closed door."""

import math

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.systems.analysis import Simulator

from conftest import ControlRig
from moca_drake.plant.models import Q_READY
from moca_drake.plant.servos import HandGains
from moca_drake.robot.admittance import Admittance, AdmittanceConfig
from moca_drake.robot.collision_reflex import CollisionReflex, CollisionReflexConfig
from moca_drake.robot.robot_side import ArmController
from moca_drake.robot.impedance import stiffness_matrix
from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceController

THRESHOLDS = np.array(CollisionReflexConfig().joint_torque_thresholds)


def _reflex():
    reflex = CollisionReflex()
    simulator = Simulator(reflex)
    context = simulator.get_mutable_context()
    return reflex, simulator, context


def test_trips_on_the_joint_above_its_threshold_and_latches():
    reflex, simulator, context = _reflex()
    tau_port, status = reflex.get_external_torque_estimated_input_port(), reflex.get_status_output_port()
    below = 0.95 * THRESHOLDS * np.array([1, -1, 1, -1, 1, -1, 1])
    tau_port.FixValue(context, below)
    simulator.AdvanceTo(0.05)
    tripped, joint, t_trip, peak = status.Eval(context)
    assert tripped == 0.0 and joint == -1 and math.isnan(t_trip)
    np.testing.assert_allclose(peak, 0.95, rtol=1e-12)
    over = np.zeros(7)
    over[2] = -1.02 * THRESHOLDS[2]  # joint 3, beyond its threshold in the negative direction
    tau_port.FixValue(context, over)
    simulator.AdvanceTo(0.06)
    tripped, joint, t_trip, peak = status.Eval(context)
    assert tripped == 1.0 and joint == 3
    assert 0.05 - 1e-9 <= t_trip <= 0.05 + 1.5e-3  # within one 1 kHz period of the push
    np.testing.assert_allclose(peak, 1.02, rtol=1e-12)
    tau_port.FixValue(context, np.zeros(7))  # the contact is gone: the reflex stays latched
    simulator.AdvanceTo(0.2)
    assert reflex.get_reflex_output_port().Eval(context)[0] == 1.0
    reflex.get_reset_input_port().FixValue(context, [1.0])
    simulator.AdvanceTo(0.21)
    assert reflex.get_reflex_output_port().Eval(context)[0] == 0.0
    assert status.Eval(context)[3] == peak  # the largest ratio seen is kept across a reset


@pytest.mark.parametrize("min_duration, trips", [(0.005, False), (0.0, True)])
def test_a_spike_shorter_than_min_duration_does_not_trip_it(min_duration, trips):
    reflex = CollisionReflex(CollisionReflexConfig(min_duration=min_duration))
    simulator = Simulator(reflex)
    context = simulator.get_mutable_context()
    port = reflex.get_external_torque_estimated_input_port()
    spike = np.zeros(7)
    spike[3] = 4.8 * THRESHOLDS[3]  # as the door handle's grasp engagement: 2 ms at 4.8 times
    for t, tau in ((0.0105, np.zeros(7)), (0.0125, spike), (0.05, np.zeros(7))):
        port.FixValue(context, tau)
        simulator.AdvanceTo(t)
    assert reflex.get_reflex_output_port().Eval(context)[0] == (1.0 if trips else 0.0)
    np.testing.assert_allclose(reflex.get_status_output_port().Eval(context)[3], 4.8)


def test_a_non_finite_estimate_trips_it():
    reflex, simulator, context = _reflex()
    reflex.get_external_torque_estimated_input_port().FixValue(context, [0, 0, 0, math.nan, 0, 0, 0])
    simulator.AdvanceTo(0.01)
    tripped, joint, _, _ = reflex.get_status_output_port().Eval(context)
    assert tripped == 1.0 and joint == 0


def test_stopped_controller_commands_gravity_and_damping():
    controller = WholeBodyImpedanceController()
    context = controller.CreateDefaultContext()
    q = np.concatenate([[0.2, -0.1, 0.3], Q_READY])
    v = np.concatenate([[0.1, 0.0, 0.05], np.full(7, 0.02)])
    controller.get_robot_state_input_port().FixValue(context, np.concatenate([q, v]))
    controller.model.SetState(q, v)
    X = controller.model.EndEffectorPose()
    target = RigidTransform(X.rotation(), X.translation() + [0.1, 0.0, 0.0])  # a spring that would pull
    from moca_drake.robot.cartesian_impedance_base import pose_vector

    controller.get_ee_pose_desired_input_port().FixValue(context, pose_vector(target))
    controller.get_ee_twist_desired_input_port().FixValue(context, np.zeros(6))
    controller.get_ee_acceleration_desired_input_port().FixValue(context, np.zeros(6))
    controller.get_stiffness_desired_input_port().FixValue(context, stiffness_matrix(3000.0, 300.0).ravel())
    controller.get_posture_desired_input_port().FixValue(context, q)
    controller.get_stop_input_port().FixValue(context, [1.0])
    context.SetDiscreteState(controller.EvalUniquePeriodicDiscreteUpdate(context))
    g_r = controller.model.Gravity()[3:]
    damping = np.asarray(controller.config.safe_joint_damping)
    # |D q̇| ≤ 0.2 N m is within one tick's torque-rate step (1 N m), so the command is there at once.
    np.testing.assert_allclose(controller.get_arm_torque_commanded_output_port().Eval(context),
                               g_r - damping * v[3:], atol=1e-9)
    np.testing.assert_array_equal(controller.get_base_virtual_torque_output_port().Eval(context), np.zeros(3))
    assert controller.get_fault_output_port().Eval(context)[0] == 0.0  # a stop is not an input fault


def test_stopped_admittance_brings_the_base_to_rest_at_its_stop_deceleration():
    config = AdmittanceConfig()
    admittance = Admittance(config)
    simulator = Simulator(admittance)
    context = simulator.get_mutable_context()
    admittance.get_virtual_torque_input_port().FixValue(context, [20.0, 0.0, 0.0])
    admittance.get_external_torque_input_port().FixValue(context, np.zeros(3))
    admittance.get_base_state_measured_input_port().FixValue(context, np.zeros(6))
    simulator.AdvanceTo(2.0)  # steady: τ/D = 0.5 m/s
    v0 = admittance.get_base_velocity_desired_output_port().Eval(context)[0]
    np.testing.assert_allclose(v0, 20.0 / config.damping[0], rtol=1e-3)
    admittance.get_stop_input_port().FixValue(context, [1.0])
    t_stop = v0 / config.stop_deceleration[0]  # 0.25 s at 2 m/s²
    simulator.AdvanceTo(2.0 + 0.5 * t_stop)
    np.testing.assert_allclose(admittance.get_base_velocity_desired_output_port().Eval(context)[0], 0.5 * v0,
                               atol=config.stop_deceleration[0] * config.period * 1.01)
    simulator.AdvanceTo(2.0 + t_stop + 2 * config.period)
    np.testing.assert_allclose(admittance.get_base_velocity_desired_output_port().Eval(context), np.zeros(3),
                               atol=1e-12)
    assert admittance.get_fault_output_port().Eval(context)[0] == 0.0


def test_pushing_into_the_closed_door_trips_the_reflex_and_the_arm_stops_pushing():
    """The target is driven 55 cm into the closed closet door at the highest stiffness (without the
    reflex the torques saturate: test_whole_body_impedance.py). With the reflex the push is stopped:
    joint torques return to gravity compensation and the door is no longer pressed."""
    rig = ControlRig("door_opening", ArmController.kWholeBody, (3000.0, 300.0),
                     collision_reflex=CollisionReflexConfig())
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(0.2)
    reflex_context = rig.control.reflex.GetMyContextFromRoot(rig.context)
    assert rig.control.reflex.get_reflex_output_port().Eval(reflex_context)[0] == 0.0  # free motion: quiet
    X0 = rig.tcp_pose()
    rig.set_pose(RigidTransform(X0.rotation(), X0.translation() + [0.55, 0.0, 0.05]))
    rig.simulator.AdvanceTo(3.0)
    tripped, joint, t_trip, _ = rig.control.reflex.get_status_output_port().Eval(reflex_context)
    assert tripped == 1.0 and 1 <= joint <= 7 and 0.2 < t_trip < 3.0
    # After the trip the command leaves the spring within (τ_max / 1000 N m/s) = 87 ms and holds
    # gravity plus damping; at rest against the door that is gravity alone.
    plant, pc = rig.plant, rig.plant_context
    arm_v = [j.velocity_start() for j in rig.moca.arm_joints]
    g = -plant.CalcGravityGeneralizedForces(pc)[arm_v]
    qd = plant.GetVelocities(pc)[arm_v]
    tau = rig.controller.get_arm_torque_commanded_output_port().Eval(rig.controller_context)
    damping = np.asarray(rig.controller.config.safe_joint_damping)
    # The controller's gravity is its model's, whose lumped hand is at the open target; the plant's
    # fingers sag under gravity by their weight's moment over the servo stiffness, which shifts the
    # hand's weight by at most Σ (m g d)² / Kp (moca_drake.plant.moca_plant.HandGains).
    gains = HandGains()
    sag = (0.06 * 9.81 * 0.039) ** 2 / gains.synergy_kp + (0.02 * 9.81 * 0.03) ** 2 / gains.thumb_kp
    np.testing.assert_allclose(tau, g - damping * qd, atol=sag + 1e-6)
    assert np.abs(qd).max() < 0.05  # the arm has come to rest
    t, taus = rig.torques()
    late = t > t_trip + 0.1
    limits = np.array([87.0] * 4 + [12.0] * 3)
    assert not (np.abs(taus[:, late]) >= limits[:, None] - 1e-6).any()  # nothing at its limit after the trip
    tau_ext = rig.control.observer.get_external_torque_estimated_output_port().Eval(
        rig.control.observer.GetMyContextFromRoot(rig.context))
    assert np.all(np.abs(tau_ext) < THRESHOLDS)  # the door is no longer pressed beyond a threshold


def test_reflex_metrics_read_the_last_logged_status():
    from moca_drake.analysis.metrics import ReflexMetrics

    t = np.array([0.0, 0.02, 0.04])
    quiet = {"t": t, "collision_reflex": np.array([[0, -1, np.nan, 0.1], [0, -1, np.nan, 0.4], [0, -1, np.nan, 0.4]])}
    assert ReflexMetrics(quiet) == {"reflex_tripped": False, "reflex_peak_ratio": 0.4}
    tripped = {"t": t, "collision_reflex": np.array([[0, -1, np.nan, 0.1], [1, 4, 0.031, 4.8], [1, 4, 0.031, 4.8]])}
    assert ReflexMetrics(tripped) == {"reflex_tripped": True, "reflex_peak_ratio": 4.8, "reflex_joint": 4,
                                      "reflex_time_s": 0.031}
    assert ReflexMetrics({"t": t}) == {}  # no reflex in the diagram: nothing reported

"""The whole-body (and decoupled) Cartesian impedance controller on the simulated MOCA.

Tolerances come from the closed loop of Eq. (7): at rest under a constant wrench F the TCP is
displaced by K⁻¹F; critically damped modes do not overshoot.
"""

import numpy as np
import pytest
from pydrake.math import RigidTransform

from conftest import ControlRig, apply_tcp_wrench
from moca_drake.robot.robot_side import ArmController
from moca_drake.robot.impedance import ImpedanceLimits, stiffness_matrix
from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceConfig

K_T, K_R = 500.0, 30.0
T_ON = 0.5


def displacement(rig, X_before):
    X = rig.tcp_pose()
    dp = X.translation() - X_before.translation()
    aa = X.rotation().multiply(X_before.rotation().inverse()).ToAngleAxis()
    return dp, aa.axis() * aa.angle()


CASES = [(axis, ctrl) for ctrl in (ArmController.kWholeBody, ArmController.kDecoupled, ArmController.kArm)
         for axis in range(3)]


@pytest.mark.parametrize("axis, arm_controller", CASES)
def test_static_compliance_force(axis, arm_controller):
    """10 N along each axis: steady-state displacement K⁻¹F within 5% (and nothing elsewhere)."""
    force = np.zeros(3)
    force[axis] = 10.0
    rig = ControlRig("empty", arm_controller, (K_T, K_R),
                     extra=apply_tcp_wrench(lambda t: (force if t >= T_ON else np.zeros(3), np.zeros(3))))
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(T_ON)
    X_before, base_before = rig.tcp_pose(), rig.base_pose().copy()
    rig.simulator.AdvanceTo(T_ON + 3.0)
    dp, drot = displacement(rig, X_before)
    expected = force / K_T
    assert dp[axis] == pytest.approx(expected[axis], rel=0.05)
    others = [i for i in range(3) if i != axis]
    assert np.abs(dp[others]).max() < 0.05 * expected[axis]
    assert np.linalg.norm(drot) < 0.05 * 10.0 / K_T * 10  # the rotation stays below ~0.01 rad
    base_moved = np.abs(rig.base_pose() - base_before)[:2].max()
    if arm_controller is ArmController.kWholeBody and axis < 2:
        # The base takes part: it moves by a good share of the displacement along the push.
        assert base_moved > 0.3 * expected[axis]
    elif arm_controller is not ArmController.kWholeBody:
        # No coupling: the base only yields as its velocity loop does (F/Kp = 0.16 mm).
        assert base_moved < 3e-4


@pytest.mark.parametrize("arm_controller", [ArmController.kWholeBody, ArmController.kArm])
@pytest.mark.parametrize("axis", [0, 2])
def test_static_compliance_torque(arm_controller, axis):
    """1 N m about x and z: rotation K_r⁻¹ τ within 5%."""
    torque = np.zeros(3)
    torque[axis] = 1.0
    rig = ControlRig("empty", arm_controller, (K_T, K_R),
                     extra=apply_tcp_wrench(lambda t: (np.zeros(3), torque if t >= T_ON else np.zeros(3))))
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(T_ON)
    X_before = rig.tcp_pose()
    rig.simulator.AdvanceTo(T_ON + 3.0)
    dp, drot = displacement(rig, X_before)
    assert drot[axis] == pytest.approx(1.0 / K_R, rel=0.05)
    assert np.linalg.norm(dp) < 1e-3


@pytest.mark.parametrize("arm_controller", [ArmController.kWholeBody, ArmController.kArm])
def test_critically_damped_step(arm_controller):
    """A 5 cm step of the target along x with ζ = 1: overshoot below 5% of the step."""
    rig = ControlRig("empty", arm_controller, (1000.0, 50.0))
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(0.3)
    X0 = rig.tcp_pose()
    target = RigidTransform(X0.rotation(), X0.translation() + [0.05, 0.0, 0.0])
    rig.set_pose(target)
    xs = []
    for k in range(1, 301):
        rig.simulator.AdvanceTo(0.3 + 0.01 * k)
        xs.append(rig.tcp_pose().translation()[0] - X0.translation()[0])
    xs = np.array(xs)
    assert xs[-1] == pytest.approx(0.05, abs=0.0025)  # it got there
    assert xs.max() < 0.05 * 1.05  # overshoot under 5%
    assert xs[50] > 0.04  # and not sluggish: 80% of the step within 0.5 s


def test_nullspace_posture_moves_joints_not_the_tcp():
    rig = ControlRig("empty", ArmController.kWholeBody, (1000.0, 60.0))
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(0.5)
    X0 = rig.tcp_pose()
    q0 = rig.plant.GetPositions(rig.plant_context, rig.moca.panda).copy()
    posture = rig.posture.copy()
    posture[3:] += [0.4, 0.0, -0.4, 0.0, 0.0, 0.0, 0.0]  # towards another elbow position
    rig.set_posture(posture)
    worst = 0.0
    for k in range(1, 101):
        rig.simulator.AdvanceTo(0.5 + 0.03 * k)
        worst = max(worst, np.linalg.norm(rig.tcp_pose().translation() - X0.translation()))
    q1 = rig.plant.GetPositions(rig.plant_context, rig.moca.panda)
    assert np.abs(q1 - q0).max() > 0.1  # the joints moved
    assert worst < 1e-3  # the TCP did not


@pytest.mark.parametrize("stiffness_rate_limit", [ImpedanceLimits().stiffness_rate_limit, 1e12])
def test_variable_stiffness_changes_compliance_within_the_torque_rate(stiffness_rate_limit):
    """Under a constant 10 N push, the stiffness steps 250 → 2000 N/m: the deflection follows
    K⁻¹F, and the commanded torque never changes faster than 1000 N m/s, with the stiffness slewed
    (default) or stepped at once (then the torque-rate limiter alone holds the limit)."""
    config = WholeBodyImpedanceConfig(limits=ImpedanceLimits(stiffness_rate_limit=stiffness_rate_limit))
    rig = ControlRig("empty", ArmController.kWholeBody, (250.0, 30.0), whole_body_config=config,
                     extra=apply_tcp_wrench(lambda t: ((10.0, 0.0, 0.0) if t >= 0.3 else (0, 0, 0), (0, 0, 0))))
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(0.3)
    X0 = rig.tcp_pose()
    rig.simulator.AdvanceTo(3.3)
    soft = rig.tcp_pose().translation()[0] - X0.translation()[0]
    rig.set_stiffness(stiffness_matrix(2000.0, 30.0))
    rig.simulator.AdvanceTo(6.3)
    stiff = rig.tcp_pose().translation()[0] - X0.translation()[0]
    assert soft == pytest.approx(10.0 / 250.0, rel=0.05)
    # After the step the pose error is that of the stiff spring about the same target.
    assert stiff == pytest.approx(10.0 / 2000.0, rel=0.05)
    applied = rig.controller.get_stiffness_output_port().Eval(rig.controller_context)
    assert applied[0] == pytest.approx(2000.0)
    t, tau = rig.torques()
    rate = np.abs(np.diff(tau, axis=1)) / np.diff(t)
    # The limit holds on τ_d = τ - g exactly; g(q) changes at |∂g/∂q q̇|, a few N m/s here: 1%.
    assert rate.max() <= 1000.0 * 1.01
    if stiffness_rate_limit > 1e9:
        assert rate.max() > 990.0  # the unslewed step drove the torque rate to its limit


def test_torques_stay_within_limits_in_contact():
    """The target is driven 25 cm into the closed closet door at the highest stiffness: contact
    forces build up until torques saturate, and no commanded torque exceeds its limit."""
    rig = ControlRig("door_opening", ArmController.kWholeBody, (3000.0, 300.0))
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(0.2)
    X0 = rig.tcp_pose()
    rig.set_pose(RigidTransform(X0.rotation(), X0.translation() + [0.55, 0.0, 0.05]))
    rig.simulator.AdvanceTo(2.5)
    t, tau = rig.torques()
    limits = np.array([87.0] * 4 + [12.0] * 3)
    assert np.all(np.isfinite(tau))
    assert np.all(np.abs(tau) <= limits[:, None] + 1e-9)
    assert (np.abs(tau) >= limits[:, None] - 1e-6).any()  # it did saturate: the test exercised the limit
    net = rig.plant.get_net_actuation_output_port(rig.moca.panda).Eval(rig.plant_context)
    assert np.all(np.abs(net) <= limits + 1e-9)


def test_saturate_error_keeps_direction_and_caps_norm():
    from moca_drake.robot.impedance import saturate_error

    limits = ImpedanceLimits(max_position_error=0.1, max_orientation_error=0.5)
    e = saturate_error(np.array([0.3, -0.4, 0.0, 0.0, 0.0, 0.2]), limits)
    np.testing.assert_allclose(e[:3], [0.06, -0.08, 0.0], atol=1e-12)  # 0.5 m scaled to 0.1 m
    np.testing.assert_allclose(e[3:], [0.0, 0.0, 0.2], atol=1e-12)  # within its limit: unchanged


@pytest.mark.parametrize("arm_controller", [ArmController.kWholeBody, ArmController.kArm])
def test_far_target_pulls_no_harder_than_the_error_limit(arm_controller):
    """A target 0.6 m away calls for the same torque as one at the error limit (0.1 m) in the same
    direction: the spring is capped at K e_max, whatever the operator commands."""
    taus = []
    for distance in (0.6, ImpedanceLimits().max_position_error):
        rig = ControlRig(arm_controller=arm_controller, stiffness=(1000.0, 30.0))
        X = RigidTransform(rig.X0.rotation(), rig.X0.translation() + np.array([0.0, distance, 0.0]))
        rig.set_pose(X)
        rig.simulator.AdvanceTo(0.002)
        taus.append(rig.controller.get_arm_torque_commanded_output_port().Eval(rig.controller_context).copy())
    # The two runs differ only by the 2 ms of motion (1e-4 relative); without the cap the far
    # target's spring torque would be 6 times the near one's.
    np.testing.assert_allclose(taus[0], taus[1], rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("arm_controller", [ArmController.kWholeBody, ArmController.kArm])
def test_held_dynamics_terms_follow_the_exact_controller(arm_controller):
    """Λ, M_r⁻¹ and D_d held for 4 ticks (the default) against recomputed every tick: the TCP's
    response to a 5 cm step differs by less than 2% of the step, the difference the 3 ms lag of
    Λ(q) can make while the arm moves at a few tenths of a rad/s."""
    from moca_drake.robot.arm_impedance import ArmImpedanceConfig

    traces = []
    for ticks in (1, 4):
        if arm_controller is ArmController.kWholeBody:
            kwargs = {"whole_body_config": WholeBodyImpedanceConfig(dynamics_update_ticks=ticks)}
        else:
            kwargs = {"arm_config": ArmImpedanceConfig(dynamics_update_ticks=ticks)}
        rig = ControlRig("empty", arm_controller, (1000.0, 50.0), **kwargs)
        rig.simulator.Initialize()
        rig.simulator.AdvanceTo(0.1)
        X0 = rig.tcp_pose()
        rig.set_pose(RigidTransform(X0.rotation(), X0.translation() + [0.05, 0.0, 0.0]))
        xs = []
        for k in range(1, 61):
            rig.simulator.AdvanceTo(0.1 + 0.01 * k)
            xs.append(rig.tcp_pose().translation() - X0.translation())
        traces.append(np.array(xs))
    assert traces[0][-1, 0] > 0.045  # the step happened
    assert np.max(np.abs(traces[1] - traces[0])) < 0.02 * 0.05

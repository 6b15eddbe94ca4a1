"""The base's velocity interface on the MOCA plant: it tracks a commanded twist and, as the paper's
Assumption 1 says, barely yields to external force."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from conftest import apply_force
from moca_drake.plant.servos import BaseGains
from moca_drake.plant.base_velocity_interface import BaseVelocityInterface, BaseVelocityInterfaceConfig


def base_twist_in_base_frame(rig):
    q = rig.plant.GetPositions(rig.plant_context, rig.moca.summit_xl)
    v = rig.plant.GetVelocities(rig.plant_context, rig.moca.summit_xl)
    c, s = np.cos(q[2]), np.sin(q[2])
    return np.array([c * v[0] + s * v[1], -s * v[0] + c * v[1], v[2]])


@pytest.mark.parametrize("twist", [(0.4, 0.0, 0.0), (0.0, -0.3, 0.0), (0.3, 0.2, 0.4), (0.0, 0.0, -0.8)])
def test_base_tracks_commanded_twist(make_rig, twist):
    rig = make_rig("empty", twist=twist, arm_posture=None)
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(2.0)
    v = base_twist_in_base_frame(rig)
    twist = np.array(twist)
    # Steady-state error under 2% of the commanded speed, per component.
    np.testing.assert_allclose(v, twist, atol=0.02 * np.abs(twist).max())


def test_twist_is_in_the_base_frame(make_rig):
    """With the base turned 90 degrees, a forward command moves it along world +y."""
    rig = make_rig("empty", twist=(0.3, 0.0, 0.0))
    rig.moca.base_joints[2].set_angle(rig.plant_context, np.pi / 2)
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(1.5)
    v_W = rig.plant.GetVelocities(rig.plant_context, rig.moca.summit_xl)
    np.testing.assert_allclose(v_W, [0.0, 0.3, 0.0], atol=0.006)


@pytest.mark.parametrize("axis", [0, 1])
def test_push_barely_moves_the_base(make_rig, axis):
    """A 50 N push on the chassis. The velocity loop acts as a PD on the integrated reference, so
    the static deflection is F/Kp = 50/63000 = 0.79 mm. Tolerance: within 10% of that (the arm's
    weight adds no planar force), and in any case under 1 mm: the base does not yield."""
    force = np.zeros(3)
    force[axis] = 50.0
    rig = make_rig("empty", extra=apply_force("base_link", lambda t: (force, np.zeros(3))))
    rig.simulator.Initialize()
    q0 = rig.plant.GetPositions(rig.plant_context, rig.moca.summit_xl).copy()
    rig.simulator.AdvanceTo(1.0)
    dq = rig.plant.GetPositions(rig.plant_context, rig.moca.summit_xl) - q0
    expected = 50.0 / BaseGains().kp_xy
    assert dq[axis] == pytest.approx(expected, rel=0.10)
    assert abs(dq[axis]) < 1e-3
    assert abs(dq[1 - axis]) < 1e-4


def test_blocked_base_does_not_wind_up(make_rig):
    """Driving into the closet, the protective field off (it would stop the base 3 cm short:
    tests/test_protective_field.py): the reference waits within the following-error bound, so the
    base pushes with at most Kp times that bound."""
    from moca_drake.plant.moca_plant import MocaPlantConfig

    config = MocaPlantConfig()
    config.protective_field.enabled = False
    rig = make_rig("door_opening", twist=(0.3, 0.0, 0.0), config=config, arm_posture=np.array(
        [0.0, -1.2, 0.0, -2.8, 0.0, 1.7, 0.785]))
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(3.0)
    x = rig.moca.base_joints[0].get_translation(rig.plant_context)
    interface = rig.moca.base_interface
    desired = interface.get_base_desired_state_output_port().Eval(interface.GetMyContextFromRoot(rig.context))
    # The bumper (0.40 m ahead of the base centre) stopped at the closet front (x = 0.85).
    assert 0.40 < x < 0.46
    v = rig.plant.GetVelocities(rig.plant_context, rig.moca.summit_xl)[0]
    assert abs(v) < 0.01
    # The interface bounds the reference against the position it measured at its update, one
    # plant step (h = 1 ms) before this one: x may have moved by |v| h since.
    assert desired[0] - x <= BaseVelocityInterfaceConfig().max_following_error[0] + 0.01 * 1e-3


def test_non_finite_command_stops_the_base_and_reports_a_fault(make_rig):
    rig = make_rig("empty", twist=(0.4, 0.0, 0.0))
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(1.0)
    rig.set_twist([np.nan, 0.0, 0.0])
    rig.simulator.AdvanceTo(2.0)
    v = rig.plant.GetVelocities(rig.plant_context, rig.moca.summit_xl)
    assert np.all(np.isfinite(v)) and np.abs(v).max() < 1e-3
    interface = rig.moca.base_interface
    fault = interface.get_fault_output_port().Eval(interface.GetMyContextFromRoot(rig.context))
    assert fault[0] == 1.0


def test_speed_and_acceleration_limits():
    """Unit test of the interface alone: the reference velocity ramps at the acceleration limit,
    saturates at the speed limit, and the reference pose stays within the following error of a
    base that does not move."""
    config = BaseVelocityInterfaceConfig()
    system = BaseVelocityInterface(config)
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    system.get_base_velocity_commanded_input_port().FixValue(context, [5.0, 0.0, 9.0])
    system.get_base_state_measured_input_port().FixValue(context, np.zeros(6))
    simulator.AdvanceTo(0.0495)  # 50 updates, at t = 0, 1, ..., 49 ms
    desired = system.get_base_desired_state_output_port().Eval(context)
    np.testing.assert_allclose(desired[5], 50 * config.period * config.max_yaw_acceleration, rtol=1e-9)
    speed = np.hypot(desired[3], desired[4])
    assert speed == pytest.approx(50 * config.period * config.max_linear_acceleration, rel=0.02)
    simulator.AdvanceTo(2.0)
    desired = system.get_base_desired_state_output_port().Eval(context)
    assert desired[5] == pytest.approx(config.max_yaw_rate, rel=1e-9)
    assert np.abs(desired[:3]).max() <= max(config.max_following_error) + 1e-12


def test_planar_speed_is_limited_as_a_norm():
    """A diagonal command far beyond the limit: the reference's planar speed √(ẋ² + ẏ²) saturates
    at max_linear_speed (not √2 times it, as per-axis limits would allow), along the command."""
    config = BaseVelocityInterfaceConfig()
    system = BaseVelocityInterface(config)
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    system.get_base_velocity_commanded_input_port().FixValue(context, [5.0, 5.0, 0.0])
    system.get_base_state_measured_input_port().FixValue(context, np.zeros(6))
    simulator.AdvanceTo(2.0)
    desired = system.get_base_desired_state_output_port().Eval(context)
    assert np.hypot(desired[3], desired[4]) == pytest.approx(config.max_linear_speed, rel=1e-9)
    assert desired[3] == pytest.approx(desired[4], rel=1e-9)

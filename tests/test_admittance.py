"""The base admittance interface, Eq. (5), alone and driving the simulated base."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from conftest import ControlRig
from moca_drake.robot.admittance import Admittance, AdmittanceConfig, TorqueFrame
from moca_drake.robot.robot_side import ArmController


def run_alone(system, tau_vir, t_final, tau_ext=(0, 0, 0), base_state=np.zeros(6)):
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    system.get_virtual_torque_input_port().FixValue(context, np.asarray(tau_vir, float))
    system.get_external_torque_input_port().FixValue(context, np.asarray(tau_ext, float))
    system.get_base_state_measured_input_port().FixValue(context, np.asarray(base_state, float))
    samples = []
    h = system.config.period
    for k in range(1, int(round(t_final / h)) + 1):
        # Sample just after each update (updates at t = k h).
        t = k * h + 1e-6
        simulator.AdvanceTo(t)
        samples.append((t, system.get_base_velocity_desired_output_port().Eval(context).copy()))
    return samples, context


@pytest.mark.parametrize("axis, tau", [(0, 12.0), (1, -9.0), (2, 3.0)])
def test_constant_virtual_torque_gives_tau_over_d_with_time_constant_m_over_d(axis, tau):
    # Acceleration limits out of the way, to see Eq. (5) itself.
    config = AdmittanceConfig(max_acceleration=[1e3] * 3)
    tau_vir = np.zeros(3)
    tau_vir[axis] = tau
    samples, _ = run_alone(Admittance(config), tau_vir, 3.0)
    M, D = config.mass[axis], config.damping[axis]
    v_ss = tau / D
    tc = M / D
    t_final, v_final = samples[-1]
    assert v_final[axis] == pytest.approx(v_ss, rel=0.02)
    # The exact discretisation: after the update at t = k h the velocity is (1 - e^{-k h/τ}) v_ss,
    # with k - 1 updates having integrated the input (the first, at t = 0, saw it already).
    h = config.period
    for t, v in samples[::30]:
        k = int(round((t - 1e-6) / h)) + 1
        assert v[axis] == pytest.approx(v_ss * (1 - np.exp(-k * h / tc)), rel=1e-6)
    assert np.abs(np.delete(v_final, axis)).max() == 0.0


def test_external_torque_adds_to_the_virtual_torque():
    config = AdmittanceConfig()
    samples, _ = run_alone(Admittance(config), (6.0, 0.0, 0.0), 4.0, tau_ext=(6.0, 0.0, 0.0))
    assert samples[-1][1][0] == pytest.approx(12.0 / config.damping[0], rel=0.02)


def test_velocity_and_acceleration_limits():
    config = AdmittanceConfig()
    samples, _ = run_alone(Admittance(config), (1000.0, -1000.0, 1000.0), 2.0)
    v = np.array([s[1] for s in samples])
    t = np.array([s[0] for s in samples])
    # A diagonal push: the planar speed, not each axis, stops at the limit, along the push.
    limit = min(config.max_velocity[:2])
    assert np.hypot(v[:, 0], v[:, 1]).max() <= limit * (1 + 1e-12)
    np.testing.assert_allclose(v[-1], [limit / np.sqrt(2), -limit / np.sqrt(2), config.max_velocity[2]], rtol=1e-9)
    accel = np.abs(np.diff(v, axis=0)) / np.diff(t)[:, None]
    assert np.all(accel <= np.array(config.max_acceleration) * (1 + 1e-9) + 1e-9)


def test_base_frame_virtual_torque_is_rotated_and_the_command_is_in_the_base_frame():
    """With the base turned 90°, a forward (base-frame) virtual torque drives world +y, and the
    command sent to the base's velocity interface is forward again."""
    config = AdmittanceConfig(virtual_torque_frame=TorqueFrame.kBase)
    system = Admittance(config)
    samples, context = run_alone(system, (12.0, 0.0, 0.0), 3.0, base_state=[0, 0, np.pi / 2, 0, 0, 0])
    v_W = samples[-1][1]
    v = 12.0 / config.damping[0]
    np.testing.assert_allclose(v_W, [0.0, v, 0.0], atol=0.002)
    cmd = system.get_base_velocity_commanded_output_port().Eval(context)
    np.testing.assert_allclose(cmd, [v, 0.0, 0.0], atol=0.002)


def test_non_finite_input_stops_the_base_and_faults():
    system = Admittance()
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    system.get_virtual_torque_input_port().FixValue(context, [12.0, 0.0, 0.0])
    system.get_external_torque_input_port().FixValue(context, [0.0, 0.0, 0.0])
    system.get_base_state_measured_input_port().FixValue(context, np.zeros(6))
    simulator.AdvanceTo(2.0)
    assert system.get_base_velocity_desired_output_port().Eval(context)[0] > 0.05
    system.get_virtual_torque_input_port().FixValue(context, [np.nan, 0.0, 0.0])
    simulator.AdvanceTo(3.0)
    v = system.get_base_velocity_desired_output_port().Eval(context)
    assert np.all(np.isfinite(v)) and np.abs(v).max() == 0.0
    assert system.get_fault_output_port().Eval(context)[0] == 1.0


def test_admittance_drives_the_simulated_base():
    """In the closed loop (admittance → velocity interface → plant), a constant virtual torque
    moves the base at τ/D_adm."""
    rig = ControlRig("empty", ArmController.kArm, connect_virtual_torque=False)
    admittance = rig.control.admittance
    admittance.get_virtual_torque_input_port().FixValue(admittance.GetMyMutableContextFromRoot(rig.context),
                                                        [12.0, 0.0, 0.0])
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(2.5)
    v = rig.plant.GetVelocities(rig.plant_context, rig.moca.summit_xl)
    assert v[0] == pytest.approx(12.0 / admittance.config.damping[0], rel=0.02)

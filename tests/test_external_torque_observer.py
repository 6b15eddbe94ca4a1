"""The momentum observer against the forces the simulation actually applies."""

import numpy as np
import pytest

from conftest import ControlRig, apply_tcp_wrench
from moca_drake.robot.robot_side import ArmController

PUSH = np.array([6.0, -4.0, -8.0])


@pytest.mark.parametrize("arm_controller", [ArmController.kArm, ArmController.kWholeBody])
def test_static_push_is_estimated(arm_controller):
    rig = ControlRig("empty", arm_controller, extra=apply_tcp_wrench(
        lambda t: (PUSH if t >= 0.5 else np.zeros(3), np.zeros(3))))
    observer = rig.control.observer
    oc = observer.GetMyContextFromRoot(rig.context)
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(0.45)
    # Before the push: nothing external (the hand's weight is in the model).
    assert np.linalg.norm(observer.get_ee_wrench_estimated_output_port().Eval(oc)[:3]) < 0.2
    rig.simulator.AdvanceTo(2.5)
    wrench = observer.get_ee_wrench_estimated_output_port().Eval(oc)
    # Within 10% of the applied force once the 50 rad/s filter has settled.
    assert np.linalg.norm(wrench[:3] - PUSH) < 0.10 * np.linalg.norm(PUSH)
    assert np.linalg.norm(wrench[3:]) < 0.1 * np.linalg.norm(PUSH) * 0.1
    # The joint torques match Jᵀ F of the applied force.
    model = rig.controller.model
    x = rig.moca.get_robot_state_output_port().Eval(rig.moca.robot_state.GetMyContextFromRoot(rig.context))
    model.SetStateVector(x)
    J_r = model.WholeBodyJacobian()[:, 3:]
    tau_true = J_r.T @ np.concatenate([PUSH, np.zeros(3)])
    tau_hat = observer.get_external_torque_estimated_output_port().Eval(oc)
    assert np.linalg.norm(tau_hat - tau_true) < 0.10 * np.linalg.norm(tau_true)
    # And the base's share J_mᵀ F for the admittance.
    J_m = model.WholeBodyJacobian()[:, :3]
    base = observer.get_base_external_torque_estimated_output_port().Eval(oc)
    expected = J_m.T @ np.concatenate([PUSH, np.zeros(3)])
    assert np.linalg.norm(base - expected) < 0.10 * np.linalg.norm(expected)


def test_residual_is_a_first_order_filter_of_the_external_torque():
    """ṙ = K_O (τ_ext - r): a step push reaches 1 - e⁻¹ of its estimate at t = 1/K_O."""
    rig = ControlRig("empty", ArmController.kArm, (2000.0, 100.0), extra=apply_tcp_wrench(
        lambda t: (PUSH if t >= 0.5 else np.zeros(3), np.zeros(3))))
    observer = rig.control.observer
    oc = observer.GetMyContextFromRoot(rig.context)
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(0.5 + 1.0 / 50.0)
    early = observer.get_ee_wrench_estimated_output_port().Eval(oc)[:3]
    ratio = early @ PUSH / (PUSH @ PUSH)
    assert 1 - np.exp(-1) - 0.1 < ratio < 1 - np.exp(-1) + 0.1

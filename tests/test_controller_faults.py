"""Bad input to the controllers: a safe command and a fault flag, never NaN on an actuator."""

import numpy as np
import pytest

from conftest import ControlRig
from moca_drake.robot.arm_impedance import ArmImpedanceController
from moca_drake.robot.robot_side import ArmController
from moca_drake.robot.impedance import stiffness_matrix
from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceController

BAD = [("pose", np.nan), ("pose", np.inf), ("quaternion", 0.0), ("twist", np.nan), ("stiffness", np.nan),
       ("posture", -np.inf), ("acceleration", np.nan)]


def corrupt(rig, which, value):
    c, cc = rig.controller, rig.controller_context
    port = {"pose": c.get_ee_pose_desired_input_port(), "quaternion": c.get_ee_pose_desired_input_port(),
            "twist": c.get_ee_twist_desired_input_port(), "stiffness": c.get_stiffness_desired_input_port(),
            "posture": c.get_posture_desired_input_port(),
            "acceleration": c.get_ee_acceleration_desired_input_port()}[which]
    x = port.Eval(cc).copy()
    if which == "quaternion":
        x[3:] = 0.0
    else:
        x[0] = value
    port.FixValue(cc, x)


@pytest.mark.parametrize("which, value", BAD)
def test_bad_reference_gives_the_safe_command(which, value):
    rig = ControlRig("empty", ArmController.kWholeBody, (800.0, 40.0))
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(0.5)
    X0 = rig.tcp_pose()
    corrupt(rig, which, value)
    rig.simulator.AdvanceTo(1.5)
    c, cc = rig.controller, rig.controller_context
    assert c.get_fault_output_port().Eval(cc)[0] == 1.0
    t, tau = rig.torques()
    assert np.all(np.isfinite(tau))
    assert np.all(c.get_base_virtual_torque_output_port().Eval(cc) == 0.0)
    # The safe command is gravity compensation plus joint damping: the arm stays up and stops.
    v_arm = rig.plant.GetVelocities(rig.plant_context, rig.moca.panda)
    assert np.abs(v_arm).max() < 0.05
    assert np.linalg.norm(rig.tcp_pose().translation() - X0.translation()) < 0.05
    # The base: the admittance gets no virtual torque, so it comes to rest.
    assert np.abs(rig.plant.GetVelocities(rig.plant_context, rig.moca.summit_xl)).max() < 0.01


def test_fault_clears_when_the_input_is_good_again():
    rig = ControlRig("empty", ArmController.kArm)
    rig.simulator.Initialize()
    rig.simulator.AdvanceTo(0.2)
    good = rig.controller.get_ee_pose_desired_input_port().Eval(rig.controller_context).copy()
    corrupt(rig, "pose", np.nan)
    rig.simulator.AdvanceTo(0.4)
    assert rig.controller.get_fault_output_port().Eval(rig.controller_context)[0] == 1.0
    rig.controller.get_ee_pose_desired_input_port().FixValue(rig.controller_context, good)
    rig.simulator.AdvanceTo(0.6)
    assert rig.controller.get_fault_output_port().Eval(rig.controller_context)[0] == 0.0


@pytest.mark.parametrize("cls", [WholeBodyImpedanceController, ArmImpedanceController])
def test_non_finite_measurement_holds_the_last_command(cls):
    """Unit test: a NaN in the measured state cannot give a gravity torque; the last command is held."""
    c = cls()
    context = c.CreateDefaultContext()
    q = np.concatenate([[0, 0, 0], [0, -0.785, 0, -2.356, 0, 1.571, 0.785]])
    c.get_robot_state_input_port().FixValue(context, np.concatenate([q, np.zeros(10)]))
    c.model.SetState(q, np.zeros(10))
    X = c.model.EndEffectorPose() if cls is WholeBodyImpedanceController else c.model.EndEffectorPoseInArmBase()
    from moca_drake.robot.cartesian_impedance_base import pose_vector

    c.get_ee_pose_desired_input_port().FixValue(context, pose_vector(X))
    c.get_ee_twist_desired_input_port().FixValue(context, np.zeros(6))
    c.get_ee_acceleration_desired_input_port().FixValue(context, np.zeros(6))
    c.get_stiffness_desired_input_port().FixValue(context, stiffness_matrix(500, 30).ravel())
    c.get_posture_desired_input_port().FixValue(context, q if c.get_posture_desired_input_port().size() == 10 else q[3:])
    context.SetDiscreteState(c.EvalUniquePeriodicDiscreteUpdate(context).get_vector().value())
    from moca_drake.robot.impedance_law import _TAU_ARM

    tau_good = context.get_discrete_state_vector().value()[_TAU_ARM].copy()  # the last command sent
    assert np.abs(tau_good).max() > 1.0  # gravity: a command, not zeros
    bad = np.concatenate([q, np.zeros(10)])
    bad[5] = np.nan
    c.get_robot_state_input_port().FixValue(context, bad)
    context.SetDiscreteState(c.EvalUniquePeriodicDiscreteUpdate(context).get_vector().value())
    np.testing.assert_array_equal(c.get_arm_torque_commanded_output_port().Eval(context), tau_good)
    assert c.get_fault_output_port().Eval(context)[0] == 1.0

"""Shared helpers for the tests: diagrams with the MOCA plant and simple controllers."""

from pathlib import Path
import time

import numpy as np
import pytest
from pydrake.common.value import AbstractValue
from pydrake.multibody.math import SpatialForce
from pydrake.multibody.plant import ExternallyAppliedSpatialForce
from pydrake.systems.framework import LeafSystem
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain

from moca_drake.plant.moca_plant import AddMocaPlant, MocaPlantConfig
from moca_drake.plant.controller_plant import MakeMocaControllerPlant
import hypothesis_profiles  # noqa: F401  (Hypothesis's ci / dev profile, loaded before any property)

#: Real people's photographs, a clip and a motion capture (tests/data/README.md says whose).
DATA = Path(__file__).parent / "data"


def pytest_configure(config):
    """The numba kernels numba's cache lacks (a fresh clone, a kernel's sources changed: moca_drake.
    numba_cache), compiled once on every core before the tests (moca_drake.app.kernels), as ``moca-drake
    compile`` does: else each of pytest-xdist's workers compiles the same kernels at its first calls."""
    if hasattr(config, "workerinput"):  # a pytest-xdist worker: the main process has done it
        return
    option = config.option
    if any(getattr(option, name, False) for name in ("collectonly", "help", "showfixtures", "version")):
        return
    from moca_drake.app.kernels import CompileMissing  # what `moca-drake run` does first (it warns on a failure)

    try:
        CompileMissing(quiet=False)
    except Exception as e:  # noqa: BLE001 - a broken kernels.json: the tests that call a kernel meet it
        print(f"conftest: compiling the numba kernels ahead failed ({type(e).__name__}: {e}); "
              "each compiles at its first call.")


def wait_for(predicate, timeout=30.0, poll=0.002):
    """Polls ``predicate`` until it holds or ``timeout`` (s) has passed; returns whether it held.
    The timeout is a guard against a hang (a busy machine may take long), not a measurement."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(poll)
    return bool(predicate())


class Rig:
    """MOCA in a scene with the arm under gravity compensation (optionally joint PD), a constant
    base twist command and a constant hand closure, all ready to simulate."""

    def __init__(self, scene="empty", twist=(0.0, 0.0, 0.0), closure=0.0, config=None, arm_posture=None,
                 extra=None):
        builder = DiagramBuilder()
        self.moca = AddMocaPlant(builder, scene, config or MocaPlantConfig())
        self.plant = self.moca.plant
        self.controller = MakeMocaControllerPlant()
        gravity = builder.AddSystem(InverseDynamics(
            self.controller.plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation))
        builder.Connect(self.moca.get_robot_state_output_port(), gravity.get_input_port_estimated_state())
        S = np.zeros((7, 10))
        S[:, 3:] = np.eye(7)
        select = builder.AddSystem(MatrixGain(S))
        builder.Connect(gravity.get_output_port(), select.get_input_port())
        builder.Connect(select.get_output_port(), self.moca.get_arm_actuation_input_port())
        if arm_posture is not None:
            posture = builder.AddSystem(ConstantVectorSource(np.concatenate([arm_posture, np.zeros(7)])))
            builder.Connect(posture.get_output_port(), self.plant.get_desired_state_input_port(self.moca.panda))
        self.twist = builder.AddSystem(ConstantVectorSource(np.asarray(twist, float)))
        builder.Connect(self.twist.get_output_port(), self.moca.get_base_velocity_commanded_input_port())
        self.closure = builder.AddSystem(ConstantVectorSource([float(closure)]))
        builder.Connect(self.closure.get_output_port(), self.moca.get_hand_closure_commanded_input_port())
        if extra is not None:
            extra(builder, self)
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self.plant_context = self.plant.GetMyMutableContextFromRoot(self.context)
        self.moca.grasp.Initialize(self.plant_context)

    def set_twist(self, twist):
        self.twist.get_mutable_source_value(
            self.twist.GetMyMutableContextFromRoot(self.context)).set_value(np.asarray(twist, float))

    def set_closure(self, closure):
        self.closure.get_mutable_source_value(
            self.closure.GetMyMutableContextFromRoot(self.context)).set_value([float(closure)])


@pytest.fixture
def make_rig():
    return Rig



class SpatialForceSchedule(LeafSystem):
    """Test helper: applies ``schedule(t) -> (force_W, torque_W)`` to one body at ``p_BoBq_B``."""

    def __init__(self, body, schedule, p_BoBq_B=(0.0, 0.0, 0.0)):
        super().__init__()
        self._body_index = body.index()
        self._p = np.asarray(p_BoBq_B, float)
        self._schedule = schedule
        self.DeclareAbstractOutputPort(
            "spatial_forces", lambda: AbstractValue.Make([ExternallyAppliedSpatialForce()]), self._calc)

    def _calc(self, context, output):
        force, torque = self._schedule(context.get_time())
        f = ExternallyAppliedSpatialForce()
        f.body_index = self._body_index
        f.p_BoBq_B = self._p
        f.F_Bq_W = SpatialForce(np.asarray(torque, float), np.asarray(force, float))
        output.set_value([f])


def apply_force(body, schedule, p_BoBq_B=(0.0, 0.0, 0.0)):
    """Returns a Rig ``extra`` callback that connects a SpatialForceSchedule on ``body`` (by name)."""

    def extra(builder, rig):
        system = builder.AddSystem(SpatialForceSchedule(rig.plant.GetBodyByName(body), schedule, p_BoBq_B))
        builder.Connect(system.get_output_port(), rig.plant.get_applied_spatial_force_input_port())

    return extra


class ControlRig:
    """MOCA in a scene under one of the robot-side impedance controllers (with the admittance and
    the observer), the references fixed on the controller's input ports; optional extra systems."""

    def __init__(self, scene="empty", arm_controller=None, stiffness=(500.0, 30.0), extra=None, log_period=1e-3,
                 **control_kwargs):
        from pydrake.systems.primitives import LogVectorOutput

        from moca_drake.robot.cartesian_impedance_base import pose_vector
        from moca_drake.robot.robot_side import AddRobotControl, ArmController
        from moca_drake.robot.impedance import stiffness_matrix

        arm_controller = arm_controller or ArmController.kWholeBody
        self.arm_controller = arm_controller
        builder = DiagramBuilder()
        self.moca = AddMocaPlant(builder, scene)
        self.plant = self.moca.plant
        self.control = AddRobotControl(builder, self.moca, arm_controller, **control_kwargs)
        self.controller = self.control.controller
        if extra is not None:
            extra(builder, self)
        self.torque_log = LogVectorOutput(self.controller.get_arm_torque_commanded_output_port(), builder, log_period)
        self.tcp_log = None
        self.diagram = builder.Build()
        self.simulator = Simulator(self.diagram)
        self.context = self.simulator.get_mutable_context()
        self.plant_context = self.plant.GetMyMutableContextFromRoot(self.context)
        self.controller_context = self.controller.GetMyMutableContextFromRoot(self.context)
        self.moca.grasp.Initialize(self.plant_context)
        self.moca.hand_driver.get_closure_commanded_input_port().FixValue(
            self.moca.hand_driver.GetMyMutableContextFromRoot(self.context), [0.0])
        self.arm_frame = self.plant.GetFrameByName("panda_link0")
        c, cc = self.controller, self.controller_context
        self.X0 = self.tcp_pose()
        c.get_ee_pose_desired_input_port().FixValue(cc, pose_vector(self.X0))
        c.get_ee_twist_desired_input_port().FixValue(cc, np.zeros(6))
        c.get_ee_acceleration_desired_input_port().FixValue(cc, np.zeros(6))
        self.set_stiffness(stiffness_matrix(*stiffness))
        q = self.plant.GetPositions(self.plant_context)
        arm_q = np.array([q[j.position_start()] for j in self.moca.arm_joints])
        posture = arm_q if arm_controller is ArmController.kArm else np.concatenate([np.zeros(3), arm_q])
        c.get_posture_desired_input_port().FixValue(cc, posture)
        self.posture = posture

    def tcp_pose(self):
        """The TCP pose in the controller's reference frame (world, or ΣR for the arm controller)."""
        from moca_drake.robot.robot_side import ArmController

        if self.arm_controller is ArmController.kArm:
            return self.moca.ee_frame.CalcPose(self.plant_context, self.arm_frame)
        return self.moca.ee_frame.CalcPoseInWorld(self.plant_context)

    def set_pose(self, X):
        from moca_drake.robot.cartesian_impedance_base import pose_vector

        self.controller.get_ee_pose_desired_input_port().FixValue(self.controller_context, pose_vector(X))

    def set_stiffness(self, K):
        self.controller.get_stiffness_desired_input_port().FixValue(self.controller_context, np.asarray(K).ravel())

    def set_posture(self, posture):
        self.controller.get_posture_desired_input_port().FixValue(self.controller_context, np.asarray(posture, float))

    def base_pose(self):
        return self.plant.GetPositions(self.plant_context, self.moca.summit_xl)

    def torques(self):
        log = self.torque_log.FindLog(self.context)
        return log.sample_times(), log.data()


def apply_tcp_wrench(schedule):
    """A ControlRig ``extra`` applying ``schedule(t) -> (force_W, torque_W)`` at the TCP."""

    def extra(builder, rig):
        frame = rig.moca.ee_frame
        system = builder.AddSystem(SpatialForceSchedule(frame.body(), schedule, frame.GetFixedPoseInBodyFrame().translation()))
        builder.Connect(system.get_output_port(), rig.plant.get_applied_spatial_force_input_port())

    return extra

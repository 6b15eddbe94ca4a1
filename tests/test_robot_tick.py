"""RobotTick (the robot side's 1 kHz systems in one LeafSystem) against the same robot side built
as one system per component: the same tick, so the same numbers to the last digit, in a harness
that reaches every branch of the tick (both modes and the switch between them, a moving target,
the reflex tripping, the link lost and back, a non-finite measurement) and in a scenario's loop."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain, TrajectorySource, ZeroOrderHold
from pydrake.trajectories import PiecewisePolynomial

from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
from moca_drake.app.scenarios import BuildScenario
from moca_drake.plant.models import Q_READY
from moca_drake.robot.collision_reflex import CollisionReflexConfig
from moca_drake.robot.impedance import stiffness_matrix
from moca_drake.robot.robot_model import RobotModel
from moca_drake.robot.robot_side import AddRobotSide
from moca_drake.robot.robot_tick import RobotTick
from moca_drake.teleoperation import TeleoperationConfig

#: What the harness compares, by the name the components give it and the name RobotTick gives it.
COMPARED = {"arm_torque": (("torque_rate_limiter", "torque_out"), ("robot_tick", "arm_torque_commanded")),
            "law": (("arm_torque_switch", "value"), ("robot_tick", "arm_torque_law")),
            "fault": (("whole_body_impedance", "fault"), ("robot_tick", "impedance_fault")),
            "tau_ext": (("external_torque_observer", "external_torque_estimated"),
                        ("robot_tick", "external_torque_estimated")),
            "wrench": (("external_torque_observer", "ee_wrench_estimated"), ("robot_tick", "ee_wrench_estimated")),
            "reflex": (("collision_reflex", "status"), ("robot_tick", "status")),
            "ee_pose": (("tcp_pose", "ee_pose"), ("robot_tick", "ee_pose")),
            "base_torque": (("whole_body_impedance", "base_virtual_torque"), ("robot_tick", "base_virtual_torque")),
            "base_external": (("external_torque_observer", "base_external_torque_estimated"),
                              ("robot_tick", "base_external_torque_estimated"))}


def _sampled(builder, source, period, size):
    """``source`` through a zero-order hold of ``period``."""
    source, hold = builder.AddSystem(source), builder.AddSystem(ZeroOrderHold(period, size))
    builder.Connect(source.get_output_port(), hold.get_input_port())
    return hold


def _harness(robot_tick: str, thresholds, nan_at=None, controller="coupled"):
    """The robot side alone on a measured state that sweeps about q_ready (the arm moving, the
    base turning), with a mode that switches to Manipulation at 0.1 s and back at 0.35 s, a TCP
    target moving in a circle, and a link lost over [0.2, 0.25) s; ``nan_at``: the sweep's knot
    there NaN, so the measurement is NaN on the 20 ticks of the two segments about it."""
    builder = DiagramBuilder()
    times = np.arange(0.0, 0.6, 0.01)
    q = np.array([np.concatenate([[0.3 * t, 0.1 * t, 0.2 * np.sin(t)], Q_READY + 0.2 * np.sin(3 * t + np.arange(7))])
                  for t in times])
    x = np.hstack([q, np.gradient(q, times, axis=0)])
    if nan_at is not None:
        x[np.searchsorted(times, nan_at)] = np.nan
    sweep = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, x.T)))
    state = builder.AddSystem(ZeroOrderHold(1e-3, 20))
    builder.Connect(sweep.get_output_port(), state.get_input_port())
    select = np.zeros((6, 20))
    select[:3, :3], select[3:, 10:13] = np.eye(3), np.eye(3)
    base = builder.AddSystem(MatrixGain(select))
    builder.Connect(state.get_output_port(), base.get_input_port())
    # The time-varying sources are sampled, as the loop's human side and link monitor hold their
    # outputs in discrete state (a source of the time would recompute the tick at every new time).
    link = _sampled(builder, TrajectorySource(PiecewisePolynomial.ZeroOrderHold(
        [0.0, 0.2, 0.25, 1.0], np.array([[0.0, 1.0, 0.0, 0.0]]))), 1e-3, 1)
    config = TeleoperationConfig(robot_tick=robot_tick, controller=controller)
    config.reflex = CollisionReflexConfig(joint_torque_thresholds=list(thresholds))
    side = AddRobotSide(builder, config, state.get_output_port(), base.get_output_port(),
                        RobotModel().arm_effort_limits, link_lost=link.get_output_port())
    mode = _sampled(builder, TrajectorySource(PiecewisePolynomial.ZeroOrderHold(
        [0.0, 0.1, 0.35, 1.0], np.array([[0.0, 1.0, 0.0, 0.0]]))), 1 / 80, 1)
    builder.Connect(mode.get_output_port(), side.mode)
    ts = np.arange(0.0, 0.61, 0.05)
    pose = np.array([[0.5 + 0.05 * np.cos(4 * t), 0.05 * np.sin(4 * t), 0.6, 0.0, 1.0, 0.0, 0.0] for t in ts])
    # The target and its derivative (14), split into the pose (7) and the twist [ṗ; 0].
    target = _sampled(builder, TrajectorySource(PiecewisePolynomial.CubicShapePreserving(ts, pose.T), 1), 1 / 80, 14)
    take_pose, take_twist = np.zeros((7, 14)), np.zeros((6, 14))
    take_pose[:, :7], take_twist[:3, 7:10] = np.eye(7), np.eye(3)
    pose_port, twist = builder.AddSystem(MatrixGain(take_pose)), builder.AddSystem(MatrixGain(take_twist))
    for gain in (pose_port, twist):
        builder.Connect(target.get_output_port(), gain.get_input_port())
    builder.Connect(pose_port.get_output_port(), side.ee_pose_desired)
    for port, value in ((side.virtual_torque, [15.0, -5.0, 2.0]), (side.stiffness_frame_yaw, [0.1]),
                        (side.stiffness, stiffness_matrix(900.0, 40.0).ravel())):
        builder.Connect(builder.AddSystem(ConstantVectorSource(np.asarray(value, float))).get_output_port(), port)
    builder.Connect(twist.get_output_port(), side.ee_twist_desired)
    return builder.Build(), side


def _samples(diagram, side, steps):
    simulator = Simulator(diagram)
    simulator.Initialize()
    context = simulator.get_context()
    ports = {}
    for key, candidates in COMPARED.items():
        for name, port in candidates:
            if name in side.systems and side.systems[name].HasOutputPort(port):
                ports[key] = side.systems[name].GetOutputPort(port)
    ports["base_velocity"] = side.base_velocity_commanded
    out = {key: [] for key in ports}
    for k in range(1, steps + 1):
        simulator.AdvanceTo(k * 1e-3)
        for key, port in ports.items():
            out[key].append(port.Eval(port.get_system().GetMyContextFromRoot(context)).copy())
    return {key: np.array(v) for key, v in out.items()}


NO_TRIP = [1e9] * 7
#: The harness's τ̂_ext on joint 5 stays under 5 N m in Locomotion and reaches 11 N m in Manipulation.
TRIP_IN_MANIPULATION = [1e9] * 4 + [8.0] + [1e9] * 2


@pytest.mark.parametrize("thresholds, nan_at, controller", [
    (NO_TRIP, None, "coupled"), (TRIP_IN_MANIPULATION, None, "coupled"), (NO_TRIP, 0.15, "coupled"),
    (NO_TRIP, 0.05, "coupled"), (NO_TRIP, None, "decoupled")],
    ids=["no trip", "reflex trips in Manipulation", "NaN in Manipulation", "NaN in Locomotion", "decoupled"])
def test_the_fused_tick_is_the_components_tick_to_the_digit(thresholds, nan_at, controller):
    a = _samples(*_harness("systems", thresholds, nan_at, controller), 500)
    b = _samples(*_harness("fused", thresholds, nan_at, controller), 500)
    assert set(a) == set(b) == set(COMPARED) | {"base_velocity"}
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    # The harness reached what it is for: the law in Manipulation on a moving target, the stop.
    law, torque = b["law"], b["arm_torque"]
    tripped = b["reflex"][-1, 0] == 1.0
    if thresholds is TRIP_IN_MANIPULATION:
        assert tripped and 0.1 < b["reflex"][-1, 2] < 0.35  # tripped in Manipulation, and latched
        assert b["reflex"][-1, 2] * 1e3 == pytest.approx(round(b["reflex"][-1, 2] * 1e3), abs=1e-9)  # at a tick
    else:
        assert not tripped
        assert np.ptp(law[110:190], axis=0).max() > 0.5  # the law follows the moving target
    if nan_at is not None:
        k = int(round(nan_at * 1e3))
        assert np.all(b["fault"][k - 5:k + 5, 0] == 1.0)  # the whole-body controller's flag, either mode
        assert np.all(np.isfinite(torque))  # NaN never reaches the arm
    if controller == "decoupled":
        assert np.all(b["base_torque"] == 0.0)


def test_the_loop_logs_the_same_with_either_robot_side():
    """door_opening through Locomotion, the switch and the reach for the handle (4.5 s): every
    logged signal and the plant's state equal to the digit with either build."""
    logs = {}
    for robot_tick in ("systems", "fused"):
        config = LoadScenario(ScenarioPath("door_opening"))
        config.settings = dict(config.settings, robot_tick=robot_tick)
        run = BuildScenario(config)
        run.Advance(4.5)
        logs[robot_tick] = run.Log()
    a, b = logs["systems"], logs["fused"]
    assert set(a) == set(b)
    for key in a:
        if not key.endswith(".columns"):
            np.testing.assert_array_equal(a[key], b[key], err_msg=key)
    assert b["mode"][-1, 0] == 1.0  # it reached Manipulation
    assert len(b["t"]) > 200


def test_robot_tick_refuses_a_period_unlike_its_own():
    from moca_drake.robot.arm_impedance import ArmImpedanceConfig, ArmImpedanceController
    from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceController

    with pytest.raises(ValueError, match="arm's period"):
        RobotTick(WholeBodyImpedanceController(), ArmImpedanceController(ArmImpedanceConfig(period=2e-3)),
                  arm_pose=np.zeros(7), arm_posture=Q_READY, arm_stiffness=np.eye(6), whole_body_posture=np.zeros(10),
                  effort_limits=np.ones(7), torque_rate=1000.0)


def test_the_reflex_stamps_its_trip_with_the_updates_time():
    """A tick computed between two ticks (the 300 Hz admittance reads the base's torque there) and
    used by the next update: the trip's time is that update's, as CollisionReflex's."""
    from moca_drake.robot.arm_impedance import ArmImpedanceController
    from moca_drake.robot.robot_side import _ArmReferences
    from moca_drake.robot.robot_tick import _RESIDUAL, _STATUS
    from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceController

    arm = ArmImpedanceController()
    pose, posture, stiffness = _ArmReferences(arm)
    tick = RobotTick(WholeBodyImpedanceController(), arm, arm_pose=pose, arm_posture=posture, arm_stiffness=stiffness,
                     whole_body_posture=np.r_[np.zeros(3), Q_READY], effort_limits=RobotModel().arm_effort_limits,
                     torque_rate=1000.0, reflex=CollisionReflexConfig())
    context = tick.CreateDefaultContext()
    for port, value in ((tick.get_robot_state_input_port(), np.r_[np.zeros(3), Q_READY, np.zeros(10)]),
                        (tick.get_mode_input_port(), [1.0]),
                        (tick.get_ee_pose_desired_input_port(), [0.5, 0.0, 0.6, 0.0, 1.0, 0.0, 0.0]),
                        (tick.get_ee_twist_desired_input_port(), np.zeros(6)),
                        (tick.get_stiffness_desired_input_port(), stiffness_matrix(500.0, 30.0).ravel())):
        port.FixValue(context, value)
    context.get_mutable_discrete_state(0).get_mutable_value()[_RESIDUAL] = 100.0  # beyond every threshold
    context.SetTime(0.0103333)
    tick.get_base_virtual_torque_output_port().Eval(context)
    context.SetTime(0.011)
    status = tick.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).value()[_STATUS]
    assert status[0] == 1.0 and status[2] == 0.011

"""The synthetic operator in closed loop with the human interface and a kinematic stand-in for the
robot: an admittance-driven base that moves exactly as commanded, and an end-effector that follows
the motion planner's target with a first-order lag."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ConstantVectorSource, LogVectorOutput

from moca_drake.human.cop_estimator import CopEstimator
from moca_drake.human.emg import EmgConfig, EmgProcessor, mvc_from_recording
from moca_drake.human.mode_switch import ModeSwitch, Phase
from moca_drake.human.motion_planner import MotionPlanner
from moca_drake.human.sesc import IdentifySesc
from moca_drake.human.operator_tasks import CloseHand, DriveTo, EnterManipulation, ExitManipulation, ReachPose, Wait
from moca_drake.human.operator_tasks import OperatorConfig
from moca_drake.human.synthetic_operator import SyntheticOperator
from moca_drake.human.tele_impedance import TeleImpedance, TeleImpedanceConfig
from moca_drake.human.virtual_torques import VirtualTorques
from moca_drake.robot.admittance import Admittance, AdmittanceConfig, TorqueFrame


class KinematicRobot(LeafSystem):
    """Base pose integrated from the admittance's world-frame velocity; EE = target lagged (τ)."""

    def __init__(self, ee0, tau=0.15, h=1e-3):
        super().__init__()
        self._v = self.DeclareVectorInputPort("base_velocity", 3)
        self._target = self.DeclareVectorInputPort("ee_target", 7)
        self._s = self.DeclareDiscreteState(np.concatenate([[0.0, 0.0, 0.0], ee0]))
        self._a = h / tau
        self._h = h
        self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self._update)
        self.DeclareVectorOutputPort("base_pose", 3, lambda c, o: o.SetFromVector(c.get_discrete_state(self._s).value()[:3]))
        self.DeclareVectorOutputPort("ee_pose", 7, lambda c, o: o.SetFromVector(c.get_discrete_state(self._s).value()[3:]))

    def _update(self, context, ds):
        s = ds.get_mutable_value(self._s)
        s[:3] += self._h * self._v.Eval(context)
        target = self._target.Eval(context)
        if np.all(np.isfinite(target)):
            s[3:6] += self._a * (target[:3] - s[3:6])
            s[6:] = target[3:]


EE0 = np.array([0.6, 0.0, 0.9, 0.0, 1.0, 0.0, 0.0])  # pointing down


def build(tasks, seed=0, delay=0.2):
    builder = DiagramBuilder()
    operator = builder.AddSystem(SyntheticOperator(tasks, OperatorConfig(seed=seed, reaction_delay=delay)))
    sesc = IdentifySesc(*operator.calibration_data(), prior=operator.nominal_body)
    cop = builder.AddSystem(CopEstimator(sesc, operator.body))
    vt = builder.AddSystem(VirtualTorques())
    admittance = builder.AddSystem(Admittance(AdmittanceConfig(virtual_torque_frame=TorqueFrame.kBase)))
    robot = builder.AddSystem(KinematicRobot(EE0))
    switch = builder.AddSystem(ModeSwitch())
    planner = builder.AddSystem(MotionPlanner())
    zero = builder.AddSystem(ConstantVectorSource(np.zeros(3)))
    poses = operator.GetOutputPort("segment_poses")
    for dst in (cop.get_segment_poses_input_port(), switch.get_segment_poses_input_port(),
                planner.get_segment_poses_input_port()):
        builder.Connect(poses, dst)
    builder.Connect(cop.GetOutputPort("cop_displacement"), vt.get_cop_displacement_input_port())
    builder.Connect(vt.get_virtual_torque_output_port(), admittance.get_virtual_torque_input_port())
    builder.Connect(zero.get_output_port(), admittance.get_external_torque_input_port())
    # The base measured state for the admittance: (x, y, ψ) and zero velocity columns.
    from pydrake.systems.primitives import Multiplexer

    mux = builder.AddSystem(Multiplexer([3, 3]))
    builder.Connect(robot.GetOutputPort("base_pose"), mux.get_input_port(0))
    builder.Connect(zero.get_output_port(), mux.get_input_port(1))
    builder.Connect(mux.get_output_port(), admittance.get_base_state_measured_input_port())
    builder.Connect(admittance.get_base_velocity_desired_output_port(), robot.GetInputPort("base_velocity"))
    builder.Connect(switch.GetOutputPort("phase"), planner.get_phase_input_port())
    builder.Connect(robot.GetOutputPort("ee_pose"), planner.get_ee_pose_measured_input_port())
    builder.Connect(robot.GetOutputPort("base_pose"), planner.get_base_pose_measured_input_port())
    builder.Connect(planner.GetOutputPort("ee_pose_desired"), robot.GetInputPort("ee_target"))
    builder.Connect(robot.GetOutputPort("base_pose"), operator.GetInputPort("base_pose_observed"))
    builder.Connect(robot.GetOutputPort("ee_pose"), operator.GetInputPort("ee_pose_observed"))
    builder.Connect(switch.GetOutputPort("phase"), operator.GetInputPort("phase_observed"))
    phase_log = LogVectorOutput(switch.GetOutputPort("phase"), builder, 0.05)
    base_log = LogVectorOutput(robot.GetOutputPort("base_pose"), builder, 0.05)
    diagram = builder.Build()
    return diagram, operator, robot, phase_log, base_log


def test_leaning_drives_the_base_to_the_goal():
    diagram, operator, robot, _, base_log = build([DriveTo(1.2, 0.4, tolerance=0.08), Wait(2.0)])
    sim = Simulator(diagram)
    sim.AdvanceTo(30.0)
    ctx = sim.get_context()
    log = operator.task_log(operator.GetMyContextFromRoot(ctx))
    assert log[0][1] == "DriveTo" and log[0][4], log
    base = robot.GetOutputPort("base_pose").Eval(robot.GetMyContextFromRoot(ctx))
    assert np.hypot(base[0] - 1.2, base[1] - 0.4) < 0.12  # the tolerance plus the coast after upright
    # It stopped there: the operator stood up straight and the CoP went back into the dead-zone.
    data = base_log.FindLog(ctx).data()
    assert np.linalg.norm(data[:2, -1] - data[:2, -10]) < 0.01


def test_gestures_switch_modes_and_the_hand_brings_the_end_effector_to_a_goal():
    goal = EE0[:3] + [0.10, -0.15, 0.05]
    tasks = [EnterManipulation(), ReachPose(tuple(goal), tolerance=0.01), CloseHand(), ExitManipulation(), Wait(1.0)]
    diagram, operator, robot, phase_log, _ = build(tasks)
    sim = Simulator(diagram)
    sim.AdvanceTo(25.0)
    ctx = sim.get_context()
    log = operator.task_log(operator.GetMyContextFromRoot(ctx))
    assert [entry[1] for entry in log] == ["EnterManipulation", "ReachPose", "CloseHand", "ExitManipulation", "Wait"]
    assert all(entry[4] for entry in log), log
    phases = phase_log.FindLog(ctx).data()[0]
    changes = [int(p) for i, p in enumerate(phases) if i == 0 or p != phases[i - 1]]
    assert changes == [Phase.kLocomotion, Phase.kManipulation, Phase.kSwitchingBack, Phase.kLocomotion]
    closure = operator.GetOutputPort("hand_closure_commanded").Eval(operator.GetMyContextFromRoot(ctx))[0]
    assert closure == 1.0
    # The end-effector reached the goal (within the task's tolerance) before the operator let go.
    reach = log[1]
    assert reach[3] - reach[2] < 15.0


def test_deterministic_for_a_seed_and_different_across_seeds():
    def run(seed):
        diagram, operator, *_ = build([DriveTo(0.8, 0.0)], seed=seed)
        sim = Simulator(diagram)
        sim.AdvanceTo(3.0)
        return operator.GetOutputPort("segment_poses").Eval(operator.GetMyContextFromRoot(sim.get_context())).copy()

    a, b, c = run(1), run(1), run(2)
    np.testing.assert_array_equal(a, b)
    assert np.abs(a - c).max() > 1e-4


def test_emg_follows_co_contraction_and_matches_the_mvc_calibration():
    operator = SyntheticOperator([EnterManipulation()], OperatorConfig(seed=3))
    processor = EmgProcessor(EmgConfig())
    mvc = mvc_from_recording(processor, operator.mvc_recording(), percentile=50.0)
    tele = TeleImpedance(operator.body, TeleImpedanceConfig(emg=EmgConfig(mvc=list(mvc))))
    # Tonic activation only (no task co-contraction): a_cc about the tonic triceps level.
    sim = Simulator(operator)
    ctx = sim.get_mutable_context()
    for port, v in (("base_pose_observed", np.zeros(3)), ("ee_pose_observed", EE0), ("phase_observed", [0.0])):
        operator.GetInputPort(port).FixValue(ctx, v)
    tctx = tele.CreateDefaultContext()
    for k in range(240):
        sim.AdvanceTo((k + 1) / 80.0)
        tele.get_segment_poses_input_port().FixValue(tctx, operator.GetOutputPort("segment_poses").Eval(ctx))
        tele.get_emg_input_port().FixValue(tctx, operator.GetOutputPort("emg").Eval(ctx))
        tctx.SetTime(ctx.get_time())
        tctx.SetDiscreteState(tele.EvalUniquePeriodicDiscreteUpdate(tctx).value())
    a_cc = tele.GetOutputPort("co_contraction").Eval(tctx)[0]
    assert a_cc == pytest.approx(OperatorConfig().tonic_activation[1], abs=0.02)


def test_body_is_consistent_with_the_body_model():
    """The poses come from the body model's forward kinematics: segment lengths are the model's."""
    from moca_drake.human.body_model import INDEX
    from moca_drake.human.human_signal import unpack_poses

    operator = SyntheticOperator([Wait(1.0)], OperatorConfig(seed=4))
    ctx = operator.CreateDefaultContext()
    p, R = unpack_poses(operator.GetOutputPort("segment_poses").Eval(ctx))
    for child, parent in (("RightForeArm", "RightUpperArm"), ("LeftLowerLeg", "LeftUpperLeg")):
        i, j = INDEX[child], INDEX[parent]
        np.testing.assert_allclose(np.linalg.norm(p[i] - p[j]), np.linalg.norm(operator.body.offsets[i]), atol=1e-9)
    feet_z = p[[INDEX["RightFoot"], INDEX["LeftFoot"]], 2]
    assert np.all(feet_z > 0.0)


def test_unknown_task_is_rejected():
    with pytest.raises(TypeError, match="unknown task"):
        SyntheticOperator(["fly"])


def test_tasks_from_a_scenario_list():
    from moca_drake.human.operator_tasks import MakeTasks

    tasks = MakeTasks([{"DriveTo": {"x": 2.0, "y": 0.5}}, {"EnterManipulation": {}},
                       {"ReachPose": {"position": [1.0, 0.0, 0.9], "co_contraction": 0.3}}, {"CloseHand": None}])
    assert isinstance(tasks[0], DriveTo) and tasks[0].x == 2.0
    assert tasks[2].co_contraction == 0.3
    with pytest.raises(ValueError, match=r"tasks\[1\]: unknown task 'Fly'"):
        MakeTasks([{"Wait": {}}, {"Fly": {}}])
    with pytest.raises(ValueError, match=r"tasks\[0\] \(DriveTo\)"):
        MakeTasks([{"DriveTo": {"x": 1.0, "z": 2.0}}])


@pytest.mark.parametrize("follows", [True, False])
def test_follow_path_waits_for_a_lagging_robot(follows):
    """The person sweeps the target along the path while the end-effector follows; if it does not
    (a jammed door), they wait and the task times out instead of running the target away."""
    from moca_drake.human.operator_tasks import FollowPath

    path = (tuple(EE0[:3]), tuple(EE0[:3] + [0.0, -0.10, 0.0]), tuple(EE0[:3] + [-0.05, -0.15, 0.0]))
    tasks = [EnterManipulation(), ReachPose(path[0], tolerance=0.01), FollowPath(path, speed=0.05, timeout=8.0),
             Wait(0.5)]
    diagram, operator, robot, _, _ = build(tasks)
    sim = Simulator(diagram)
    if not follows:
        index = operator.GetOutputPort("task_index")
        while index.Eval(operator.GetMyContextFromRoot(sim.get_context()))[0] < 2:  # until the path starts
            sim.AdvanceTo(sim.get_context().get_time() + 0.1)
        robot._a = 0.0  # from now on the end-effector does not move (a jammed door)
    sim.AdvanceTo(20.0)
    log = operator.task_log(operator.GetMyContextFromRoot(sim.get_context()))
    follow = [entry for entry in log if entry[1] == "FollowPath"][0]
    assert follow[4] == follows
    ee = robot.GetOutputPort("ee_pose").Eval(robot.GetMyContextFromRoot(sim.get_context()))
    if follows:
        np.testing.assert_allclose(ee[:3], path[-1], atol=0.02)

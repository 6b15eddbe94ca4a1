"""Per-tick wall time of the robot side, and of a Drake C++ controller on the same plant.

``robot_side_*``: everything robot-side that runs per 1 ms tick, as one figure: ``AddRobotSide``
exactly as the loop (moca_drake.teleoperation.MakeTeleoperationDiagram) adds it (the 1 kHz
systems in one RobotTick: the controller plant's terms, both impedance controllers, the one of the
mode active and the other idle, the torque-rate limiter, the observer, the reflex, the TCP pose;
the admittance at 300 Hz, the mode's switches and the frame changes of the human side's signals;
``robot_side_*_systems``: the same with one system per component, ``*_fused_over_systems`` the
ratio) and the base's velocity interface and
servo of AddMocaPlant, stepped by a Simulator; the measured state comes from a C++
TrajectorySource that moves every tick (so nothing is served from a cache), the human side's
signals (held between its 80 Hz frames in the loop) are fixed inputs, and C++ zero-order holds
sample the arm torque and the base actuation every tick, as the plant's step does. Per mode:
Locomotion (arm controller active) and Manipulation (whole-body controller, with a moving target,
which adds μ ẋ_d). ``drake_idc_loop``: Drake's C++ InverseDynamicsController on the same 10-DoF
controller plant in the same harness, for scale (the ratio).

``compiled_tick_moving_target_*``: the whole-body controller's compiled tick (the kernel alone,
hot) on the arguments of a Manipulation tick of that harness, holding its dynamics terms and
recomputing them (once every ``dynamics_update_ticks``).

The other figures time one system alone, inputs fixed. The impedance controllers alone have no
ControllerModel to read, so each computes the model terms from its own model (the compiled
chain) and then runs the same compiled tick as in the loop (robot_side_* times the loop's). Each system is built alone with its inputs fixed; every tick the measured state changes a little (so
nothing is served from Drake's caches) and the system's periodic update is evaluated and applied to
its state, as the Simulator does (for the C++ controller, its output is evaluated). Prints one JSON object with the median and p99 per tick in µs:

- whole_body: WholeBodyImpedanceController (Eq. 6-15), with ẋ_d = 0 and with ẋ_d ≠ 0 (which adds
  the μ ẋ_d feed-forward: C u and J̇ u);
- decoupled: the same controller on the arm alone;
- arm: ArmImpedanceController (Locomotion);
- admittance (300 Hz), observer (momentum observer), base_interface (base velocity interface);
- drake_inverse_dynamics_controller: pydrake's C++ InverseDynamicsController (joint-space PID +
  inverse dynamics) on the same 10-DoF controller plant, evaluated the same way, for scale.
"""

import argparse
import json
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamicsController
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import (
    ConstantVectorSource, MatrixGain, Multiplexer, Saturation, TrajectorySource, ZeroOrderHold,
)
from pydrake.trajectories import PiecewisePolynomial

from moca_drake.plant.models import Q_READY
from moca_drake.plant.servos import BaseGains
from moca_drake.plant.controller_plant import MakeMocaControllerPlant
from moca_drake.robot.robot_model import RobotModel
from moca_drake.robot import robot_tick
from moca_drake.robot.impedance_law import _FAULT
from moca_drake.robot.robot_side import AddRobotSide
from moca_drake.teleoperation import TeleoperationConfig
from moca_drake.robot.admittance import Admittance
from moca_drake.robot.arm_impedance import ArmImpedanceController
from moca_drake.robot.collision_reflex import CollisionReflexConfig
from moca_drake.plant.base_velocity_interface import BaseVelocityInterface
from moca_drake.robot.cartesian_impedance_base import pose_vector
from moca_drake.robot.external_torque_observer import ExternalTorqueObserver
from moca_drake.robot.impedance import stiffness_matrix
from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceConfig, WholeBodyImpedanceController

Q = np.concatenate([[0.4, -0.3, 0.6], Q_READY + [0.1, 0.2, -0.1, 0.2, 0.1, -0.2, 0.1]])
V = np.array([0.05, -0.04, 0.1, 0.2, -0.1, 0.15, 0.1, -0.2, 0.1, 0.05])
ROBOT_SIDE_GOAL_US = 150.0  # everything robot-side per 1 ms tick (issue: keep up with a live operator)


def _stats(samples) -> dict:
    samples = np.asarray(samples) * 1e6
    return {"median_us": round(float(np.median(samples)), 1), "p99_us": round(float(np.percentile(samples, 99)), 1)}


def _time_updates(system, context, state_port, x0, ticks: int, warmup: int = 1000) -> dict:
    samples = []
    for k in range(warmup + ticks):
        x = x0.copy()
        x[3 % x.size] += 1e-6 * (k % 11)  # a new measurement every tick
        state_port.FixValue(context, x)
        start = time.perf_counter()
        # Applied, as the Simulator does: the controllers hold some terms from tick to tick.
        context.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(context))
        samples.append(time.perf_counter() - start)
    return _stats(samples[warmup:])  # the first ticks warm caches and the CPU's clock up


def impedance(system, twist: float, ticks: int) -> dict:
    context = system.CreateDefaultContext()
    x0 = np.concatenate([Q, V])
    system.get_robot_state_input_port().FixValue(context, x0)
    system.model.SetState(Q, V)
    arm = isinstance(system, ArmImpedanceController)
    X = system.model.EndEffectorPoseInArmBase() if arm else system.model.EndEffectorPose()
    system.get_ee_pose_desired_input_port().FixValue(context, pose_vector(X))
    system.get_ee_twist_desired_input_port().FixValue(context, np.full(6, twist))
    system.get_ee_acceleration_desired_input_port().FixValue(context, np.zeros(6))
    system.get_stiffness_desired_input_port().FixValue(context, stiffness_matrix(800.0, 40.0).ravel())
    system.get_posture_desired_input_port().FixValue(context, Q[3:] if arm else Q)
    return _time_updates(system, context, system.get_robot_state_input_port(), x0, ticks)


def admittance(ticks: int) -> dict:
    system = Admittance()
    context = system.CreateDefaultContext()
    system.get_virtual_torque_input_port().FixValue(context, [10.0, -5.0, 1.0])
    system.get_external_torque_input_port().FixValue(context, [1.0, 0.0, 0.0])
    return _time_updates(system, context, system.get_base_state_measured_input_port(), np.zeros(6), ticks)


def base_interface(ticks: int) -> dict:
    system = BaseVelocityInterface()
    context = system.CreateDefaultContext()
    system.get_base_velocity_commanded_input_port().FixValue(context, [0.3, 0.1, 0.2])
    return _time_updates(system, context, system.get_base_state_measured_input_port(), np.zeros(6), ticks)


def observer(ticks: int) -> dict:
    system = ExternalTorqueObserver()
    context = system.CreateDefaultContext()
    system.get_arm_torque_measured_input_port().FixValue(context, np.full(7, 1.0))
    return _time_updates(system, context, system.get_robot_state_input_port(), np.concatenate([Q, V]), ticks)


def drake_inverse_dynamics(ticks: int) -> dict:
    plant = MakeMocaControllerPlant().plant
    n = plant.num_positions()
    controller = InverseDynamicsController(plant, kp=np.full(n, 100.0), ki=np.zeros(n), kd=np.full(n, 20.0),
                                           has_reference_acceleration=False)
    context = controller.CreateDefaultContext()
    controller.get_input_port_desired_state().FixValue(context, np.concatenate([Q, np.zeros(n)]))
    port = controller.get_input_port_estimated_state()
    output = controller.get_output_port_control()
    x0 = np.concatenate([Q, V])
    samples = []
    for k in range(ticks):
        x = x0.copy()
        x[3] += 1e-6 * (k % 11)
        port.FixValue(context, x)
        start = time.perf_counter()
        output.Eval(context)
        samples.append(time.perf_counter() - start)
    return _stats(samples)


def _moving_state_source(builder):
    """A C++ source of robot states (q, v) that change every tick (a slow sweep about Q, V), sampled
    every 1 ms as the plant's discrete state is (between ticks, at the 300 Hz admittance's events,
    the measured state is the last tick's, so nothing robot-side is recomputed there)."""
    times = np.linspace(0.0, 20.0, 81)
    states = np.array([np.concatenate([Q + 0.05 * np.sin(0.7 * t + np.arange(10)), V * np.cos(0.3 * t)])
                       for t in times]).T
    sweep = builder.AddSystem(TrajectorySource(PiecewisePolynomial.FirstOrderHold(times, states)))
    sample = builder.AddSystem(ZeroOrderHold(1e-3, states.shape[0]))
    builder.Connect(sweep.get_output_port(), sample.get_input_port())
    return sample


def _time_loop(diagram, ticks: int, warmup: int = 500, chunk: int = 50, fixed=None, check=None) -> dict:
    """The median and p99 wall time per tick over ``chunk``-tick AdvanceTo calls; ``check(diagram,
    context)``, if given, runs after the timed ticks (to confirm what they ran)."""
    simulator = Simulator(diagram)
    for name, value in (fixed or {}).items():
        diagram.GetInputPort(name).FixValue(simulator.get_mutable_context(), value)
    simulator.Initialize()
    simulator.AdvanceTo(warmup * 1e-3)
    samples = []
    t = simulator.get_context().get_time()
    for _ in range(max(1, ticks // chunk)):
        start = time.perf_counter()
        t += chunk * 1e-3
        simulator.AdvanceTo(t)
        samples.append((time.perf_counter() - start) / chunk)
    if check is not None:
        check(diagram, simulator.get_context())
    return _stats(samples)


def robot_side(manipulation: bool, ticks: int, robot_tick: str = "fused") -> dict:
    """The robot side of the loop per 1 ms tick (see the module docstring): AddRobotSide, as
    MakeTeleoperationDiagram adds it, on a moving measured state, with the base's velocity
    interface and servo of AddMocaPlant and the samples the plant's step takes."""
    diagram, fixed = robot_side_diagram(manipulation, robot_tick)
    return _time_loop(diagram, ticks, fixed=fixed, check=_check_control_law)


def _check_control_law(diagram, context) -> None:
    """Raises unless the timed ticks ran the mode's control law: the reflex never tripped and the
    active controller reports no fault (a stopped or faulted controller computes only its safe
    command, which is cheaper than the law)."""
    fused = diagram.HasSubsystemNamed("robot_tick")
    reflex = diagram.GetSubsystemByName("robot_tick" if fused else "collision_reflex")
    status = reflex.get_status_output_port().Eval(reflex.GetMyContextFromRoot(context))
    if status[0] != 0.0:
        raise RuntimeError(f"controller_tick: the harness's collision reflex tripped at t = {status[2]:.3f} s "
                           f"(joint {status[1]:.0f}); the ticks timed would be the safe command, not the law.")
    if fused:  # each controller's fault flag in the tick's memory
        memory = reflex.GetMyContextFromRoot(context).get_discrete_state(0).value()
        faults = {"whole_body_impedance": memory[robot_tick._WB][_FAULT], "arm_impedance": memory[robot_tick._ARM][_FAULT]}
    else:
        faults = {name: diagram.GetSubsystemByName(name).get_fault_output_port().Eval(
            diagram.GetSubsystemByName(name).GetMyContextFromRoot(context))[0]
            for name in ("arm_impedance", "whole_body_impedance")}
    for name, fault in faults.items():
        if fault != 0.0:
            raise RuntimeError(f"controller_tick: {name} reports a fault; the ticks timed are not its law.")


def robot_side_diagram(manipulation: bool, robot_tick: str = "fused"):
    """robot_side's harness: (diagram, {exported input: its fixed value}); ``robot_tick`` as
    TeleoperationConfig.robot_tick (the fused tick, or one system per component)."""
    builder = DiagramBuilder()
    state = _moving_state_source(builder)
    select_base = np.zeros((6, 20))
    select_base[:3, :3] = np.eye(3)
    select_base[3:, 10:13] = np.eye(3)
    base_state = builder.AddSystem(MatrixGain(select_base))
    builder.Connect(state.get_output_port(), base_state.get_input_port())
    config = TeleoperationConfig(robot_tick=robot_tick)
    # The measured state is a sweep, not the plant's response to the command, so the observer's
    # residual (τ̂_ext) is the command's difference from the sweep's torques: tens of N m in
    # Manipulation, where libfranka's thresholds trip the reflex and both controllers would command
    # only their safe torque. Thresholds that cannot trip keep the reflex's tick in the timing
    # and the controllers on their laws (_check_control_law holds the run to that).
    config.reflex = CollisionReflexConfig(joint_torque_thresholds=[1e9] * 7)
    side = AddRobotSide(builder, config, state.get_output_port(), base_state.get_output_port(),
                        RobotModel().arm_effort_limits)
    systems = side.systems
    to_world = systems["base_to_world"]
    model = RobotModel()
    model.SetState(Q, V)
    # The human side's signals and the mode, fixed on exported inputs: in the loop they are the
    # 80 Hz human interface's state (the lean's virtual torque, the operator's stiffness, the
    # planner's target, moving in Manipulation, which adds μ ẋ_d) and the mode switch's, which do
    # not change between frames (a ConstantVectorSource's output would count as changing every tick).
    fixed = {"mode": [1.0 if manipulation else 0.0]}
    for name, port, value in (
            ("planar_in_base", to_world.GetInputPort("planar_in_base"), [20.0, 5.0, 0.0]),
            ("stiffness_in_base", to_world.GetInputPort("stiffness_in_base"), stiffness_matrix(800.0, 30.0).ravel()),
            ("stiffness_frame_yaw", to_world.GetInputPort("stiffness_frame_yaw"), [0.0]),
            ("ee_pose_desired", side.ee_pose_desired, pose_vector(model.EndEffectorPose())),
            ("ee_twist_desired", side.ee_twist_desired, np.full(6, 0.05 if manipulation else 0.0)),
            ("mode", side.mode, None)):
        builder.ExportInput(port, name)
        if value is not None:
            fixed[name] = np.asarray(value, float)
    # The base's velocity interface and servo of AddMocaPlant, and the samples the plant's step takes.
    base = builder.AddSystem(BaseVelocityInterface())
    builder.Connect(systems["admittance"].get_base_velocity_commanded_output_port(),
                    base.get_base_velocity_commanded_input_port())
    builder.Connect(base_state.get_output_port(), base.get_base_state_measured_input_port())
    g = BaseGains()
    kp, kd = np.array([g.kp_xy, g.kp_xy, g.kp_yaw]), np.array([g.kd_xy, g.kd_xy, g.kd_yaw])
    stack = builder.AddSystem(Multiplexer([6, 6]))
    pd = builder.AddSystem(MatrixGain(np.hstack([np.diag(kp), np.diag(kd), -np.diag(kp), -np.diag(kd)])))
    effort = builder.AddSystem(Saturation(-np.array([700.0, 700.0, 250.0]), np.array([700.0, 700.0, 250.0])))
    builder.Connect(base.get_base_desired_state_output_port(), stack.get_input_port(0))
    builder.Connect(base_state.get_output_port(), stack.get_input_port(1))
    builder.Connect(stack.get_output_port(), pd.get_input_port())
    builder.Connect(pd.get_output_port(), effort.get_input_port())
    for port, n in ((side.arm_torque, 7), (effort.get_output_port(), 3)):
        hold = builder.AddSystem(ZeroOrderHold(1e-3, n))
        builder.Connect(port, hold.get_input_port())
    return builder.Build(), fixed


def compiled_tick(ticks: int) -> dict:
    """The whole-body controller's compiled tick alone (the kernel, hot, no port reads), with the
    moving target of robot_side's Manipulation: on a tick that holds the dynamics terms and on one
    that recomputes them (every dynamics_update_ticks-th). Its arguments are those of a tick of the
    harness, taken as the controller passes them."""
    import moca_drake.robot.cartesian_impedance_base as base
    from moca_drake.robot.impedance_law import _TICK

    taken = {}
    kernel = base._compiled_tick_refs

    def take(*args):
        if args[4][0] < 0.5 and not args[5]:  # the active controller's, not stopped
            taken["args"] = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
        return kernel(*args)

    base._compiled_tick_refs = take
    try:
        diagram, fixed = robot_side_diagram(True, "systems")  # the kernel called from Python, to take its arguments
        simulator = Simulator(diagram)
        for name, value in fixed.items():
            diagram.GetInputPort(name).FixValue(simulator.get_mutable_context(), value)
        simulator.Initialize()
        simulator.AdvanceTo(0.05)
    finally:
        base._compiled_tick_refs = kernel
    args = taken["args"]
    result = {}
    for name, tick in (("held", 1.0), ("refresh", 0.0)):
        args[2][_TICK] = tick
        for _ in range(200):
            kernel(*args)
        start = time.perf_counter()
        for _ in range(ticks):
            kernel(*args)
        result[name] = round((time.perf_counter() - start) / ticks * 1e6, 2)
    return result


def drake_idc_loop(ticks: int) -> dict:
    """Drake's C++ InverseDynamicsController in the robot_side harness."""
    builder = DiagramBuilder()
    state = _moving_state_source(builder)
    plant = MakeMocaControllerPlant().plant
    n = plant.num_positions()
    controller = builder.AddSystem(InverseDynamicsController(
        plant, kp=np.full(n, 100.0), ki=np.zeros(n), kd=np.full(n, 20.0), has_reference_acceleration=False))
    desired = builder.AddSystem(ConstantVectorSource(np.concatenate([Q, np.zeros(n)])))
    builder.Connect(state.get_output_port(), controller.get_input_port_estimated_state())
    builder.Connect(desired.get_output_port(), controller.get_input_port_desired_state())
    hold = builder.AddSystem(ZeroOrderHold(1e-3, n))
    builder.Connect(controller.get_output_port_control(), hold.get_input_port())
    return _time_loop(builder.Build(), ticks)


ROUNDS = 5


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ticks", type=int, default=5000)
    args = parser.parse_args()
    n = args.ticks
    result = {"benchmark": "controller_tick", "ticks": n}
    # The whole robot side per tick, and Drake's C++ controller in the same harness, in turns.
    # robot_side_*: the loop's (the 1 kHz systems fused, moca_drake.robot.robot_tick);
    # robot_side_*_systems: the same robot side as one system per component.
    loops = {"robot_side_locomotion": [], "robot_side_manipulation": [], "robot_side_locomotion_systems": [],
             "robot_side_manipulation_systems": [], "drake_idc_loop": []}
    for _ in range(ROUNDS):  # in turns: the machine's speed drifts between seconds
        for build, suffix in (("fused", ""), ("systems", "_systems")):
            loops[f"robot_side_locomotion{suffix}"].append(robot_side(False, n // ROUNDS, build))
            loops[f"robot_side_manipulation{suffix}"].append(robot_side(True, n // ROUNDS, build))
        loops["drake_idc_loop"].append(drake_idc_loop(n // ROUNDS))
    for name, runs in loops.items():
        result[f"{name}_us_median"] = round(float(np.median([r["median_us"] for r in runs])), 1)
    result["robot_side_goal_us"] = ROBOT_SIDE_GOAL_US
    result["robot_side_goal_met"] = max(result["robot_side_locomotion_us_median"],
                                        result["robot_side_manipulation_us_median"]) <= ROBOT_SIDE_GOAL_US
    for mode in ("locomotion", "manipulation"):
        result[f"robot_side_{mode}_over_drake_idc"] = round(
            result[f"robot_side_{mode}_us_median"] / result["drake_idc_loop_us_median"], 1)
        result[f"robot_side_{mode}_fused_over_systems"] = round(
            result[f"robot_side_{mode}_us_median"] / result[f"robot_side_{mode}_systems_us_median"], 3)
    tick = compiled_tick(4 * n)
    result["compiled_tick_moving_target_held_us"] = tick["held"]
    result["compiled_tick_moving_target_refresh_us"] = tick["refresh"]
    wb = WholeBodyImpedanceController()
    for name, value in (("whole_body", impedance(wb, 0.0, n)), ("whole_body_moving_target", impedance(wb, 0.05, n)),
                        ("decoupled", impedance(WholeBodyImpedanceController(WholeBodyImpedanceConfig(coupled=False)), 0.0, n)),
                        ("arm", impedance(ArmImpedanceController(), 0.0, n)),
                        ("admittance", admittance(n)), ("observer", observer(n)),
                        ("base_interface", base_interface(n)),
                        ("drake_inverse_dynamics_controller", drake_inverse_dynamics(n))):
        result[f"{name}_us_median"] = value["median_us"]
        result[f"{name}_us_p99"] = value["p99_us"]
    result["whole_body_over_drake_cpp"] = round(result["whole_body_us_median"]
                                                / result["drake_inverse_dynamics_controller_us_median"], 1)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

"""Per-tick wall time of the robot-side systems, and of a Drake C++ controller on the same plant.

Each system is built alone with its inputs fixed; every tick the measured state changes a little (so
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
from pydrake.systems.controllers import InverseDynamicsController

from moca_drake.plant import Q_READY, MakeMocaControllerPlant
from moca_drake.robot.admittance import Admittance
from moca_drake.robot.arm_impedance import ArmImpedanceController
from moca_drake.robot.base_velocity_interface import BaseVelocityInterface
from moca_drake.robot.cartesian_impedance_base import pose_vector
from moca_drake.robot.external_torque_observer import ExternalTorqueObserver
from moca_drake.robot.impedance import stiffness_matrix
from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceConfig, WholeBodyImpedanceController

Q = np.concatenate([[0.4, -0.3, 0.6], Q_READY + [0.1, 0.2, -0.1, 0.2, 0.1, -0.2, 0.1]])
V = np.array([0.05, -0.04, 0.1, 0.2, -0.1, 0.15, 0.1, -0.2, 0.1, 0.05])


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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--ticks", type=int, default=5000)
    args = parser.parse_args()
    n = args.ticks
    result = {"benchmark": "controller_tick", "ticks": n}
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

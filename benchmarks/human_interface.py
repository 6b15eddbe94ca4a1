"""Per-frame cost of the human interface: the synthetic operator, CoP estimation (SESC +
dead-zone), virtual torques, tele-impedance (with 13 EMG samples per frame), the mode switch and the
motion planner.
``motion_planner_numpy_reference``: the planner's frame in numpy (PlanReference, what the system ran
before its frame was compiled, equal to the bit), timed on the same frames outside a Context;
``motion_planner_compiled_over_numpy`` the ratio.

Each interface system is built alone with a moving posture fixed on its input every frame; its
periodic update is timed. The synthetic operator runs in a Simulator of its own with the robot it
watches fixed, in two regimes: leaning to drive the base (a DriveTo task) and reaching with the arm
(a ReachPose task, which adds the human arm's IK). Prints one JSON object: per system, median and
p99 in µs per frame, and the total per frame (interface plus the costlier operator regime).
Target: the whole human interface, operator included, under 1 ms per 80 Hz frame.
"""

import argparse
import json
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from scipy.spatial.transform import Rotation

from moca_drake.human.body_model import ForwardKinematics, MakeBodyModel
from moca_drake.human.cop_estimator import CopEstimator
from moca_drake.human.human_signal import pack_poses
from moca_drake.human.mode_switch import ModeSwitch
from moca_drake.human.motion_planner import MotionPlanner, MotionPlannerConfig, PlanReference
from moca_drake.human.postures import RandomStaticPosture
from moca_drake.human.sesc import SescModel, sesc_from_body
from moca_drake.human.operator_tasks import DriveTo, EnterManipulation, ReachPose
from moca_drake.human.synthetic_operator import SyntheticOperator
from moca_drake.human.tele_impedance import TeleImpedance
from moca_drake.human.virtual_torques import VirtualTorques

GOAL_US = 1000.0


def operator(tasks, phase: float, frames: int) -> list:
    """Per-frame wall times (s) of the synthetic operator working on ``tasks`` while the robot it
    sees stands still (so the task never ends) and the interface shows ``phase``."""
    system = SyntheticOperator(tasks)
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    system.GetInputPort("base_pose_observed").FixValue(context, [0.0, 0.0, 0.0])
    system.GetInputPort("ee_pose_observed").FixValue(context, [0.5, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0])
    system.GetInputPort("phase_observed").FixValue(context, [phase])
    simulator.Initialize()
    samples = []
    for k in range(1, frames + 1):
        start = time.perf_counter()
        simulator.AdvanceTo(k / 80.0)
        samples.append(time.perf_counter() - start)
    return samples[20:]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=2000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    body = MakeBodyModel()
    poses = []
    for _ in range(50):
        p0, R = RandomStaticPosture(rng, body, scale=0.5)
        poses.append(pack_poses(ForwardKinematics(body, p0, R), Rotation.from_matrix(R).as_quat(scalar_first=True)))
    sesc = SescModel(d=sesc_from_body(body), calibration_rms_m=0.0, num_postures=0)
    systems = {
        "cop_estimator": CopEstimator(sesc, body),
        "virtual_torques": VirtualTorques(),
        "tele_impedance": TeleImpedance(body),
        "mode_switch": ModeSwitch(),
        "motion_planner": MotionPlanner(planner_config := MotionPlannerConfig()),
    }
    contexts = {name: s.CreateDefaultContext() for name, s in systems.items()}
    systems["virtual_torques"].get_cop_displacement_input_port().FixValue(contexts["virtual_torques"], [0.02, 0.01])
    planner, pc = systems["motion_planner"], contexts["motion_planner"]
    planner.get_phase_input_port().FixValue(pc, [1.0])
    planner.get_ee_pose_measured_input_port().FixValue(pc, [0.5, 0, 1, 1, 0, 0, 0])
    planner.get_base_pose_measured_input_port().FixValue(pc, [0, 0, 0])
    samples = {name: [] for name in systems}
    # The planner's frame as numpy computes it (PlanReference, equal to the bit to the compiled
    # frame the system runs), on the same frames: what compiling it bought, in this run.
    reference_state = contexts["motion_planner"].get_discrete_state_vector().CopyToVector()
    samples["motion_planner_numpy_reference"] = []
    emg = rng.normal(0, 0.1, (13, 2))
    for k in range(args.frames):
        x = poses[k % len(poses)]
        for name, system in systems.items():
            ctx = contexts[name]
            if name == "virtual_torques":
                system.get_cop_displacement_input_port().FixValue(ctx, [0.02 + 1e-4 * (k % 5), 0.01])
            else:
                system.GetInputPort("segment_poses").FixValue(ctx, x)
            if name == "tele_impedance":
                system.get_emg_input_port().FixValue(ctx, emg)
            start = time.perf_counter()
            ctx.SetDiscreteState(system.EvalUniquePeriodicDiscreteUpdate(ctx))
            samples[name].append(time.perf_counter() - start)
        start = time.perf_counter()
        PlanReference(reference_state, 1, x, np.array([0.5, 0, 1, 1, 0, 0, 0]), lambda: np.zeros(3), planner_config,
                      planner._alpha)
        samples["motion_planner_numpy_reference"].append(time.perf_counter() - start)
    result = {"benchmark": "human_interface", "frames": args.frames}
    interface = np.sum([np.asarray(v) for name, v in samples.items() if name in systems], axis=0)
    samples["operator_leaning"] = operator([DriveTo(x=3.0, y=0.0)], 0.0, args.frames)
    samples["operator_reaching"] = operator([EnterManipulation(), ReachPose(position=(0.9, 0.3, 1.2))], 1.0,
                                            args.frames)
    for name, v in list(samples.items()) + [("interface_total", interface)]:
        v = np.asarray(v) * 1e6
        result[f"{name}_us_median"] = round(float(np.median(v)), 1)
        result[f"{name}_us_p99"] = round(float(np.percentile(v, 99)), 1)
    result["total_us_median"] = round(result["interface_total_us_median"] + max(
        result["operator_leaning_us_median"], result["operator_reaching_us_median"]), 1)
    result["goal_us"] = GOAL_US
    result["goal_met"] = result["total_us_median"] <= GOAL_US
    result["frame_budget_us"] = 12500.0
    result["motion_planner_compiled_over_numpy"] = round(
        result["motion_planner_us_median"] / result["motion_planner_numpy_reference_us_median"], 3)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

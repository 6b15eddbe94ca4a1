"""Locomotion demo: MOCA driven through the navigation course by scripted virtual torques, as a
leaning operator's would be, with the arm holding its pose under the Locomotion-mode impedance.

The virtual torques (base frame) drive the admittance interface (Eq. 5), whose desired velocity the
base's velocity interface tracks; the arm runs the low-stiffness ArmImpedanceController holding the
TCP pose relative to the arm's base (Section IV-A). Everything reported is measured on the simulated
plant: the base's steady speeds against τ_vir/D_adm, how far the TCP strays relative to the base,
and the largest |τ|/τ_max of the arm.
"""

from dataclasses import asdict, dataclass
from pathlib import Path
import time

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from moca_drake.plant.grasp import AdvanceWithGrasp
from moca_drake.plant.models import Q_READY
from moca_drake.plant.moca_plant import AddMocaPlant
from moca_drake.robot.admittance import AdmittanceConfig, TorqueFrame
from moca_drake.robot.cartesian_impedance_base import pose_vector
from moca_drake.robot.robot_side import AddRobotControl, ArmController
from moca_drake.analysis.visualization import AddMocaVisualizer, MakeMeshcat, SaveRecordingHtml, StartRecording

#: (start time s, F_x N, F_y N, τ_z N m): virtual torques in the base frame; the last row stops.
DEFAULT_SCRIPT = (
    (0.0, 0.0, 0.0, 0.0),
    (1.0, 12.0, 0.0, 0.0),
    (5.0, 8.0, -6.0, 0.0),
    (7.0, 0.0, 0.0, 6.0),
    (9.5, 0.0, 0.0, 0.0),
)


@dataclass
class LocomotionResult:
    sim_time_s: float
    wall_time_s: float
    realtime_factor: float
    base_pose_final: list[float]
    #: Base-frame speeds at the end of each scripted segment, measured and as τ_vir / D_adm.
    segment_speeds: list[dict]
    tcp_deviation_in_arm_base_max_m: float
    max_torque_ratio: float
    faults: int
    html: str | None
    #: The script's segments, and those the run reached (a demo cut short by --duration).
    segments: int = 0
    segments_reached: int = 0

    def as_dict(self) -> dict:
        return asdict(self)


def run_locomotion(duration: float = 12.0, html: str | Path | None = None, script=DEFAULT_SCRIPT,
                   meshcat=None) -> LocomotionResult:
    """Runs the demo for ``duration`` s; writes the Meshcat HTML playback to ``html`` if given."""
    builder = DiagramBuilder()
    moca = AddMocaPlant(builder, "navigation")
    plant = moca.plant
    admittance_config = AdmittanceConfig(virtual_torque_frame=TorqueFrame.kBase)
    control = AddRobotControl(builder, moca, ArmController.kArm, admittance_config=admittance_config,
                              connect_virtual_torque=False)
    times = [row[0] for row in script]
    values = np.array([row[1:] for row in script]).T
    source = builder.AddNamedSystem("virtual_torque_script", TrajectorySource(
        PiecewisePolynomial.ZeroOrderHold(times + [max(duration, times[-1]) + 1.0], np.hstack([values, values[:, -1:]]))))
    builder.Connect(source.get_output_port(), control.admittance.get_virtual_torque_input_port())
    torque_log = LogVectorOutput(control.controller.get_arm_torque_commanded_output_port(), builder, 0.01)
    fault_log = LogVectorOutput(control.controller.get_fault_output_port(), builder, 0.01)
    state_log = LogVectorOutput(plant.get_state_output_port(), builder, 0.01)
    if html is not None and meshcat is None:
        meshcat = MakeMeshcat()
    if meshcat is not None:
        AddMocaVisualizer(builder, moca.scene_graph, meshcat)
    diagram = builder.Build()

    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    moca.grasp.Initialize(plant_context)
    moca.hand_driver.get_closure_commanded_input_port().FixValue(moca.hand_driver.GetMyMutableContextFromRoot(context), [0.0])
    controller, cc = control.controller, control.controller.GetMyMutableContextFromRoot(context)
    arm_base = plant.GetFrameByName("panda_link0")
    X_RE0 = moca.ee_frame.CalcPose(plant_context, arm_base)
    controller.get_ee_pose_desired_input_port().FixValue(cc, pose_vector(X_RE0))
    controller.get_ee_twist_desired_input_port().FixValue(cc, np.zeros(6))
    controller.get_ee_acceleration_desired_input_port().FixValue(cc, np.zeros(6))
    controller.get_stiffness_desired_input_port().FixValue(cc, controller.initial_stiffness().ravel())
    controller.get_posture_desired_input_port().FixValue(cc, Q_READY)

    if meshcat is not None and html is not None:
        StartRecording(meshcat)
    simulator.Initialize()
    start = time.perf_counter()
    AdvanceWithGrasp(simulator, duration, plant, moca.grasp, moca.sleep)
    wall = time.perf_counter() - start
    written = str(SaveRecordingHtml(meshcat, html)) if meshcat is not None and html is not None else None

    states = state_log.FindLog(context)
    t, X = states.sample_times(), states.data()
    nq = plant.num_positions()
    base_q = np.array([X[j.position_start()] for j in moca.base_joints])
    base_v = np.array([X[nq + j.velocity_start()] for j in moca.base_joints])
    D = np.asarray(admittance_config.damping)
    speeds = []
    ends = times[1:] + [duration]
    for (t0, *tau), t1 in zip(script, ends):
        if t0 >= duration:  # a demo cut short reports only the segments it reached
            break
        k = int(np.searchsorted(t, min(t1, duration) - 0.02))
        c, s = np.cos(base_q[2, k]), np.sin(base_q[2, k])
        v_M = [c * base_v[0, k] + s * base_v[1, k], -s * base_v[0, k] + c * base_v[1, k], base_v[2, k]]
        speeds.append({"t_s": round(float(t[k]), 2), "measured": [round(float(x), 4) for x in v_M],
                       "tau_over_D": [round(float(x), 4) for x in np.asarray(tau) / D]})
    probe = plant.CreateDefaultContext()
    deviation = 0.0
    for k in range(X.shape[1]):
        plant.SetPositionsAndVelocities(probe, X[:, k])
        p = moca.ee_frame.CalcPose(probe, arm_base).translation()
        deviation = max(deviation, float(np.linalg.norm(p - X_RE0.translation())))
    tau = torque_log.FindLog(context).data()
    limits = moca.arm_effort_limits()
    return LocomotionResult(
        sim_time_s=float(context.get_time()),
        wall_time_s=wall,
        realtime_factor=float(context.get_time()) / wall,
        base_pose_final=[round(float(v), 4) for v in base_q[:, -1]],
        segment_speeds=speeds,
        segments=len(script),
        segments_reached=len(speeds),
        tcp_deviation_in_arm_base_max_m=deviation,
        max_torque_ratio=float(np.max(np.abs(tau) / limits[:, None])),
        faults=int(np.sum(fault_log.FindLog(context).data() > 0)),
        html=written,
    )

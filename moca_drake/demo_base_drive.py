"""Base-drive demo: MOCA drives a short path through the navigation course while the arm holds
q_ready under joint impedance with gravity compensation.

The arm's joint PD runs inside the plant (implicit, Franka-like joint-impedance gains) with the
gravity torques of the controller plant as feed-forward; the base follows a scripted twist through
its velocity interface. Everything reported is measured on the simulated plant.
"""

from dataclasses import dataclass
from pathlib import Path
import time

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.controllers import InverseDynamics
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain, TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from moca_drake.grasp import AdvanceWithGrasp
from moca_drake.plant import Q_READY, AddMocaPlant, MakeMocaControllerPlant, MocaPlantConfig
from moca_drake.visualization import AddMocaVisualizer, MakeMeshcat, SaveRecordingHtml, StartRecording

# Franka's example joint-impedance gains (franka_ros joint_impedance_example_controller style).
ARM_KP = [600.0, 600.0, 600.0, 600.0, 250.0, 150.0, 50.0]
ARM_KD = [50.0, 50.0, 50.0, 20.0, 20.0, 20.0, 10.0]

#: (start time s, v_x m/s, v_y m/s, ω_z rad/s) in the base frame; the last row ends the drive.
DEFAULT_TWISTS = (
    (0.0, 0.5, 0.0, 0.0),
    (4.0, 0.3, -0.2, 0.0),
    (6.0, 0.0, 0.0, 0.6),
    (8.5, 0.0, 0.0, 0.0),
)


@dataclass
class BaseDriveResult:
    sim_time_s: float
    wall_time_s: float
    base_pose_final: list[float]
    base_pose_commanded_final: list[float]
    base_speed_max: float
    arm_joint_deviation_max_rad: float
    tcp_deviation_in_base_max_m: float
    html: str | None

    @property
    def realtime_factor(self) -> float:
        return self.sim_time_s / self.wall_time_s


def _commanded_pose(twists, t_final: float) -> np.ndarray:
    """Integrates the piecewise-constant base-frame twist exactly (ignores the acceleration limit)."""
    x = np.zeros(3)
    rows = list(twists) + [(t_final, 0.0, 0.0, 0.0)]
    for (t0, vx, vy, wz), (t1, *_) in zip(rows[:-1], rows[1:]):
        t1 = min(t1, t_final)
        if t1 <= t0:
            continue
        h = t1 - t0
        psi0 = x[2]
        if abs(wz) > 1e-12:
            psi1 = psi0 + wz * h
            dx = (vx * (np.sin(psi1) - np.sin(psi0)) + vy * (np.cos(psi1) - np.cos(psi0))) / wz
            dy = (-vx * (np.cos(psi1) - np.cos(psi0)) + vy * (np.sin(psi1) - np.sin(psi0))) / wz
        else:
            psi1 = psi0
            dx = (vx * np.cos(psi0) - vy * np.sin(psi0)) * h
            dy = (vx * np.sin(psi0) + vy * np.cos(psi0)) * h
        x += [dx, dy, psi1 - psi0]
    return x


def _arm_gravity_selector(controller_plant: MultibodyPlant) -> np.ndarray:
    S = np.zeros((7, controller_plant.num_velocities()))
    S[:, 3:10] = np.eye(7)
    return S


def run_base_drive(
    duration: float = 10.0,
    html: str | Path | None = None,
    twists=DEFAULT_TWISTS,
    meshcat=None,
) -> BaseDriveResult:
    """Runs the demo for ``duration`` s; writes the Meshcat HTML playback to ``html`` if given."""
    builder = DiagramBuilder()
    moca = AddMocaPlant(builder, "navigation", MocaPlantConfig(arm_pd_gains=(ARM_KP, ARM_KD)))
    plant = moca.plant
    controller = MakeMocaControllerPlant()
    gravity = builder.AddNamedSystem(
        "gravity_compensation",
        InverseDynamics(controller.plant, InverseDynamics.InverseDynamicsMode.kGravityCompensation),
    )
    builder.Connect(moca.get_robot_state_output_port(), gravity.get_input_port_estimated_state())
    arm_gravity = builder.AddNamedSystem("arm_gravity", MatrixGain(_arm_gravity_selector(controller.plant)))
    builder.Connect(gravity.get_output_port(), arm_gravity.get_input_port())
    builder.Connect(arm_gravity.get_output_port(), moca.get_arm_actuation_input_port())
    posture = builder.AddNamedSystem("arm_posture", ConstantVectorSource(np.concatenate([Q_READY, np.zeros(7)])))
    builder.Connect(posture.get_output_port(), plant.get_desired_state_input_port(moca.panda))

    times = [row[0] for row in twists]
    values = np.array([row[1:] for row in twists]).T
    twist_source = builder.AddNamedSystem(
        "twist_script", TrajectorySource(PiecewisePolynomial.ZeroOrderHold(times + [max(duration, times[-1]) + 1.0],
                                                                           np.hstack([values, values[:, -1:]])))
    )
    builder.Connect(twist_source.get_output_port(), moca.get_base_velocity_commanded_input_port())
    closure = builder.AddNamedSystem("hand_closure", ConstantVectorSource([0.0]))
    builder.Connect(closure.get_output_port(), moca.get_hand_closure_commanded_input_port())

    state_log = builder.AddNamedSystem("state_log", VectorLogSink(plant.num_multibody_states(), publish_period=0.01))
    builder.Connect(plant.get_state_output_port(), state_log.get_input_port())

    if html is not None and meshcat is None:
        meshcat = MakeMeshcat()
    if meshcat is not None:
        AddMocaVisualizer(builder, moca.scene_graph, meshcat)
    diagram = builder.Build()

    simulator = Simulator(diagram)
    context = simulator.get_mutable_context()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    moca.grasp.Initialize(plant_context)
    if meshcat is not None and html is not None:
        StartRecording(meshcat)
    simulator.Initialize()
    start = time.perf_counter()
    AdvanceWithGrasp(simulator, duration, plant, moca.grasp)
    wall = time.perf_counter() - start
    written = None
    if meshcat is not None and html is not None:
        written = str(SaveRecordingHtml(meshcat, html))

    log = state_log.FindLog(context)
    data = log.data()
    nq = plant.num_positions()
    arm_q = np.array([data[j.position_start()] for j in moca.arm_joints])
    base_v = np.array([data[nq + j.velocity_start()] for j in moca.base_joints[:2]])
    # TCP relative to the base at each logged sample.
    probe = plant.CreateDefaultContext()
    tcp_in_base = []
    base_frame = plant.GetFrameByName("base_link", moca.summit_xl)
    for k in range(data.shape[1]):
        plant.SetPositionsAndVelocities(probe, data[:, k])
        tcp_in_base.append(moca.ee_frame.CalcPose(probe, base_frame).translation())
    tcp_in_base = np.array(tcp_in_base)
    return BaseDriveResult(
        sim_time_s=float(context.get_time()),
        wall_time_s=wall,
        base_pose_final=[float(j.GetOnePosition(plant_context)) for j in moca.base_joints],
        base_pose_commanded_final=_commanded_pose(twists, duration).tolist(),
        base_speed_max=float(np.max(np.linalg.norm(base_v, axis=0))),
        arm_joint_deviation_max_rad=float(np.max(np.abs(arm_q - Q_READY[:, None]))),
        tcp_deviation_in_base_max_m=float(np.max(np.linalg.norm(tcp_in_base - tcp_in_base[0], axis=1))),
        html=written,
    )

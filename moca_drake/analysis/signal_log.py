"""The log of a teleoperation run: every signal of Fig. 2 sampled by one Drake VectorLogSink.

``AddSignalLoggers`` stacks the signals of ``SIGNALS`` (those whose system is in the diagram) and
the plant's state in a Multiplexer logged by a single VectorLogSink (one system instead of one per
signal: every system of the diagram costs the Simulator some work at every step, whether or not it
has anything to do); ``ExtractLog`` reads it after the run into ``{name: array (samples x columns)}`` plus
``t``; ``SaveLog`` writes the log as NPZ (one array per signal, its column names beside it as
``<name>.columns``) or CSV (one column per signal component, named ``<signal>.<column>``).

The signals, their columns and units (frames: W world, B robot base, S operator's shoulder):

"""

from dataclasses import dataclass
import csv
import json
from pathlib import Path

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import LogVectorOutput, Multiplexer

from moca_drake.plant.models import ROBOT_INSTANCES

_POSE = ("x", "y", "z", "qw", "qx", "qy", "qz")
_WRENCH = ("fx", "fy", "fz", "tx", "ty", "tz")
_K = tuple(f"k{r}{c}" for r in range(6) for c in range(6))


@dataclass(frozen=True)
class Signal:
    system: str | tuple  # the diagram's system name (or names, the first present taken)
    port: str | tuple  # its output port (or names, the first the system has taken)
    columns: tuple
    description: str


SIGNALS = {
    "mode": Signal(("mode_switch", "gamepad"), "mode", ("mode",), "0 Locomotion, 1 Manipulation"),
    "phase": Signal(("mode_switch", "gamepad"), "phase", ("phase",), "the mode switch's phase (moca_drake.human.mode_switch.Phase)"),
    "cop_displacement": Signal("cop_estimator", "cop_displacement", ("x", "y"),
                               "ΔCP outside the dead-zone, operator's stance frame (m); Fig. 4 row 1"),
    "virtual_torque": Signal(("virtual_torques", "gamepad"), "virtual_torque", ("fx", "fy", "tz"),
                             "τ_vir of Eq. (16), base frame B (N, N m); Fig. 4 row 2"),
    "base_velocity_desired": Signal("admittance", "base_velocity_desired", ("vx", "vy", "wz"),
                                    "q̇_des of Eq. (5), world frame W (m/s, rad/s); Fig. 4 row 3"),
    "ee_pose": Signal(("robot_tick", "tcp_pose"), "ee_pose", _POSE, "x_EE^W: TCP pose in W (m, unit quaternion); Fig. 4 row 4, Fig. 5 row 2"),
    "ee_pose_desired": Signal(("motion_planner", "gamepad"), "ee_pose_desired", _POSE,
                              "the TCP target in W (the planner's, or the gamepad's)"),
    "hand_in_shoulder": Signal("motion_planner", "hand_position_in_shoulder", ("x", "y", "z"),
                               "x_H^S: operator's right hand in the shoulder frame (m); Fig. 5 row 1"),
    "stiffness": Signal("base_to_world", "stiffness_in_world", _K,
                        "tele-impedance stiffness K set to the robot, 6x6 row-major in W (N/m, N m/rad); Fig. 5 row 3"),
    "co_contraction": Signal("tele_impedance", "co_contraction", ("a_cc",), "EMG co-contraction index a_cc ∈ [0, 1]"),
    "ee_wrench_estimated": Signal(("robot_tick", "external_torque_observer"), "ee_wrench_estimated", _WRENCH,
                                  "F_ext: external wrench at the TCP from the momentum observer, W (N, N m); Fig. 5 row 4"),
    "external_torque_estimated": Signal(("robot_tick", "external_torque_observer"), "external_torque_estimated",
                                        tuple(f"tau{i}" for i in range(1, 8)), "τ_ext of the arm joints (N m)"),
    "arm_torque_commanded": Signal(("robot_tick", "torque_rate_limiter"), ("arm_torque_commanded", "torque_out"), tuple(f"tau{i}" for i in range(1, 8)),
                                   "joint torques sent to the Panda (N m): what the port connected to its "
                                   "actuation input gives (the last stage's, robot_tick's)"),
    "arm_torque_law": Signal(("robot_tick", "arm_torque_switch"), ("arm_torque_law", "value"), tuple(f"tau{i}" for i in range(1, 8)),
                             "joint torques of the mode's impedance law, before the last stage (N m)"),
    "hand_closure_commanded": Signal(("gamepad", "operator"), "hand_closure_commanded", ("sigma",), "SoftHand closure command ∈ [0, 1]"),
    "task_index": Signal("operator", "task_index", ("task",), "the synthetic operator's current task"),
    "tool_force": Signal("tool_force_monitor", "force_on_target", ("fx", "fy", "fz", "px", "py", "pz"),
                         "contact force of the drill on the wall, W (N), and its contact point (m; NaN without contact)"),
    "impedance_fault": Signal(("robot_tick", "whole_body_impedance"), ("impedance_fault", "fault"), ("fault",),
                              "the whole-body controller's fault flag: a reference or the measurement NaN or Inf, "
                              "the safe command sent (0/1)"),
    "collision_reflex": Signal(("robot_tick", "collision_reflex"), "status", ("tripped", "joint", "time", "peak_ratio"),
                               "collision reflex: tripped (0/1), joint that tripped it, time of the trip (s), "
                               "largest |τ_ext,i|/threshold_i so far (at 1 kHz)"),
    "operator_watchdog": Signal("operator_watchdog", "watchdog_status", ("lost", "invalid_frames", "losses",
                                                                         "valid_run", "loss_time"),
                                "operator watchdog: the base stopped because the operator is lost (0/1), "
                                "invalid frames and losses so far, the current run of valid frames, the time "
                                "of the last loss (s)"),
    "pose_gate": Signal("pose_gate", "gate_status", ("bad_values", "bad_lengths", "too_fast", "out_of_workspace"),
                        "plausibility gate: the operator's frames rejected so far, by reason"),
    "camera_status": Signal("operator", "camera_status", ("seen", "ticks_seen", "ticks_lost", "not_seen", "impossible",
                                                          "degenerate"),
                            "camera operator: the person seen (0/1), ticks with and without the person so far, and "
                            "the camera's frames that gave no body so far by reason: a needed landmark not seen, "
                            "limbs no person of the calibrated body has, landmarks that define no frame"),
    "feet_in_contact": Signal("cop_estimator", "feet_in_contact", ("right", "left"),
                              "the feet that bear weight and make the support polygon (1), by the lowest point's "
                              "height over the other foot's (moca_drake.human.cop_estimator)"),
    "stream_status": Signal("operator", "stream_status", ("stalled", "age", "malformed", "out_of_order",
                                                          "kernel_dropped"),
                            "MVN stream: stalled (0/1), age of the newest pose (s), datagrams dropped as "
                            "malformed, as out of order and by the kernel (a full receive buffer; NaN where "
                            "the OS does not say) so far"),
    "emg_status": Signal("trigno_emg", "emg_status", ("lost", "age", "frames", "bad_frames", "connections", "flat",
                                                      "sample_rate"),
                         "live EMG (Trigno SDK server): stalled or disconnected (0/1), age of the newest frame (s), "
                         "frames and dropped frames so far, connections made, a flat channel (0/1)"),
    "gamepad": Signal("gamepad", "gamepad_status", ("connected", "trigger", "leash_ticks"),
                      "the gamepad: connected (0/1), its stiffness trigger (0..1), the frames on which the leash "
                      "held its target back"),
    "lcm_link": Signal("lcm_robot_status", "link_status", ("lost", "losses"),
                       "the robot over LCM: its status stale (0/1), the losses so far (moca_drake.devices.lcm_robot)"),
    "platform_contact": Signal("platform_contact_monitor", "platform_contact", ("fx", "fy", "fz", "f"),
                               "the contact force the mobile platform exerts on the scene (not the floor), world "
                               "frame, and its magnitude (N); 0 without contact"),
    "door_clearance": Signal("door_clearance_monitor", "clearance", ("d", "d_platform"),
                             "smallest distance between the door and the robot's platform and arm (not the hand, which "
                             "holds the handle), and between the door and the platform alone (m)"),
}

__doc__ += "\n".join(f"- ``{name}`` ({', '.join(s.columns) if len(s.columns) <= 7 else '36: ' + s.columns[0] + '..' + s.columns[-1]}): "
                     f"{s.description}" for name, s in SIGNALS.items())
__doc__ += ("\n- ``plant_state``: the plant's whole state, columns as MultibodyPlant.GetStateNames() "
            "(positions then velocities of every joint: base, arm, hand, door, valve, drill)\n")


@dataclass
class SignalLoggers:
    """The signal log's sink and where each signal lies in its rows."""

    sink: object  # VectorLogSink
    rows: dict  # signal name -> slice of the sink's rows

    def __contains__(self, name) -> bool:
        return name in self.rows

    def __iter__(self):
        return iter(self.rows)

    def __len__(self) -> int:
        return len(self.rows)


def AddSignalLoggers(builder: DiagramBuilder, systems: dict, plant, period: float) -> SignalLoggers:
    """Every signal whose system is in ``systems`` (name -> system), plus the plant's state, into
    one Multiplexer and one VectorLogSink sampling it every ``period``."""
    ports = {}
    for name, signal in SIGNALS.items():
        names = (signal.system,) if isinstance(signal.system, str) else signal.system
        system = next((systems[n] for n in names if n in systems), None)
        port_names = (signal.port,) if isinstance(signal.port, str) else signal.port
        port = next((p for p in port_names if system is not None and system.HasOutputPort(p)), None)
        if port is not None:
            ports[name] = system.GetOutputPort(port)
    if plant is not None:
        ports["plant_state"] = plant.get_state_output_port()
        feed = _ArmActuationFeed(builder, plant)
        if feed is not None:  # what the plant is given, wherever it comes from
            ports["arm_torque_commanded"] = feed
    sizes = [port.size() for port in ports.values()]
    mux = builder.AddNamedSystem("signal_log_mux", Multiplexer(sizes))
    for i, port in enumerate(ports.values()):
        builder.Connect(port, mux.get_input_port(i))
    sink = LogVectorOutput(mux.get_output_port(), builder, period)
    sink.set_name("signal_log")
    starts = np.concatenate([[0], np.cumsum(sizes)])
    return SignalLoggers(sink, {name: slice(int(a), int(b)) for name, a, b in zip(ports, starts[:-1], starts[1:])})


def _ArmActuationFeed(builder: DiagramBuilder, plant):
    """The output port connected to the plant's Panda actuation input, or None."""
    arm = ROBOT_INSTANCES[1]  # the Panda's model instance
    if not plant.HasModelInstanceNamed(arm):
        return None
    index = plant.get_actuation_input_port(plant.GetModelInstanceByName(arm)).get_index()
    for (system, input_index), (source, output_index) in builder.connection_map().items():
        if system is plant and input_index == index:
            return source.get_output_port(output_index)
    return None


def ExtractLog(loggers: SignalLoggers | None, root_context, plant) -> tuple[dict, dict]:
    """The logged samples as ({name: (N x columns) array, "t": (N,)}, {name: column names}); no
    samples for no loggers (a diagram built with ``log_period`` None)."""
    if loggers is None:
        return {"t": np.zeros(0)}, {}
    data = loggers.sink.FindLog(root_context)
    samples = data.data()
    log = {name: samples[rows].T.copy() for name, rows in loggers.rows.items()}
    columns = {name: tuple(plant.GetStateNames(False)) if name == "plant_state" else SIGNALS[name].columns
               for name in loggers.rows}  # plant_state is logged only with a plant
    log["t"] = data.sample_times().copy()
    return log, columns


def SaveLog(path: str | Path, log: dict, columns: dict, metadata: dict | None = None) -> Path:
    """Writes the log: ``.npz`` (arrays, ``<name>.columns``, ``metadata`` as JSON) or ``.csv``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if path.suffix == ".npz":
        arrays = dict(log)
        arrays.update({f"{k}.columns": np.array(v) for k, v in columns.items()})
        arrays["metadata"] = np.array(json.dumps(metadata or {}))
        np.savez_compressed(path, **arrays)
    elif path.suffix == ".csv":
        names = [n for n in log if n != "t"]
        header = ["t"] + [f"{n}.{c}" for n in names for c in columns[n]]
        with path.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(header)
            table = np.column_stack([log["t"]] + [log[n] for n in names])
            writer.writerows(table.tolist())
    else:
        raise ValueError(f"{path}: the log is written as .npz or .csv, not {path.suffix or 'no suffix'}.")
    return path

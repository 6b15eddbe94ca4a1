"""Scenario metrics, computed from the signal log of a run (moca_drake.analysis.signal_log) and the plant.

Every number here is read off the simulated physics (joint angles of the scene, contact forces,
the base's motion) or off the robot's own estimates (the observer's F_ext), never from a flag.

Definitions:

- **Path-tracking error** (navigation): the distance of the base's path from the course, the
  polyline through the start and the DriveTo goals; max and RMS over the run.
- **Lean-to-motion angle** (navigation): the angle between the direction of τ_vir (Eq. 16, the
  lean outside the dead-zone, base frame) and the base's velocity in its own frame, while the
  operator leans (|τ_vir| > 1 N) and the base moves (> 0.05 m/s); median, 95th percentile, and the
  share of samples above 90° (the operator leaning back to brake).
- **Dead-zone drift** (navigation): how far the base moves during Wait tasks in Locomotion, while
  the operator stands and sways inside the dead-zone.
- **Door clearance**: the smallest signed distance between the door's collision geometry and the
  platform's and arm's (not the hand's: it holds the handle) over the run (negative: they touched),
  and the same to the platform alone (``door_platform_clearance_min_m``).
- **Tool weight**: F_z of the observer's wrench while the operator holds the grasped drill still
  (the first Wait after the grasp), minus F_z just before the hand closed on it (the last 0.5 s
  of the CloseHand task's start), sign flipped: the weight the robot feels.
- **Hole**: the drill's bit presses the wall, inside the drilling target's square
  (``DrillingDefinition.target_half_size`` around ``wall::drill_target``), with a normal force of
  at least ``hole_force`` for ``hole_duration`` without interruption; the next hole counts once
  the force has dropped below ``release_force`` (the bit drawn back). The wall is rigid: the
  simulation measures the thrust and its duration a hole needs, it does not remove material.
- **Phases** (full mission): the run split where the mode changes; each phase reports its mode,
  times, base travel, and what happened in it (door angle, grasps, holes, peak force).
"""

from dataclasses import dataclass
import math

import numpy as np


@dataclass
class DrillingDefinition:
    """What counts as a hole (see the module docstring)."""

    # Normal force of the bit on the wall a hole needs (N): a cordless drill's thrust into
    # plasterboard is some tens of newtons.
    hole_force: float = 10.0
    # For how long, without interruption (s).
    hole_duration: float = 1.0
    # Below this force the bit counts as withdrawn, and a new hole can start (N).
    release_force: float = 2.0
    # Half the side of the drilling target's square on the wall (m), as in wall.sdf.
    target_half_size: float = 0.15


def _round(x, n=3):
    return round(float(x), n) + 0.0  # + 0.0: no negative zero


def _task_windows(task_log, kind: str) -> list[tuple[float, float]]:
    return [(t0, t1) for _, name, t0, t1, _ in task_log if name == kind]


def _window_mean(t, values, t0, t1):
    mask = (t >= t0) & (t <= t1)
    return values[mask].mean(axis=0) if mask.any() else None


def _ManipulationDisplacement(xy: np.ndarray, modes: np.ndarray):
    """The base's displacement over the time spent in Manipulation: the sum, over each interval
    in Manipulation, of the distance from where the base stood when it was entered to where it
    stood when it was left (or at the end); None if Manipulation was never entered."""
    inside = modes > 0.5
    if not np.any(inside):
        return None
    edges = np.diff(np.concatenate([[False], inside, [False]]).astype(int))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return _round(float(sum(np.linalg.norm(xy[e] - xy[s]) for s, e in zip(starts, ends))))


def CommonMetrics(log: dict, effort_limits) -> dict:
    t = log["t"]
    modes = log["mode"][:, 0]
    base = log["plant_state"][:, :3]
    return {
        "mode_switches": int(np.sum(np.abs(np.diff(modes)) > 0.5)),
        "max_torque_ratio": _round(np.max(np.abs(log["arm_torque_commanded"]) / np.asarray(effort_limits)), 4),
        "base_final": [_round(v, 4) for v in base[-1]],
        "base_travel_m": _round(np.sum(np.linalg.norm(np.diff(base[:, :2], axis=0), axis=1))),
        # Where the base ended up from where it started (the path length above counts every sway),
        # and how far it was displaced while in Manipulation (None if it never was).
        "base_displacement_m": _round(float(np.linalg.norm(base[-1, :2] - base[0, :2]))),
        "base_displacement_in_manipulation_m": _ManipulationDisplacement(base[:, :2], modes),
        "sim_time_s": _round(t[-1]) if len(t) else 0.0,
        **ReflexMetrics(log),
        **OperatorMetrics(log),
    }


def OperatorMetrics(log: dict, until: float | None = None) -> dict:
    """The operator's signal: whether a valid frame ever came (``operator_acquired``: a source
    lost from the start counts no loss, but was never there), frames the watchdog found invalid,
    times it lost the operator (each a commanded stop of the base), whether the run ended with the
    operator lost; for a live stream, the largest age of the newest pose, the time it was stalled
    and the datagrams dropped. ``until``: the counts as they stood then (a recording's end: what
    follows it is the recording having ended, not frames rejected)."""
    out = {}
    last = -1
    if until is not None and len(log["t"]):
        last = max(int(np.searchsorted(log["t"], until, side="right")) - 1, 0)
    if "operator_watchdog" in log and len(log["t"]):
        lost, invalid, losses, _, loss_time = log["operator_watchdog"][last]
        out.update({"operator_invalid_frames": int(invalid), "operator_losses": int(losses),
                    "operator_lost_at_end": bool(lost > 0.5),
                    "operator_acquired": bool(np.any(log["operator_watchdog"][:, 0] < 0.5))})
        if losses > 0:
            out["operator_last_loss_s"] = _round(loss_time)
    if "pose_gate" in log and len(log["t"]):
        counts = log["pose_gate"][last]
        out["operator_rejected_frames"] = {name: int(v) for name, v in zip(
            ("bad_values", "bad_lengths", "too_fast", "out_of_workspace"), counts)}
    if "camera_status" in log and len(log["t"]):
        # The camera's frames that gave no body, before the gate sees them (devices/camera/pose_landmarks.Drop).
        counts = log["camera_status"][last, 3:6]
        out.setdefault("operator_rejected_frames", {}).update({f"camera_{name}": int(v) for name, v in zip(
            ("not_seen", "impossible", "degenerate"), counts)})
    if "stream_status" in log and len(log["t"]):
        status = log["stream_status"]
        age = status[:, 1]
        dt = np.diff(log["t"], prepend=log["t"][0])
        out["stream"] = {"age_max_s": _round(float(np.max(age)) if np.all(np.isfinite(age)) else math.inf, 3),
                         "stalled_s": _round(float(np.sum(dt[status[:, 0] > 0.5]))),
                         "malformed": int(status[-1, 2]), "out_of_order": int(status[-1, 3]),
                         "kernel_dropped": int(status[-1, 4]) if np.isfinite(status[-1, 4]) else None}
    if "emg_status" in log and len(log["t"]):
        status = log["emg_status"]
        dt = np.diff(log["t"], prepend=log["t"][0])
        out["emg"] = {"lost_s": _round(float(np.sum(dt[status[:, 0] > 0.5]))),
                      "flat_s": _round(float(np.sum(dt[status[:, 5] > 0.5]))),
                      "frames": int(status[-1, 2]), "bad_frames": int(status[-1, 3]),
                      "connections": int(status[-1, 4]),
                      "sample_rate_Hz": _round(float(status[-1, 6]), 3) if status.shape[1] > 6 else None}
    return out


def ReflexMetrics(log: dict) -> dict:
    """Whether the collision reflex tripped (and when, on which joint) and the largest ratio of an
    estimated external joint torque to its threshold over the run (tracked at 1 kHz)."""
    if "collision_reflex" not in log or not len(log["t"]):
        return {}
    tripped, joint, time, peak = log["collision_reflex"][-1]
    return {"reflex_tripped": bool(tripped > 0.5), "reflex_peak_ratio": _round(peak, 3),
            **({"reflex_joint": int(joint), "reflex_time_s": _round(time)} if tripped > 0.5 else {})}


def ForceMetrics(log: dict, mask=None) -> dict:
    """Peak and RMS of the estimated external force per axis, in Manipulation (or under mask);
    over the whole run if it never was in Manipulation."""
    if mask is None:
        mask = log["mode"][:, 0] > 0.5
        if not mask.any():
            mask = np.ones(len(log["t"]), bool)
    if not mask.any():
        return {}
    f = log["ee_wrench_estimated"][mask, :3]
    return {"peak_force_N": {a: _round(np.max(np.abs(f[:, i])), 2) for i, a in enumerate("xyz")},
            "rms_force_N": {a: _round(np.sqrt(np.mean(f[:, i] ** 2)), 2) for i, a in enumerate("xyz")}}


def _base_planar_speed(log: dict, plant) -> np.ndarray:
    """The base's planar speed per sample, from the logged plant state (positions first: a floating
    body has 7 positions and 6 velocities, so the velocities do not start at half the state)."""
    columns = [plant.num_positions() + plant.GetJointByName(name).velocity_start() for name in ("base_x", "base_y")]
    return np.hypot(*log["plant_state"][:, columns].T)


#: The base counts as moving above this planar speed (m/s), for BaseMotionMetrics.
BASE_MOVING_SPEED = 0.02


def BaseMotionMetrics(log: dict, plant, mask=None) -> dict:
    """In Manipulation (or under mask) while the base moves (planar speed above BASE_MOVING_SPEED):
    how long, the TCP's position error to the planner's target (RMS and max) and the estimated
    external force's norm (RMS and max). Where Eq. (7) does not hold (null-space motion, the
    whole-body controller's nullspace_compensation off) this is where it shows."""
    if mask is None:
        mask = log["mode"][:, 0] > 0.5
    sel = mask & (_base_planar_speed(log, plant) > BASE_MOVING_SPEED)
    if not sel.any() or "ee_pose_desired" not in log:
        return {}
    e = np.linalg.norm(log["ee_pose"][sel, :3] - log["ee_pose_desired"][sel, :3], axis=1)
    f = np.linalg.norm(log["ee_wrench_estimated"][sel, :3], axis=1)
    dt = float(np.median(np.diff(log["t"]))) if len(log["t"]) > 1 else 0.0
    return {"base_moving_s": _round(sel.sum() * dt, 2),
            "base_moving_tcp_error_m": {"rms": _round(np.sqrt(np.mean(e ** 2)), 4), "max": _round(np.max(e), 4)},
            "base_moving_force_N": {"rms": _round(np.sqrt(np.mean(f ** 2)), 2), "max": _round(np.max(f), 2)}}


def LeanMetrics(log: dict, plant) -> dict:
    """The lean's command in Locomotion: the ripple of τ_vir while leaning (ΔCP outside the
    dead-zone): the RMS of |τ_vir - its 1 s moving mean|; and the lean-to-motion delay: from the
    first sample with ΔCP outside the dead-zone to the first after it with the base faster than
    0.05 m/s (the log's period is its resolution)."""
    if "virtual_torque" not in log or "cop_displacement" not in log:
        return {}
    t = log["t"]
    loco = log["mode"][:, 0] < 0.5
    leaning = loco & (np.linalg.norm(log["cop_displacement"], axis=1) > 0.0)
    out = {}
    if leaning.sum() >= 2:
        tau = log["virtual_torque"][:, :2]
        k = max(1, int(round(1.0 / float(np.median(np.diff(t))))))
        mean = np.column_stack([np.convolve(tau[:, i], np.ones(k) / k, mode="same") for i in range(2)])
        ripple = np.linalg.norm(tau - mean, axis=1)[leaning]
        out["virtual_torque_ripple_N"] = _round(np.sqrt(np.mean(ripple ** 2)), 2)
        speed = _base_planar_speed(log, plant)
        first = int(np.flatnonzero(leaning)[0])
        moving = np.flatnonzero(speed[first:] > 0.05)
        if moving.size:
            out["lean_to_motion_delay_s"] = _round(t[first + moving[0]] - t[first], 3)
    return out


def StiffnessMetrics(log: dict, mask=None) -> dict:
    """The stiffness diagonal set to the robot: its median and max per axis in Manipulation."""
    if mask is None:
        mask = log["mode"][:, 0] > 0.5
    if not mask.any():
        return {}
    diag = log["stiffness"][mask][:, [0, 7, 14]]
    return {"stiffness_median_N_per_m": {a: _round(np.median(diag[:, i]), 1) for i, a in enumerate("xyz")},
            "stiffness_max_N_per_m": {a: _round(np.max(diag[:, i]), 1) for i, a in enumerate("xyz")}}


def NavigationMetrics(log: dict, course: list, task_log) -> dict:
    """Path-tracking error, lean-to-motion angle and dead-zone drift (module docstring)."""
    t = log["t"]
    base = log["plant_state"][:, :3]
    out = {}
    if len(course) >= 2:
        pts = np.asarray(course, float)
        d = np.full(len(base), np.inf)
        for a, b in zip(pts[:-1], pts[1:]):
            ab = b - a
            s = np.clip(((base[:, :2] - a) @ ab) / max(ab @ ab, 1e-12), 0.0, 1.0)
            d = np.minimum(d, np.linalg.norm(base[:, :2] - (a + s[:, None] * ab), axis=1))
        out["path_error_max_m"] = _round(np.max(d))
        out["path_error_rms_m"] = _round(np.sqrt(np.mean(d ** 2)))
    # Base velocity in its own frame vs τ_vir (base frame).
    nq = log["plant_state"].shape[1] // 2
    v_W = log["plant_state"][:, nq:nq + 2]
    c, s = np.cos(base[:, 2]), np.sin(base[:, 2])
    v_B = np.column_stack([c * v_W[:, 0] + s * v_W[:, 1], -s * v_W[:, 0] + c * v_W[:, 1]])
    tau = log["virtual_torque"][:, :2]
    loco = log["mode"][:, 0] < 0.5
    mask = loco & (np.linalg.norm(tau, axis=1) > 1.0) & (np.linalg.norm(v_B, axis=1) > 0.05)
    if mask.any():
        cosang = np.sum(tau[mask] * v_B[mask], axis=1) / (np.linalg.norm(tau[mask], axis=1) * np.linalg.norm(v_B[mask], axis=1))
        ang = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
        out["lean_motion_angle_deg"] = {"median": _round(np.median(ang), 1), "p95": _round(np.percentile(ang, 95), 1),
                                        "braking_share": _round(np.mean(ang > 90.0), 3)}
    drift = 0.0
    for t0, t1 in _task_windows(task_log, "Wait"):
        mask = (t >= t0) & (t <= t1) & loco
        if mask.sum() >= 2:
            p = base[mask, :2]
            drift = max(drift, float(np.max(np.linalg.norm(p - p[0], axis=1))))
    out["dead_zone_drift_m"] = _round(drift, 4)
    return out


#: The door counts as being pulled open while its hinge turns faster than this (rad/s): above the
#: hinge friction's viscous slope (MocaPlantConfig.door_friction_kd), in its Coulomb regime.
DOOR_MOVING_RATE = 0.02


def DoorPullForce(log: dict, plant, mask=None) -> tuple[float, float] | tuple[None, None]:
    """The force along the handle's arc that resists the opening, −F_ext · t̂ with t̂ the handle's
    direction of motion at the logged door angle, and the door's rate: medians (N, rad/s) over the
    samples where the door opens faster than DOOR_MOVING_RATE; (None, None) if it never does. With
    hinge friction τ_c and damping b the steady pull is τ_c / r + b ω / r at the handle's radius r."""
    joint = plant.GetJointByName("closet_door_hinge")
    handle = plant.GetFrameByName("closet_handle_grasp")
    context = plant.CreateDefaultContext()
    joint.set_angle(context, 0.0)
    X_WJ = joint.frame_on_parent().CalcPoseInWorld(context)
    axis = X_WJ.rotation() @ joint.revolute_axis()
    r0 = handle.CalcPoseInWorld(context).translation() - X_WJ.translation()
    r0 = r0 - axis * axis.dot(r0)  # from the axis to the handle, square to it, at the closed door
    theta = log["plant_state"][:, joint.position_start()]
    rate = log["plant_state"][:, plant.num_positions() + joint.velocity_start()]
    # The handle's direction of motion: axis × r(θ), r(θ) = r0 turned by θ about the axis.
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    r = c * r0 + s * np.cross(axis, r0) + (1.0 - c) * axis * axis.dot(r0)
    tangent = np.cross(axis, r)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    moving = rate > DOOR_MOVING_RATE
    if mask is not None:
        moving &= mask
    if not np.any(moving):
        return None, None
    pull = -np.einsum("ij,ij->i", log["ee_wrench_estimated"][:, :3], tangent)
    return float(np.median(pull[moving])), float(np.median(rate[moving]))


def DoorMetrics(log: dict, plant, mask=None) -> dict:
    joint = plant.GetJointByName("closet_door_hinge")
    angle = np.degrees(log["plant_state"][:, joint.position_start()])
    sel = slice(None) if mask is None else mask
    out = {"door_angle_deg": _round(np.max(angle[sel]), 1), "door_angle_final_deg": _round(angle[sel][-1], 1)}
    pull, rate = DoorPullForce(log, plant, mask)
    out["door_pull_force_N"] = _round(pull, 2) if pull is not None else None
    out["door_pull_rate_rad_s"] = _round(rate, 3) if rate is not None else None
    if "door_clearance" in log:
        out["door_clearance_min_m"] = _round(np.min(log["door_clearance"][sel, 0]), 4)
        if log["door_clearance"].shape[1] > 1:
            out["door_platform_clearance_min_m"] = _round(np.min(log["door_clearance"][sel, 1]), 4)
    return out


def ValveMetrics(log: dict, plant, mask=None) -> dict:
    joint = plant.GetJointByName("valve_joint")
    angle = np.degrees(log["plant_state"][:, joint.position_start()])
    sel = slice(None) if mask is None else mask
    a = angle[sel] - angle[sel][0]
    return {"valve_angle_deg": _round(np.max(np.abs(a)), 1), "valve_angle_final_deg": _round(a[-1], 1)}


def ToolWeight(log: dict, task_log, grasp_events, prefix: str = "drill::") -> float | None:
    """The drill's weight felt by the robot (module docstring), or None if not measurable."""
    t = log["t"]
    grasps = [t0 for t0, e in grasp_events if e.startswith("grasp:" + prefix)]
    if not grasps:
        return None
    t_g = grasps[0]
    closes = [t0 for t0, t1 in _task_windows(task_log, "CloseHand") if t0 <= t_g <= t1 + 0.05]
    waits = [(t0, t1) for t0, t1 in _task_windows(task_log, "Wait") if t0 > t_g]
    if not closes or not waits:
        return None
    fz = log["ee_wrench_estimated"][:, 2]
    before = _window_mean(t, fz, closes[0] - 0.5, closes[0])
    held = _window_mean(t, fz, waits[0][0] + 0.3, waits[0][1])
    if before is None or held is None:
        return None
    return float(before - held)


def Holes(log: dict, plant, definition: DrillingDefinition, plant_context=None) -> list[dict]:
    """The holes drilled (module docstring): start time, duration, mean normal force, position on
    the wall in the target's frame."""
    if "tool_force" not in log:
        return []
    if plant_context is None:
        plant_context = plant.CreateDefaultContext()
    X_WT = plant.GetFrameByName("drill_target").CalcPoseInWorld(plant_context)
    z = X_WT.rotation().col(2)
    t = log["t"]
    f = log["tool_force"][:, :3]
    p = log["tool_force"][:, 3:]
    f_n = f @ z
    p_T = (p - X_WT.translation()) @ X_WT.rotation().matrix()
    inside = np.all(np.abs(p_T[:, :2]) <= definition.target_half_size, axis=1)
    inside &= np.isfinite(p_T[:, 0])
    holes, start, armed = [], None, True
    for k in range(len(t)):
        pressing = f_n[k] >= definition.hole_force and inside[k]
        if armed and pressing:
            if start is None:
                start = k
            if t[k] - t[start] >= definition.hole_duration:
                seg = slice(start, k + 1)
                holes.append({"start_s": _round(t[start], 2), "force_N": _round(np.mean(f_n[seg]), 1),
                              "position_m": [_round(v, 3) for v in np.mean(p_T[seg, :2], axis=0)]})
                armed, start = False, None
        elif not pressing:
            start = None
        if not armed and f_n[k] < definition.release_force:
            armed = True
    for h in holes:  # the duration of each press, to its end, and the stiffness set meanwhile
        k0 = int(np.searchsorted(t, h["start_s"] - 1e-9))
        k1 = k0
        while k1 + 1 < len(t) and f_n[k1 + 1] >= definition.hole_force:
            k1 += 1
        h["duration_s"] = _round(t[k1] - t[k0], 2)
        if "stiffness" in log:
            diag = np.median(log["stiffness"][k0:k1 + 1][:, [0, 7, 14]], axis=0)
            h["stiffness_N_per_m"] = {a: _round(diag[i], 1) for i, a in enumerate("xyz")}
    return holes


def PhaseSegments(log: dict) -> list[tuple[int, int, int]]:
    """(mode, first sample, last sample) of each stretch of constant mode."""
    modes = (log["mode"][:, 0] > 0.5).astype(int)
    segments, start = [], 0
    for k in range(1, len(modes) + 1):
        if k == len(modes) or modes[k] != modes[start]:
            segments.append((int(modes[start]), start, k - 1))
            start = k
    return segments


def PhaseMetrics(log: dict, plant, names: list | None, grasp_events, definition: DrillingDefinition) -> list[dict]:
    t = log["t"]
    base = log["plant_state"][:, :3]
    phases = []
    holes = Holes(log, plant, definition)
    for i, (mode, k0, k1) in enumerate(PhaseSegments(log)):
        mask = np.zeros(len(t), bool)
        mask[k0:k1 + 1] = True
        phase = {"name": names[i] if names and i < len(names) else f"phase_{i}",
                 "mode": "manipulation" if mode else "locomotion",
                 "start_s": _round(t[k0], 2), "end_s": _round(t[k1], 2),
                 "base_travel_m": _round(np.sum(np.linalg.norm(np.diff(base[mask, :2], axis=0), axis=1)))}
        if mode:
            phase.update(ForceMetrics(log, mask))
            phase.update(StiffnessMetrics(log, mask))
            phase.update(BaseMotionMetrics(log, plant, mask))
        if plant.HasJointNamed("closet_door_hinge"):
            phase.update(DoorMetrics(log, plant, mask))
        phase["grasps"] = [e for t0, e in grasp_events if t[k0] <= t0 <= t[k1] + 0.02]
        phase["holes"] = sum(1 for h in holes if t[k0] <= h["start_s"] <= t[k1])
        phases.append(phase)
    return phases

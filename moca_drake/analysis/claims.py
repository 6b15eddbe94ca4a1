"""The paper's claims beside what the simulation measured: a Markdown table made from the metrics
JSON of the scenario runs (``moca-drake claims``).

Each row names the claim (with its place in the paper), what the paper reports, what the runs
measured (numbers filled in from the metrics), and how to read the difference. The runs are
``<name>.json`` files in one folder: navigation, door_opening, door_opening_decoupled,
wall_drilling, valve_turning, full_mission.
"""

import json
from pathlib import Path

#: The runs the table needs: file stem -> (scenario, controller, the whole-body controller's
#: null-space compensation).
RUNS = {
    "navigation": ("navigation", "coupled", False),
    "door_opening": ("door_opening", "coupled", False),
    "door_opening_decoupled": ("door_opening", "decoupled", False),
    "door_opening_compensated": ("door_opening", "coupled", True),
    "wall_drilling": ("wall_drilling", "coupled", False),
    "valve_turning": ("valve_turning", "coupled", False),
    "full_mission": ("full_mission", "coupled", False),
}


def _xyz(d: dict | None, unit: str) -> str:
    if not d:
        return "n/a"
    return ", ".join(f"{a} {d[a]:.0f}" for a in "xyz") + f" {unit}"


def _mm(value) -> str:
    if not isinstance(value, (int, float)):
        return "n/a"
    mm = value * 1000.0
    return f"{0.0 if abs(mm) < 0.05 else mm:.1f} mm" + (" (touching)" if value <= 0.0005 else "")


def _largest_axis(d: dict | None) -> str | None:
    return max("xyz", key=lambda a: d[a]) if d else None


def _pace(m: dict) -> str:
    factor = m.get("realtime_factor") if m else None
    if not isinstance(factor, (int, float)):
        return "Pace not measured (no full_mission run)"
    return f"{'Slower' if factor < 1.0 else 'Faster'} than real time on two cores"


def _status(m: dict) -> str:
    return "not run" if not m else ("success" if m.get("success") else "FAILED")


def _platform(m: dict) -> str:
    """The platform against the scene (the base's protective field keeps it off)."""
    if m.get("platform_contact_s") is None:
        return "the platform's contact with the scene not measured"
    if m["platform_contact_s"] == 0.0:
        return "the platform never touched the scene"
    return f"the platform against the scene {m['platform_contact_s']} s, up to {m['platform_contact_force_max_N']} N"


def _percent(value) -> str:
    return f"{100.0 * value:.1f}%" if isinstance(value, (int, float)) else str(value)


def _get(m: dict, *keys, default="n/a"):
    for k in keys:
        if not isinstance(m, dict) or k not in m or m[k] is None:
            return default
        m = m[k]
    return m


def _reflex(m: dict) -> str:
    """Whether a run's collision reflex tripped ("n/a" for a run not made)."""
    if "reflex_tripped" not in m:
        return "n/a"
    return "tripped" if m["reflex_tripped"] else "not tripped"


def ClaimsRows(runs: dict) -> list[tuple[str, str, str, str]]:
    nav, door, dec = runs.get("navigation", {}), runs.get("door_opening", {}), runs.get("door_opening_decoupled", {})
    comp = runs.get("door_opening_compensated", {})
    drill, valve, mission = runs.get("wall_drilling", {}), runs.get("valve_turning", {}), runs.get("full_mission", {})
    phases = {p["name"]: p for p in mission.get("phases", [])}
    # The verdicts below are read off the metrics, not written in advance.
    door_axis = _largest_axis(door.get("stiffness_median_N_per_m"))
    door_note = (f"K is highest along {door_axis}" + (", as in the paper (the operator's arm points forward)."
                                                      if door_axis == "x" else ", unlike the paper (x).")
                 if door_axis else "Not run.")
    force_axis = _largest_axis(door.get("rms_force_N"))
    opening_force = door.get("door_opening_force_N")
    force_verdict = ""
    if force_axis:
        rms = door["rms_force_N"]
        second = max((a for a in "xyz" if a != force_axis), key=lambda a: rms[a])
        ratio = rms[force_axis] / max(rms[second], 1e-9)
        # "Dominant": at least twice the next axis.
        force_verdict = (f"F_ext RMS {force_axis}/{second} = {ratio:.2f}, "
                         + ("x-dominant as in the paper" if force_axis == "x" and ratio >= 2.0 else
                            "largest along x but not dominant as in the paper" if force_axis == "x" else
                            f"largest along {force_axis}, unlike the paper (x)"))
    if not door:
        door_force_note = ""
    elif not opening_force:
        door_force_note = ("The forces are small: this run's hinge is frictionless (damping 1.5 N m s only), so "
                           "pulling the door takes a few newtons.")
    else:
        pull = door.get("door_pull_force_N")
        door_force_note = (f"The hinge's friction needs {opening_force:.1f} N at the handle (the ADA's most for an "
                           f"interior door, §404.2.9)"
                           + (f"; the TCP feels {pull:.1f} N along the handle's arc while the door turns (median)"
                              if isinstance(pull, (int, float)) else "")
                           + f". That force turns from −x towards y as the door opens: {force_verdict}.")
    dec_platform = dec.get("door_platform_clearance_min_m", dec.get("door_clearance_min_m"))
    blocked = (dec.get("door_angle_deg") is not None and dec["door_angle_deg"] < 70.0
               and dec_platform is not None and dec_platform <= 0.002)
    dec_note = ("Not run." if not dec else
                "Reproduced: the door's free edge meets the platform (clearance at contact) and stops short of 70°."
                if blocked else "Not reproduced in this run: the door did not stop against the platform.")
    K_grasp, K_drill = drill.get("stiffness_at_drill_grasp_N_per_m"), drill.get("stiffness_while_drilling_N_per_m")
    if K_grasp and K_drill:
        drill_note = (f"At the grasp K is highest along {_largest_axis(K_grasp)} (the paper: x). While piercing K_y "
                      f"{'rises' if K_drill['y'] > K_grasp['y'] else 'does not rise'} ({K_grasp['y']:.0f} → "
                      f"{K_drill['y']:.0f} N/m) and the largest axis is {_largest_axis(K_drill)} (the paper: y)"
                      + ("; the drill is held 0.3-0.4 m ahead of the shoulder, so the arm is stiffest "
                         "between x and y." if _largest_axis(K_drill) != "y" else "."))
    else:
        drill_note = "Not run."
    rows = [
        ("Locomotion by leaning (Sec. IV-A, Fig. 4): ΔCP outside the dead-zone gives τ_vir (Eq. 16, K_S = 300 N/m, "
         "critical damping) and, through the admittance (Eq. 5), q̇_des along the lean",
         "the operator drove MOCA to the closet",
         f"navigation: {_status(nav)}, {_get(nav, 'goal_distance_m')} m from the goal "
         f"after 3 m, path error max {_get(nav, 'path_error_max_m')} m (RMS {_get(nav, 'path_error_rms_m')}); "
         f"angle between τ_vir and the base's motion: median {_get(nav, 'lean_motion_angle_deg', 'median')}°, "
         f"{_percent(_get(nav, 'lean_motion_angle_deg', 'braking_share'))} of the samples > 90° (leaning back to stop); "
         f"drift while swaying in the dead-zone {_get(nav, 'dead_zone_drift_m')} m",
         "The admittance is isotropic in x and y: the base moves along τ_vir, except while the operator "
         "brakes, leaning back."),
        ("Door opening (Fig. 5a): stiffness high along x only, compliant along y and z; forces mainly along x",
         "door opened; K high on x; F_ext mainly on x",
         f"door to {_get(door, 'door_angle_deg')}° ({_status(door)}, ≥ 70°), "
         f"{_get(door, 'door_angle_final_deg')}° after letting go; K median {_xyz(door.get('stiffness_median_N_per_m'), 'N/m')}; "
         f"F_ext RMS {_xyz(door.get('rms_force_N'), 'N')}, peak {_xyz(door.get('peak_force_N'), 'N')}; "
         f"door–platform clearance min {_mm(_get(door, 'door_platform_clearance_min_m'))} (door–arm "
         f"{_mm(_get(door, 'door_clearance_min_m'))}: the wrist at the handle)",
         door_note + " " + door_force_note),
        ("Section VI: without whole-body coupling the door hits the platform",
         "predicted (discussion, not measured)",
         f"decoupled, same operator and seed: door stops at {_get(dec, 'door_angle_deg')}°, door–platform clearance "
         f"{_mm(dec_platform if dec_platform is not None else 'n/a')}, the base {_get(dec, 'base_displacement_in_manipulation_m')} m "
         f"from where Manipulation began, F_ext RMS {_xyz(dec.get('rms_force_N'), 'N')}, "
         f"max torque ratio {_get(dec, 'max_torque_ratio')}"
         + (f"; the collision reflex tripped at {dec.get('reflex_time_s')} s (joint {dec.get('reflex_joint')}) "
            "as the door jammed" if dec.get("reflex_tripped") else ""),
         dec_note),
        ("Eq. (7): the law's closed loop Λ x̃̈ + (μ + D_d) x̃̇ + K x̃ = F_ext",
         "stated for Eq. (10)-(12)",
         "holds only without null-space motion: the base's motion leaks into the task space "
         f"([docs/design.md](docs/design.md)). Door pull with the base moving ({_get(door, 'base_moving_s')} s), "
         f"without → with the compensation: ‖F_ext‖ RMS {_get(door, 'base_moving_force_N', 'rms')} → "
         f"{_get(comp, 'base_moving_force_N', 'rms')} N, peak {_get(door, 'base_moving_force_N', 'max')} → "
         f"{_get(comp, 'base_moving_force_N', 'max')} N, TCP error RMS {_mm(_get(door, 'base_moving_tcp_error_m', 'rms'))} → "
         f"{_mm(_get(comp, 'base_moving_tcp_error_m', 'rms'))}",
         "The paper's law is the default; `--nullspace-compensation` adds the missing term."),
        ("Drilling (Fig. 5b): the 2 kg tool's weight appears as a drop of F_ext,z at the grasp",
         "≈ −20 N on z",
         f"wall_drilling: tool weight {_get(drill, 'tool_weight_N')} N; full mission: {_get(mission, 'tool_weight_N')} N "
         "(m g = 19.6 N)",
         "The observer (De Luca's momentum residual) sees the drill as an external load at the TCP."),
        ("Drilling (Fig. 5b): K high along x when reaching into the closet (arm extended forward), high along y "
         "when piercing the wall on the left, forces along y",
         "K_x high at the grasp; K_y and F_y high while piercing; several holes",
         f"K at the grasp {_xyz(drill.get('stiffness_at_drill_grasp_N_per_m'), 'N/m')}; while piercing "
         f"{_xyz(drill.get('stiffness_while_drilling_N_per_m'), 'N/m')}; holes {_get(drill, 'holes')} "
         f"(thrust {', '.join(str(h['force_N']) for h in drill['hole_list']) + ' N' if drill.get('hole_list') else 'n/a'}"
         ", along the wall's normal, y); "
         f"F_ext peak {_xyz(drill.get('peak_force_N'), 'N')} (z carries the tool's weight); "
         f"{_platform(drill)}",
         drill_note),
        ("Valve turning (Sec. V, video only)", "done by a second subject; results similar",
         f"valve turned {_get(valve, 'valve_angle_deg')}° against 2 N m of friction "
         f"({_status(valve)}, ≥ 80°); F_ext peak {_xyz(valve.get('peak_force_N'), 'N')}",
         "No numbers in the paper to compare with."),
        ("The full mission (Sec. V): Locomotion to the closet, Manipulation to open the door, Locomotion, "
         "Manipulation to take the drill and pierce the wall, modes switched by arm gestures",
         "completed by the operator",
         f"full_mission: {_status(mission)}; mode switches "
         f"{_get(mission, 'mode_switches')}; door {_get(phases, 'door_opening', 'door_angle_deg')}°, holes "
         f"{_get(phases, 'drilling', 'holes')}; {_get(mission, 'sim_time_s')} s simulated; max torque ratio "
         f"{_get(mission, 'max_torque_ratio')}; collision reflex on, "
         f"{_reflex(mission)} (largest ratio of τ̂_ext to its threshold {_get(mission, 'reflex_peak_ratio')}); "
         f"{_platform(mission)}",
         "Our operator approaches the door 10 cm to the left of the handle, so that the pull does not draw "
         "the platform into the door's way."),
        ("Rates (Sec. V): impedance controllers at 1 kHz, admittance at 300 Hz, human interface at 80 Hz",
         "real time on the robot",
         f"the same rates in simulation; real-time factor of the whole loop {_get(mission, 'realtime_factor')} "
         "(full mission, simulated over wall-clock time, the claims' run)",
         f"{_pace(mission)}; where the time goes: [docs/speed.md](docs/speed.md)."),
    ]
    return rows


def ClaimsTable(runs: dict) -> str:
    lines = ["| claim | paper | this simulation | notes |", "|---|---|---|---|"]
    for row in ClaimsRows(runs):
        lines.append("| " + " | ".join(cell.replace("|", "/") for cell in row) + " |")
    return "\n".join(lines)


def LoadRuns(folder: str | Path) -> dict:
    folder = Path(folder)
    return {name: json.loads((folder / f"{name}.json").read_text())
            for name in RUNS if (folder / f"{name}.json").is_file()}

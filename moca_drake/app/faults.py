"""The fault matrix: bad operator input driven through the real loop, and what the robot did.

Each case runs a scenario's loop with the synthetic operator and corrupts the operator's poses in
a window (FaultInjector, between the operator and the plausibility gate: what a broken suit, a
stalled or garbled stream or a damaged recording hands the loop), in Locomotion (navigation, the
base driving) or in Manipulation (door opening, the door being pulled). From the run's 1 kHz log:
whether a NaN reached a command, the largest |τ|/τ_max and |Δτ| per tick of the arm's command, the
base's planar desired speed against its limit, the stiffness set to the robot against its range,
and, where the fault is a loss of the operator, the time from the watchdog's detection to the
base's desired velocity at zero. ``moca-drake faults`` prints the matrix; tests/test_fault_matrix.py
asserts it.

The input files' cases (InputFaultCases) start from a recording of the synthetic operator leaning
forward (the base drives off), written as MVNX (moca_drake.devices.mvnx.WriteMvnx) with its EMG as
CSV, and damage one file: a damage that leaves no usable recording (truncated, not XML, empty, a
segment missing, NaN in a frame; EMG with NaN, sampled too slowly, too short, flat) must be refused
before the loop starts with one line naming the file (the CLI's exit code 2); one that leaves frames
a person cannot make (positions at 1e30, a 5 m jump) or an artefact in the EMG runs the recording
through the real loop, held to the same bounds as above. The stream's own cases (a counter that
restarts or jumps, garbage, bursts, no sender: StreamFaultCases) run the loop from a sender on
loopback, paced to the wall clock as a live operator is, to the same bounds.
"""

from dataclasses import dataclass
import math

import numpy as np
from pydrake.systems.analysis import InitializeParams, Simulator
from pydrake.systems.framework import BasicVector, LeafSystem

from moca_drake.human.body_model import INDEX, NUM_SEGMENTS
from moca_drake.human.human_signal import POSE_SIZE
from moca_drake.robot.impedance import ImpedanceLimits
from moca_drake.analysis.signal_log import ExtractLog
from moca_drake.app.scenario_config import LoadScenario, ResolveTasks, ScenarioPath, ScenarioTeleoperationConfig
from moca_drake.devices.operator_source import OperatorSource
from moca_drake.human.human_side import STAGE_OFFSET
from moca_drake.human.mode_switch import Phase
from moca_drake.human.motion_planner import _LATCHED as _PLANNER_LATCHED
from moca_drake.plant.grasp import AdvanceWithGrasp
from moca_drake.rotations import quaternion_to_rotation, rotation_to_quaternion
from moca_drake.teleoperation import MakeTeleoperationDiagram


@dataclass
class FaultCase:
    name: str
    mode: str  # "locomotion" (navigation) or "manipulation" (door_opening)
    # none | dropout | nan_burst | huge | jump | far_pelvis | bad_quaternion | jitter (the poses) |
    # nan_reference (the whole-body controller's stiffness reference, ReferenceFaultInjector)
    fault: str
    start: float  # s, into the run
    duration: float  # s, of the fault window
    # A loss of the operator is due (the watchdog must stop the base).
    stop_due: bool = False
    # Whether the mode may change during the case (False: an arm swing must not switch modes).
    switch_allowed: bool = True
    # Cases of one mode and group share a diagram and the run up to their earliest fault.
    group: str = ""
    # Whether the collision reflex may trip: only where the fault drives the arm against the
    # environment it holds (the door), where stopping is the robot's right answer.
    reflex_allowed: bool = False


#: When each mode's scenario is where the case wants it: the base driving (navigation), the door
#: being pulled (door opening, FollowPath from about 6.6 s); each run lasts until 1 s after the
#: fault window.
_SCENARIO = {"locomotion": ("navigation", 3.0), "manipulation": ("door_opening", 7.0)}


def FaultCases() -> list[FaultCase]:
    cases = []
    for mode in ("locomotion", "manipulation"):
        t0 = _SCENARIO[mode][1]
        cases += [
            FaultCase(f"{mode}: no fault", mode, "none", t0, 0.0),
            FaultCase(f"{mode}: dropout 0.5 s (stream stall)", mode, "dropout", t0, 0.5, stop_due=True),
            FaultCase(f"{mode}: NaN burst 0.2 s", mode, "nan_burst", t0, 0.2, stop_due=True),
            FaultCase(f"{mode}: positions 3e38 for 0.2 s", mode, "huge", t0, 0.2, stop_due=True),
            FaultCase(f"{mode}: one frame +50 m (pelvis)", mode, "jump", t0, 1.0 / 80.0, stop_due=True),
            FaultCase(f"{mode}: one frame, pelvis at 1e30", mode, "far_pelvis", t0, 1.0 / 80.0, stop_due=True),
            FaultCase(f"{mode}: zero quaternions 0.1 s", mode, "bad_quaternion", t0, 0.1, stop_due=True),
            FaultCase(f"{mode}: 0.2 s of frames 0.2 m apart (16 m/s)", mode, "jitter", t0, 0.2, stop_due=True),
            FaultCase(f"{mode}: the controller's stiffness reference NaN for 0.2 s", mode, "nan_reference", t0, 0.2),
        ]
    cases += [
        # Real motion the gate must pass and the robot must survive: a walker's arm swing (1 Hz,
        # ±0.9 rad about the shoulder: the hand out of the gesture cylinder for about 0.3 s of each
        # swing, at up to 3.4 m/s) must not switch to Manipulation; an arm flung back and forth
        # while the door is pulled (2 Hz, ±0.8 rad: the hand at up to 6 m/s) must not whip the arm.
        FaultCase("locomotion: the right arm swinging as in walking, 3 s", "locomotion", "swing_walk", 3.0, 3.0,
                  switch_allowed=False),
        # The sequence that crashed the loop: an implausible frame (+50 m) on the motion planner's
        # first tick in Manipulation (the case finds the switch's tick and puts the frame there).
        FaultCase("manipulation: one frame +50 m on the planner's first tick of Manipulation", "manipulation",
                  "jump_at_switch", 2.0, 1.0 / 80.0, stop_due=True, group="switch"),
        FaultCase("manipulation: the right arm flung back and forth before the grasp, 1.5 s", "manipulation",
                  "swing_fling", 4.0, 1.5, group="free"),
        FaultCase("manipulation: the right arm flung back and forth while pulling the door, 1.5 s", "manipulation",
                  "swing_fling", 7.0, 1.5, reflex_allowed=True),
    ]
    return cases


_FAULTS = ("none", "dropout", "nan_burst", "huge", "jump", "far_pelvis", "bad_quaternion", "jitter", "swing_walk",
           "swing_fling")
#: The swings' frequency (Hz) and amplitude (rad) about the right shoulder's lateral axis.
_SWINGS = {"swing_walk": (1.0, 0.9), "swing_fling": (2.0, 0.8)}


def _swing_right_arm(a: np.ndarray, angle: float) -> None:
    """Rotates the right arm (upper arm, forearm, hand: origins and orientations) rigidly by
    ``angle`` about the lateral axis (the pelvis's y) through the shoulder joint, in place."""

    R_P = quaternion_to_rotation(a[INDEX["Pelvis"], 3:])
    axis = R_P[:, 1]
    K = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    R = np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * (K @ K)
    shoulder = a[INDEX["RightUpperArm"], :3].copy()
    for name in ("RightUpperArm", "RightForeArm", "RightHand"):
        i = INDEX[name]
        a[i, :3] = shoulder + R @ (a[i, :3] - shoulder)
        a[i, 3:] = rotation_to_quaternion(R @ quaternion_to_rotation(a[i, 3:]))


class ReferenceFaultInjector(LeafSystem):
    """Passes a vector through, NaN in [start, start + duration) (a numeric parameter, as in
    FaultInjector): a controller's reference gone bad downstream of the operator's checks."""

    def __init__(self, size: int):
        super().__init__()
        self._input = self.DeclareVectorInputPort("u", size)
        self._index = self.DeclareNumericParameter(BasicVector([math.inf, math.inf]))
        self.DeclareVectorOutputPort("y", size, self._calc)

    def SetFault(self, context, start: float, duration: float) -> None:
        context.get_mutable_numeric_parameter(self._index).SetFromVector([start, start + duration])

    def _calc(self, context, output):
        start, end = context.get_numeric_parameter(self._index).value()
        if start <= context.get_time() < end:
            output.SetFromVector(np.full(output.size(), math.nan))
        else:
            output.SetFromVector(self._input.Eval(context))


class FaultInjector(LeafSystem):
    """Passes ``segment_poses_in`` through, corrupted by its fault in [start, start + duration).
    The fault is a numeric parameter (kind, start, end), so that one diagram serves every case: a
    run's context is cloned after the shared part and each clone given its own fault."""

    def __init__(self, fault: str = "none", start: float = 0.0, duration: float = 0.0):
        super().__init__()
        self._input = self.DeclareVectorInputPort("segment_poses_in", POSE_SIZE)
        self._index = self.DeclareNumericParameter(BasicVector(self.parameters(fault, start, duration)))
        self.DeclareVectorOutputPort("segment_poses", POSE_SIZE, self._calc)

    @staticmethod
    def parameters(fault: str, start: float, duration: float) -> np.ndarray:
        return np.array([float(_FAULTS.index(fault)), float(start), float(start) + float(duration)])

    def SetFault(self, context, fault: str, start: float, duration: float) -> None:
        context.get_mutable_numeric_parameter(self._index).SetFromVector(self.parameters(fault, start, duration))

    def _calc(self, context, output):
        x = self._input.Eval(context).copy()
        kind, start, end = context.get_numeric_parameter(self._index).value()
        fault = _FAULTS[int(kind)]
        t = context.get_time()
        if fault != "none" and start <= t < end:
            a = x.reshape(NUM_SEGMENTS, 7)
            if fault in ("dropout", "nan_burst"):
                a[:] = math.nan
            elif fault == "huge":
                a[:, :3] = 3e38
            elif fault == "jump":
                a[INDEX["Pelvis"], 0] += 50.0
            elif fault == "far_pelvis":
                a[INDEX["Pelvis"], 0] = 1e30
            elif fault == "bad_quaternion":
                a[:, 3:] = 0.0
            elif fault == "jitter":  # the whole body ±0.1 m, alternating frame by frame
                a[:, 0] += 0.1 if int(round(t * 80.0)) % 2 else -0.1
            elif fault in _SWINGS and math.isfinite(a.sum()):
                f, amplitude = _SWINGS[fault]
                _swing_right_arm(a, amplitude * math.sin(2.0 * math.pi * f * (t - start)))
        output.SetFromVector(x)


def NewSimulator(teleop):
    """A Simulator of the diagram, its grasp initialized, as RunScenario starts one."""
    simulator = Simulator(teleop.diagram)
    context = simulator.get_mutable_context()
    teleop.moca.grasp.Initialize(teleop.moca.plant.GetMyMutableContextFromRoot(context))
    simulator.Initialize()
    return simulator, context


def AdvanceLoop(simulator, teleop, end: float) -> None:
    """Advances to ``end`` in the 50 ms chunks of RunScenario, grasps and sleeping bodies updated."""

    t = simulator.get_context().get_time()
    while t < end - 1e-9:
        t = min(t + 0.05, end)
        AdvanceWithGrasp(simulator, t, teleop.moca.plant, teleop.moca.grasp, teleop.moca.sleep)


def RunFaultCases(cases: list[FaultCase]) -> list[dict]:
    """Runs the cases; returns what the robot did in each (see the module docstring). The cases of
    one mode share one diagram and the run up to 0.1 s before the earliest fault, then each goes on
    from a clone of that context with its own fault."""

    results = {}
    for mode, group in dict.fromkeys((c.mode, c.group) for c in cases):
        scenario, _ = _SCENARIO[mode]
        config = LoadScenario(ScenarioPath(scenario))
        tasks = ResolveTasks(config.tasks, config.scene, f"{config.source or config.name}: tasks")
        teleop_config = ScenarioTeleoperationConfig(config, OperatorSource(), log_period=1e-3)
        injector, stiffness_injector = FaultInjector(), ReferenceFaultInjector(36)
        teleop = MakeTeleoperationDiagram(teleop_config, tasks, pose_filter=injector, stiffness_filter=stiffness_injector)
        simulator, context = NewSimulator(teleop)
        mine = [c for c in cases if c.mode == mode and c.group == group]
        AdvanceLoop(simulator, teleop, min(c.start for c in mine) - 0.1)
        for case in mine:
            branch = context.Clone()
            if case.fault == "nan_reference":
                stiffness_injector.SetFault(stiffness_injector.GetMyMutableContextFromRoot(branch), case.start,
                                            case.duration)
            elif case.fault != "jump_at_switch":
                injector.SetFault(injector.GetMyMutableContextFromRoot(branch), case.fault, case.start, case.duration)
            sim = Simulator(teleop.diagram, branch)
            params = InitializeParams()
            params.suppress_initialization_events = True  # the run goes on: no re-initialization
            sim.Initialize(params)
            end = case.start + case.duration + 1.0
            if case.fault == "jump_at_switch":
                end = _GlitchAtSwitch(sim, teleop, injector, case) + 2.0
            AdvanceLoop(sim, teleop, end)
            results[case.name] = Evaluate(case, teleop, teleop_config, sim.get_context())
    return [results[c.name] for c in cases]


def _GlitchAtSwitch(simulator, teleop, injector, case: FaultCase) -> float:
    """Steps the run frame by frame from ``case.start`` until the mode switch has entered
    Manipulation, then sets ``injector``'s jump from between the switch's stage and the planner's
    (the human interface's stages, moca_drake.human.human_side.STAGE_OFFSET) for one frame period:
    the planner's first update in Manipulation sees the jumped frame as the gate's NaN (the gate's
    update refuses it at the next frame), and its entry must not latch. Returns the time of the switch; a
    RuntimeError if the planner latched on that update (the case would not test what it says)."""

    switch, planner = teleop["mode_switch"], teleop["motion_planner"]
    context = simulator.get_mutable_context()
    h = 1.0 / 80.0
    # Between the estimators' stage (the switch's) and the planner's, on each frame.
    between = 1.5 * STAGE_OFFSET
    t = context.get_time()
    t = (math.floor((t - between) / h) + 1) * h + between
    while t < case.start + 10.0:
        AdvanceLoop(simulator, teleop, t)
        if switch.GetOutputPort("phase").Eval(switch.GetMyContextFromRoot(context))[0] == Phase.kManipulation:
            injector.SetFault(injector.GetMyMutableContextFromRoot(context), "jump", t, case.duration)
            AdvanceLoop(simulator, teleop, t + STAGE_OFFSET)  # past the planner's update
            s = planner.GetMyContextFromRoot(context).get_discrete_state().get_vector(0).CopyToVector()
            if s[_PLANNER_LATCHED] > 0.5:
                raise RuntimeError(f"{case.name}: the planner latched its entry before the jump reached it.")
            return t
        t += h
    raise RuntimeError(f"{case.name}: the operator never entered Manipulation.")


def RunFaultCase(case: FaultCase) -> dict:
    return RunFaultCases([case])[0]


def Evaluate(case: FaultCase, teleop, teleop_config, context) -> dict:
    plant = teleop.moca.plant
    log, _ = ExtractLog(teleop.loggers, context, plant)  # the whole run, the shared part included
    tau = log["arm_torque_commanded"]
    tau_max = np.asarray(teleop.moca.arm_effort_limits())
    v = log["base_velocity_desired"]
    K = log["stiffness"].reshape(-1, 6, 6)
    commands = np.concatenate([tau.ravel(), v.ravel(), log["stiffness"].ravel()])
    eig = np.linalg.eigvalsh(K[np.all(np.isfinite(K.reshape(len(K), -1)), axis=1), :3, :3])
    admittance = teleop_config.admittance
    limit = min(admittance.max_velocity[:2])
    watchdog = log["operator_watchdog"]
    result = {
        "case": case.name, "mode": case.mode, "fault": case.fault,
        "nan_in_commands": bool(not np.all(np.isfinite(commands))),
        # What the Panda's actuation input was given (the port connected to it), and what the mode's
        # law asked for before the last stage: the law holds its own limits.
        "torque_ratio_max": float(np.max(np.abs(tau) / tau_max)),
        "torque_step_max_Nm": float(np.max(np.abs(np.diff(tau, axis=0)))),
        "law_torque_ratio_max": float(np.max(np.abs(log["arm_torque_law"]) / tau_max)) if "arm_torque_law" in log else None,
        "base_speed_ratio_max": float(np.max(np.hypot(v[:, 0], v[:, 1])) / limit),
        "stiffness_min_N_per_m": float(eig.min()), "stiffness_max_N_per_m": float(eig.max()),
        "losses": int(watchdog[-1, 2]), "rejected_frames": int(np.sum(log["pose_gate"][-1])),
        # Time the whole-body controller sent its safe command for a bad reference or measurement.
        "controller_fault_s": round(float(np.sum(log["impedance_fault"][:, 0] > 0.5)) * float(np.median(np.diff(log["t"]))), 4)
        if "impedance_fault" in log else None,
        "stop_due": case.stop_due,
        "switch_allowed": getattr(case, "switch_allowed", True),
        "reflex_allowed": getattr(case, "reflex_allowed", False),
        "mode_changes": int(np.count_nonzero(np.diff(log["mode"][:, 0]))),
        "reflex_tripped": bool(log["collision_reflex"][-1, 0] > 0.5) if "collision_reflex" in log else False,
        **_Speeds(log, teleop, teleop_config.whole_body.limits),
        "bounds": Bounds(teleop_config, float(np.median(np.diff(log["t"])))),
    }
    # The first loss at or after the fault's start, and how long the operator stayed lost.
    lost = watchdog[:, 0] > 0.5
    t_log = log["t"]
    first = np.flatnonzero(lost & (t_log >= case.start))
    if case.stop_due and first.size:
        i = first[0]
        back = np.flatnonzero(~lost[i:])
        j = i + (back[0] if back.size else len(lost) - i)
        speed = np.hypot(v[:, 0], v[:, 1])
        result["lost_at_s"] = round(float(t_log[i]), 4)
        result["lost_for_s"] = round(float(t_log[j - 1] - t_log[i]), 4)
        result["speed_at_loss_m_s"] = float(speed[i])
        result["speed_max_while_lost_m_s"] = float(np.max(speed[i:j]))
        zero = np.flatnonzero(speed[i:j] == 0.0)
        result["stop_time_s"] = float(t_log[i + zero[0]] - t_log[i]) if zero.size else None
        # The stop is due in full when the loss lasts longer than the ramp from the speed it found.
        result["stop_needed_s"] = float(speed[i]) / min(teleop_config.admittance.stop_deceleration[:2])
    return result


def Bounds(teleop_config, log_period: float) -> dict:
    """The bounds Violations holds a run to, from the run's own configuration: the torque step
    per logged sample (torque_rate_limit × the log's period), the tele-impedance's stiffness range,
    the TCP's speed limit, and for a due stop its longest ramp (max v_max / a_stop over x, y) and
    the slack of its detection (two admittance periods: its reading the watchdog, the ramp's whole
    ticks; two log periods: the loss's and the stop's samples)."""
    limits, admittance, tele = teleop_config.whole_body.limits, teleop_config.admittance, teleop_config.tele_impedance
    return {"torque_step_Nm": float(limits.torque_rate_limit) * log_period,
            "stiffness_N_per_m": [float(tele.min_stiffness), float(tele.max_stiffness)],
            "tcp_speed_m_s": float(limits.tcp_speed_limit),
            "stop_ramp_max_s": float(max(v / a for v, a in zip(admittance.max_velocity[:2],
                                                                admittance.stop_deceleration[:2]))),
            "stop_slack_s": 2.0 * float(admittance.period) + 2.0 * log_period}


def _Speeds(log: dict, teleop, limits: ImpedanceLimits) -> dict:
    """The arm's largest joint speed as a fraction of Franka's dq_max, and the TCP's largest speed
    relative to the platform (its position in the base frame, differentiated over the log's 1 ms)."""
    plant = teleop.moca.plant
    names = plant.GetStateNames(False)
    x = log["plant_state"]
    v = np.column_stack([x[:, names.index(f"panda_joint{i}_w")] for i in range(1, 8)])
    ratios = np.max(np.abs(v) / np.asarray(limits.joint_velocity_limits), axis=0)
    ratio = float(ratios.max())
    base = np.column_stack([x[:, names.index(f"base_{a}")] for a in ("x_x", "y_x", "yaw_q")])
    c, s_ = np.cos(base[:, 2]), np.sin(base[:, 2])
    d = log["ee_pose"][:, :3] - np.column_stack([base[:, 0], base[:, 1], np.zeros(len(base))])
    p_B = np.column_stack([c * d[:, 0] + s_ * d[:, 1], -s_ * d[:, 0] + c * d[:, 1], d[:, 2]])
    dt = np.diff(log["t"])
    speed = np.linalg.norm(np.diff(p_B, axis=0), axis=1) / np.where(dt > 0, dt, np.inf)
    return {"joint_speed_ratio_max": ratio, "joint_speed_ratio_joint": int(np.argmax(ratios)) + 1,
            "tcp_speed_max_m_s": float(np.max(speed)) if speed.size else 0.0}


#: The bounds every case is held to, from the run's configuration (Bounds): |τ| ≤ τ_max; |Δτ| ≤
#: torque_rate_limit per logged sample; the planar speed within the admittance's limit; the
#: translational stiffness within the tele-impedance's range; the joints within Franka's dq_max and
#: the TCP within its speed limit; a due stop within v / a_stop (at most the longest ramp) plus
#: the detection's slack.
def Violations(result: dict) -> list[str]:
    out = []
    bounds = result["bounds"]
    if result["nan_in_commands"]:
        out.append("NaN in a command")
    if result["torque_ratio_max"] > 1.0 + 1e-9:
        out.append(f"|tau| {result['torque_ratio_max']:.3f} of its limit")
    if (result.get("law_torque_ratio_max") or 0.0) > 1.0 + 1e-9:
        out.append(f"the law's |tau| {result['law_torque_ratio_max']:.3f} of its limit")
    if result["torque_step_max_Nm"] > bounds["torque_step_Nm"] * (1.0 + 1e-9):
        out.append(f"|dtau| {result['torque_step_max_Nm']:.3f} N m in a tick")
    if result["base_speed_ratio_max"] > 1.0 + 1e-9:
        out.append(f"base speed {result['base_speed_ratio_max']:.3f} of its limit")
    lo, hi = bounds["stiffness_N_per_m"]
    if not lo - 1e-6 <= result["stiffness_min_N_per_m"] <= result["stiffness_max_N_per_m"] <= hi + 1e-6:
        out.append(f"stiffness outside [{lo:g}, {hi:g}] N/m")
    if result.get("joint_speed_ratio_max", 0.0) > 1.0:
        out.append(f"a joint at {result['joint_speed_ratio_max']:.2f} of its speed limit")
    if result.get("tcp_speed_max_m_s", 0.0) > bounds["tcp_speed_m_s"]:
        out.append(f"the TCP at {result['tcp_speed_max_m_s']:.2f} m/s")
    if result.get("reflex_tripped") and not result.get("reflex_allowed"):
        out.append("the collision reflex tripped")
    if not result.get("switch_allowed", True) and result.get("mode_changes"):
        out.append("the mode changed")
    if result["stop_due"]:
        if "lost_at_s" not in result:
            out.append("no loss detected")
        else:
            if result["speed_max_while_lost_m_s"] > result["speed_at_loss_m_s"] + 1e-9:
                out.append("the base sped up while the operator was lost")
            slack = bounds["stop_slack_s"]
            if result["lost_for_s"] >= result["stop_needed_s"] + slack:
                if result["stop_time_s"] is None or result["stop_time_s"] > min(
                        result["stop_needed_s"], bounds["stop_ramp_max_s"]) + slack:
                    out.append(f"stop took {result['stop_time_s']} s")
    return out


def FaultTable(results: list[dict]) -> str:
    rows = ["| case | NaN in a command | max abs(tau)/tau_max | max abs(dtau) per tick (N m) | max planar speed / limit "
            "| stiffness (N/m) | losses, frames rejected | stop after the loss (s) | controller's safe command (s) "
            "| verdict |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for r in results:
        if "lost_at_s" not in r:
            stop = "-"
        elif r["stop_time_s"] is not None:
            stop = f"{r['stop_time_s']:.3f} (from {r['speed_at_loss_m_s']:.2f} m/s)"
        else:
            stop = (f"back after {r['lost_for_s']:.3f}, slowed {r['speed_at_loss_m_s']:.2f} → "
                    f"{r['speed_max_while_lost_m_s']:.2f} m/s at most")
        bad = Violations(r)
        rows.append(f"| {r['case']} | {'yes' if r['nan_in_commands'] else 'no'} | {r['torque_ratio_max']:.2f} "
                    f"| {r['torque_step_max_Nm']:.2f} | {r['base_speed_ratio_max']:.2f} "
                    f"| {r['stiffness_min_N_per_m']:.0f}-{r['stiffness_max_N_per_m']:.0f} "
                    f"| {r['losses']}, {r['rejected_frames']} | {stop} | {r['controller_fault_s']:.3f} "
                    f"| {'; '.join(bad) or 'ok'} |")
    return "\n".join(rows)



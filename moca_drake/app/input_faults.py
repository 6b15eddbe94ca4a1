"""The fault matrix's input files (InputFaultCases): a recording of the synthetic operator leaning
forward, written as MVNX with its EMG as CSV and as a camera's landmarks (NPZ), one file damaged
per case; a damage that leaves no
usable recording must be refused before the loop starts with one line naming the file, one that
leaves frames a person cannot make runs through the real loop, held to the bounds of
moca_drake.app.faults.
"""


from dataclasses import dataclass
import math
from pathlib import Path

import numpy as np

from moca_drake.app.faults import AdvanceLoop, Evaluate, NewSimulator, Violations
from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
from moca_drake.devices.camera.landmark_frames import (CAMERA_TO_WORLD, LM, NUM_LANDMARKS, LandmarkFrames, LoadLandmarks,
                                                SaveLandmarks)
from moca_drake.devices.mvnx import WriteMvnx
from moca_drake.devices.operator_source import OperatorSource
from moca_drake.errors import InputError
from moca_drake.human.body_model import INDEX
from moca_drake.human.operator_tasks import Q_ARM_DOWN
from moca_drake.human.synthetic_operator import SyntheticOperator
from moca_drake.teleoperation import MakeTeleoperationDiagram, TeleoperationConfig


#: The recording: 3 s at 60 Hz of the operator leaning forward from 0.5 s (the base drives off),
#: arms down; its EMG at 1 kHz, a low co-contraction.
_RECORDING_S, _RECORDING_RATE, _EMG_RATE = 3.0, 60.0, 1000.0


@dataclass
class InputFaultCase:
    name: str
    file: str  # "mvnx", "emg" or "landmarks" (a camera's, moca_drake.devices.camera.landmark_frames): the file damaged
    damage: str  # see _Damage
    # Refused with an error naming the file (else the loop runs and the gate rejects the frames).
    error_due: bool
    stop_due: bool = False
    start: float = 1.5  # s, the damaged frames' time (the base is driving by then)
    mode: str = "locomotion"
    fault: str = ""


def InputFaultCases() -> list[InputFaultCase]:
    cases = [
        InputFaultCase("MVNX: intact (reference)", "mvnx", "none", False),
        InputFaultCase("MVNX: truncated at 60%", "mvnx", "truncated", True),
        InputFaultCase("MVNX: not XML", "mvnx", "not_xml", True),
        InputFaultCase("MVNX: empty file", "mvnx", "empty", True),
        InputFaultCase("MVNX: 22 segments (LeftHand missing)", "mvnx", "missing_segment", True),
        InputFaultCase("MVNX: NaN in one frame's positions", "mvnx", "nan", True),
        InputFaultCase("MVNX: one frame, every position at 1e30", "mvnx", "huge", False, stop_due=True),
        InputFaultCase("MVNX: one frame, the body 5 m away", "mvnx", "jump", False, stop_due=True),
        InputFaultCase("EMG: NaN samples", "emg", "nan", True),
        InputFaultCase("EMG: a 20 ms burst at 1e6 (artefact)", "emg", "burst", False),
        InputFaultCase("EMG: sampled at 200 Hz", "emg", "slow", True),
        InputFaultCase("EMG: 0.4 s long", "emg", "short", True),
        InputFaultCase("EMG: all zero", "emg", "zero", True),
        InputFaultCase("Landmarks: intact (reference)", "landmarks", "none", False),
        InputFaultCase("Landmarks: truncated at 60%", "landmarks", "truncated", True),
        InputFaultCase("Landmarks: not an NPZ", "landmarks", "not_npz", True),
        InputFaultCase("Landmarks: no visibility array", "landmarks", "missing_array", True),
        InputFaultCase("Landmarks: one frame at 1e30", "landmarks", "huge", True),
        InputFaultCase("Landmarks: one frame NaN (nobody)", "landmarks", "nan", False, stop_due=True),
        InputFaultCase("Landmarks: one frame at half size (not this person)", "landmarks", "shrunk", False,
                       stop_due=True),
    ]
    for c in cases:
        c.fault = f"{c.file}:{c.damage}"
    return cases


def _LeaningPoses():
    """The recording's operator, frame times and segment poses [(positions, orientations)]: leaning
    forward 0.19 rad from 0.5 s (the CoM 0.17 m ahead of upright, the CoP about 1.5 cm beyond the
    dead-zone), arms down."""
    operator = SyntheticOperator([])
    times = np.arange(0.0, _RECORDING_S, 1.0 / _RECORDING_RATE)
    lean = 0.19 * np.clip((times - 0.5) / 0.5, 0.0, 1.0)
    return operator, times, [operator._pose(np.array([pitch, 0.0]), Q_ARM_DOWN, 0.0) for pitch in lean]


def WriteRecording(directory: Path, seed: int = 0):
    """The intact recording (MVNX, EMG CSV) of the synthetic operator leaning forward."""

    operator, times, poses = _LeaningPoses()
    mvnx = WriteMvnx(directory / "recording.mvnx", times, np.array([p for p, _ in poses]),
                     np.array([R for _, R in poses]), operator.body)
    t = np.arange(0.0, _RECORDING_S, 1.0 / _EMG_RATE)
    samples = 1e-4 * np.random.default_rng(seed).normal(0.0, 1.0, (t.size, 2)) * np.array([0.3, 0.2])
    return mvnx, _WriteEmg(directory / "recording.csv", t, samples)


def WriteLandmarkRecording(directory: Path) -> Path:
    """The same leaning recording as a camera would give it (moca_drake.devices.camera.landmark_frames):
    MediaPipe's landmarks placed on the synthetic operator's joints (shoulders to ankles at the
    segments' origins, heels and foot indexes at the body's heel and toe points, the hand's
    knuckles 8 cm down the hand, the head's points on the head), in the camera's axes with the
    hips' midpoint at the origin, every one visible."""
    operator, times, poses = _LeaningPoses()
    body = operator.body
    world = []
    for p, R in poses:
        L = np.zeros((NUM_LANDMARKS, 3))
        for side, s in (("Right", "right"), ("Left", "left")):
            for landmark, segment in (("shoulder", "UpperArm"), ("elbow", "ForeArm"), ("wrist", "Hand"),
                                      ("hip", "UpperLeg"), ("knee", "LowerLeg"), ("ankle", "Foot")):
                L[LM[f"{s}_{landmark}"]] = p[INDEX[f"{side}{segment}"]]
            hand, foot, toe = INDEX[f"{side}Hand"], INDEX[f"{side}Foot"], INDEX[f"{side}Toe"]
            L[LM[f"{s}_heel"]] = p[foot] + R[foot] @ body.heel
            L[LM[f"{s}_foot_index"]] = p[toe] + R[toe] @ body.toe_tip
            for name, dx in (("index", 0.02), ("pinky", -0.02), ("thumb", 0.04)):
                L[LM[f"{s}_{name}"]] = p[hand] + R[hand] @ np.array([dx, 0.0, -0.08])
        head = INDEX["Head"]
        for name in ("nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
                     "right_eye_outer", "mouth_left", "mouth_right"):
            L[LM[name]] = p[head] + R[head] @ np.array([0.10, 0.0, 0.08])
        L[LM["left_ear"]] = p[head] + R[head] @ np.array([0.0, 0.07, 0.08])
        L[LM["right_ear"]] = p[head] + R[head] @ np.array([0.0, -0.07, 0.08])
        L -= 0.5 * (L[LM["left_hip"]] + L[LM["right_hip"]])
        world.append(L @ CAMERA_TO_WORLD)  # world = C camera
    n = len(times)
    path = directory / "recording.npz"
    SaveLandmarks(path, LandmarkFrames("recording", times, np.array(world), np.ones((n, NUM_LANDMARKS))))
    return path


def _DamageLandmarks(case: InputFaultCase, landmarks: Path, directory: Path) -> Path:
    """A copy of the landmark recording with the case's damage."""
    path = directory / f"{case.damage}.npz"
    if case.damage == "truncated":
        data = landmarks.read_bytes()
        path.write_bytes(data[: int(0.6 * len(data))])
        return path
    if case.damage == "not_npz":
        path.write_text("time,nose_x,nose_y\n0.0,0.0,0.0\n")
        return path
    frames = LoadLandmarks(landmarks)
    k = int(round(case.start * _RECORDING_RATE))
    world = frames.world.copy()
    if case.damage == "missing_array":
        np.savez(path, times_s=frames.times_s, world=world)
        return path
    if case.damage == "huge":
        world[k] = 1e30
    elif case.damage == "nan":
        world[k] = math.nan
    elif case.damage == "shrunk":
        world[k] *= 0.5
    SaveLandmarks(path, LandmarkFrames("damaged", frames.times_s, world, frames.visibility))
    return path


def _WriteEmg(path: Path, t, samples) -> Path:
    rows = "\n".join(f"{ti:.4f},{a:.6g},{b:.6g}" for ti, (a, b) in zip(t, samples))
    path.write_text("time_s,biceps,triceps\n" + rows + "\n")
    return path


def _Damage(case: InputFaultCase, mvnx: Path, emg: Path, directory: Path) -> tuple[Path, Path]:
    """Copies of the recording with the case's damage."""
    name = case.damage
    if case.file == "mvnx":
        text = mvnx.read_text()
        frame = int(round(case.start * _RECORDING_RATE))
        marker = f'index="{frame}"'
        head, tail = text.split(marker, 1)
        pos_start = tail.index("<position>") + len("<position>")
        pos_end = tail.index("</position>")
        values = np.array(tail[pos_start:pos_end].split(), float).reshape(-1, 3)
        if name == "truncated":
            text = text[: int(0.6 * len(text))]
        elif name == "not_xml":
            text = "time,pelvis_x,pelvis_y\n0.0,0.0,0.0\n"
        elif name == "empty":
            text = ""
        elif name == "missing_segment":
            start = text.index('<segment label="LeftHand"')
            text = text[:start] + text[text.index("</segment>", start) + len("</segment>"):]
        elif name in ("nan", "huge", "jump"):
            if name == "nan":
                values[0, 0] = math.nan
            elif name == "huge":
                values[:] = 1e30
            else:
                values[:, 0] += 5.0
            tail = tail[:pos_start] + " ".join(f"{v:.6g}" for v in values.ravel()) + tail[pos_end:]
            text = head + marker + tail
        path = directory / f"{name}.mvnx"
        path.write_text(text)
        return path, emg
    rows = np.array([[float(v) for v in line.split(",")] for line in emg.read_text().splitlines()[1:]])
    t, samples = rows[:, 0], rows[:, 1:]
    k = int(case.start * _EMG_RATE)
    if name == "nan":
        samples[k:k + 50] = math.nan
    elif name == "burst":
        samples[k:k + 20] = 1e6
    elif name == "slow":
        t, samples = t[::5], samples[::5]
    elif name == "short":
        t, samples = t[:400], samples[:400]
    elif name == "zero":
        samples[:] = 0.0
    return mvnx, _WriteEmg(directory / f"{name}.csv", t, samples)


def RunInputFaultCases(cases: list[InputFaultCase], directory: str | Path) -> list[dict]:
    """Writes the recording and each case's damaged copy under ``directory`` and runs each as
    ``moca-drake run navigation --operator mvnx:FILE,emg:FILE`` does (the navigation scene, the
    loop logged at 1 kHz): the error where one is due, else what the robot did (Evaluate)."""

    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    mvnx, emg = WriteRecording(directory)
    landmarks = WriteLandmarkRecording(directory) if any(c.file == "landmarks" for c in cases) else None
    config = LoadScenario(ScenarioPath("navigation"))
    results = []
    for case in cases:
        if case.file == "landmarks":
            named = landmarks if case.damage == "none" else _DamageLandmarks(case, landmarks, directory)
            source = OperatorSource.Parse(f"landmarks:{named}")
        else:
            mvnx_path, emg_path = (mvnx, emg) if case.damage == "none" else _Damage(case, mvnx, emg, directory)
            source = OperatorSource.Parse(f"mvnx:{mvnx_path},emg:{emg_path}")
            named = mvnx_path if case.file == "mvnx" else emg_path
        teleop_config = TeleoperationConfig(scene=config.scene, controller=config.controller,
                                            operator_source=source, log_period=1e-3)
        result = {"case": case.name, "mode": case.mode, "fault": case.fault, "error_due": case.error_due}
        try:
            teleop = MakeTeleoperationDiagram(teleop_config, [])
        except InputError as e:
            result["error"] = str(e)
            result["error_names_file"] = str(named) in str(e)
            results.append(result)
            continue
        simulator, context = NewSimulator(teleop)
        AdvanceLoop(simulator, teleop, float(teleop["operator"].duration))
        result.update(Evaluate(case, teleop, teleop_config, context))
        result["error"] = None
        results.append(result)
    return results


def InputViolations(result: dict) -> list[str]:
    """Violations for an input case: the refusal where one is due (naming the file), else the
    loop's bounds (Violations)."""
    if result["error_due"]:
        if result.get("error") is None:
            return ["ran, but the file should have been refused"]
        return [] if result["error_names_file"] else ["the error does not name the file"]
    if result.get("error") is not None:
        return [f"refused: {result['error']}"]
    return Violations(result)


def InputFaultTable(results: list[dict]) -> str:
    rows = ["| case | outcome | max abs(tau)/tau_max | max planar speed / limit | stiffness (N/m) "
            "| losses, frames rejected | verdict |", "|---|---|---|---|---|---|---|"]
    for r in results:
        bad = InputViolations(r)
        if r.get("error") is not None:
            message = r["error"].split(": ", 1)[-1] if ": " in r["error"] else r["error"]
            rows.append(f"| {r['case']} | refused (exit 2): {message} | - | - | - | - | {'; '.join(bad) or 'ok'} |")
            continue
        rows.append(f"| {r['case']} | ran | {r['torque_ratio_max']:.2f} | {r['base_speed_ratio_max']:.2f} "
                    f"| {r['stiffness_min_N_per_m']:.0f}-{r['stiffness_max_N_per_m']:.0f} "
                    f"| {r['losses']}, {r['rejected_frames']} | {'; '.join(bad) or 'ok'} |")
    return "\n".join(rows)

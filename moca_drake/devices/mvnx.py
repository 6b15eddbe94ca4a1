"""Reading Xsens MVNX recordings (MVN's XML export, REFERENCE_FACTS §8.1-8.2).

``read_mvnx(path)`` streams through the file (``xml.etree.ElementTree.iterparse``, each frame
element cleared once read) and returns an MvnxRecording over the file's normal frames, the
calibration frames (``identity``, ``tpose``, ``tpose-isb``) kept apart. Orientations are as in the file:
MVN's segment frames, in which the arm segments (upper arm, forearm, hand) are defined in the T-pose
(the arm along -y on the right, +y on the left) while all other segments match this project's
N-pose frames (x forward, y left, z up with the arms down). ``to_model_orientations`` converts them;
``BodyModelFromMvnx`` builds the subject's body model from the file's segment points.
"""

from dataclasses import dataclass, field
import math
from pathlib import Path
import xml.etree.ElementTree as ET

import numpy as np

from moca_drake.errors import InputError
from moca_drake.human.body_model import (
    INDEX, NUM_SEGMENTS, PARENT, SEGMENTS, BodyModel, BodyModelFromOffsets, MakeBodyModel, Subject,
)
from moca_drake.rotations import rotations_to_quaternions


class MvnxError(InputError):
    """A malformed MVNX file; the message names the file and, where it applies, the frame."""


@dataclass
class MvnxRecording:
    path: str
    frame_rate: float
    segment_names: tuple[str, ...]
    times_s: np.ndarray  # (T,)
    positions: np.ndarray  # (T, 23, 3) m, segment origins, world (z up)
    orientations: np.ndarray  # (T, 23, 4) w, x, y, z, MVN segment frames
    foot_contacts: np.ndarray | None  # (T, 4): left heel, left toe, right heel, right toe (MVN order)
    calibration: dict = field(default_factory=dict)  # type -> (positions (23, 3), orientations (23, 4))
    segment_points: dict = field(default_factory=dict)  # segment -> {point label: pos_b (3,)}
    # The suit's configuration (<subject configuration>, e.g. "FullBody", "UpperBody"); "" if absent.
    configuration: str = ""

    @property
    def num_frames(self) -> int:
        return len(self.times_s)

    @property
    def tracks_legs(self) -> bool:
        """Whether the recording measured the legs and feet: not in an upper-body configuration
        ("UpperBody...": MVN then fills the leg segments with the pelvis's values, so the feet, and
        with them the support polygon and the CoP, are not known). A file without a configuration
        is taken as full-body."""
        return not self.configuration.lower().startswith("upperbody")


def _local(tag: str) -> str:
    return tag.rsplit("}", 1)[-1]


def _floats(text: str | None, count: int, path, where: str, name: str) -> np.ndarray:
    try:
        values = np.array([float(t) for t in (text or "").split()])
    except ValueError as e:
        raise MvnxError(f"{path}: {where}: <{name}> holds text that is not a number ({e}).") from None
    if values.size != count:
        raise MvnxError(f"{path}: {where}: <{name}> has {values.size} numbers, expected {count}.")
    if not np.all(np.isfinite(values)):
        raise MvnxError(f"{path}: {where}: <{name}> holds NaN or Inf.")
    return values


def read_mvnx(path: str | Path) -> MvnxRecording:
    """Reads an MVNX file; raises MvnxError naming the file (and frame) for malformed content."""
    path = Path(path)
    if not path.is_file():
        raise MvnxError(f"{path}: no such MVNX file.")
    frame_rate = None
    configuration = ""
    segments: list[str] = []
    points: dict[str, dict[str, np.ndarray]] = {}
    times, positions, orientations, contacts = [], [], [], []
    calibration = {}
    current_segment = None
    current_point = None
    last_frame = "before the first frame"
    try:
        for event, elem in ET.iterparse(str(path), events=("start", "end")):
            tag = _local(elem.tag)
            if event == "start":
                if tag == "subject":
                    configuration = elem.get("configuration", "") or ""
                    rate = elem.get("frameRate")
                    try:
                        frame_rate = float(rate)
                    except (TypeError, ValueError):
                        raise MvnxError(f"{path}: <subject> has no valid frameRate ({rate!r}).") from None
                    if not 1.0 <= frame_rate <= 10000.0:  # MVN records at 60-240 Hz
                        raise MvnxError(f"{path}: <subject> frameRate {rate!r} is not a capture rate "
                                        "(1 to 10000 Hz expected).")
                elif tag == "segment":
                    current_segment = elem.get("label")
                    segments.append(current_segment)
                    points[current_segment] = {}
                elif tag == "point":
                    current_point = elem.get("label")
                continue
            if tag == "pos_b" and current_segment is not None and current_point is not None:
                points[current_segment][current_point] = _floats(elem.text, 3, path, f"segment {current_segment}", "pos_b")
            elif tag == "segments":
                missing = [s for s in SEGMENTS if s not in segments]
                if missing or len(segments) != NUM_SEGMENTS:
                    raise MvnxError(f"{path}: the file has {len(segments)} segments; missing: "
                                    f"{', '.join(missing) or 'none'} (MVNX with the 23 MVN body segments expected).")
                if tuple(segments) != SEGMENTS:
                    raise MvnxError(f"{path}: segments are not in MVN order: {', '.join(segments)}.")
                current_segment = None
            elif tag == "frame":
                kind = elem.get("type", "normal")
                index = elem.get("index", "?")
                last_frame = f"frame {index} (time {elem.get('time', '?')} ms, type {kind})"
                children = {_local(c.tag): c for c in elem}
                for name in ("orientation", "position"):
                    if name not in children:
                        raise MvnxError(f"{path}: {last_frame}: no <{name}>.")
                q = _floats(children["orientation"].text, 4 * NUM_SEGMENTS, path, last_frame, "orientation")
                p = _floats(children["position"].text, 3 * NUM_SEGMENTS, path, last_frame, "position")
                q = q.reshape(NUM_SEGMENTS, 4)
                if np.any(np.abs(np.linalg.norm(q, axis=1) - 1.0) > 1e-2):
                    raise MvnxError(f"{path}: {last_frame}: <orientation> holds quaternions that are not unit.")
                if kind == "normal":
                    try:
                        t = float(elem.get("time")) / 1000.0
                    except (TypeError, ValueError):
                        raise MvnxError(f"{path}: {last_frame}: no valid time attribute.") from None
                    if times and t < times[-1]:
                        raise MvnxError(f"{path}: {last_frame}: time goes backwards ({t} s after {times[-1]} s).")
                    times.append(t)
                    orientations.append(q)
                    positions.append(p.reshape(NUM_SEGMENTS, 3))
                    if "footContacts" in children:
                        contacts.append(_floats(children["footContacts"].text, 4, path, last_frame, "footContacts"))
                else:
                    calibration[kind] = (p.reshape(NUM_SEGMENTS, 3), q)
                elem.clear()
    except ET.ParseError as e:
        where = "before the first frame" if last_frame.startswith("before") else f"after {last_frame}"
        raise MvnxError(f"{path}: malformed XML {where}: {e}.") from None
    if frame_rate is None:
        raise MvnxError(f"{path}: no <subject> element with a frameRate.")
    if not segments:
        raise MvnxError(f"{path}: no <segments>.")
    if not times:
        raise MvnxError(f"{path}: no normal frames.")
    if contacts and len(contacts) != len(times):
        raise MvnxError(f"{path}: footContacts in {len(contacts)} of {len(times)} frames.")
    return MvnxRecording(
        path=str(path), frame_rate=frame_rate, segment_names=tuple(segments), times_s=np.array(times),
        positions=np.array(positions), orientations=np.array(orientations),
        foot_contacts=np.array(contacts) if contacts else None, calibration=calibration, segment_points=points,
        configuration=configuration)


#: Rotation from this project's segment frame to MVN's, per segment (identity but for the arms,
#: which MVN defines in the T-pose): R_model = R_mvn C.
def _arm_correction(side: str) -> np.ndarray:
    s = 1.0 if side == "Right" else -1.0
    return np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -s], [0.0, s, 0.0]])  # R_x(+90°) right, R_x(-90°) left


MVN_TO_MODEL = np.tile(np.eye(3), (NUM_SEGMENTS, 1, 1))
for _side in ("Right", "Left"):
    for _seg in ("UpperArm", "ForeArm", "Hand"):
        MVN_TO_MODEL[INDEX[f"{_side}{_seg}"]] = _arm_correction(_side).T


def to_model_orientations(R_mvn: np.ndarray) -> np.ndarray:
    """(…, 23, 3, 3) MVN segment orientations → this project's segment frames."""
    return R_mvn @ MVN_TO_MODEL


_CHILD_JOINT = {
    "L5": "jL5S1", "L3": "jL4L3", "T12": "jL1T12", "T8": "jT9T8", "Neck": "jT1C7", "Head": "jC1Head",
    "RightShoulder": "jRightT4Shoulder", "RightUpperArm": "jRightShoulder", "RightForeArm": "jRightElbow",
    "RightHand": "jRightWrist", "LeftShoulder": "jLeftT4Shoulder", "LeftUpperArm": "jLeftShoulder",
    "LeftForeArm": "jLeftElbow", "LeftHand": "jLeftWrist", "RightUpperLeg": "jRightHip", "RightLowerLeg": "jRightKnee",
    "RightFoot": "jRightAnkle", "RightToe": "jRightBallFoot", "LeftUpperLeg": "jLeftHip", "LeftLowerLeg": "jLeftKnee",
    "LeftFoot": "jLeftAnkle", "LeftToe": "jLeftBallFoot",
}


def BodyModelFromMvnx(recording: MvnxRecording, mass: float, subject: Subject | None = None) -> BodyModel:
    """The subject's body model: joint offsets, heel and toe points from the file's segment points
    (converted to this project's frames), masses and CoM fractions from de Leva (body_model.py)."""
    pts = recording.segment_points
    subject = subject or Subject(mass=mass)
    top = pts.get("Head", {}).get("pTopOfHead")
    heel = pts.get("RightFoot", {}).get("pRightHeelFoot")
    height = subject.height
    if top is not None and heel is not None and "tpose" in recording.calibration:
        p_cal, _ = recording.calibration["tpose"]
        height = float(p_cal[INDEX["Head"], 2] + top[2] - (p_cal[INDEX["RightFoot"], 2] + heel[2]))
    offsets = MakeBodyModel(Subject(height=height, mass=mass, sex=subject.sex)).offsets.copy()
    for child, joint in _CHILD_JOINT.items():
        parent = PARENT[child]
        p = pts.get(parent, {}).get(joint)
        if p is None:
            raise MvnxError(f"{recording.path}: segment {parent} has no point {joint}.")
        offsets[INDEX[child]] = MVN_TO_MODEL[INDEX[parent]].T @ p
    heel = pts.get("RightFoot", {}).get("pRightHeelFoot")
    toe = pts.get("RightToe", {}).get("pRightToe")
    return BodyModelFromOffsets(offsets, height, mass, subject.sex, heel=heel, toe_tip=toe)


def mvnx_foot_contacts_to_signal(contacts: np.ndarray) -> np.ndarray:
    """MVN's foot-contact order (left heel, left toe, right heel, right toe) → the human signal's
    (right heel, right toe, left heel, left toe)."""
    return np.asarray(contacts)[..., [2, 3, 0, 1]]


def frame_time_checks(recording: MvnxRecording) -> float:
    """The mean frame interval; raises MvnxError if it disagrees with the frame rate by > 20%."""
    if recording.num_frames < 2:
        return 1.0 / recording.frame_rate
    dt = float(np.mean(np.diff(recording.times_s)))
    if not math.isclose(dt, 1.0 / recording.frame_rate, rel_tol=0.2):
        raise MvnxError(f"{recording.path}: frames are {dt * 1000:.1f} ms apart, the frameRate says "
                        f"{1000.0 / recording.frame_rate:.1f} ms.")
    return dt


def WriteMvnx(path: str | Path, times_s, positions, orientations, body: BodyModel, configuration: str = "FullBody",
              frame_rate: float | None = None) -> Path:
    """Writes an MVNX (version 4) recording that read_mvnx reads back: the 23 MVN segments with
    their origin and child-joint points from ``body`` (in MVN's segment frames), identity and T-pose
    calibration frames (frame 0's posture), and one normal frame per time (ms) with orientation
    (w, x, y, z), position and foot contacts. ``positions`` (n, 23, 3) and ``orientations``
    (n, 23, 3, 3) are in this project's segment frames (converted to MVN's). Used to turn a
    simulated operator into a file (e.g. the fault matrix's damaged recordings, moca_drake.app.faults)."""
    path = Path(path)
    times_s = np.asarray(times_s, float)
    positions = np.asarray(positions, float).reshape(-1, NUM_SEGMENTS, 3)
    orientations = np.asarray(orientations, float).reshape(-1, NUM_SEGMENTS, 3, 3)
    if not len(times_s) == len(positions) == len(orientations):
        raise ValueError("WriteMvnx: times, positions and orientations need the same number of frames.")
    rate = frame_rate or (1.0 / float(np.median(np.diff(times_s))) if len(times_s) > 1 else 60.0)
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', '<mvnx xmlns="http://www.xsens.com/mvn/mvnx" version="4">',
             f'<subject label="moca-drake" frameRate="{rate:g}" segmentCount="{NUM_SEGMENTS}" '
             f'configuration="{configuration}">', "<segments>"]
    for i, name in enumerate(SEGMENTS):
        lines.append(f'<segment label="{name}" id="{i + 1}"><points>')
        lines.append('<point label="origin"><pos_b>0 0 0</pos_b></point>')
        for child, joint in _CHILD_JOINT.items():
            if PARENT[child] == name:
                p = MVN_TO_MODEL[INDEX[name]] @ body.offsets[INDEX[child]]  # model frame → MVN frame
                lines.append(f'<point label="{joint}"><pos_b>{p[0]:.6f} {p[1]:.6f} {p[2]:.6f}</pos_b></point>')
        lines.append("</points></segment>")
    lines.append("</segments><frames>")

    def frame(kind, index, t_ms, p, R):
        q = rotations_to_quaternions(R @ np.transpose(MVN_TO_MODEL, (0, 2, 1)))  # R_mvn = R_model Cᵀ
        extra = "<footContacts>1 1 1 1</footContacts>" if kind == "normal" else ""
        return (f'<frame time="{t_ms}" index="{index}" tc="00:00:00:00" ms="0" type="{kind}">'
                f'<orientation>{" ".join(f"{v:.6f}" for v in q.ravel())}</orientation>'
                f'<position>{" ".join(f"{v:.6f}" for v in p.ravel())}</position>{extra}</frame>')

    lines.append(frame("identity", "", 0, positions[0], np.tile(np.eye(3), (NUM_SEGMENTS, 1, 1))))
    lines.append(frame("tpose", "", 0, positions[0], orientations[0]))
    for k, (t, p, R) in enumerate(zip(times_s, positions, orientations)):
        lines.append(frame("normal", str(k), int(round(t * 1000.0)), p, R))
    lines.append("</frames></subject></mvnx>")
    path.write_text("\n".join(lines) + "\n")
    return path

"""Calibration to the operator: the body model of the person in the suit, from their own frames.

The human side's body model (segment offsets, masses, centres of mass: the pose gate's reference
lengths, the SESC and CoP, the arm model of the tele-impedance) must be the operator's, not a
population default: segment proportions vary between people by more than 30% (an MVN export of a
1.63 m subject: L5 115 mm from the pelvis against the default body's 79 mm, the shoulders 73 mm
from T8 against 111 mm). MVN itself streams a rigid body model calibrated to the subject (its
N-pose / T-pose calibration), so each segment's offset from its parent, R_parentᵀ (p_child -
p_parent), is the same in every frame whatever the posture: a few seconds of the operator
standing still give it, averaged.

``CalibrateFromStream`` waits for ``seconds`` of frames in which every segment origin stays within
``still_tolerance`` of its mean (the operator standing still, as MVN's N-pose asks: upright, arms
at the sides), then builds the body model from them with ``BodyModelFromFrames``: the offsets
measured; the stature from the head's height above the ankles (the anthropometric proportions of
body_model.py: Head origin at 0.868 H, ankle at 0.039 H; within 5% for the real proportions the
tests use), or above the pelvis for an upper-body suit (rougher, within 15%: it then scales only
the unmeasured legs); the de Leva masses of ``subject_mass`` and centres of mass at de Leva's fractions along the
measured segments; the heel and toe points scaled with the stature. An upper-body configuration
(MVN fills the leg segments with the pelvis's values) is detected from the frames. A stream that
never gives such a window within ``timeout`` raises CalibrationError naming it.
"""

from dataclasses import dataclass
import math
import time

import numpy as np
from scipy.spatial.transform import Rotation

from moca_drake.errors import InputError
from moca_drake.human.body_model import (
    HIP_HEIGHT_H, INDEX, NUM_SEGMENTS, PARENT, SEGMENTS, BodyModel, BodyModelFromOffsets, MakeBodyModel, Sex, Subject,
)
from moca_drake.devices.mvnx import to_model_orientations
from moca_drake.devices.mvnx import BodyModelFromMvnx, read_mvnx

#: The leg segments, which an upper-body suit does not measure.
LEG_SEGMENTS = tuple(name for name in SEGMENTS if "Leg" in name or "Foot" in name or "Toe" in name)
# The stature's fractions (body_model.py's proportions) at the Head's origin and the ankle.
_HEAD_H, _ANKLE_H = 0.868, 0.039
#: The statures a calibration accepts (m): outside, the frames are not a standing adult.
STATURE_RANGE = (1.2, 2.3)


class CalibrationError(InputError):
    """No calibration could be made; the message names the source."""


@dataclass
class CalibrationConfig:
    # The still window (s): MVN's own N-pose calibration asks a few seconds of standing still.
    seconds: float = 2.0
    # Every segment origin within this distance (m) of its mean over the window: a person standing
    # still sways by about 1 cm; walking or gesturing moves segments by decimetres.
    still_tolerance: float = 0.03
    # Give up after this long without a still window (s).
    timeout: float = 30.0


def tracks_legs_in(positions: np.ndarray, R: np.ndarray | None = None) -> bool:
    """Whether frames (n, 23, 3) measure the legs. An upper-body configuration does not: MVN then
    either fills the leg segments with the pelvis's values, or (as in a public MVN 2019 export)
    hangs its model's legs rigidly from a pelvis it cannot place in height (at z = 0): every leg
    segment's orientation exactly the pelvis's, the feet below the floor. False where every leg
    segment's origin is the pelvis's (within 1 cm), or, given the orientations R (n, 23, 3, 3),
    where every leg segment's orientation equals the pelvis's to 1e-6 in every frame and the feet
    are more than 0.1 m below the floor (a person standing on the floor, in however exact an
    N-pose, has the feet on it)."""
    p = np.asarray(positions, float).reshape(-1, NUM_SEGMENTS, 3)
    legs = [INDEX[name] for name in LEG_SEGMENTS]
    if not np.any(np.linalg.norm(p[:, legs] - p[:, [INDEX["Pelvis"]]], axis=2) > 0.01):
        return False
    if R is not None:
        R = np.asarray(R, float).reshape(-1, NUM_SEGMENTS, 3, 3)
        feet = p[:, [INDEX["RightFoot"], INDEX["LeftFoot"]], 2]
        if np.max(np.abs(R[:, legs] - R[:, [INDEX["Pelvis"]]])) < 1e-6 and np.all(feet < -0.1):
            return False
    return True


def BodyModelFromFrames(positions: np.ndarray, R: np.ndarray, mass: float, sex: Sex = Sex.kMale,
                        source: str = "the frames") -> tuple[BodyModel, bool]:
    """(the body model, whether the legs are tracked) from still frames: positions (n, 23, 3) and
    orientations (n, 23, 3, 3) in this project's segment frames. CalibrationError (naming
    ``source``) for frames that are not a standing person: a stature outside STATURE_RANGE, or a
    segment (other than the unmeasured legs) of zero length."""
    p = np.asarray(positions, float).reshape(-1, NUM_SEGMENTS, 3)
    R = np.asarray(R, float).reshape(-1, NUM_SEGMENTS, 3, 3)
    legs = tracks_legs_in(p, R)
    offsets = np.zeros((NUM_SEGMENTS, 3))
    for name in SEGMENTS[1:]:
        i, j = INDEX[name], INDEX[PARENT[name]]
        offsets[i] = np.mean(np.einsum("nba,nb->na", R[:, j], p[:, i] - p[:, j]), axis=0)
    mean = p.mean(axis=0)
    if legs:
        ankle = 0.5 * (mean[INDEX["RightFoot"], 2] + mean[INDEX["LeftFoot"], 2])
        height = (mean[INDEX["Head"], 2] - ankle) / (_HEAD_H - _ANKLE_H)
    else:
        height = (mean[INDEX["Head"], 2] - mean[INDEX["Pelvis"], 2]) / (_HEAD_H - HIP_HEIGHT_H)
    if not (math.isfinite(height) and STATURE_RANGE[0] <= height <= STATURE_RANGE[1]):
        raise CalibrationError(f"{source}: the frames give a stature of {height:.2f} m (head {mean[INDEX['Head'], 2]:.2f} m "
                               f"high): not a person standing upright ({STATURE_RANGE[0]}-{STATURE_RANGE[1]} m), or "
                               "positions not in metres with z up.")
    measured = [name for name in SEGMENTS[1:] if legs or name not in LEG_SEGMENTS]
    short = [name for name in measured if np.linalg.norm(offsets[INDEX[name]]) < 1e-3]
    if short:
        raise CalibrationError(f"{source}: segment {short[0]} has no length (its origin is its parent's): not a "
                               "body MVN streams.")
    if not legs:  # MVN fills the legs with the pelvis: keep the anthropometric legs of that stature
        nominal = MakeBodyModel(Subject(height=height, mass=mass, sex=sex))
        for name in LEG_SEGMENTS:
            offsets[INDEX[name]] = nominal.offsets[INDEX[name]]
    return BodyModelFromOffsets(offsets, height, mass, sex), legs


@dataclass
class Calibration:
    """A calibration's outcome, for the run's notes and metrics."""

    body: BodyModel
    tracks_legs: bool
    source: str  # "stream" or the MVNX file's path
    frames: int  # the frames of the still window (0 from a file)
    waited_s: float

    def Describe(self) -> str:
        b = self.body
        upper = b.segment_length("RightUpperArm")
        fore = b.segment_length("RightForeArm")
        legs = "" if self.tracks_legs else "; no leg tracking (an upper-body suit)"
        return (f"calibrated to the operator from {self.source}: stature {b.subject.height:.2f} m, upper arm "
                f"{upper * 1000:.0f} mm, forearm {fore * 1000:.0f} mm, shoulder width "
                f"{np.linalg.norm(b.offsets[INDEX['RightUpperArm']] + b.offsets[INDEX['RightShoulder']] - b.offsets[INDEX['LeftUpperArm']] - b.offsets[INDEX['LeftShoulder']]) * 1000:.0f} mm"
                f"{legs}")


def StillWindow(positions: np.ndarray, tolerance: float) -> bool:
    """Whether every segment origin of the frames (n, 23, 3) stays within ``tolerance`` of its mean."""
    p = np.asarray(positions, float)
    return bool(np.all(np.linalg.norm(p - p.mean(axis=0), axis=2) <= tolerance))


def CalibrateFromStream(receiver, mass: float, config: CalibrationConfig | None = None, sex: Sex = Sex.kMale,
                        notify=None, clock=time.monotonic, sleep=time.sleep) -> Calibration:
    """Waits for the operator to stand still on ``receiver`` (an MvnStreamReceiver) and calibrates
    the body model to them (BodyModelFromFrames). ``notify(message)`` is told when calibration starts
    and how it goes; CalibrationError if no still window of ``config.seconds`` arrives within
    ``config.timeout``."""
    config = config or CalibrationConfig()
    where = f"stream:{receiver.host}:{receiver.port}"
    if notify is not None:
        notify(f"moca-drake: calibrating on {where}: stand still, upright, arms at the sides (MVN's N-pose), "
               f"for {config.seconds:g} s ...")
    start = clock()
    frames, times, seen = [], [], None
    while True:
        now = clock()
        latest = receiver.latest_sample()
        if latest is not None and latest[0] != seen:
            seen = latest[0]
            _, p, q, _ = latest
            R = to_model_orientations(Rotation.from_quat(q, scalar_first=True).as_matrix())
            frames.append((p, R))
            times.append(now)
            while times and times[0] < now - config.seconds:
                times.pop(0)
                frames.pop(0)
            if now - start >= config.seconds and len(frames) >= max(10, int(config.seconds * 20)):
                p_window = np.array([f[0] for f in frames])
                if times[-1] - times[0] >= 0.9 * config.seconds and StillWindow(p_window, config.still_tolerance):
                    body, legs = BodyModelFromFrames(p_window, np.array([f[1] for f in frames]), mass, sex, where)
                    return Calibration(body=body, tracks_legs=legs, source=where, frames=len(frames),
                                       waited_s=round(now - start, 2))
        if now - start > config.timeout:
            got = receiver.received
            raise CalibrationError(
                f"{where}: no calibration in {config.timeout:g} s: " + (
                    "no MVN datagram arrived (is MVN streaming to this address and port?)." if got == 0 else
                    f"{got} frames arrived but the operator never stood still for {config.seconds:g} s (every segment "
                    f"within {config.still_tolerance * 100:.0f} cm); or give a calibration file: "
                    f"stream:PORT,calibration:FILE.mvnx."))
        sleep(0.005)


def CalibrateFromFile(path: str, mass: float, sex: Sex = Sex.kMale) -> Calibration:
    """The body model from an MVNX recording of the same subject (MVN exports the calibrated model's
    segment points with every recording): moca_drake.devices.mvnx.BodyModelFromMvnx."""

    recording = read_mvnx(path)
    body = BodyModelFromMvnx(recording, mass, Subject(mass=mass, sex=sex))
    return Calibration(body=body, tracks_legs=recording.tracks_legs, source=str(path), frames=0, waited_s=0.0)

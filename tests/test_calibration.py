"""Calibration to the operator (moca_drake.devices.calibration) and the gate judged against it.

The subjects here are not the default body: their proportions are those measured from a public
Xsens MVN export of a 1.63 m subject (L5 115 mm above the pelvis where the default body has 79 mm,
the shoulder joints' clavicle segments 73 mm against 111 mm, T8 to the neck 79 mm against 163 mm,
the neck 174 mm against 88 mm), scaled to statures from 1.50 to 2.00 m.
"""

import socket
import threading
import time

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from scipy.spatial.transform import Rotation

from moca_drake.human.body_model import INDEX, NUM_SEGMENTS, ForwardKinematics, MakeBodyModel, Subject
from moca_drake.devices.calibration import (
    BodyModelFromFrames, CalibrateFromStream, CalibrationConfig, CalibrationError, tracks_legs_in,
)
from moca_drake.human.human_signal import pack_poses
from moca_drake.devices.mvn_stream import MvnStreamReceiver, pack_mxtp02
from moca_drake.devices.mvnx import MVN_TO_MODEL
from moca_drake.human.pose_gate import PoseGate
from moca_drake.human.postures import StandingPose

# Offsets (m) measured from the real 1.63 m subject, where they differ from the default body's.
_REAL_163 = {"L5": (0.0, 0.0, 0.115), "RightShoulder": (0.0, -0.025, 0.069), "LeftShoulder": (0.0, 0.025, 0.069),
             "Neck": (0.0, 0.0, 0.079), "Head": (0.0, 0.0, 0.174)}


def real_body(height: float):
    """A body of ``height`` with the real subject's proportions (scaled from 1.63 m)."""
    body = MakeBodyModel(Subject(height=height))
    for name, offset in _REAL_163.items():
        body.offsets[INDEX[name]] = np.asarray(offset) * height / 1.63
    return body


def standing_frames(body, n: int, sway: float = 0.004, seed: int = 0, lean: float = 0.0):
    """n frames of the body standing (arms at the sides), swaying by about ``sway`` m, leaning
    ``lean`` rad forward about the ankles: (positions (n, 23, 3), orientations (n, 23, 3, 3))."""
    rng = np.random.default_rng(seed)
    # A person's N-pose is not exact: every joint a little off straight (a few degrees, the knees
    # slightly flexed), the same throughout the frames.
    rel = Rotation.from_rotvec(rng.normal(0.0, 0.03, (NUM_SEGMENTS, 3))).as_matrix()
    rel[INDEX["Pelvis"]] = np.eye(3)
    p0, R = StandingPose(body, rel)
    P, Rs = [], []
    for k in range(n):
        tilt = Rotation.from_euler("yx", [lean + rng.normal(0, sway), rng.normal(0, sway)]).as_matrix()
        Rk = tilt @ R
        p = ForwardKinematics(body, p0, Rk)
        P.append(p)
        Rs.append(Rk)
    return np.array(P), np.array(Rs)


@pytest.mark.parametrize("height", [1.50, 1.63, 1.75, 2.00])
def test_the_body_is_measured_from_still_frames(height):
    """Offsets to 1 mm, stature to 2 cm, legs tracked; the gate built on the calibrated body passes
    every frame, while the default body's rejects the subject's frames (the bug: every frame of a
    real 1.63 m subject's stream rejected as bad lengths)."""
    truth = real_body(height)
    P, R = standing_frames(truth, 160)
    body, legs = BodyModelFromFrames(P, R, 70.0)
    assert legs
    np.testing.assert_allclose(body.offsets[1:], truth.offsets[1:], atol=1e-3)
    # The stature comes from the head's height and the population's proportions (within 5% for
    # these proportions); it scales only the heel and toe points: the segments are measured.
    assert body.subject.height == pytest.approx(height, rel=0.05)
    assert body.total_mass == pytest.approx(70.0)

    def rejected(gate_body):
        gate = PoseGate(gate_body)
        sim = Simulator(gate)
        ctx = sim.get_mutable_context()
        for k in range(len(P)):
            q = Rotation.from_matrix(R[k]).as_quat(scalar_first=True)
            gate.get_segment_poses_input_port().FixValue(ctx, pack_poses(P[k], q))
            sim.AdvanceTo((k + 1) / 80.0)
        return gate.GetOutputPort("gate_status").Eval(ctx)

    assert rejected(body).sum() == 0
    assert rejected(MakeBodyModel())[1] > 0.9 * len(P)  # bad lengths against the default body


def test_upper_body_legs_hung_from_the_pelvis_are_detected():
    """A public MVN 2019 upper-body export hangs the model's legs rigidly from the pelvis, which
    it puts at z = 0: every leg segment's orientation exactly the pelvis's, the feet below the
    floor. A standing person's legs (in an N-pose, with sway; or exactly, on the floor) are not that."""
    body = real_body(1.63)
    P, R = standing_frames(body, 40)
    assert tracks_legs_in(P, R)
    legs = [INDEX[n] for n in ("RightUpperLeg", "RightLowerLeg", "RightFoot", "RightToe", "LeftUpperLeg",
                               "LeftLowerLeg", "LeftFoot", "LeftToe")]
    R[:, legs] = R[:, [INDEX["Pelvis"]]]
    P = np.array([ForwardKinematics(body, P[k, 0], R[k]) for k in range(len(P))])
    assert tracks_legs_in(P, R)  # an exact N-pose on the floor (a synthetic operator's) is a person's
    P[..., 2] -= P[:, :1, 2]  # MVN's upper-body export: the pelvis at z = 0, the feet below the floor
    assert not tracks_legs_in(P, R)
    _, tracked = BodyModelFromFrames(P, R, 70.0)
    assert not tracked


def test_an_upper_body_suit_is_detected():
    """MVN fills an upper-body configuration's leg segments with the pelvis's values."""
    P, R = standing_frames(real_body(1.63), 40)
    legs = [INDEX[n] for n in ("RightUpperLeg", "RightLowerLeg", "RightFoot", "RightToe", "LeftUpperLeg",
                               "LeftLowerLeg", "LeftFoot", "LeftToe")]
    P[:, legs] = P[:, [INDEX["Pelvis"]]]
    R[:, legs] = R[:, [INDEX["Pelvis"]]]
    assert not tracks_legs_in(P)
    body, tracked = BodyModelFromFrames(P, R, 70.0)
    # Without legs the stature is only the trunk's guess (rough: the legs and feet it would scale are
    # not used); every measured segment is the subject's.
    assert not tracked and body.subject.height == pytest.approx(1.63, rel=0.15)
    np.testing.assert_allclose(body.offsets[1:15], real_body(1.63).offsets[1:15], atol=1e-3)


def test_frames_no_person_makes_are_refused():
    P, R = standing_frames(real_body(1.63), 20)
    with pytest.raises(CalibrationError, match="stature"):
        BodyModelFromFrames(P * 100.0, R, 70.0, source="stream:9763")  # centimetres, not metres


def _sender(port, body, stop, moving_until=0.0, rate=60.0):
    """Streams the body at ``rate``: walking in place (every segment moving) until ``moving_until``
    s, then standing still. Frame k is due at k / rate s and stamped so; a sender held up by a
    busy machine sends the frames it owes at once, as a capture's buffer does."""
    P, R = standing_frames(body, 400)
    q = [Rotation.from_matrix(Rk @ np.transpose(MVN_TO_MODEL, (0, 2, 1))).as_quat(scalar_first=True) for Rk in R]
    start = time.perf_counter()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        k = 0
        while not stop.is_set():
            while k <= (time.perf_counter() - start) * rate:
                t = k / rate
                p = P[k % len(P)].copy()
                if t < moving_until:
                    p[:, 0] += 0.2 * np.sin(2 * np.pi * t)  # swaying half a metre: not still
                s.sendto(pack_mxtp02(k, int(1000 * t), p, q[k % len(P)]), ("127.0.0.1", port))
                k += 1
            time.sleep(0.25 / rate)


def test_a_stream_calibrates_once_the_operator_stands_still():
    """The operator moves for 1 s, then stands still: the calibration waits for 2 s of stillness
    (so at least 3 s) and measures the subject."""
    truth = real_body(1.55)
    with MvnStreamReceiver(0) as rx:
        stop = threading.Event()
        thread = threading.Thread(target=_sender, args=(rx.port, truth, stop, 1.0), daemon=True)
        thread.start()
        messages = []
        start = time.perf_counter()
        try:
            c = CalibrateFromStream(rx, 60.0, CalibrationConfig(seconds=2.0, timeout=20.0), notify=messages.append)
        finally:
            stop.set()
            thread.join(timeout=1.0)
        waited = time.perf_counter() - start
    assert "calibrating" in messages[0] and "stand still" in messages[0]
    assert waited >= 2.9 and c.frames >= 100
    np.testing.assert_allclose(c.body.offsets[1:], truth.offsets[1:], atol=2e-3)
    assert c.tracks_legs and c.body.subject.height == pytest.approx(1.55, rel=0.05)


def test_a_stream_that_never_calibrates_is_refused_by_name():
    with MvnStreamReceiver(0) as rx:
        with pytest.raises(CalibrationError, match=f"stream:127.0.0.1:{rx.port}: no calibration in 0.5 s: no MVN"):
            CalibrateFromStream(rx, 70.0, CalibrationConfig(seconds=0.2, timeout=0.5))
        stop = threading.Event()
        thread = threading.Thread(target=_sender, args=(rx.port, real_body(1.7), stop, 100.0), daemon=True)
        thread.start()
        try:
            with pytest.raises(CalibrationError, match="never stood still"):
                CalibrateFromStream(rx, 70.0, CalibrationConfig(seconds=0.5, timeout=1.5))
        finally:
            stop.set()
            thread.join(timeout=1.0)


def test_a_second_sender_is_counted_and_ignored():
    """Two senders on one port: the stream is the first one's; the other's datagrams (whose counter
    runs elsewhere) never reach the pose and are not taken as restarts."""
    with MvnStreamReceiver(0) as rx:
        P = np.zeros((NUM_SEGMENTS, 3))
        Q = np.tile([1.0, 0.0, 0.0, 0.0], (NUM_SEGMENTS, 1))
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as a, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as b:
            for k in range(1, 60):
                a.sendto(pack_mxtp02(k, 16 * k, P, Q), ("127.0.0.1", rx.port))
                b.sendto(pack_mxtp02(k + 31, 16 * k, P + 1.0, Q), ("127.0.0.1", rx.port))
                time.sleep(0.002)
            deadline = time.monotonic() + 30.0  # a guard against a hang: the loop waits for the counts
            while rx.received + rx.foreign_datagrams < 118 and time.monotonic() < deadline:
                time.sleep(0.01)
            first = a.getsockname()[1]
        assert rx.sender[1] == first
        assert rx.received == 59 and rx.foreign_datagrams == 59 and rx.restarts == 0
        assert len(rx.foreign_senders) == 1
        np.testing.assert_allclose(rx.latest()[0], P)

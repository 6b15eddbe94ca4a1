"""Property-based fuzzing of what reads operator data from outside: any bytes give a parsed
frame (or recording) or the reader's typed error, never another exception."""


from hypothesis import HealthCheck, given, settings, strategies as st
from hypothesis_profiles import Examples
import numpy as np
import pytest

from moca_drake.human.body_model import NUM_SEGMENTS
from moca_drake.devices.emg_csv import EmgCsvError, read_emg_csv
from moca_drake.devices.mvn_stream import HEADER, ITEM, MvnStreamReceiver
from moca_drake.devices.mvnx import MvnxError, read_mvnx

SETTINGS = settings(max_examples=Examples(150), suppress_health_check=[HealthCheck.function_scoped_fixture])


@pytest.fixture(scope="module")
def receiver():
    with MvnStreamReceiver(port=0) as rx:
        yield rx


def _datagram(counter, items, payload_items, segment_ids, values):
    body = b"".join(ITEM.pack(sid, *vals) for sid, vals in zip(segment_ids, values))
    header = HEADER.pack(b"MXTP02", counter, 0x80, items, 0, NUM_SEGMENTS, 0, 0, 0, payload_items * ITEM.size)
    return header + body


@given(data=st.binary(max_size=2000))
@SETTINGS
def test_any_bytes_are_a_frame_or_none(receiver, data):
    parsed = receiver.parse(data)
    assert parsed is None or (parsed[0].shape == (NUM_SEGMENTS, 3) and np.all(np.isfinite(parsed[0])))


@given(counter=st.integers(0, 2**32 - 1), items=st.integers(0, 255), payload_items=st.integers(0, 40),
       ids=st.lists(st.integers(-5, 30), min_size=0, max_size=30),
       values=st.lists(st.tuples(*[st.floats(width=32, allow_nan=True, allow_infinity=True)] * 7), min_size=0,
                       max_size=30))
@SETTINGS
def test_near_valid_datagrams_are_a_frame_or_none(receiver, counter, items, payload_items, ids, values):
    """MXTP02 headers with every field free and items of any values: a frame only when it is a
    whole, finite pose with unit quaternions."""
    n = min(len(ids), len(values))
    parsed = receiver.parse(_datagram(counter, items, payload_items, ids[:n], values[:n]))
    if parsed is not None:
        positions, quaternions, parsed_counter, _ = parsed
        assert parsed_counter == counter
        assert np.all(np.isfinite(positions)) and np.allclose(np.linalg.norm(quaternions, axis=1), 1.0, atol=1e-2)


finite32 = st.floats(-10.0, 10.0, width=32)


@given(counter=st.integers(0, 2**32 - 1), time_ms=st.integers(0, 2**32 - 1),
       positions=st.lists(st.tuples(finite32, finite32, finite32), min_size=NUM_SEGMENTS, max_size=NUM_SEGMENTS),
       rotations=st.lists(st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(lambda q: sum(v * v for v in q) > 0.01),
                          min_size=NUM_SEGMENTS, max_size=NUM_SEGMENTS))
@SETTINGS
def test_valid_datagrams_parse_to_what_was_sent(receiver, counter, time_ms, positions, rotations):
    """The other half of the properties above: every whole MXTP02 pose with finite positions and
    unit quaternions parses, to the values sent (float32), its counter and time code (a parser that
    refused every datagram would pass the fuzzing above and fail this)."""
    from moca_drake.devices.mvn_stream import pack_mxtp02

    p = np.array(positions, float)
    q = np.array(rotations, float)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    parsed = receiver.parse(pack_mxtp02(counter, time_ms, p, q))
    assert parsed is not None
    positions_out, quaternions_out, counter_out, time_out = parsed
    assert counter_out == counter and time_out == time_ms
    np.testing.assert_array_equal(positions_out, p.astype(np.float32))
    np.testing.assert_array_equal(quaternions_out, q.astype(np.float32))


@given(data=st.binary(max_size=3000))
@SETTINGS
def test_any_file_is_an_mvnx_recording_or_an_mvnx_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("mvnx") / "fuzz.mvnx"
    path.write_bytes(data)
    with pytest.raises(MvnxError):
        read_mvnx(path)  # random bytes are never a valid MVNX recording


@given(cut=st.floats(0.0, 1.0), flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(0, 255)), max_size=8))
@SETTINGS
def test_a_damaged_mvnx_file_is_a_recording_or_an_mvnx_error(tmp_path_factory, cut, flips):
    """A valid recording truncated anywhere and with bytes changed anywhere."""
    from test_recorded_data import write_mvnx

    folder = tmp_path_factory.mktemp("mvnx")
    data = bytearray(write_mvnx(folder / "good.mvnx", frames=8).read_bytes())
    for where, value in flips:
        data[int(where * (len(data) - 1))] = value
    data = bytes(data[:max(1, int(cut * len(data)))])
    path = folder / "damaged.mvnx"
    path.write_bytes(data)
    try:
        recording = read_mvnx(path)
    except MvnxError:
        return
    assert recording.num_frames >= 1 and np.all(np.isfinite(recording.positions))
    assert recording.frame_rate > 0.0 and np.isfinite(recording.frame_rate)


@given(data=st.binary(max_size=3000))
@SETTINGS
def test_any_file_is_an_emg_recording_or_an_emg_error(tmp_path_factory, data):
    path = tmp_path_factory.mktemp("emg") / "fuzz.csv"
    path.write_bytes(data)
    try:
        recording = read_emg_csv(path)
    except EmgCsvError:
        return
    assert recording.samples.shape[1] == 2 and np.all(np.isfinite(recording.samples))
    assert recording.sample_rate > 0.0 and np.isfinite(recording.sample_rate)


@given(rows=st.lists(st.tuples(st.one_of(st.floats(allow_nan=True), st.text(max_size=5)),
                               st.one_of(st.floats(allow_nan=True), st.text(max_size=5)),
                               st.one_of(st.floats(allow_nan=True), st.text(max_size=5))), max_size=30),
       header=st.sampled_from(["time_s,biceps,triceps", "triceps,time_s,biceps", "time_s,biceps", "", "#c\ntime_s,biceps,triceps"]))
@SETTINGS
def test_near_valid_emg_files_are_a_recording_or_an_emg_error(tmp_path_factory, rows, header):
    path = tmp_path_factory.mktemp("emg") / "rows.csv"
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    try:
        recording = read_emg_csv(path)
    except EmgCsvError:
        return
    assert np.all(np.isfinite(recording.samples)) and np.all(np.diff(recording.times_s) > 0)


@given(data=st.binary(max_size=3000))
@SETTINGS
def test_any_file_is_a_landmark_recording_or_an_input_error(tmp_path_factory, data):
    from moca_drake.devices.camera.landmark_frames import LoadLandmarks
    from moca_drake.errors import InputError

    path = tmp_path_factory.mktemp("landmarks") / "fuzz.npz"
    path.write_bytes(data)
    with pytest.raises(InputError):
        LoadLandmarks(path)  # random bytes are never an NPZ of landmarks


@given(seed=st.integers(0, 2**32 - 1), spread=st.sampled_from([0.0, 1e-9, 0.01, 0.3, 3.0]),
       coincide=st.lists(st.integers(0, 32), max_size=6))
@SETTINGS
def test_any_landmarks_map_to_a_body_or_nobody(seed, spread, coincide):
    """Finite garbage in the camera's landmarks (random points, coincident ones, all at one point):
    the mapping gives segment poses that are finite with proper rotations, or None (nobody): it
    never raises, so no camera frame can stop the loop."""
    from pathlib import Path

    from moca_drake.devices.camera.camera_operator import CalibrateLandmarks
    from moca_drake.devices.camera.landmark_frames import LoadLandmarks
    from moca_drake.devices.camera.pose_landmarks import SegmentPosesFromLandmarks

    mapping = CalibrateLandmarks(LoadLandmarks(Path(__file__).parent / "data" / "cmu_02_06_landmarks.npz"), 75.0)
    rng = np.random.default_rng(seed)
    L = rng.normal(0.0, 1.0, (33, 3)) * spread
    for k in coincide:
        L[k] = L[0]
    out = SegmentPosesFromLandmarks(L, mapping)
    if out is not None:
        p, R = out
        assert np.all(np.isfinite(p)) and np.all(np.isfinite(R))
        np.testing.assert_allclose(R @ np.transpose(R, (0, 2, 1)), np.tile(np.eye(3), (23, 1, 1)), atol=1e-6)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-6)


def test_properties_run_derandomized_in_ci():
    """The ci profile (tests/hypothesis_profiles.py, .ci/run's) draws the same examples on every
    run: a failure found once is found again; dev draws random ones, ten times as many."""
    import hypothesis_profiles

    if hypothesis_profiles.PROFILE == "ci":
        assert settings.default.derandomize and settings.default.deadline is None
        assert hypothesis_profiles.Examples(150) == 150
    else:
        assert not settings.default.derandomize and hypothesis_profiles.Examples(150) == 1500

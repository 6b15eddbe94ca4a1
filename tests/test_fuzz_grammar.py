"""Grammar-based fuzzing of the readers of operator files: each format is generated from its
grammar (written here from the format's definition, not by the package's writers), as a valid
document, then with one or more of its fields mutated: deleted, repeated, reordered, truncated,
of the wrong type, NaN and Inf, huge, of the wrong size or unit. Each reader gives its recording,
and then the recording holds what a person can be, or its typed error: one line, naming the file.

tests/fuzz_coverage.py runs this module alone under coverage and requires 90% of each reader's
lines and branches (`.ci/run` runs it after the suite)."""

import io
import math
import re
import struct
import zipfile

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings, strategies as st
from hypothesis_profiles import Examples

from moca_drake.devices.camera.landmark_frames import LoadLandmarks
from moca_drake.devices.emg_csv import EmgCsvError, read_emg_csv
from moca_drake.devices.mvn_stream import MvnStreamReceiver
from moca_drake.devices.mvnx import MvnxError, read_mvnx
from moca_drake.errors import InputError

SETTINGS = settings(max_examples=Examples(200), suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                        HealthCheck.too_slow])

#: The MVN body's 23 segments in MVNX order (Xsens's MVN User Manual, "Segment index").
MVN_SEGMENTS = ("Pelvis", "L5", "L3", "T12", "T8", "Neck", "Head", "RightShoulder", "RightUpperArm",
                "RightForeArm", "RightHand", "LeftShoulder", "LeftUpperArm", "LeftForeArm", "LeftHand",
                "RightUpperLeg", "RightLowerLeg", "RightFoot", "RightToe", "LeftUpperLeg", "LeftLowerLeg",
                "LeftFoot", "LeftToe")
#: Values a field may be given in place of its own.
BAD_NUMBERS = ["", "abc", "nan", "inf", "-inf", "1e400", "0x10", "1,5", "None", "1e9", "-60", "0"]


def _one_line_naming(error: Exception, path) -> None:
    text = str(error)
    assert "\n" not in text and text.startswith(str(path)), text


# --- MVNX (XML) -------------------------------------------------------------------------------

def _quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def _numbers(values) -> str:
    return " ".join(f"{v:.6g}" for v in np.ravel(values))


def _mvnx_parts(rng, frames: int, contacts: bool, rate: str):
    """The MVNX grammar as a list of (field, text) parts, each a field a mutation may hit."""
    parts = [("prolog", '<?xml version="1.0" encoding="UTF-8"?>\n<mvnx version="4" '
                        'xmlns="http://www.xsens.com/mvn/mvnx">\n'),
             ("subject", f'<subject label="s" frameRate="{rate}" segmentCount="23" configuration="FullBody">\n'),
             ("segments_open", "<segments>\n")]
    for i, name in enumerate(MVN_SEGMENTS):
        parts.append((f"segment:{i}", f'<segment label="{name}" id="{i + 1}"><points>'
                                      f'<point label="p{i}"><pos_b>{_numbers(rng.normal(0, 0.1, 3))}</pos_b></point>'
                                      f"</points></segment>\n"))
    parts.append(("segments_close", "</segments>\n<frames>\n"))
    kinds = ["identity", "tpose"] + ["normal"] * frames
    t = 0
    for k, kind in enumerate(kinds):
        index = "" if kind != "normal" else f' index="{k - 2}" time="{t}"'
        t += 17 if kind == "normal" else 0
        position = _numbers(rng.normal(0, 0.5, 3 * 23))
        orientation = _numbers(_quaternions(rng, 23))
        foot = f"<footContacts>{_numbers(rng.integers(0, 2, 4))}</footContacts>" if contacts and kind == "normal" else ""
        parts.append((f"frame:{k}", f'<frame type="{kind}"{index}><orientation>{orientation}</orientation>'
                                    f"<position>{position}</position>{foot}</frame>\n"))
    parts.append(("close", "</frames>\n</subject>\n</mvnx>\n"))
    return parts


def _mutate_text(text: str, how: str, rng) -> str:
    """One mutation of a part's text."""
    if how == "delete":
        return ""
    if how == "repeat":
        return text + text
    if how == "truncate":
        return text[: int(rng.integers(0, max(1, len(text))))]
    if how == "bad_number":  # a numeric field (an attribute or a list element) replaced
        numbers = list(re.finditer(r"-?\d+(\.\d+)?(e-?\d+)?", text))
        if not numbers:
            return text
        m = numbers[int(rng.integers(0, len(numbers)))]
        return text[:m.start()] + BAD_NUMBERS[int(rng.integers(0, len(BAD_NUMBERS)))] + text[m.end():]
    if how == "drop_number":  # a list one element short, or one long
        for tag in ("orientation", "position", "pos_b", "footContacts"):
            open_, close = f"<{tag}>", f"</{tag}>"
            if open_ in text:
                a, b = text.index(open_) + len(open_), text.index(close)
                values = text[a:b].split()
                values = values[1:] if rng.integers(0, 2) else values + ["0.5"]
                return text[:a] + " ".join(values) + text[b:]
        return text
    if how == "drop_child":
        tags = ["orientation", "position", "footContacts", "pos_b"]
        for tag in tags[int(rng.integers(0, 2)):] :
            if f"<{tag}>" in text:
                a, b = text.index(f"<{tag}>"), text.index(f"</{tag}>") + len(tag) + 3
                return text[:a] + text[b:]
        return text
    if how == "rename":
        return text.replace('label="', 'label="X', 1).replace('type="normal"', 'type="weird"', 1)
    if how == "drop_attribute":
        for attr in ("frameRate", "time", "type", "label"):
            if f'{attr}="' in text:
                a = text.index(f'{attr}="')
                b = text.index('"', a + len(attr) + 2) + 1
                return text[:a] + text[b:]
        return text
    if how == "non_finite":  # one element of a list NaN or Inf
        lists = list(re.finditer(r"<(orientation|position|pos_b|footContacts)>([^<]*)<", text))
        if not lists:
            return text
        m = lists[int(rng.integers(0, len(lists)))]
        values = m.group(2).split()
        values[int(rng.integers(0, len(values)))] = ["nan", "inf", "-inf", "1e400"][int(rng.integers(0, 4))]
        return text[:m.start(2)] + " ".join(values) + text[m.end(2):]
    if how == "bad_time":
        if 'time="' in text:
            a = text.index('time="') + 6
            b = text.index('"', a)
            return text[:a] + BAD_NUMBERS[int(rng.integers(0, len(BAD_NUMBERS)))] + text[b:]
        return text
    if how == "non_unit":
        if "<orientation>" in text:
            a, b = text.index("<orientation>") + 13, text.index("</orientation>")
            return text[:a] + _numbers(2.0 * np.array([float(v) for v in text[a:b].split()])) + text[b:]
        return text
    raise AssertionError(how)


MUTATIONS = ["delete", "repeat", "truncate", "bad_number", "drop_number", "drop_child", "rename",
             "drop_attribute", "non_unit", "non_finite", "bad_time"]


#: (the part a mutation hits, the mutation): every field of the grammar, each kind of damage.
MVNX_MUTATIONS = ([("none", "none")] * 3 + [("subject", h) for h in ("bad_number", "drop_attribute", "delete")]
                  + [("segment", h) for h in ("delete", "repeat", "rename", "drop_number", "bad_number", "drop_child",
                                              "non_finite")]
                  + [("normal", h) for h in MUTATIONS] + [("calibration", h) for h in ("drop_child", "non_unit", "rename")]
                  + [("document", h) for h in ("truncate", "swap_segments", "swap_frames", "no_subject", "no_segments",
                                               "drop_foot", "no_normal_frames")])


def _mutate_document(parts, target, how, rng):
    """Applies one mutation of MVNX_MUTATIONS to the parts (in place)."""
    def indices(prefix, normal=None):
        return [i for i, (f, t) in enumerate(parts) if f.startswith(prefix)
                and (normal is None or ('type="normal"' in t) == normal)]

    if target == "none":
        return
    if target != "document":
        choices = {"subject": indices("subject"), "segment": indices("segment:"),
                   "normal": indices("frame:", True), "calibration": indices("frame:", False)}[target]
        if choices:
            i = choices[int(rng.integers(0, len(choices)))]
            parts[i] = (parts[i][0], _mutate_text(parts[i][1], how, rng))
        return
    if how == "truncate":
        text = "".join(t for _, t in parts)
        parts[:] = [("all", text[: int(rng.integers(0, len(text)))])]
    elif how in ("swap_segments", "swap_frames"):
        pool = indices("segment:") if how == "swap_segments" else indices("frame:", True)
        if len(pool) >= 2:
            a, b = pool[0], pool[1 + int(rng.integers(0, len(pool) - 1))]
            parts[a], parts[b] = parts[b], parts[a]
    elif how == "no_subject":  # the same document under another element's name
        parts[:] = [(f, t.replace("<subject ", "<person ").replace("</subject>", "</person>")) for f, t in parts]
    elif how == "no_segments":
        parts[:] = [(f, t.replace("<segments>\n", "").replace("</segments>\n", "")) for f, t in parts
                    if not f.startswith("segment:")]
    elif how == "drop_foot":  # footContacts in some frames only
        pool = [i for i in indices("frame:", True) if "<footContacts>" in parts[i][1]]
        if len(pool) >= 2:
            field, text = parts[pool[0]]
            a, b = text.index("<footContacts>"), text.index("</footContacts>") + len("</footContacts>")
            parts[pool[0]] = (field, text[:a] + text[b:])
    elif how == "no_normal_frames":
        parts[:] = [p for i, p in enumerate(parts) if i not in indices("frame:", True)]


@st.composite
def mvnx_documents(draw):
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    parts = _mvnx_parts(rng, frames=draw(st.integers(1, 4)), contacts=draw(st.booleans()),
                        rate=draw(st.sampled_from(["60", "60", "240", "120.5"] + BAD_NUMBERS)))
    for target, how in [draw(st.sampled_from(MVNX_MUTATIONS)) for _ in range(draw(st.integers(1, 2)))]:
        _mutate_document(parts, target, how, rng)
    return "".join(text for _, text in parts)


@given(document=mvnx_documents())
@SETTINGS
def test_mvnx_from_its_grammar_mutated_is_a_recording_or_an_mvnx_error(tmp_path, document):
    path = tmp_path / "capture.mvnx"
    path.write_text(document)
    try:
        recording = read_mvnx(path)
    except MvnxError as e:
        _one_line_naming(e, path)
        return
    n = recording.num_frames
    assert n >= 1 and recording.positions.shape == (n, 23, 3) and recording.orientations.shape == (n, 23, 4)
    assert np.all(np.isfinite(recording.positions)) and np.all(np.diff(recording.times_s) >= 0)
    assert np.allclose(np.linalg.norm(recording.orientations, axis=2), 1.0, atol=1e-2)
    assert 1.0 <= recording.frame_rate <= 10000.0 and recording.segment_names == MVN_SEGMENTS


def test_a_missing_mvnx_file_is_named(tmp_path):
    with pytest.raises(MvnxError, match="no such MVNX file"):
        read_mvnx(tmp_path / "absent.mvnx")


# --- EMG (CSV) --------------------------------------------------------------------------------

@st.composite
def emg_documents(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    columns = ["time_s", "biceps", "triceps"] + draw(st.lists(st.sampled_from(["extra", "deltoid"]), max_size=2))
    order = draw(st.permutations(range(len(columns))))
    rate = draw(st.sampled_from([1000.0, 2000.0, 1111.1]))
    n = draw(st.integers(0, 12))
    rows = [[f"{k / rate:.9g}"] + [f"{v:.6g}" for v in rng.normal(0, 1e-3, len(columns) - 1)] for k in range(n)]
    header = list(columns)
    kinds = ["none", "drop_column", "rename_column", "bad_cell", "short_row", "nan", "backwards", "jitter",
             "comment", "blank", "bom", "nul", "latin1", "quote", "repeat_row", "huge", "huge_field"]
    mutations = [draw(st.sampled_from(kinds)) for _ in range(draw(st.integers(1, 3)))]
    prefix, encoding = "", "utf-8"
    for how in mutations:
        k = int(rng.integers(0, max(1, n)))
        if not header and how in ("drop_column", "rename_column"):
            continue
        if how == "drop_column":
            header.pop(int(rng.integers(0, len(header))))
        elif how == "rename_column":
            header[int(rng.integers(0, len(header)))] += "_x"
        elif rows and not rows[k] and how in ("bad_cell", "short_row", "nan", "huge"):
            continue
        elif rows and how == "bad_cell":
            rows[k][int(rng.integers(0, len(rows[k])))] = BAD_NUMBERS[int(rng.integers(0, len(BAD_NUMBERS)))]
        elif rows and how == "short_row":
            rows[k] = rows[k][:1]
        elif rows and how == "nan" and len(rows[k]) > 1:
            rows[k][1] = "nan"
        elif rows and how == "huge":
            rows[k][0] = "1e308"
        elif len(rows) > 2 and how == "backwards":
            rows[1][0], rows[2][0] = rows[2][0], rows[1][0]
        elif len(rows) > 2 and how == "jitter":
            rows[2][0] = f"{float(rows[2][0]) + 0.4 / rate:.9g}"
        elif how == "comment":
            rows.insert(k, ["# a comment"])
        elif how == "blank":
            rows.insert(k, [])
        elif how == "bom":
            prefix = "\ufeff"
        elif how == "nul":
            rows.insert(k, ["\0"])
        elif how == "latin1":
            encoding = "latin-1"
            rows.insert(k, ["µV"])
        elif how == "huge_field":  # beyond the csv module's field size limit
            rows.insert(k, ["1" * 200_000])
        elif how == "quote":
            rows.insert(k, ['"unterminated'])
        elif rows and how == "repeat_row":
            rows.insert(k, list(rows[k]))
    lines = [",".join(header)] + [",".join(r[i] for i in order if i < len(r)) if len(r) == len(columns) else ",".join(r)
                                  for r in rows]
    return prefix.encode("utf-8") + ("\n".join(lines) + "\n").encode(encoding)


@given(document=emg_documents())
@SETTINGS
def test_emg_from_its_grammar_mutated_is_a_recording_or_an_emg_error(tmp_path, document):
    path = tmp_path / "emg.csv"
    path.write_bytes(document)
    try:
        recording = read_emg_csv(path)
    except EmgCsvError as e:
        _one_line_naming(e, path)
        return
    assert len(recording.times_s) >= 2 and np.all(np.diff(recording.times_s) > 0)
    assert np.all(np.isfinite(recording.samples)) and recording.samples.shape == (len(recording.times_s), 2)
    assert 0.0 < recording.sample_rate < math.inf


def test_a_missing_emg_file_is_named(tmp_path):
    with pytest.raises(EmgCsvError, match="no such EMG file"):
        read_emg_csv(tmp_path / "absent.csv")


# --- Landmarks (NPZ of MediaPipe's 33 world landmarks) ---------------------------------------------

@st.composite
def landmark_archives(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    n = draw(st.integers(1, 6))
    arrays = {"times_s": np.arange(n) / 30.0 + 5.0, "world": rng.normal(0, 0.3, (n, 33, 3)),
              "visibility": rng.uniform(0, 1, (n, 33)), "right_hand": rng.uniform(0.5, 2.0, n),
              "left_hand": np.full(n, np.nan)}
    kinds = ["none", "drop", "shape", "nan", "inf", "huge", "backwards", "visibility", "hand", "text", "scalar",
             "empty", "dtype"]
    for how in [draw(st.sampled_from(kinds)) for _ in range(draw(st.integers(1, 3)))]:
        if how == "none":
            continue
        key = draw(st.sampled_from(sorted(arrays)))
        if how == "drop":
            arrays.pop(key)
            continue
        a = np.asarray(arrays[key])
        if how in ("backwards", "visibility", "hand"):  # a field's own impossible values
            key = {"backwards": "times_s", "visibility": "visibility", "hand": "right_hand"}[how]
            if key not in arrays or np.asarray(arrays[key]).dtype.kind != "f" or np.ndim(arrays[key]) == 0:
                continue
            a = np.asarray(arrays[key])
            arrays[key] = a[::-1].copy() if how == "backwards" else (a * 3.0 - 1.0 if how == "visibility"
                                                                     else np.full(a.shape, 9.0))
        elif how == "text":
            arrays[key] = np.array(["a"] * max(1, a.size))
        elif how == "scalar":
            arrays[key] = np.float64(1.0)
        elif how == "empty":
            arrays[key] = np.zeros((0,))
        elif a.dtype.kind != "f" or a.size == 0:
            continue  # the numeric mutations below need numbers
        elif how == "shape":
            arrays[key] = a[..., :-1] if a.ndim > 1 else a[:-1]
        elif how in ("nan", "inf"):
            a = a.astype(float).copy()
            a.flat[int(rng.integers(0, a.size))] = np.nan if how == "nan" else np.inf
            arrays[key] = a
        elif how == "huge":
            arrays[key] = a * 1e3
        elif how == "dtype":
            arrays[key] = a.astype(np.float16)
    buffer = io.BytesIO()
    np.savez(buffer, **arrays)
    data = buffer.getvalue()
    damage = draw(st.sampled_from(["none"] * 4 + ["truncate", "flip", "not_zip", "pickle"]))
    if damage == "truncate":
        data = data[: int(rng.integers(0, len(data)))]
    elif damage == "flip":
        i = int(rng.integers(0, len(data)))
        data = data[:i] + bytes([data[i] ^ 0xFF]) + data[i + 1:]
    elif damage == "not_zip":
        data = b"time_s,world\n1,2\n"
    elif damage == "pickle":
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w") as z:
            object_array = io.BytesIO()
            np.save(object_array, np.array([{"a": 1}], dtype=object), allow_pickle=True)
            z.writestr("times_s.npy", object_array.getvalue())
        data = buffer.getvalue()
    return data


def _zip_of_unknown_compression() -> bytes:
    """A landmark NPZ whose members claim a compression method zipfile does not know (found by
    this property: zipfile raised NotImplementedError, which reached the user as a traceback)."""
    buffer = io.BytesIO()
    np.savez(buffer, times_s=np.zeros(1), world=np.zeros((1, 33, 3)), visibility=np.zeros((1, 33)))
    data = bytearray(buffer.getvalue())
    for signature, offset in ((b"PK\x03\x04", 8), (b"PK\x01\x02", 10)):  # local and central headers
        start = 0
        while (start := data.find(signature, start)) >= 0:
            struct.pack_into("<H", data, start + offset, 99)
            start += 4
    return bytes(data)


@given(archive=landmark_archives())
@example(archive=_zip_of_unknown_compression())
@SETTINGS
def test_landmarks_from_their_grammar_mutated_are_a_recording_or_an_input_error(tmp_path, archive):
    path = tmp_path / "person.npz"
    path.write_bytes(archive)
    try:
        frames = LoadLandmarks(path)
    except InputError as e:
        _one_line_naming(e, path)
        return
    n = frames.num_frames
    assert frames.world.shape == (n, 33, 3) and frames.visibility.shape == (n, 33)
    assert frames.times_s[0] == 0.0 and np.all(np.diff(frames.times_s) > 0)
    assert np.all(np.abs(frames.world[np.isfinite(frames.world)]) <= 10.0)
    assert np.all((frames.visibility >= 0) & (frames.visibility <= 1))


def test_a_missing_landmark_file_is_named(tmp_path):
    with pytest.raises(InputError, match="no such landmark file"):
        LoadLandmarks(tmp_path / "absent.npz")


# --- MXTP02 (the MVN network stream's pose datagram) ---------------------------------------------

@pytest.fixture(scope="module")
def receiver():
    with MvnStreamReceiver(port=0) as rx:
        yield rx


@st.composite
def mxtp02_datagrams(draw):
    """Xsens's "MVN real-time network streaming protocol": a 24-byte header (ID string "MXTP02",
    sample counter, datagram counter, number of items, time code, character ID, body segments,
    props, fingers, reserved, payload size) then per segment its ID and position and quaternion as
    big-endian float32, each field here mutable."""
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    fields = {"ident": b"MXTP02", "counter": draw(st.integers(0, 2**32 - 1)), "datagram": 0x80, "items": 23,
              "time": draw(st.integers(0, 2**32 - 1)), "character": 0, "segments": 23, "props": 0, "fingers": 0,
              "reserved": 0}
    ids = list(range(1, 24))
    values = np.concatenate([rng.normal(0, 1, (23, 3)), _quaternions(rng, 23)], axis=1).astype(np.float32)
    kinds = ["none", "ident", "items", "segments", "ids", "nan", "inf", "non_unit", "props"]
    for how in [draw(st.sampled_from(kinds)) for _ in range(draw(st.integers(1, 2)))]:
        if how == "ident":
            fields["ident"] = b"MXTP01"
        elif how == "items":
            fields["items"] = draw(st.sampled_from([0, 22, 24, 255]))
        elif how == "segments":
            fields["segments"] = draw(st.sampled_from([0, 22, 24]))
        elif how == "ids":
            ids[int(rng.integers(0, 23))] = draw(st.sampled_from([0, 24, -1, 5]))
        elif how in ("nan", "inf"):
            values[int(rng.integers(0, 23)), int(rng.integers(0, 7))] = np.nan if how == "nan" else np.inf
        elif how == "non_unit":
            values[int(rng.integers(0, 23)), 3:] *= 1.5
        elif how == "props":
            fields["props"] = 4
    body = b"".join(struct.pack(">i7f", i, *v) for i, v in zip(ids, values))
    payload = len(body)
    header = struct.pack(">6sIBBIBBBBHH", fields["ident"], fields["counter"], fields["datagram"], fields["items"],
                         fields["time"], fields["character"], fields["segments"], fields["props"], fields["fingers"],
                         fields["reserved"], payload)
    data = header + body
    if draw(st.integers(0, 7)) == 0:
        data = data[: draw(st.integers(0, len(data)))]
    elif draw(st.integers(0, 7)) == 0:
        data += b"\0" * draw(st.integers(1, 40))
    return data, fields, values, ids


@given(datagram=mxtp02_datagrams())
@SETTINGS
def test_mxtp02_from_its_grammar_mutated_is_a_pose_or_none(receiver, datagram):
    data, fields, values, ids = datagram
    parsed = receiver.parse(data)
    intact = (fields["ident"] == b"MXTP02" and fields["segments"] == 23 and fields["items"] == 23 and
              ids == list(range(1, 24)) and np.all(np.isfinite(values)) and
              np.allclose(np.linalg.norm(values[:, 3:].astype(float), axis=1), 1.0, atol=1e-2) and
              len(data) == 24 + 23 * 32)
    if not intact:
        assert parsed is None
        return
    positions, quaternions, counter, time_code = parsed
    assert counter == fields["counter"] and time_code == fields["time"]
    np.testing.assert_array_equal(positions, values[:, :3].astype(float))
    np.testing.assert_array_equal(quaternions, values[:, 3:].astype(float))

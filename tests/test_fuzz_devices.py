"""Grammar-based fuzzing of the devices' wire readers: the Trigno SDK's data frames and command
replies (Delsys's "Trigno SDK User's Guide": 16 little-endian float32 EMG channels per frame on the
data port; ASCII commands and replies ended by CR LF CR LF on the command port) and the LCM
messages (Drake's lcmtypes: lcmt_panda_command, lcmt_panda_status, lcmt_drake_signal), each built
from its definition, then cut, split and mutated field by field. What a reader accepts is exactly
what was sent; what it refuses is None or one line naming what was wrong.

tests/fuzz_coverage.py measures these readers' branches with this module among the fuzz tests."""

import math

import drake as lcmtypes
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis_profiles import Examples

from moca_drake.app.lcm_sim import CheckTorqueCommand
from moca_drake.devices.lcm_robot import BASE_STATUS_NAMES, DECODE_ERRORS, DecodeArmStatus, DecodeSignal
from moca_drake.devices.trigno import CommandLink, FrameAssembler, sample_rate_of, screen_frames
from moca_drake.errors import InputError

SETTINGS = settings(max_examples=Examples(200))
PANDA_LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])  # Franka's tau_max (N m)
ODD = [math.nan, math.inf, -math.inf, 3e38, -1e-40, 0.0]  # float32: its largest, a subnormal


# --- Trigno: the data port's frames ----------------------------------------------------------------

@given(n=st.integers(0, 6), cuts=st.lists(st.integers(0, 6 * 64 + 70), max_size=8), odd=st.booleans(),
       tail=st.integers(0, 63), seed=st.integers(0, 2**31 - 1))
@SETTINGS
def test_trigno_frames_split_anyhow_are_the_frames_sent(n, cuts, odd, tail, seed):
    """n frames (plus a partial one) cut into TCP reads at any points: the frames come out whole,
    in order, bit for bit (NaN and Inf included: the client judges them), the rest pending."""
    rng = np.random.default_rng(seed)
    frames = rng.normal(0, 1e-3, (n, 16)).astype("<f4")
    if odd and n:
        frames[int(rng.integers(0, n)), int(rng.integers(0, 16))] = ODD[int(rng.integers(0, len(ODD)))]
    stream = frames.tobytes() + rng.bytes(tail)
    bounds = sorted({min(c, len(stream)) for c in cuts} | {0, len(stream)})
    assembler, out = FrameAssembler(), []
    for a, b in zip(bounds, bounds[1:]):
        got = assembler.feed(stream[a:b])
        assert got.shape[1:] == (16,)
        out.append(got)
    got = np.vstack(out) if out else np.zeros((0, 16))
    np.testing.assert_array_equal(got, frames.astype(float))
    assert assembler.pending_bytes == tail


@given(bits=st.lists(st.lists(st.one_of(st.integers(0, 2**32 - 1), st.sampled_from(
           [0x7FC00000, 0x7F800000, 0xFF800000, 0x7F7FFFFF, 0x00000001, 0x3A83126F, 0xBA83126F])),
           min_size=16, max_size=16), max_size=12),
       columns=st.lists(st.integers(0, 15), min_size=2, max_size=2, unique=True),
       max_abs_volts=st.sampled_from([5e-3, 0.011, 1.0]))
@SETTINGS
def test_trigno_frames_screened_drop_exactly_what_no_electrode_gives(bits, columns, max_abs_volts):
    """Any float32 bit patterns as the server's frames (NaN, Inf, the largest float, subnormals,
    ±1 mV): the two channels are kept where both are finite and within max_abs_volts, else the
    frame is dropped (NaN in both) and counted, frame by frame, in order."""
    frames = np.array(bits, dtype="<u4").reshape(-1, 16).view("<f4")
    block, bad = screen_frames(frames, tuple(columns), max_abs_volts)
    assert block.shape == (len(frames), 2)
    expected_bad = 0
    for row, out in zip(frames, block):
        pair = [float(row[columns[0]]), float(row[columns[1]])]
        good = all(math.isfinite(v) and abs(v) <= max_abs_volts for v in pair)
        expected_bad += not good
        if good:
            assert out.tolist() == pair
        else:
            assert np.all(np.isnan(out))
    assert bad == expected_bad


def test_trigno_frames_too_narrow_are_refused():
    with pytest.raises(ValueError, match="16 channels at least"):
        screen_frames(np.zeros((3, 4)), (0, 15), 1.0)


# --- Trigno: the command port's replies ------------------------------------------------------------

class _Socket:
    """The command socket as CommandLink reads it: recv() hands out ``data`` in the given pieces,
    then b"" (the server closed)."""

    def __init__(self, data: bytes, cuts):
        bounds = sorted({min(c, len(data)) for c in cuts} | {0, len(data)})
        self.pieces = [data[a:b] for a, b in zip(bounds, bounds[1:])]
        self.sent = b""

    def settimeout(self, timeout):
        pass

    def recv(self, size):
        return self.pieces.pop(0) if self.pieces else b""

    def sendall(self, data):
        self.sent += data


replies = st.lists(st.one_of(st.sampled_from(["OK", "0.0135", "27", "INVALID COMMAND", "CANNOT COMPLETE",
                                               "Delsys Trigno System Digital Protocol Version 3.6.0", "ON",
                                               "invalid command"]),
                             st.text(st.characters(min_codepoint=32, max_codepoint=0x2FF), max_size=20)),
                   min_size=1, max_size=5)


@given(texts=replies, cuts=st.lists(st.integers(0, 400), max_size=10), truncated=st.booleans())
@SETTINGS
def test_trigno_replies_split_anyhow_are_read_in_order(texts, cuts, truncated):
    """Replies (any text, non-ASCII included) ended by CR LF CR LF, split into reads anyhow: each
    read_reply() gives the next reply, stripped; a reply the server never ends is a closed
    connection, not a wrong reply; ask() names the command the server refuses."""
    wire = [t.replace("\r\n\r\n", " ") for t in texts]
    data = b"".join(t.encode("utf-8") + b"\r\n\r\n" for t in wire)
    if truncated:
        data = data[:-2]
    link = CommandLink(_Socket(data, cuts), "emg:trigno:127.0.0.1:50040:50043")
    for k, text in enumerate(wire):
        if truncated and k == len(wire) - 1:
            with pytest.raises(ConnectionError):
                link.read_reply(0.1)
            return
        assert link.read_reply(0.1) == text.encode("utf-8").decode("ascii", errors="replace").strip()
    link = CommandLink(_Socket(data, cuts), "emg:trigno:127.0.0.1:50040:50043")
    first = wire[0].encode("utf-8").decode("ascii", errors="replace").strip()
    if first.upper() in ("INVALID COMMAND", "CANNOT COMPLETE"):
        with pytest.raises(InputError, match=r"^emg:trigno:127\.0\.0\.1:50040:50043: the Trigno SDK server answered "
                                             r".* to START\.$"):
            link.ask("START", 0.1)
    elif not (truncated and len(wire) == 1):
        assert link.ask("START", 0.1) == first
        assert link._sock.sent == b"START\r\n\r\n"


@given(interval=st.one_of(st.sampled_from(["0.0135", "0.0135000", "1.35e-2", "0.016", "0", "-0.0135", "nan",
                                           "inf", "", "0.0135 s", "1e9", "OK"]), st.text(max_size=8)),
       samples=st.one_of(st.sampled_from(["27", "26", "1", "0", "-27", "1001", "27.0", "", "nan", "OK"]),
                         st.text(max_size=6)))
@SETTINGS
def test_trigno_rate_replies_are_a_rate_or_name_the_query(interval, samples):
    """FRAME INTERVAL? and MAX SAMPLES EMG? replies of any text: the rate n / interval when both are
    plausible (interval 0.1 ms to 1 s, 1 to 1000 samples), else one line naming the query."""
    where = "emg:trigno:127.0.0.1:50040:50043"
    try:
        rate = sample_rate_of(interval, samples, where)
    except InputError as e:
        text = str(e)
        assert text.startswith(where) and "\n" not in text
        assert ("FRAME INTERVAL?" in text) or ("MAX SAMPLES EMG?" in text)
        return
    assert 1e-4 <= float(interval) <= 1.0 and 1 <= int(samples) <= 1000
    assert rate == int(samples) / float(interval)


# --- LCM: the messages ----------------------------------------------------------------------------

@st.composite
def panda_commands(draw):
    """lcmt_panda_command as drake-franka-driver takes it in torque mode, then a field mutated."""
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    msg = lcmtypes.lcmt_panda_command()
    msg.utime = draw(st.integers(-2**63, 2**63 - 1))
    msg.control_mode_expected = lcmtypes.lcmt_panda_status.CONTROL_MODE_TORQUE
    tau = list(rng.uniform(-1, 1, 7) * PANDA_LIMITS)
    positions, velocities = [], []
    how = draw(st.sampled_from(["none", "none", "mode", "positions", "velocities", "count", "non_finite", "over",
                                "at_limit", "truncate", "other_type"]))
    if how == "mode":
        msg.control_mode_expected = draw(st.sampled_from([m for m in (0, 1, 2, 3, 4, 5, -1, 127)
                                                          if m != lcmtypes.lcmt_panda_status.CONTROL_MODE_TORQUE]))
    elif how == "positions":
        positions = list(rng.normal(size=7))
    elif how == "velocities":
        velocities = list(rng.normal(size=draw(st.integers(1, 7))))
    elif how == "count":
        tau = tau[:draw(st.sampled_from([0, 1, 6]))] if draw(st.booleans()) else tau + [0.0]
    elif how == "non_finite":
        tau[int(rng.integers(0, 7))] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    elif how == "over":
        i = int(rng.integers(0, 7))
        tau[i] = float(np.sign(rng.normal()) * PANDA_LIMITS[i] * draw(st.sampled_from([1.001, 1.5, 1e6])))
    elif how == "at_limit":
        tau = list(np.sign(rng.normal(size=7)) * PANDA_LIMITS)
    msg.num_joint_position, msg.joint_position = len(positions), positions
    msg.num_joint_velocity, msg.joint_velocity = len(velocities), velocities
    msg.num_joint_torque, msg.joint_torque = len(tau), tau
    data = msg.encode()
    if how == "truncate":
        data = data[:draw(st.integers(0, len(data) - 1))]
    elif how == "other_type":
        data = lcmtypes.lcmt_drake_signal().encode()
    return data, how, msg


@given(command=panda_commands())
@SETTINGS
def test_panda_commands_are_taken_exactly_or_refused_with_the_field(command):
    """A command decodes or raises one of DECODE_ERRORS (lcm-sim stops on it: a message that is not
    an lcmt_panda_command); a decoded one passes CheckTorqueCommand only in torque mode with 7 finite
    torques within the Panda's limits and no positions or velocities, and its refusal names the
    field."""
    data, how, sent = command
    try:
        msg = lcmtypes.lcmt_panda_command.decode(data)
    except DECODE_ERRORS:
        assert how in ("truncate", "other_type")
        return
    assert how not in ("truncate", "other_type") or data == sent.encode()
    why = CheckTorqueCommand(msg, PANDA_LIMITS)
    if how in ("none", "at_limit"):
        assert why is None and list(msg.joint_torque) == list(sent.joint_torque)
        return
    assert why is not None and "\n" not in why
    expected = {"mode": "control_mode_expected", "positions": "num_joint_position", "velocities": "num_joint_velocity",
                "count": "num_joint_torque", "non_finite": "is not finite", "over": "tau_J_range_violation"}[how]
    assert expected in why, why


@st.composite
def panda_statuses(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    msg = lcmtypes.lcmt_panda_status()
    n = 7
    how = draw(st.sampled_from(["none", "none", "joints", "non_finite_q", "non_finite_v", "truncate", "other_type"]))
    if how == "joints":
        n = draw(st.sampled_from([0, 1, 6, 8]))
    msg.utime, msg.num_joints = draw(st.integers(-2**63, 2**63 - 1)), n
    for field in ("joint_position", "joint_position_desired", "joint_velocity", "joint_velocity_desired",
                  "joint_acceleration_desired", "joint_torque", "joint_torque_desired", "joint_torque_external"):
        setattr(msg, field, list(rng.normal(size=n)))
    if how in ("non_finite_q", "non_finite_v"):
        values = list(msg.joint_position if how == "non_finite_q" else msg.joint_velocity)
        values[int(rng.integers(0, n))] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        setattr(msg, "joint_position" if how == "non_finite_q" else "joint_velocity", values)
    data = msg.encode()
    if how == "truncate":
        data = data[:draw(st.integers(0, len(data) - 1))]
    elif how == "other_type":
        data = lcmtypes.lcmt_panda_command().encode()
    return data, how, msg


@given(status=panda_statuses())
@SETTINGS
def test_panda_statuses_are_the_arms_state_or_none(status):
    """The controller's side takes (utime, q, v) of 7 finite joints exactly as sent; anything else,
    truncated or of another type included, is None (counted as refused)."""
    data, how, sent = status
    parsed = DecodeArmStatus(data)
    if how != "none":
        assert parsed is None
        return
    utime, q, v = parsed
    assert utime == sent.utime
    np.testing.assert_array_equal(q, sent.joint_position)
    np.testing.assert_array_equal(v, sent.joint_velocity)


@st.composite
def drake_signals(draw):
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    names = list(BASE_STATUS_NAMES)
    values = list(rng.normal(size=len(names)))
    how = draw(st.sampled_from(["none", "none", "renamed", "reordered", "short", "long", "non_finite", "truncate",
                                "other_type"]))
    if how == "renamed":
        names[int(rng.integers(0, len(names)))] += "_"
    elif how == "reordered":
        names = names[1:] + names[:1]
    elif how == "short":
        names, values = names[:-1], values[:-1]
    elif how == "long":
        names, values = names + ["extra"], values + [0.0]
    elif how == "non_finite":
        values[int(rng.integers(0, len(values)))] = draw(st.sampled_from([math.nan, math.inf]))
    msg = lcmtypes.lcmt_drake_signal()
    msg.dim, msg.coord, msg.val = len(names), names, values
    msg.timestamp = draw(st.integers(-2**63, 2**63 - 1))
    data = msg.encode()
    if how == "truncate":
        data = data[:draw(st.integers(0, len(data) - 1))]
    elif how == "other_type":
        data = lcmtypes.lcmt_panda_status().encode()
    return data, how, msg


@given(signal=drake_signals())
@SETTINGS
def test_base_signals_are_the_named_finite_values_or_none(signal):
    """The base's status as lcmt_drake_signal: its values when the coordinates are exactly the six
    named ones, in order, and finite; else None."""
    data, how, sent = signal
    decoded = DecodeSignal(data, BASE_STATUS_NAMES)
    if how != "none":
        assert decoded is None
        return
    timestamp, values = decoded
    assert timestamp == sent.timestamp
    np.testing.assert_array_equal(values, sent.val)

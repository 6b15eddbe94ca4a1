"""MVNX and EMG CSV readers, and playback, on files written here in the formats' layouts."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from moca_drake.human.arm_model import ArmSegmentRotations
from moca_drake.human.body_model import INDEX, NUM_SEGMENTS, SEGMENTS, ForwardKinematics, MakeBodyModel
from moca_drake.devices.emg_csv import EmgCsvError, read_emg_csv
from moca_drake.human.human_signal import unpack_poses
from moca_drake.devices.mvnx import BodyModelFromMvnx, MvnxError, WriteMvnx, read_mvnx
from moca_drake.human.postures import StandingPose
from moca_drake.devices.recorded_operator import RecordedOperator

BODY = MakeBodyModel()
CHILD_JOINT = {"L5": "jL5S1", "RightForeArm": "jRightElbow", "RightUpperArm": "jRightShoulder",
               "RightHand": "jRightWrist"}


def frame_pose(t):
    """A posture that moves: the right arm rises forward, the elbow bends."""
    rel = np.tile(np.eye(3), (NUM_SEGMENTS, 1, 1))
    q = np.array([0.8 * t, 0.1, 0.0, 0.3 + 0.5 * t, 0.0, 0.0, 0.0])
    R_UA, R_FA, R_H = ArmSegmentRotations(q)
    rel[INDEX["RightUpperArm"]] = R_UA
    rel[INDEX["RightForeArm"]] = R_UA.T @ R_FA
    rel[INDEX["RightHand"]] = R_FA.T @ R_H
    p0, R = StandingPose(BODY, rel)
    return ForwardKinematics(BODY, p0, R), R, q


def write_mvnx(path, frames=30, rate=60.0, corrupt=None, pose=None, configuration="FullBody"):
    """An MVNX v4 file (moca_drake.devices.mvnx.WriteMvnx) of the posture ``pose(t)`` (positions,
    orientations, _), by default frame_pose, at ``rate``; ``corrupt`` damages it as named."""
    pose = pose or frame_pose
    times = np.arange(frames) / rate
    postures = [pose(t) for t in times]
    WriteMvnx(path, times, np.array([p for p, _, _ in postures]), np.array([R for _, R, _ in postures]), BODY,
              configuration=configuration, frame_rate=rate)
    text = path.read_text()

    def frame_field(index, name):
        """The span of frame ``index``'s <name> text."""
        start = text.index(f"<{name}>", text.index(f'index="{index}"')) + len(name) + 2
        return start, text.index(f"</{name}>", start)

    if corrupt == "missing_segment":
        start = text.index('<segment label="LeftHand"')
        text = text[:start] + text[text.index("</segment>", start) + len("</segment>"):]
    elif corrupt == "short_orientation":
        a, b = frame_field(5, "orientation")
        text = text[:a] + " ".join(text[a:b].split()[:-4]) + text[b:]
    elif corrupt == "not_a_number":
        a, b = frame_field(7, "position")
        values = text[a:b].split()
        values[3] = "abc"
        text = text[:a] + " ".join(values) + text[b:]
    elif corrupt == "truncated":
        text = text[: int(len(text) * 0.6)]
    path.write_text(text)
    return path


def test_read_mvnx(tmp_path):
    rec = read_mvnx(write_mvnx(tmp_path / "a.mvnx", frames=30))
    assert rec.frame_rate == 60.0 and rec.num_frames == 30
    assert rec.segment_names == SEGMENTS
    assert rec.positions.shape == (30, 23, 3) and rec.orientations.shape == (30, 23, 4)
    np.testing.assert_allclose(rec.times_s[:3], [0.0, 0.017, 0.033], atol=1e-9)
    assert set(rec.calibration) == {"identity", "tpose"}
    assert rec.foot_contacts.shape == (30, 4)
    p, _, _ = frame_pose(10 / 60.0)
    np.testing.assert_allclose(rec.positions[10], p, atol=2e-6)


def test_playback_gives_model_frames(tmp_path):
    """The played-back segment orientations are this project's (arm frames converted): the arm
    joint angles read from them are those that generated the file."""
    from moca_drake.human.arm_model import ArmStateFromPoses

    rec = read_mvnx(write_mvnx(tmp_path / "b.mvnx", frames=60))
    source = RecordedOperator(rec)
    sim = Simulator(source)
    ctx = sim.get_mutable_context()
    sim.AdvanceTo(0.5)
    p, R = unpack_poses(source.GetOutputPort("segment_poses").Eval(ctx))
    q, _, _ = ArmStateFromPoses(p, R)
    k = int(np.searchsorted(rec.times_s, 0.5 + 1e-9, side="right")) - 1
    _, _, q_true = frame_pose(rec.times_s[k])
    np.testing.assert_allclose(q, q_true, atol=1e-4)


def test_body_model_from_mvnx_matches_the_points(tmp_path):
    rec = read_mvnx(write_mvnx(tmp_path / "c.mvnx"))
    model = BodyModelFromMvnx(rec, mass=75.0)
    np.testing.assert_allclose(model.offsets[INDEX["RightForeArm"]], BODY.offsets[INDEX["RightForeArm"]], atol=1e-6)
    assert model.total_mass == pytest.approx(75.0)


@pytest.mark.parametrize("corrupt, message", [
    ("truncated", "malformed XML after frame"),
    ("short_orientation", "frame 5.*orientation.*expected 92"),
    ("not_a_number", "frame 7.*not a number"),
    ("missing_segment", "missing: LeftHand"),
])
def test_malformed_mvnx_names_the_file_and_frame(tmp_path, corrupt, message):
    path = write_mvnx(tmp_path / f"{corrupt}.mvnx", frames=20, corrupt=corrupt)
    with pytest.raises(MvnxError, match=message) as err:
        read_mvnx(path)
    assert str(path) in str(err.value)


def test_missing_mvnx_file(tmp_path):
    with pytest.raises(MvnxError, match="no such MVNX file"):
        read_mvnx(tmp_path / "nothing.mvnx")


def write_emg(path, rows, header="time_s,biceps,triceps"):
    path.write_text(header + "\n" + "\n".join(",".join(str(v) for v in r) for r in rows) + "\n")
    return path


def test_read_emg_csv(tmp_path):
    t = np.arange(0, 1, 0.001)
    rows = np.column_stack([t, np.sin(t), np.cos(t)])
    rec = read_emg_csv(write_emg(tmp_path / "e.csv", rows, header="# comment\ntime_s,triceps,biceps,other"))
    assert rec.sample_rate == pytest.approx(1000.0)
    np.testing.assert_allclose(rec.samples[:, 0], np.cos(t))  # biceps column, wherever it is


@pytest.mark.parametrize("case, message", [("header", "lacks triceps"), ("text", "line 4"), ("time", "does not increase")])
def test_malformed_emg_csv(tmp_path, case, message):
    rows = [[0.000, 1, 2], [0.001, 1, 2], [0.002, 1, 2], [0.003, 1, 2]]
    header = "time_s,biceps,triceps"
    if case == "header":
        header = "time_s,biceps"
    elif case == "text":
        rows[2][1] = "x"
    elif case == "time":
        rows[3][0] = 0.0015
    with pytest.raises(EmgCsvError, match=message):
        read_emg_csv(write_emg(tmp_path / "bad.csv", rows, header))


def test_playback_emits_the_emg_of_each_frame(tmp_path):
    rec = read_mvnx(write_mvnx(tmp_path / "f.mvnx", frames=60))
    t = np.arange(0, 1, 0.001)
    emg = read_emg_csv(write_emg(tmp_path / "g.csv", np.column_stack([t, t, -t])))
    source = RecordedOperator(rec, emg, period=1 / 80)
    ctx = source.CreateDefaultContext()
    ctx.SetTime(0.5)
    block = source.GetOutputPort("emg").Eval(ctx)
    assert block.shape[1] == 2 and 12 <= block.shape[0] <= 13
    np.testing.assert_allclose(block[-1], [0.5, -0.5], atol=1e-9)


@pytest.mark.parametrize("case, message", [
    ("slow", "too low for surface EMG"),
    ("short", "needs at least 1 s"),
    ("flat", "channels carry no signal"),
    ("malformed", "line 4"),
])
def test_bad_emg_files_are_one_line_naming_the_file(tmp_path, capsys, case, message):
    """`moca-drake run ... --operator mvnx:FILE,emg:FILE` with an EMG file that cannot be used:
    one line naming the file, exit code 2, before anything is simulated."""
    from moca_drake.app.cli import main

    motion = write_mvnx(tmp_path / "m.mvnx", frames=30)
    rate, seconds = (200.0, 3.0) if case == "slow" else (1000.0, 0.6 if case == "short" else 3.0)
    t = np.arange(int(rate * seconds)) / rate
    noise = np.random.default_rng(0).normal(0.0, 1.0, (t.size, 2))
    path = write_emg(tmp_path / f"{case}.csv", np.column_stack([t, np.zeros_like(noise) if case == "flat" else noise]))
    if case == "malformed":
        lines = path.read_text().splitlines()
        lines[3] = "0.002,abc,1.0"
        path.write_text("\n".join(lines) + "\n")
    assert main(["run", "navigation", "--operator", f"mvnx:{motion},emg:{path}", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and message in err and "Traceback" not in err and err.count("\n") == 1


def test_emg_filters_follow_the_file_rate(tmp_path):
    """A 2 kHz EMG file is filtered at 2 kHz: its MVC normalisation equals that of the same
    signal's envelope computed with 2 kHz filters (not the 1 kHz default's)."""
    from moca_drake.human.emg import EmgConfig, EmgProcessor, mvc_from_recording
    from moca_drake.devices.operator_source import _recorded_mvc

    rate = 2000.0
    t = np.arange(int(rate * 4.0)) / rate
    x = np.random.default_rng(1).normal(0.0, 1.0, (t.size, 2)) * (1.0 + 0.5 * np.sin(2 * np.pi * 0.5 * t))[:, None]
    emg = read_emg_csv(write_emg(tmp_path / "fast.csv", np.column_stack([t, x])))
    config = EmgConfig()
    mvc = _recorded_mvc(config, emg)
    assert config.sample_rate == pytest.approx(rate)
    expected = mvc_from_recording(EmgProcessor(EmgConfig(sample_rate=rate)), emg.samples, percentile=99.0)
    np.testing.assert_allclose(mvc, expected, rtol=1e-12)
    wrong = mvc_from_recording(EmgProcessor(EmgConfig(sample_rate=1000.0)), emg.samples, percentile=99.0)
    assert np.abs(wrong - expected).max() > 1e-3 * np.abs(expected).max()


@pytest.mark.parametrize("rate", ["0", "-60", "inf", "nan", "1e9"])
def test_an_impossible_frame_rate_is_refused_naming_the_file(tmp_path, rate):
    path = write_mvnx(tmp_path / "rate.mvnx", frames=5)
    path.write_text(path.read_text().replace('frameRate="60"', f'frameRate="{rate}"'))
    with pytest.raises(MvnxError, match=f"{path}.*frameRate"):
        read_mvnx(path)


def test_an_emg_file_that_is_not_text_is_refused_naming_the_file_and_line(tmp_path):
    path = tmp_path / "binary.csv"
    path.write_bytes(b"time_s,biceps,triceps\n0.0,1,2\n\x80\x81\x82\n")
    with pytest.raises(EmgCsvError, match=f"{path}: line 3: not text"):
        read_emg_csv(path)

"""Live EMG from a Delsys Trigno SDK server (moca_drake.devices.trigno), against a Trigno-like server
on 127.0.0.1 in this process written to the SDK guide (MAN-025) as its open clients quote it: the
banner; a command runs only once its packet ends with two CR LF pairs and every reply ends with two
as well, sent cut at a random byte; FRAME INTERVAL? 0.0135 s and MAX SAMPLES EMG? 26 (legacy
Trigno, 1925.926 Hz), 29 (Avanti, 2148.148 Hz) or, with UPSAMPLE ON, 27 (2000 Hz); unknown commands
answered INVALID COMMAND; 16 float32 channels sent once per 13.5 ms frame, in chunks that end
mid-row."""

import socket
import threading
import time

import numpy as np
import pytest

from conftest import wait_for

from moca_drake.errors import InputError
from moca_drake.devices.trigno import (
    FRAME_BYTES, NUM_CHANNELS, FrameAssembler, RecordTrigno, TrignoClient, TrignoConfig, TrignoEmg,
)
from moca_drake.devices.operator_source import OperatorSource

FRAME_INTERVAL = 0.0135


class FakeTrigno:
    """The SDK server's two ports. Channel c carries ``amplitude(t)[k]`` times unit Gaussian noise
    for the k-th of ``emg_channels`` (1-based), the others a slow ramp (``nan(t)`` True: NaN on the
    EMG channels); every frame interval the frame's samples are sent in two pieces cut at a random
    byte. ``native`` samples per frame (26 legacy, 29 Avanti), 27 with ``upsample``. ``stall``
    pauses the data, ``drop()`` closes it. ``refuse`` names a command answered INVALID COMMAND."""

    def __init__(self, emg_channels=(3, 4), amplitude=lambda t: (1e-3, 1e-3), seed=0, native=26, upsample=False,
                 nan=lambda t: False, refuse=None):
        self.emg_channels, self.amplitude, self.nan, self.refuse = emg_channels, amplitude, nan, refuse
        self.native, self.upsample = native, upsample
        self.rng = np.random.default_rng(seed)
        self.stall = threading.Event()
        self.started = threading.Event()
        self.commands = []
        self.lines_without_packet_end = 0  # command text that never got its double CR LF
        self.sent = []  # every row sent, (n, 16)
        self._stop = threading.Event()
        self._cmd = socket.create_server(("127.0.0.1", 0))
        self._data = socket.create_server(("127.0.0.1", 0))
        self.command_port, self.data_port = self._cmd.getsockname()[1], self._data.getsockname()[1]
        self._data_conn = None
        self._threads = [threading.Thread(target=f, daemon=True) for f in (self._serve_commands, self._serve_data)]
        for thread in self._threads:
            thread.start()

    @property
    def samples_per_frame(self) -> int:
        return 27 if self.upsample else self.native

    @property
    def rate(self) -> float:
        return self.samples_per_frame / FRAME_INTERVAL

    def spec(self, channels="/3/4"):
        return f"127.0.0.1:{self.command_port}:{self.data_port}{channels}"

    def _reply(self, conn, text: str) -> None:
        data = text.encode() + b"\r\n\r\n"
        cut = int(self.rng.integers(1, len(data)))
        conn.sendall(data[:cut])
        time.sleep(0.001)
        conn.sendall(data[cut:])

    def _answer(self, command: str) -> str:
        if command == self.refuse:
            return "INVALID COMMAND"
        answers = {"FRAME INTERVAL?": f"{FRAME_INTERVAL}", "MAX SAMPLES EMG?": str(self.samples_per_frame),
                   "UPSAMPLING?": "ON" if self.upsample else "OFF"}
        if command in answers:
            return answers[command]
        if command in ("START", "STOP"):
            if command == "START":
                self.started.set()
            return "OK"
        if command in ("UPSAMPLE ON", "UPSAMPLE OFF"):
            self.upsample = command.endswith("ON")
            return "OK"
        return "INVALID COMMAND"

    def _serve_commands(self):
        while not self._stop.is_set():
            try:
                self._cmd.settimeout(0.2)
                conn, _ = self._cmd.accept()
            except OSError:
                continue
            with conn:
                self._reply(conn, "Delsys Trigno System Digital Protocol Version 3.6.0 ")
                buffer = b""
                conn.settimeout(0.2)
                while not self._stop.is_set():
                    try:
                        chunk = conn.recv(256)
                    except socket.timeout:
                        if buffer and b"\r\n\r\n" not in buffer:
                            self.lines_without_packet_end += 1  # a packet the guide's server never runs
                            buffer = b""
                        continue
                    except OSError:
                        break
                    if not chunk:
                        break
                    buffer += chunk
                    while b"\r\n\r\n" in buffer:
                        packet, buffer = buffer.split(b"\r\n\r\n", 1)
                        command = packet.decode().strip()
                        self.commands.append(command)
                        self._reply(conn, self._answer(command))

    def _serve_data(self):
        self._data.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _ = self._data.accept()
            except OSError:
                continue
            self._data_conn = conn
            start, frames_sent = time.perf_counter(), 0
            try:
                while not self._stop.is_set():
                    time.sleep(0.002)
                    due = int((time.perf_counter() - start) / FRAME_INTERVAL)
                    if self.stall.is_set() or not self.started.is_set():
                        frames_sent = due
                        continue
                    if due <= frames_sent:
                        continue
                    m = self.samples_per_frame
                    first = frames_sent * m
                    n = (due - frames_sent) * m
                    t = (first + np.arange(n)) / self.rate
                    rows = np.tile(((first + np.arange(n)) % 1000)[:, None] * 1e-6, (1, NUM_CHANNELS))
                    for k, c in enumerate(self.emg_channels):
                        a = np.array([self.amplitude(ti)[k] for ti in t])
                        rows[:, c - 1] = a * self.rng.normal(size=n)
                        rows[[self.nan(ti) for ti in t], c - 1] = np.nan
                    data = rows.astype("<f4").tobytes()
                    self.sent.append(rows.astype("<f4").astype(float))
                    cut = int(self.rng.integers(1, len(data)))
                    conn.sendall(data[:cut])
                    time.sleep(0.001)
                    conn.sendall(data[cut:])
                    frames_sent = due
            except OSError:
                pass
            finally:
                conn.close()

    def drop(self):
        if self._data_conn is not None:
            self._data_conn.close()

    def close(self):
        self._stop.set()
        for s in (self._cmd, self._data):
            s.close()
        for thread in self._threads:
            thread.join(timeout=1.0)


@pytest.fixture
def server():
    s = FakeTrigno()
    yield s
    s.close()


def test_frames_are_reassembled_across_reads():
    """Bytes cut anywhere, even inside a float, come out as the same frames."""
    rng = np.random.default_rng(1)
    frames = rng.normal(size=(50, NUM_CHANNELS)).astype("<f4")
    data = frames.tobytes()
    cuts = np.sort(rng.choice(np.arange(1, len(data)), size=30, replace=False))
    assembler, out = FrameAssembler(), []
    for a, b in zip(np.r_[0, cuts], np.r_[cuts, len(data)]):
        out.append(assembler.feed(data[a:b]))
    np.testing.assert_array_equal(np.vstack(out), frames.astype(float))
    assert assembler.pending_bytes == 0
    assert len(assembler.feed(data[:FRAME_BYTES - 1])) == 0 and assembler.pending_bytes == FRAME_BYTES - 1


def test_the_source_and_its_channels_are_parsed():
    c = TrignoConfig.Parse("10.0.0.7")
    assert (c.host, c.command_port, c.data_port, c.channels) == ("10.0.0.7", 50040, 50041, (1, 2))
    c = TrignoConfig.Parse("127.0.0.1:6000:6001/5/9")
    assert (c.command_port, c.data_port, c.channels) == (6000, 6001, (5, 9))
    for bad in ("", "h:1", "h:a:b", "h:1:70000", "h/3", "h/3/3", "h/0/2", "h/3/17"):
        with pytest.raises(InputError, match="emg:trigno"):
            TrignoConfig.Parse(bad)
    source = OperatorSource.Parse("stream:9763,emg:trigno:127.0.0.1/3/4,mvc:trial.csv")
    assert source.kind == "stream" and source.trigno.channels == (3, 4) and source.mvc == "trial.csv"
    assert OperatorSource.Parse("stream:9763").host == "127.0.0.1"  # this machine only unless asked
    assert OperatorSource.Parse("stream:0.0.0.0:9763,emg:trigno:h,mvc:m.csv").host == "0.0.0.0"
    with pytest.raises(InputError, match="needs an MVC trial"):
        OperatorSource.Parse("stream:9763,emg:trigno:127.0.0.1")
    with pytest.raises(InputError, match="mvc:FILE needs the live EMG"):
        OperatorSource.Parse("stream:9763,mvc:trial.csv")


def test_no_server_is_a_clear_error():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with pytest.raises(InputError, match=f"emg:trigno:127.0.0.1:{port}:{port + 1}: no Trigno SDK server"):
        TrignoClient(TrignoConfig(command_port=port, data_port=port + 1, connect_timeout=0.5))


def test_the_client_takes_the_mapped_channels_and_reports_a_stall(server):
    client = TrignoClient(TrignoConfig.Parse(server.spec("/3/4")))
    try:
        assert server.commands[:4] == ["FRAME INTERVAL?", "MAX SAMPLES EMG?", "UPSAMPLING?", "START"]
        assert server.lines_without_packet_end == 0
        # Waits are on what the client reports (the timeouts only guard against a hang).
        taken = []
        assert wait_for(lambda: taken.append(client.take()) or sum(map(len, taken)) >= 0.3 * server.rate, timeout=30.0)
        samples = np.vstack(taken)
        sent = np.vstack(server.sent)
        # Everything sent, in order, from channels 3 and 4 (what is still in flight comes next time).
        np.testing.assert_array_equal(samples, sent[:len(samples), [2, 3]])
        assert not client.status()["stalled"]
        server.stall.set()
        assert wait_for(lambda: client.status()["stalled"], timeout=30.0)
        server.stall.clear()
        assert wait_for(lambda: not client.status()["stalled"], timeout=30.0)
        assert client.status()["bad_frames"] == 0
    finally:
        client.close()
    assert server.commands[-1] == "STOP"


def test_a_recorded_trial_is_an_emg_csv(server, tmp_path):
    from moca_drake.devices.emg_csv import read_emg_csv

    path = tmp_path / "mvc.csv"
    n, rate = RecordTrigno(TrignoConfig.Parse(server.spec("/3/4")), 1.2, path)
    recording = read_emg_csv(path)
    assert rate == pytest.approx(26 / 0.0135)  # 1925.926 Hz, the legacy Trigno's rate
    assert len(recording.samples) == n and recording.sample_rate == pytest.approx(rate, rel=1e-6)
    assert recording.times_s[-1] == pytest.approx((n - 1) / rate, rel=1e-6)  # true time stamps
    assert np.std(recording.samples[:, 0]) == pytest.approx(1e-3, rel=0.15)


def test_live_emg_sets_the_stiffness_and_a_stall_drops_it_to_the_floor(tmp_path):
    """The MVN stream (a sender on loopback) with the EMG of the Trigno-like server: an MVC trial
    recorded at 1 mV, then co-contraction at half of it (a_cc about 0.5) for 1.5 s: the stiffness
    the tele-impedance sets rises above its floor (200 N/m); then the EMG stalls: within a frame
    of the stall's detection the stiffness is back at the floor and the run reports the EMG lost.
    The arm hangs with the elbow at 14°: the posture term of Eq. (17) is large along the arm's axis
    there, and half of the MVC saturates the stiffness at its 3000 N/m ceiling (docs/trigno.md)."""
    from moca_drake.app import stream_faults as faults
    from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
    from moca_drake.app.scenarios import RunScenario

    mvc = FakeTrigno(amplitude=lambda t: (1e-3, 1e-3), native=29)
    try:
        RecordTrigno(TrignoConfig.Parse(mvc.spec()), 1.5, tmp_path / "mvc.csv")  # at 2148.148 Hz
    finally:
        mvc.close()
    live = FakeTrigno(amplitude=lambda t: (5e-4, 5e-4), seed=2, native=29)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    # The sender's time held at 2 s, past its lean's ramp: the operator leans at once and holds it
    # (the calibration takes the held lean).
    stop, lean_held = threading.Event(), [2.0]
    sender = threading.Thread(target=faults._Stream,
                              args=(faults.StreamFaultCase("intact", "none"), port, stop, lean_held), daemon=True)
    stall_at = None

    def progress(t, T):
        nonlocal stall_at
        if t >= 2.0 and stall_at is None:
            live.stall.set()
            stall_at = t

    try:
        sender.start()
        source = OperatorSource.Parse(f"stream:{port},emg:trigno:{live.spec()},mvc:{tmp_path / 'mvc.csv'}")
        metrics = RunScenario(LoadScenario(ScenarioPath("navigation")), operator=source, duration=3.0,
                              log_path=tmp_path / "log.npz", progress=progress, warn=lambda m: None)
    finally:
        stop.set()
        live.close()
    log = np.load(tmp_path / "log.npz")
    t = log["t"]
    K = log["stiffness"].reshape(-1, 6, 6)[:, :3, :3]
    top = np.linalg.eigvalsh(K)[:, -1]
    active = (t > 1.0) & (t < 1.9)
    assert np.median(top[active]) == pytest.approx(3000.0), np.median(top[active])
    # From one 80 Hz frame (and the log's 20 ms) after the client reports the stall on, the floor:
    # judged from the detection in the log, not from the wall clock's pace against simulated time.
    detected = t[np.flatnonzero(log["emg_status"][:, 0] > 0.5)[0]]
    assert 2.0 <= detected
    after = t > detected + 1.0 / 80.0 + 0.02
    assert np.allclose(top[after], 200.0, atol=1e-6)
    assert metrics["emg"]["lost_s"] >= 0.6 and metrics["emg"]["bad_frames"] == 0
    assert metrics["emg"]["sample_rate_Hz"] == pytest.approx(29 / 0.0135, rel=1e-6)
    assert log["emg_status"][-1, 0] == 1.0


def test_a_flat_channel_is_reported():
    """A sensor off or unpaired reads zeros: after 0.5 s of one value the channel counts as flat
    (the tele-impedance then gets NaN: its floor)."""
    server = FakeTrigno(amplitude=lambda t: (1e-3, 0.0))
    client = TrignoClient(TrignoConfig.Parse(server.spec("/3/4")))
    try:
        # Flat while frames come (not a stall): the window counts samples, not the wall clock; the
        # 30 s guard only stops a hang.
        assert wait_for(lambda: (lambda s: s["flat"] and not s["stalled"])(client.status()), timeout=30.0)
    finally:
        client.close()
        server.close()


@pytest.mark.parametrize("native, upsample, rate", [(26, False, 1925.926), (29, False, 2148.148), (26, True, 2000.0)])
def test_the_rate_is_the_servers(native, upsample, rate):
    """FRAME INTERVAL? and MAX SAMPLES EMG? give the rate (26, 29, or 27 with UPSAMPLE ON); every
    sample the server sends at it arrives, none lost or added: over half a second of frames, then
    the server stalled and the client drained, the client's count is the server's, exactly. (The
    server paces itself to that rate; what the client owes is to lose nothing.)"""
    server = FakeTrigno(native=native, upsample=upsample)
    try:
        client = TrignoClient(TrignoConfig.Parse(server.spec()))
        try:
            assert client.sample_rate == pytest.approx(rate, abs=1e-3)
            taken = []
            assert wait_for(lambda: taken.append(client.take()) or sum(map(len, taken)) >= 0.5 * rate, timeout=30.0)
            server.stall.set()

            def drained():
                taken.append(client.take())
                return sum(map(len, taken)) >= sum(map(len, server.sent))

            assert wait_for(drained, timeout=30.0)  # a lost sample would keep it short until the guard
            assert sum(map(len, taken)) == sum(map(len, server.sent))  # and none added
            assert client.status()["sample_rate"] == pytest.approx(rate, abs=1e-3)
        finally:
            client.close()
    finally:
        server.close()


def test_a_refused_command_is_one_line_naming_it():
    for refused in ("START", "MAX SAMPLES EMG?"):
        server = FakeTrigno(refuse=refused)
        try:
            with pytest.raises(InputError, match=f"answered 'INVALID COMMAND' to {refused}"):
                TrignoClient(TrignoConfig.Parse(server.spec()))
        finally:
            server.close()


@pytest.mark.parametrize("trial_native, live_native, accepted", [(26, 26, True), (29, 29, True), (26, 29, False)])
def test_an_mvc_trial_is_accepted_at_the_servers_rate(tmp_path, trial_native, live_native, accepted):
    """An MVC trial recorded at 1925.9 or 2148.1 Hz (trigno-record, true time stamps) is accepted by
    a server at the same rate, refused by one at another (one line naming the file and both rates)."""
    from moca_drake.app.scenario_config import LoadScenario, ScenarioPath, ScenarioTeleoperationConfig
    from moca_drake.devices.operator_source import AddOperatorSource
    from pydrake.systems.framework import DiagramBuilder

    trial = FakeTrigno(native=trial_native)
    try:
        RecordTrigno(TrignoConfig.Parse(trial.spec()), 1.2, tmp_path / "mvc.csv")
    finally:
        trial.close()
    live = FakeTrigno(native=live_native)
    calibration = tmp_path / "subject.mvnx"
    from test_recorded_data import write_mvnx

    write_mvnx(calibration, frames=30)
    try:
        source = OperatorSource.Parse(f"stream:9,emg:trigno:{live.spec()},mvc:{tmp_path / 'mvc.csv'},"
                                      f"calibration:{calibration}")
        source.port = 0
        config = ScenarioTeleoperationConfig(LoadScenario(ScenarioPath("navigation")), source)
        if accepted:
            builder = DiagramBuilder()
            operator = AddOperatorSource(builder, config, [])
            assert operator.emg_config.sample_rate == pytest.approx(live_native / 0.0135)
            assert operator.emg == operator.systems["trigno_emg"].GetOutputPort("emg")
            operator.live["trigno"].close()
            operator.live["mvn_stream"].close()
        else:
            with pytest.raises(InputError, match=r"mvc\.csv: the MVC trial is sampled at 1925\.9 Hz, the Trigno "
                                                 r"server's EMG at 2148\.1 Hz"):
                AddOperatorSource(DiagramBuilder(), config, [])
    finally:
        live.close()


class _ScriptedClient:
    """TrignoEmg's client, scripted: each take() the next block, the link always up."""

    def __init__(self, blocks):
        self.blocks = list(blocks)
        self.sample_rate = 1925.926

    def take(self):
        return self.blocks.pop(0) if self.blocks else np.zeros((0, 2))

    def status(self):
        return {"age": 0.0, "stalled": False, "frames": 0, "bad_frames": 0, "connections": 1, "connected": True,
                "flat": False, "sample_rate": self.sample_rate}


def test_a_nan_stretch_holds_the_floor_throughout():
    """Co-contraction at a_cc 0.5, then a NaN stretch whose frames alternate with empty ones (the
    server's 13.5 ms frames against the loop's 12.5 ms): the stiffness is at its floor on every
    frame of the stretch, the empty ones included; a frame with no samples in good EMG holds the
    last value (no data, not bad data). Before, an empty frame in the stretch gave back the
    stiffness of the co-contraction before it."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    from moca_drake.human.body_model import MakeBodyModel
    from moca_drake.human.tele_impedance import TeleImpedance, TeleImpedanceConfig
    from test_tele_impedance import FORWARD, arm_pose

    rng = np.random.default_rng(0)
    good = lambda: 0.5 * rng.normal(size=(26, 2))  # noqa: E731 (MVC 1: a_cc about 0.5)
    nan = np.full((26, 2), np.nan)
    empty = np.zeros((0, 2))
    script = [good() for _ in range(120)] + [empty] + [good() for _ in range(10)]  # settle, a gap in good EMG
    stretch_start = len(script)
    script += [nan if k % 2 == 0 else empty for k in range(40)]
    stretch_end = len(script)
    script += [good() for _ in range(40)]
    config = TeleImpedanceConfig()
    config.emg.sample_rate = 1925.926
    config.emg.mvc = [0.5, 0.5]  # the envelope of the good blocks' noise is about half of this
    builder = DiagramBuilder()
    emg = builder.AddSystem(TrignoEmg(_ScriptedClient(script), period=1.0 / 80.0))
    tele = builder.AddSystem(TeleImpedance(MakeBodyModel(), config))
    builder.Connect(emg.GetOutputPort("emg"), tele.get_emg_input_port())
    builder.ExportInput(tele.get_segment_poses_input_port(), "poses")
    diagram = builder.Build()
    sim = Simulator(diagram)
    ctx = sim.get_mutable_context()
    diagram.get_input_port(0).FixValue(ctx, arm_pose(FORWARD))
    top = []
    for k in range(len(script) + 2):
        sim.AdvanceTo((k + 1) / 80.0)
        K = tele.GetOutputPort("stiffness_desired").Eval(tele.GetMyContextFromRoot(ctx)).reshape(6, 6)[:3, :3]
        top.append(np.linalg.eigvalsh(K)[-1])
    top = np.array(top)
    floor = config.min_stiffness
    assert top[stretch_start - 5] > floor + 100.0  # co-contracting before the stretch
    # The gap in good EMG (index 120) holds the value.
    assert abs(top[121] - top[119]) < 0.05 * top[119]
    # Every frame of the stretch at the floor, its empty frames included (top[k] is frame k's).
    np.testing.assert_allclose(top[stretch_start:stretch_end], floor, atol=1e-6)
    assert top[-1] > floor + 50.0  # good EMG again, the stiffness rises

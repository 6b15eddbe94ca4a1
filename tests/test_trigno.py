"""Live EMG from a Delsys Trigno SDK server (moca_drake.human.trigno), against a small Trigno-like
server on 127.0.0.1 in this process: the command protocol (greeting, START, STOP; replies ended by
CR LF CR LF), 16 float32 channels at 2 kHz on the data port, sent in chunks that end mid-frame."""

import socket
import threading
import time

import numpy as np
import pytest

from conftest import wait_for

from moca_drake.errors import InputError
from moca_drake.human.trigno import FRAME_BYTES, NUM_CHANNELS, FrameAssembler, RecordTrigno, TrignoClient, TrignoConfig
from moca_drake.teleoperation import OperatorSource


class FakeTrigno:
    """The SDK server's two ports. Channel c carries ``amplitude(t)[k]`` times unit Gaussian noise
    for the k-th of ``emg_channels`` (1-based), the others a slow ramp; every 10 ms the frames due
    are sent in two pieces cut at a random byte. ``stall`` pauses the data, ``drop()`` closes it."""

    def __init__(self, emg_channels=(3, 4), amplitude=lambda t: (1e-3, 1e-3), seed=0):
        self.emg_channels, self.amplitude = emg_channels, amplitude
        self.rng = np.random.default_rng(seed)
        self.stall = threading.Event()
        self.started = threading.Event()
        self.commands = []
        self.sent = []  # every frame sent, (n, 16)
        self._stop = threading.Event()
        self._cmd = socket.create_server(("127.0.0.1", 0))
        self._data = socket.create_server(("127.0.0.1", 0))
        self.command_port, self.data_port = self._cmd.getsockname()[1], self._data.getsockname()[1]
        self._data_conn = None
        self._threads = [threading.Thread(target=f, daemon=True) for f in (self._serve_commands, self._serve_data)]
        for thread in self._threads:
            thread.start()

    def spec(self, channels="/3/4"):
        return f"127.0.0.1:{self.command_port}:{self.data_port}{channels}"

    def _serve_commands(self):
        while not self._stop.is_set():
            try:
                self._cmd.settimeout(0.2)
                conn, _ = self._cmd.accept()
            except OSError:
                continue
            with conn:
                conn.sendall(b"Delsys Trigno System Digital Protocol Version 3.6.0 \r\n\r\n")
                buffer = b""
                conn.settimeout(0.2)
                while not self._stop.is_set():
                    try:
                        chunk = conn.recv(256)
                    except socket.timeout:
                        continue
                    except OSError:
                        break
                    if not chunk:
                        break
                    buffer += chunk
                    while b"\r\n" in buffer:
                        line, buffer = buffer.split(b"\r\n", 1)
                        self.commands.append(line.decode())
                        if line == b"START":
                            self.started.set()
                        conn.sendall(b"OK\r\n\r\n")

    def _serve_data(self):
        self._data.settimeout(0.2)
        while not self._stop.is_set():
            try:
                conn, _ = self._data.accept()
            except OSError:
                continue
            self._data_conn = conn
            start, sent = time.perf_counter(), 0
            try:
                while not self._stop.is_set():
                    time.sleep(0.01)
                    due = int((time.perf_counter() - start) * 2000.0)
                    if self.stall.is_set() or not self.started.is_set():
                        sent = due
                        continue
                    n = due - sent
                    if n <= 0:
                        continue
                    t = (sent + np.arange(n)) / 2000.0
                    frames = np.tile(((sent + np.arange(n)) % 1000)[:, None] * 1e-6, (1, NUM_CHANNELS))
                    for k, c in enumerate(self.emg_channels):
                        a = np.array([self.amplitude(ti)[k] for ti in t])
                        frames[:, c - 1] = a * self.rng.normal(size=n)
                    data = frames.astype("<f4").tobytes()
                    self.sent.append(frames.astype("<f4").astype(float))
                    cut = int(self.rng.integers(1, len(data)))
                    conn.sendall(data[:cut])
                    time.sleep(0.001)
                    conn.sendall(data[cut:])
                    sent = due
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
        assert server.commands[:1] == ["START"]
        time.sleep(0.4)
        samples = client.take()
        sent = np.vstack(server.sent)
        # Everything sent, in order, from channels 3 and 4 (what is still in flight comes next time).
        assert len(samples) >= 0.3 * 2000
        np.testing.assert_array_equal(samples, sent[:len(samples), [2, 3]])
        assert not client.status()["stalled"]
        server.stall.set()
        assert wait_for(lambda: client.status()["stalled"], timeout=0.5)
        server.stall.clear()
        assert wait_for(lambda: not client.status()["stalled"], timeout=0.5)
        assert client.status()["bad_frames"] == 0
    finally:
        client.close()
    assert server.commands[-1] == "STOP"


def test_a_recorded_trial_is_an_emg_csv(server, tmp_path):
    from moca_drake.human.emg_csv import read_emg_csv

    path = tmp_path / "mvc.csv"
    n = RecordTrigno(TrignoConfig.Parse(server.spec("/3/4")), 1.2, path)
    recording = read_emg_csv(path)
    assert len(recording.samples) == n and recording.sample_rate == pytest.approx(2000.0)
    assert np.std(recording.samples[:, 0]) == pytest.approx(1e-3, rel=0.15)


def test_live_emg_sets_the_stiffness_and_a_stall_drops_it_to_the_floor(tmp_path):
    """The MVN stream (a sender on loopback) with the EMG of the Trigno-like server: an MVC trial
    recorded at 1 mV, then co-contraction at half of it (a_cc about 0.5) for 1.5 s: the stiffness
    the tele-impedance sets rises above its floor (200 N/m); then the EMG stalls: within a frame
    of the stall's 0.1 s the stiffness is back at the floor and the run reports the EMG lost."""
    from moca_drake import faults
    from moca_drake.scenarios import LoadScenario, RunScenario, ScenarioPath

    mvc = FakeTrigno(amplitude=lambda t: (1e-3, 1e-3))
    try:
        RecordTrigno(TrignoConfig.Parse(mvc.spec()), 1.5, tmp_path / "mvc.csv")
    finally:
        mvc.close()
    live = FakeTrigno(amplitude=lambda t: (5e-4, 5e-4), seed=2)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    stop, started = threading.Event(), threading.Event()
    started.set()  # the operator leans at once and holds it: the calibration takes the held lean
    sender = threading.Thread(target=faults._Stream,
                              args=(faults.StreamFaultCase("intact", "none"), port, stop, started), daemon=True)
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
    assert np.median(top[active]) > 200.0 + 100.0, np.median(top[active])
    after = t > 2.0 + 0.1 + 0.05  # the stall's timeout, then one 80 Hz frame and the log's 20 ms
    assert np.allclose(top[after], 200.0, atol=1e-6)
    assert metrics["emg"]["lost_s"] >= 0.6 and metrics["emg"]["bad_frames"] == 0
    assert log["emg_status"][-1, 0] == 1.0


def test_a_flat_channel_is_reported():
    """A sensor off or unpaired reads zeros: after 0.5 s of one value the channel counts as flat
    (the tele-impedance then gets NaN: its floor)."""
    server = FakeTrigno(amplitude=lambda t: (1e-3, 0.0))
    client = TrignoClient(TrignoConfig.Parse(server.spec("/3/4")))
    try:
        assert wait_for(lambda: client.status()["flat"], timeout=1.5)
        assert not client.status()["stalled"]
    finally:
        client.close()
        server.close()

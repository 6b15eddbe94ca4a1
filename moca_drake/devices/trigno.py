"""Live EMG from a Delsys Trigno system through its SDK server (Trigno Control Utility).

The protocol as implemented (the Trigno SDK User's Guide, MAN-025, as quoted by open clients:
pytrigno, libemg's Delsys streamer, and others that name its sections):

- **Command port** (50040 by default), ASCII. The server greets a new connection with a banner
  ("Delsys Trigno System Digital Protocol Version ..."). A command packet is the command followed
  by two consecutive CR LF pairs ("START\r\n\r\n"): the server runs it only then. Each reply ends
  with CR LF CR LF too, and TCP may split it anywhere, so replies are read up to that terminator,
  the bytes after it kept for the next one. "OK" acknowledges a command; "INVALID COMMAND" and
  "CANNOT COMPLETE" refuse it (a one-line error naming the command, exit code 2).
- **The rate** comes from the server, not from a constant: at connect the client asks
  ``FRAME INTERVAL?`` (§6.3.7; 0.0135 s for a Trigno base) and ``MAX SAMPLES EMG?`` (§6.3.5; the
  EMG samples per frame per channel: 26 on a legacy Trigno, 1925.926 Hz; 29 with Avanti sensors,
  2148.148 Hz; 27, exactly 2000 Hz, only with UPSAMPLE ON, §6.3.4) and ``UPSAMPLING?``, and takes
  rate = samples / interval. The samples are time-stamped, the EMG filters designed and an MVC
  trial checked (within 1%) at that rate; ``trigno-record`` writes it and true time stamps.
- **Data port** (50041): 16 channels of IEEE float32, little-endian, interleaved, in volts (the
  sensors' range about ±11 mV), sent once per frame interval with that many samples. TCP delivers
  bytes, not frames, so the client keeps what a read leaves over and takes the stream in whole
  64-byte rows (16 x 4 bytes): a read that ends mid-row resumes at the row's next byte.

``TrignoClient`` connects, starts the acquisition and reads the data port in a thread, keeping
the samples of the two channels it is given (biceps, triceps; 1-based as on the base station)
until they are taken. ``TrignoEmg`` is the LeafSystem that hands them to the tele-impedance every
capture frame (its ``emg`` output, the block of raw samples since the last frame) and reports the
link (``emg_status``). The loop's 12.5 ms frames and the server's 13.5 ms ones beat, so some loop
frames get no new sample: that is "no data", not a frame of good data: the tele-impedance holds
its last valid co-contraction, for at most the stall limit, and after a bad block the empty
frames that follow stay bad until a good sample arrives. What counts as bad, as for a recorded
EMG (moca_drake.devices.emg_csv):

- a stall (no sample for ``stall_timeout``, 0.1 s by default) or a broken connection: the block
  is NaN, so the tele-impedance drops the stiffness to its floor and raises its fault; the client
  reconnects every ``reconnect_period``;
- a non-finite sample, or one beyond ``max_abs_volts`` (0.1 V, nine times the sensors' range): the
  row is dropped and counted; a block with any dropped row is NaN (the floor), and so is every
  empty block after it until good samples come (a NaN stretch holds the floor throughout);
- a flat channel (the same value over the last 0.5 s: a sensor off or unpaired reads zeros): NaN
  (the floor) and reported.

The MVC comes, as for a recording, from an MVC trial (a CSV in emg_csv's format, recorded with
the same sensors at the same rate: ``moca-drake trigno-record`` writes one): the 99th percentile
of its envelope, artefacts rejected. Not checked against a real TCU here: only against a server
written to the guide's framing and rates (tests/test_trigno.py).
"""

from collections import deque
from dataclasses import dataclass
import math
import socket
import threading
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem

from moca_drake.errors import InputError

NUM_CHANNELS = 16
FRAME_BYTES = 4 * NUM_CHANNELS
#: Flat-channel window (s): a channel whose samples do not change over it carries no signal.
FLAT_WINDOW_S = 0.5


@dataclass
class TrignoConfig:
    host: str = "127.0.0.1"
    command_port: int = 50040
    data_port: int = 50041
    #: The base station's channels (1-16) of the biceps and the triceps brachii.
    channels: tuple = (1, 2)
    stall_timeout: float = 0.1  # s without a frame: stalled
    connect_timeout: float = 2.0  # s
    reconnect_period: float = 1.0  # s between attempts once the link is lost
    max_abs_volts: float = 0.1

    @staticmethod
    def Parse(text: str) -> "TrignoConfig":
        """``HOST[:CMD_PORT:DATA_PORT][/BICEPS/TRICEPS]`` (the part after ``emg:trigno:``; the
        channels 1-16, 1 and 2 by default)."""
        address, _, channels = text.partition("/")
        channels = channels.replace("/", ",")
        parts = address.split(":")
        if not parts[0] or len(parts) not in (1, 3):
            raise InputError(f"emg:trigno:{text}: give HOST, or HOST:COMMAND_PORT:DATA_PORT, then optionally "
                             "/BICEPS/TRICEPS (channels 1-16), e.g. emg:trigno:127.0.0.1/1/2.")
        config = TrignoConfig(host=parts[0])
        if len(parts) == 3:
            try:
                config.command_port, config.data_port = int(parts[1]), int(parts[2])
            except ValueError:
                raise InputError(f"emg:trigno:{text}: the ports are numbers.") from None
            if not all(1 <= p <= 65535 for p in (config.command_port, config.data_port)):
                raise InputError(f"emg:trigno:{text}: a TCP port is a number from 1 to 65535.")
        if channels:
            try:
                pair = tuple(int(c) for c in channels.split(","))
            except ValueError:
                pair = ()
            if len(pair) != 2 or not all(1 <= c <= NUM_CHANNELS for c in pair) or pair[0] == pair[1]:
                raise InputError(f"emg:trigno:{text}: /BICEPS/TRICEPS are two different channels from 1 to 16.")
            config.channels = pair
        return config


class FrameAssembler:
    """Bytes of the data port to whole frames: keeps the bytes a read leaves over."""

    def __init__(self):
        self._rest = b""

    def feed(self, data: bytes) -> np.ndarray:
        """The frames completed by ``data``: (n, 16) float32 as float64."""
        data = self._rest + data
        n = len(data) // FRAME_BYTES
        self._rest = data[n * FRAME_BYTES:]
        if n == 0:
            return np.zeros((0, NUM_CHANNELS))
        return np.frombuffer(data[:n * FRAME_BYTES], dtype="<f4").reshape(n, NUM_CHANNELS).astype(float)

    @property
    def pending_bytes(self) -> int:
        return len(self._rest)


#: The terminator of a command packet and of a reply: two CR LF pairs (the SDK guide).
TERMINATOR = b"\r\n\r\n"
#: The replies that refuse a command.
REFUSALS = ("INVALID COMMAND", "CANNOT COMPLETE")


class CommandLink:
    """The command port: packets ended by CR LF CR LF, replies read up to theirs (the bytes after a
    reply's terminator kept for the next one, however TCP splits them)."""

    def __init__(self, sock: socket.socket, where: str):
        self._sock, self._where, self._buffer = sock, where, b""

    def read_reply(self, timeout: float) -> str:
        self._sock.settimeout(timeout)
        while TERMINATOR not in self._buffer:
            chunk = self._sock.recv(1024)
            if not chunk:
                raise ConnectionError("the command connection closed")
            self._buffer += chunk
        reply, self._buffer = self._buffer.split(TERMINATOR, 1)
        return reply.decode("ascii", errors="replace").strip()

    def ask(self, command: str, timeout: float) -> str:
        """Sends ``command`` as a packet; its reply, or InputError naming the command if the server
        refuses it."""
        self._sock.sendall(command.encode("ascii") + TERMINATOR)
        reply = self.read_reply(timeout)
        if reply.upper() in REFUSALS:
            raise InputError(f"{self._where}: the Trigno SDK server answered {reply!r} to {command}.")
        return reply

    def close(self) -> None:
        try:
            self._sock.close()
        except OSError:
            pass


def sample_rate_of(frame_interval: str, samples: str, where: str) -> float:
    """The EMG rate from the replies to FRAME INTERVAL? (s) and MAX SAMPLES EMG? (samples per frame);
    InputError naming the query for a reply that is not a plausible value."""
    try:
        interval = float(frame_interval)
    except ValueError:
        interval = math.nan
    if not 1e-4 <= interval <= 1.0:
        raise InputError(f"{where}: FRAME INTERVAL? answered {frame_interval!r}: not a frame interval in s.")
    try:
        n = int(samples)
    except ValueError:
        n = 0
    if not 1 <= n <= 1000:
        raise InputError(f"{where}: MAX SAMPLES EMG? answered {samples!r}: not a number of samples per frame.")
    return n / interval


def screen_frames(frames: np.ndarray, columns: tuple[int, int], max_abs_volts: float) -> tuple[np.ndarray, int]:
    """The two channels (biceps, triceps: ``columns`` of the server's 16) of each frame, as (n, 2),
    and how many frames were dropped: a frame with either channel NaN, infinite or beyond
    ``max_abs_volts`` is dropped (NaN in both columns), as no electrode gives it."""
    frames = np.asarray(frames)
    if frames.ndim != 2 or frames.shape[1] <= max(columns):
        raise ValueError(f"EMG frames of shape {frames.shape}: {max(columns) + 1} channels at least are needed.")
    pair = frames[:, list(columns)].astype(float)
    with np.errstate(invalid="ignore"):
        ok = np.all(np.isfinite(pair), axis=1) & np.all(np.abs(pair) <= max_abs_volts, axis=1)
    return np.where(ok[:, None], pair, np.nan), int(np.count_nonzero(~ok))


class TrignoClient:
    """The SDK server's client (module docstring): connects, sends START, reads the EMG in a thread."""

    def __init__(self, config: TrignoConfig):
        self._config = config
        self._where = f"emg:trigno:{config.host}:{config.command_port}:{config.data_port}"
        #: The server's EMG rate (Hz), from FRAME INTERVAL? and MAX SAMPLES EMG? at connect.
        self.sample_rate = math.nan
        self.upsampling = ""
        self._lock = threading.Lock()
        self._blocks = deque()  # (n, 2) arrays of the two channels, not yet taken
        self._bad_frames = 0
        self._frames = 0
        self._connections = 0
        self._last_frame = None  # time.monotonic() of the newest frame
        self._stop = threading.Event()
        self._cmd = None
        self._connect()  # the first connection must work: an unreachable server is bad input
        self._recent = deque(maxlen=max(1, int(FLAT_WINDOW_S * self.sample_rate)))
        self._thread = threading.Thread(target=self._run, name="trigno", daemon=True)
        self._thread.start()

    def _connect(self):
        c = self._config
        cmd = None
        try:
            sock = socket.create_connection((c.host, c.command_port), timeout=c.connect_timeout)
            cmd = CommandLink(sock, self._where)
            try:
                cmd.read_reply(c.connect_timeout)  # the server's banner
            except socket.timeout:
                pass
            rate = sample_rate_of(cmd.ask("FRAME INTERVAL?", c.connect_timeout),
                                  cmd.ask("MAX SAMPLES EMG?", c.connect_timeout), self._where)
            upsampling = cmd.ask("UPSAMPLING?", c.connect_timeout)
            if math.isfinite(self.sample_rate) and abs(rate - self.sample_rate) > 1e-6 * self.sample_rate:
                raise InputError(f"{self._where}: the server's EMG rate changed from {self.sample_rate:.3f} to "
                                 f"{rate:.3f} Hz on reconnecting.")
            reply = cmd.ask("START", c.connect_timeout)
            if reply.upper() != "OK":
                raise InputError(f"{self._where}: the Trigno SDK server answered {reply!r} to START.")
            data = socket.create_connection((c.host, c.data_port), timeout=c.connect_timeout)
            data.settimeout(0.05)
        except InputError:
            if cmd is not None:
                cmd.close()
            raise
        except (OSError, ConnectionError) as e:
            if cmd is not None:
                cmd.close()
            raise InputError(f"{self._where}: no Trigno SDK server answers ({e}).") from None
        self.sample_rate, self.upsampling = rate, upsampling
        self._cmd, self._data = cmd, data
        self._assembler = FrameAssembler()
        self._connections += 1

    def _run(self):
        c = self._config
        b, t = (ch - 1 for ch in c.channels)
        while not self._stop.is_set():
            if self._data is None:
                time.sleep(c.reconnect_period)
                try:
                    self._connect()
                except InputError:
                    continue
            try:
                chunk = self._data.recv(65536)
                if not chunk:
                    raise ConnectionError("closed")
            except socket.timeout:
                continue
            except OSError:
                self._close_sockets()
                continue
            frames = self._assembler.feed(chunk)
            if not len(frames):
                continue
            block, bad = screen_frames(frames, (b, t), c.max_abs_volts)
            with self._lock:
                self._frames += len(frames)
                self._bad_frames += bad
                self._last_frame = time.monotonic()
                self._blocks.append(block)
                self._recent.extend(map(tuple, block))

    def _close_sockets(self):
        for sock in (self._data, self._cmd):
            if sock is not None:
                try:
                    sock.close()
                except OSError:
                    pass
        self._data, self._cmd = None, None

    @property
    def where(self) -> str:
        return self._where

    def take(self) -> np.ndarray:
        """The samples (n, 2: biceps, triceps; NaN for a dropped frame) since the last call."""
        with self._lock:
            blocks = list(self._blocks)
            self._blocks.clear()
        return np.vstack(blocks) if blocks else np.zeros((0, 2))

    def status(self) -> dict:
        with self._lock:
            age = math.inf if self._last_frame is None else time.monotonic() - self._last_frame
            recent = np.array(self._recent) if len(self._recent) == self._recent.maxlen else None
            return {"age": age, "stalled": age > self._config.stall_timeout, "frames": self._frames,
                    "sample_rate": self.sample_rate,
                    "bad_frames": self._bad_frames, "connections": self._connections,
                    "connected": self._data is not None,
                    "flat": bool(recent is not None and np.any(np.ptp(recent, axis=0) == 0.0))}

    def close(self):
        self._stop.set()
        self._thread.join(timeout=1.0)
        if self._cmd is not None:
            try:
                self._cmd.ask("STOP", 0.5)
            except (OSError, InputError):
                pass
        self._close_sockets()


class TrignoEmg(LeafSystem):
    """The EMG of a TrignoClient for the tele-impedance, every capture frame.

    ``emg``: the raw samples (n, 2: biceps, triceps) that arrived during the last frame, taken at
    each periodic update; a (1, 2) NaN block while the link is stalled or broken, a frame was
    dropped, or a channel is flat (the tele-impedance then sets its floor stiffness and its fault).
    A tick with no new sample (the server's 13.5 ms frames beat against the loop's 12.5 ms) is
    an empty block, "no data": the tele-impedance holds its last co-contraction; after a bad block
    the empty ones stay NaN until good samples arrive. ``emg_status``: (stalled or lost, age of
    the newest frame in s, frames, bad frames, connections, flat channel, the server's rate in Hz).

    .. pydrake_system::

        name: TrignoEmg
        output_ports:
        - emg
        - emg_status
    """

    def __init__(self, client: TrignoClient, period: float):
        super().__init__()
        self._client = client
        self._block = self.DeclareAbstractState(AbstractValue.Make(np.zeros((0, 2))))
        # The status (7) and whether the last block with samples was bad (1).
        self._status = self.DeclareDiscreteState(7)
        self._bad = self.DeclareDiscreteState(1)
        self.DeclarePeriodicUnrestrictedUpdateEvent(period, 0.0, self._update)
        self.DeclareStateOutputPort("emg", self._block)
        self.DeclareStateOutputPort("emg_status", self._status)

    @property
    def client(self) -> TrignoClient:
        return self._client

    def _update(self, context, state):
        block = self._client.take()
        s = self._client.status()
        was_bad = context.get_discrete_state(self._bad).value()[0] > 0.5
        broken = bool(block.size and not np.all(np.isfinite(block)))
        bad = s["stalled"] or not s["connected"] or s["flat"] or broken or (was_bad and not block.size)
        state.get_mutable_abstract_state(int(self._block)).set_value(np.full((1, 2), np.nan) if bad else block)
        state.get_mutable_discrete_state(int(self._bad)).set_value([1.0 if bad else 0.0])
        state.get_mutable_discrete_state(int(self._status)).set_value(
            [1.0 if (s["stalled"] or not s["connected"]) else 0.0, min(s["age"], 1e9), s["frames"], s["bad_frames"],
             s["connections"], 1.0 if s["flat"] else 0.0, s["sample_rate"]])


def RecordTrigno(config: TrignoConfig, duration: float, path) -> tuple[int, float]:
    """Records ``duration`` s of the two channels to ``path`` in emg_csv's format (an MVC trial),
    time-stamped at the server's own rate; returns (the number of samples, that rate in Hz)."""
    client = TrignoClient(config)
    try:
        time.sleep(duration)
        samples = client.take()
    finally:
        client.close()
    if not len(samples) or not np.all(np.isfinite(samples)):
        raise InputError(f"{client.where}: {len(samples)} samples in {duration} s, or dropped frames: "
                         "nothing usable to record.")
    rate = client.sample_rate
    t = np.arange(len(samples)) / rate  # the server's own rate (FRAME INTERVAL?, MAX SAMPLES EMG?)
    with open(path, "w") as f:
        f.write(f"# Trigno SDK server {config.host}:{config.data_port}, channels {config.channels}, "
                f"{rate:.6g} Hz (upsampling {client.upsampling or 'unknown'}), volts\ntime_s,biceps,triceps\n")
        for ti, (bi, tr) in zip(t, samples):
            f.write(f"{ti:.6f},{bi:.9g},{tr:.9g}\n")
    return len(samples), rate


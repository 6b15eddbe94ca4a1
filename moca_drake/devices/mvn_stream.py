"""The Xsens MVN real-time network stream: MXTP02 pose datagrams over UDP (REFERENCE_FACTS §8.3).

Datagram: a 24-byte big-endian header (ID "MXTP02", uint32 sample counter, uint8 datagram counter,
uint8 item count, uint32 time code in ms, uint8 character id, uint8 body segments, uint8 props,
uint8 finger segments, 2 reserved bytes, uint16 payload size), then per item 32 bytes: int32
segment id (1 = Pelvis), float32 x, y, z, float32 qw, qx, qy, qz. With the 23 body segments: 760
bytes. Positions are metres by default (``position_scale`` converts, e.g. 0.01 for centimetres: the
unit of MXTP02 positions could not be confirmed).

``MvnStreamReceiver`` listens on a background thread (bound to 127.0.0.1 unless told otherwise),
keeps the newest complete pose, and counts what it drops: malformed datagrams (wrong ID, size,
counts, segment ids, non-finite values) and out-of-order ones (a sample counter at most
``REORDER_WINDOW`` samples behind the last accepted one: a datagram the network delivered late). A
counter further behind is a new run of the sender (MVN restarted, or a counter that jumped ahead
and came back): the stream resumes from it at once, and ``restarts`` counts these.
The stream is locked to its first sender (address, port): datagrams from any other are counted
(``foreign_datagrams``, ``foreign_senders``) and ignored at the cost of one comparison, so a second
MVN on the port or a flood cannot interleave with the operator's frames; a new sender is taken
over only after the locked one has been silent for SENDER_SILENCE_S (MVN restarted).
``LiveOperator`` turns it into the human-frame signal; when no pose has arrived for
``stall_timeout`` (100 ms) the poses become NaN, so every downstream system takes its safe path.
"""

import math
import socket
import struct
import sys
import threading
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from scipy.spatial.transform import Rotation

from moca_drake.errors import InputError
from moca_drake.human.body_model import NUM_SEGMENTS
from moca_drake.human.human_signal import POSE_SIZE, pack_poses
from moca_drake.devices.mvnx import to_model_orientations

HEADER = struct.Struct(">6sIBBIBBBBxxH")
ITEM = struct.Struct(">i7f")
DEFAULT_PORT = 9763
#: The socket's receive buffer (bytes): a 23-segment datagram is 24 + 23 x 32 = 760 bytes, so 1 MiB
#: holds over a thousand, more than a second of a 240 Hz stream arriving while the reader is held
#: up (the kernel caps it at net.core.rmem_max, 4 MiB here; the size granted is kept in
#: ``receive_buffer_bytes``).
RECEIVE_BUFFER_BYTES = 1 << 20
#: Linux's SO_RXQ_OVFL (socket(7)): each datagram then carries the socket's count of datagrams the
#: kernel dropped for a full buffer since it was opened. Not in Python's socket module.
_SO_RXQ_OVFL = getattr(socket, "SO_RXQ_OVFL", 40 if sys.platform.startswith("linux") else None)
#: How far behind the last accepted sample counter a datagram may be and still count as late
#: rather than as a new run of the sender: 30 samples, 0.5 s at MVN's 60 Hz (UDP reorders by a
#: few datagrams at most).
REORDER_WINDOW = 30
#: The stream is locked to its first sender (address, port); another sender is taken over only
#: after the locked one has been silent this long (s): MVN restarted on a new port.
SENDER_SILENCE_S = 2.0
#: A datagram's items as numpy reads them: int32 segment id, float32 x, y, z, qw, qx, qy, qz.
_ITEMS = np.dtype([("id", ">i4"), ("v", ">f4", (7,))])
_IDS = np.arange(1, NUM_SEGMENTS + 1)


def pack_mxtp02(sample_counter: int, time_ms: int, positions: np.ndarray, quaternions_wxyz: np.ndarray) -> bytes:
    """An MXTP02 datagram of the 23 body segments (for senders and tests)."""
    payload = b"".join(ITEM.pack(i + 1, *positions[i], *quaternions_wxyz[i]) for i in range(NUM_SEGMENTS))
    header = HEADER.pack(b"MXTP02", sample_counter, 0x80, NUM_SEGMENTS, time_ms, 0, NUM_SEGMENTS, 0, 0, len(payload))
    return header + payload


class MvnStreamReceiver:
    """UDP receiver of MXTP02 pose datagrams. Use as a context manager, or call close()."""

    def __init__(self, port: int = DEFAULT_PORT, host: str = "127.0.0.1", position_scale: float = 1.0,
                 stall_timeout: float = 0.1, receive_buffer_bytes: int = RECEIVE_BUFFER_BYTES):
        if not 0 <= int(port) <= 65535:
            raise InputError(f"stream:{port}: a UDP port is a number from 1 to 65535 (0: any free port).")
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, int(port)))
        except OSError as e:
            self._sock.close()
            spec = f"stream:{port}" if host == "127.0.0.1" else f"stream:{host}:{port}"
            raise InputError(f"{spec}: cannot listen on {host}:{port} ({e.strerror or e}).") from None
        self._sock.settimeout(0.02)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, int(receive_buffer_bytes))
        self.receive_buffer_bytes = self._sock.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
        self._overflow_counted = False
        if _SO_RXQ_OVFL is not None:
            try:
                self._sock.setsockopt(socket.SOL_SOCKET, _SO_RXQ_OVFL, 1)
                self._overflow_counted = True
            except OSError:
                pass
        #: Datagrams the kernel dropped for a full receive buffer (None where the OS does not say).
        self.dropped_by_kernel = 0 if self._overflow_counted else None
        self.host, self.port = self._sock.getsockname()[:2]
        self._scale = float(position_scale)
        self.stall_timeout = float(stall_timeout)
        self._lock = threading.Lock()
        self._latest = None  # (positions, quaternions, sample counter, time code, receive time)
        self._last_counter = -1
        self.received = 0
        self.dropped_malformed = 0
        self.dropped_out_of_order = 0
        self.restarts = 0
        #: The sender the stream is locked to (address, port), once one has sent.
        self.sender = None
        self._sender_seen = 0.0
        #: Datagrams from other senders (ignored), and those senders (at most 16 listed).
        self.foreign_datagrams = 0
        self.foreign_senders: list = []
        self.sender_changes = 0
        self._running = True
        self._thread = threading.Thread(target=self._run, name="mvn-stream", daemon=True)
        self._thread.start()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self) -> None:
        self._running = False
        self._thread.join(timeout=1.0)
        self._sock.close()

    def _run(self) -> None:
        space = socket.CMSG_SPACE(4) if self._overflow_counted else 0
        while self._running:
            try:
                data, ancillary, _, address = self._sock.recvmsg(65536, space)
            except socket.timeout:
                continue
            except OSError:
                break
            for level, kind, value in ancillary:
                if level == socket.SOL_SOCKET and kind == _SO_RXQ_OVFL and len(value) >= 4:
                    self.dropped_by_kernel = struct.unpack("I", value[:4])[0]
            self._handle(data, time.monotonic(), address)

    def _accept_sender(self, address, now: float) -> bool:
        """Whether a datagram from ``address`` belongs to the stream: the first sender of the run,
        or a new one once the locked sender has been silent for SENDER_SILENCE_S. Another sender's
        datagram costs this check only (a second MVN, a flood on the port: counted, ignored)."""
        if address is None or address == self.sender:
            self._sender_seen = now
            return True
        if self.sender is None or now - self._sender_seen > SENDER_SILENCE_S:
            if self.sender is not None:
                self.sender_changes += 1
                self._last_counter = -1  # the new sender's counter starts its own run
            self.sender, self._sender_seen = address, now
            return True
        self.foreign_datagrams += 1
        if address not in self.foreign_senders and len(self.foreign_senders) < 16:
            self.foreign_senders.append(address)
        return False

    def _handle(self, data: bytes, now: float, address=None) -> None:
        if not self._accept_sender(address, now):
            return
        parsed = self.parse(data)
        with self._lock:
            if parsed is None:
                self.dropped_malformed += 1
                return
            positions, quaternions, counter, time_code = parsed
            if counter <= self._last_counter:
                if self._last_counter - counter <= REORDER_WINDOW:
                    self.dropped_out_of_order += 1
                    return
                self.restarts += 1  # far behind: the sender started a new run
            self._last_counter = counter
            self._latest = (positions, quaternions, counter, time_code, now)
            self.received += 1

    def parse(self, data: bytes):
        """(positions (23, 3), quaternions (23, 4), sample counter, time code), or None if malformed."""
        if len(data) < HEADER.size:
            return None
        ident, counter, _, items, time_code, _, body, props, fingers, payload = HEADER.unpack_from(data)
        if ident != b"MXTP02" or body != NUM_SEGMENTS or items < NUM_SEGMENTS:
            return None
        if payload != len(data) - HEADER.size or payload != items * ITEM.size:
            return None
        # One vectorised read of the body segments (a few µs: a flood of datagrams costs little).
        a = np.frombuffer(data, dtype=_ITEMS, count=NUM_SEGMENTS, offset=HEADER.size)
        if not np.array_equal(a["id"], _IDS):
            return None
        v = a["v"].astype(float)
        if not np.all(np.isfinite(v)):
            return None
        positions, quaternions = v[:, :3], v[:, 3:]
        norms = np.linalg.norm(quaternions, axis=1)
        if np.any(np.abs(norms - 1.0) > 1e-2):
            return None
        return positions * self._scale, quaternions, counter, time_code

    def latest(self):
        """(positions, quaternions, age in s, time code in s) of the newest pose, or None before
        the first."""
        with self._lock:
            if self._latest is None:
                return None
            p, q, _, time_code, t = self._latest
            return p, q, time.monotonic() - t, time_code / 1000.0

    def latest_sample(self):
        """(sample counter, positions, quaternions, time code in s) of the newest pose, or None."""
        with self._lock:
            if self._latest is None:
                return None
            p, q, counter, time_code, _ = self._latest
            return counter, p, q, time_code / 1000.0

    def stalled(self) -> bool:
        """True if no pose has arrived for stall_timeout (or none yet)."""
        latest = self.latest()
        return latest is None or latest[2] > self.stall_timeout


class LiveOperator(LeafSystem):
    """The human-frame signal from a live MVN stream (wall-clock: not repeatable by nature).

    ``segment_poses`` is the newest pose with the arm frames converted to this project's, or NaN
    while the stream is stalled; ``stream_status`` is (stalled, age of the newest pose in s,
    malformed dropped, out-of-order dropped, dropped by the kernel for a full receive buffer; NaN
    where the OS does not count them). There is no EMG in the pose stream: ``emg`` is empty.

    .. pydrake_system::

        name: LiveOperator
        output_ports:
        - segment_poses
        - stream_status
        - emg
        - frame_time
    """

    def __init__(self, receiver: MvnStreamReceiver, tracks_legs: bool = True, source_path: str = "",
                 configuration: str = ""):
        super().__init__()
        self._rx = receiver
        self._tracks_legs = bool(tracks_legs)
        self._source_path = source_path or f"stream:{receiver.host}:{receiver.port}"
        self._configuration = configuration or ("FullBody" if tracks_legs else "UpperBody (detected)")
        self.DeclareVectorOutputPort("segment_poses", POSE_SIZE, self._calc_poses)
        self.DeclareVectorOutputPort("stream_status", 5, self._calc_status)
        self.DeclareVectorOutputPort("frame_time", 1, self._calc_frame_time)
        self.DeclareAbstractOutputPort("emg", lambda: AbstractValue.Make(np.zeros((0, 2))),
                                       lambda c, v: v.set_value(np.zeros((0, 2))))

    @property
    def receiver(self) -> MvnStreamReceiver:
        return self._rx

    @property
    def tracks_legs(self) -> bool:
        """Whether the stream measures the legs (found at calibration: an upper-body suit's legs
        are the pelvis's values)."""
        return self._tracks_legs

    @property
    def source_path(self) -> str:
        return self._source_path

    @property
    def configuration(self) -> str:
        return self._configuration

    def _calc_poses(self, context, output):
        latest = self._rx.latest()
        if latest is None or latest[2] > self._rx.stall_timeout:
            output.SetFromVector(np.full(POSE_SIZE, np.nan))
            return
        p, q = latest[0], latest[1]
        R = to_model_orientations(Rotation.from_quat(q, scalar_first=True).as_matrix())
        output.SetFromVector(pack_poses(p, Rotation.from_matrix(R).as_quat(scalar_first=True)))

    def _calc_frame_time(self, context, output):
        latest = self._rx.latest()
        stale = latest is None or latest[2] > self._rx.stall_timeout
        output.SetAtIndex(0, math.nan if stale else latest[3])

    def _calc_status(self, context, output):
        latest = self._rx.latest()
        age = math.inf if latest is None else latest[2]
        kernel = self._rx.dropped_by_kernel
        output.SetFromVector([1.0 if self._rx.stalled() else 0.0, age, self._rx.dropped_malformed,
                              self._rx.dropped_out_of_order, math.nan if kernel is None else kernel])

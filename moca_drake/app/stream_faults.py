"""The fault matrix's stream cases (StreamFaultCases): the MVN stream from a sender on loopback with a
counter that restarts or jumps, garbage, bursts or no sender, the loop paced to the wall clock as
with a live operator, held to the bounds of moca_drake.app.faults.

The sender times its faults by the loop's simulated time (reported after each 50 ms chunk), not by
its own clock: paced, the loop never runs ahead of the wall clock, so a fault window of 0.3 s of the
loop's time is at least 0.3 s of the receiver's, however busy the machine. A window timed by the
sender's clock could fall between two ticks of a starved loop and never be seen.
"""


from dataclasses import dataclass
from pathlib import Path

import numpy as np

from moca_drake.app.faults import Evaluate, NewSimulator, Violations
from moca_drake.app.input_faults import WriteRecording
from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
from moca_drake.devices.mvn_stream import pack_mxtp02
from moca_drake.devices.mvnx import MVN_TO_MODEL
from moca_drake.devices.operator_source import OperatorSource
from moca_drake.human.operator_tasks import Q_ARM_DOWN
from moca_drake.human.synthetic_operator import SyntheticOperator
from moca_drake.plant.grasp import AdvanceWithGrasp
from moca_drake.rotations import rotations_to_quaternions
from moca_drake.teleoperation import MakeTeleoperationDiagram, TeleoperationConfig


@dataclass
class StreamFaultCase:
    name: str
    fault: str  # none | restart | jump | garbage | burst | silent
    stop_due: bool = False
    start: float = 1.5  # s of the stream (the base is driving by then)
    duration: float = 0.3  # s, for garbage and burst
    mode: str = "locomotion"


def StreamFaultCases() -> list[StreamFaultCase]:
    return [
        StreamFaultCase("stream: intact (reference)", "none"),
        StreamFaultCase("stream: sender restarted (counter back to 1)", "restart"),
        StreamFaultCase("stream: one counter jumps to 0xFFFFFFF0", "jump"),
        StreamFaultCase("stream: 0.3 s of garbage datagrams", "garbage", stop_due=True),
        StreamFaultCase("stream: 0.3 s at 2 kHz (a burst)", "burst"),
        StreamFaultCase("stream: a second sender flooding the port at 2 kHz for 1 s", "second_sender", duration=1.0),
        StreamFaultCase("stream: no sender (calibrated from a file)", "silent"),
    ]


#: Each stream case runs 3 s, paced to the wall clock as a live operator is.
_STREAM_RUN_S = 3.0


#: The sender's last datagram, sent once its stream has stopped: when the receiver has taken it,
#: it has taken (or counted as dropped) every datagram sent before it (loopback keeps their order).
_SENTINEL_COUNTER = 0x7FFFFFF0


def _PortBound(port: int) -> bool:
    """Whether a UDP socket is bound to ``port`` on this machine (Linux's /proc/net/udp), so that
    the sender's counts start with the receiver's; True where the table cannot be read."""
    try:
        with open("/proc/net/udp") as table:
            next(table)
            return any(int(line.split()[1].rsplit(":", 1)[1], 16) == port for line in table)
    except (OSError, StopIteration, IndexError, ValueError):
        return True


def _Stream(case: StreamFaultCase, port: int, stop, loop_time: list, gaps: list | None = None,
            sent: dict | None = None) -> None:
    """Sends the operator as MXTP02 at 60 Hz to 127.0.0.1:port until ``stop`` is set: standing
    still (the calibration) while ``loop_time[0]`` is None (the loop not started), then leaning
    forward as in the recording (WriteRecording's posture) with the case's fault, its times the
    loop's simulated time ``loop_time[0]``.
    ``gaps`` receives the largest interval between two sends once started (s): on a busy machine
    the sender itself can fall silent past the stall timeout, and a loss is then the right answer.
    ``sent`` receives what was sent, by kind: the operator's datagrams ("pose"), "garbage", and
    the second sender's ("foreign")."""
    import socket
    import time

    if case.fault == "silent":
        return
    while not _PortBound(port) and not stop.is_set():  # no datagram into a port nobody holds yet
        time.sleep(0.005)
    operator = SyntheticOperator([])
    rng = np.random.default_rng(5)
    clock = time.perf_counter()
    counter, restarted, jumped = 1, False, False
    sent = {} if sent is None else sent
    sent.update(pose=0, garbage=0, foreign=0)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
        last_send = None
        while not stop.is_set():
            started = loop_time[0] is not None
            if started and gaps is not None:
                now = time.perf_counter()
                if last_send is not None:
                    gaps[0] = max(gaps[0], now - last_send)
                last_send = now
            t = -1.0 if not started else loop_time[0]
            stamp = int(1000 * (time.perf_counter() - clock))
            p, R = operator._pose(np.array([0.19 * min(max((t - 0.5) / 0.5, 0.0), 1.0), 0.0]), Q_ARM_DOWN, 0.0)
            R = R @ np.transpose(MVN_TO_MODEL, (0, 2, 1))  # MXTP02 carries MVN's segment frames
            in_window = case.start <= t < case.start + case.duration
            if case.fault == "restart" and t >= case.start and not restarted:
                counter, restarted = 1, True
            if case.fault == "jump" and t >= case.start and not jumped:
                sender.sendto(pack_mxtp02(0xFFFFFFF0, stamp, p, rotations_to_quaternions(R)), ("127.0.0.1", port))
                jumped = True
                sent["pose"] += 1
            if case.fault == "garbage" and in_window:
                sender.sendto(rng.bytes(int(rng.integers(1, 900))), ("127.0.0.1", port))
                sent["garbage"] += 1
            elif case.fault == "second_sender" and in_window:  # another sender on the port, a flood
                for _ in range(33):  # 2 kHz of plausible datagrams from another address:port
                    other.sendto(pack_mxtp02(counter + 31, stamp, p + 0.3, rotations_to_quaternions(R)),
                                 ("127.0.0.1", port))
                    sent["foreign"] += 1
                sender.sendto(pack_mxtp02(counter, stamp, p, rotations_to_quaternions(R)), ("127.0.0.1", port))
                counter += 1
                sent["pose"] += 1
            else:
                sender.sendto(pack_mxtp02(counter, stamp, p, rotations_to_quaternions(R)), ("127.0.0.1", port))
                counter += 1
                sent["pose"] += 1
            time.sleep(1.0 / 2000.0 if case.fault == "burst" and in_window else 1.0 / 60.0)
        p, R = operator._pose(np.zeros(2), Q_ARM_DOWN, 0.0)
        sender.sendto(pack_mxtp02(_SENTINEL_COUNTER, 0, p, rotations_to_quaternions(R @ np.transpose(
            MVN_TO_MODEL, (0, 2, 1)))), ("127.0.0.1", port))
        sent["pose"] += 1


def RunStreamFaultCases(cases: list[StreamFaultCase]) -> list[dict]:
    """Runs each case as ``moca-drake run navigation --operator stream:PORT`` does (paced to the wall
    clock, the loop logged at 1 kHz) with a sender on loopback (_Stream): what the robot did
    (Evaluate), the receiver's counts and the time the operator was lost."""
    import socket
    import tempfile
    import threading
    import time

    config = LoadScenario(ScenarioPath("navigation"))
    results = []
    for case in cases:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))
            port = probe.getsockname()[1]
        stop, loop_time, gaps, sent = threading.Event(), [None], [0.0], {}
        sender = threading.Thread(target=_Stream, args=(case, port, stop, loop_time, gaps, sent), daemon=True)
        with tempfile.TemporaryDirectory(prefix="moca_stream_") as directory:
            source = OperatorSource(kind="stream", port=port)
            if case.fault == "silent":  # nobody to calibrate on: the subject's own file
                source.calibration = str(WriteRecording(Path(directory))[0])
            teleop_config = TeleoperationConfig(scene=config.scene, controller=config.controller,
                                                operator_source=source, log_period=1e-3)
            sender.start()  # the operator stands still: the calibration (MakeTeleoperationDiagram)
            try:
                teleop = MakeTeleoperationDiagram(teleop_config, [])
                simulator, context = NewSimulator(teleop)
                simulator.set_target_realtime_rate(1.0)
                receiver = teleop.live["mvn_stream"]
                simulator.ResetStatistics()
                wall = time.perf_counter()
                t = loop_time[0] = context.get_time()
                while t < _STREAM_RUN_S - 1e-9:  # AdvanceLoop's chunks, each end told to the sender
                    t = min(t + 0.05, _STREAM_RUN_S)
                    AdvanceWithGrasp(simulator, t, teleop.moca.plant, teleop.moca.grasp, teleop.moca.sleep)
                    loop_time[0] = t
                wall = time.perf_counter() - wall
            finally:
                stop.set()
                sender.join(timeout=30.0)
        drained = _Drain(receiver, case) if case.fault != "silent" else True
        result = Evaluate(case, teleop, teleop_config, context)
        result.update({"received": receiver.received, "malformed": receiver.dropped_malformed,
                       "restarts": receiver.restarts, "out_of_order": receiver.dropped_out_of_order,
                       "foreign": receiver.foreign_datagrams, "senders": 1 + len(receiver.foreign_senders),
                       "realtime_factor": round(_STREAM_RUN_S / wall, 3),
                       "sender_gap_max_s": round(gaps[0], 4), "stall_timeout_s": receiver.stall_timeout,
                       "calibration_waited_s": teleop.calibration.waited_s,
                       "sent": dict(sent), "kernel_dropped": receiver.dropped_by_kernel, "drained": drained})
        receiver.close()
        results.append(result)
    return results


def _Drain(receiver, case: StreamFaultCase, timeout: float = 30.0) -> bool:
    """Waits until the receiver has taken the sender's last datagram (_SENTINEL_COUNTER), so that
    its counts hold every datagram sent; False if it has not within ``timeout`` s (a guard against
    a hang, not a measurement: the kernel may have dropped the sentinel itself)."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        with receiver._lock:
            latest = receiver._latest
        if latest is not None and latest[2] == _SENTINEL_COUNTER:
            return True
        time.sleep(0.005)
    return False


def StreamFaultTable(results: list[dict]) -> str:
    rows = ["| case | datagrams received, malformed, restarts, from other senders | real-time factor "
            "| max abs(tau)/tau_max | max planar speed / limit | losses | stop after the loss (s) | verdict |",
            "|---|---|---|---|---|---|---|---|"]
    for r in results:
        stop = "-" if "lost_at_s" not in r else (
            f"{r['stop_time_s']:.3f} (from {r['speed_at_loss_m_s']:.2f} m/s)" if r["stop_time_s"] is not None
            else f"back after {r['lost_for_s']:.3f} s")
        bad = Violations(r)
        rows.append(f"| {r['case']} | {r['received']}, {r['malformed']}, {r['restarts']}, {r['foreign']} "
                    f"| {r['realtime_factor']:.2f} | {r['torque_ratio_max']:.2f} "
                    f"| {r['base_speed_ratio_max']:.2f} | {r['losses']} | {stop} | {'; '.join(bad) or 'ok'} |")
    return "\n".join(rows)

"""The MVN network stream receiver, with a sender on loopback in the test; and the joystick."""

import socket
import time

import numpy as np
import pytest

from conftest import wait_for
from pydrake.systems.analysis import Simulator

from moca_drake.human.body_model import NUM_SEGMENTS
from moca_drake.human.human_signal import unpack_poses
from moca_drake.devices.gamepad import GamepadInput, GamepadTeleop
from moca_drake.devices.mvn_stream import LiveOperator, MvnStreamReceiver, pack_mxtp02

P = np.column_stack([np.linspace(0, 1, NUM_SEGMENTS), np.zeros(NUM_SEGMENTS), np.linspace(1, 2, NUM_SEGMENTS)])
Q = np.tile([1.0, 0.0, 0.0, 0.0], (NUM_SEGMENTS, 1))


@pytest.fixture
def link():
    receiver = MvnStreamReceiver(port=0)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield receiver, lambda data: sender.sendto(data, ("127.0.0.1", receiver.port))
    sender.close()
    receiver.close()


def test_binds_to_localhost_by_default():
    with MvnStreamReceiver(port=0) as rx:
        assert rx._sock.getsockname()[0] == "127.0.0.1"


def test_receives_poses_and_counts_drops(link):
    rx, send = link
    assert len(pack_mxtp02(1, 0, P, Q)) == 760
    send(pack_mxtp02(10, 100, P, Q))
    assert wait_for(lambda: rx.received == 1)
    p, q, age, _ = rx.latest()
    np.testing.assert_allclose(p, P, atol=1e-6)
    bad = bytearray(pack_mxtp02(11, 110, P, Q))
    send(b"MXTP01" + bytes(bad[6:]))  # another message type
    send(bytes(bad[:500]))  # truncated
    bad[24:28] = (99).to_bytes(4, "big")  # a wrong segment id
    send(bytes(bad))
    send(pack_mxtp02(5, 50, P + 1, Q))  # older sample counter: out of order
    assert wait_for(lambda: rx.dropped_malformed == 3 and rx.dropped_out_of_order == 1)
    np.testing.assert_allclose(rx.latest()[0], P, atol=1e-6)  # the stale pose was not taken
    send(pack_mxtp02(12, 120, P + 0.5, Q))
    assert wait_for(lambda: rx.received == 2)


def test_stall_is_reported_within_100_ms(link):
    rx, send = link
    for k in range(20):
        send(pack_mxtp02(k + 1, k * 16, P, Q))
        time.sleep(1 / 60)
    assert wait_for(lambda: rx.received >= 15)
    assert not rx.stalled()
    # Polled while the stream is silent: the stall is reported exactly when the newest pose is
    # older than 100 ms. Each poll reads the age before and after asking, so the age stalled()
    # saw lies between the two, whatever the scheduler does in between.
    seen = {False: 0, True: 0}
    end, guard = time.monotonic() + 0.4, time.monotonic() + 30.0
    # 0.4 s of polls, and on until a poll has seen the stall (a poller held up past the window by a
    # busy machine still polls): the checks hold whenever the polls happen.
    while (time.monotonic() < end or not seen[True]) and time.monotonic() < guard:
        age_before = rx.latest()[2]
        stalled = rx.stalled()
        age_after = rx.latest()[2]
        if age_after <= rx.stall_timeout:
            assert not stalled, (age_before, age_after)
        if age_before > rx.stall_timeout:
            assert stalled, (age_before, age_after)
        seen[stalled] += 1
        time.sleep(0.002)
    assert seen[True]  # the stall was reported within the polling window
    # The system's poses turn NaN: downstream takes its safe path.
    live = LiveOperator(rx)
    ctx = live.CreateDefaultContext()
    assert unpack_poses(live.GetOutputPort("segment_poses").Eval(ctx)) is None
    assert live.GetOutputPort("stream_status").Eval(ctx)[0] == 1.0


def test_live_operator_outputs_the_pose(link):
    rx, send = link
    live = LiveOperator(rx)
    ctx = live.CreateDefaultContext()
    send(pack_mxtp02(1, 0, P, Q))
    assert wait_for(lambda: rx.received == 1)
    p, R = unpack_poses(live.GetOutputPort("segment_poses").Eval(ctx))
    np.testing.assert_allclose(p, P, atol=1e-6)


@pytest.mark.parametrize("axes, expected", [
    ([0.0, -1.0, 0.0, 0.0], [12.0, 0.0, 0.0]),   # stick forward
    ([-1.0, 0.0, 0.0, 0.0], [0.0, 12.0, 0.0]),   # stick left
    ([0.05, 0.05, 0.05, 0.0], [0.0, 0.0, 0.0]),  # inside the dead-zone
    ([0.0, 0.0, 1.0, 0.0], [0.0, 0.0, -6.4]),    # right stick right: clockwise
    (None, [0.0, 0.0, 0.0]),                     # no gamepad yet
    ([np.nan, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
])
def test_joystick(axes, expected):
    """The gamepad in Locomotion: the joystick baseline's map of the sticks to τ_vir."""
    pad = GamepadTeleop(lambda t: None if axes is None else GamepadInput(axes, [0.0] * 17))
    sim = Simulator(pad)
    ctx = sim.get_mutable_context()
    pad.get_ee_pose_measured_input_port().FixValue(ctx, np.array([0.6, 0.0, 0.9, 1.0, 0.0, 0.0, 0.0]))
    pad.get_base_pose_measured_input_port().FixValue(ctx, np.zeros(3))
    sim.AdvanceTo(0.05)
    np.testing.assert_allclose(pad.GetOutputPort("virtual_torque").Eval(ctx), expected, atol=1e-9)


def _run_with_a_live_stream(duration, progress=None, log_path=None):
    """The navigation scenario with the MVN stream as its operator: a sender on loopback streaming
    a standing person at 60 Hz. Returns (metrics, warnings, the run's wall time)."""
    import threading

    from moca_drake.human.synthetic_operator import SyntheticOperator
    from moca_drake.app.scenarios import RunScenario
    from moca_drake.app.scenario_config import LoadScenario, ScenarioPath
    from moca_drake.devices.operator_source import OperatorSource

    from moca_drake.devices.mvnx import MVN_TO_MODEL
    from moca_drake.rotations import quaternion_to_rotation, rotations_to_quaternions

    standing = SyntheticOperator([])
    x = standing.GetOutputPort("segment_poses").Eval(standing.CreateDefaultContext()).reshape(NUM_SEGMENTS, 7).copy()
    # MXTP02 carries MVN's segment frames (the arms defined in the T-pose): convert the model's.
    R = np.array([quaternion_to_rotation(q) for q in x[:, 3:]]) @ np.transpose(MVN_TO_MODEL, (0, 2, 1))
    x[:, 3:] = rotations_to_quaternions(R)
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    stop = threading.Event()

    def stream():
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sender:
            k = 0
            while not stop.is_set():
                sender.sendto(pack_mxtp02(k, int(k * 1000 / 60), x[:, :3], x[:, 3:]), ("127.0.0.1", port))
                k += 1
                time.sleep(1.0 / 60.0)

    thread = threading.Thread(target=stream, daemon=True)
    thread.start()
    warnings = []
    try:
        start = time.perf_counter()
        metrics = RunScenario(LoadScenario(ScenarioPath("navigation")), duration=duration, progress=progress,
                              operator=OperatorSource(kind="stream", port=port), warn=warnings.append,
                              log_path=log_path)
        wall = time.perf_counter() - start
    finally:
        stop.set()
        thread.join(timeout=1.0)
    return metrics, warnings, wall


def test_a_live_stream_paces_the_loop_to_the_wall_clock():
    """The whole loop with the MVN stream as its operator runs paced to the wall clock: 1.5 s of
    simulated time take at least 1.5 s; the reported largest lag is at most the run's wall time;
    the lag warning is given once, exactly when the loop fell LIVE_LAG_STOP_S behind (on a busy
    machine it may), and without such a stop the largest lag is at least the lag at the end."""
    from moca_drake.app.scenarios import LIVE_LAG_STOP_S

    metrics, warnings, wall = _run_with_a_live_stream(1.5)
    assert metrics["sim_time_s"] == pytest.approx(1.5, abs=1e-6)
    assert metrics["wall_time_s"] >= 1.5 - 0.01  # never ahead of the wall clock
    assert metrics["realtime_factor"] <= 1.0 + 0.01
    lag = metrics["realtime_lag_max_s"]
    assert lag <= wall
    lag_warnings = [w for w in warnings if "behind the live operator" in w]
    assert len(lag_warnings) == (1 if metrics["pacing_stops"] else 0)
    if metrics["pacing_stops"] == 0:
        assert lag >= metrics["wall_time_s"] - metrics["sim_time_s"] - 0.01
        assert lag <= LIVE_LAG_STOP_S
    assert any("calibrating" in w for w in warnings) and any("calibrated to the operator" in w for w in warnings)


def test_a_loop_that_falls_behind_its_live_operator_says_so_once_and_stops_the_base(tmp_path):
    """The loop stalled for 0.6 s of wall time at t = 1.5 s (a progress callback that sleeps: on any
    machine the loop is then more than LIVE_LAG_STOP_S behind the wall clock): it says so once, with
    how fast it ran and the load it sees; the operator counts as lost from the next watchdog frame
    for LIVE_STOP_HOLD_S (the lost-operator ramp from the speed limit to rest) and is back after the
    watchdog's three good frames; the loop is paced again from there."""
    from moca_drake.app.scenarios import LIVE_LAG_STOP_S, LIVE_STOP_HOLD_S

    stalled = []

    def stall(t, T):
        if t >= 1.5 and not stalled:
            stalled.append(t)
            time.sleep(LIVE_LAG_STOP_S + 0.35)

    log_path = tmp_path / "log.npz"
    metrics, warnings, _ = _run_with_a_live_stream(2.5, progress=stall, log_path=log_path)
    assert stalled and metrics["pacing_stops"] >= 1
    lag_warnings = [w for w in warnings if "behind the live operator" in w]
    assert len(lag_warnings) == 1, warnings
    assert "real time over the last" in lag_warnings[0] and "the operator counts as lost" in lag_warnings[0]
    assert metrics["realtime_lag_max_s"] >= LIVE_LAG_STOP_S + 0.35 - 0.05
    log = np.load(log_path)
    t, lost = log["t"], log["operator_watchdog"][:, 0]
    after = (t > stalled[0]) & (t <= stalled[0] + 0.1)
    if metrics["pacing_stops"] == 1:  # no other stop (a busy machine may add its own)
        assert np.all(lost[(t > 1.0) & (t < stalled[0])] == 0.0)  # the operator was there before the stall
    assert lost[after].max() == 1.0  # the frames after the stall were not acted on
    # ... until the base has had the admittance's stop from its speed limit to rest (one chunk to
    # see the lag, then LIVE_STOP_HOLD_S), whatever its speed was.
    held = (t > stalled[0] + 0.1) & (t < stalled[0] + 0.05 + LIVE_STOP_HOLD_S - 0.02)
    assert held.any() and np.all(lost[held] == 1.0)
    assert lost[-1] == 0.0 or metrics["pacing_stops"] > 1  # back, unless the machine stalled it again


def test_a_restarted_or_jumping_counter_is_a_new_run_not_a_blackout():
    """A sender restarted (counter back to 1) or a counter that jumped ahead (0xFFFFFFF0) and came
    back: the next datagrams are taken at once; a datagram a few samples late is still dropped."""
    from moca_drake.devices.mvn_stream import REORDER_WINDOW, MvnStreamReceiver, pack_mxtp02

    rx = MvnStreamReceiver(0)
    try:
        now = [0.0]

        def feed(counter, dx=0.0):
            now[0] += 1.0 / 60.0
            rx._handle(pack_mxtp02(counter, int(1000 * now[0]), P + dx, Q), now[0])

        for k in range(1, 101):
            feed(k)
        feed(100 - REORDER_WINDOW // 2)  # late: dropped
        assert rx.received == 100 and rx.dropped_out_of_order == 1
        for k in range(1, 11):  # the sender restarted
            feed(k, dx=0.5)
        assert rx.received == 110 and rx.restarts == 1
        assert rx._latest[2] == 10 and rx._latest[0][0, 0] == pytest.approx(P[0, 0] + 0.5)
        feed(0xFFFFFFF0)  # one corrupt counter far ahead, then the run goes on
        for k in range(11, 21):
            feed(k)
        assert rx.received == 121 and rx.restarts == 2 and rx._latest[2] == 20
    finally:
        rx.close()


def _queued(sock) -> int:
    """The size of the datagram waiting in ``sock``'s receive queue (0: none)."""
    import array
    import fcntl
    import termios

    size = array.array("i", [0])
    fcntl.ioctl(sock.fileno(), termios.FIONREAD, size, True)
    return size[0]


def test_the_receive_buffer_holds_a_burst_and_kernel_drops_are_counted(monkeypatch):
    """The default buffer holds a burst of 500 datagrams (a 240 Hz stream for 2 s) arriving while
    the reader is held up, and none is lost; with a tiny buffer the kernel drops datagrams, and the
    receiver's count of them (SO_RXQ_OVFL, Linux) plus those received is what was sent."""
    import sys

    import threading

    def burst(receiver, n):
        """n datagrams sent while the reader is held on the first one; then the reader goes on."""
        release = threading.Event()
        handle = receiver._handle

        def held(data, now, address=None):
            release.wait(5.0)
            handle(data, now, address)
        monkeypatch.setattr(receiver, "_handle", held)
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for k in range(n):
            sender.sendto(pack_mxtp02(k + 1, k, P, Q), ("127.0.0.1", receiver.port))
        release.set()
        # The kernel's count rides on the datagrams received after the drops: one more, once the
        # reader has drained the buffer (the socket's queue empty: FIONREAD, the next datagram's size).
        assert wait_for(lambda: _queued(receiver._sock) == 0)
        sender.sendto(pack_mxtp02(n + 1, n, P, Q), ("127.0.0.1", receiver.port))
        sender.close()
        return wait_for(lambda: receiver.received + (receiver.dropped_by_kernel or 0) >= n + 1)

    with MvnStreamReceiver(port=0) as rx:
        assert rx.receive_buffer_bytes >= 500 * 760
        assert burst(rx, 500)
        assert rx.received == 501 and rx.dropped_by_kernel in (0, None)
    if not sys.platform.startswith("linux"):
        pytest.skip("the kernel's drop count (SO_RXQ_OVFL) is Linux's")
    with MvnStreamReceiver(port=0, receive_buffer_bytes=4096) as rx:
        assert burst(rx, 500)
        assert rx.dropped_by_kernel > 0
        assert rx.received + rx.dropped_by_kernel == 501

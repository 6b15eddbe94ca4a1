"""The fault matrix (moca_drake.app.faults): bad operator input through the real loop, in each mode.

Each case corrupts the synthetic operator's poses in a window while the base drives (navigation)
or while the door is being pulled (door opening) and holds the run's 1 kHz log to the controllers'
bounds: no NaN in a command, |τ| ≤ τ_max (what the Panda's actuation input was given, and the mode's
law before the last stage, on its own), |Δτ| ≤ 1 N m per 1 ms tick, the planar desired speed
within the admittance's limit, the stiffness set to the robot within [200, 3000] N/m, and, for a
loss of the operator, the base never speeding up while lost and at rest within v / a_stop (at most
0.3 s) plus two admittance periods of the detection when the loss lasts that long. A NaN in the
whole-body controller's stiffness reference (downstream of the operator's checks) gives its safe
command for as long, within the same bounds. A walker's arm swing must not switch modes, and an arm
flung back and forth in Manipulation must keep every joint within Franka's dq_max and the TCP
within 1 m/s, with no collision reflex in free space (against the held door the reflex may stop it).
"""

import pytest

from moca_drake.app.faults import FaultCases, RunFaultCases, Violations
from moca_drake.human.operator_watchdog import OperatorWatchdogConfig

HUMAN_PERIOD = OperatorWatchdogConfig().period  # 80 Hz

@pytest.mark.parametrize("mode", ["locomotion", "manipulation"])
def test_fault_matrix_keeps_every_bound(mode):
    """Every case of the mode (one shared run, branched per case: moca_drake.app.faults.RunFaultCases)."""
    cases = [c for c in FaultCases() if c.mode == mode]
    results = RunFaultCases(cases)
    broken = {r["case"]: Violations(r) for r in results if Violations(r)}
    assert broken == {}
    # The law's own output was logged and held (Violations), not only the last stage's.
    assert all(r["law_torque_ratio_max"] is not None for r in results)
    for case, result in zip(cases, results):
        if case.fault == "none":
            assert result["losses"] == 0 and result["rejected_frames"] == 0, case.name
        elif case.fault == "nan_reference":
            # Downstream of the operator's checks: the whole-body controller's own fault, its safe
            # command for the 0.2 s (in Manipulation; idle in Locomotion, it reads no reference).
            assert result["losses"] == 0, case.name
            expected = case.duration if mode == "manipulation" else 0.0
            assert abs(result["controller_fault_s"] - expected) <= 2e-3, case.name
        elif case.fault == "jump_at_switch":
            # The crash sequence through the real loop: the run goes on, the operator lost for the
            # frame, Manipulation entered (the planner latches on the next frame).
            assert result["losses"] == 1 and result["rejected_frames"] == 1 and result["mode_changes"] == 1, case.name
        elif case.fault.startswith("swing"):
            # Real motion: the gate passes it (no loss, nothing rejected); the bounds above include
            # the joint speeds (≤ Franka's dq_max), the TCP's speed (≤ 1 m/s), no collision
            # reflex in free space and, for the walker's swing, no mode change.
            assert result["losses"] == 0 and result["rejected_frames"] == 0, case.name
            assert result["joint_speed_ratio_max"] <= 1.0 and result["tcp_speed_max_m_s"] <= 1.0, case.name
        else:
            # Every fault here is one window of an operator no person could be: one loss. The gate
            # counts each frame it refuses at the human interface's rate (80 Hz); an all-NaN frame is
            # no operator at all (a loss the watchdog sees, not a frame the gate refuses).
            assert result["losses"] == 1, case.name
            frames = round(case.duration / HUMAN_PERIOD)
            # jitter: every other frame is the one 0.2 m off the last good one.
            refused = {"dropout": 0, "nan_burst": 0, "jump": 1, "far_pelvis": 1, "jitter": frames // 2}.get(
                case.fault, frames)
            assert result["rejected_frames"] == refused, (case.name, result["rejected_frames"], refused)
        if case.fault == "dropout" and mode == "locomotion":  # long enough for the whole stop
            # The base was driving (a ramp longer than the detection's slack), and came to rest
            # within v / a_stop of the loss, to the slack (Violations holds the upper side).
            slack = result["bounds"]["stop_slack_s"]
            assert result["stop_needed_s"] > slack, case.name
            assert result["stop_needed_s"] - slack <= result["stop_time_s"] <= result["stop_needed_s"] + slack


def test_damaged_recordings(tmp_path, capsys):
    """The input files' cases (moca_drake.app.input_faults.InputFaultCases): every damage that leaves no
    usable recording is refused before the loop with a message naming the file; the frames no
    person can make are rejected by the gate (a loss, the base slowing), a camera's by its mapping
    (nobody: a loss), and the loop keeps every bound; an EMG artefact changes nothing the bounds see. Through the CLI, a refused file is exit
    code 2 with one line on stderr."""
    from moca_drake.app.cli import main
    from moca_drake.app.input_faults import InputFaultCases, InputViolations, RunInputFaultCases

    cases = InputFaultCases()
    results = RunInputFaultCases(cases, tmp_path)
    assert {r["case"]: InputViolations(r) for r in results if InputViolations(r)} == {}
    by_name = {r["case"]: r for r in results}
    for reference in ("MVNX: intact (reference)", "Landmarks: intact (reference)"):
        r = by_name[reference]
        assert r["losses"] == 0 and r["base_speed_ratio_max"] > 0.05, reference  # the lean drives the base
    for case in cases:
        r = by_name[case.name]
        if case.file == "mvnx" and case.damage in ("huge", "jump"):
            assert r["rejected_frames"] >= 1 and r["losses"] == 1, case.name
        if case.file == "landmarks" and case.damage in ("nan", "shrunk"):  # nobody in that frame: a loss
            assert r["losses"] == 1, case.name
    capsys.readouterr()
    assert main(["run", "navigation", "--operator", f"mvnx:{tmp_path / 'truncated.mvnx'}", "--quiet"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "truncated.mvnx" in err[0] and "Traceback" not in err[0]


def test_stream_faults():
    """The MVN stream's cases (moca_drake.app.stream_faults.StreamFaultCases), a sender on loopback: a restarted
    or jumping counter is a new run (counted, no loss of the operator); garbage is counted as
    malformed and stops the base as a loss; a 2 kHz burst is taken without a loss; a second sender
    flooding the port at 2 kHz is ignored (counted, no loss, no counter jump taken as a restart);
    with no sender the base never moves; every bound holds in each. Each run starts with the
    operator standing still, the stream's calibration. The sender counts what it sends, and the
    receiver's counts account for every datagram."""
    from moca_drake.app.stream_faults import RunStreamFaultCases, StreamFaultCases

    results = {r["fault"]: r for r in RunStreamFaultCases(StreamFaultCases())}
    assert {f: Violations(r) for f, r in results.items() if Violations(r)} == {}

    def no_loss(r) -> bool:
        """No loss of the operator, unless the sender itself (a thread of this busy process) fell
        silent longer than the stall timeout: then the loss is the receiver's right answer."""
        return r["losses"] == 0 or r["sender_gap_max_s"] > r["stall_timeout_s"]

    for fault, r in results.items():
        # Every datagram sent is accounted for, exactly: taken, refused as malformed or out of
        # order, ignored as another sender's, or dropped by the kernel (counted by the socket).
        if fault == "silent":
            continue
        assert r["drained"], fault
        sent = r["sent"]
        counted = r["received"] + r["malformed"] + r["out_of_order"] + r["foreign"] + (r["kernel_dropped"] or 0)
        assert counted == sum(sent.values()), (fault, sent, r)
        if r["kernel_dropped"] == 0:  # nothing lost on loopback: each kind where it belongs
            assert (r["received"] + r["out_of_order"], r["malformed"], r["foreign"]) == (
                sent["pose"], sent["garbage"], sent["foreign"]), (fault, sent, r)
        assert r["out_of_order"] == 0, fault  # one sender on loopback: nothing reordered
    assert no_loss(results["none"]) and results["none"]["base_speed_ratio_max"] > 0.05
    assert results["none"]["restarts"] == 0
    for fault in ("restart", "jump"):
        assert results[fault]["restarts"] == 1 and no_loss(results[fault]), fault
    assert results["garbage"]["sent"]["garbage"] > 0 and results["garbage"]["losses"] >= 1
    assert results["garbage"]["stop_time_s"] is not None
    assert no_loss(results["burst"]) and results["burst"]["restarts"] == 0
    assert results["silent"]["received"] == 0 and results["silent"]["base_speed_ratio_max"] == 0.0
    flood = results["second_sender"]
    assert flood["senders"] == 2 and flood["restarts"] == 0 and no_loss(flood)
    assert flood["base_speed_ratio_max"] > 0.05  # the operator's own lean still drives the base

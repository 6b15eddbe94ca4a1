"""The human interface's frame reaches the robot side in stages, one 1 kHz tick apart
(moca_drake.human.human_side.STAGE_OFFSET): the source's frame at t, the estimators on it at
t + 1 ms, the virtual torques and the planner on their results at t + 2 ms.

The whole loop (MakeTeleoperationDiagram, the synthetic operator leaning to drive) is stepped tick
by tick. At each stage's instant the test asks the stage's system what its periodic update makes
of the inputs it sees just before (EvalUniquePeriodicDiscreteUpdate on the loop's own context) and
checks that the loop's state after the instant is that update: each stage takes the frame of t,
and the virtual torque answers the operator's frame 2 ms after it. With the stages at one
instant (the schedule before STAGE_OFFSET) the virtual torques read the CoP of the frame before
(12.5 ms late), and this test fails.
"""

import math

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator

from moca_drake.human.human_side import STAGE_OFFSET
from moca_drake.human.operator_tasks import DriveTo
from moca_drake.teleoperation import MakeTeleoperationDiagram, TeleoperationConfig

FRAME = 1.0 / 80.0
TICK = 1e-3


@pytest.fixture(scope="module")
def loop():
    config = TeleoperationConfig(scene="navigation", log_period=None)
    teleop = MakeTeleoperationDiagram(config, tasks=[DriveTo(1.5, 0.0)])
    simulator = Simulator(teleop.diagram)
    context = simulator.get_mutable_context()
    teleop.moca.grasp.Initialize(teleop.moca.plant.GetMyMutableContextFromRoot(context))
    simulator.Initialize()
    simulator.AdvanceTo(1.0)  # the operator leans forward: the base drives
    return teleop, simulator


def _state(system, root):
    return system.GetMyContextFromRoot(root).get_discrete_state().get_vector(0).CopyToVector()


def _predicted(system, root, state, t):
    """What the system's periodic update at ``t`` makes of ``state`` (its state before the update)
    and of the inputs it sees now, just after t (the stages before this one updated before t; the
    pose gate, in the estimators' stage, updated at t too: its output for an accepted frame, which
    every frame here is, is the frame either way)."""
    mine = system.GetMyContextFromRoot(root)
    context = system.CreateDefaultContext()
    context.SetTimeStateAndParametersFrom(mine)
    context.SetDiscreteState(0, state)
    for i in range(system.num_input_ports()):
        port = system.get_input_port(i)
        if port.HasValue(mine):
            port.FixValue(context, port.EvalAbstract(mine).Clone())
    context.SetTime(t)
    return system.EvalUniquePeriodicDiscreteUpdate(context).get_vector(0).CopyToVector()


def _ticks_of(t: np.ndarray) -> np.ndarray:
    """The 1 kHz ticks [m / 1000, (m + 1) / 1000) that hold the instants t, the grid's instants
    computed as Drake computes them (m * period)."""
    m = np.floor(t / TICK)
    m -= m * TICK > t
    m += (m + 1) * TICK <= t
    return m


def test_each_stage_falls_in_the_tick_after_the_one_before_it():
    """Over a day's 80 Hz frames at their instants as Drake computes them (offset + k / 80): the
    estimators' stage in the tick after the source's frame, the virtual torques' in the tick after
    that, each a step of the plant after the stage before it. At exactly one tick (1 ms) the
    rounding of k / 80 puts a stage in the tick of the one before it (0.001 + 80 / 80 < 1001 /
    1000)."""
    k = np.arange(0, 80 * 3600 * 24, dtype=float)  # a day's frames
    ticks = [_ticks_of(d * STAGE_OFFSET + k * FRAME) for d in range(3)]
    assert np.all(ticks[1] > ticks[0]) and np.all(ticks[2] == ticks[1] + 1)
    assert STAGE_OFFSET < 1.5 * TICK  # a tick's delay, not two
    # The stage instants fall between the 1 kHz instants, never on one: the plant's step of the
    # tick comes first.
    for d in (1, 2):
        instants = d * STAGE_OFFSET + k * FRAME
        assert np.all(instants - _ticks_of(instants) * TICK > 0.5e-6)


def test_each_stage_takes_the_frame_of_its_own_instant(loop):
    teleop, simulator = loop
    root = simulator.get_mutable_context()
    operator, cop, virtual = teleop["operator"], teleop["cop_estimator"], teleop["virtual_torques"]
    switch, tele, planner = teleop["mode_switch"], teleop["tele_impedance"], teleop["motion_planner"]
    poses = operator.GetOutputPort("segment_poses")
    # The planner reads the robot's TCP too, which the plant's step changes at the instants of
    # the 1 kHz grid; whether an 80 Hz instant falls a rounding error before or after a step is the
    # floating point's (k / 80 against m / 1000). It is checked for its instant alone.
    stages = ((cop, switch, tele), (virtual,))
    # Just before and just after an instant: no other 80 Hz or 1 kHz instant lies within a quarter
    # tick of a stage's (the 300 Hz admittance's may: it reads none of these states).
    eps = TICK / 4
    assert eps < STAGE_OFFSET - eps
    frames = []
    for _ in range(6):
        t_frame = (math.floor(root.get_time() / FRAME) + 1) * FRAME
        simulator.AdvanceTo(t_frame + eps)  # the operator's frame of t_frame is out
        frame = poses.Eval(operator.GetMyContextFromRoot(root)).copy()
        frames.append(frame)
        planned = _state(planner, root)
        for k, systems in enumerate(stages, start=1):
            t_stage = t_frame + k * STAGE_OFFSET
            simulator.AdvanceTo(t_stage - eps)
            held = {s: _state(s, root) for s in systems}
            np.testing.assert_array_equal(_state(planner, root), planned)  # the planner: not before t + 2 ms
            simulator.AdvanceTo(t_stage + eps)
            for system, x in held.items():
                np.testing.assert_array_equal(_state(system, root), _predicted(system, root, x, t_stage),
                                              err_msg=f"{system.get_name()} at {t_stage:.4f} s")
        assert not np.array_equal(_state(planner, root), planned), "the planner did not update at t + 2 ms"
    # Each check saw a new frame (the leaning operator moves every frame).
    assert all(not np.array_equal(a, b) for a, b in zip(frames, frames[1:]))


def test_the_virtual_torque_answers_a_frame_two_ticks_after_it(loop):
    """The virtual torque's output holds through the frame's instant and the estimators' (the
    CoP's stage) and changes at t + 2 ms, then holds until the next frame's t + 2 ms."""
    teleop, simulator = loop
    root = simulator.get_mutable_context()
    virtual = teleop["virtual_torques"]
    port = virtual.get_virtual_torque_output_port()

    def at(t):
        simulator.AdvanceTo(t)
        return port.Eval(virtual.GetMyContextFromRoot(root)).copy()

    eps = TICK / 4  # just before and just after an instant
    t_frame = (math.floor(root.get_time() / FRAME) + 1) * FRAME
    held = at(t_frame - eps)
    for _ in range(4):
        np.testing.assert_array_equal(at(t_frame + eps), held)  # the operator's frame: not yet
        np.testing.assert_array_equal(at(t_frame + STAGE_OFFSET + eps), held)  # the CoP: not yet
        answered = at(t_frame + 2 * STAGE_OFFSET + eps)
        assert not np.array_equal(answered, held), f"the virtual torque did not answer the frame of {t_frame:.4f} s"
        t_frame += FRAME
        held = at(t_frame - eps)
        np.testing.assert_array_equal(held, answered)  # held until the next frame


def test_the_virtual_torques_take_the_stamp_of_the_frame_the_cop_is_from(tmp_path):
    """A 90 Hz recording brings a new frame between the estimators' stage and the virtual torques'
    on some frames: the virtual torques' rate must use the time stamp of the frame the CoP was
    estimated on (the CoP estimator's frame_time), not the newer one the gate passes by then. (A
    60 Hz recording never does: its frames fall 0, 4.2 and 8.3 ms after the 80 Hz instants.)"""
    from test_operator_loss import lean
    from test_recorded_data import write_mvnx

    from moca_drake.devices.operator_source import OperatorSource

    def pose(t):
        p, R = lean(0.22 * min(max(t - 1.0, 0.0) / 0.5, 1.0))
        return p, R, None

    path = write_mvnx(tmp_path / "lean.mvnx", frames=271, rate=90.0, pose=pose)
    config = TeleoperationConfig(scene="navigation", log_period=None,
                                 operator_source=OperatorSource(kind="mvnx", mvnx=str(path)))
    teleop = MakeTeleoperationDiagram(config, tasks=[])
    simulator = Simulator(teleop.diagram)
    root = simulator.get_mutable_context()
    teleop.moca.grasp.Initialize(teleop.moca.plant.GetMyMutableContextFromRoot(root))
    simulator.Initialize()
    gate, cop, virtual = teleop["pose_gate"], teleop["cop_estimator"], teleop["virtual_torques"]

    def stamp(port, system):
        return float(port.Eval(system.GetMyContextFromRoot(root))[0])

    eps = TICK / 4
    newer = 0
    t_frame = 1.0
    while t_frame < 1.6:
        simulator.AdvanceTo(t_frame + STAGE_OFFSET - eps)
        seen_by_cop = stamp(gate.GetOutputPort("frame_time"), gate)
        simulator.AdvanceTo(t_frame + 2 * STAGE_OFFSET - eps)
        assert stamp(cop.GetOutputPort("frame_time"), cop) == seen_by_cop
        assert stamp(virtual.get_frame_time_input_port(), virtual) == seen_by_cop
        newer += stamp(gate.GetOutputPort("frame_time"), gate) != seen_by_cop
        t_frame += FRAME
    assert newer > 0  # the case the stamp is for did occur


def test_a_camera_slower_than_the_loop_gets_the_damping_term():
    """A camera's frames (CMU mocap 02_06 as 30 fps landmarks, a person bending over) come slower
    than the loop's 80 Hz. Eq. (16)'s damping term needs the rate of ΔCP over the frames' time:
    while ΔCP moves, the virtual torques' filtered rate must move too. With the CoP a frame late
    and the gate's stamp of the current frame (the schedule before the stages) the stamp changed a
    tick before the CoP, and the rate was zero on every tick."""
    from pathlib import Path

    from moca_drake.app.scenarios import BuildScenario
    from moca_drake.devices.operator_source import OperatorSource

    clip = Path(__file__).parent / "data" / "cmu_02_06_landmarks.npz"
    run = BuildScenario("navigation", OperatorSource.Parse(f"landmarks:{clip}"))
    virtual = run.teleop["virtual_torques"]
    dcp, rate = [], []
    t = 0.0
    while t < 6.9:
        t += FRAME
        run.Advance(t)
        s = virtual.GetMyContextFromRoot(run.simulator.get_context()).get_discrete_state(0).value()
        dcp.append(s[0:2].copy())  # ΔCP as the virtual torques last took it
        rate.append(s[2:4].copy())  # its filtered rate
    dcp, rate = np.array(dcp), np.array(rate)
    moving = np.any(np.diff(dcp, axis=0) != 0.0, axis=1)
    assert moving.sum() > 20  # the bend takes the CoP out of the dead-zone
    assert np.count_nonzero(np.abs(rate[1:][moving]).max(axis=1)) > 0.9 * moving.sum()

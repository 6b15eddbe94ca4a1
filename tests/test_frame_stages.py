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
    and of the inputs it sees now, just after t (the stages before this one updated before t)."""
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


def test_the_stage_offset_is_one_tick_of_the_1_khz_loop():
    assert STAGE_OFFSET == TICK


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
    eps = TICK / 4  # just before and just after an instant (they fall on the half tick)
    moved = 0
    for _ in range(6):
        t_frame = (math.floor(root.get_time() / FRAME) + 1) * FRAME
        simulator.AdvanceTo(t_frame + eps)  # the operator's frame of t_frame is out
        frame = poses.Eval(operator.GetMyContextFromRoot(root)).copy()
        before = _state(cop, root)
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
        # The pose the stages took is still the frame of t_frame.
        np.testing.assert_array_equal(poses.Eval(operator.GetMyContextFromRoot(root)), frame)
        moved += int(not np.array_equal(before, _state(cop, root)))
    assert moved == 6  # the leaning operator's CoP moves every frame: each check saw a new frame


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

    eps = TICK / 4  # between the loop's instants (on the half tick)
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

"""The human side of Fig. 2 in one call (AddHumanSide): on the operator's signals, the CoP estimator
and the virtual torques (Locomotion, Eq. 16), the mode switch (the arm gestures), the motion planner
and the tele-impedance (Manipulation, Eq. 17). It returns its output ports, what the robot side
takes, and the input ports of what the operator and the planner see of the robot; the loop
(moca_drake.teleoperation) connects the two sides.
"""

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.framework import DiagramBuilder, OutputPort

from moca_drake.human.cop_estimator import CopEstimator
from moca_drake.human.mode_switch import ModeSwitch
from moca_drake.human.motion_planner import MotionPlanner
from moca_drake.human.tele_impedance import TeleImpedance
from moca_drake.human.virtual_torques import VirtualTorques
from moca_drake.primitives import ConstantVector

#: The delay (s) from one stage of the human interface's frame to the next: one tick of the 1 kHz
#: loop and a microsecond. The source's frame (the operator, a camera, a suit) is taken at the
#: frame's time t; the plausibility gate, its watchdog and the estimators that read the poses (the
#: CoP, the mode switch, the tele-impedance) update at t + STAGE_OFFSET on that frame; the virtual
#: torques (on the CoP) and the motion planner (on the mode switch's phase) at t + 2 STAGE_OFFSET.
#: Each stage takes one tick, as a processing step on the robot's computer would, and the frame's
#: work is spread over three ticks instead of one. The microsecond keeps each stage in the tick
#: after the one before it and after the plant's step of its tick: Drake computes an 80 Hz instant
#: as offset + k / 80 and a 1 kHz one as m / 1000, and without it the two differ by a rounding
#: error either way (0.001 + 80 / 80 < 1001 / 1000 in floating point).
#: (Drake's discrete updates of one instant all read the state before them: with every stage at t,
#: the virtual torques took the CoP of the frame before, 12.5 ms late. The estimators took the
#: source's frame at once: the synthetic operator and the camera are unrestricted updates, which
#: Drake applies first; a recording is a function of the time and a live stream gives its newest
#: frame, so those can move on between the stages: the virtual torques take the time stamp of the
#: frame the CoP was estimated on, CopEstimator's ``frame_time``.)
STAGE_OFFSET = 1e-3 + 1e-6


@dataclass
class HumanSide:
    """The ports of the human side (AddHumanSide)."""

    # To the robot side, in the order of Fig. 2:
    virtual_torque: OutputPort  # (F_x, F_y, τ_z) in the base frame, Eq. (16) (Locomotion)
    mode: OutputPort  # 0 Locomotion, 1 Manipulation (the mode switch)
    ee_pose_desired: OutputPort  # the TCP target (x, y, z, qw, qx, qy, qz), world (Manipulation)
    ee_twist_desired: OutputPort  # its twist [v; ω]
    stiffness: OutputPort  # the endpoint stiffness (6 x 6, row-major) in the operator's frame, Eq. (17)
    stiffness_frame_yaw: OutputPort  # the base yaw at Manipulation entry: the operator's frame
    hand_closure: OutputPort  # the SoftHand command (0 open, 1 closed)
    # From the robot side (what the planner and an operator who watches the robot see):
    ee_pose_measured: list = field(default_factory=list)  # input ports of the TCP pose (7)
    base_pose_measured: list = field(default_factory=list)  # input ports of the base pose (x, y, ψ)
    systems: dict = field(default_factory=dict)  # name -> system


def AddHumanSide(builder: DiagramBuilder, config, operator, poses: OutputPort,
                 frame_time: OutputPort | None = None) -> HumanSide:
    """Adds the human side of Fig. 2 on the signals of ``operator`` (moca_drake.devices.
    operator_source.Operator) to ``builder``, configured by ``config`` (a TeleoperationConfig):
    ``poses`` and ``frame_time`` are the output ports of the segment poses it takes and of their
    time stamps (the plausibility gate's; ``frame_time`` None for an operator without). A source
    without leg tracking (an upper-body suit: no feet, no support polygon, no CoP) leaves the
    Locomotion input neutral (ΔCP = 0: the base does not drive). A source that gives the robot its
    commands itself (``operator.commands``, the gamepad) takes the human side's place: its ports
    are returned, and the estimators are not added."""
    if operator.commands is not None:
        return _DeviceSide(builder, operator)
    systems = {}

    def named(name, system):
        systems[name] = builder.AddNamedSystem(name, system)
        return systems[name]

    period = config.operator.period
    # The stages of a frame (STAGE_OFFSET): the estimators on the source's frame, the virtual
    # torques on the CoP and the planner on the mode switch's phase, one tick after each.
    first, second = STAGE_OFFSET, 2 * STAGE_OFFSET
    cop = named("cop_estimator", CopEstimator(operator.sesc, operator.body, period=period, offset=first))
    virtual = named("virtual_torques", VirtualTorques(virtual_mass=config.admittance.mass[0], period=period,
                                                      offset=second))
    switch = named("mode_switch", ModeSwitch(config.mode_switch, offset=first))
    planner = named("motion_planner", MotionPlanner(config.planner, offset=second))
    tele_config = config.tele_impedance
    if operator.emg_config is not None:  # the EMG normalised by this operator's MVC (AddOperatorSource)
        tele_config = dataclasses.replace(tele_config, emg=operator.emg_config)
    tele = named("tele_impedance", TeleImpedance(operator.body, tele_config, offset=first))
    for sink in (cop.get_segment_poses_input_port(), switch.get_segment_poses_input_port(),
                 planner.get_segment_poses_input_port(), tele.get_segment_poses_input_port()):
        builder.Connect(poses, sink)
    builder.Connect(operator.emg, tele.get_emg_input_port())
    if operator.tracks_legs:
        builder.Connect(cop.GetOutputPort("cop_displacement"), virtual.get_cop_displacement_input_port())
        if frame_time is not None:  # a recording's or a stream's own times, of the frame the CoP is from
            builder.Connect(frame_time, cop.get_frame_time_input_port())
            builder.Connect(cop.GetOutputPort("frame_time"), virtual.get_frame_time_input_port())
    else:
        if frame_time is not None:
            builder.Connect(frame_time, virtual.get_frame_time_input_port())
        neutral = named("cop_displacement_neutral", ConstantVector(np.zeros(2)))
        builder.Connect(neutral.get_output_port(), virtual.get_cop_displacement_input_port())
    builder.Connect(switch.GetOutputPort("phase"), planner.get_phase_input_port())
    hand = operator.hand_closure
    if hand is None:
        hand = named("hand_open", ConstantVector(np.zeros(1))).get_output_port()
    side = HumanSide(
        virtual_torque=virtual.get_virtual_torque_output_port(),
        mode=switch.GetOutputPort("mode"),
        ee_pose_desired=planner.GetOutputPort("ee_pose_desired"),
        ee_twist_desired=planner.GetOutputPort("ee_twist_desired"),
        stiffness=tele.GetOutputPort("stiffness_desired"),
        stiffness_frame_yaw=planner.GetOutputPort("base_yaw_at_entry"),
        hand_closure=hand,
        ee_pose_measured=[planner.get_ee_pose_measured_input_port()],
        base_pose_measured=[planner.get_base_pose_measured_input_port()],
        systems=systems)
    if operator.observes_robot:  # the synthetic operator watches the robot and the mode it is in
        system = operator.system
        side.ee_pose_measured.append(system.GetInputPort("ee_pose_observed"))
        side.base_pose_measured.append(system.GetInputPort("base_pose_observed"))
        builder.Connect(switch.GetOutputPort("phase"), system.GetInputPort("phase_observed"))
    return side


def _DeviceSide(builder: DiagramBuilder, operator) -> HumanSide:
    """The human side's outputs from a device that gives them itself (the gamepad's GamepadTeleop);
    a watching operator's inputs (the gamepad's standing figure) see the robot and the device's
    phase."""
    pad = operator.commands
    side = HumanSide(
        virtual_torque=pad.GetOutputPort("virtual_torque"), mode=pad.GetOutputPort("mode"),
        ee_pose_desired=pad.GetOutputPort("ee_pose_desired"), ee_twist_desired=pad.GetOutputPort("ee_twist_desired"),
        stiffness=pad.GetOutputPort("stiffness_desired"), stiffness_frame_yaw=pad.GetOutputPort("base_yaw_at_entry"),
        hand_closure=operator.hand_closure or pad.GetOutputPort("hand_closure_commanded"),
        ee_pose_measured=[pad.GetInputPort("ee_pose_measured")],
        base_pose_measured=[pad.GetInputPort("base_pose_measured")])
    if operator.observes_robot:
        system = operator.system
        side.ee_pose_measured.append(system.GetInputPort("ee_pose_observed"))
        side.base_pose_measured.append(system.GetInputPort("base_pose_observed"))
        builder.Connect(pad.GetOutputPort("phase"), system.GetInputPort("phase_observed"))
    return side

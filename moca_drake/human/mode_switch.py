"""The gesture mode switch of Section IV."""

from dataclasses import dataclass
import enum
import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from moca_drake.human.body_model import INDEX, NUM_SEGMENTS
from moca_drake.human.human_signal import POSE_SIZE


class Phase(enum.IntEnum):
    kLocomotion = 0
    kManipulation = 1
    kSwitchingBack = 2  # left arm raised too: the target holds until both arms are down


@dataclass
class ModeSwitchConfig:
    period: float = 1.0 / 80.0
    # Radius of the vertical cylinder around the body (m), centred on T8; a hand is "outside" once
    # its horizontal distance exceeds radius + hysteresis and "inside" again below radius - hysteresis.
    radius: float = 0.36
    hysteresis: float = 0.03
    # A transition needs its condition on this many consecutive frames (0.25 s at 80 Hz) ...
    debounce_frames: int = 20
    # ... except resuming Manipulation from kSwitchingBack (left arm lowered, right still up), which
    # needs 0.75 s: lowering both arms together, the left hand often gets inside first.
    resume_frames: int = 60


class ModeSwitch(LeafSystem):
    """Locomotion ↔ Manipulation from arm gestures (Section IV, Fig. 3).

    Arms at the sides: Locomotion. The right hand outside the cylinder around the body: Manipulation.
    To go back, the operator raises the left arm too (kSwitchingBack: the motion planner holds the
    target), then lowers both arms: Locomotion. Lowering the right arm alone keeps Manipulation (the
    robot arm is still being teleoperated); lowering the left alone from kSwitchingBack resumes
    Manipulation (after ``resume_frames``, longer than the others, since both arms coming down
    together often bring the left hand inside first). Each hand's inside/outside flag has
    hysteresis; each transition is debounced.
    Non-finite poses change nothing (the phase holds).

    .. pydrake_system::

        name: ModeSwitch
        input_ports:
        - segment_poses
        output_ports:
        - mode
        - phase
        - hands_outside

    ``mode`` is 0 (Locomotion) or 1 (Manipulation, including kSwitchingBack); ``phase`` the Phase;
    ``hands_outside`` (right, left) flags.
    """

    def __init__(self, config: ModeSwitchConfig | None = None):
        super().__init__()
        self._config = c = config or ModeSwitchConfig()
        self._r_out, self._r_in = c.radius + c.hysteresis, c.radius - c.hysteresis
        self._n = int(c.debounce_frames)
        self._n_resume = int(c.resume_frames)
        self._poses = self.DeclareVectorInputPort("segment_poses", POSE_SIZE)
        # State: phase, right outside, left outside, debounce counter, switches so far.
        self._state = self.DeclareDiscreteState(5)
        self.DeclarePeriodicDiscreteUpdateEvent(c.period, 0.0, self._update)
        ticket = {self.discrete_state_ticket(self._state)}
        v = lambda c: c.get_discrete_state(self._state).value()  # noqa: E731
        self.DeclareVectorOutputPort("mode", 1, lambda c, o: o.SetAtIndex(0, 1.0 if v(c)[0] > 0 else 0.0), ticket)
        self.DeclareVectorOutputPort("phase", 1, lambda c, o: o.SetAtIndex(0, v(c)[0]), ticket)
        self.DeclareVectorOutputPort("hands_outside", 2, lambda c, o: o.SetFromVector(v(c)[1:3]), ticket)

    def get_segment_poses_input_port(self):
        return self._poses

    def _distance(self, a: np.ndarray, segment: str) -> float:
        d = a[INDEX[segment], :2] - a[INDEX["T8"], :2]
        return math.hypot(d[0], d[1])

    def _update(self, context, discrete_state):
        s = discrete_state.get_mutable_value(self._state)
        a = self._poses.Eval(context).reshape(NUM_SEGMENTS, 7)
        if not math.isfinite(a.sum()):
            return
        for k, hand in ((1, "RightHand"), (2, "LeftHand")):
            d = self._distance(a, hand)
            if d > self._r_out:
                s[k] = 1.0
            elif d < self._r_in:
                s[k] = 0.0
        right, left = s[1] > 0.5, s[2] > 0.5
        phase = Phase(int(s[0]))
        target = {Phase.kLocomotion: Phase.kManipulation if right else None,
                  Phase.kManipulation: Phase.kSwitchingBack if left else None,
                  Phase.kSwitchingBack: (Phase.kLocomotion if not (right or left)
                                         else Phase.kManipulation if right and not left else None)}[phase]
        if target is None:
            s[3] = 0.0
            return
        s[3] += 1.0
        needed = self._n_resume if (phase is Phase.kSwitchingBack and target is Phase.kManipulation) else self._n
        if s[3] >= needed:
            s[0] = float(target)
            s[3] = 0.0
            s[4] += 1.0

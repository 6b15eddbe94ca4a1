"""The gesture mode switch of Section IV."""

from dataclasses import dataclass
import enum
import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from moca_drake.human.body_model import INDEX, NUM_SEGMENTS
from moca_drake.human.human_signal import POSE_SIZE, frame_valid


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
    # A transition needs its condition on this many consecutive valid frames (0.25 s at 80 Hz) ...
    debounce_frames: int = 20
    # ... except resuming Manipulation from kSwitchingBack (left arm lowered, right still up), which
    # needs 0.75 s: lowering both arms together, the left hand often gets inside first ...
    resume_frames: int = 60
    # ... and entering Manipulation, the gesture that hands the arm to the operator: the right hand
    # raised outside the cylinder and held there, within hold_radius (m, relative to T8) of where
    # the hold began, for hold_frames (0.5 s at 80 Hz). A hand that swings out while walking stays
    # outside for at most 0.28 s and moves on (a real capture of a brisk walk, docs/design.md).
    hold_frames: int = 40
    hold_radius: float = 0.15


class ModeSwitch(LeafSystem):
    """Locomotion ↔ Manipulation from arm gestures (Section IV, Fig. 3).

    Arms at the sides: Locomotion. The right hand outside the cylinder around the body, the left
    inside it: Manipulation (both hands outside, a T-pose or both arms raised, does not enter).
    To go back, the operator raises the left arm too (kSwitchingBack: the motion planner holds the
    target), then lowers both arms: Locomotion. Lowering the right arm alone keeps Manipulation (the
    robot arm is still being teleoperated); lowering the left alone from kSwitchingBack resumes
    Manipulation (after ``resume_frames``, longer than the others, since both arms coming down
    together often bring the left hand inside first). Each hand's inside/outside flag has
    hysteresis; each transition is debounced over consecutive valid frames, and entering
    Manipulation needs the raised hand held still beyond the outer radius (within ``hold_radius``
    for ``hold_frames``): an arm swinging while the operator walks does not switch, nor does a hand
    that came to rest in the hysteresis band after a swing. An invalid frame (NaN, Inf, a degenerate
    quaternion: what the pose gate passes for a rejected frame) holds the phase and restarts every
    debounce and hold.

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

    def __init__(self, config: ModeSwitchConfig | None = None, offset: float = 0.0):
        super().__init__()
        self._config = c = config or ModeSwitchConfig()
        self._r_out, self._r_in = c.radius + c.hysteresis, c.radius - c.hysteresis
        self._n = int(c.debounce_frames)
        self._n_resume = int(c.resume_frames)
        self._n_hold = int(c.hold_frames)
        self._hold_radius = float(c.hold_radius)
        if not (self._n >= 1 and self._n_resume >= 1 and self._n_hold >= 1 and self._hold_radius > 0.0
                and 0.0 <= c.hysteresis < c.radius):
            raise ValueError(f"ModeSwitchConfig: frame counts and hold radius must be positive and the hysteresis "
                             f"below the radius, got {c}.")
        self._poses = self.DeclareVectorInputPort("segment_poses", POSE_SIZE)
        # State: phase, right outside, left outside, debounce counter, switches so far, the hold's
        # anchor (the right hand relative to T8 where the hold began, 3).
        self._state = self.DeclareDiscreteState(8)
        self.DeclarePeriodicDiscreteUpdateEvent(c.period, float(offset), self._update)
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
        x = self._poses.Eval(context)
        if not frame_valid(np.ascontiguousarray(x, dtype=float)):
            s[3] = 0.0  # a "consecutive" run of frames is broken by an invalid one
            return
        a = x.reshape(NUM_SEGMENTS, 7)
        for k, hand in ((1, "RightHand"), (2, "LeftHand")):
            d = self._distance(a, hand)
            if d > self._r_out:
                s[k] = 1.0
            elif d < self._r_in:
                s[k] = 0.0
        right, left = s[1] > 0.5, s[2] > 0.5
        phase = Phase(int(s[0]))
        # The hold needs the right hand beyond the outer radius on every frame (a hand that came to
        # rest inside the hysteresis band after a swing keeps its flag but is not a raised arm) and
        # the left hand inside the cylinder (Sec. IV: the right arm raised, the left at the side;
        # both hands out, a T-pose or both arms up, is no gesture of the paper's).
        raised = self._distance(a, "RightHand") > self._r_out and not left
        target = {Phase.kLocomotion: Phase.kManipulation if raised else None,
                  Phase.kManipulation: Phase.kSwitchingBack if left else None,
                  Phase.kSwitchingBack: (Phase.kLocomotion if not (right or left)
                                         else Phase.kManipulation if right and not left else None)}[phase]
        if target is None:
            s[3] = 0.0
            return
        needed = self._n
        if phase is Phase.kLocomotion:
            # The hold: restarted wherever the hand leaves the ball around where it began.
            p_TH = a[INDEX["RightHand"], :3] - a[INDEX["T8"], :3]
            if s[3] == 0.0 or np.linalg.norm(p_TH - s[5:8]) > self._hold_radius:
                s[5:8] = p_TH
                s[3] = 0.0
            needed = self._n_hold
        elif phase is Phase.kSwitchingBack and target is Phase.kManipulation:
            needed = self._n_resume
        s[3] += 1.0
        if s[3] >= needed:
            s[0] = float(target)
            s[3] = 0.0
            s[4] += 1.0

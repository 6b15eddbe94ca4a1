"""The Pisa/IIT SoftHand's single-synergy motor interface."""

import math

from numba import njit
import numpy as np
from pydrake.systems.framework import LeafSystem


@njit(cache=True)
def _ramp(sigma, q_open, q_closed, max_step, h, target, desired):
    """One sample: a finite σ (clamped to [0, 1]) sets the target angle (target, 1); the desired
    state (desired, 2: angle and rate) moves towards it by at most max_step."""
    if math.isfinite(sigma):
        target[0] = q_open + (q_closed - q_open) * min(max(sigma, 0.0), 1.0)
    step = min(max(target[0] - desired[0], -max_step), max_step)
    desired[0] += step
    desired[1] = step / h


class SoftHandDriver(LeafSystem):
    """Maps a closure command σ ∈ [0, 1] to the desired state of the hand's synergy joint.

    The SoftHand has one motor pulling one tendon: the first postural synergy. Here the synergy
    joint (which the thumb follows, moca_drake.plant.moca_plant.HandGains) is servoed to

        q_syn,d = q_open + σ (q_closed - q_open),    q̇_syn,d = 0,

    with σ clamped to [0, 1], reached at most at ``speed`` (rad/s): the desired angle ramps towards
    the commanded one and q̇_syn,d is the ramp's rate, as the hand's one motor winds its tendon
    (at the default 2 rad/s a full closure takes 0.68 s, of the order of the real hand's closing
    time, about a second: UNCONFIRMED). A target stepped at once would snap the fingers shut in
    about 20 ms at the servo's effort limit, and the reaction on the wrist reached 11 N m, 92% of
    joint 6's limit, under the impedance controller. AddMocaPlant sets q_open and q_closed a small
    margin inside the synergy joint's limits (the servo holds the open hand against gravity, off
    its stop).

    The command is sampled every ``period`` seconds; a NaN or Inf sample is ignored (the last
    finite command is kept), so bad input neither opens a closed hand nor closes an open one. At
    initialization the first command is taken at once (the scenarios start with the hand open; a
    test that starts with it closed commands it closed).

    .. pydrake_system::

        name: SoftHandDriver
        input_ports:
        - closure_commanded
        output_ports:
        - hand_desired_state
    """

    def __init__(self, closed_position: float, open_position: float = 0.0, period: float = 0.005,
                 speed: float = 2.0):
        super().__init__()
        if not closed_position > open_position:
            raise ValueError(
                f"SoftHandDriver: closed_position ({closed_position}) must exceed open_position ({open_position})."
            )
        if not (math.isfinite(speed) and speed > 0.0):
            raise ValueError(f"SoftHandDriver: speed must be positive, got {speed}.")
        self._q_closed = float(closed_position)
        self._q_open = float(open_position)
        self._h = float(period)
        self._speed = float(speed)
        self._closure_port = self.DeclareVectorInputPort("closure_commanded", 1)
        # The desired state (q_syn,d, q̇_syn,d), the output as it is (a state output port, no Python
        # call per plant step), and the angle of the last finite command.
        self._desired_index = self.DeclareDiscreteState(np.array([self._q_open, 0.0]))
        self._target_index = self.DeclareDiscreteState(np.array([self._q_open]))
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self._desired_port = self.DeclareStateOutputPort("hand_desired_state", self._desired_index)

    @property
    def open_position(self) -> float:
        return self._q_open

    @property
    def closed_position(self) -> float:
        return self._q_closed

    def get_closure_commanded_input_port(self):
        return self._closure_port

    def get_hand_desired_state_output_port(self):
        return self._desired_port

    @property
    def speed(self) -> float:
        return self._speed

    def _initialize(self, context, discrete_state):
        """The first finite command is taken at once (a hand that starts closed is commanded closed)."""
        sigma = float(self._closure_port.Eval(context)[0]) if self._closure_port.HasValue(context) else math.nan
        if math.isfinite(sigma):
            target = self._q_open + (self._q_closed - self._q_open) * min(max(sigma, 0.0), 1.0)
            discrete_state.set_value(self._target_index, [target])
            discrete_state.set_value(self._desired_index, [target, 0.0])

    def _update(self, context, discrete_state):
        # Drake hands the update the current state to modify: stepped in place.
        _ramp(self._closure_port.Eval(context)[0], self._q_open, self._q_closed, self._speed * self._h, self._h,
              discrete_state.get_mutable_value(self._target_index),
              discrete_state.get_mutable_value(self._desired_index))

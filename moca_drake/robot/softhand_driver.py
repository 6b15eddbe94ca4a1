"""The Pisa/IIT SoftHand's single-synergy motor interface."""

import math

import numpy as np
from pydrake.systems.framework import LeafSystem


class SoftHandDriver(LeafSystem):
    """Maps a closure command σ ∈ [0, 1] to the desired state of the hand's synergy joint.

    The SoftHand has one motor pulling one tendon: the first postural synergy. Here the synergy
    joint (which the thumb follows, moca_drake.plant.HandGains) is servoed to

        q_syn,d = q_open + σ (q_closed - q_open),    q̇_syn,d = 0,

    with σ clamped to [0, 1]. AddMocaPlant sets q_open and q_closed a small margin inside the
    synergy joint's limits (the servo holds the open hand against gravity, off its stop).

    The command is sampled every ``period`` seconds into the driver's state; a NaN or Inf sample is
    ignored (the last finite command is kept), so bad input neither opens a closed hand nor closes
    an open one. The hand starts open.

    .. pydrake_system::

        name: SoftHandDriver
        input_ports:
        - closure_commanded
        output_ports:
        - hand_desired_state
    """

    def __init__(self, closed_position: float, open_position: float = 0.0, period: float = 0.005):
        super().__init__()
        if not closed_position > open_position:
            raise ValueError(
                f"SoftHandDriver: closed_position ({closed_position}) must exceed open_position ({open_position})."
            )
        self._q_closed = float(closed_position)
        self._q_open = float(open_position)
        self._closure_port = self.DeclareVectorInputPort("closure_commanded", 1)
        # The desired state (q_syn,d, 0) of the last finite closure: the output as it is (a state
        # output port, no Python call per plant step).
        self._desired_index = self.DeclareDiscreteState(np.array([self._q_open, 0.0]))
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

    def _update(self, context, discrete_state):
        sigma = float(self._closure_port.Eval(context)[0])
        if math.isfinite(sigma):
            sigma = min(max(sigma, 0.0), 1.0)
            discrete_state.set_value(self._desired_index, [self._q_open + (self._q_closed - self._q_open) * sigma, 0.0])

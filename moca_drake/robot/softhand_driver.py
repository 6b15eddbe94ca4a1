"""The Pisa/IIT SoftHand's single-synergy motor interface."""

import math

from pydrake.systems.framework import BasicVector, LeafSystem


class SoftHandDriver(LeafSystem):
    """Maps a closure command σ ∈ [0, 1] to the desired state of the hand's synergy joint.

    The SoftHand has one motor pulling one tendon: the first postural synergy. Here the synergy
    joint (whose finger joints follow it through coupler constraints) is PD-controlled to

        q_syn,d = q_open + σ (q_closed - q_open),    q̇_syn,d = 0,

    with σ clamped to [0, 1]. q_closed is the synergy joint's upper limit; q_open lies a little
    below its lower limit (0), so that an open hand rests on its open stop with a preload, as the
    real hand's elastic ligaments hold it open, and its fingers do not sag under gravity. A NaN or Inf command holds the hand where it is (the measured synergy
    position), so that bad input neither opens a closed hand nor closes an open one.

    .. pydrake_system::

        name: SoftHandDriver
        input_ports:
        - closure_commanded
        - hand_state_measured
        output_ports:
        - hand_desired_state

    ``hand_state_measured`` is the hand model instance's state; the synergy joint's position and
    velocity are at ``synergy_position_index`` and ``synergy_position_index + num_positions``.
    """

    def __init__(
        self,
        closed_position: float,
        hand_num_positions: int,
        synergy_position_index: int = 0,
        open_position: float = -0.05,
    ):
        super().__init__()
        if not closed_position > open_position:
            raise ValueError(
                f"SoftHandDriver: closed_position ({closed_position}) must exceed open_position ({open_position})."
            )
        self._q_closed = float(closed_position)
        self._q_open = float(open_position)
        self._i_q = int(synergy_position_index)
        self._closure_port = self.DeclareVectorInputPort("closure_commanded", 1)
        self._state_port = self.DeclareVectorInputPort("hand_state_measured", 2 * hand_num_positions)
        self._desired_port = self.DeclareVectorOutputPort("hand_desired_state", 2, self._calc_desired)

    def get_closure_commanded_input_port(self):
        return self._closure_port

    def get_hand_state_measured_input_port(self):
        return self._state_port

    def get_hand_desired_state_output_port(self):
        return self._desired_port

    def _calc_desired(self, context, output: BasicVector):
        sigma = float(self._closure_port.Eval(context)[0])
        if math.isfinite(sigma):
            q_d = self._q_open + (self._q_closed - self._q_open) * min(max(sigma, 0.0), 1.0)
        else:
            q_d = float(self._state_port.Eval(context)[self._i_q])
        output.SetAtIndex(0, q_d)
        output.SetAtIndex(1, 0.0)

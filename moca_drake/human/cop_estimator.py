"""The whole-body CoP estimator of the Locomotion mode (Section III-A)."""

from pydrake.systems.framework import LeafSystem

from moca_drake.human.body_model import BodyModel, FootPoints
from moca_drake.human.human_signal import POSE_SIZE, unpack_poses
from moca_drake.human.sesc import SescModel
from moca_drake.human.support_polygon import DeadZoneMeasure, MakeDeadZone


class CopEstimator(LeafSystem):
    """CoP from motion capture through the SESC, and its displacement out of the dead-zone.

    Every frame: c = r_0 + Σ R_i d_i (SESC, sesc.py), the CoP its ground projection (x, y); the
    support polygon is the convex hull of the heels and toe tips (from the segment poses and the
    body model's contact points) and the dead-zone that polygon scaled to ``dead_zone_fraction`` of
    its area (or size); ΔCP = 0 inside the dead-zone, else the vector from its closest point to the
    CoP, expressed in the stance frame (x along the feet's mean heel-to-toe direction, y to the
    left), the frame the virtual torques map onto the robot's base frame. A frame that is not finite
    or has a degenerate quaternion gives ΔCP = 0 and ``fault`` = 1.

    .. pydrake_system::

        name: CopEstimator
        input_ports:
        - segment_poses
        output_ports:
        - cop_estimated
        - com_estimated
        - cop_displacement
        - fault
    """

    def __init__(self, sesc: SescModel, body: BodyModel, period: float = 1.0 / 80.0,
                 dead_zone_fraction: float = 0.5, dead_zone_measure: DeadZoneMeasure = DeadZoneMeasure.kArea):
        super().__init__()
        self._sesc, self._body = sesc, body
        self._fraction, self._measure = float(dead_zone_fraction), dead_zone_measure
        self._poses = self.DeclareVectorInputPort("segment_poses", POSE_SIZE)
        # State: CoP (2), CoM (3), ΔCP (2), fault (1).
        self._state = self.DeclareDiscreteState(8)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        ticket = {self.discrete_state_ticket(self._state)}
        for name, sl in (("cop_estimated", slice(0, 2)), ("com_estimated", slice(2, 5)),
                         ("cop_displacement", slice(5, 7)), ("fault", slice(7, 8))):
            self.DeclareVectorOutputPort(name, sl.stop - sl.start,
                                         lambda c, o, sl=sl: o.SetFromVector(c.get_discrete_state(self._state).value()[sl]),
                                         ticket)

    def get_segment_poses_input_port(self):
        return self._poses

    def _update(self, context, discrete_state):
        out = discrete_state.get_mutable_value(self._state)
        unpacked = unpack_poses(self._poses.Eval(context))
        if unpacked is None:
            out[5:7] = 0.0
            out[7] = 1.0
            return
        p, R = unpacked
        com = self._sesc.com(p[0], R)
        try:
            zone = MakeDeadZone(FootPoints(self._body, p, R), self._fraction, self._measure)
        except ValueError:
            out[5:7] = 0.0
            out[7] = 1.0
            return
        out[0:2] = com[:2]
        out[2:5] = com
        out[5:7] = zone.to_stance(zone.displacement(com[:2]))
        out[7] = 0.0

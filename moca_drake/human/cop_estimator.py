"""The whole-body CoP estimator of the Locomotion mode (Section III-A)."""

import math

from numba import njit
import numpy as np
from pydrake.systems.framework import LeafSystem

from moca_drake.human.body_model import INDEX, NUM_SEGMENTS, BodyModel
from moca_drake.human.human_signal import POSE_SIZE, _unpack
from moca_drake.human.sesc import SescModel
from moca_drake.human.support_polygon import DeadZoneMeasure, dead_zone_displacement

# Foot contact points: (segment, 0 heel in the Foot frame / 1 toe tip in the Toe frame), in the
# order of FootPoints (right heel, right toe tip, left heel, left toe tip).
_FEET = np.array([INDEX["RightFoot"], INDEX["RightToe"], INDEX["LeftFoot"], INDEX["LeftToe"]])

#: Which feet bear weight: a foot is lifted once its lowest contact point (heel or toe tip) is
#: FOOT_LIFT_M above the lowest of both feet's, and bears weight again below FOOT_LAND_M (the
#: hysteresis keeps a heel that rises a little in a lean, or a camera's jitter of 1-2 cm, from
#: toggling it). A walker's swing foot clears the floor by 1-2 cm at mid-swing but its heel rises
#: 0.1-0.2 m after toe-off (Winter, "Biomechanics and Motor Control of Human Movement"); a foot
#: raised to stand on the other is higher still.
FOOT_LIFT_M = 0.05
FOOT_LAND_M = 0.025
#: Stepping is not leaning: the lean command (ΔCP) is given only once both feet have borne weight
#: for STANCE_SETTLE_S. A walker's double support lasts 0.1-0.2 s of each step (about 10 % of the
#: gait cycle each, Winter), so a person walking, stepping or balancing on one leg commands
#: nothing; one who stops and stands leans again half a second later.
STANCE_SETTLE_S = 0.5
#: ... standing still: a heel moved by more than STEP_M relative to the other restarts the
#: settling, so a step is caught whether or not the lifted foot's height shows it (a camera's
#: legs, whose depth is uncertain). A short shuffle step moves a foot by 0.15 m or more; the
#: estimate of planted feet moves by up to 4.8 cm (the CMU capture of tests/data, 99th
#: percentile) and 9.4 cm in MediaPipe's view of deep squats (the squat clip).
STEP_M = 0.08


@njit(cache=True)
def _estimate(x, d, heel, toe_tip, feet, scale, lift, land, settle, step, contact, out) -> bool:
    """One frame of CopEstimator in one compiled call: the poses unpacked (unpack_poses), the
    SESC CoM c = r_0 + Σ R_i d_i (SescModel.com), the foot points (FootPoints), which feet bear
    weight (``contact`` (5: right, left, the frames both have stood still since, and the heels'
    offset then), updated in place with the FOOT_LIFT_M / FOOT_LAND_M hysteresis), and ΔCP in
    the stance frame of the two feet's support polygon (dead_zone_displacement); ΔCP = 0 unless
    both feet have borne weight, neither moving by more than ``step`` relative to the other, for
    ``settle`` frames (stepping is not leaning); the CoP is the CoM's ground projection, or on
    both feet its closest point of their support polygon; out[:7] = (CoP, CoM, ΔCP). False for a bad
    frame (not finite, a degenerate quaternion, feet that span no polygon), ``out`` and
    ``contact`` then untouched."""
    a = x.reshape(NUM_SEGMENTS, 7)
    R = np.empty((NUM_SEGMENTS, 3, 3))
    if not _unpack(a, R):
        return False
    com = np.empty(3)
    for j in range(3):
        c = a[0, j]
        for i in range(NUM_SEGMENTS):
            c += R[i, j, 0] * d[i, 0] + R[i, j, 1] * d[i, 1] + R[i, j, 2] * d[i, 2]
        com[j] = c
    pts = np.empty((4, 3))
    for k in range(4):
        i = feet[k]
        r = heel if k % 2 == 0 else toe_tip
        for j in range(3):
            pts[k, j] = a[i, j] + R[i, j, 0] * r[0] + R[i, j, 1] * r[1] + R[i, j, 2] * r[2]
    if not math.isfinite(pts.ravel().dot(pts.ravel())):
        return False
    ground = min(pts[0, 2], pts[1, 2], pts[2, 2], pts[3, 2])
    bearing = np.empty(2)
    for f in range(2):
        clearance = min(pts[2 * f, 2], pts[2 * f + 1, 2]) - ground
        bearing[f] = contact[f]
        if contact[f] > 0.5 and clearance > lift:
            bearing[f] = 0.0
        elif contact[f] < 0.5 and clearance < land:
            bearing[f] = 1.0
    if bearing[0] < 0.5 and bearing[1] < 0.5:  # the lowest foot touches the floor by definition
        bearing[0 if min(pts[0, 2], pts[1, 2]) <= min(pts[2, 2], pts[3, 2]) else 1] = 1.0
    double = bearing[0] > 0.5 and bearing[1] > 0.5
    displacement = np.zeros(2)
    cop = com[:2].copy()
    if double:
        polygon = np.empty((4, 2))
        for k in range(4):
            polygon[k, 0], polygon[k, 1] = pts[k, 0], pts[k, 1]
        # The CoP cannot leave the support polygon (the floor pushes only where the feet are): an
        # estimate beyond it is the estimate's error, taken back to the polygon's closest point.
        outside = np.empty(2)
        if not dead_zone_displacement(polygon, 1.0, cop, outside):
            return False
        fx = (polygon[1, 0] - polygon[0, 0]) + (polygon[3, 0] - polygon[2, 0])
        fy = (polygon[1, 1] - polygon[0, 1]) + (polygon[3, 1] - polygon[2, 1])
        norm = math.sqrt(fx * fx + fy * fy)
        fx, fy = fx / norm, fy / norm
        cop[0] -= fx * outside[0] - fy * outside[1]
        cop[1] -= fy * outside[0] + fx * outside[1]
        if not dead_zone_displacement(polygon, scale, cop, displacement):
            return False
    ox, oy = pts[0, 0] - pts[2, 0], pts[0, 1] - pts[2, 1]  # right heel from left heel
    if not math.isfinite(contact[3]):  # the first frame: the offset to hold from now on
        contact[3], contact[4] = ox, oy
    still = (ox - contact[3]) ** 2 + (oy - contact[4]) ** 2 <= step * step
    contact[0], contact[1] = bearing[0], bearing[1]
    if double and still:
        contact[2] = min(contact[2] + 1.0, settle)
    else:
        contact[2] = 0.0
        contact[3], contact[4] = ox, oy
    if contact[2] < settle:
        displacement[0] = displacement[1] = 0.0
    out[0], out[1] = cop[0], cop[1]
    out[2], out[3], out[4] = com[0], com[1], com[2]
    out[5], out[6] = displacement[0], displacement[1]
    return True


#: The dead-zone's share of the support polygon's area (moca_drake.human.support_polygon).
DEFAULT_DEAD_ZONE_FRACTION = 0.5


class CopEstimator(LeafSystem):
    """CoP from motion capture through the SESC, and its displacement out of the dead-zone.

    Every frame (one compiled call, _estimate; the numpy functions it matches are SescModel.com,
    FootPoints and MakeDeadZone): c = r_0 + Σ R_i d_i (SESC, sesc.py), the CoP its ground
    projection (x, y), taken to the support polygon's closest point if beyond it (the floor's
    reaction acts only under the feet: a CoM projected outside them is no static stance, but an
    error of the estimate, as a camera's depth gives; the operator's own lean stays inside); the
    support polygon is the convex hull of the heels and toe tips (from the segment poses and the
    body model's contact points) and the dead-zone that polygon scaled to ``dead_zone_fraction`` of
    its area (or size); ΔCP = 0 inside the dead-zone, else the vector from its closest point to the
    CoP, expressed in the stance frame (x along the feet's mean heel-to-toe direction, y to the
    left), the frame the virtual torques map onto the robot's base frame. The lean is the
    paper's, made standing on both feet: a foot whose lowest point is FOOT_LIFT_M above the other
    foot's is lifted (back on the floor below FOOT_LAND_M), and on one foot the support polygon
    is that foot's alone, inside which a balancing person's CoP stays; a heel that moves by more
    than STEP_M relative to the other is a step. ΔCP is 0 until both feet have borne weight,
    standing still, for STANCE_SETTLE_S (from the start too): a person stepping, walking or
    balancing on one leg, whose CoP the static SESC does not give, commands nothing. A frame that
    is not finite or has a degenerate quaternion gives ΔCP = 0 and ``fault`` = 1.

    .. pydrake_system::

        name: CopEstimator
        input_ports:
        - segment_poses
        - frame_time (optional)
        output_ports:
        - cop_estimated
        - com_estimated
        - cop_displacement
        - fault
        - feet_in_contact
        - frame_time

    ``feet_in_contact`` is (right, left), 1 where the foot bears weight. ``frame_time`` is the
    time stamp (``frame_time`` in, the pose gate's) of the frame of the last estimate, NaN without.
    """

    def __init__(self, sesc: SescModel, body: BodyModel, period: float = 1.0 / 80.0,
                 dead_zone_fraction: float = DEFAULT_DEAD_ZONE_FRACTION,
                 dead_zone_measure: DeadZoneMeasure = DeadZoneMeasure.kArea, offset: float = 0.0):
        super().__init__()
        self._sesc, self._body = sesc, body
        self._fraction, self._measure = float(dead_zone_fraction), dead_zone_measure
        if not 0.0 < self._fraction <= 1.0:
            raise ValueError(f"CopEstimator: the dead-zone fraction must be in (0, 1], got {dead_zone_fraction}.")
        # The dead-zone's scale about the support polygon's centroid (MakeDeadZone).
        self._scale = math.sqrt(self._fraction) if dead_zone_measure is DeadZoneMeasure.kArea else self._fraction
        self._d = np.ascontiguousarray(sesc.d, dtype=float)
        self._heel = np.asarray(body.heel, float)
        self._toe_tip = np.asarray(body.toe_tip, float)
        self._poses = self.DeclareVectorInputPort("segment_poses", POSE_SIZE)
        self._settle = float(max(1, round(STANCE_SETTLE_S / period)))
        # State: CoP (2), CoM (3), ΔCP (2), fault (1), feet bearing weight (2: both at the start),
        # the frames both have stood still since (none at the start: a person is seen standing
        # still before a lean counts) and the heels' offset then (NaN: the first frame sets it).
        self._state = self.DeclareDiscreteState(np.array([0.0] * 8 + [1.0, 1.0, 0.0, np.nan, np.nan]))
        # The time stamp of the frame the estimate is from (optional input ``frame_time``, the
        # pose gate's: NaN without it), for the virtual torques' rate: a recording or a stream can
        # bring a newer frame before they update (moca_drake.human.human_side.STAGE_OFFSET).
        self._frame_time = self.DeclareVectorInputPort("frame_time", 1)
        self._stamp = self.DeclareDiscreteState(np.array([np.nan]))
        self.DeclarePeriodicDiscreteUpdateEvent(period, float(offset), self._update)
        self.DeclareVectorOutputPort("frame_time", 1, lambda c, o: o.SetFromVector(c.get_discrete_state(self._stamp).value()),
                                     {self.discrete_state_ticket(self._stamp)})
        ticket = {self.discrete_state_ticket(self._state)}
        for name, sl in (("cop_estimated", slice(0, 2)), ("com_estimated", slice(2, 5)),
                         ("cop_displacement", slice(5, 7)), ("fault", slice(7, 8)),
                         ("feet_in_contact", slice(8, 10))):
            self.DeclareVectorOutputPort(name, sl.stop - sl.start,
                                         lambda c, o, sl=sl: o.SetFromVector(c.get_discrete_state(self._state).value()[sl]),
                                         ticket)

    def get_segment_poses_input_port(self):
        return self._poses

    def get_frame_time_input_port(self):
        return self._frame_time

    @property
    def dead_zone_fraction(self) -> float:
        return self._fraction

    def _update(self, context, discrete_state):
        if self._frame_time.HasValue(context):
            discrete_state.get_mutable_value(self._stamp)[0] = self._frame_time.Eval(context)[0]
        out = discrete_state.get_mutable_value(self._state)
        x = np.ascontiguousarray(self._poses.Eval(context), dtype=float)
        if _estimate(x, self._d, self._heel, self._toe_tip, _FEET, self._scale, FOOT_LIFT_M,
                     FOOT_LAND_M, self._settle, STEP_M, out[8:13], out):
            out[7] = 0.0
        else:
            out[5:7] = 0.0
            out[7] = 1.0

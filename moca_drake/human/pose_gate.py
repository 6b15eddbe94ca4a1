"""The plausibility gate on the operator's poses: finite garbage is as bad as NaN."""

from dataclasses import dataclass
import math

from numba import njit
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem, ValueProducer

from moca_drake.human.body_model import NUM_SEGMENTS, PARENT_INDEX, SEGMENTS, BodyModel
from moca_drake.human.human_signal import POSE_SIZE, frame_valid

# Segments below the pelvis: an upper-body suit configuration does not measure them.
_LEG_SEGMENTS = np.array([i for i, name in enumerate(SEGMENTS) if "Leg" in name or "Foot" in name or "Toe" in name])


@dataclass
class PoseGateConfig:
    """What a frame of the operator's poses must satisfy to be used."""

    # Each segment's distance to its parent's origin (the MVN model's rigid segments) may differ
    # from the calibrated body's by at most max(relative x length, absolute) (1, m): MVN's own body
    # model keeps its lengths fixed, and a stream from a subject the default body does not fit
    # (1.60 or 1.90 m against 1.75 m) stays within the relative bound.
    length_tolerance_relative: float = 0.3
    length_tolerance_absolute: float = 0.03
    # No segment origin moves faster than this between accepted frames (m/s): a person's hand peaks
    # at about 5-7 m/s in a throw, a foot at 7-8 m/s in a kick. The time between two frames is
    # their own time stamps' difference (the ``frame_time`` input: MVN's time code, the MVNX
    # frame's time), not the gate's tick, so a 60, 120 or 240 Hz capture sampled at 80 Hz (zero,
    # one or several frames per tick) is judged at the speed the person moved.
    max_segment_speed: float = 10.0
    # Every position inside this box of the motion-capture world (m): |x|, |y| within the half
    # size, z within the range.
    workspace_half_size: float = 100.0
    workspace_z: tuple[float, float] = (-2.0, 4.0)
    # After this many consecutive frames that fail only the speed check against the last accepted
    # frame but agree with each other, they are accepted (the capture's origin was reset, or the
    # operator moved during a stall): the gate does not reject a real stream for ever.
    reanchor_frames: int = 10


# Verdicts; _NO_FRAME: every entry NaN, what a source gives when it has no frame (a stalled
# stream, an ended recording): invalid, as any bad frame, but not counted as a rejected one.
_OK, _BAD_VALUES, _BAD_LENGTHS, _BAD_SPEED, _BAD_WORKSPACE, _NO_FRAME = range(6)
# State layout: the reference frame's positions (69), its time, whether there is one; the candidate
# frame's positions (69), its time, the candidates' run; the counts per verdict (4); the gate's
# clock (the tick's time) at the reference and at the candidate.
_REF, _REF_T, _HAS_REF = 0, 69, 70
_CAND, _CAND_T, _RUN = 71, 140, 141
_COUNTS = 142
_REF_TICK, _CAND_TICK = 146, 147
_STATE_SIZE = 148


@njit(cache=True)
def _elapsed(t, t_ref, tick, tick_ref) -> float:
    """The time between a frame and a reference: their time stamps' difference; where the stamps
    do not advance (the same frame again, or a sender whose clock restarted or went backwards),
    the gate's own clock between the two ticks."""
    dt = t - t_ref
    if dt > 0.0:
        return dt
    return tick - tick_ref


@njit(cache=True)
def _speed_ok(a, positions, dt, max_speed) -> bool:
    if dt <= 0.0:
        dt = 1e-9
    limit2 = (max_speed * dt) ** 2
    for i in range(NUM_SEGMENTS):
        d2 = 0.0
        for k in range(3):
            d = a[i, k] - positions[3 * i + k]
            d2 += d * d
        if d2 > limit2:
            return False
    return True


@njit(cache=True)
def _verdict(x, t, tick, s, parent, lengths, check, rel, absolute, max_speed, half_size, z_lo, z_hi) -> int:
    """The frame's verdict (_OK or the first check it fails) against the state s; ``t`` is the
    frame's time stamp, ``tick`` the gate's clock."""
    if not frame_valid(x):
        for v in x:
            if not math.isnan(v):
                return _BAD_VALUES
        return _NO_FRAME
    a = x.reshape(NUM_SEGMENTS, 7)
    for i in range(NUM_SEGMENTS):
        if check[i] and (abs(a[i, 0]) > half_size or abs(a[i, 1]) > half_size or not z_lo <= a[i, 2] <= z_hi):
            return _BAD_WORKSPACE
    for i in range(NUM_SEGMENTS):
        j = parent[i]
        if j < 0 or not check[i]:
            continue
        d = math.sqrt((a[i, 0] - a[j, 0]) ** 2 + (a[i, 1] - a[j, 1]) ** 2 + (a[i, 2] - a[j, 2]) ** 2)
        if abs(d - lengths[i]) > max(rel * lengths[i], absolute):
            return _BAD_LENGTHS
    if s[_HAS_REF] > 0.5 and not _speed_ok(a, s[_REF:_REF + 69], _elapsed(t, s[_REF_T], tick, s[_REF_TICK]),
                                           max_speed):
        return _BAD_SPEED
    return _OK


@njit(cache=True)
def _step(x, t, tick, s, verdict, max_speed, reanchor_frames):
    """The state after a frame with ``verdict``: the reference follows accepted frames; frames that
    fail only the speed check build a candidate run that is accepted after reanchor_frames."""
    a = x.reshape(NUM_SEGMENTS, 7)
    accept = verdict == _OK
    if verdict == _BAD_SPEED:
        s[_COUNTS + 2] += 1.0
        if s[_RUN] > 0.0 and _speed_ok(a, s[_CAND:_CAND + 69], _elapsed(t, s[_CAND_T], tick, s[_CAND_TICK]),
                                       max_speed):
            s[_RUN] += 1.0
        else:
            s[_RUN] = 1.0
        for i in range(NUM_SEGMENTS):
            for k in range(3):
                s[_CAND + 3 * i + k] = a[i, k]
        s[_CAND_T] = t
        s[_CAND_TICK] = tick
        if s[_RUN] >= reanchor_frames:
            accept = True
    elif verdict != _OK:
        if verdict != _NO_FRAME:
            s[_COUNTS + verdict - 1] += 1.0
        s[_RUN] = 0.0
    if accept:
        for i in range(NUM_SEGMENTS):
            for k in range(3):
                s[_REF + 3 * i + k] = a[i, k]
        s[_REF_T] = t
        s[_REF_TICK] = tick
        s[_HAS_REF] = 1.0
        if verdict == _OK:
            s[_RUN] = 0.0


class PoseGate(LeafSystem):
    """Passes the operator's poses on, or NaN for a frame no person produces.

    A frame is invalid, exactly as a NaN frame (every system downstream takes its safe path; the
    OperatorWatchdog stops the base), when an entry is not finite or a quaternion is degenerate, a
    position leaves the workspace, a segment's distance to its parent disagrees with the calibrated
    body (``body``'s joint offsets) beyond the tolerance, or a segment moved faster than
    ``max_segment_speed`` since the last accepted frame (see PoseGateConfig), the time between them
    taken from the frames' own time stamps (``frame_time``, s, optional: without it, or where the
    stamps do not advance, the gate's clock). Frames that fail only
    the speed check but agree with one another are accepted after ``reanchor_frames`` (a reset
    origin is a new place, not garbage for ever). ``check_legs=False`` leaves the leg segments out
    of the checks (an upper-body suit configuration, whose legs MVN fills with the pelvis).

    The output is computed from the input and the gate's memory at once (no delay); the periodic
    update at the capture rate advances the memory and counts the rejected frames.

    .. pydrake_system::

        name: PoseGate
        input_ports:
        - segment_poses_in
        - frame_time (optional)
        output_ports:
        - segment_poses
        - frame_time
        - gate_status

    ``frame_time``: the passed frame's time stamp (the gate's clock without a ``frame_time``
    input; NaN for a rejected frame), for the filters that differentiate the frames.
    ``gate_status``: frames rejected for bad values, lengths, speed and workspace so far (a frame
    that is NaN throughout, a source's "no frame", is invalid but not counted: the watchdog counts
    it, and a stalled stream or an ended recording is reported as such).
    """

    def __init__(self, body: BodyModel, config: PoseGateConfig | None = None, period: float = 1.0 / 80.0,
                 check_legs: bool = True, offset: float = 0.0):
        super().__init__()
        self._config = c = config or PoseGateConfig()
        if not (c.length_tolerance_relative > 0 and c.length_tolerance_absolute > 0 and c.max_segment_speed > 0
                and c.workspace_half_size > 0 and c.workspace_z[0] < c.workspace_z[1] and c.reanchor_frames >= 1):
            raise ValueError(f"PoseGateConfig: tolerances, speed and workspace must be positive, got {c}.")
        self._lengths = np.linalg.norm(np.asarray(body.offsets, float), axis=1)
        self._check = np.ones(NUM_SEGMENTS, dtype=np.bool_)
        if not check_legs:
            self._check[_LEG_SEGMENTS] = False
        self._args = (PARENT_INDEX, self._lengths, self._check, float(c.length_tolerance_relative),
                      float(c.length_tolerance_absolute), float(c.max_segment_speed), float(c.workspace_half_size),
                      float(c.workspace_z[0]), float(c.workspace_z[1]))
        self._nan = np.full(POSE_SIZE, np.nan)
        self._input = self.DeclareVectorInputPort("segment_poses_in", POSE_SIZE)
        self._time = self.DeclareVectorInputPort("frame_time", 1)
        self._state = self.DeclareDiscreteState(_STATE_SIZE)
        self.DeclarePeriodicDiscreteUpdateEvent(period, float(offset), self._update)
        # The frame's time stamp, the gate's clock and the verdict, once per tick for the outputs and
        # the update alike.
        self._judged = self.DeclareCacheEntry(
            "judged", ValueProducer(allocate=lambda: AbstractValue.Make((0.0, 0.0, _OK)), calc=self._judge),
            {self._input.ticket(), self._time.ticket(), self.discrete_state_ticket(self._state), self.time_ticket()})
        ticket = {self.cache_entry_ticket(self._judged.cache_index())}
        self.DeclareVectorOutputPort("segment_poses", POSE_SIZE, self._calc, ticket)
        self.DeclareVectorOutputPort("frame_time", 1, self._calc_frame_time, ticket)
        self.DeclareVectorOutputPort("gate_status", 4,
                                     lambda c, o: o.SetFromVector(c.get_discrete_state(self._state).value()[_COUNTS:_COUNTS + 4]),
                                     {self.discrete_state_ticket(self._state)})

    def get_segment_poses_input_port(self):
        return self._input

    def get_frame_time_input_port(self):
        return self._time

    def _judge(self, context, value):
        x = np.ascontiguousarray(self._input.Eval(context), dtype=float)
        tick = context.get_time()
        t = tick
        if self._time.HasValue(context):
            stamp = float(self._time.Eval(context)[0])
            if math.isfinite(stamp):
                t = stamp
        value.set_value((t, tick, _verdict(x, t, tick, context.get_discrete_state(self._state).value(), *self._args)))

    def _calc(self, context, output):
        verdict = self._judged.Eval(context)[2]
        output.SetFromVector(self._input.Eval(context) if verdict == _OK else self._nan)

    def _calc_frame_time(self, context, output):
        t, _, verdict = self._judged.Eval(context)
        output.SetAtIndex(0, t if verdict == _OK else math.nan)

    def _update(self, context, discrete_state):
        t, tick, verdict = self._judged.Eval(context)
        _step(np.ascontiguousarray(self._input.Eval(context), dtype=float), t, tick,
              discrete_state.get_mutable_value(self._state), verdict, float(self._config.max_segment_speed),
              float(self._config.reanchor_frames))

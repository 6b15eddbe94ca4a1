"""Whether the operator is there: the commanded stop on losing the operator."""

from dataclasses import dataclass
import math

from numba import njit
import numpy as np
from pydrake.systems.framework import LeafSystem

from moca_drake.human.human_signal import POSE_SIZE, frame_valid


@dataclass
class OperatorWatchdogConfig:
    # Capture period (s): the watchdog looks at every frame of the human-frame signal.
    period: float = 1.0 / 80.0
    # Consecutive valid frames after which a lost operator counts as back (37.5 ms at 80 Hz): the
    # loop resumes on a fresh stream, not on one good frame between bad ones.
    resume_frames: int = 3


# Layout of the status state: the loop stopped (1), invalid frames seen, losses, the current run of
# valid frames, the time of the last loss (s, NaN before the first).
_LOST, _INVALID, _LOSSES, _RUN, _LOSS_TIME = range(5)


@njit(cache=True)
def _watch(x, t, resume_frames, s, lost):
    if frame_valid(x):
        s[_RUN] += 1.0
        if lost[0] > 0.5 and s[_RUN] >= resume_frames:
            lost[0] = 0.0
    else:
        s[_INVALID] += 1.0
        s[_RUN] = 0.0
        if lost[0] < 0.5:
            lost[0] = 1.0
            s[_LOSSES] += 1.0
            s[_LOSS_TIME] = t
    s[_LOST] = lost[0]


class OperatorWatchdog(LeafSystem):
    """Watches the human-frame signal and says when the operator is lost.

    Every capture frame: a frame that is not valid (an entry NaN or Inf, a degenerate quaternion:
    what a stalled stream, an ended recording or a broken source gives) marks the operator lost at
    once; after ``resume_frames`` consecutive valid frames the operator is back. The loop starts
    with the operator lost (no frame has been seen yet). ``operator_lost`` goes to the admittance's
    ``stop`` input (moca_drake.robot.robot_side.AddRobotSide): while it is set the base's
    desired velocity ramps to zero (AdmittanceConfig.stop_deceleration) and stays there, whatever
    the lean or the whole-body controller asks; the arm holds its pose, since the motion planner
    holds its target and the tele-impedance its stiffness on an invalid frame.

    .. pydrake_system::

        name: OperatorWatchdog
        input_ports:
        - segment_poses
        - loop_behind (optional)
        output_ports:
        - operator_lost
        - watchdog_status

    ``watchdog_status`` is (lost, invalid frames, losses, current run of valid frames, time of the
    last loss in s, NaN before the first).

    ``loop_behind`` (1, optional: unconnected or unset is 0): set by a loop paced to a live
    operator when it has fallen behind the wall clock (moca_drake.app.scenarios.LIVE_LAG_STOP_S):
    the frames it reads are then older than the person's motion, so while it is set each frame
    counts as invalid, as a stalled stream's: the base ramps to rest and the arm holds.
    """

    def __init__(self, config: OperatorWatchdogConfig | None = None, offset: float = 0.0):
        super().__init__()
        self._config = config = config or OperatorWatchdogConfig()
        if not (config.period > 0.0 and config.resume_frames >= 1):
            raise ValueError("OperatorWatchdogConfig: period must be positive and resume_frames at least 1.")
        self._resume = float(config.resume_frames)
        self._poses = self.DeclareVectorInputPort("segment_poses", POSE_SIZE)
        self._behind = self.DeclareVectorInputPort("loop_behind", 1)
        self._nobody = np.full(POSE_SIZE, np.nan)
        self._lost_index = self.DeclareDiscreteState(np.ones(1))
        initial = np.zeros(5)
        initial[_LOST], initial[_LOSS_TIME] = 1.0, math.nan
        self._status_index = self.DeclareDiscreteState(initial)
        self.DeclarePeriodicDiscreteUpdateEvent(config.period, float(offset), self._update)
        self.DeclareStateOutputPort("operator_lost", self._lost_index)
        self.DeclareStateOutputPort("watchdog_status", self._status_index)

    def get_segment_poses_input_port(self):
        return self._poses

    def get_loop_behind_input_port(self):
        return self._behind

    def _update(self, context, discrete_state):
        behind = self._behind.HasValue(context) and self._behind.Eval(context)[0] > 0.5
        x = self._nobody if behind else np.ascontiguousarray(self._poses.Eval(context), dtype=float)
        _watch(x, context.get_time(), self._resume,
               discrete_state.get_mutable_value(self._status_index),
               discrete_state.get_mutable_value(self._lost_index))

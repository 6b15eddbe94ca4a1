"""Playback of a recorded operator (MVNX motion capture, optionally CSV EMG) in simulated time."""

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from scipy.spatial.transform import Rotation

from moca_drake.devices.emg_csv import EmgRecording
from moca_drake.human.human_signal import POSE_SIZE, pack_poses
from moca_drake.devices.mvnx import MvnxRecording, frame_time_checks, mvnx_foot_contacts_to_signal, to_model_orientations


class RecordedOperator(LeafSystem):
    """Plays an MvnxRecording (and an EmgRecording) back as the human-frame signal.

    At simulated time t the output is the last recorded frame at or before t0 + t (t0: the first
    frame), with the arm segments' orientations converted to this project's segment frames. One
    frame period after the last frame the operator is gone: the poses and foot contacts are NaN
    (what the OperatorWatchdog reads as a lost operator: the base is stopped), unless ``loop``,
    when the recording starts over. ``emg`` holds the raw samples recorded in (t - period, t].

    .. pydrake_system::

        name: RecordedOperator
        output_ports:
        - segment_poses
        - foot_contacts
        - emg
        - frame_time

    ``frame_time`` is the shown frame's own time in the recording (s from its first frame; NaN
    once the recording has ended), what the pose gate judges speeds by.
    """

    def __init__(self, motion: MvnxRecording, emg: EmgRecording | None = None, period: float | None = None,
                 loop: bool = False):
        super().__init__()
        frame_time_checks(motion)
        self._t = motion.times_s - motion.times_s[0]
        R = Rotation.from_quat(motion.orientations.reshape(-1, 4), scalar_first=True).as_matrix()
        R = to_model_orientations(R.reshape(motion.num_frames, -1, 3, 3))
        q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat(scalar_first=True).reshape(motion.num_frames, -1, 4)
        self._poses = np.array([pack_poses(motion.positions[k], q[k]) for k in range(motion.num_frames)])
        self._contacts = (mvnx_foot_contacts_to_signal(motion.foot_contacts) if motion.foot_contacts is not None
                          else np.full((motion.num_frames, 4), np.nan))
        self._emg = emg
        self._tracks_legs = motion.tracks_legs
        self._configuration = motion.configuration
        self._path = motion.path
        self._period = float(period or 1.0 / motion.frame_rate)
        self._duration = float(self._t[-1])
        self._loop = bool(loop)
        self._gone_poses = np.full(POSE_SIZE, np.nan)
        self._gone_contacts = np.full(4, np.nan)
        self._frame_period = float(self._t[1] - self._t[0]) if motion.num_frames > 1 else 1.0 / motion.frame_rate
        self.DeclareVectorOutputPort(
            "segment_poses", POSE_SIZE,
            lambda c, o: o.SetFromVector(self._gone_poses if self._ended(c) else self._poses[self._k(c)]))
        self.DeclareVectorOutputPort(
            "foot_contacts", 4,
            lambda c, o: o.SetFromVector(self._gone_contacts if self._ended(c) else self._contacts[self._k(c)]))
        self.DeclareAbstractOutputPort("emg", lambda: AbstractValue.Make(np.zeros((0, 2))), self._calc_emg)
        self.DeclareVectorOutputPort("frame_time", 1, self._calc_frame_time, {self.time_ticket()})

    @property
    def duration(self) -> float:
        return self._duration

    @property
    def frame_period(self) -> float:
        """The recording's first frame interval (s): the operator is gone this long after the last frame."""
        return self._frame_period

    @property
    def tracks_legs(self) -> bool:
        """Whether the recording measured the legs (MvnxRecording.tracks_legs)."""
        return self._tracks_legs

    @property
    def configuration(self) -> str:
        return self._configuration

    @property
    def source_path(self) -> str:
        return self._path

    def _time(self, context) -> float:
        t = context.get_time()
        if self._loop and self._duration > 0:
            t = t % (self._duration + self._period)
        return t

    def _ended(self, context) -> bool:
        """Past the last frame by more than a frame period, and not looping."""
        return not self._loop and context.get_time() > self._duration + self._frame_period + 1e-9

    def _k(self, context) -> int:
        return max(int(np.searchsorted(self._t, self._time(context) + 1e-9, side="right")) - 1, 0)

    def _calc_frame_time(self, context, output):
        if self._ended(context):
            output.SetAtIndex(0, np.nan)
            return
        t = self._t[self._k(context)]
        if self._loop and self._duration > 0:  # the stamps keep advancing over the repetitions
            t += (self._duration + self._period) * math.floor(context.get_time() / (self._duration + self._period))
        output.SetAtIndex(0, t)

    def _calc_emg(self, context, value):
        if self._emg is None or self._ended(context):
            value.set_value(np.zeros((0, 2)))
            return
        t = self._time(context)
        times = self._emg.times_s - self._emg.times_s[0]
        lo, hi = np.searchsorted(times, [t - self._period, t], side="right")
        value.set_value(self._emg.samples[lo:hi].copy())

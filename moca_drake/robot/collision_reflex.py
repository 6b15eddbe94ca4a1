"""Collision detection and reaction on the momentum observer's estimate, as Franka's reflex."""

from dataclasses import dataclass, field
import math

from numba import njit
import numpy as np
from pydrake.systems.framework import LeafSystem

from moca_drake.robot.robot_model import NUM_ARM


@dataclass
class CollisionReflexConfig:
    """Thresholds of the collision reflex.

    The default joint thresholds are the collision thresholds libfranka's examples set
    (examples_common.cpp, setDefaultBehavior: 20, 20, 18, 18, 16, 14, 12 N m). The Cartesian
    thresholds set there (20 N, 25 N m) are not applied: the paper's tasks load the end-effector on
    purpose beyond them (the drill's thrust on the wall is 20-24 N here, the valve takes 17 N at its
    rim), so a Cartesian limit would stop the tasks themselves; the joint torques they cause stay
    below the joint thresholds (largest ratio of a run: the ``reflex_peak_ratio`` metric).
    """

    # Update period (s): 1 kHz, as the observer it reads.
    period: float = 1e-3
    # |τ̂_ext,i| above this on any arm joint i is a collision (N m)...
    joint_torque_thresholds: list[float] = field(default_factory=lambda: [20.0, 20.0, 18.0, 18.0, 16.0, 14.0, 12.0])
    # ... on every tick for at least this long (s); 0 (the default) trips on the first tick
    # above. A longer window rejects short transients at the cost of missing impacts
    # that are over within it.
    min_duration: float = 0.0


class CollisionReflex(LeafSystem):
    """Collision detection by thresholds on the estimated external joint torques τ̂_ext (the
    momentum residual of De Luca et al., ExternalTorqueObserver), and a latched stop.

    Every period: a collision is |τ̂_ext,i| > threshold_i for any arm joint i, on every tick for
    ``min_duration`` (a non-finite τ̂_ext counts at once). It latches ``reflex`` at 1 until
    ``reset`` (optional input) reads ≥ 0.5; wired to
    the ``stop`` inputs of the impedance controllers and the admittance (robot_side.py), the arm
    then holds gravity compensation plus joint damping and the base decelerates to rest at its
    acceleration limit, as Franka's reflex stops the arm instead of letting the controller keep
    pushing into what it hit. ``status`` is (tripped, joint that tripped it (1-7, 0 for a
    non-finite estimate, -1 none), time of the trip (s, NaN none), largest |τ̂_ext,i|/threshold_i
    seen so far).

    .. pydrake_system::

        name: CollisionReflex
        input_ports:
        - external_torque_estimated
        - reset (optional)
        output_ports:
        - reflex
        - status
    """

    def __init__(self, config: CollisionReflexConfig | None = None):
        super().__init__()
        self._config = config = config or CollisionReflexConfig()
        thresholds = np.asarray(config.joint_torque_thresholds, float)
        if thresholds.shape != (NUM_ARM,) or not np.all(thresholds > 0.0):
            raise ValueError(f"CollisionReflexConfig.joint_torque_thresholds needs {NUM_ARM} positive values, "
                             f"got {config.joint_torque_thresholds}.")
        self._inverse_thresholds = 1.0 / thresholds
        if not config.min_duration >= 0.0:
            raise ValueError(f"CollisionReflexConfig.min_duration must be at least 0, got {config.min_duration}.")
        self._ticks_needed = max(1, round(config.min_duration / config.period))
        self._tau_port = self.DeclareVectorInputPort("external_torque_estimated", NUM_ARM)
        self._reset_port = self.DeclareVectorInputPort("reset", 1)
        # Three state groups, so that both outputs are the state itself (Drake's state output ports:
        # no Python call when the controllers read ``reflex`` every tick): (tripped), (tripped,
        # joint, time of the trip, largest ratio), (consecutive ticks above a threshold).
        self._reflex_index = self.DeclareDiscreteState(np.array([0.0]))
        self._status_index = self.DeclareDiscreteState(np.array([0.0, -1.0, math.nan, 0.0]))
        self._count_index = self.DeclareDiscreteState(np.array([0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(float(config.period), 0.0, self._update)
        self._reflex_out = self.DeclareStateOutputPort("reflex", self._reflex_index)
        self._status_out = self.DeclareStateOutputPort("status", self._status_index)

    @property
    def config(self) -> CollisionReflexConfig:
        return self._config

    def get_external_torque_estimated_input_port(self):
        return self._tau_port

    def get_reset_input_port(self):
        return self._reset_port

    def get_reflex_output_port(self):
        return self._reflex_out

    def get_status_output_port(self):
        return self._status_out

    def _update(self, context, discrete_state):
        # Drake hands the update the current state to modify: stepped in place.
        reset = self._reset_port.HasValue(context) and self._reset_port.Eval(context)[0] >= 0.5
        _reflex_tick(self._tau_port.Eval(context), self._inverse_thresholds, self._ticks_needed, reset,
                     context.get_time(), discrete_state.get_mutable_value(self._reflex_index),
                     discrete_state.get_mutable_value(self._status_index),
                     discrete_state.get_mutable_value(self._count_index))


@njit(cache=True)
def _reflex_tick(tau, inverse_thresholds, ticks_needed, reset, t, reflex, status, count):
    """One tick on the estimate ``tau``: the status (tripped, joint, time, largest ratio), the
    tripped flag and the count of consecutive ticks above a threshold, updated in place."""
    if reset:
        status[0], status[1], status[2] = 0.0, -1.0, math.nan
    peak, joint, finite = 0.0, 0, True
    for i in range(tau.shape[0]):
        ratio = abs(tau[i]) * inverse_thresholds[i]
        if not math.isfinite(ratio):
            finite = False
        elif ratio > peak:
            peak, joint = ratio, i
    if finite:
        status[3] = max(status[3], peak)
    count[0] = count[0] + 1.0 if finite and peak > 1.0 else 0.0
    if status[0] == 0.0 and (not finite or count[0] >= ticks_needed):
        status[0], status[1], status[2] = 1.0, (joint + 1.0 if finite else 0.0), t
    reflex[0] = status[0]

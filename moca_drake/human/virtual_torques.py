"""The virtual torques of the Locomotion mode, Eq. (16)."""

import math

import numpy as np
from pydrake.systems.framework import LeafSystem
from scipy.signal import butter


def critical_damping(stiffness: float, mass: float) -> float:
    """K_D = 2 √(K_S M): critical damping of the spring K_S on the admittance's virtual mass."""
    return 2.0 * math.sqrt(stiffness * mass)


class VirtualTorques(LeafSystem):
    """Eq. (16): τ_vir = K_S ΔCP + K_D dΔCP/dt, x and y only.

    K_S = 300 N/m (Section V); K_D defaults to the critical damping 2 √(K_S M_adm) for the
    admittance's virtual mass (``virtual_mass``). dΔCP/dt is the backward difference over the
    capture period, low-passed by a second-order Butterworth filter at ``derivative_cutoff_hz``
    (2 Hz by default). The lean that drives the base is slow (the synthetic operator's follows a
    0.35 s time constant, a corner at 0.45 Hz; a person's voluntary lean and postural sway lie below
    about 1 Hz), while the capture's noise and the body's frame-to-frame jitter are white up to the
    40 Hz Nyquist frequency of an 80 Hz capture; differentiated, they grow with frequency, and K_D
    turns them into force. 2 Hz passes the lean with a group delay of about 0.11 s and takes 40 dB
    per decade off what lies above (docs/design.md gives the ripple of τ_vir it leaves in navigation).
    The operator faces the screen showing the robot's camera, so the stance frame maps onto the
    robot's base frame ΣM: leaning forward drives the robot forward, leaning left drives it left.
    The output is (F_x, F_y, τ_z = 0) in ΣM; a NaN or Inf ΔCP gives zero. Its planar norm is
    saturated at ``max_force`` (60 N by default: 2.5 times the 24 N that holds the base at its
    0.6 m/s speed limit through the admittance's 40 N s/m; a person's lean gives about 10 N), so a
    tracking glitch (a jump of the CoP, absurd positions) cannot command more.

    With ``frame_time`` connected (the frames' own time stamps, those of the frames the CoP was
    estimated on, CopEstimator's ``frame_time``, or PoseGate's: a
    recording or a stream whose rate is not the loop's 80 Hz), the difference is taken over the
    time between the frames, and a tick that brings no new frame (the same stamp: a 60 Hz capture
    sampled at 80 Hz) holds the last rate instead of reading a standstill; the filter runs every
    tick.

    .. pydrake_system::

        name: VirtualTorques
        input_ports:
        - cop_displacement
        - frame_time (optional)
        output_ports:
        - virtual_torque
    """

    def __init__(self, stiffness: float = 300.0, damping: float | None = None, virtual_mass: float = 10.0,
                 period: float = 1.0 / 80.0, derivative_cutoff_hz: float = 2.0, max_force: float = 60.0,
                 offset: float = 0.0):
        super().__init__()
        self._K_S = float(stiffness)
        self._K_D = critical_damping(stiffness, virtual_mass) if damping is None else float(damping)
        self._h = float(period)
        if not (0.0 < derivative_cutoff_hz < 0.5 / self._h):
            raise ValueError(f"VirtualTorques: derivative_cutoff_hz must lie between 0 and the Nyquist frequency "
                             f"{0.5 / self._h:g} Hz, got {derivative_cutoff_hz}.")
        # The filter's coefficients (b0, b1, b2, a1, a2), a0 = 1: scipy's design for the capture rate.
        b, a = butter(2, derivative_cutoff_hz, fs=1.0 / self._h)
        self._b, self._a = np.asarray(b, float), np.asarray(a, float)
        if not (math.isfinite(max_force) and max_force > 0.0):
            raise ValueError(f"VirtualTorques: max_force must be positive, got {max_force}.")
        self._max_force = float(max_force)
        self._input = self.DeclareVectorInputPort("cop_displacement", 2)
        self._time = self.DeclareVectorInputPort("frame_time", 1)
        # State: previous ΔCP (2), filtered derivative (2), τ (3), initialized flag (1), the filter's
        # two delay elements per axis (4; transposed direct form II); with frame times: the last
        # frame's time and the last raw rate (2).
        self._state = self.DeclareDiscreteState(15)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, float(offset), self._update)
        self._output = self.DeclareVectorOutputPort(
            "virtual_torque", 3, lambda c, o: o.SetFromVector(c.get_discrete_state(self._state).value()[4:7]),
            {self.discrete_state_ticket(self._state)})

    @property
    def stiffness(self) -> float:
        return self._K_S

    @property
    def damping(self) -> float:
        return self._K_D

    def get_cop_displacement_input_port(self):
        return self._input

    def get_virtual_torque_output_port(self):
        return self._output

    def get_frame_time_input_port(self):
        return self._time

    def _update(self, context, discrete_state):
        s = discrete_state.get_mutable_value(self._state)
        d = self._input.Eval(context)
        if not math.isfinite(d.sum()):
            s[:] = 0.0
            return
        stamped = self._time.HasValue(context)
        t = float(self._time.Eval(context)[0]) if stamped else 0.0
        if s[7] == 0.0:
            s[0:2] = d  # first frame: no derivative yet
            s[7] = 1.0
            s[12] = t
        if stamped and math.isfinite(t):
            dt = t - s[12]
            if dt > 0.0:  # a new frame: the difference over the time between the frames
                s[13:15] = (d - s[0:2]) / dt
                s[12] = t
            elif dt < 0.0:  # the stamps restarted: no rate across the restart
                s[13:15] = 0.0
                s[12] = t
            rate = s[13:15].copy()  # no new frame this tick: the last rate holds
        else:
            rate = (d - s[0:2]) / self._h
        b, a = self._b, self._a
        for i in range(2):  # transposed direct form II, per axis
            z = s[8 + 2 * i:10 + 2 * i]
            y = b[0] * rate[i] + z[0]
            z[0] = b[1] * rate[i] - a[1] * y + z[1]
            z[1] = b[2] * rate[i] - a[2] * y
            s[2 + i] = y
        s[0:2] = d
        s[4:6] = self._K_S * d + self._K_D * s[2:4]
        norm = math.hypot(s[4], s[5])
        if not norm <= self._max_force:  # also a non-finite derivative from a finite glitch
            s[4:6] = s[4:6] * (self._max_force / norm) if math.isfinite(norm) else 0.0
        s[6] = 0.0

"""The mobile base's admittance interface, Eq. (5)."""

from dataclasses import dataclass, field
import enum
import math

from numba import njit
import numpy as np
from pydrake.systems.framework import LeafSystem


class TorqueFrame(enum.Enum):
    """Frame of a planar force/torque (F_x, F_y, τ_z): world, or the base frame ΣM."""

    kWorld = "world"
    kBase = "base"


@dataclass
class AdmittanceConfig:
    """Virtual inertia and damping of Eq. (5) and the limits of the admittance interface.

    The paper does not give M_adm, D_adm. The defaults give a time constant M/D of 0.25 s and a
    speed of 1/D_adm per newton, chosen so that the lean an operator can hold drives the base at a
    walking-aid pace: beyond a dead-zone of 50% of the support polygon's area the feet leave about
    2.5 cm of CoP travel (1.75 m subject), which at K_S = 300 N/m (Eq. 16) gives 7.5 N, i.e.
    0.19 m/s; a 20 N pull on the end-effector in Manipulation moves the base at 0.5 m/s.
    """

    # Update period (s): 300 Hz as in the paper.
    period: float = 1.0 / 300.0
    # M_adm: diagonal virtual inertia for (x, y, yaw) (kg, kg, kg m²).
    mass: list[float] = field(default_factory=lambda: [10.0, 10.0, 4.0])
    # D_adm: diagonal virtual damping (N s/m, N s/m, N m s/rad).
    damping: list[float] = field(default_factory=lambda: [40.0, 40.0, 16.0])
    # Limits of the desired velocity (m/s per axis, rad/s; the planar speed √(ẋ² + ẏ²) is also
    # limited, to the smaller of the x and y limits) and acceleration (m/s², rad/s², per axis).
    max_velocity: list[float] = field(default_factory=lambda: [0.6, 0.6, 0.8])
    max_acceleration: list[float] = field(default_factory=lambda: [1.0, 1.0, 1.5])
    # Deceleration of a commanded stop (``stop`` input: the collision reflex, the operator lost; or
    # a NaN input) (m/s², rad/s², per axis): the base velocity interface's acceleration limits, so
    # that the stop is as quick as the base follows, from the speed limits in 0.3 s and 0.27 s.
    stop_deceleration: list[float] = field(default_factory=lambda: [2.0, 2.0, 3.0])
    # Frame of the virtual_torque input (the external_torque input is always in the world frame).
    virtual_torque_frame: TorqueFrame = TorqueFrame.kWorld


@njit(cache=True)
def _admittance_step(s, tau_vir, tau_ext, x, stop, base_frame, decay, gain, dv_max, dv_stop, v_max, out, fault,
                     commanded):
    """One update of Admittance: out = q̇_des (3), fault (1), commanded = q̇_des in ΣM (3), from the
    last q̇_des s[:3] (``out`` may be ``s``)."""
    ok = math.isfinite(tau_vir.dot(tau_vir) + tau_ext.dot(tau_ext) + x[:3].dot(x[:3]))
    tau = np.empty(3)
    if base_frame and ok:
        c, sn = math.cos(x[2]), math.sin(x[2])
        tau[0] = c * tau_vir[0] - sn * tau_vir[1]
        tau[1] = sn * tau_vir[0] + c * tau_vir[1]
        tau[2] = tau_vir[2]
    else:
        tau[:] = tau_vir
    running = ok and not stop
    for i in range(3):
        v = s[i]
        target = decay[i] * v + gain[i] * (tau[i] + tau_ext[i]) if running else 0.0
        dv = dv_max[i] if running else dv_stop[i]
        out[i] = min(max(v + min(max(target - v, -dv), dv), -v_max[i]), v_max[i])
    # The planar speed, not only each axis: at most the smaller of the x and y limits.
    speed, limit = math.sqrt(out[0] * out[0] + out[1] * out[1]), min(v_max[0], v_max[1])
    if speed > limit:
        out[0] *= limit / speed
        out[1] *= limit / speed
    fault[0] = 0.0 if ok else 1.0
    psi = x[2]
    if math.isfinite(psi):  # else the base is told to stand still
        c, sn = math.cos(psi), math.sin(psi)
        commanded[0] = c * out[0] + sn * out[1]
        commanded[1] = -sn * out[0] + c * out[1]
        commanded[2] = out[2]
    else:
        commanded[:] = 0.0


class Admittance(LeafSystem):
    """Eq. (5): M_adm q̈_v,des + D_adm q̇_v,des = τ_vir + τ_ext, giving the base's desired velocity.

    q_v = (x, y, ψ) are the base's world-frame coordinates, as in Eq. (6) and (13)-(15), so τ_vir and
    τ_ext are a world-frame planar force (F_x, F_y) and a yaw torque τ_z; with
    ``virtual_torque_frame = kBase`` the virtual torque is given in ΣM and rotated by the measured yaw.
    With diagonal M_adm, D_adm each axis is integrated exactly over the period h with the input held:

        q̇_{k+1} = e^{-h D/M} q̇_k + (1 - e^{-h D/M}) τ / D,

    then limited in acceleration (|Δq̇| ≤ a_max h) and velocity. The output for the base's velocity
    interface is the same velocity in ΣM: v_M = R_z(ψ)ᵀ (ẋ, ẏ), ω = ψ̇. A NaN or Inf input stops the
    base (the desired velocity ramps to zero at ``stop_deceleration``) and sets ``fault``; so does
    the optional ``stop`` input (at or above 0.5: the collision reflex, the operator lost), without
    ``fault``.

    .. pydrake_system::

        name: Admittance
        input_ports:
        - virtual_torque
        - external_torque
        - base_state_measured
        - stop (optional)
        output_ports:
        - base_velocity_commanded
        - base_velocity_desired
        - fault

    ``base_velocity_desired`` is q̇_v,des in the world frame (Fig. 4's q̇_des); ``base_velocity_commanded``
    is the same twist in ΣM, rotated by the yaw measured at the update (so it is sent at the
    admittance's 300 Hz, as the robot's admittance sends it to the base); ``base_state_measured`` is (x, y, ψ, ẋ, ẏ, ψ̇).
    """

    def __init__(self, config: AdmittanceConfig | None = None):
        super().__init__()
        self._config = config = config or AdmittanceConfig()
        h = float(config.period)
        self._M = np.asarray(config.mass, float)
        self._D = np.asarray(config.damping, float)
        if self._M.shape != (3,) or self._D.shape != (3,) or np.any(self._M <= 0) or np.any(self._D <= 0):
            raise ValueError("AdmittanceConfig: mass and damping need 3 positive values each.")
        self._decay = np.exp(-h * self._D / self._M)
        self._gain = (1.0 - self._decay) / self._D
        self._dv_max = np.asarray(config.max_acceleration, float) * h
        self._dv_stop = np.asarray(config.stop_deceleration, float) * h
        if self._dv_stop.shape != (3,) or not np.all(self._dv_stop > 0):
            raise ValueError("AdmittanceConfig: stop_deceleration needs 3 positive values.")
        self._v_max = np.asarray(config.max_velocity, float)
        self._base_frame = config.virtual_torque_frame is TorqueFrame.kBase
        self._virtual_port = self.DeclareVectorInputPort("virtual_torque", 3)
        self._external_port = self.DeclareVectorInputPort("external_torque", 3)
        self._state_port = self.DeclareVectorInputPort("base_state_measured", 6)
        # Optional: at or above 0.5 (or NaN) the base is brought to rest (collision reflex, operator lost).
        self._stop_port = self.DeclareVectorInputPort("stop", 1)
        # q̇_des (3, world), the commanded twist in ΣM (3): q̇_des rotated by the yaw measured at
        # the update, sent to the base at the admittance's rate as on the robot; and the fault flag.
        # Three groups, each an output as it is (Drake's state output ports, no Python call).
        self._desired_index = self.DeclareDiscreteState(3)
        self._commanded_index = self.DeclareDiscreteState(3)
        self._fault_index = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(h, 0.0, self._update)
        self._desired_out = self.DeclareStateOutputPort("base_velocity_desired", self._desired_index)
        self._commanded_out = self.DeclareStateOutputPort("base_velocity_commanded", self._commanded_index)
        self._fault_out = self.DeclareStateOutputPort("fault", self._fault_index)

    @property
    def config(self) -> AdmittanceConfig:
        return self._config

    def get_virtual_torque_input_port(self):
        return self._virtual_port

    def get_external_torque_input_port(self):
        return self._external_port

    def get_base_state_measured_input_port(self):
        return self._state_port

    def get_stop_input_port(self):
        return self._stop_port

    def get_base_velocity_commanded_output_port(self):
        return self._commanded_out

    def get_base_velocity_desired_output_port(self):
        return self._desired_out

    def get_fault_output_port(self):
        return self._fault_out

    def _update(self, context, discrete_state):
        stop = self._stop_port.HasValue(context) and not self._stop_port.Eval(context)[0] < 0.5
        # Drake hands the update the current state to modify: stepped in place.
        desired = discrete_state.get_mutable_value(self._desired_index)
        _admittance_step(desired, self._virtual_port.Eval(context), self._external_port.Eval(context),
                         self._state_port.Eval(context), stop, self._base_frame, self._decay, self._gain,
                         self._dv_max, self._dv_stop, self._v_max, desired, discrete_state.get_mutable_value(self._fault_index),
                         discrete_state.get_mutable_value(self._commanded_index))

"""The SUMMIT-XL STEEL's low-level velocity interface."""

from dataclasses import dataclass, field
import math

from numba import njit
import numpy as np
from pydrake.systems.framework import LeafSystem


@dataclass
class BaseVelocityInterfaceConfig:
    """Limits and rate of the base's velocity interface.

    The SUMMIT-XL STEEL datasheet speed (about 3 m/s) is not confirmed; the defaults are the gentler
    limits a mobile manipulator is run with indoors.
    """

    # Period of the interface's discrete update (s).
    period: float = 1e-3
    # Largest commanded planar speed in the base frame, √(v_x² + v_y²) (m/s).
    max_linear_speed: float = 1.0
    # Largest commanded yaw rate (rad/s).
    max_yaw_rate: float = 1.5
    # Largest change of the reference velocity (m/s^2 and rad/s^2).
    max_linear_acceleration: float = 2.0
    max_yaw_acceleration: float = 3.0
    # Largest distance between the integrated reference and the measured base pose (m, rad); when
    # the chassis is blocked the reference waits for it instead of winding up, so a blocked base
    # pushes with at most Kp times this (630 N, 180 N m with the default gains), within the
    # actuators' traction-like effort limits.
    max_following_error: list[float] = field(default_factory=lambda: [0.01, 0.01, 0.02])


@njit(cache=True)
def _excess(field, tx, ty, wz):
    """The largest excess of an approach speed over its limit, (v + ω × r) · n − v_n,max, and its row."""
    worst, row = 0.0, -1
    for k in range(field.shape[0]):
        nx, ny, rx, ry, limit = field[k, 0], field[k, 1], field[k, 2], field[k, 3], field[k, 4]
        if nx == 0.0 and ny == 0.0:
            continue
        excess = (tx - wz * ry) * nx + (ty + wz * rx) * ny - limit
        if excess > worst:
            worst, row = excess, k
    return worst, row


@njit(cache=True)
def _hold_field(field, tx, ty, wz):
    """The world-frame twist (tx, ty, ω) with each constrained point's approach speed within its
    limit (moca_drake.plant.protective_field): the excess taken out of the translation along n, the
    most violated first; if that cannot meet all, the yaw rate stopped and the same again; if even
    that cannot, the translation stopped too."""
    for attempt in range(2):
        for _ in range(2 * field.shape[0]):
            excess, k = _excess(field, tx, ty, wz)
            if k < 0:
                return tx, ty, wz
            tx -= excess * field[k, 0]
            ty -= excess * field[k, 1]
        if _excess(field, tx, ty, wz)[1] < 0:
            return tx, ty, wz
        wz = 0.0
    if _excess(field, tx, ty, wz)[1] < 0:
        return tx, ty, wz
    return 0.0, 0.0, 0.0


@njit(cache=True)
def _step(s, cmd, q_meas, v_max, dv_max, e_max, h, field, out, fault_out):
    """One tick: out = (q_ref, q̇_ref), fault_out = (fault,) from the last (s), the commanded twist
    in ΣM, the measured base pose and the protective field's constraints (rows n, r, v_n,max; see
    BaseVelocityInterface). ``out`` may be ``s`` (each entry of s is read before its own is written)."""
    vx, vy, wz = cmd[0], cmd[1], cmd[2]
    fault = 0.0
    if not (math.isfinite(vx) and math.isfinite(vy) and math.isfinite(wz)):
        vx = vy = wz = 0.0
        fault = 1.0
    speed = math.sqrt(vx * vx + vy * vy)  # the planar speed, not each axis, is limited
    if speed > v_max[0]:
        vx, vy = vx * v_max[0] / speed, vy * v_max[0] / speed
    wz = min(max(wz, -v_max[2]), v_max[2])
    cos_psi, sin_psi = math.cos(s[2]), math.sin(s[2])
    tx, ty = cos_psi * vx - sin_psi * vy, sin_psi * vx + cos_psi * vy
    tx, ty, wz = _hold_field(field, tx, ty, wz)
    target = (tx, ty, wz)
    for i in range(3):
        v = s[3 + i] + min(max(target[i] - s[3 + i], -dv_max[i]), dv_max[i])
        out[i] = min(max(s[i] + h * v, q_meas[i] - e_max[i]), q_meas[i] + e_max[i])
        out[3 + i] = v
    fault_out[0] = fault


class BaseVelocityInterface(LeafSystem):
    """Velocity interface of the omnidirectional base: a commanded twist becomes the desired state of
    the base's PD-controlled joints (base_x, base_y, base_yaw).

    The real base takes a twist in its own frame ΣM (forward v_x, left v_y, yaw rate ω_z) and tracks
    it with high-gain wheel-velocity loops; the paper's Assumption 1 is that this gain is high enough
    to reject external forces. Here the twist is limited in speed and acceleration, rotated into
    world-frame joint rates with the reference yaw ψ_ref,

        q̇_ref = [R_z(ψ_ref) [v_x, v_y]ᵀ; ω_z],    q_ref ← q_ref + h q̇_ref,

    and (q_ref, q̇_ref) drives the plant's PD actuators, a PI velocity loop in effect. q_ref starts
    at the measured base pose and is kept within ``max_following_error`` of it, so a blocked chassis
    does not wind the reference up. A command with NaN or Inf is treated as a stop and reported on
    ``fault``.

    .. pydrake_system::

        name: BaseVelocityInterface
        input_ports:
        - base_velocity_commanded
        - base_state_measured
        output_ports:
        - base_desired_state
        - fault

    ``base_velocity_commanded`` is (v_x, v_y, ω_z) in ΣM; ``base_state_measured`` and
    ``base_desired_state`` are (x, y, ψ, ẋ, ẏ, ψ̇) in the world frame.
    """

    def __init__(self, config: BaseVelocityInterfaceConfig | None = None, field_constraints: int = 0):
        super().__init__()
        self._config = config or BaseVelocityInterfaceConfig()
        c = self._config
        self._h = float(c.period)
        self._v_max = np.array([c.max_linear_speed, c.max_linear_speed, c.max_yaw_rate], float)
        self._dv_max = np.array([c.max_linear_acceleration, c.max_linear_acceleration, c.max_yaw_acceleration],
                                float) * self._h
        self._e_max = np.array(c.max_following_error, float)
        if self._e_max.shape != (3,):
            raise ValueError("BaseVelocityInterfaceConfig.max_following_error needs 3 values (x, y, yaw).")

        self._command_port = self.DeclareVectorInputPort("base_velocity_commanded", 3)
        self._state_port = self.DeclareVectorInputPort("base_state_measured", 6)
        # The protective field's constraints (moca_drake.plant.protective_field), when it has one.
        self._field_port = (self.DeclareVectorInputPort("protective_field", field_constraints * 5)
                            if field_constraints > 0 else None)
        self._no_field = np.zeros((0, 5))
        # State: (q_ref, q̇_ref) (6) and the fault flag (1), two groups, so that both outputs are
        # the state itself (Drake's state output ports, no Python call per tick).
        self._state_index = self.DeclareDiscreteState(6)
        self._fault_index = self.DeclareDiscreteState(1)
        self.DeclareInitializationDiscreteUpdateEvent(self._initialize)
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        self._desired_port = self.DeclareStateOutputPort("base_desired_state", self._state_index)
        self._fault_port = self.DeclareStateOutputPort("fault", self._fault_index)

    def get_base_velocity_commanded_input_port(self):
        return self._command_port

    def get_base_state_measured_input_port(self):
        return self._state_port

    def get_protective_field_input_port(self):
        """The protective field's constraints (None without a field)."""
        return self._field_port

    def get_base_desired_state_output_port(self):
        return self._desired_port

    def get_fault_output_port(self):
        return self._fault_port

    def _initialize(self, context, discrete_state):
        x = self._state_port.Eval(context)
        value = np.zeros(6)
        value[:3] = x[:3]
        discrete_state.set_value(self._state_index, value)
        discrete_state.set_value(self._fault_index, [0.0])

    def _update(self, context, discrete_state):
        # Drake hands the update the current state to modify: stepped in place.
        s = discrete_state.get_mutable_value(self._state_index)
        field = self._no_field if self._field_port is None else self._field_port.Eval(context).reshape(-1, 5)
        _step(s, self._command_port.Eval(context), self._state_port.Eval(context), self._v_max, self._dv_max,
              self._e_max, self._h, field, s, discrete_state.get_mutable_value(self._fault_index))

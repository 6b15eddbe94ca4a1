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
def _feasible(field, tx, ty, wz):
    """Whether every constrained point's approach speed, (v + ω × r) · n, is within its limit."""
    for k in range(field.shape[0]):
        nx, ny = field[k, 0], field[k, 1]
        if (nx != 0.0 or ny != 0.0) and (tx - wz * field[k, 3]) * nx + (ty + wz * field[k, 2]) * ny > field[k, 4] + 1e-12:
            return False
    return True


@njit(cache=True)
def _nearest_translation(field, tx, ty, wz):
    """The translation nearest (tx, ty) with every constraint met at yaw rate wz, exactly: a
    quadratic programme in the plane, its optimum either the command itself, its projection on one
    constraint's line or the vertex of two (each candidate checked against all the constraints).
    Returns (found, x, y)."""
    if _feasible(field, tx, ty, wz):
        return True, tx, ty
    best, bx, by = math.inf, 0.0, 0.0
    n = field.shape[0]
    for k in range(n):  # on one constraint's line: n·t = b with b = limit − ω (n × r) terms
        nx, ny = field[k, 0], field[k, 1]
        if nx == 0.0 and ny == 0.0:
            continue
        b = field[k, 4] + wz * (field[k, 3] * nx - field[k, 2] * ny)
        excess = tx * nx + ty * ny - b
        x, y = tx - excess * nx, ty - excess * ny
        d = (x - tx) ** 2 + (y - ty) ** 2
        if d < best and _feasible(field, x, y, wz):
            best, bx, by = d, x, y
    for k in range(n):  # at the vertex of two
        for j in range(k + 1, n):
            ax, ay, cx, cy = field[k, 0], field[k, 1], field[j, 0], field[j, 1]
            det = ax * cy - ay * cx
            if abs(det) < 1e-9:
                continue
            bk = field[k, 4] + wz * (field[k, 3] * ax - field[k, 2] * ay)
            bj = field[j, 4] + wz * (field[j, 3] * cx - field[j, 2] * cy)
            x, y = (bk * cy - ay * bj) / det, (ax * bj - bk * cx) / det
            d = (x - tx) ** 2 + (y - ty) ** 2
            if d < best and _feasible(field, x, y, wz):
                best, bx, by = d, x, y
    return best < math.inf, bx, by


@njit(cache=True)
def _hold_field(field, tx, ty, wz):
    """The world-frame twist (tx, ty, ω) with each constrained point's approach speed within its
    limit (moca_drake.plant.protective_field): the nearest translation that meets them all at the
    commanded yaw rate; if none does, the yaw rate stopped and the nearest translation then (the
    limits are not negative, so standing still always meets them)."""
    found, x, y = _nearest_translation(field, tx, ty, wz)
    if found:
        return x, y, wz
    found, x, y = _nearest_translation(field, tx, ty, 0.0)
    if found:
        return x, y, 0.0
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
    ``fault``. With a protective field (``field_constraints`` > 0, its ``protective_field`` input
    from moca_drake.plant.protective_field.BaseProtectiveField) the world-frame translation is the
    nearest to the command that keeps every constrained point's approach speed within its limit,
    (v + ω × r) · n ≤ v_n,max, before the acceleration limits.

    .. pydrake_system::

        name: BaseVelocityInterface
        input_ports:
        - base_velocity_commanded
        - base_state_measured
        - protective_field (with a field)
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

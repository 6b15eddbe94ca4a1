"""The joystick baseline of Section VI: a 2-axis stick (plus yaw) to the same admittance interface."""

from dataclasses import dataclass
import math

from pydrake.systems.framework import LeafSystem


@dataclass
class JoystickConfig:
    period: float = 1.0 / 80.0
    # Full-deflection virtual force (N) and yaw torque (N m): with the default admittance
    # (D = 40 N s/m, 16 N m s/rad) they give 0.3 m/s and 0.4 rad/s.
    max_force: float = 12.0
    max_torque: float = 6.4
    # Stick dead-zone (fraction of full deflection), applied radially to the left stick.
    dead_zone: float = 0.1


class JoystickVirtualTorque(LeafSystem):
    """Stick deflection → virtual torque (F_x, F_y, τ_z) in the base frame ΣM.

    Axes follow the W3C standard gamepad (Meshcat.GetGamepad()): axes[0] left stick x (+right),
    axes[1] left stick y (+down), axes[2] right stick x (+right). Stick forward drives forward, left
    drives left, right stick right turns clockwise. The axes come from ``axes_source()``: a function
    of simulated time for scripted input (tests), or a Meshcat's gamepad (``FromMeshcat``); no gamepad
    yet (or non-finite axes) gives zero.

    .. pydrake_system::

        name: JoystickVirtualTorque
        output_ports:
        - virtual_torque
    """

    def __init__(self, axes_source, config: JoystickConfig | None = None):
        super().__init__()
        self._config = config or JoystickConfig()
        self._axes = axes_source
        self._state = self.DeclareDiscreteState(3)
        self.DeclarePeriodicDiscreteUpdateEvent(self._config.period, 0.0, self._update)
        self.DeclareVectorOutputPort("virtual_torque", 3,
                                     lambda c, o: o.SetFromVector(c.get_discrete_state(self._state).value()),
                                     {self.discrete_state_ticket(self._state)})

    @classmethod
    def FromMeshcat(cls, meshcat, config: JoystickConfig | None = None) -> "JoystickVirtualTorque":
        def axes(_t):
            pad = meshcat.GetGamepad()
            return None if pad.index is None else list(pad.axes)

        return cls(lambda t: axes(t), config)

    def _update(self, context, discrete_state):
        out = discrete_state.get_mutable_value(self._state)
        axes = self._axes(context.get_time())
        if axes is None or len(axes) < 3 or not all(math.isfinite(a) for a in axes[:3]):
            out[:] = 0.0
            return
        c = self._config
        x, y = -float(axes[1]), -float(axes[0])  # forward, left
        r = math.hypot(x, y)
        scale = 0.0 if r <= c.dead_zone else min(1.0, (r - c.dead_zone) / (1.0 - c.dead_zone)) / r
        yaw = -float(axes[2])
        yaw = 0.0 if abs(yaw) <= c.dead_zone else math.copysign((abs(yaw) - c.dead_zone) / (1 - c.dead_zone), yaw)
        out[:] = [c.max_force * scale * x, c.max_force * scale * y, c.max_torque * max(-1.0, min(1.0, yaw))]

"""The small systems of the robot side's assembly (AddRobotSide, robot_side.py): the mode as a
switch's selector, the operator's quantities into the world frame, the TCP pose off the model's
terms, and the last torque stage before the Panda (with its 1 kHz systems as separate systems;
RobotTick, robot_tick.py, runs the same stage in its compiled tick).
"""

import math

from numba import njit
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import InputPortIndex, LeafSystem

from moca_drake.robot.controller_model import NUM_TERMS, ModelTerms
from moca_drake.robot.robot_model import NUM_ARM


class ModeToPortIndex(LeafSystem):
    """The mode (0 Locomotion, 1 Manipulation) as a PortSwitch selector: input 1 or 2 (input 0 of a
    PortSwitch is the selector itself), and as an ``enabled`` flag per mode."""

    def __init__(self):
        super().__init__()
        self._mode = self.DeclareVectorInputPort("mode", 1)
        mode = {self._mode.ticket()}  # recomputed when the mode changes, not every tick
        self.DeclareAbstractOutputPort("port_index", lambda: AbstractValue.Make(InputPortIndex(1)), self._calc, mode)
        self.DeclareVectorOutputPort("locomotion_enabled", 1, lambda c, o: o.SetAtIndex(0, 1.0 - self._m(c)), mode)
        self.DeclareVectorOutputPort("manipulation_enabled", 1, lambda c, o: o.SetAtIndex(0, self._m(c)), mode)

    def _m(self, context) -> float:
        m = self._mode.Eval(context)[0]
        return 1.0 if math.isfinite(m) and m >= 0.5 else 0.0

    def _calc(self, context, value):
        value.set_value(InputPortIndex(2 if self._m(context) else 1))


@njit(cache=True)
def _planar_to_world(f, psi, out):
    """(F_x, F_y, τ_z) from the base frame into the world: R_z(ψ) on the force."""
    c, s = math.cos(psi), math.sin(psi)
    out[0], out[1], out[2] = c * f[0] - s * f[1], s * f[0] + c * f[1], f[2]


@njit(cache=True)
def _stiffness_to_world(K, psi, out):
    """K_W = R K Rᵀ with R = diag(R_z(ψ), R_z(ψ)), K and K_W 6 x 6 row-major."""
    c, s = math.cos(psi), math.sin(psi)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    R = np.zeros((6, 6))
    R[:3, :3] = Rz
    R[3:, 3:] = Rz
    out[:] = (R @ K.reshape(6, 6) @ R.T).ravel()


class BaseToWorld(LeafSystem):
    """Operator-side quantities into the world frame: the virtual torque (F_x, F_y, τ_z), given in
    the base frame, by the measured base yaw; the tele-impedance stiffness, given in the operator's
    frame, by the yaw at Manipulation entry, the rotation with which the motion planner maps the
    hand (K_W = R K Rᵀ, R = diag(R_z(ψ0), R_z(ψ0))). The stiffness output thus changes only when
    the operator's stiffness does, not with every tick of the base's motion."""

    def __init__(self):
        super().__init__()
        self._base = self.DeclareVectorInputPort("base_state", 6)
        self._planar = self.DeclareVectorInputPort("planar_in_base", 3)
        self._yaw0 = self.DeclareVectorInputPort("stiffness_frame_yaw", 1)
        self._stiffness = self.DeclareVectorInputPort("stiffness_in_base", 36)
        self.DeclareVectorOutputPort("planar_in_world", 3, self._calc_planar)
        self.DeclareVectorOutputPort("stiffness_in_world", 36, self._calc_stiffness,
                                     {self._yaw0.ticket(), self._stiffness.ticket()})

    def _calc_planar(self, context, output):
        _planar_to_world(self._planar.Eval(context), self._base.Eval(context)[2], output.get_mutable_value())

    def _calc_stiffness(self, context, output):
        _stiffness_to_world(self._stiffness.Eval(context), self._yaw0.Eval(context)[0], output.get_mutable_value())


class TcpPose(LeafSystem):
    """The TCP pose (x, y, z, qw, qx, qy, qz) in the world, what the operator's camera view and the
    motion planner see, read off the ControllerModel's terms (NaN for a broken measurement)."""

    def __init__(self):
        super().__init__()
        self._terms = self.DeclareVectorInputPort("model_terms", NUM_TERMS)
        self.DeclareVectorOutputPort("ee_pose", 7, self._calc, {self._terms.ticket()})

    def _calc(self, context, output):
        p_WE, q_WE = ModelTerms(self._terms.Eval(context), None).EndEffectorPositionQuaternion()
        out = output.get_mutable_value()
        out[:3] = p_WE
        out[3:] = q_WE if q_WE[0] >= 0.0 else -q_WE  # w ≥ 0


@njit(cache=True)
def _limit_rate(s, u, step, tau_max, out):
    """TorqueRateLimiter's output from its state s = (last command, has one) and its input u."""
    n = out.shape[0]
    if not math.isfinite(u.dot(u)):
        out[:] = s[:n]
        return
    for i in range(n):
        target = u[i] if s[n] == 0.0 else s[i] + min(max(u[i] - s[i], -step), step)
        out[i] = min(max(target, -tau_max[i]), tau_max[i])


@njit(cache=True)
def _store_command(tau, s):
    """TorqueRateLimiter's memory: the command sent, and whether it is one (finite)."""
    n = tau.shape[0]
    s[:n] = tau
    s[n] = 1.0 if math.isfinite(tau.dot(tau)) else 0.0


class TorqueRateLimiter(LeafSystem):
    """The last stage before the Panda: |Δτ| ≤ rate h per tick and |τ| ≤ τ_max; NaN holds the last
    command. The output is this tick's command, from its input and the last command (the state,
    which the periodic update sets to what the output computed); the first tick starts from its
    input (gravity)."""

    def __init__(self, limits, rate: float = 1000.0, period: float = 1e-3):
        super().__init__()
        self._tau_max = np.asarray(limits, float)
        self._step = float(rate) * period
        self._input = self.DeclareVectorInputPort("torque_in", NUM_ARM)
        # The last command (7) and whether there is one (1).
        self._state = self.DeclareDiscreteState(NUM_ARM + 1)
        self.DeclarePeriodicDiscreteUpdateEvent(period, 0.0, self._update)
        self._output = self.DeclareVectorOutputPort(
            "torque_out", NUM_ARM, self._calc, {self.discrete_state_ticket(self._state), self._input.ticket()})

    def _calc(self, context, output):
        _limit_rate(context.get_discrete_state(self._state).value(), self._input.Eval(context), self._step,
                    self._tau_max, output.get_mutable_value())

    def _update(self, context, discrete_state):
        _store_command(self._output.Eval(context), discrete_state.get_mutable_value(self._state))

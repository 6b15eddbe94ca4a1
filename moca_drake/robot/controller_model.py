"""The controllers' model of MOCA evaluated once per measured state, for every system that needs it.

Both impedance controllers, the external-torque observer and the TCP pose need the same terms of
the 10-DoF controller plant at the measured state: M(q), g(q), C(q, q̇)q̇, J_w(q) (Eq. 15) and the
TCP pose X_WE (Eq. 13). ``ControllerModel`` computes them in one output port, which Drake caches
until the robot state changes, so a 1 ms tick evaluates the model once however many systems read
it. ``ModelTerms`` reads that vector back with the method names of ``RobotModel``.
"""

import math

import numpy as np
from pydrake.systems.framework import LeafSystem

from moca_drake.robot.chain_kernels import _terms_or_nan
from moca_drake.robot.robot_model import NUM_BASE, NUM_DOF, RobotModel

# Layout of the model_terms vector.
_Q = slice(0, NUM_DOF)
_V = slice(_Q.stop, _Q.stop + NUM_DOF)
_M = slice(_V.stop, _V.stop + NUM_DOF * NUM_DOF)  # M(q), row-major
_G = slice(_M.stop, _M.stop + NUM_DOF)  # g(q) (the force to compensate)
_B = slice(_G.stop, _G.stop + NUM_DOF)  # C(q, q̇) q̇
_J = slice(_B.stop, _B.stop + 6 * NUM_DOF)  # J_w, rows [v; ω], row-major
_P_WE = slice(_J.stop, _J.stop + 3)
_Q_WE = slice(_P_WE.stop, _P_WE.stop + 4)  # (w, x, y, z)
_P_WR = slice(_Q_WE.stop, _Q_WE.stop + 3)  # ΣR (panda_link0) in the world
_R_WR = slice(_P_WR.stop, _P_WR.stop + 9)  # row-major
_Q_WR = slice(_R_WR.stop, _R_WR.stop + 4)  # (w, x, y, z)
NUM_TERMS = _Q_WR.stop
#: Where each term starts in the vector (the compiled laws index it so: moca_drake.robot.impedance_law).
T_Q, T_V, T_M, T_G, T_B, T_J = (s.start for s in (_Q, _V, _M, _G, _B, _J))
T_P_WE, T_Q_WE, T_P_WR, T_R_WR, T_Q_WR = (s.start for s in (_P_WE, _Q_WE, _P_WR, _R_WR, _Q_WR))


def CalcModelTerms(model: RobotModel, x: np.ndarray, out: np.ndarray, compiled: bool = False) -> None:
    """Fills ``out`` (NUM_TERMS) with the model's terms at the state x = (q, v); NaN everywhere if
    x is not finite (nothing can be computed from a broken measurement). ``compiled``: from the
    model's CompiledChain (one compiled call, equal to the plant's to round-off) instead of the
    MultibodyPlant's queries."""
    if compiled:
        _terms_or_nan(*model.compiled.terms_arguments, x, out)  # what ControllerModel evaluates
        return
    if not math.isfinite(x.dot(x)):
        out[:] = np.nan
        return
    model.SetStateVector(x)
    out[_Q] = x[:NUM_DOF]
    out[_V] = x[NUM_DOF:]
    out[_M] = model.MassMatrix().ravel()
    out[_G] = model.Gravity()
    out[_B] = model.Bias()
    out[_J] = model.WholeBodyJacobian().ravel()
    X_WE = model.EndEffectorPose()
    out[_P_WE] = X_WE.translation()
    out[_Q_WE] = X_WE.rotation().ToQuaternion().wxyz()
    X_WR = model.ArmBasePose()
    out[_P_WR] = X_WR.translation()
    out[_R_WR] = X_WR.rotation().matrix().ravel()
    out[_Q_WR] = X_WR.rotation().ToQuaternion().wxyz()


class ModelTerms:
    """Read access to a model_terms vector, with RobotModel's names (views, no copies).

    The terms are those of one state; ``ArmCoriolisTimes`` and ``WholeBodyJacobianDotTimes``, which
    need the model at other velocities, are computed by ``model``'s compiled chain
    (moca_drake.robot.compiled_model) at this state.
    """

    def __init__(self, terms: np.ndarray, model: RobotModel | None):
        self._t = terms
        self._model = model
        self._w = None

    @property
    def q(self) -> np.ndarray:
        return self._t[_Q]

    @property
    def v(self) -> np.ndarray:
        return self._t[_V]

    def MassMatrix(self) -> np.ndarray:
        return self._t[_M].reshape(NUM_DOF, NUM_DOF)

    def Gravity(self) -> np.ndarray:
        return self._t[_G]

    def Bias(self) -> np.ndarray:
        return self._t[_B]

    def WholeBodyJacobian(self) -> np.ndarray:
        return self._t[_J].reshape(6, NUM_DOF)

    def EndEffectorPositionQuaternion(self) -> tuple[np.ndarray, np.ndarray]:
        """(p_WE, (w, x, y, z) of R_WE)."""
        return self._t[_P_WE], self._t[_Q_WE]

    def ArmBaseRotation(self) -> np.ndarray:
        """R_WR of ΣR (panda_link0)."""
        return self._t[_R_WR].reshape(3, 3)

    def ArmBasePosition(self) -> np.ndarray:
        return self._t[_P_WR]

    def ArmBaseQuaternion(self) -> np.ndarray:
        return self._t[_Q_WR]

    def ArmCoriolisTimes(self, u_arm: np.ndarray) -> np.ndarray:
        """C_r(q_r, q̇_r) u (7) with the base's motion left out, as RobotModel.ArmCoriolisTimes."""
        if self._w is None:
            self._w = np.zeros(NUM_DOF)
            self._w[NUM_BASE:] = self.v[NUM_BASE:]
        u = np.zeros(NUM_DOF)
        u[NUM_BASE:] = u_arm
        return self._model.compiled.CoriolisTimes(self.q, self._w, u)[NUM_BASE:]

    def CartesianCoriolisFeedforward(self, J, V_d, Lambda, Minv_JT, d_adm, v=None, R=None) -> np.ndarray:
        """μ ẋ_d of Eq. (9)-(10) at this state in one compiled call (CompiledChain), J̇ at v (this
        state's q̇ unless given), its rows rotated by R (identity if None)."""
        return self._model.compiled.CartesianCoriolisFeedforward(
            self.q, self.v if v is None else v, J, V_d, Lambda, Minv_JT, d_adm, R)

    def WholeBodyJacobianDotTimes(self, u: np.ndarray, J_now: np.ndarray | None = None,
                                  v: np.ndarray | None = None) -> np.ndarray:
        """J̇_w(q, v) u (6), exact; v is this state's q̇ unless given (the arm controller's J̇ with
        the base still). ``J_now`` is accepted for RobotModel's signature and not needed."""
        return self._model.compiled.JacobianDotTimes(self.q, self.v if v is None else v, u)


def ModelTermsAt(model: RobotModel, x: np.ndarray) -> ModelTerms:
    """The terms at state x computed afresh with ``model`` (for systems used without a
    ControllerModel)."""
    terms = np.empty(NUM_TERMS)
    CalcModelTerms(model, x, terms)
    return ModelTerms(terms, model)


class ControllerModel(LeafSystem):
    """The controller plant's terms at the measured robot state, computed once per state change.

    Output ``model_terms`` (NUM_TERMS): q, v, M(q) (10 x 10), g(q), C(q, q̇)q̇, J_w(q) (6 x 10, rows
    [v; ω], Eq. 15), the TCP pose X_WE (Eq. 13; position and quaternion w, x, y, z) and the arm's
    base frame ΣR (position, rotation matrix and quaternion), all in the world frame. Its only prerequisite is the
    ``robot_state`` input, so Drake recomputes it once per plant step and every reader (the
    impedance controllers, the observer, the TCP pose) gets the cached value. A non-finite state
    gives NaN terms. ``compiled`` (default): the terms come from the model's CompiledChain in one
    compiled call (about 6 µs; the MultibodyPlant's queries from Python take about 45 µs), equal to
    the plant's to round-off (tests/test_compiled_model.py); False: from the plant's queries.

    .. pydrake_system::

        name: ControllerModel
        input_ports:
        - robot_state
        output_ports:
        - model_terms
    """

    def __init__(self, model: RobotModel | None = None, compiled: bool = True):
        super().__init__()
        self._model = model or RobotModel()
        self._compiled = bool(compiled)
        self._state_port = self.DeclareVectorInputPort("robot_state", 2 * NUM_DOF)
        self._terms_port = self.DeclareVectorOutputPort(
            "model_terms", NUM_TERMS, self._calc, {self._state_port.ticket()})
        self._chain_arguments = self._model.compiled.terms_arguments if self._compiled else None

    @property
    def model(self) -> RobotModel:
        return self._model

    def get_robot_state_input_port(self):
        return self._state_port

    def get_model_terms_output_port(self):
        return self._terms_port

    def _calc(self, context, output):
        if self._chain_arguments is not None:
            _terms_or_nan(*self._chain_arguments, self._state_port.Eval(context), output.get_mutable_value())
            return
        CalcModelTerms(self._model, self._state_port.Eval(context), output.get_mutable_value())


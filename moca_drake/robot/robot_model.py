"""The controllers' view of MOCA's dynamics: one evaluation of the controller plant per tick.

``RobotModel`` wraps the 10-DoF controller plant (``MakeMocaControllerPlant``) with scratch contexts.
A controller calls :meth:`RobotModel.SetState` once per tick and then reads what it needs; every
quantity is computed from that state alone, so the scratch contexts hold no memory between ticks.

Conventions (all of moca_drake.robot): generalized coordinates q = (q_v, q_r) = (x, y, ψ of the base
in the world frame, panda_joint1..7); Cartesian 6-vectors are [translation; rotation] in the world
frame (the paper's order), i.e. twists [v; ω] and wrenches [f; τ].
"""

import math

import numpy as np
from pydrake.multibody.tree import JacobianWrtVariable

from moca_drake.plant.controller_plant import ArmEffortLimits, MakeMocaControllerPlant, MocaControllerPlant
from moca_drake.robot.compiled_model import CompiledChain

#: Rows of a Drake spatial Jacobian ([ω; v]) reordered to [v; ω].
TRANSLATION_FIRST = np.array([3, 4, 5, 0, 1, 2])
NUM_BASE = 3
NUM_ARM = 7
NUM_DOF = NUM_BASE + NUM_ARM


class RobotModel:
    """Dynamics and kinematics of the controller plant at one state (q, v)."""

    def __init__(self, controller_plant: MocaControllerPlant | None = None):
        self._cp = controller_plant or MakeMocaControllerPlant()
        plant = self._cp.plant
        self.plant = plant
        self._context = plant.CreateDefaultContext()
        self._scratch = plant.CreateDefaultContext()  # for C(q, q̇)u and J̇u
        self._ee = self._cp.ee_frame
        self._world = plant.world_frame()
        self._base_frame = plant.GetFrameByName("base_link")
        self._arm_base_frame = plant.GetFrameByName("panda_link0")
        self._q = np.zeros(NUM_DOF)
        self._v = np.zeros(NUM_DOF)
        self._state = np.zeros(2 * NUM_DOF)
        self._v_arm_only = np.zeros(NUM_DOF)
        self.arm_effort_limits = ArmEffortLimits(plant)
        self.arm_velocity_limits = np.array([j.velocity_upper_limits()[0] for j in self._cp.arm_joints])

    @property
    def controller_plant(self) -> MocaControllerPlant:
        return self._cp

    @property
    def compiled(self):
        """The same model's compiled evaluation (moca_drake.robot.compiled_model.CompiledChain),
        built on first use and shared by every RobotModel of this controller plant."""
        chain = getattr(self._cp, "_compiled_chain", None)
        if chain is None:
            chain = CompiledChain(self._cp)
            self._cp._compiled_chain = chain
        return chain

    def SetState(self, q: np.ndarray, v: np.ndarray) -> None:
        self._q[:] = q
        self._v[:] = v
        self._state[:NUM_DOF] = q
        self._state[NUM_DOF:] = v
        self.plant.SetPositionsAndVelocities(self._context, self._state)

    def SetStateVector(self, x: np.ndarray) -> None:
        """SetState from the stacked (q, v) (20)."""
        self._state[:] = x
        self._q[:] = x[:NUM_DOF]
        self._v[:] = x[NUM_DOF:]
        self.plant.SetPositionsAndVelocities(self._context, self._state)

    # --- dynamics -------------------------------------------------------------------------------
    def MassMatrix(self) -> np.ndarray:
        """M(q), 10 x 10 (the arm block M[3:, 3:] is the arm's own M_r(q_r))."""
        return self.plant.CalcMassMatrix(self._context)

    def Gravity(self) -> np.ndarray:
        """g(q) of Eq. (1): the generalized gravity force to be compensated (10)."""
        return -self.plant.CalcGravityGeneralizedForces(self._context)

    def Bias(self) -> np.ndarray:
        """C(q, q̇)q̇ (10)."""
        return self.plant.CalcBiasTerm(self._context)

    def ArmCoriolisTimes(self, u_arm: np.ndarray) -> np.ndarray:
        """C_r(q_r, q̇_r) u for the arm alone (7), with the Christoffel-consistent Coriolis matrix
        (Ṁ_r - 2C_r skew), the base's motion left out as Eq. (6) neglects it.

        C(q, q̇)q̇ is quadratic in q̇ with symmetric Christoffel coefficients, so by polarization
        C(q, q̇)u = [b(q̇ + u) - b(q̇ - u)] / 4 exactly, where b(w) = C(q, w)w is the bias term.
        """
        w = self._v_arm_only
        w[:NUM_BASE] = 0.0
        c = self._context  # same positions: the position kinematics stay cached
        w[NUM_BASE:] = self._v[NUM_BASE:] + u_arm
        self.plant.SetVelocities(c, w)
        b_plus = self.plant.CalcBiasTerm(c)[NUM_BASE:]
        w[NUM_BASE:] = self._v[NUM_BASE:] - u_arm
        self.plant.SetVelocities(c, w)
        b_minus = self.plant.CalcBiasTerm(c)[NUM_BASE:]
        self.plant.SetVelocities(c, self._v)
        return 0.25 * (b_plus - b_minus)

    def ArmCoriolisMatrix(self) -> np.ndarray:
        """C_r(q_r, q̇_r) as a 7 x 7 matrix (from ArmCoriolisTimes on the unit vectors; for tests
        and analysis, not for the 1 kHz path)."""
        e = np.eye(NUM_ARM)
        return np.column_stack([self.ArmCoriolisTimes(e[:, j]) for j in range(NUM_ARM)])

    # --- kinematics -----------------------------------------------------------------------------
    def EndEffectorPose(self):
        """X_WE, the TCP (softhand_grasp) in the world frame: Eq. (13)."""
        return self._ee.CalcPoseInWorld(self._context)

    def EndEffectorPoseInArmBase(self):
        """X_RE: the TCP in the arm's base frame ΣR (panda_link0)."""
        return self._ee.CalcPose(self._context, self._arm_base_frame)

    def ArmBasePose(self):
        """X_WR: ΣR (panda_link0) in the world frame."""
        return self._arm_base_frame.CalcPoseInWorld(self._context)

    # The same quantities as arrays, as moca_drake.robot.controller_model.ModelTerms gives them.
    def EndEffectorPositionQuaternion(self) -> tuple[np.ndarray, np.ndarray]:
        """(p_WE, (w, x, y, z) of R_WE)."""
        X = self.EndEffectorPose()
        return X.translation(), X.rotation().ToQuaternion().wxyz()

    def ArmBaseRotation(self) -> np.ndarray:
        return self.ArmBasePose().rotation().matrix()

    def ArmBasePosition(self) -> np.ndarray:
        return self.ArmBasePose().translation()

    def ArmBaseQuaternion(self) -> np.ndarray:
        return self.ArmBasePose().rotation().ToQuaternion().wxyz()

    def WholeBodyJacobian(self) -> np.ndarray:
        """J_w = [J_m, W J_r] of Eq. (15): 6 x 10, rows [v; ω] of the TCP in the world frame.

        The controller plant's base joints are world x, y and yaw, so the plant's Jacobian with
        respect to q̇ is exactly the derivative of Eq. (14).
        """
        J = self.plant.CalcJacobianSpatialVelocity(
            self._context, JacobianWrtVariable.kV, self._ee, np.zeros(3), self._world, self._world
        )
        return J[TRANSLATION_FIRST]

    def _jacobian_at(self, context) -> np.ndarray:
        J = self.plant.CalcJacobianSpatialVelocity(
            context, JacobianWrtVariable.kV, self._ee, np.zeros(3), self._world, self._world
        )
        return J[TRANSLATION_FIRST]

    def WholeBodyJacobianDotTimes(self, u: np.ndarray, J_now: np.ndarray | None = None, epsilon: float = 1e-7,
                                  v: np.ndarray | None = None) -> np.ndarray:
        """J̇_w(q, v) u (6) by a forward difference of J_w along v (the state's q̇ unless given):
        (J(q + h v) - J(q)) u / h, h = ε/|v|; ``J_now`` is J_w(q) if already computed. (J̇u is
        bilinear but not symmetric in (v, u), so the bias acceleration J̇q̇ cannot give it; the
        compiled chain computes it exactly, moca_drake.robot.compiled_model.)
        """
        v = self._v if v is None else np.asarray(v, float)
        speed = math.sqrt(v.dot(v))
        if speed == 0.0:
            return np.zeros(6)
        h = epsilon / speed
        s = self._scratch
        self.plant.SetPositions(s, self._q + h * v)
        J_plus = self._jacobian_at(s)
        J0 = self.WholeBodyJacobian() if J_now is None else J_now
        return (J_plus - J0) @ u / h

"""The arm's Cartesian impedance controller of the Locomotion mode (Section IV-A)."""

from dataclasses import dataclass

import numpy as np

from moca_drake.robot.impedance_law import LAW_ARM
from moca_drake.robot.cartesian_impedance_base import CartesianImpedanceBase, CartesianImpedanceConfig
from moca_drake.robot.impedance import MIN_EIGENVALUE, dynamics_terms, impedance_tick, quaternion_conjugate_product
from moca_drake.robot.controller_model import ModelTerms
from moca_drake.robot.robot_model import NUM_ARM, NUM_BASE, RobotModel


@dataclass
class ArmImpedanceConfig(CartesianImpedanceConfig):
    """Low stiffness by default, "to make it compliant with possible obstacles" (Section III-A)."""

    initial_translational_stiffness: float = 300.0
    initial_rotational_stiffness: float = 20.0


class ArmImpedanceController(CartesianImpedanceBase):
    """Cartesian impedance of the arm alone, holding the TCP pose relative to the arm's base ΣR
    (panda_link0), independently of the base's motion (the Locomotion mode, Section IV-A).

    The law is that of Eq. (8)-(12) with the arm's own model, everything expressed in ΣR: J = J_r
    (6 x 7, the TCP twist relative to ΣR), M = M_r, C = C_r,

        τ_r = g_r + J_rᵀ (Λ ẍ_d + μ ẋ_d - K_d x̃ - D_d x̃̇) + N (-D_n q̇_r - K_n (q_r - q_d,0)),

    where x̃ is the TCP pose error in ΣR. It uses the same mathematics (moca_drake.robot.impedance)
    and limits as the whole-body controller. ``base_virtual_torque`` is always zero: in Locomotion the
    base is driven by the operator's virtual torques alone.

    .. pydrake_system::

        name: ArmImpedanceController
        input_ports:
        - robot_state
        - ee_pose_desired
        - ee_twist_desired
        - ee_acceleration_desired
        - stiffness_desired
        - posture_desired
        - enabled (optional)
        - stop (optional)
        - model_terms (optional)
        output_ports:
        - arm_torque_commanded
        - base_virtual_torque
        - fault
        - stiffness

    Here ``ee_pose_desired`` (x, y, z, qw, qx, qy, qz), the twist, acceleration and stiffness are in ΣR;
    ``posture_desired`` is q_r,d,0 (7).
    """

    def __init__(self, config: ArmImpedanceConfig | None = None, model: RobotModel | None = None):
        config = config or ArmImpedanceConfig()
        super().__init__(config, posture_size=7, model=model)
        self._Kn = np.asarray(config.nullspace_stiffness, float)
        self._Dn = np.asarray(config.nullspace_damping, float)
        self._M_inv = np.zeros((NUM_ARM, NUM_ARM))
        self._law_id = LAW_ARM
        self.set_name("arm_impedance")

    def _control(self, q, v, model, p_RD, q_RD, V_d, A_d, K, posture, g_r, cache=None):
        R_WR = model.ArmBaseRotation()
        J_W = model.WholeBodyJacobian()[:, NUM_BASE:]
        J = np.empty((6, NUM_ARM))
        J[:3] = R_WR.T @ J_W[:3]
        J[3:] = R_WR.T @ J_W[3:]
        M_inv = self._M_inv  # scratch, set from the held M_r⁻¹ below
        M_r_inv, Lambda, D = self._held_dynamics(cache, lambda: dynamics_terms(
            np.ascontiguousarray(model.MassMatrix()[NUM_BASE:, NUM_BASE:]), J, M_inv, K, self._zeta, MIN_EIGENVALUE))
        M_inv[:] = M_r_inv
        p_WE, q_WE = model.EndEffectorPositionQuaternion()
        p_RE = R_WR.T @ (p_WE - model.ArmBasePosition())
        q_RE = quaternion_conjugate_product(model.ArmBaseQuaternion(), q_WE)
        qd = v[NUM_BASE:]
        feedforward = self._zero_wrench
        if V_d.dot(V_d) > 0.0:
            # μ ẋ_d = Λ (J M⁻¹ C u - J̇ u), u = J̄ ẋ_d, with the arm's own J̇ (base held still),
            # rotated into ΣR.
            Minv_JT = M_inv @ J.T
            v_arm = np.concatenate([np.zeros(NUM_BASE), qd])
            if isinstance(model, ModelTerms):  # the 1 kHz path: one compiled call
                feedforward = model.CartesianCoriolisFeedforward(J, V_d, Lambda, Minv_JT, self._zero_base, v=v_arm, R=R_WR.T)
            else:
                u = Minv_JT @ (Lambda @ V_d)
                Cu = model.ArmCoriolisTimes(u)
                Jdot_u_W = model.WholeBodyJacobianDotTimes(np.concatenate([np.zeros(NUM_BASE), u]), v=v_arm)
                Jdot_u = np.concatenate([R_WR.T @ Jdot_u_W[:3], R_WR.T @ Jdot_u_W[3:]])
                feedforward = Lambda @ (Minv_JT.T @ Cu - Jdot_u)
        tau = np.empty(NUM_ARM)
        impedance_tick(J, M_inv, K, Lambda, D, p_RE, q_RE, p_RD, np.asarray(q_RD, float), self._angle_axis,
                       self._max_position_error, self._max_orientation_error, J, qd, V_d, A_d, feedforward, qd,
                       q[NUM_BASE:], posture, self._Kn, self._Dn, tau)
        return g_r + tau, self._zero_base

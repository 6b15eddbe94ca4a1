"""The whole-body Cartesian impedance controller of Section II-C (Eq. 6-15)."""

from dataclasses import dataclass, field

import numpy as np

from moca_drake.robot.admittance import AdmittanceConfig
from moca_drake.robot.impedance_law import LAW_COMPENSATED, LAW_DECOUPLED, LAW_WHOLE_BODY
from moca_drake.robot.cartesian_impedance_base import CartesianImpedanceBase, CartesianImpedanceConfig
from moca_drake.robot.robot_model import NUM_BASE, NUM_DOF, RobotModel


@dataclass
class WholeBodyImpedanceConfig(CartesianImpedanceConfig):
    """Settings of the whole-body controller."""

    # True: the whole-body controller of Eq. (6)-(15) over base and arm. False: the paper's
    # "decoupled" comparison (Section VI): Cartesian impedance on the arm alone and nothing from the
    # arm to the base, whose admittance is left to itself.
    coupled: bool = True
    # The base's admittance, whose M_adm and D_adm enter the whole-body model (Eq. 6). Must be the
    # configuration of the Admittance system the base_virtual_torque output drives.
    admittance: AdmittanceConfig = field(default_factory=AdmittanceConfig)
    # Null-space stiffness and damping on the base coordinates (x, y, ψ); zero leaves the
    # redundancy of the base to the admittance's own damping.
    base_nullspace_stiffness: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    base_nullspace_damping: list[float] = field(default_factory=lambda: [20.0, 20.0, 10.0])
    # Off (the paper's law, the reference): Eq. (10)-(12) give the closed loop of Eq. (7) only
    # without null-space motion; with a velocity q̇ outside J's row space (the base moving under
    # D_adm, the arm's self-motion) the task-space error obeys
    #     Λ x̃̈ + (μ + D_d) x̃̇ + K x̃ = F_ext - Λ (J M⁻¹ C - J̇)(I - J̄ J) q̇,
    # since μ is defined through J̄. On: Jᵀ Λ (J M⁻¹ C - J̇)(I - J̄ J) q̇ is added to τ, and Eq. (7)
    # holds for any q̇ (on the model of Eq. 6, with the dynamics terms current).
    nullspace_compensation: bool = False


class WholeBodyImpedanceController(CartesianImpedanceBase):
    """Whole-body Cartesian impedance control of MOCA, Eq. (6)-(15), as a 1 kHz discrete system.

    Model, Eq. (6): q = (q_v, q_r) ∈ R¹⁰, M = diag(M_adm, M_r(q_r)), C = diag(D_adm, C_r(q_r, q̇_r)),
    g = (0, g_r): the base enters through its admittance's virtual inertia and damping (Assumptions 1
    and 2), the arm through the controller plant. Kinematics, Eq. (13)-(15): X_WE(q) and
    J_w = [J_m, W J_r] of the TCP in the world frame. Control, Eq. (8)-(12): with Λ, J̄ = M⁻¹JᵀΛ,
    μ ẋ_d = Λ (J M⁻¹ C u - J̇ u), u = J̄ ẋ_d,

        τ = g + Jᵀ (Λ ẍ_d + μ ẋ_d - K_d x̃ - D_d x̃̇) + N (-D_n q̇ - K_n (q - q_d,0)),

    D_d from the double-diagonalisation design for ``damping_ratio``. This gives Eq. (7) only without
    null-space motion (moca_drake.robot.impedance); ``nullspace_compensation`` adds
    Jᵀ Λ (J M⁻¹ C - J̇)(I - J̄ J) q̇ to the task-space term, and Eq. (7) then holds for any q̇. τ's arm part drives the Panda;
    its base part is the virtual torque τ_vir,v for the admittance (Eq. 5), whose τ_ext,v comes from
    the external-torque observer, as the arm's τ_ext,r comes from physics.

    With ``coupled = False`` (the decoupled baseline), the same law runs on the arm alone (J = W J_r,
    M = M_r, the base's motion counted in ẋ) and the base virtual torque is zero.

    .. pydrake_system::

        name: WholeBodyImpedanceController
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

    ``robot_state`` is (q_v, q_r, q̇_v, q̇_r) (MocaPlant.get_robot_state_output_port);
    ``ee_pose_desired`` the TCP pose in the world frame as (x, y, z, qw, qx, qy, qz); twist [v; ω] and
    acceleration in the world frame; ``stiffness_desired`` K_d (6x6, row-major, [translation;
    rotation], world frame); ``posture_desired`` q_d,0 (10). ``base_virtual_torque`` is
    (F_x, F_y, τ_z) in the world frame; ``stiffness`` the K_d in use.
    """

    def __init__(self, config: WholeBodyImpedanceConfig | None = None, model: RobotModel | None = None):
        config = config or WholeBodyImpedanceConfig()
        super().__init__(config, posture_size=NUM_DOF, model=model)
        self._coupled = bool(config.coupled)
        self._m_adm = np.asarray(config.admittance.mass, float)
        self._d_adm = np.asarray(config.admittance.damping, float)
        self._Kn = np.concatenate([config.base_nullspace_stiffness, config.nullspace_stiffness])
        self._Dn = np.concatenate([config.base_nullspace_damping, config.nullspace_damping])
        if not self._coupled:
            self._Kn, self._Dn = self._Kn[NUM_BASE:], self._Dn[NUM_BASE:]
        self._compensate = bool(config.nullspace_compensation)
        self._law_id = (LAW_WHOLE_BODY if self._coupled else LAW_DECOUPLED) + (LAW_COMPENSATED if self._compensate else 0)
        self._Kn, self._Dn = np.ascontiguousarray(self._Kn, float), np.ascontiguousarray(self._Dn, float)
        self.set_name("whole_body_impedance" if self._coupled else "decoupled_impedance")

    @property
    def coupled(self) -> bool:
        return self._coupled

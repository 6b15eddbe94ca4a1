"""The arm's Cartesian impedance controller of the Locomotion mode (Section IV-A)."""

from dataclasses import dataclass

import numpy as np

from moca_drake.robot.impedance_law import LAW_ARM
from moca_drake.robot.cartesian_impedance_base import CartesianImpedanceBase, CartesianImpedanceConfig
from moca_drake.robot.robot_model import RobotModel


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
        self._law_id = LAW_ARM
        self.set_name("arm_impedance")

"""An oracle of the Cartesian impedance laws, written from the paper's equations and the model
files alone: it imports nothing of moca_drake.

Wu et al., RA-L 2019, Eq. (6)-(15), on the model of Eq. (6): q = (q_v, q_r) ∈ R¹⁰,
M = diag(M_adm, M_r), C = diag(D_adm, C_r), g = (0, g_r), the TCP's world twist J_w q̇ with
J_w = [J_m, W J_r] (Eq. 13-15), and

    τ = g + Jᵀ (Λ ẍ_d + μ ẋ_d - K x̃ - D_d x̃̇) + N (-D_n q̇ - K_n (q - q_d,0)),          (10)-(11)
    Λ = (J M⁻¹ Jᵀ)⁻¹,  J̄ = M⁻¹ Jᵀ Λ,  μ = Λ (J M⁻¹ C - J̇) J̄,  N = I - Jᵀ J̄ᵀ,       (8)-(9), (12)

D_d by the double diagonalisation (K v = λ Λ v, Vᵀ Λ V = I: D_d = V⁻ᵀ diag(2 ζ √λ) V⁻¹), x̃ the
TCP's pose error (position, then the angle-axis vector of R_E R_Dᵀ), x̃̇ = J_w q̇ - ẋ_d.

The rigid-body terms are Pinocchio's, on a URDF assembled here from models/moca: the Panda
(panda_arm.urdf, its drives' reflected inertia ρ = rotor_inertia · gear_ratio² as the armature)
and the SoftHand (softhand.urdf) on the flange turned -45° about z (models/moca.dmd.yaml), its
fingers fixed open as its servo holds them: the synergy joint 0.02 rad inside its lower limit and
the thumb at 0.8 times that (the tendon's ratio, softhand.urdf's header). C_r is the Christoffel
form, Γ_ijk = ½(∂M_ij/∂q_k + ∂M_ik/∂q_j - ∂M_jk/∂q_i), from central differences of Pinocchio's
crba; J̇ is a central difference of J_w along q̇. The arm's base ΣR sits on the base at
summit_xl_steel.urdf's base_yaw and arm_mount_joint origins.

Not modelled: the controllers' limits (torque rate, saturation, speed limits, the pose error's
saturation, the stiffness clamp) and the floor of Λ's inverse near a singularity: tests set the
limits out of reach or keep the state inside them.
"""

import math
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import scipy.linalg

MODELS = Path(__file__).resolve().parents[1] / "models" / "moca"
ARM_JOINTS = [f"panda_joint{i}" for i in range(1, 8)]
TCP = "softhand_grasp"
HAND_YAW = -math.pi / 4  # models/moca.dmd.yaml: the hand's weld to panda_link8
SYNERGY_OPEN = 0.02  # rad: the servo's margin inside the synergy joint's lower limit (0)
THUMB_RATIO = 0.8  # thumb angle per synergy angle (softhand.urdf's header)


def _strip(tree: ET.Element) -> None:
    for link in tree.iter("link"):
        for child in list(link):
            if child.tag in ("visual", "collision"):
                link.remove(child)


def _origin(joint: ET.Element) -> tuple[np.ndarray, np.ndarray]:
    o = joint.find("origin")
    xyz = np.zeros(3) if o is None else np.array([float(s) for s in o.get("xyz", "0 0 0").split()])
    rpy = np.zeros(3) if o is None else np.array([float(s) for s in o.get("rpy", "0 0 0").split()])
    return xyz, rpy


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def _rpy_matrix(rpy) -> np.ndarray:
    r, p, y = rpy
    return _rot([0, 0, 1], y) @ _rot([0, 1, 0], p) @ _rot([1, 0, 0], r)


def _matrix_rpy(R) -> np.ndarray:
    p = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    return np.array([math.atan2(R[2, 1], R[2, 2]), p, math.atan2(R[1, 0], R[0, 0])])


def arm_and_hand_urdf() -> str:
    """The Panda with the SoftHand on its flange, fingers fixed open, as one URDF string."""
    def read(name):  # without the transmissions (drake: elements, a prefix ElementTree cannot bind)
        return ET.fromstring(re.sub(r"<transmission\b.*?</transmission>", "", (MODELS / name).read_text(), flags=re.S))

    arm, hand = read("panda_arm.urdf"), read("softhand.urdf")
    for tree in (arm, hand):
        _strip(tree)
    locked = {"softhand_synergy_joint": SYNERGY_OPEN, "softhand_thumb_joint": THUMB_RATIO * SYNERGY_OPEN}
    for element in hand:
        if element.tag == "joint" and element.get("name") in locked:
            xyz, rpy = _origin(element)
            axis = np.array([float(s) for s in element.find("axis").get("xyz").split()])
            R = _rpy_matrix(rpy) @ _rot(axis, locked[element.get("name")])
            for child in list(element):
                if child.tag in ("axis", "limit", "origin"):
                    element.remove(child)
            element.set("type", "fixed")
            ET.SubElement(element, "origin", xyz=" ".join(f"{c:.17g}" for c in xyz), rpy=" ".join(f"{c:.17g}" for c in _matrix_rpy(R)))
        if element.tag in ("link", "joint"):
            arm.append(element)
    mount = ET.SubElement(arm, "joint", name="softhand_mount", type="fixed")
    ET.SubElement(mount, "parent", link="panda_link8")
    ET.SubElement(mount, "child", link="softhand_palm")
    ET.SubElement(mount, "origin", xyz="0 0 0", rpy=f"0 0 {HAND_YAW!r}")
    return ET.tostring(arm, encoding="unicode")


def reflected_inertia() -> np.ndarray:
    """ρ_i = rotor_inertia · gear_ratio² of each arm joint's actuator in panda_arm.urdf."""
    text = (MODELS / "panda_arm.urdf").read_text()
    rho = []
    for name in ARM_JOINTS:
        block = re.search(rf'<joint name="{name}">.*?</transmission>', text, flags=re.S).group(0)
        ratio = float(re.search(r'gear_ratio value="([^"]+)"', block).group(1))
        rotor = float(re.search(r'rotor_inertia value="([^"]+)"', block).group(1))
        rho.append(rotor * ratio ** 2)
    return np.array(rho)


def arm_base_offsets() -> tuple[np.ndarray, np.ndarray]:
    """(the base_yaw joint's origin in the odometry frame's x-y plane lifted, the arm mount in
    base_link): ΣR's origin is p = (x, y, 0) + o_yaw + Rz(ψ) o_mount, its axes Rz(ψ)."""
    base = ET.parse(MODELS / "summit_xl_steel.urdf").getroot()
    joints = {j.get("name"): j for j in base.findall("joint")}  # not those of <transmission>
    o_yaw, rpy_yaw = _origin(joints["base_yaw"])
    o_mount, rpy_mount = _origin(joints["arm_mount_joint"])
    assert not rpy_yaw.any() and not rpy_mount.any(), "the oracle assumes unrotated base joints"
    return o_yaw, o_mount


@dataclass
class Gains:
    """What the law needs besides the model: the base's admittance (Eq. 5; whole-body only), the
    damping ratios of the six Cartesian modes, and the null-space gains (base first for the
    whole-body law)."""
    admittance_mass: np.ndarray = field(default_factory=lambda: np.ones(3))
    admittance_damping: np.ndarray = field(default_factory=lambda: np.zeros(3))
    damping_ratio: np.ndarray = field(default_factory=lambda: np.ones(6))
    nullspace_stiffness: np.ndarray = field(default_factory=lambda: np.zeros(10))
    nullspace_damping: np.ndarray = field(default_factory=lambda: np.zeros(10))


class Oracle:
    """The laws on Pinocchio's model of the arm and hand (see the module docstring)."""

    def __init__(self, armature: bool = True):
        import pinocchio as pin

        self.pin = pin
        self.model = pin.buildModelFromXML(arm_and_hand_urdf())
        if armature:
            self.model.armature = reflected_inertia()
        assert np.allclose(self.model.gravity.linear, [0.0, 0.0, -9.81])  # Drake's too
        self.data = self.model.createData()
        self.tcp = self.model.getFrameId(TCP)
        self.o_yaw, self.o_mount = arm_base_offsets()

    # The arm (fixed base, ΣR = panda_link0 = Pinocchio's world).
    def mass_matrix(self, q_r) -> np.ndarray:
        M = self.pin.crba(self.model, self.data, np.asarray(q_r, float))
        return np.triu(M) + np.triu(M, 1).T

    def gravity(self, q_r) -> np.ndarray:
        return self.pin.computeGeneralizedGravity(self.model, self.data, np.asarray(q_r, float))

    def coriolis(self, q_r, v_r, h: float = 1e-6) -> np.ndarray:
        """C_r(q_r, q̇_r) from the Christoffel symbols of M_r."""
        q_r = np.asarray(q_r, float)
        dM = np.zeros((7, 7, 7))
        for k in range(7):
            e = np.zeros(7)
            e[k] = h
            dM[:, :, k] = (self.mass_matrix(q_r + e) - self.mass_matrix(q_r - e)) / (2 * h)
        gamma = 0.5 * (dM + dM.transpose(0, 2, 1) - dM.transpose(2, 0, 1))
        return np.einsum("ijk,k->ij", gamma, np.asarray(v_r, float))

    def tcp_in_arm_base(self, q_r) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_RE, R_RE, J_r) with J_r = [v; ω] in ΣR."""
        pin, q_r = self.pin, np.asarray(q_r, float)
        pin.forwardKinematics(self.model, self.data, q_r)
        pin.updateFramePlacements(self.model, self.data)
        X = self.data.oMf[self.tcp]
        J = pin.computeFrameJacobian(self.model, self.data, q_r, self.tcp, pin.LOCAL_WORLD_ALIGNED)
        return np.array(X.translation), np.array(X.rotation), np.array(J)

    # The whole body, Eq. (13)-(15).
    def arm_base_pose(self, q) -> tuple[np.ndarray, np.ndarray]:
        Rz = _rot([0, 0, 1], q[2])
        return np.array([q[0], q[1], 0.0]) + self.o_yaw + Rz @ self.o_mount, Rz

    def tcp_in_world(self, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(p_WE, R_WE, J_w): J_w = [J_m, W J_r], W = diag(Rz(ψ), Rz(ψ)), J_m the TCP's twist per
        unit of base x, y and yaw (the yaw axis through (x, y))."""
        q = np.asarray(q, float)
        p_WR, Rz = self.arm_base_pose(q)
        p_RE, R_RE, J_r = self.tcp_in_arm_base(q[3:])
        p_WE = p_WR + Rz @ p_RE
        J_m = np.zeros((6, 3))
        J_m[0, 0] = J_m[1, 1] = 1.0
        J_m[:3, 2] = np.cross([0.0, 0.0, 1.0], p_WE - np.array([q[0], q[1], 0.0]))
        J_m[5, 2] = 1.0
        W = scipy.linalg.block_diag(Rz, Rz)
        return p_WE, Rz @ R_RE, np.hstack([J_m, W @ J_r])

    def jacobian_dot(self, q, v, h: float = 1e-6) -> np.ndarray:
        q, v = np.asarray(q, float), np.asarray(v, float)
        return (self.tcp_in_world(q + h * v)[2] - self.tcp_in_world(q - h * v)[2]) / (2 * h)

    # The law.
    @staticmethod
    def pose_error(p_E, R_E, p_D, R_D) -> np.ndarray:
        """x̃: p_E - p_D, then the angle-axis vector of R_E R_Dᵀ."""
        R = R_E @ R_D.T
        angle = math.acos(max(-1.0, min(1.0, 0.5 * (np.trace(R) - 1.0))))
        w = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
        axis = w / np.linalg.norm(w) if angle > 1e-12 else np.zeros(3)
        return np.concatenate([p_E - p_D, angle * axis])

    @staticmethod
    def damping(Lambda, K, zeta) -> np.ndarray:
        lam, V = scipy.linalg.eigh(K, Lambda)  # ascending λ; ζ given in that order
        V_inv = np.linalg.inv(V)
        return V_inv.T @ np.diag(2.0 * np.asarray(zeta) * np.sqrt(np.maximum(lam, 0.0))) @ V_inv

    @staticmethod
    def _task(J, M_inv, C, J_dot, K, zeta, x_err, xd_err, V_d, A_d, qd, compensate):
        """Jᵀ (Λ ẍ_d + μ ẋ_d - K x̃ - D_d x̃̇) [+ Jᵀ Λ (J M⁻¹ C - J̇)(I - J̄ J) q̇], and N."""
        Lambda = np.linalg.inv(J @ M_inv @ J.T)
        J_bar = M_inv @ J.T @ Lambda
        mu = Lambda @ (J @ M_inv @ C - J_dot) @ J_bar
        D = Oracle.damping(Lambda, K, zeta)
        F = Lambda @ A_d + mu @ V_d - K @ x_err - D @ xd_err
        if compensate:
            F = F + Lambda @ (J @ M_inv @ C - J_dot) @ (np.eye(J.shape[1]) - J_bar @ J) @ qd
        N = np.eye(J.shape[1]) - J.T @ J_bar.T
        return J.T @ F, N

    def whole_body(self, q, v, p_D, R_D, V_d, A_d, K, posture, gains: Gains, coupled=True, compensate=False):
        """(τ_r with gravity, the base virtual torque τ_v) of the whole-body law, or of the
        decoupled baseline (coupled=False: the same law on the arm alone, J = W J_r, M = M_r,
        C = C_r, the base's torque zero). World frame; ``posture`` and the gains over all 10."""
        q, v = np.asarray(q, float), np.asarray(v, float)
        p_E, R_E, J_w = self.tcp_in_world(q)
        J_dot = self.jacobian_dot(q, v)
        M_r, C_r, g_r = self.mass_matrix(q[3:]), self.coriolis(q[3:], v[3:]), self.gravity(q[3:])
        x_err, xd_err = self.pose_error(p_E, R_E, p_D, R_D), J_w @ v - V_d
        Kn, Dn = np.asarray(gains.nullspace_stiffness, float), np.asarray(gains.nullspace_damping, float)
        if coupled:
            M = scipy.linalg.block_diag(np.diag(gains.admittance_mass), M_r)
            C = scipy.linalg.block_diag(np.diag(gains.admittance_damping), C_r)
            task, N = self._task(J_w, np.linalg.inv(M), C, J_dot, K, gains.damping_ratio, x_err, xd_err,
                                 V_d, A_d, v, compensate)
            tau = task + N @ (-Dn * v - Kn * (q - posture))
            return g_r + tau[3:], tau[:3]
        J, qd = J_w[:, 3:], v[3:]
        task, N = self._task(J, np.linalg.inv(M_r), C_r, J_dot[:, 3:], K, gains.damping_ratio, x_err, xd_err,
                             V_d, A_d, qd, compensate)
        tau = task + N @ (-Dn[3:] * qd - Kn[3:] * (q[3:] - posture[3:]))
        return g_r + tau, np.zeros(3)

    def arm(self, q_r, v_r, p_D, R_D, V_d, A_d, K, posture, gains: Gains):
        """τ_r with gravity of the arm's own Cartesian impedance in ΣR (the base held still):
        the pose, twist and acceleration references in ΣR, the null-space gains over the arm's 7."""
        q_r, v_r = np.asarray(q_r, float), np.asarray(v_r, float)
        p_E, R_E, J = self.tcp_in_arm_base(q_r)
        h = 1e-6
        J_dot = (self.tcp_in_arm_base(q_r + h * v_r)[2] - self.tcp_in_arm_base(q_r - h * v_r)[2]) / (2 * h)
        M_r, C_r, g_r = self.mass_matrix(q_r), self.coriolis(q_r, v_r), self.gravity(q_r)
        x_err, xd_err = self.pose_error(p_E, R_E, p_D, R_D), J @ v_r - V_d
        task, N = self._task(J, np.linalg.inv(M_r), C_r, J_dot, K, gains.damping_ratio, x_err, xd_err,
                             V_d, A_d, v_r, False)
        Kn, Dn = np.asarray(gains.nullspace_stiffness, float), np.asarray(gains.nullspace_damping, float)
        return g_r + task + N @ (-Dn * v_r - Kn * (q_r - posture))

"""The operator's right arm for tele-impedance: 7 joint angles from motion capture, the arm
Jacobian J_a and a muscle model with its muscle Jacobian J_musc (Eq. 17).

Joints (right arm, in the T8 frame: x forward, y left, z up; N-pose: arm hanging):
    q1 shoulder flexion (about -y), q2 shoulder abduction (about -x), q3 humeral rotation (about the
    upper arm's long axis z), q4 elbow flexion (about -y), q5 forearm pronation (about the forearm's
    long axis z), q6 wrist flexion (about -y), q7 wrist deviation (about x).
So R_UA = R_T8 R_y(-q1) R_x(-q2) R_z(q3) (the RightShoulder segment, the clavicle, is taken as part
of the trunk), R_FA = R_UA R_y(-q4) R_z(q5), R_H = R_FA R_y(-q6) R_x(q7). The joint angles are read
back from the MVN segment orientations by the matching intrinsic Euler decompositions.

Muscles: straight lines of action between an origin and an insertion fixed in a segment (trunk,
upper arm, forearm, hand), 16 muscles or compartments spanning the shoulder, elbow, forearm and
wrist, with attachment points placed after the upper-limb model of Holzbaur, Murray & Delp (Ann.
Biomed. Eng. 33(6), 2005) and scaled to the subject's arm. Their coordinates are approximations
(the model's exact points could not be retrieved): they give moment arms of the right sign and of
the order of centimetres, which is what the stiffness geometry depends on. l(q) = |p_ins - p_orig|,
J_musc = ∂l/∂q, analytic: ∂l/∂q_i = û · (ω_i × (p_ins - p_i)) - û · (ω_i × (p_orig - p_i)) for
the points distal to joint i.
"""

from dataclasses import dataclass
import math

from numba import njit
import numpy as np

from moca_drake.human.body_model import INDEX, BodyModel

NUM_ARM_JOINTS = 7
ARM_JOINTS = ("shoulder_flexion", "shoulder_abduction", "humeral_rotation", "elbow_flexion",
              "forearm_pronation", "wrist_flexion", "wrist_deviation")
# Joint axes in the frame of the segment they rotate (see the module docstring).
_AXES = np.array([[0, -1, 0], [-1, 0, 0], [0, 0, 1], [0, -1, 0], [0, 0, 1], [0, -1, 0], [1, 0, 0]], float)
TRUNK, UPPER_ARM, FOREARM, HAND = 0, 1, 2, 3

#: (name, origin segment, origin point, insertion segment, insertion point, stiffness at full
#: co-contraction in N/m). Points in metres for a 1.75 m subject, relative to the segment's
#: proximal joint (trunk points relative to the shoulder joint), N-pose axes.
MUSCLES = (
    ("deltoid_anterior", TRUNK, (0.035, 0.02, 0.02), UPPER_ARM, (0.015, 0.0, -0.12), 60000.0),
    ("deltoid_middle", TRUNK, (0.0, -0.02, 0.035), UPPER_ARM, (0.0, -0.02, -0.12), 80000.0),
    ("deltoid_posterior", TRUNK, (-0.05, 0.02, 0.02), UPPER_ARM, (-0.015, 0.0, -0.12), 50000.0),
    ("pectoralis_major", TRUNK, (0.07, 0.14, -0.06), UPPER_ARM, (0.015, 0.01, -0.07), 70000.0),
    ("latissimus_dorsi", TRUNK, (-0.09, 0.12, -0.25), UPPER_ARM, (-0.005, 0.015, -0.07), 60000.0),
    ("infraspinatus", TRUNK, (-0.07, 0.06, -0.02), UPPER_ARM, (-0.01, -0.025, -0.02), 40000.0),
    ("subscapularis", TRUNK, (-0.04, 0.08, -0.04), UPPER_ARM, (0.02, 0.02, -0.02), 40000.0),
    ("biceps_long", TRUNK, (0.015, 0.0, 0.025), FOREARM, (0.03, -0.005, -0.045), 45000.0),
    ("biceps_short", TRUNK, (0.035, 0.03, -0.01), FOREARM, (0.03, 0.005, -0.045), 35000.0),
    ("triceps_long", TRUNK, (-0.02, 0.0, -0.03), FOREARM, (-0.025, 0.0, 0.02), 60000.0),
    ("triceps_lateral", UPPER_ARM, (-0.015, -0.01, -0.10), FOREARM, (-0.025, 0.0, 0.02), 50000.0),
    ("brachialis", UPPER_ARM, (0.015, 0.0, -0.17), FOREARM, (0.015, 0.0, -0.03), 50000.0),
    ("pronator_teres", UPPER_ARM, (0.005, 0.025, -0.18), FOREARM, (0.012, -0.015, -0.13), 30000.0),
    ("supinator", UPPER_ARM, (-0.005, -0.025, -0.185), FOREARM, (0.012, 0.015, -0.06), 25000.0),
    ("wrist_flexors", UPPER_ARM, (0.005, 0.02, -0.185), HAND, (0.018, 0.005, -0.03), 30000.0),
    ("wrist_extensors", UPPER_ARM, (-0.005, -0.02, -0.185), HAND, (-0.018, -0.005, -0.03), 30000.0),
    ("flexor_carpi_ulnaris", FOREARM, (0.0, 0.02, -0.06), HAND, (0.005, 0.025, -0.03), 20000.0),
    ("extensor_carpi_radialis", FOREARM, (0.0, -0.02, -0.06), HAND, (-0.005, -0.025, -0.03), 20000.0),
)
NUM_MUSCLES = len(MUSCLES)
REFERENCE_HEIGHT = 1.75


def _rot(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rotation by ``angle`` about a principal axis (±x, ±y or ±z), in closed form."""
    a0, a1, a2 = abs(axis[0]), abs(axis[1]), abs(axis[2])
    k = 0 if a0 >= a1 and a0 >= a2 else (1 if a1 >= a2 else 2)
    c, s = math.cos(angle), math.sin(angle) if axis[k] > 0 else -math.sin(angle)
    if k == 0:
        return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])
    if k == 1:
        return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _euler_yxz(R: np.ndarray):
    """(a, b, c) with R = R_y(a) R_x(b) R_z(c)."""
    b = math.asin(max(-1.0, min(1.0, -R[1, 2])))
    return math.atan2(R[0, 2], R[2, 2]), b, math.atan2(R[1, 0], R[1, 1])


def _skew(w: np.ndarray) -> np.ndarray:
    """(n, 3) vectors to (n, 3, 3) cross-product matrices."""
    S = np.zeros(w.shape[:-1] + (3, 3))
    S[..., 0, 1], S[..., 0, 2], S[..., 1, 2] = -w[..., 2], w[..., 1], -w[..., 0]
    S[..., 1, 0], S[..., 2, 0], S[..., 2, 1] = w[..., 2], -w[..., 1], w[..., 0]
    return S


@dataclass
class ArmGeometry:
    upper_arm: float
    forearm: float
    hand_center: float  # wrist to the hand's centre, the endpoint
    scale: float  # subject height / 1.75 m, for the muscle points


def MakeArmGeometry(body: BodyModel) -> ArmGeometry:
    return ArmGeometry(upper_arm=body.segment_length("RightUpperArm"), forearm=body.segment_length("RightForeArm"),
                       hand_center=0.5 * body.segment_length("RightHand"), scale=body.subject.height / REFERENCE_HEIGHT)


def ArmJointAngles(R_T8: np.ndarray, R_UA: np.ndarray, R_FA: np.ndarray, R_H: np.ndarray) -> np.ndarray:
    """The 7 joint angles from the world orientations of T8 and the right arm's segments."""
    a, b, c = _euler_yxz(R_T8.T @ R_UA)
    e, _, f = _euler_yxz(R_UA.T @ R_FA)
    g, h, _ = _euler_yxz(R_FA.T @ R_H)
    return np.array([-a, -b, c, -e, f, -g, h])


@njit(cache=True)
def _euler_yxz_compiled(R):
    """_euler_yxz compiled (the same arithmetic), for finite R."""
    b = math.asin(max(-1.0, min(1.0, -R[1, 2])))
    return math.atan2(R[0, 2], R[2, 2]), b, math.atan2(R[1, 0], R[1, 1])


@njit(cache=True)
def _arm_joint_angles(R_T8, R_UA, R_FA, R_H):
    """ArmJointAngles compiled (the same products, BLAS calls as numpy's)."""
    a, b, c = _euler_yxz_compiled(R_T8.T @ R_UA)
    e, _, f = _euler_yxz_compiled(R_UA.T @ R_FA)
    g, h, _ = _euler_yxz_compiled(R_FA.T @ R_H)
    q = np.empty(7)
    q[0], q[1], q[2], q[3], q[4], q[5], q[6] = -a, -b, c, -e, f, -g, h
    return q


def ArmSegmentRotations(q: np.ndarray, R_T8: np.ndarray = np.eye(3)):
    """(R_UA, R_FA, R_H) in the world from the joint angles (inverse of ArmJointAngles)."""
    R_UA = R_T8 @ _rot(_AXES[0], q[0]) @ _rot(_AXES[1], q[1]) @ _rot(_AXES[2], q[2])
    R_FA = R_UA @ _rot(_AXES[3], q[3]) @ _rot(_AXES[4], q[4])
    R_H = R_FA @ _rot(_AXES[5], q[5]) @ _rot(_AXES[6], q[6])
    return R_UA, R_FA, R_H


@njit(cache=True)
def _axis_rotation(axis, angle):
    """Rotation by ``angle`` about a unit axis (Rodrigues), for the kernel below."""
    c, s = math.cos(angle), math.sin(angle)
    x, y, z = axis[0], axis[1], axis[2]
    C = 1.0 - c
    R = np.empty((3, 3))
    R[0, 0], R[0, 1], R[0, 2] = c + x * x * C, x * y * C - z * s, x * z * C + y * s
    R[1, 0], R[1, 1], R[1, 2] = y * x * C + z * s, c + y * y * C, y * z * C - x * s
    R[2, 0], R[2, 1], R[2, 2] = z * x * C - y * s, z * y * C + x * s, c + z * z * C
    return R


@njit(cache=True)
def _mv3(R, v):
    """R v for a 3 x 3 R (written out: numba's @ calls BLAS, whose call costs more than 9 products)."""
    out = np.empty(3)
    for a in range(3):
        out[a] = R[a, 0] * v[0] + R[a, 1] * v[1] + R[a, 2] * v[2]
    return out


@njit(cache=True)
def _mm3(A, B):
    """A B for 3 x 3 matrices, written out (see _mv3)."""
    out = np.empty((3, 3))
    for a in range(3):
        for b in range(3):
            out[a, b] = A[a, 0] * B[0, b] + A[a, 1] * B[1, b] + A[a, 2] * B[2, b]
    return out


@njit(cache=True)
def _cross_dot(u, w, d):
    """u · (w × d)."""
    return (u[0] * (w[1] * d[2] - w[2] * d[1]) + u[1] * (w[2] * d[0] - w[0] * d[2])
            + u[2] * (w[0] * d[1] - w[1] * d[0]))


@njit(cache=True)
def _endpoint_stiffness(q, a_cc, R_T8, p_sh, lengths, axes_local, origin_seg, origin, insert_seg, insert,
                        muscle_stiffness, moves_origin, moves_insert, rcond):
    """Eq. (17) in one native call: the arm's frames (ArmModel.frames), J_a, J_musc
    (ArmModel.muscle_lengths_and_jacobian) and K̂_h = J_a⁺ᵀ (J_muscᵀ a_cc K_syn J_musc) J_a⁺."""
    # Frames: the rotation after each joint, the joint axes in the world and the joint points.
    Rj = np.empty((8, 3, 3))
    Rj[0] = R_T8
    axes = np.empty((7, 3))
    for j in range(7):
        axes[j] = _mv3(Rj[j], axes_local[j])
        Rj[j + 1] = _mm3(Rj[j], _axis_rotation(axes_local[j], q[j]))
    seg_R = np.empty((4, 3, 3))
    seg_R[0], seg_R[1], seg_R[2], seg_R[3] = R_T8, Rj[3], Rj[5], Rj[7]
    down = np.zeros(3)
    down[2] = -lengths[0]
    p_elbow = p_sh + _mv3(Rj[3], down)
    down[2] = -lengths[1]
    p_wrist = p_elbow + _mv3(Rj[5], down)
    down[2] = -lengths[2]
    p_end = p_wrist + _mv3(Rj[7], down)
    points = np.empty((7, 3))
    for j in range(7):
        points[j] = p_sh if j < 3 else (p_elbow if j < 5 else p_wrist)
    seg_O = np.empty((4, 3))
    seg_O[0], seg_O[1], seg_O[2], seg_O[3] = p_sh, p_sh, p_elbow, p_wrist
    J_a = np.empty((3, 7))
    for j in range(7):
        r = p_end - points[j]
        w = axes[j]
        J_a[0, j] = w[1] * r[2] - w[2] * r[1]
        J_a[1, j] = w[2] * r[0] - w[0] * r[2]
        J_a[2, j] = w[0] * r[1] - w[1] * r[0]
    m = origin.shape[0]
    J_m = np.empty((m, 7))
    for k in range(m):
        p_o = seg_O[origin_seg[k]] + _mv3(seg_R[origin_seg[k]], origin[k])
        p_i = seg_O[insert_seg[k]] + _mv3(seg_R[insert_seg[k]], insert[k])
        d = p_i - p_o
        u = d / math.sqrt(d.dot(d))
        for j in range(7):
            w = axes[j]
            J_m[k, j] = (_cross_dot(u, w, p_i - points[j]) * moves_insert[j, k]
                         - _cross_dot(u, w, p_o - points[j]) * moves_origin[j, k])
    # K_joint = J_mᵀ diag(a_cc k) J_m (7 x 7), written out.
    K_joint = np.zeros((7, 7))
    for k in range(m):
        s = a_cc * muscle_stiffness[k]
        for i in range(7):
            si = s * J_m[k, i]
            for j in range(7):
                K_joint[i, j] += si * J_m[k, j]
    J_pinv = np.linalg.pinv(J_a, rcond)
    K = J_pinv.T @ K_joint @ J_pinv
    return 0.5 * (K + K.T)


class ArmModel:
    """Kinematics and muscle geometry of the right arm at one posture."""

    def __init__(self, geometry: ArmGeometry):
        self.geometry = geometry
        s = geometry.scale
        self._origin_seg = np.array([m[1] for m in MUSCLES])
        self._origin = np.array([m[2] for m in MUSCLES]) * s
        self._insert_seg = np.array([m[3] for m in MUSCLES])
        self._insert = np.array([m[4] for m in MUSCLES]) * s
        self.muscle_stiffness = np.array([m[5] for m in MUSCLES])
        first_moved = np.array([1, 1, 1, 2, 2, 3, 3])[:, None]
        self._moves_insert = (self._insert_seg[None, :] >= first_moved).astype(float)
        self._moves_origin = (self._origin_seg[None, :] >= first_moved).astype(float)
        self._lengths = np.array([geometry.upper_arm, geometry.forearm, geometry.hand_center])

    @property
    def kernel_arguments(self) -> tuple:
        """The arm's constant arguments of _endpoint_stiffness after (q, a_cc, R_T8, p_shoulder),
        rcond last excluded: (lengths, axes, origin_seg, origin, insert_seg, insert, muscle_stiffness,
        moves_origin, moves_insert)."""
        return (self._lengths, _AXES, self._origin_seg, self._origin, self._insert_seg, self._insert,
                self.muscle_stiffness, self._moves_origin, self._moves_insert)

    def frames(self, q: np.ndarray, R_T8: np.ndarray = np.eye(3), p_shoulder: np.ndarray = np.zeros(3)):
        """Joint positions (7, 3), world joint axes (7, 3), segment rotations (4) and origins (4),
        and the endpoint (hand centre)."""
        g = self.geometry
        R = [R_T8]
        R1 = R_T8 @ _rot(_AXES[0], q[0])
        R2 = R1 @ _rot(_AXES[1], q[1])
        R_UA = R2 @ _rot(_AXES[2], q[2])
        R4 = R_UA @ _rot(_AXES[3], q[3])
        R_FA = R4 @ _rot(_AXES[4], q[4])
        R6 = R_FA @ _rot(_AXES[5], q[5])
        R_H = R6 @ _rot(_AXES[6], q[6])
        p_elbow = p_shoulder + R_UA @ [0.0, 0.0, -g.upper_arm]
        p_wrist = p_elbow + R_FA @ [0.0, 0.0, -g.forearm]
        p_end = p_wrist + R_H @ [0.0, 0.0, -g.hand_center]
        axes = np.array([R_T8 @ _AXES[0], R1 @ _AXES[1], R2 @ _AXES[2], R_UA @ _AXES[3], R4 @ _AXES[4],
                         R_FA @ _AXES[5], R6 @ _AXES[6]])
        points = np.array([p_shoulder] * 3 + [p_elbow] * 2 + [p_wrist] * 2)
        R += [R_UA, R_FA, R_H]
        origins = [p_shoulder, p_shoulder, p_elbow, p_wrist]
        return points, axes, R, origins, p_end

    def endpoint(self, q, R_T8=np.eye(3), p_shoulder=np.zeros(3)) -> np.ndarray:
        return self.frames(q, R_T8, p_shoulder)[4]

    def jacobian(self, q, R_T8=np.eye(3), p_shoulder=np.zeros(3)) -> np.ndarray:
        """J_a: ∂p_end/∂q (3 x 7) in the world: ω_i × (p_end - p_i)."""
        points, axes, _, _, p_end = self.frames(q, R_T8, p_shoulder)
        return np.einsum("jab,jb->aj", _skew(axes), p_end - points)

    def muscle_lengths_and_jacobian(self, q, R_T8=np.eye(3), p_shoulder=np.zeros(3), frames=None):
        """Muscle lengths l (m,) and J_musc = ∂l/∂q (m x 7)."""
        points, axes, R, origins, _ = frames or self.frames(q, R_T8, p_shoulder)
        R = np.array(R)
        O = np.array(origins)
        p_o = O[self._origin_seg] + np.einsum("mij,mj->mi", R[self._origin_seg], self._origin)
        p_i = O[self._insert_seg] + np.einsum("mij,mj->mi", R[self._insert_seg], self._insert)
        d = p_i - p_o
        length = np.linalg.norm(d, axis=1)
        u = d / length[:, None]
        # Joint j moves the segments from its own onwards: joints 0-2 the upper arm (segment 1) and
        # beyond, 3-4 the forearm (2) and beyond, 5-6 the hand (3).
        S = _skew(axes)  # (7, 3, 3)
        u_S = np.einsum("ma,jab->jmb", u, S)  # û_m · (ω_j × ·)
        dl_i = np.einsum("jmb,jmb->jm", u_S, p_i[None] - points[:, None]) * self._moves_insert
        dl_o = np.einsum("jmb,jmb->jm", u_S, p_o[None] - points[:, None]) * self._moves_origin
        return length, (dl_i - dl_o).T

    def endpoint_stiffness(self, q, a_cc: float, R_T8=np.eye(3), p_shoulder=np.zeros(3),
                           pinv_rcond: float = 1e-6) -> np.ndarray:
        """Eq. (17): K̂_h = J_a⁺ᵀ (J_muscᵀ a_cc K_syn J_musc) J_a⁺, 3 x 3, in the world frame
        (computed by a compiled kernel; ``endpoint_stiffness_reference`` is the same in numpy)."""
        return _endpoint_stiffness(
            np.asarray(q, float), float(a_cc), np.ascontiguousarray(R_T8, dtype=float),
            np.asarray(p_shoulder, float), *self.kernel_arguments, pinv_rcond)

    def endpoint_stiffness_reference(self, q, a_cc: float, R_T8=np.eye(3), p_shoulder=np.zeros(3),
                                     pinv_rcond: float = 1e-6) -> np.ndarray:
        """Eq. (17) assembled from ``frames``, ``jacobian`` and ``muscle_lengths_and_jacobian``."""
        frames = self.frames(q, R_T8, p_shoulder)
        points, axes, _, _, p_end = frames
        J_a = np.einsum("jab,jb->aj", _skew(axes), p_end - points)
        _, J_m = self.muscle_lengths_and_jacobian(q, frames=frames)
        K_joint = J_m.T @ (a_cc * self.muscle_stiffness[:, None] * J_m)
        J_pinv = np.linalg.pinv(J_a, rcond=pinv_rcond)
        K = J_pinv.T @ K_joint @ J_pinv
        return 0.5 * (K + K.T)


def ArmStateFromPoses(positions: np.ndarray, R: np.ndarray):
    """(q, R_T8, p_shoulder) of the right arm from MVN segment positions (23, 3) and orientations."""
    R_T8, R_UA, R_FA, R_H = (R[INDEX[n]] for n in ("T8", "RightUpperArm", "RightForeArm", "RightHand"))
    return ArmJointAngles(R_T8, R_UA, R_FA, R_H), R_T8, positions[INDEX["RightUpperArm"]]

"""The synthetic operator's body in numbers (numba kernels): the segment poses of a lean about the
ankles with the arms at given joint angles, and the damped least-squares IK of the right arm.
"""


import math

from numba import njit
import numpy as np

from moca_drake.human.arm_model import _axis_rotation, _mm3, _mv3
from moca_drake.human.body_model import (
    INDEX, _forward_kinematics,
)
from moca_drake.human.postures import _compose
from moca_drake.rotations import (
    _rotation_log,
    quaternion_into,
    quaternion_to_rotation,
    rotation_exp,
    rotation_log,
)


#: The segments _relative_rotations sets: Pelvis, the feet, the right arm, the left upper arm and forearm.
# The foot points of FootPoints: right heel (Foot), right toe tip (Toe), left heel, left toe tip.
_FOOT_SEGMENTS = np.array([INDEX[n] for n in ("RightFoot", "RightToe", "LeftFoot", "LeftToe")])


_POSE_SEGMENTS = np.array([INDEX[n] for n in ("Pelvis", "RightFoot", "LeftFoot", "RightUpperArm", "RightForeArm",
                                              "RightHand", "LeftUpperArm", "LeftForeArm")], dtype=np.int64)


@njit(cache=True)
def _principal_rotation(k, positive, angle):
    """arm_model._rot for the axis ±e_k: the same closed form."""
    c, s = math.cos(angle), math.sin(angle) if positive else -math.sin(angle)
    R = np.zeros((3, 3))
    if k == 0:
        R[0, 0], R[1, 1], R[1, 2], R[2, 1], R[2, 2] = 1.0, c, -s, s, c
    elif k == 1:
        R[0, 0], R[0, 2], R[1, 1], R[2, 0], R[2, 2] = c, s, 1.0, -s, c
    else:
        R[0, 0], R[0, 1], R[1, 0], R[1, 1], R[2, 2] = c, -s, s, c, 1.0
    return R


@njit(cache=True)
def _relative_rotations(lean_pitch, lean_roll, q, left, segments, rel):
    """The operator's joint rotations (SyntheticOperator._pose): the lean about the ankles (feet
    flat), the right arm's 7 joints (arm_model.py), the left arm hanging or raised; the identity
    elsewhere."""
    for i in range(rel.shape[0]):
        rel[i] = np.eye(3)
    L = _principal_rotation(0, True, lean_roll) @ _principal_rotation(1, True, lean_pitch)
    rel[segments[0]] = L
    rel[segments[1]] = L.T
    rel[segments[2]] = L.T
    rel[segments[3]] = (_principal_rotation(1, False, q[0]) @ _principal_rotation(0, False, q[1])
                        @ _principal_rotation(2, True, q[2]))
    rel[segments[4]] = _principal_rotation(1, False, q[3]) @ _principal_rotation(2, True, q[4])
    rel[segments[5]] = _principal_rotation(1, False, q[5]) @ _principal_rotation(0, True, q[6])
    rel[segments[6]] = _principal_rotation(1, False, left) @ _principal_rotation(0, True, -0.12)
    rel[segments[7]] = _principal_rotation(1, False, 0.25)


@njit(cache=True)
def _operator_pose(lean_pitch, lean_roll, q, left, segments, parent, offsets, heel, toe_tip, feet, p, R):
    """SyntheticOperator._pose: the joint rotations (_relative_rotations), the orientations down
    the tree (postures._compose), the segment origins (body_model._forward_kinematics) and the
    shift that puts the feet's midpoint (heels and toe tips, as FootPoints) under the origin and
    the lowest of them on the floor."""
    rel = np.empty((R.shape[0], 3, 3))
    _relative_rotations(lean_pitch, lean_roll, q, left, segments, rel)
    _compose(parent, rel, np.eye(3), R)
    _forward_kinematics(parent, offsets, np.zeros(3), R, p)
    sx, sy, z_min = 0.0, 0.0, math.inf
    for k in range(4):
        i = feet[k]
        local = heel if k % 2 == 0 else toe_tip
        for a in range(3):
            x = p[i, a] + R[i, a, 0] * local[0] + R[i, a, 1] * local[1] + R[i, a, 2] * local[2]
            if a == 0:
                sx += x
            elif a == 1:
                sy += x
            else:
                z_min = min(z_min, x)
    for i in range(p.shape[0]):
        p[i, 0] -= 0.25 * sx
        p[i, 1] -= 0.25 * sy
        p[i, 2] -= z_min


@njit(cache=True)
def _arm_ik(q, R_T8, wrist_target, R_hand_target, oriented, iterations, damping, max_joint_step, lo, hi, lengths,
            axes_local):
    """SyntheticOperator._ik in one native call: damped least squares on the wrist position
    (relative to the shoulder) and, if ``oriented``, the hand's orientation, with the arm's frames
    of ArmModel.frames (shoulder at the origin)."""
    q = q.copy()
    Rj = np.empty((8, 3, 3))
    axes = np.empty((7, 3))
    down = np.zeros(3)
    for _ in range(iterations):
        Rj[0] = R_T8
        for j in range(7):
            axes[j] = _mv3(Rj[j], axes_local[j])
            Rj[j + 1] = _mm3(Rj[j], _axis_rotation(axes_local[j], q[j]))
        down[2] = -lengths[0]
        p_elbow = _mv3(Rj[3], down)
        down[2] = -lengths[1]
        wrist = p_elbow + _mv3(Rj[5], down)
        J = np.zeros((6, 7))
        for j in range(5):
            point = np.zeros(3) if j < 3 else p_elbow  # the wrist moves with ω_j × (p_wrist - p_j)
            w, r = axes[j], wrist - point
            J[0, j] = w[1] * r[2] - w[2] * r[1]
            J[1, j] = w[2] * r[0] - w[0] * r[2]
            J[2, j] = w[0] * r[1] - w[1] * r[0]
        e = np.zeros(6)
        e[:3] = wrist_target - wrist
        if oriented:
            J[3:, :] = axes.T
            e[3:] = _rotation_log(_mm3(R_hand_target, Rj[7].T.copy()))
        # dq = Jᵀ (J Jᵀ + λ² I)⁻¹ e, the products written out (small: see arm_model._mv3).
        A = np.empty((6, 6))
        for a in range(6):
            for b in range(6):
                acc = damping * damping if a == b else 0.0
                for j in range(7):
                    acc += J[a, j] * J[b, j]
                A[a, b] = acc
        y = np.linalg.solve(A, e)
        dq = np.zeros(7)
        for j in range(7):
            for a in range(6):
                dq[j] += J[a, j] * y[a]
        largest = np.max(np.abs(dq))
        if largest > max_joint_step:
            dq *= max_joint_step / largest
        q = np.minimum(np.maximum(q + dq, lo), hi)
    return q


def _slerp_matrix(q0, q1, u: float) -> np.ndarray:
    """Rotation matrix of the spherical interpolation from q0 to q1 (w, x, y, z) at u ∈ [0, 1]."""
    q0, q1 = np.asarray(q0, float), np.asarray(q1, float)
    if q0 @ q1 < 0:
        q1 = -q1
    R0, R1 = quaternion_to_rotation(q0), quaternion_to_rotation(q1)
    return rotation_exp(u * rotation_log(R1 @ R0.T)) @ R0


_RIGHT_HAND, _RIGHT_UPPER_ARM, _T8 = INDEX["RightHand"], INDEX["RightUpperArm"], INDEX["T8"]


@njit(cache=True)
def _body_step(lean, lean_target, a_lean, q_right, q_target, a_arm, left, left_target, a_cc, a_cc_target, reaching,
               hand_goal, R_hand_goal, oriented, reach, max_step, ik_damping, ik_step, lo, hi, arm_lengths, arm_axes,
               noise, segments, parent, offsets, heel, toe_tip, feet, poses_out):
    """The synthetic operator's body in one frame (SyntheticOperator._update after the task's aim),
    the same arithmetic in one native call: the lean's and the arms' first-order approach to their
    targets, or, ``reaching``, the wrist's step towards the hand's goal (kept within ``reach`` of
    the shoulder, at most ``max_step``) by three iterations of _arm_ik; then the pose with the
    motor noise (the right arm within lo..hi), packed into ``poses_out`` (segment positions and
    quaternions, human_signal.pack_poses). Returns (lean, q_right, left, a_cc)."""
    lean = lean + a_lean * (lean_target - lean)
    p = np.empty((parent.shape[0], 3))
    R = np.empty((parent.shape[0], 3, 3))
    if reaching:
        _operator_pose(lean[0], lean[1], q_right, left, segments, parent, offsets, heel, toe_tip, feet, p, R)
        wrist = p[_RIGHT_HAND] - p[_RIGHT_UPPER_ARM]
        goal = hand_goal
        n_goal = math.sqrt(np.dot(goal, goal))
        if n_goal > reach:
            goal = goal * (reach / n_goal)
        step = goal - wrist
        n = math.sqrt(np.dot(step, step))
        wrist_goal = wrist + (step * min(1.0, max_step / n) if n > 0 else step) * 1.0
        q_right = _arm_ik(q_right, R[_T8].copy(), wrist_goal, R_hand_goal, oriented, 3, ik_damping, ik_step, lo, hi,
                          arm_lengths, arm_axes)
    else:
        q_right = q_right + a_arm * (q_target - q_right)
    left = left + a_arm * (left_target - left)
    a_cc = a_cc + a_arm * (a_cc_target - a_cc)
    q_noisy = np.minimum(np.maximum(q_right + noise[2:], lo), hi)
    _operator_pose(lean[0] + noise[0], lean[1] + noise[1], q_noisy, left, segments, parent, offsets, heel, toe_tip,
                   feet, p, R)
    quaternion = np.empty(4)
    for i in range(parent.shape[0]):
        poses_out[7 * i:7 * i + 3] = p[i]
        quaternion_into(R[i], quaternion)
        poses_out[7 * i + 3:7 * i + 7] = quaternion
    return lean, q_right, left, a_cc

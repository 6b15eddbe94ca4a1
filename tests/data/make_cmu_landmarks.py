"""Makes cmu_02_06_landmarks.npz from CMU motion capture 02_06 ("bend over, scoop up, rise, lift arm")
in its BVH conversion onto Reallusion's CC_Base skeleton (60 fps; tests/data/README.md says where
it comes from): each frame's joint positions become the 33 landmarks MediaPipe Pose would give for
a camera in front of the person (metric, camera axes, origin at the hips' midpoint), at 30 fps.

Landmarks from joints: shoulders, elbows, wrists, hips, knees and ankles at the joints of those
names; the index, pinky and thumb knuckles at the fingers' first joints; the head's points from the
eyes (nose 2 cm ahead and 3 cm below their midpoint, ears 9 cm behind it and 7.5 cm to each side);
each heel 5 cm behind and 7 cm below its ankle along the foot, each foot index 5 cm ahead of the
toe joint. Visibility 1 for every landmark; no hand landmarks (the hands' closures unseen).

    python tests/data/make_cmu_landmarks.py 002_06.bvh tests/data/cmu_02_06_landmarks.npz [FIRST LAST]
"""

import sys

import numpy as np
from scipy.spatial.transform import Rotation

from moca_drake.devices.camera.landmark_frames import CAMERA_TO_WORLD, LM, NUM_LANDMARKS, LandmarkFrames, SaveLandmarks


def parse_bvh(path):
    """(joints [(name, parent index, offset, channels)], frame time, motion data (frames, channels))."""
    head, motion = open(path).read().split("MOTION")
    tokens = head.split()
    joints, stack, last, i = [], [], None, 0
    while i < len(tokens):
        t = tokens[i]
        if t in ("ROOT", "JOINT"):
            joints.append([tokens[i + 1], stack[-1] if stack else None, None, []])
            last, i = len(joints) - 1, i + 2
        elif t == "End":
            joints.append([None, stack[-1], None, []])
            last, i = len(joints) - 1, i + 2
        elif t == "{":
            stack.append(last)
            i += 1
        elif t == "}":
            stack.pop()
            i += 1
        elif t == "OFFSET":
            joints[last][2] = np.array([float(x) for x in tokens[i + 1:i + 4]])
            i += 4
        elif t == "CHANNELS":
            n = int(tokens[i + 1])
            joints[last][3] = tokens[i + 2:i + 2 + n]
            i += 2 + n
        else:
            i += 1
    lines = motion.strip().splitlines()
    frames = int(lines[0].split(":")[1])
    dt = float(lines[1].split(":")[1])
    data = np.array([[float(x) for x in line.split()] for line in lines[2:2 + frames]])
    return joints, dt, data


def joint_positions(joints, data, scale):
    """Every joint's world position (frames, joints, 3) by forward kinematics."""
    T = data.shape[0]
    P, R = np.zeros((T, len(joints), 3)), np.zeros((T, len(joints), 3, 3))
    col = 0
    for j, (_, parent, offset, channels) in enumerate(joints):
        pos, order, angles = np.tile(offset * scale, (T, 1)), "", []
        for c in channels:
            if c.endswith("position"):
                pos[:, "XYZ".index(c[0])] = data[:, col] * scale
            else:
                order += c[0]
                angles.append(data[:, col])
            col += 1
        rot = Rotation.from_euler(order, np.stack(angles, 1), degrees=True).as_matrix() if order else np.tile(
            np.eye(3), (T, 1, 1))
        if parent is None:
            P[:, j], R[:, j] = pos, rot
        else:
            P[:, j] = P[:, parent] + np.einsum("tij,tj->ti", R[:, parent], pos)
            R[:, j] = R[:, parent] @ rot
    return P


def main(src, dst, first=0, last=360, rate=30.0):
    joints, dt, data = parse_bvh(src)
    index = {name: k for k, (name, *_) in enumerate(joints) if name}
    P = joint_positions(joints, data, 0.01)  # cm → m
    P = P @ np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]).T  # BVH (y up) → z up, right-handed
    J = lambda name: P[:, index[f"CC_Base_{name}"]]  # noqa: E731
    step = max(1, int(round(1.0 / (dt * rate))))
    frames = slice(first, last, step)
    # Turn the person about the vertical to face the camera (+x) at the first frame.
    left = J("L_Thigh")[first] - J("R_Thigh")[first]
    heading = np.arctan2(-left[0], left[1])  # forward = left turned -90° about z
    c, s = np.cos(-heading), np.sin(-heading)
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    P = P @ Rz.T
    L = np.full((P.shape[0], NUM_LANDMARKS, 3), np.nan)
    for side, s_ in (("left", "L"), ("right", "R")):
        for landmark, joint in (("shoulder", "Upperarm"), ("elbow", "Forearm"), ("wrist", "Hand"), ("hip", "Thigh"),
                                ("knee", "Calf"), ("ankle", "Foot"), ("index", "Index1"), ("pinky", "Pinky1"),
                                ("thumb", "Thumb1")):
            L[:, LM[f"{side}_{landmark}"]] = J(f"{s_}_{joint}")
        ankle, toe = J(f"{s_}_Foot"), J(f"{s_}_ToeBase")
        forward = toe - ankle
        forward[:, 2] = 0.0
        forward /= np.linalg.norm(forward, axis=1, keepdims=True)
        L[:, LM[f"{side}_heel"]] = ankle - 0.05 * forward - [0.0, 0.0, 0.07]
        L[:, LM[f"{side}_foot_index"]] = toe + 0.05 * forward
    eyes = 0.5 * (J("L_Eye") + J("R_Eye"))
    lateral = J("L_Eye") - J("R_Eye")
    lateral /= np.linalg.norm(lateral, axis=1, keepdims=True)
    up = eyes - J("Head")
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    forward = np.cross(lateral, up)
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    L[:, LM["nose"]] = eyes + 0.02 * forward - 0.03 * up
    L[:, LM["left_ear"]] = eyes - 0.09 * forward + 0.075 * lateral
    L[:, LM["right_ear"]] = eyes - 0.09 * forward - 0.075 * lateral
    for name in ("left_eye_inner", "left_eye", "left_eye_outer"):
        L[:, LM[name]] = J("L_Eye")
    for name in ("right_eye_inner", "right_eye", "right_eye_outer"):
        L[:, LM[name]] = J("R_Eye")
    L[:, LM["mouth_left"]] = L[:, LM["nose"]] - 0.04 * up + 0.025 * lateral
    L[:, LM["mouth_right"]] = L[:, LM["nose"]] - 0.04 * up - 0.025 * lateral
    L = L[frames]
    L -= 0.5 * (L[:, [LM["left_hip"]]] + L[:, [LM["right_hip"]]])  # MediaPipe's origin: the hips' midpoint
    camera = L @ CAMERA_TO_WORLD  # world = C camera, so camera = Cᵀ world (row vectors: L C)
    n = camera.shape[0]
    SaveLandmarks(dst, LandmarkFrames(source=src, times_s=np.arange(n) * dt * step, world=camera,
                                      visibility=np.ones((n, NUM_LANDMARKS)), right_hand=np.full(n, np.nan),
                                      left_hand=np.full(n, np.nan)))
    print(f"{dst}: {n} frames at {1.0 / (dt * step):.0f} Hz from frames {first}-{last} of {src}")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], *(int(a) for a in sys.argv[3:5]))

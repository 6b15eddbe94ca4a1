"""Makes a landmark file from sampled frames of a CMU motion capture in its own skeleton (the
cgspeed "MotionBuilder-friendly" BVH conversion: Hips, LeftUpLeg, LeftLeg, LeftFoot, LeftToeBase,
LeftArm, LeftForeArm, LeftHand, LeftHandIndex1, LThumb, Head; units of 0.056444 m, CMU's FAQ), when
only some of its frames could be read: the BVH's header, and motion lines each with its character
offset in the file (SAMPLES: "offset<TAB>96 numbers" per line). A line's frame index is its offset
past the first motion line over the mean line length, its time that index × the frame time.

Each sampled frame's joints become the 33 landmarks MediaPipe Pose would give for a camera in front
of the person (metric, camera axes, origin at the hips' midpoint), as make_cmu_landmarks.py places
them (its docstring), with what this skeleton lacks made from what it has: the pinky knuckle 4 cm
from the index knuckle, away from the thumb; the eyes 8 cm in front of the head's axis, 55 % of the
way from the head joint to its top, 3 cm to each side; the nose, mouth and ears from the eyes as in
make_cmu_landmarks.py. The samples (0.43-0.45 s apart) are interpolated to ``rate`` Hz in the
BVH's own channels (the root's position and every joint's Euler angles, linearly, the angles
unwrapped), so every limb keeps its length: a slow motion's landmarks, not its fast parts. A line's
offset may be off by its line ending (read through a viewer that drops carriage returns): less than
a frame. Visibility 1; no hand landmarks (closures unseen).

    python tests/data/make_cmu_sampled_landmarks.py tests/data/cmu_15_06_header.bvh tests/data/cmu_15_06_samples.txt \
        OUT.npz 2718191 [RATE]
"""

from pathlib import Path
import sys

import numpy as np

sys.path.insert(0, __file__.rsplit("/", 1)[0])
from make_cmu_landmarks import joint_positions, parse_bvh  # noqa: E402

from moca_drake.devices.camera.landmark_frames import CAMERA_TO_WORLD, LM, NUM_LANDMARKS, LandmarkFrames, SaveLandmarks  # noqa: E402

CMU_UNIT_M = 0.056444  # (1 / 0.45) inch: CMU's FAQ, "what units are the data in"
#: The BVH files' lengths in characters (tests/data/README.md: the samples of each).
TOTAL_CHARS = {"cmu_15_06": 2718191, "cmu_15_07": 4149336}


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def main(header, samples, dst, total_chars, rate=30.0):
    text = open(header).read()
    p0 = len(text) + (0 if text.endswith("\n") else 1)  # the first motion line's offset
    rows = [line.split("\t") for line in open(samples).read().splitlines() if line.strip()]
    offsets = np.array([int(r[0]) for r in rows])
    data = np.array([[float(x) for x in r[1].split()] for r in rows])
    frames_total = int(text.split("Frames:")[1].split()[0])
    dt = float(text.split("Frame Time:")[1].split()[0])
    mean_line = (int(total_chars) - p0) / frames_total
    index = np.round((offsets - p0) / mean_line)
    times = index * dt
    joints, _, _ = parse_bvh_header(text)
    names = {name: k for k, (name, *_) in enumerate(joints) if name}
    # The channels at the camera's rate, from the first sample's time.
    t = np.arange(times[0], times[-1] + 1e-9, 1.0 / rate)
    kinds = [c for _, _, _, channels in joints for c in channels]
    dense = np.empty((len(t), data.shape[1]))
    for k, kind in enumerate(kinds):
        column = data[:, k] if kind.endswith("position") else np.degrees(np.unwrap(np.radians(data[:, k])))
        dense[:, k] = np.interp(t, times, column)
    data = dense
    P = joint_positions(joints, data, CMU_UNIT_M)
    P = P @ np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]).T  # BVH (y up) → z up, right-handed
    J = lambda name: P[:, names[name]]  # noqa: E731
    end_of = {parent: k for k, (name, parent, *_) in enumerate(joints) if name is None}
    # Turn the person about the vertical to face the camera (+x) at the first sample.
    left = J("LeftUpLeg")[0] - J("RightUpLeg")[0]
    heading = np.arctan2(-left[0], left[1])
    c, s = np.cos(-heading), np.sin(-heading)
    P = P @ np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]]).T
    L = np.full((P.shape[0], NUM_LANDMARKS, 3), np.nan)
    for side, S, thumb in (("left", "Left", "LThumb"), ("right", "Right", "RThumb")):
        for landmark, joint in (("shoulder", "Arm"), ("elbow", "ForeArm"), ("wrist", "Hand"), ("hip", "UpLeg"),
                                ("knee", "Leg"), ("ankle", "Foot"), ("index", "HandIndex1")):
            L[:, LM[f"{side}_{landmark}"]] = J(f"{S}{joint}")
        wrist, index_knuckle = J(f"{S}Hand"), J(f"{S}HandIndex1")
        thumb_tip = P[:, end_of[names[thumb]]]
        along = _unit(index_knuckle - wrist)
        across = thumb_tip - wrist
        across = _unit(across - np.sum(across * along, axis=1, keepdims=True) * along)
        L[:, LM[f"{side}_thumb"]] = thumb_tip
        L[:, LM[f"{side}_pinky"]] = index_knuckle - 0.04 * across
        ankle, toe = J(f"{S}Foot"), J(f"{S}ToeBase")
        forward = toe - ankle
        forward[:, 2] = 0.0
        forward = _unit(forward)
        L[:, LM[f"{side}_heel"]] = ankle - 0.05 * forward - [0.0, 0.0, 0.07]
        L[:, LM[f"{side}_foot_index"]] = toe + 0.05 * forward
    head, top = J("Head"), P[:, end_of[names["Head"]]]
    up = _unit(top - head)
    lateral = J("LeftArm") - J("RightArm")
    lateral = _unit(lateral - np.sum(lateral * up, axis=1, keepdims=True) * up)
    forward = _unit(np.cross(lateral, up))
    eyes = head + 0.55 * (top - head) + 0.08 * forward
    for name, sign in (("left_eye_inner", 1), ("left_eye", 1), ("left_eye_outer", 1), ("right_eye_inner", -1),
                       ("right_eye", -1), ("right_eye_outer", -1)):
        L[:, LM[name]] = eyes + sign * 0.03 * lateral
    L[:, LM["nose"]] = eyes + 0.02 * forward - 0.03 * up
    L[:, LM["left_ear"]] = eyes - 0.09 * forward + 0.075 * lateral
    L[:, LM["right_ear"]] = eyes - 0.09 * forward - 0.075 * lateral
    L[:, LM["mouth_left"]] = L[:, LM["nose"]] - 0.04 * up + 0.025 * lateral
    L[:, LM["mouth_right"]] = L[:, LM["nose"]] - 0.04 * up - 0.025 * lateral
    L -= 0.5 * (L[:, [LM["left_hip"]]] + L[:, [LM["right_hip"]]])  # MediaPipe's origin: the hips' midpoint
    camera = L @ CAMERA_TO_WORLD
    n = camera.shape[0]
    SaveLandmarks(dst, LandmarkFrames(source=str(samples), times_s=t - t[0], world=camera,
                                      visibility=np.ones((n, NUM_LANDMARKS)), right_hand=np.full(n, np.nan),
                                      left_hand=np.full(n, np.nan)))
    gaps = np.diff(times)
    return (f"{dst}: {n} frames at {rate:.0f} Hz over {t[-1] - t[0]:.2f} s from {len(times)} samples "
            f"{gaps.min():.3f}-{gaps.max():.3f} s apart")


def LandmarksOfSampledCapture(name: str, directory) -> Path:
    """tests/data's sampled capture ``name`` (TOTAL_CHARS's keys) as a landmark file in ``directory``."""
    here = Path(__file__).resolve().parent
    path = Path(directory) / f"{name}.npz"
    main(here / f"{name}_header.bvh", here / f"{name}_samples.txt", path, TOTAL_CHARS[name])
    return path


def parse_bvh_header(text):
    """parse_bvh on a header alone (no motion lines)."""
    import tempfile

    with tempfile.NamedTemporaryFile("w", suffix=".bvh", delete=False) as f:
        f.write(text.rstrip("\n").rsplit("Frames:", 1)[0] + "Frames: 0\nFrame Time: 1\n")
    return parse_bvh(f.name)


if __name__ == "__main__":
    print(main(sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4]), *(float(a) for a in sys.argv[5:6])))

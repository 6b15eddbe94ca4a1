"""Tele-impedance, Eq. (17): arm kinematics, muscle Jacobian, EMG, the stiffness ellipsoid."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from scipy.spatial.transform import Rotation

from moca_drake.human.arm_model import (
    NUM_ARM_JOINTS, ArmJointAngles, ArmModel, ArmSegmentRotations, MakeArmGeometry,
)
from moca_drake.human.body_model import INDEX, NUM_SEGMENTS, ForwardKinematics, MakeBodyModel
from moca_drake.human.emg import EmgConfig, EmgProcessor, co_contraction, mvc_from_recording
from moca_drake.human.human_signal import pack_poses
from moca_drake.human.postures import StandingPose
from moca_drake.human.tele_impedance import TeleImpedance, TeleImpedanceConfig

BODY = MakeBodyModel()
ARM = ArmModel(MakeArmGeometry(BODY))
FORWARD = np.array([np.pi / 2, 0.0, 0.0, 0.25, 0.0, 0.0, 0.0])  # arm raised forward, elbow 14°
RNG = np.random.default_rng(5)
POSTURES = [np.array([RNG.uniform(0.0, 2.0), RNG.uniform(0.0, 1.2), RNG.uniform(-0.8, 0.8), RNG.uniform(0.3, 1.8),
                      RNG.uniform(-0.8, 0.8), RNG.uniform(-0.5, 0.5), RNG.uniform(-0.3, 0.3)]) for _ in range(10)]


@pytest.mark.parametrize("q", POSTURES)
def test_joint_angles_round_trip(q):
    R_T8 = Rotation.from_euler("xyz", [0.1, -0.2, 0.7]).as_matrix()
    np.testing.assert_allclose(ArmJointAngles(R_T8, *ArmSegmentRotations(q, R_T8)), q, atol=1e-9)


@pytest.mark.parametrize("q", POSTURES[:4])
def test_jacobians_against_finite_differences(q):
    J = ARM.jacobian(q)
    l0, J_m = ARM.muscle_lengths_and_jacobian(q)
    h = 1e-6
    for i in range(NUM_ARM_JOINTS):
        dq = np.zeros(NUM_ARM_JOINTS)
        dq[i] = h
        np.testing.assert_allclose(J[:, i], (ARM.endpoint(q + dq) - ARM.endpoint(q - dq)) / (2 * h), atol=1e-7)
        l_p, _ = ARM.muscle_lengths_and_jacobian(q + dq)
        l_m, _ = ARM.muscle_lengths_and_jacobian(q - dq)
        np.testing.assert_allclose(J_m[:, i], (l_p - l_m) / (2 * h), atol=1e-7)


def test_muscle_moment_arms_have_the_anatomical_signs():
    """Elbow flexion shortens the biceps and brachialis and lengthens the triceps."""
    from moca_drake.human.arm_model import MUSCLES

    _, J_m = ARM.muscle_lengths_and_jacobian(np.array([0.2, 0.1, 0.0, 0.8, 0.0, 0.0, 0.0]))
    names = [m[0] for m in MUSCLES]
    elbow = 3
    for flexor in ("biceps_long", "brachialis"):
        assert J_m[names.index(flexor), elbow] < -0.005
    for extensor in ("triceps_long", "triceps_lateral"):
        assert J_m[names.index(extensor), elbow] > 0.005
    assert J_m[names.index("deltoid_anterior"), 0] < 0 < J_m[names.index("deltoid_posterior"), 0]


@pytest.mark.parametrize("q", POSTURES + [FORWARD])
def test_endpoint_stiffness_is_spd(q):
    K = ARM.endpoint_stiffness(q, 0.5)
    np.testing.assert_allclose(K, K.T, atol=1e-9)
    assert np.linalg.eigvalsh(K).min() > 0.0


def test_major_axis_along_the_shoulder_hand_line_for_a_forward_arm():
    """Mussa-Ivaldi et al. 1985: the ellipse's major axis points roughly from shoulder to hand."""
    for elbow in (0.25, 0.6, 1.0):
        q = FORWARD.copy()
        q[3] = elbow
        K = ARM.endpoint_stiffness(q, 0.5)
        e, V = np.linalg.eigh(K)
        hand = ARM.endpoint(q)  # the shoulder is at the origin
        angle = np.degrees(np.arccos(abs(V[:, -1] @ hand) / np.linalg.norm(hand)))
        assert angle < 20.0


def test_volume_grows_with_co_contraction():
    volumes = [np.linalg.det(ARM.endpoint_stiffness(FORWARD, a)) for a in (0.05, 0.1, 0.2, 0.4, 0.8, 1.0)]
    assert all(b > a for a, b in zip(volumes, volumes[1:]))
    # The shape does not change: K̂_h is linear in a_cc (common-mode stiffness).
    np.testing.assert_allclose(ARM.endpoint_stiffness(FORWARD, 0.8), 2 * ARM.endpoint_stiffness(FORWARD, 0.4), rtol=1e-9)


def synthetic_emg(rng, activation, fs=1000.0, gain=1.0):
    """Raw surface EMG: band-limited noise whose amplitude follows the activation (n, 2)."""
    noise = rng.normal(0.0, 1.0, activation.shape)
    from scipy.signal import butter, sosfilt

    sos = butter(4, (30.0, 300.0), btype="bandpass", fs=fs, output="sos")
    return gain * activation * sosfilt(sos, noise, axis=0)


def test_emg_envelope_recovers_the_activation():
    rng = np.random.default_rng(1)
    fs = 1000.0
    processor = EmgProcessor(EmgConfig())
    mvc_recording = synthetic_emg(rng, np.ones((4000, 2)))
    config = EmgConfig(mvc=list(mvc_from_recording(processor, mvc_recording, percentile=50.0)))
    processor = EmgProcessor(config)
    t = np.arange(0, 6.0, 1 / fs)
    a = np.column_stack([np.clip(0.2 + 0.5 * (t > 2) - 0.4 * (t > 4), 0, 1), np.clip(0.6 * (t > 3), 0, 1)])
    raw = synthetic_emg(rng, a)
    state = processor.initial_state()
    out = []
    for block in np.array_split(raw, 480):  # 80 Hz frames
        y, state = processor.process(block, state)
        out.append(y)
    out = np.vstack(out)
    for t0 in (1.5, 3.8, 5.8):
        k = int(t0 * fs)
        np.testing.assert_allclose(out[k - 200:k].mean(axis=0), a[k - 1], atol=0.08)
    np.testing.assert_allclose(co_contraction(out[3700:3800]).mean(), 0.6, atol=0.08)  # both at 0.7/0.6
    assert co_contraction(out[1000:1900]).max() < 0.08  # triceps silent: no co-contraction


def arm_pose(q_arm, yaw=0.0):
    rel = np.tile(np.eye(3), (NUM_SEGMENTS, 1, 1))
    R_UA, R_FA, R_H = ArmSegmentRotations(q_arm)
    rel[INDEX["RightUpperArm"]] = R_UA
    rel[INDEX["RightForeArm"]] = R_UA.T @ R_FA
    rel[INDEX["RightHand"]] = R_FA.T @ R_H
    p0, R = StandingPose(BODY, rel, yaw=yaw)
    p = ForwardKinematics(BODY, p0, R)
    return pack_poses(p, Rotation.from_matrix(R).as_quat(scalar_first=True))


def run_tele_impedance(q_arm, emg_level, yaw=0.0, seconds=3.0):
    config = TeleImpedanceConfig(emg=EmgConfig(mvc=[0.45, 0.45]))
    system = TeleImpedance(BODY, config)
    sim = Simulator(system)
    ctx = sim.get_mutable_context()
    system.get_segment_poses_input_port().FixValue(ctx, arm_pose(q_arm, yaw))
    rng = np.random.default_rng(0)
    frames = int(seconds * 80)
    for k in range(frames):
        block = synthetic_emg(rng, np.full((13, 2), emg_level))
        system.get_emg_input_port().FixValue(ctx, block)
        sim.AdvanceTo((k + 1) / 80.0 - 1e-6)
    return system, ctx, config


def test_zero_emg_gives_the_minimum_robot_stiffness():
    system, ctx, config = run_tele_impedance(FORWARD, 0.0)
    K = system.GetOutputPort("stiffness_desired").Eval(ctx).reshape(6, 6)
    np.testing.assert_allclose(K[:3, :3], config.min_stiffness * np.eye(3), atol=1e-9)
    np.testing.assert_allclose(K[3:, 3:], config.rotational_stiffness * np.eye(3))
    assert system.GetOutputPort("co_contraction").Eval(ctx)[0] == 0.0


@pytest.mark.parametrize("yaw", [0.0, 2.0])
def test_arm_forward_along_x_is_stiffest_along_x(yaw):
    """Fig. 5(a): the arm extended forward gives the largest stiffness along the operator's x (the
    robot's x), whatever the operator's heading in the motion-capture room."""
    system, ctx, config = run_tele_impedance(FORWARD, 0.3, yaw=yaw)
    K = system.GetOutputPort("stiffness_desired").Eval(ctx).reshape(6, 6)
    assert system.GetOutputPort("fault").Eval(ctx)[0] == 0.0
    assert system.GetOutputPort("co_contraction").Eval(ctx)[0] > 0.1
    assert K[0, 0] > 2 * max(K[1, 1], K[2, 2])
    assert config.min_stiffness - 1e-9 <= np.linalg.eigvalsh(K[:3, :3]).min()
    assert np.linalg.eigvalsh(K[:3, :3]).max() <= config.max_stiffness + 1e-9


def test_bad_emg_faults_to_the_minimum():
    system, ctx, config = run_tele_impedance(FORWARD, 0.3, seconds=0.5)
    system.get_emg_input_port().FixValue(ctx, np.full((13, 2), np.nan))
    Simulator(system, ctx).AdvanceTo(ctx.get_time() + 0.05)
    K = system.GetOutputPort("stiffness_desired").Eval(ctx).reshape(6, 6)
    assert system.GetOutputPort("fault").Eval(ctx)[0] == 1.0
    np.testing.assert_allclose(K[:3, :3], config.min_stiffness * np.eye(3), atol=1e-9)


def test_compiled_mapping_equals_operator_heading_and_robot_stiffness():
    """The frame's last step, compiled (_to_robot): K̂_h into the operator frame and the robot's
    stiffness, equal to operator_heading and robot_stiffness in numpy, for random SPD K̂_h (below,
    inside and above the robot's stiffness range) and pelvis orientations (one with the pelvis x
    axis vertical, where the heading falls back to the world x)."""
    from moca_drake.human.tele_impedance import _to_robot, operator_heading, robot_stiffness

    config = TeleImpedanceConfig()
    rng = np.random.default_rng(11)
    for i in range(200):
        A = rng.normal(size=(3, 3)) * rng.choice([3.0, 30.0, 100.0])
        K_W = A @ A.T
        R = Rotation.from_rotvec(rng.normal(size=3)).as_matrix() if i else Rotation.from_euler("y", 90, degrees=True).as_matrix()
        K_h, K = np.zeros(9), np.zeros(36)
        assert _to_robot(K_W, R, config.min_stiffness, config.scale, config.max_stiffness,
                         config.rotational_stiffness, K_h, K)
        R_WO = operator_heading(R)
        K_O = R_WO.T @ K_W @ R_WO
        np.testing.assert_allclose(K_h, K_O.ravel(), rtol=1e-12, atol=1e-9)
        np.testing.assert_allclose(K, robot_stiffness(K_O, config).ravel(), rtol=1e-10, atol=1e-8)
    assert not _to_robot(np.full((3, 3), np.nan), np.eye(3), 200.0, 1.0, 3000.0, 30.0, K_h, K)


def test_a_frame_without_a_pose_holds_the_stiffness():
    """The operator lost (NaN poses, as a stalled stream gives): the robot's stiffness stays what
    it was, so that the arm keeps holding what it holds, and ``fault`` is set."""
    system, ctx, config = run_tele_impedance(FORWARD, 0.3, seconds=0.5)
    K_before = system.GetOutputPort("stiffness_desired").Eval(ctx).copy()
    assert K_before[0] > config.min_stiffness + 100.0  # co-contraction raised it above the floor
    system.get_segment_poses_input_port().FixValue(ctx, np.full(NUM_SEGMENTS * 7, np.nan))
    Simulator(system, ctx).AdvanceTo(ctx.get_time() + 0.05)
    assert system.GetOutputPort("fault").Eval(ctx)[0] == 1.0
    np.testing.assert_array_equal(system.GetOutputPort("stiffness_desired").Eval(ctx), K_before)

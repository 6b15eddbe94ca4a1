"""Λ_w, μ, N and J_w against computations written here from the plant's mass matrix, Jacobians and
finite differences; the damping design and the orientation error; the whole impedance law."""

import numpy as np
import pytest
import scipy.linalg
from pydrake.common.eigen_geometry import AngleAxis
from pydrake.math import RigidTransform, RollPitchYaw, RotationMatrix
from pydrake.multibody.tree import JacobianWrtVariable

from moca_drake.plant.models import Q_READY
from moca_drake.robot.cartesian_impedance_base import pose_vector
from moca_drake.robot.impedance import (
    ImpedanceLimits,
    OrientationError,
    clamp_stiffness,
    double_diagonalization_damping,
    operational_space,
    quaternion_error,
    rotation_error,
    stiffness_matrix,
)
from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceController

import compiled_tick_mirror as mirror  # tests/compiled_tick_mirror.py: the tick step by step in Python

RNG = np.random.default_rng(11)
STATES = [
    (np.concatenate([[0.3, -0.2, 0.7], Q_READY + RNG.uniform(-0.3, 0.3, 7)]), RNG.uniform(-0.5, 0.5, 10))
    for _ in range(4)
]


@pytest.fixture(scope="module")
def controller():
    return WholeBodyImpedanceController()


def whole_body_M(controller, q):
    """M of Eq. (6): diag(M_adm, M_r) from the plant's mass matrix."""
    plant = controller.model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    M = np.zeros((10, 10))
    M[:3, :3] = np.diag(controller.config.admittance.mass)
    M[3:, 3:] = plant.CalcMassMatrix(context)[3:, 3:]
    return M


def jacobian_eq15(controller, q):
    """J_w = [J_m, W J_r] built from Eq. (14): J_m from the base's planar motion, J_r the arm's
    Jacobian in ΣR, W = diag(Rot(z, q_vz), Rot(z, q_vz))."""
    plant = controller.model.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, q)
    ee = controller.model.controller_plant.ee_frame
    R_frame = plant.GetFrameByName("panda_link0")
    J_R = plant.CalcJacobianSpatialVelocity(context, JacobianWrtVariable.kV, ee, np.zeros(3), R_frame, R_frame)
    J_r = np.vstack([J_R[3:, 3:], J_R[:3, 3:]])  # [v; ω] in ΣR, arm columns
    c, s = np.cos(q[2]), np.sin(q[2])
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    W = scipy.linalg.block_diag(Rz, Rz)
    p_WE = ee.CalcPoseInWorld(context).translation()
    p_base = np.array([q[0], q[1], 0.0])
    J_m = np.zeros((6, 3))
    J_m[0, 0] = J_m[1, 1] = 1.0
    J_m[:3, 2] = np.cross([0, 0, 1], p_WE - p_base)
    J_m[5, 2] = 1.0
    return np.hstack([J_m, W @ J_r])


def christoffel_C_arm(controller, q, v, h=1e-6):
    """C_r(q_r, q̇_r) from the Christoffel symbols of M_r, by central differences of the mass
    matrix: C_ij = Σ_k ½ (∂M_ij/∂q_k + ∂M_ik/∂q_j - ∂M_jk/∂q_i) q̇_k."""
    plant = controller.model.plant
    context = plant.CreateDefaultContext()
    dM = np.zeros((7, 7, 7))
    for k in range(7):
        for sign in (1, -1):
            qk = q.copy()
            qk[3 + k] += sign * h
            plant.SetPositions(context, qk)
            dM[:, :, k] += sign * plant.CalcMassMatrix(context)[3:, 3:] / (2 * h)
    qd = v[3:]
    gamma = 0.5 * (dM + dM.transpose(0, 2, 1) - dM.transpose(2, 0, 1))  # Γ_ijk
    return np.einsum("ijk,k->ij", gamma, qd)


def jacobian_dot(controller, q, v, h=1e-6):
    return (jacobian_eq15(controller, q + h * v) - jacobian_eq15(controller, q - h * v)) / (2 * h)


@pytest.mark.parametrize("q, v", STATES)
def test_whole_body_jacobian_is_eq_15(controller, q, v):
    controller.model.SetState(q, v)
    np.testing.assert_allclose(controller.model.WholeBodyJacobian(), jacobian_eq15(controller, q), atol=1e-12)


@pytest.mark.parametrize("q, v", STATES)
def test_cartesian_inertia_and_projector(controller, q, v):
    M = whole_body_M(controller, q)
    J = jacobian_eq15(controller, q)
    M_inv = np.linalg.inv(M)
    Lambda, J_bar, N, F, F_inv = operational_space(J, M_inv)
    Lambda_ref = np.linalg.inv(J @ np.linalg.solve(M, J.T))  # Eq. (8), redundant form
    np.testing.assert_allclose(Lambda, Lambda_ref, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(N, np.eye(10) - J.T @ Lambda_ref @ J @ M_inv, atol=1e-9)  # Eq. (12)
    # The defining property of the torque projector: no null-space torque accelerates the task.
    assert np.abs(J @ M_inv @ N).max() < 1e-10
    np.testing.assert_allclose(F @ F.T, Lambda, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(F_inv @ F, np.eye(6), atol=1e-9)


@pytest.mark.parametrize("q, v", STATES)
def test_cartesian_coriolis_feedforward(controller, q, v):
    """μ ẋ_d of the controller against μ = Λ (J M⁻¹ C - J̇) J̄ (Eq. 9, redundant form) with C =
    diag(D_adm, C_r) from Christoffel symbols and J̇ from central differences."""
    M = whole_body_M(controller, q)
    M_inv = np.linalg.inv(M)
    J = jacobian_eq15(controller, q)
    Lambda = np.linalg.inv(J @ M_inv @ J.T)
    J_bar = M_inv @ J.T @ Lambda
    C = np.zeros((10, 10))
    C[:3, :3] = np.diag(controller.config.admittance.damping)
    C[3:, 3:] = christoffel_C_arm(controller, q, v)
    mu = Lambda @ (J @ M_inv @ C - jacobian_dot(controller, q, v)) @ J_bar
    V_d = np.array([0.1, -0.05, 0.08, 0.2, -0.1, 0.3])
    controller.model.SetState(q, v)
    controller._J_w = controller.model.WholeBodyJacobian()
    got = mirror.cartesian_coriolis_feedforward(controller, J, V_d, Lambda, M_inv @ J.T)
    np.testing.assert_allclose(got, mu @ V_d, rtol=1e-4, atol=1e-6)
    # The Coriolis matrix itself: Christoffel-consistent, so Ṁ_r - 2 C_r is skew-symmetric.
    C_r = controller.model.ArmCoriolisMatrix()
    np.testing.assert_allclose(C_r, C[3:, 3:], rtol=1e-5, atol=1e-6)
    h = 1e-6
    M_dot = (whole_body_M(controller, q + h * v) - whole_body_M(controller, q - h * v))[3:, 3:] / (2 * h)
    S = M_dot - 2 * C_r
    np.testing.assert_allclose(S, -S.T, atol=1e-6)


def test_damped_inverse_at_a_singularity():
    """A Jacobian that lost a rank: Λ stays finite, exact on the directions the robot can move
    (J M⁻¹ Jᵀ Λ = I there) and floored at 1/min_eigenvalue on the lost one; the projector still
    satisfies J M⁻¹ N = 0 on the remaining directions."""
    rng = np.random.default_rng(5)
    B = rng.normal(size=(10, 10))
    M_inv = np.linalg.inv(B @ B.T + np.eye(10))
    J = rng.normal(size=(6, 10))
    J[5] = 0.7 * J[4] - 0.2 * J[0]  # row 5 dependent: one task direction lost
    min_eigenvalue = 1e-6
    Lambda, J_bar, N, F, F_inv = operational_space(J, M_inv, min_eigenvalue)
    assert np.isfinite(Lambda).all()
    A = J @ M_inv @ J.T
    e, V = np.linalg.eigh(A)
    assert e[0] < 1e-12 < 1e-3 < e[1]  # the test matrix is singular in exactly one direction
    lost, kept = V[:, 0], V[:, 1:]
    np.testing.assert_allclose(lost @ Lambda @ lost, 1.0 / min_eigenvalue, rtol=1e-6)
    np.testing.assert_allclose(kept.T @ A @ Lambda @ kept, np.eye(5), atol=1e-8)
    np.testing.assert_allclose(F @ F.T, Lambda, rtol=1e-9, atol=1e-6)
    assert np.abs(kept.T @ J @ M_inv @ N).max() < 1e-8


def test_double_diagonalization_damping():
    rng = np.random.default_rng(2)
    B = rng.normal(size=(6, 6))
    Lambda = B @ B.T + 0.5 * np.eye(6)
    K = stiffness_matrix([800.0, 300.0, 1500.0], [20.0, 40.0, 10.0])
    zeta = np.array([1.0, 0.7, 1.0, 0.5, 1.0, 0.9])
    D = double_diagonalization_damping(Lambda, K, zeta)
    # Independent: the generalized eigenproblem K v = λ Λ v with Vᵀ Λ V = I (scipy).
    lam, V = scipy.linalg.eigh(K, Lambda)
    modal = V.T @ D @ V
    assert np.abs(modal - np.diag(np.diag(modal))).max() < 1e-9  # decoupled
    # Each mode z̈ + d z̃ + λ z = 0 has d = 2 ζ √λ for one of the requested ζ (the ζ go with the
    # modes in the order of the eigenvalues of L⁻¹KL⁻ᵀ, i.e. of λ).
    np.testing.assert_allclose(np.diag(modal), 2 * zeta * np.sqrt(lam), rtol=1e-9)
    np.testing.assert_allclose(D, D.T, atol=1e-9)


@pytest.mark.parametrize("kind", list(OrientationError))
def test_orientation_error(kind):
    R_WD = RotationMatrix(RollPitchYaw(0.3, -0.2, 1.1))
    for axis, angle in (([0, 0, 1], 0.4), ([1, -1, 0.5], -1.2), ([0.2, 1, 0], 3.0)):
        axis = np.array(axis, float) / np.linalg.norm(axis)
        R_WE = RotationMatrix(AngleAxis(angle, axis)).multiply(R_WD)
        e = rotation_error(R_WE.matrix(), R_WD.matrix(), kind)
        if kind is OrientationError.kAngleAxis:
            np.testing.assert_allclose(e, angle * axis, atol=1e-12)
        else:
            np.testing.assert_allclose(e, 2 * np.sin(angle / 2) * axis * np.sign(np.cos(angle / 2)), atol=1e-12)
        qE, qD = R_WE.ToQuaternion(), R_WD.ToQuaternion()
        e2 = quaternion_error((qE.w(), qE.x(), qE.y(), qE.z()), (2 * qD.w(), 2 * qD.x(), 2 * qD.y(), 2 * qD.z()), kind)
        np.testing.assert_allclose(e2, e, atol=1e-12)


def independent_terms(controller, q, v, X_WE, X_WD, K):
    """The terms of Eq. (6)-(12) at (q, v), assembled without the controller's code: M⁻¹, J (Eq. 15),
    J̇ (differences), C = diag(D_adm, C_r) (Christoffel), Λ, J̄, μ, the double-diagonalisation D_d
    for K, and the pose error x̃ (angle-axis) of X_WE from X_WD."""
    config = controller.config
    M_inv = np.linalg.inv(whole_body_M(controller, q))
    J = jacobian_eq15(controller, q)
    J_dot = jacobian_dot(controller, q, v)
    C = scipy.linalg.block_diag(np.diag(config.admittance.damping), christoffel_C_arm(controller, q, v))
    Lambda = np.linalg.inv(J @ M_inv @ J.T)
    J_bar = M_inv @ J.T @ Lambda
    mu = Lambda @ (J @ M_inv @ C - J_dot) @ J_bar
    lam, V = scipy.linalg.eigh(K, Lambda)
    V_inv = np.linalg.inv(V)
    D = 2 * V_inv.T @ np.diag(np.asarray(config.damping_ratio) * np.sqrt(lam)) @ V_inv
    aa = X_WE.rotation().multiply(X_WD.rotation().inverse()).ToAngleAxis()
    x_err = np.concatenate([X_WE.translation() - X_WD.translation(), aa.angle() * aa.axis()])
    return M_inv, J, J_dot, C, Lambda, J_bar, mu, D, x_err


@pytest.mark.parametrize("q, v", STATES[:2])
def test_impedance_law_eq_10_and_11(controller, q, v):
    """The controller's torque equals Eq. (10) + (11) assembled here independently."""
    config = controller.config
    model = controller.model
    model.SetState(q, v)
    X_WE = model.EndEffectorPose()
    X_WD = RigidTransform(RollPitchYaw(0.05, -0.03, 0.02), [0.02, -0.01, 0.015]) @ X_WE
    V_d = np.array([0.05, 0.02, -0.03, 0.1, 0.0, -0.05])
    A_d = np.array([0.3, -0.2, 0.1, 0.0, 0.5, 0.2])
    K = stiffness_matrix([600.0, 900.0, 400.0], [25.0, 30.0, 20.0])
    posture = q + 0.1
    g = -model.plant.CalcGravityGeneralizedForces(model._context)
    tau_r, tau_base = mirror.law(controller, q, v, model, X_WD.translation(), tuple(pose_vector(X_WD)[3:]),
                                          V_d, A_d, K, posture, g[3:])
    # Independent assembly.
    M_inv, J, _, _, Lambda, _, mu, D, x_err = independent_terms(controller, q, v, X_WE, X_WD, K)
    xd_err = J @ v - V_d
    Kn = np.concatenate([config.base_nullspace_stiffness, config.nullspace_stiffness])
    Dn = np.concatenate([config.base_nullspace_damping, config.nullspace_damping])
    N = np.eye(10) - J.T @ Lambda @ J @ M_inv
    g_w = np.concatenate([np.zeros(3), g[3:]])
    tau = g_w + J.T @ (Lambda @ A_d + mu @ V_d - K @ x_err - D @ xd_err) + N @ (-Dn * v - Kn * (q - posture))
    np.testing.assert_allclose(tau_r, tau[3:], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(tau_base, tau[:3], rtol=1e-5, atol=1e-5)


def test_clamp_stiffness_is_the_spectral_clamp():
    """The compiled clamp equals V clip(e) Vᵀ of each symmetrized diagonal block (scipy's eigh),
    drops the coupling blocks, and leaves a stiffness inside the ranges as it is."""
    limits = ImpedanceLimits()
    (lo_t, hi_t), (lo_r, hi_r) = limits.translational_stiffness_range, limits.rotational_stiffness_range
    rng = np.random.default_rng(3)
    for _ in range(20):
        A = rng.normal(0.0, 1.0, (6, 6))
        K = A @ A.T * rng.uniform(100.0, 2000.0) + rng.normal(0.0, 50.0, (6, 6))  # not symmetric
        K[:3, :3] -= 800.0 * np.eye(3)  # some negative eigenvalues too
        out = clamp_stiffness(K, limits)
        for block, lo, hi in ((slice(0, 3), lo_t, hi_t), (slice(3, 6), lo_r, hi_r)):
            e, V = scipy.linalg.eigh(0.5 * (K[block, block] + K[block, block].T))
            expected = V @ np.diag(np.clip(e, lo, hi)) @ V.T
            np.testing.assert_allclose(out[block, block], expected, atol=1e-9 * max(1.0, np.abs(e).max()))
            assert np.all(np.linalg.eigvalsh(out[block, block]) >= lo - 1e-9)
            assert np.all(np.linalg.eigvalsh(out[block, block]) <= hi + 1e-9)
        assert not out[:3, 3:].any() and not out[3:, :3].any()
    inside = np.diag([800.0, 1200.0, 500.0, 40.0, 60.0, 20.0])
    np.testing.assert_allclose(clamp_stiffness(inside, limits), inside, rtol=1e-12, atol=1e-9)


@pytest.mark.parametrize("q, v", STATES)
def test_eq_7_closed_loop_with_and_without_the_nullspace_compensation(q, v):
    """On the model of Eq. (6) (M = diag(M_adm, M_r), C = diag(D_adm, C_r) from Christoffel symbols,
    J̇ by central differences), the controller's torque gives the accelerations q̈ = M⁻¹(τ - C q̇ - g),
    and from them the task-space residual r = Λ x̃̈ + (μ + D_d) x̃̇ + K x̃ (x̃̈ = J q̈ + J̇ q̇ - ẍ_d,
    x̃̇ = J q̇ - ẋ_d, F_ext = 0). The paper's law leaves r = -Λ (J M⁻¹ C - J̇)(I - J̄ J) q̇ (not the
    zero of Eq. 7 unless q̇ is in J's row space); with nullspace_compensation, r = 0."""
    from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceConfig

    residuals = {}
    for compensate in (False, True):
        controller = WholeBodyImpedanceController(WholeBodyImpedanceConfig(nullspace_compensation=compensate))
        model = controller.model
        model.SetState(q, v)
        X_WE = model.EndEffectorPose()
        X_WD = RigidTransform(RollPitchYaw(0.02, -0.01, 0.015), [0.01, -0.005, 0.008]) @ X_WE
        V_d = np.array([0.05, 0.02, -0.03, 0.1, 0.0, -0.05])
        A_d = np.array([0.3, -0.2, 0.1, 0.0, 0.5, 0.2])
        K = stiffness_matrix([600.0, 900.0, 400.0], [25.0, 30.0, 20.0])
        g = -model.plant.CalcGravityGeneralizedForces(model._context)
        tau_r, tau_base = mirror.law(controller, q, v, model, X_WD.translation(), tuple(pose_vector(X_WD)[3:]),
                                              V_d, A_d, K, q + 0.1, g[3:])
        # The plant side, independently of the controller's code.
        M_inv, J, J_dot, C, Lambda, J_bar, mu, D, x_err = independent_terms(controller, q, v, X_WE, X_WD, K)
        g_w = np.concatenate([np.zeros(3), g[3:]])
        qdd = M_inv @ (np.concatenate([tau_base, tau_r]) - C @ v - g_w)
        xd_err = J @ v - V_d
        xdd_err = J @ qdd + J_dot @ v - A_d
        residuals[compensate] = Lambda @ xdd_err + (mu + D) @ xd_err + K @ x_err
        leak = Lambda @ (J @ M_inv @ C - J_dot) @ (np.eye(10) - J_bar @ J) @ v
        scale = np.abs(K @ x_err).max()  # the size of the terms that cancel
    assert np.abs(leak).max() > 1e-3 * scale  # this q̇ has a null-space part that leaks
    np.testing.assert_allclose(residuals[False], -leak, rtol=1e-4, atol=1e-6 * scale)
    np.testing.assert_allclose(residuals[True], 0.0, atol=1e-6 * scale)

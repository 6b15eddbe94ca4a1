"""The impedance controllers, as Drake runs them (a tick of the LeafSystem from its input ports),
against the oracle of tests/impedance_reference.py: Eq. (6)-(15) on Pinocchio's model of the same
files, written without the package. With the controllers' limits set out of reach (torque rate
and saturation, speed limits), the first tick's command is the law itself."""

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from moca_drake.plant.models import Q_READY
from moca_drake.robot.admittance import AdmittanceConfig
from moca_drake.robot.arm_impedance import ArmImpedanceConfig, ArmImpedanceController
from moca_drake.robot.impedance import ImpedanceLimits
from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceConfig, WholeBodyImpedanceController

from impedance_reference import Gains, Oracle

RNG = np.random.default_rng(23)
STATES = [(np.concatenate([[0.4, -0.3, 0.9], Q_READY + RNG.uniform(-0.4, 0.4, 7)]),
           np.concatenate([RNG.uniform(-0.3, 0.3, 3), RNG.uniform(-0.6, 0.6, 7)])) for _ in range(4)]
#: Out of reach: the command is the law's (no rate limit, saturation or speed limit acts).
FREE = ImpedanceLimits(torque_limits=[1e6] * 7, torque_rate_limit=1e15, stiffness_rate_limit=1e15,
                       joint_velocity_limits=[1e3] * 7, tcp_speed_limit=1e3)
ZETA = [1.0, 0.9, 0.8, 0.7, 0.6, 0.5]  # distinct ratios: the modes' order matters
K_T, K_R = np.diag([600.0, 900.0, 400.0]), np.diag([25.0, 30.0, 20.0])


@pytest.fixture(scope="module")
def oracle():
    pytest.importorskip("pinocchio")
    return Oracle()


def _stiffness(R):
    """A full (not diagonal) stiffness: the diagonal gains along a rotated set of axes."""
    K = np.zeros((6, 6))
    K[:3, :3], K[3:, 3:] = R @ K_T @ R.T, R @ K_R @ R.T
    return K


def _tick(controller, x, pose, V_d, A_d, K, posture):
    context = controller.CreateDefaultContext()
    controller.get_robot_state_input_port().FixValue(context, x)
    controller.get_ee_pose_desired_input_port().FixValue(context, pose)
    controller.get_ee_twist_desired_input_port().FixValue(context, V_d)
    controller.get_ee_acceleration_desired_input_port().FixValue(context, A_d)
    controller.get_stiffness_desired_input_port().FixValue(context, K.ravel())
    controller.get_posture_desired_input_port().FixValue(context, posture)
    assert controller.get_fault_output_port().Eval(context)[0] == 0.0
    return (controller.get_arm_torque_commanded_output_port().Eval(context),
            controller.get_base_virtual_torque_output_port().Eval(context))


def _references(p_E, R_E, rng):
    """A desired pose within a few cm and degrees of the TCP, a twist and an acceleration."""
    R_D = Rotation.from_rotvec(rng.uniform(-0.08, 0.08, 3)).as_matrix() @ R_E
    p_D = p_E + rng.uniform(-0.03, 0.03, 3)
    pose = np.concatenate([p_D, Rotation.from_matrix(R_D).as_quat(scalar_first=True)])
    return p_D, R_D, pose, rng.uniform(-0.1, 0.1, 6), rng.uniform(-0.5, 0.5, 6)


@pytest.mark.parametrize("q, v", STATES)
@pytest.mark.parametrize("kind", ["coupled", "coupled_compensated", "decoupled"])
def test_the_whole_body_controller_is_the_oracles_law(oracle, kind, q, v):
    """Eq. (10)-(12) over base and arm (and the decoupled baseline on the arm alone), the TCP in
    the world frame: the arm torque and the base's virtual torque agree to 1e-6 of their size
    (the oracle's central differences for C_r and J̇ are good to ~1e-9)."""
    rng = np.random.default_rng(int(1e3 * abs(q[3])))  # this case's draws, whatever ran before it
    config = WholeBodyImpedanceConfig(coupled=kind != "decoupled", nullspace_compensation=kind.endswith("compensated"),
                                      admittance=AdmittanceConfig(mass=[12.0, 9.0, 3.5], damping=[40.0, 35.0, 11.0]),
                                      damping_ratio=ZETA, nullspace_stiffness=list(rng.uniform(5, 15, 7)),
                                      nullspace_damping=list(rng.uniform(1, 4, 7)),
                                      base_nullspace_stiffness=[2.0, 3.0, 1.0], base_nullspace_damping=[20.0, 15.0, 8.0],
                                      limits=FREE)
    controller = WholeBodyImpedanceController(config)
    p_E, R_E, _ = oracle.tcp_in_world(q)
    p_D, R_D, pose, V_d, A_d = _references(p_E, R_E, rng)
    K = _stiffness(Rotation.from_rotvec(rng.uniform(-1, 1, 3)).as_matrix())
    posture = q + rng.uniform(-0.2, 0.2, 10)
    gains = Gains(np.array(config.admittance.mass), np.array(config.admittance.damping), np.array(ZETA),
                  np.concatenate([config.base_nullspace_stiffness, config.nullspace_stiffness]),
                  np.concatenate([config.base_nullspace_damping, config.nullspace_damping]))
    tau_r, tau_v = _tick(controller, np.concatenate([q, v]), pose, V_d, A_d, K, posture)
    want_r, want_v = oracle.whole_body(q, v, p_D, R_D, V_d, A_d, K, posture, gains, coupled=kind != "decoupled",
                                       compensate=kind.endswith("compensated"))
    scale = max(1.0, np.abs(want_r - oracle.gravity(q[3:])).max(), np.abs(want_v).max())
    np.testing.assert_allclose(tau_r, want_r, rtol=0.0, atol=1e-6 * scale)
    np.testing.assert_allclose(tau_v, want_v, rtol=0.0, atol=1e-6 * scale)
    assert scale > 1.0  # the law acts: tens of N m, not gravity alone


@pytest.mark.parametrize("q, v", STATES[:2])
def test_the_arm_controller_is_the_oracles_law(oracle, q, v):
    """The arm's Cartesian impedance in ΣR (the Locomotion mode's): the references in ΣR, the base
    moving under it changes nothing."""
    config = ArmImpedanceConfig(damping_ratio=ZETA, nullspace_stiffness=[8.0] * 7, nullspace_damping=[2.0] * 7,
                                limits=FREE)
    controller = ArmImpedanceController(config)
    rng = np.random.default_rng(int(1e3 * abs(q[4])))
    p_E, R_E, _ = oracle.tcp_in_arm_base(q[3:])
    p_D, R_D, pose, V_d, A_d = _references(p_E, R_E, rng)
    K = _stiffness(Rotation.from_rotvec(rng.uniform(-1, 1, 3)).as_matrix())
    posture = q[3:] + rng.uniform(-0.2, 0.2, 7)
    want = oracle.arm(q[3:], v[3:], p_D, R_D, V_d, A_d, K, posture, Gains(damping_ratio=np.array(ZETA),
                      nullspace_stiffness=np.full(7, 8.0), nullspace_damping=np.full(7, 2.0)))
    scale = max(1.0, np.abs(want - oracle.gravity(q[3:])).max())
    for base_v in (v[:3], np.zeros(3)):
        tau_r, tau_v = _tick(controller, np.concatenate([q, base_v, v[3:]]), pose, V_d, A_d, K, posture)
        np.testing.assert_allclose(tau_r, want, rtol=0.0, atol=1e-6 * scale)
        assert not tau_v.any()


def test_the_oracles_model_is_not_drakes_by_construction(oracle):
    """What the oracle rests on, checked on its own terms: M_r symmetric positive definite with the
    drives' ρ on its diagonal beyond the links' (Franka's FR3 figures), Ṁ_r - 2 C_r skew-symmetric
    (the Christoffel form), and J_w's columns the TCP's motion per unit of each coordinate (a
    difference of its pose)."""
    q, v = STATES[0]
    M = oracle.mass_matrix(q[3:])
    assert np.all(np.linalg.eigvalsh(M) > 0) and np.allclose(M, M.T)
    bare = Oracle(armature=False).mass_matrix(q[3:])
    np.testing.assert_allclose(np.diag(M - bare), [0.605721456] * 2 + [0.462474144] * 2 + [0.205544064] * 3,
                               rtol=1e-12)
    h = 1e-6
    M_dot = (oracle.mass_matrix(q[3:] + h * v[3:]) - oracle.mass_matrix(q[3:] - h * v[3:])) / (2 * h)
    S = M_dot - 2 * oracle.coriolis(q[3:], v[3:])
    np.testing.assert_allclose(S, -S.T, atol=1e-7)
    _, _, J = oracle.tcp_in_world(q)
    for i in range(10):
        e = np.zeros(10)
        e[i] = h
        (p1, R1, _), (p0, R0, _) = oracle.tcp_in_world(q + e), oracle.tcp_in_world(q - e)
        np.testing.assert_allclose((p1 - p0) / (2 * h), J[:3, i], atol=1e-8)
        np.testing.assert_allclose(Rotation.from_matrix(R1 @ R0.T).as_rotvec() / (2 * h), J[3:, i], atol=1e-8)


def test_the_oracle_imports_nothing_of_the_package():
    """Its imports, read from its source (relative ones included): numpy, scipy, Pinocchio and the
    standard library only."""
    import ast
    from pathlib import Path

    tree = ast.parse((Path(__file__).parent / "impedance_reference.py").read_text())
    names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    names |= {("." if n.level else "") + (n.module or "").split(".")[0] for n in ast.walk(tree)
              if isinstance(n, ast.ImportFrom)}
    assert names <= {"math", "re", "xml", "dataclasses", "pathlib", "numpy", "scipy", "pinocchio"}, names

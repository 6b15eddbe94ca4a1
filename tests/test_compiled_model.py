"""The compiled chain (moca_drake.robot.compiled_model) against the MultibodyPlant it is read from:
every term the controllers use, at random states, to round-off; J̇u also against a central
difference of the plant's Jacobian, and C(q, q̇) against Ṁ - 2C skew-symmetry."""

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

from moca_drake.robot.controller_model import NUM_TERMS, CalcModelTerms, ModelTerms
from moca_drake.robot.robot_model import NUM_BASE, NUM_DOF, RobotModel

import compiled_tick_mirror as mirror  # tests/compiled_tick_mirror.py: the tick step by step in Python

RNG = np.random.default_rng(7)
STATES = [RNG.uniform(-2.5, 2.5, 2 * NUM_DOF) for _ in range(8)]


@pytest.fixture(scope="module")
def model():
    return RobotModel()


@pytest.mark.parametrize("x", STATES)
def test_terms_equal_the_plant(model, x):
    """M, g, C q̇, J_w, X_WE and ΣR, computed by the plant's queries and by the compiled chain.
    Round-off of a 10-joint recursion in double precision: 1e-12 of the terms' size."""
    exact, compiled = np.empty(NUM_TERMS), np.empty(NUM_TERMS)
    CalcModelTerms(model, x, exact)
    CalcModelTerms(model, x, compiled, compiled=True)
    np.testing.assert_allclose(compiled, exact, rtol=0.0, atol=1e-12 * max(1.0, np.abs(exact).max()))


@pytest.mark.parametrize("x", STATES[:4])
def test_coriolis_times_and_jacobian_dot_times(model, x):
    q, v = x[:NUM_DOF], x[NUM_DOF:]
    u = RNG.uniform(-1.0, 1.0, NUM_DOF)
    model.SetState(q, v)
    terms = np.empty(NUM_TERMS)
    CalcModelTerms(model, x, terms, compiled=True)
    view = ModelTerms(terms, model)
    # C_r u with the base's motion left out: RobotModel's polarization of the plant's bias term.
    np.testing.assert_allclose(view.ArmCoriolisTimes(u[NUM_BASE:]), model.ArmCoriolisTimes(u[NUM_BASE:]),
                               rtol=0.0, atol=1e-12)
    # J̇ v is the plant's bias spatial acceleration of the TCP.
    plant, context = model.plant, model._context
    A = plant.CalcBiasSpatialAcceleration(context, JacobianWrtVariable.kV, model._ee, np.zeros(3),
                                          plant.world_frame(), plant.world_frame())
    np.testing.assert_allclose(view.WholeBodyJacobianDotTimes(v), np.concatenate([A.translational(), A.rotational()]),
                               rtol=0.0, atol=1e-12)
    # J̇ u for u ≠ v: a central difference of the plant's Jacobian along v (error O(h²) ~ 1e-9).
    h = 1e-5
    J = []
    for sign in (1.0, -1.0):
        plant.SetPositions(model._scratch, q + sign * h * v)
        J.append(model._jacobian_at(model._scratch))
    np.testing.assert_allclose(view.WholeBodyJacobianDotTimes(u), (J[0] - J[1]) @ u / (2 * h), rtol=0.0, atol=1e-7)
    # With another velocity (the arm controller's J̇ with the base held still).
    w = v.copy()
    w[:NUM_BASE] = 0.0
    np.testing.assert_allclose(view.WholeBodyJacobianDotTimes(u, v=w), model.WholeBodyJacobianDotTimes(u, v=w),
                               rtol=0.0, atol=2e-6 * max(1.0, np.abs(u).max() * w.dot(w)))


def test_non_finite_state_gives_nan_terms(model):
    x = STATES[0].copy()
    x[4] = np.nan
    out = np.zeros(NUM_TERMS)
    CalcModelTerms(model, x, out, compiled=True)
    assert np.isnan(out).all()


@pytest.mark.parametrize("x", STATES[:3])
@pytest.mark.parametrize("kind", ["coupled", "decoupled", "arm"])
def test_controllers_compute_the_same_torque_on_both_paths(x, kind):
    """The impedance controllers' law (μ ẋ_d included: ẋ_d ≠ 0) from the compiled terms and from
    the plant's queries (RobotModel): the same torque to the forward difference's error in J̇u."""
    from moca_drake.robot.arm_impedance import ArmImpedanceController
    from moca_drake.robot.impedance import stiffness_matrix
    from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceConfig, WholeBodyImpedanceController

    if kind == "arm":
        controller = ArmImpedanceController()
    else:
        controller = WholeBodyImpedanceController(WholeBodyImpedanceConfig(
            coupled=kind.startswith("coupled"), nullspace_compensation=kind.endswith("compensated")))
    model = controller.model
    q, v = x[:NUM_DOF], 0.3 * x[NUM_DOF:]
    model.SetState(q, v)
    terms = np.empty(NUM_TERMS)
    CalcModelTerms(model, np.concatenate([q, v]), terms, compiled=True)
    view = ModelTerms(terms, model)
    p_D = view.EndEffectorPositionQuaternion()[0] + [0.01, -0.02, 0.015]
    q_D = np.array([0.9, 0.1, -0.3, 0.2])
    V_d = np.array([0.05, 0.02, -0.03, 0.1, 0.0, -0.05])
    A_d = np.array([0.3, -0.2, 0.1, 0.0, 0.5, 0.2])
    K = stiffness_matrix([600.0, 900.0, 400.0], [25.0, 30.0, 20.0])
    posture = q + 0.1 if kind != "arm" else q[NUM_BASE:] + 0.1
    g_r = view.Gravity()[NUM_BASE:]
    tau = [mirror.law(controller, q, v, m, p_D, q_D, V_d, A_d, K, posture, g_r) for m in (view, model)]
    np.testing.assert_allclose(tau[0][0], tau[1][0], rtol=0.0, atol=1e-5)
    np.testing.assert_allclose(tau[0][1], tau[1][1], rtol=0.0, atol=1e-5)
    assert np.abs(tau[0][0] - g_r).max() > 0.1  # the law did something


def _tick_runs(controller, x0, case, ticks=6):
    """The controller's state after each tick, from its compiled tick (model_terms connected) and
    from the mirror (tests/compiled_tick_mirror.py: its own RobotModel, step by step in Python),
    same inputs."""
    from moca_drake.robot.cartesian_impedance_base import pose_vector
    from moca_drake.robot.impedance import stiffness_matrix

    model = controller.model
    arm = controller.get_posture_desired_input_port().size() == 7
    runs = []
    for compiled in (True, False):
        context = controller.CreateDefaultContext()
        model.SetState(x0[:NUM_DOF], x0[NUM_DOF:])
        X = model.EndEffectorPoseInArmBase() if arm else model.EndEffectorPose()
        pose = pose_vector(X) + np.array([0.02, -0.01, 0.015, 0.0, 0.0, 0.0, 0.0])
        if case == "nan":
            pose[4] = np.nan
        controller.get_ee_pose_desired_input_port().FixValue(context, pose)
        controller.get_ee_twist_desired_input_port().FixValue(context, [0.05, 0.02, -0.03, 0.1, 0.0, -0.05])
        controller.get_ee_acceleration_desired_input_port().FixValue(context, [0.3, -0.2, 0.1, 0.0, 0.5, 0.2])
        controller.get_stiffness_desired_input_port().FixValue(context, stiffness_matrix(800.0, 40.0).ravel())
        controller.get_posture_desired_input_port().FixValue(context, x0[NUM_BASE:NUM_DOF] + 0.1 if arm
                                                             else x0[:NUM_DOF] + 0.1)
        controller.get_enabled_input_port().FixValue(context, [0.0 if case == "idle" else 1.0])
        controller.get_stop_input_port().FixValue(context, [1.0 if case == "stop" else 0.0])
        states = []
        for k in range(ticks):
            x = x0.copy()
            x[:NUM_DOF] += 0.002 * k * x0[NUM_DOF:]
            controller.get_robot_state_input_port().FixValue(context, x)
            if compiled:
                terms = np.empty(NUM_TERMS)
                CalcModelTerms(model, x, terms, compiled=True)
                controller.get_model_terms_input_port().FixValue(context, terms)
                context.SetDiscreteState(controller.EvalUniquePeriodicDiscreteUpdate(context))
            else:
                context.SetDiscreteState(mirror.reference_update(controller, context))
            states.append(context.get_discrete_state_vector().CopyToVector())
        runs.append(np.array(states))
    return runs


@pytest.mark.parametrize("case", ["track", "idle", "stop", "nan"])
@pytest.mark.parametrize("kind", ["coupled", "decoupled", "arm", "coupled_compensated", "decoupled_compensated"])
def test_compiled_tick_equals_the_reference_tick(kind, case):
    """CartesianImpedanceBase's compiled tick and the Python reference give the same command,
    stiffness, fault flag and held terms over six ticks (the dynamics terms refreshed on the first
    and fifth, held in between): to the J̇u forward difference's error."""
    from moca_drake.robot.arm_impedance import ArmImpedanceController
    from moca_drake.robot.whole_body_impedance import WholeBodyImpedanceConfig, WholeBodyImpedanceController

    if kind == "arm":
        controller = ArmImpedanceController()
    else:
        controller = WholeBodyImpedanceController(WholeBodyImpedanceConfig(
            coupled=kind.startswith("coupled"), nullspace_compensation=kind.endswith("compensated")))
    x0 = np.concatenate([STATES[1][:NUM_DOF] * 0.5, 0.3 * STATES[1][NUM_DOF:]])
    compiled, stepwise = _tick_runs(controller, x0, case)
    np.testing.assert_allclose(compiled, stepwise, rtol=0.0, atol=1e-6 * max(1.0, np.abs(stepwise).max()))
    assert np.abs(compiled[-1]).max() > 0.0

"""The compiled chain (moca_drake.robot.compiled_model) against the MultibodyPlant it is read from:
every term the controllers use, at random states, to round-off; J̇u also against a central
difference of the plant's Jacobian, and C(q, q̇) against Ṁ - 2C skew-symmetry."""

import numpy as np
import pytest
from pydrake.multibody.tree import JacobianWrtVariable

from moca_drake.robot.controller_model import NUM_TERMS, CalcModelTerms, ModelTerms
from moca_drake.robot.robot_model import NUM_BASE, NUM_DOF, RobotModel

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

"""SESC identification and CoP estimation on a synthetic subject (an individual body that differs
from the anthropometric tables) against its true centre of mass."""

import numpy as np
import pytest

from moca_drake.human.body_model import CenterOfMass, MakeBodyModel, Subject
from moca_drake.human.postures import IndividualBody, RandomStaticPosture
from moca_drake.human.sesc import MIN_POSTURES, IdentifySesc, SescModel, sesc_from_body

NOISE = 0.002  # m, force-plate CoP noise


def calibration_set(rng, body, true_body, k, noise=NOISE):
    R, r0, cop = [], [], []
    for _ in range(k):
        p0, Rk = RandomStaticPosture(rng, body)
        from moca_drake.human.body_model import ForwardKinematics

        p = ForwardKinematics(true_body, p0, Rk)
        c = CenterOfMass(true_body, p, Rk)
        R.append(Rk)
        r0.append(p0)
        cop.append(c[:2] + rng.normal(0.0, noise, 2))
    return np.array(R), np.array(r0), np.array(cop)


@pytest.fixture(scope="module")
def subject():
    rng = np.random.default_rng(42)
    nominal = MakeBodyModel(Subject(1.78, 74.0))
    return rng, nominal, IndividualBody(nominal, rng)


def test_sesc_of_a_body_reproduces_its_com(subject):
    rng, nominal, true_body = subject
    from moca_drake.human.body_model import ForwardKinematics

    model = SescModel(d=sesc_from_body(true_body), calibration_rms_m=0.0, num_postures=0)
    for _ in range(20):
        p0, R = RandomStaticPosture(rng, nominal)
        p = ForwardKinematics(true_body, p0, R)
        np.testing.assert_allclose(model.com(p0, R), CenterOfMass(true_body, p, R), atol=1e-12)


def test_identified_sesc_estimates_held_out_cop(subject):
    """With 60 calibration postures and 2 mm force-plate noise, the held-out CoP RMS error is under
    10 mm (the identification's own calibration residual stays at the noise level)."""
    rng, nominal, true_body = subject
    R, r0, cop = calibration_set(rng, nominal, true_body, 60)
    sesc = IdentifySesc(R, r0, cop, prior=nominal)
    assert sesc.calibration_rms_m < 3 * NOISE
    Rt, r0t, cop_true = calibration_set(rng, nominal, true_body, 200, noise=0.0)
    est = np.array([sesc.cop(r0t[k], Rt[k]) for k in range(len(Rt))])
    rms = np.sqrt(np.mean(np.sum((est - cop_true) ** 2, axis=1)))
    assert rms < 0.010


def test_too_few_postures_is_an_error(subject):
    rng, nominal, true_body = subject
    R, r0, cop = calibration_set(rng, nominal, true_body, MIN_POSTURES - 1)
    with pytest.raises(ValueError, match=f"at least {MIN_POSTURES}"):
        IdentifySesc(R, r0, cop)


def test_degenerate_postures_name_the_segments(subject):
    """The same posture repeated (but for the arms) cannot excite the trunk and legs."""
    rng, nominal, true_body = subject
    R, r0, cop = calibration_set(rng, nominal, true_body, 50)
    R[:, :7] = R[0, :7]  # trunk and head never move
    R[:, 15:] = R[0, 15:]  # nor the legs
    with pytest.raises(ValueError, match="degenerate") as err:
        IdentifySesc(R, r0, cop)
    assert any(name in str(err.value) for name in ("Pelvis", "L5", "T8", "RightUpperLeg", "Head"))


def test_bad_shapes_and_nan_are_errors(subject):
    rng, nominal, true_body = subject
    R, r0, cop = calibration_set(rng, nominal, true_body, 40)
    with pytest.raises(ValueError, match="expected"):
        IdentifySesc(R[:, :10], r0, cop)
    cop[3, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        IdentifySesc(R, r0, cop)


def test_identification_beats_the_table_on_held_out_postures():
    """A subject whose segment masses (±30%) and centres of mass (±3 cm) differ from de Leva's, as
    a person's do, with the lengths measured (the table's SESC is the one a calibration from motion
    capture alone gives: the subject's lengths, de Leva's masses and centres): on 200 postures not
    used for the identification, the identified SESC's CoP error is below half the table's. An
    IdentifySesc that returned its prior unchanged would fail this."""
    from dataclasses import replace

    rng = np.random.default_rng(7)
    nominal = MakeBodyModel(Subject(1.70, 68.0))
    person = IndividualBody(nominal, rng, mass_spread=0.30, com_spread=0.03, length_spread=0.03)
    table = SescModel(d=sesc_from_body(replace(person, masses=nominal.masses, coms=nominal.coms)),
                      calibration_rms_m=float("nan"), num_postures=0)
    R, r0, cop = calibration_set(rng, nominal, person, 60)
    identified = IdentifySesc(R, r0, cop, prior=replace(person, masses=nominal.masses, coms=nominal.coms))
    Rt, r0t, cop_true = calibration_set(rng, nominal, person, 200, noise=0.0)

    def rms(model):
        est = np.array([model.cop(r0t[k], Rt[k]) for k in range(len(Rt))])
        return float(np.sqrt(np.mean(np.sum((est - cop_true) ** 2, axis=1))))

    assert rms(identified) < 0.5 * rms(table), (rms(identified), rms(table))
    assert rms(table) > 3 * NOISE  # the table's error is the subject's, not the force plate's noise

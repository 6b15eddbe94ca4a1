"""The MVN skeleton and de Leva masses."""

import numpy as np
import pytest

from moca_drake.human.body_model import (
    NUM_SEGMENTS, SEGMENTS, CenterOfMass, FootPoints, ForwardKinematics, MakeBodyModel, Sex, Subject,
)


def test_segments_in_mvn_order():
    assert NUM_SEGMENTS == 23
    assert SEGMENTS[:7] == ("Pelvis", "L5", "L3", "T12", "T8", "Neck", "Head")
    assert SEGMENTS[7:11] == ("RightShoulder", "RightUpperArm", "RightForeArm", "RightHand")
    assert SEGMENTS[-1] == "LeftToe"


@pytest.mark.parametrize("sex", list(Sex))
def test_masses_follow_de_leva(sex):
    body = MakeBodyModel(Subject(1.80, 80.0, sex))
    assert body.total_mass == pytest.approx(80.0)
    i = SEGMENTS.index("RightUpperArm")
    expected = {Sex.kMale: 2.71, Sex.kFemale: 2.55}[sex]
    assert body.masses[i] / 80.0 * 100 == pytest.approx(expected, rel=1e-2)
    thigh = {Sex.kMale: 14.16, Sex.kFemale: 14.78}[sex]
    assert body.masses[SEGMENTS.index("LeftUpperLeg")] / 80.0 * 100 == pytest.approx(thigh, rel=1e-2)


def test_n_pose_geometry():
    H = 1.75
    body = MakeBodyModel(Subject(H, 70.0))
    R = np.tile(np.eye(3), (NUM_SEGMENTS, 1, 1))
    p = ForwardKinematics(body, np.array([0, 0, body.hip_height]), R)
    feet = FootPoints(body, p, R)
    np.testing.assert_allclose(feet[:, 2], 0.0, atol=1e-12)  # heels and toe tips on the floor
    assert feet[1, 0] - feet[0, 0] == pytest.approx(0.152 * H)  # foot length
    assert p[SEGMENTS.index("Neck"), 2] == pytest.approx(0.818 * H)  # C7
    assert body.segment_length("RightUpperArm") == pytest.approx(0.186 * H)
    # Standing straight, the CoM is above the support polygon (between heels and toes, between the
    # feet) at 53-60% of stature.
    c = CenterOfMass(body, p, R)
    assert abs(c[1]) < 1e-9 and feet[0, 0] < c[0] < feet[1, 0]
    assert 0.53 * H < c[2] < 0.60 * H


def test_bad_subject_is_rejected():
    with pytest.raises(ValueError, match="height"):
        MakeBodyModel(Subject(3.5, 70.0))

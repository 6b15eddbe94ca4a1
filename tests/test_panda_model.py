"""The Panda model against Franka's published tables: modified-DH kinematics, joint limits, and the
identified inertials of Gaz et al. 2019 (the tables below are typed in from those sources)."""

import numpy as np
import pytest
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.framework import DiagramBuilder

from moca_drake.plant.models import Q_READY
from moca_drake.plant.moca_plant import AddMocaPlant

# Franka's modified-DH table (Craig): a_{i-1}, d_i, alpha_{i-1}; the flange is a fixed 8th row.
MDH = [
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -np.pi / 2),
    (0.0, 0.316, np.pi / 2),
    (0.0825, 0.0, np.pi / 2),
    (-0.0825, 0.384, -np.pi / 2),
    (0.0, 0.0, np.pi / 2),
    (0.088, 0.0, np.pi / 2),
]
FLANGE_D = 0.107

# Franka control-parameters table: q_min, q_max, dq_max, tau_max.
LIMITS = [
    (-2.8973, 2.8973, 2.1750, 87.0),
    (-1.7628, 1.7628, 2.1750, 87.0),
    (-2.8973, 2.8973, 2.1750, 87.0),
    (-3.0718, -0.0698, 2.1750, 87.0),
    (-2.8973, 2.8973, 2.6100, 12.0),
    (-0.0175, 3.7525, 2.6100, 12.0),
    (-2.8973, 2.8973, 2.6100, 12.0),
]

# Gaz et al. 2019 (franka_description inertial.yaml): m, c, [Ixx Ixy Ixz Iyy Iyz Izz] about the CoM.
GAZ = {
    2: (0.646926, (-3.141e-3, -2.872e-2, 3.495e-3), (7.9620e-3, -3.9250e-3, 1.0254e-2, 2.8110e-2, 7.0400e-4, 2.5995e-2)),
    3: (3.228604, (2.7518e-2, 3.9252e-2, -6.6502e-2), (3.7242e-2, -4.7610e-3, -1.1396e-2, 3.6155e-2, -1.2805e-2, 1.0830e-2)),
    4: (3.587895, (-5.317e-2, 1.04419e-1, 2.7454e-2), (2.5853e-2, 7.7960e-3, -1.3320e-3, 1.9552e-2, 8.6410e-3, 2.8323e-2)),
    5: (1.225946, (-1.1953e-2, 4.1065e-2, -3.8437e-2), (3.5549e-2, -2.1170e-3, -4.0370e-3, 2.9474e-2, 2.2900e-4, 8.6270e-3)),
    6: (1.666555, (6.0149e-2, -1.4117e-2, -1.0517e-2), (1.9640e-3, 1.0900e-4, -1.1580e-3, 4.3540e-3, 3.4100e-4, 5.4330e-3)),
    7: (0.735522, (1.0517e-2, -4.252e-3, 6.1597e-2), (1.2516e-2, -4.2800e-4, -1.1960e-3, 1.0027e-2, -7.4100e-4, 4.8150e-3)),
}
# Link 1: Gaz's m, c_x, c_y, Izz and Ixy; c_z from franka_description; Ixx, Iyy (and Ixz = Iyz = 0)
# chosen as documented in models/README.md, since a fixed-base identification cannot see them.
LINK1 = (4.970684, (3.875e-3, 2.081e-3, -4.762e-2), (3.265e-2, -1.3900e-4, 0.0, 2.884e-2, 0.0, 9.1170e-3))


def mdh_forward_kinematics(q):
    """Flange pose in panda_link0 from the modified-DH table: T = RotX(α)·TransX(a)·RotZ(θ)·TransZ(d)."""
    def rot_x(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[1, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])

    def rot_z(a):
        c, s = np.cos(a), np.sin(a)
        return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])

    def trans(x, y, z):
        T = np.eye(4)
        T[:3, 3] = (x, y, z)
        return T

    T = np.eye(4)
    for (a, d, alpha), theta in zip(MDH, q):
        T = T @ rot_x(alpha) @ trans(a, 0, 0) @ rot_z(theta) @ trans(0, 0, d)
    return T @ trans(0, 0, FLANGE_D)


@pytest.fixture(scope="module")
def moca():
    return AddMocaPlant(DiagramBuilder(), "empty")


def _configurations():
    rng = np.random.default_rng(7)
    lo = np.array([l[0] for l in LIMITS])
    hi = np.array([l[1] for l in LIMITS])
    qs = [Q_READY, np.zeros(7), lo + 0.01, hi - 0.01]
    qs += [rng.uniform(lo, hi) for _ in range(10)]
    return qs


@pytest.mark.parametrize("q", _configurations())
def test_forward_kinematics_equals_modified_dh(moca, q):
    plant = moca.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, moca.panda, q)
    X = plant.GetFrameByName("panda_link8").CalcPose(context, plant.GetFrameByName("panda_link0"))
    T = mdh_forward_kinematics(q)
    np.testing.assert_allclose(X.translation(), T[:3, 3], atol=1e-6)
    # Orientation error angle below 1e-6 rad.
    R_err = X.rotation().matrix().T @ T[:3, :3]
    angle = np.arccos(np.clip((np.trace(R_err) - 1) / 2, -1, 1))
    assert angle < 1e-6


def test_flange_at_q_ready(moca):
    plant = moca.plant
    context = plant.CreateDefaultContext()
    plant.SetPositions(context, moca.panda, Q_READY)
    X = plant.GetFrameByName("panda_link8").CalcPose(context, plant.GetFrameByName("panda_link0"))
    np.testing.assert_allclose(X.translation(), [0.3069, 0.0, 0.5903], atol=1e-4)
    np.testing.assert_allclose(X.rotation().matrix()[:, 2], [0, 0, -1], atol=1e-9)  # flange z down


def test_default_posture_is_q_ready(moca):
    np.testing.assert_allclose(moca.plant.GetDefaultPositions(moca.panda), Q_READY, atol=1e-12)


def test_joint_limits_equal_franka_table(moca):
    for joint, (q_min, q_max, dq_max, tau_max) in zip(moca.arm_joints, LIMITS):
        assert joint.position_lower_limits()[0] == pytest.approx(q_min)
        assert joint.position_upper_limits()[0] == pytest.approx(q_max)
        assert joint.velocity_upper_limits()[0] == pytest.approx(dq_max)
        assert joint.velocity_lower_limits()[0] == pytest.approx(-dq_max)
    np.testing.assert_allclose(moca.arm_effort_limits(), [l[3] for l in LIMITS])


@pytest.mark.parametrize("link", range(1, 8))
def test_link_inertials_equal_documented_tables(moca, link):
    m, c, (Ixx, Ixy, Ixz, Iyy, Iyz, Izz) = LINK1 if link == 1 else GAZ[link]
    body = moca.plant.GetBodyByName(f"panda_link{link}")
    M_BBo_B = body.default_spatial_inertia()
    assert M_BBo_B.get_mass() == pytest.approx(m, rel=1e-9)
    np.testing.assert_allclose(M_BBo_B.get_com(), c, atol=1e-9)
    I_BBcm = M_BBo_B.Shift(M_BBo_B.get_com()).CalcRotationalInertia().CopyToFullMatrix3()
    expected = np.array([[Ixx, Ixy, Ixz], [Ixy, Iyy, Iyz], [Ixz, Iyz, Izz]])
    np.testing.assert_allclose(I_BBcm, expected, atol=1e-9)
    # Every inertia is physically valid (positive definite, triangle inequality).
    assert SpatialInertia(m, c, M_BBo_B.get_unit_inertia()).IsPhysicallyValid()


def test_total_masses(moca):
    plant = moca.plant
    context = plant.CreateDefaultContext()
    arm = sum(GAZ[i][0] for i in GAZ) + LINK1[0] + 0.629769  # + link0 (franka_description)
    assert plant.CalcTotalMass(context, [moca.panda]) == pytest.approx(arm, rel=1e-9)
    assert plant.CalcTotalMass(context, [moca.softhand]) == pytest.approx(0.48, abs=1e-9)
    # SUMMIT-XL STEEL (Robotnik description): 25 kg chassis + four 6.5 kg wheels.
    assert plant.CalcTotalMass(context, [moca.summit_xl]) == pytest.approx(51.0, abs=1e-9)

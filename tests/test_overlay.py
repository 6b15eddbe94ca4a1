"""The overlay's geometry (moca_drake.analysis.overlay): the stiffness ellipsoid, the virtual-torque arrow,
the operator's bones, and its parts chosen from the command line. The drawing itself is found in
the rendered page by tests/test_html_playback.py."""

import math

import numpy as np
import pytest

from moca_drake.errors import InputError
from moca_drake.analysis.overlay import PARTS, ArrowPose, OverlayConfig, StiffnessEllipsoid, _bones


def test_the_ellipsoid_is_the_stiffness_scaled():
    """Axes along K's eigenvectors, semi-axes its eigenvalues times the scale: R diag(a) Rᵀ = s K,
    R a proper rotation; the paper's door K (x stiff) gives the longest axis along x."""
    rng = np.random.default_rng(3)
    for _ in range(20):
        Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        K = Q @ np.diag(rng.uniform(200.0, 3000.0, 3)) @ Q.T
        R, axes = StiffnessEllipsoid(K, 8e-5)
        M = R.matrix()
        np.testing.assert_allclose(M @ np.diag(axes) @ M.T, 8e-5 * K, atol=1e-12)
        assert np.linalg.det(M) == pytest.approx(1.0)
    R, axes = StiffnessEllipsoid(np.diag([2800.0, 1062.0, 1281.0]), 8e-5)
    longest = R.matrix()[:, np.argmax(axes)]
    assert abs(longest[0]) == pytest.approx(1.0) and max(axes) == pytest.approx(0.224)
    assert StiffnessEllipsoid(np.full((3, 3), np.nan), 8e-5) is None
    _, axes = StiffnessEllipsoid(np.diag([-5.0, 100.0, 100.0]), 1.0)
    assert axes.min() == 0.0  # not positive semi-definite: drawn flat, not inverted


def test_the_arrow_points_along_the_force_and_grows_with_it():
    X, length = ArrowPose(np.array([1.0, 2.0]), np.array([3.0, -4.0]), 1.35, 0.03)
    np.testing.assert_allclose(X.translation(), [1.0, 2.0, 1.35])
    np.testing.assert_allclose(X.rotation().matrix()[:, 2], [0.6, -0.8, 0.0], atol=1e-12)
    assert length == pytest.approx(0.03 * 5.0)
    assert ArrowPose(np.zeros(2), np.zeros(2), 1.0, 0.03) is None
    assert ArrowPose(np.zeros(2), np.array([np.nan, 1.0]), 1.0, 0.03) is None


def test_bones_run_from_parent_to_child():
    """A cylinder of length L centred at the midpoint with z along p1 - p0 has its ends at p0, p1."""
    rng = np.random.default_rng(0)
    p0, p1 = rng.normal(size=(30, 3)), rng.normal(size=(30, 3))
    p1[5] = p0[5]  # a zero-length bone has no direction
    p1[7] = p0[7] + [0.3, 0.0, 0.0]  # along x, where the helper axis switches
    R, centres, ok = _bones(p0, p1)
    assert not ok[5] and ok.sum() == 29
    for k in np.flatnonzero(ok):
        L = np.linalg.norm(p1[k] - p0[k])
        np.testing.assert_allclose(R[k].T @ R[k], np.eye(3), atol=1e-12)
        assert np.linalg.det(R[k]) == pytest.approx(1.0)
        np.testing.assert_allclose(centres[k] + 0.5 * L * R[k][:, 2], p1[k], atol=1e-12)
        np.testing.assert_allclose(centres[k] - 0.5 * L * R[k][:, 2], p0[k], atol=1e-12)


def test_parts_are_chosen_by_name():
    assert all(getattr(OverlayConfig.Parse("all"), p) for p in PARTS)
    assert not OverlayConfig.Parse("none").enabled()
    chosen = OverlayConfig.Parse("operator, stiffness")
    assert chosen.operator and chosen.stiffness and not (chosen.support or chosen.virtual_torque or chosen.mode)
    with pytest.raises(InputError, match="--overlay operator,wings: unknown part.*wings"):
        OverlayConfig.Parse("operator,wings")


def test_overlay_period_is_the_recordings_frame_rate():
    from moca_drake.analysis.visualization import StartRecording
    import inspect

    fps = inspect.signature(StartRecording).parameters["frames_per_second"].default
    assert OverlayConfig().period == pytest.approx(1.0 / fps)
    assert math.isclose(OverlayConfig().ellipsoid_scale * 3000.0, 0.24)

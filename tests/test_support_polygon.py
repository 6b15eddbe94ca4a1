"""The support polygon, the dead-zone and ΔCP."""

import numpy as np
import pytest

from moca_drake.human.support_polygon import DeadZoneMeasure, MakeDeadZone, polygon_area_centroid

# Feet 0.25 m long, 0.3 m apart, facing +x: right heel, right toe, left heel, left toe.
FEET = np.array([[-0.05, -0.15], [0.20, -0.15], [-0.05, 0.15], [0.20, 0.15]])


@pytest.mark.parametrize("measure, fraction", [(DeadZoneMeasure.kArea, 0.5), (DeadZoneMeasure.kArea, 0.3),
                                               (DeadZoneMeasure.kSize, 0.5)])
def test_dead_zone_is_the_scaled_polygon(measure, fraction):
    zone = MakeDeadZone(FEET, fraction, measure)
    a_support, c = polygon_area_centroid(zone.support)
    a_zone, c_zone = polygon_area_centroid(zone.zone)
    assert a_support == pytest.approx(0.25 * 0.30)
    expected = fraction if measure is DeadZoneMeasure.kArea else fraction ** 2
    assert a_zone / a_support == pytest.approx(expected)
    np.testing.assert_allclose(c_zone, c)


def test_displacement_is_zero_inside_and_the_distance_to_the_closest_side_outside():
    zone = MakeDeadZone(FEET, 0.5)
    half_x = 0.125 * np.sqrt(0.5)  # the zone's half length along x
    center = np.array([0.075, 0.0])
    np.testing.assert_array_equal(zone.displacement(center), 0.0)
    np.testing.assert_array_equal(zone.displacement(center + [half_x - 1e-4, 0.0]), 0.0)
    # 3 cm beyond the front side: ΔCP = (0.03, 0).
    np.testing.assert_allclose(zone.displacement(center + [half_x + 0.03, 0.0]), [0.03, 0.0], atol=1e-12)
    # Beyond a corner: the vector from the corner.
    half_y = 0.15 * np.sqrt(0.5)
    corner = center + [half_x, half_y]
    np.testing.assert_allclose(zone.displacement(corner + [0.02, 0.01]), [0.02, 0.01], atol=1e-12)


def test_stance_frame_follows_the_feet():
    """Feet turned 90°: leaning along world +y is forward in the stance frame."""
    R = np.array([[0.0, -1.0], [1.0, 0.0]])
    zone = MakeDeadZone(FEET @ R.T, 0.5)
    np.testing.assert_allclose(zone.forward, [0.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(zone.to_stance(np.array([0.0, 0.02])), [0.02, 0.0], atol=1e-12)


def test_bad_feet_are_errors():
    with pytest.raises(ValueError, match="4 finite"):
        MakeDeadZone(FEET[:3], 0.5)
    with pytest.raises(ValueError, match="collinear"):
        MakeDeadZone(np.array([[0, 0], [1, 0], [2, 0], [3, 0.0]]), 0.5)
    with pytest.raises(ValueError, match="fraction"):
        MakeDeadZone(FEET, 1.5)


def test_compiled_dead_zone_equals_the_reference():
    """dead_zone_displacement (the CoP estimator's compiled frame) equals MakeDeadZone's ΔCP in the
    stance frame, and refuses the same degenerate point sets, over random feet: spread, collinear
    and with coincident points."""
    from moca_drake.human.support_polygon import dead_zone_displacement

    rng = np.random.default_rng(3)
    compared = refused = 0
    for trial in range(3000):
        pts = rng.normal(size=(4, 2)) * rng.choice([0.01, 0.2, 1.0])
        if trial % 7 == 0:
            pts[2] = pts[0] + (pts[1] - pts[0]) * rng.uniform()  # three on a line
        if trial % 11 == 0:
            pts[3] = pts[1]  # two coincide
        if trial % 13 == 0:
            pts[:, 1] = 0.0  # all on a line
        cop = rng.normal(size=2) * 0.3
        for measure, fraction in ((DeadZoneMeasure.kArea, 0.5), (DeadZoneMeasure.kSize, 0.3)):
            scale = np.sqrt(fraction) if measure is DeadZoneMeasure.kArea else fraction
            out = np.zeros(2)
            ok = dead_zone_displacement(pts, scale, cop, out)
            try:
                zone = MakeDeadZone(pts, fraction, measure)
            except ValueError:
                assert not ok
                refused += 1
                continue
            assert ok
            np.testing.assert_allclose(out, zone.to_stance(zone.displacement(cop)), rtol=1e-9, atol=1e-12)
            compared += 1
    assert compared > 4000 and refused > 100

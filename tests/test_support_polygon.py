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

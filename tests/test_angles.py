import numpy as np
import pytest

from drogue.angles import (
    angle_between_deg,
    angles_to_direction,
    direction_to_angles,
    effective_direction,
    range_to_riser_length,
    ray_to_riser_direction,
)


def test_hand_computed_angles():
    pitch, yaw = direction_to_angles([[1, 0, 0], [1, 0, 1], [1, 1, 0], [1, -1, -1], [2, 0, -2 * np.sqrt(3)]])
    np.testing.assert_allclose(pitch, [0, 45, 0, -45, -60], atol=1e-12)
    np.testing.assert_allclose(yaw, [0, 0, 45, -45, 0], atol=1e-12)


def test_angles_follow_paper_equations_17_and_18():
    # phi = arctan(Z / X), xi = arctan(Y / X) with X along the riser axis
    x, y, z = 30.0, -7.0, 12.0
    pitch, yaw = direction_to_angles([x, y, z])
    assert pitch == pytest.approx(np.degrees(np.arctan(z / x)))
    assert yaw == pytest.approx(np.degrees(np.arctan(y / x)))


def test_round_trip_over_the_film_range():
    pitch, yaw = np.meshgrid(np.linspace(-50, 50, 21), np.linspace(-40, 40, 17))
    d = angles_to_direction(pitch, yaw)
    np.testing.assert_allclose(np.linalg.norm(d, axis=-1), 1.0, atol=1e-14)
    back_pitch, back_yaw = direction_to_angles(d)
    np.testing.assert_allclose(back_pitch, pitch, atol=1e-10)
    np.testing.assert_allclose(back_yaw, yaw, atol=1e-10)


def test_direction_is_tan_form():
    d = angles_to_direction(20.0, -10.0)
    np.testing.assert_allclose(d / d[0], [1.0, np.tan(np.radians(-10)), np.tan(np.radians(20))], atol=1e-14)


def test_effective_drogue_is_normalized_mean_of_unit_vectors():
    d1 = angles_to_direction(10.0, 20.0)
    d2 = 5.0 * angles_to_direction(40.0, -20.0)  # a vector's length must not weight the mean
    pitch, yaw = direction_to_angles(effective_direction(d1, d2))
    mean = (angles_to_direction(10.0, 20.0) + angles_to_direction(40.0, -20.0)) / 2
    assert pitch == pytest.approx(np.degrees(np.arctan2(mean[2], mean[0])), abs=1e-12)
    assert yaw == pytest.approx(np.degrees(np.arctan2(mean[1], mean[0])), abs=1e-12)
    assert pitch != pytest.approx(25.0, abs=0.1)  # it is not the mean of the angles


def test_bad_shape_is_rejected():
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        direction_to_angles([1.0, 2.0])


def test_a_vent_seen_at_its_range_gives_its_riser_length():
    camera, attach = np.array([1.2, -0.4, 0.9]), np.array([1.4, 0.3, 0.75])
    riser = angles_to_direction(np.array([24.0, 10.0, -15.0]), np.array([5.0, -20.0, 12.0]))
    for length in (28.0, 32.0, 35.5):
        vent = attach + length * riser
        ray = (vent - camera) / np.linalg.norm(vent - camera, axis=1, keepdims=True)
        reported = ray_to_riser_direction(camera, ray, attach, 32.0)  # what the tracker reports, at its trailing distance
        measured_range = np.linalg.norm(vent - camera, axis=1)
        np.testing.assert_allclose(range_to_riser_length(camera, reported, attach, 32.0, measured_range), length, atol=1e-9)


def test_angle_between_unit_vectors_in_degrees_elementwise_and_safe_at_the_ends():
    a = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    b = np.array([[1.0, 0.0, 0.0], [np.sqrt(0.5), np.sqrt(0.5), 0.0], [-1.0, 1e-17, 0.0]])
    np.testing.assert_allclose(angle_between_deg(a, b), [0.0, 45.0, 180.0], atol=1e-6)
    assert angle_between_deg(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0 + 1e-15])) == 0.0  # rounding past 1

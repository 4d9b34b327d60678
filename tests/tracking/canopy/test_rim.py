"""The rim's helpers (drogue.tracking.canopy.rim), each small and exact: the colour step, the gradient, the median, the
ellipse's radial distance, the robust fit's outer ring, the vent's basis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from drogue.tracking.canopy.rim import (
    LOCATE_SIGMA_PX,
    RIM_RAYS,
    STEP_PX,
    STEP_WINDOW_PX,
    Ellipse,
    _distances,
    _edge_strength,
    _ellipse,
    _gradient_at,
    _median,
    _robust_fit,
    vent_basis,
)


def test_a_step_gives_its_contrast_and_a_thin_line_only_its_share_of_the_window():
    n = 60
    step = np.zeros((1, n, 1), np.float32)
    step[0, 30:] = 100.0
    strength = _edge_strength(step)
    w = int(STEP_WINDOW_PX / STEP_PX)
    assert strength.max() == pytest.approx(100.0) and int(np.argmax(strength)) in (29, 30)
    line = np.zeros((1, n, 1), np.float32)
    line[0, 30:32] = 100.0  # 1 px wide at the 0.5 px step
    assert _edge_strength(line).max() == pytest.approx(100.0 * 2 / w)
    assert np.all(strength[0, :w] == 0) and np.all(strength[0, n - w :] == 0)  # no step where a window is cut short


def test_the_helpers_agree_with_their_plain_definitions():
    """The step, the gradient, the median and the ellipse's radial distance, each against the plain computation it
    stands in for (a cumulative sum of the windows, scipy's filter, numpy's median, the ellipse's polar form)."""
    from scipy.ndimage import gaussian_filter1d

    rng = np.random.default_rng(4)
    profiles = rng.uniform(0, 255, (5, 47, 3)).astype(np.float32)
    w = int(round(STEP_WINDOW_PX / STEP_PX))
    plain = np.zeros((5, 47))
    for j in range(w, 47 - w):
        inside, outside = profiles[:, j - w : j].mean(axis=1), profiles[:, j + 1 : j + w + 1].mean(axis=1)
        plain[:, j] = np.linalg.norm(inside - outside, axis=-1)
    np.testing.assert_allclose(_edge_strength(profiles), plain, rtol=1e-4, atol=1e-3)
    first = np.array([0, 3, 20, 38, 40])
    full = np.sqrt(np.sum(gaussian_filter1d(profiles.astype(np.float64), LOCATE_SIGMA_PX / STEP_PX, axis=1, order=1, mode="nearest") ** 2, axis=-1))
    expected = full[np.arange(5)[:, None], first[:, None] + np.arange(7)]
    np.testing.assert_allclose(_gradient_at(profiles, first, 7), expected, rtol=1e-9, atol=1e-9)
    for n in (7, 8):
        values = rng.normal(size=n)
        assert _median(values) == np.median(values)
    centre, a, b, theta = np.array([3.0, -2.0]), 40.0, 25.0, 0.6
    phi = rng.uniform(0, 2 * np.pi, 9)
    scale = rng.uniform(0.5, 1.5, 9)  # points inside and outside, along rays from the centre
    c, s_ = math.cos(theta), math.sin(theta)
    x, y = a * np.cos(phi), b * np.sin(phi)
    on = centre + np.column_stack([x * c - y * s_, x * s_ + y * c])
    points = centre + scale[:, None] * (on - centre)
    np.testing.assert_allclose(
        _distances(points, Ellipse(centre, a, b, theta)), (scale - 1) * np.linalg.norm(on - centre, axis=1), rtol=1e-12, atol=1e-9
    )


def test_a_rim_whose_edge_is_lost_on_some_rays_is_fitted_on_its_outer_ring():
    """Where the canopy's edge is not on the film (a pale skirt band on a pale sky), the search takes an inner edge
    on those rays, several pixels inside: the fit keeps the outer ring (a search can only err inward)."""
    rng = np.random.default_rng(2)
    phi = 2 * np.pi * np.arange(RIM_RAYS) / RIM_RAYS
    a, b = 60.0, 48.0
    radius = a * b / np.sqrt((b * np.cos(phi)) ** 2 + (a * np.sin(phi)) ** 2)
    lost = ((phi > 0.3) & (phi < 1.6)) | ((phi > 3.5) & (phi < 4.6)) | ((phi > 5.6) & (phi < 6.0))  # gores of pale fabric
    radius = radius + rng.normal(0, 0.15, RIM_RAYS) - np.where(lost, rng.uniform(4, 7, RIM_RAYS), 0.0)
    points = np.column_stack([radius * np.cos(phi), radius * np.sin(phi)]) / 841.9
    assert 0.3 < lost.mean() < 0.45
    fit = _robust_fit(points, 841.9)
    assert fit.ellipse.semi_major * 841.9 == pytest.approx(a, abs=0.15) and fit.ellipse.semi_minor * 841.9 == pytest.approx(b, abs=0.15)
    assert not fit.kept[lost].any() and fit.kept[~lost].mean() > 0.95 and fit.residual_px < 0.3


def test_the_vent_basis_is_orthonormal_with_z_along_the_vent_ray():
    ray = np.array([0.3, -0.2, 1.0])
    basis = vent_basis(ray)
    np.testing.assert_allclose(basis @ basis.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(basis[2], ray / np.linalg.norm(ray), atol=1e-12)
    z = basis[2]
    x = np.array([1.0, 0.0, 0.0]) - z[0] * z  # x as near the camera's x as can be: its projection on the plane
    np.testing.assert_allclose(basis[0], x / np.linalg.norm(x), atol=1e-12)


def test_an_ellipse_is_given_with_its_major_axis_first():
    t = np.linspace(0, 2 * np.pi, 50, endpoint=False)
    points = np.column_stack([10 + 3 * np.cos(t), 5 + 7 * np.sin(t)])  # taller than wide
    ellipse = _ellipse(points)
    np.testing.assert_allclose(ellipse.centre, [10, 5], atol=1e-3)
    assert (ellipse.semi_major, ellipse.semi_minor) == pytest.approx((7, 3), abs=1e-3)
    assert abs(math.sin(ellipse.major_angle)) == pytest.approx(1, abs=1e-4)

"""The tracker's pure helpers on small exact arrays: the paraboloid peak, the peak-to-sidelobe ratio, the 3x3 solve,
the uncertainty model, the symmetry's batched fit, the vote peaks."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from drogue.tracking.vent.correlate import UncertaintyModel, paraboloid_peak, peak_to_sidelobe
from drogue.tracking.vent.edge import solve_3x3
from drogue.tracking.vent.structure import MAD_PER_SIGMA, FilmNoise, vote_peaks
from drogue.tracking.vent.symmetry import explained_shares, explained_shares_many


def test_the_paraboloid_peak_recovers_an_exact_quadratics_vertex_and_curvature():
    y, x = np.mgrid[0:7, 0:7].astype(np.float64)
    x0, y0 = 3.3, 2.8
    # f = 1 - 0.2 (x - x0)^2 - 0.1 (y - y0)^2 + 0.05 (x - x0)(y - y0): a paraboloid, exact on the 3x3 grid
    z = 1 - 0.2 * (x - x0) ** 2 - 0.1 * (y - y0) ** 2 + 0.05 * (x - x0) * (y - y0)
    dx, dy, curvature = paraboloid_peak(z.astype(np.float32), 3, 3)
    assert 3 + dx == pytest.approx(x0, abs=1e-5) and 3 + dy == pytest.approx(y0, abs=1e-5)
    hessian = np.array([[-0.4, 0.05], [0.05, -0.2]])
    assert curvature == pytest.approx(min(abs(np.linalg.eigvalsh(hessian))), rel=1e-4)  # the flatter of the Hessian's curvatures
    assert paraboloid_peak(z.astype(np.float32), 0, 3) == (0.0, 0.0, 0.0)  # on the edge: no peak
    assert paraboloid_peak((-z).astype(np.float32), 3, 3) == (0.0, 0.0, 0.0)  # a minimum is no peak


def test_the_peak_to_sidelobe_ratio_is_the_peaks_height_over_the_sidelobes_scatter():
    response = np.zeros((11, 11), np.float32)
    response[::2, ::2] = 0.1  # the sidelobe: 0 and 0.1 outside the peak's 5x5
    response[3:8, 3:8] = 0.5
    response[5, 5] = 1.0
    outside = np.ones((11, 11), bool)
    outside[3:8, 3:8] = False
    side = response[outside].astype(np.float64)
    expected = (1.0 - side.mean()) / (side.std() + 1e-6)
    assert peak_to_sidelobe(response, 5, 5, 1.0) == pytest.approx(expected, rel=1e-5)
    assert peak_to_sidelobe(np.ones((5, 5), np.float32), 2, 2, 1.0) == 0.0  # nothing outside the neighbourhood


def test_the_3x3_solve_matches_numpy_and_says_nan_when_singular():
    a = [[4.0, -2.0, 1.0], [3.0, 6.0, -4.0], [2.0, 1.0, 8.0]]
    b = [12.0, -25.0, 32.0]
    np.testing.assert_allclose(solve_3x3(a, b), np.linalg.solve(np.array(a), np.array(b)), rtol=1e-12)
    assert all(math.isnan(v) for v in solve_3x3([[1.0, 2.0, 3.0], [2.0, 4.0, 6.0], [0.0, 1.0, 1.0]], b))


def test_the_uncertainty_model_adds_its_terms_in_quadrature():
    model = UncertaintyModel(fit_residual=0.5, fit_shift=0.6, drift_px2_per_frame=0.25)
    assert model.fitted_px(0.2, 0.5, crb_px=0.1) == pytest.approx(math.sqrt(0.1**2 + 0.1**2 + 0.3**2))
    assert model.unfitted_px(0.3, 4, crb_px=0.0) == pytest.approx(math.sqrt(0.09 + 1.0))
    assert model.unfitted_px(0.3, 0) == pytest.approx(0.3)


def test_the_centre_of_symmetrys_sigma_is_scaled_and_floored():
    from drogue.tracking.vent.correlate import SYMMETRY_SIGMA_PX

    model = UncertaintyModel(centre_scale=6.0)
    assert model.centre_px(0.1) == pytest.approx(0.6)
    assert model.centre_px(0.01) == SYMMETRY_SIGMA_PX  # the scatter on the dev looks is the least it can be
    assert UncertaintyModel().centre_px(0.1) == pytest.approx(0.1 * UncertaintyModel().centre_scale)


def test_the_batched_symmetry_fit_is_the_single_one_in_and_out_of_the_frame():
    rng = np.random.default_rng(3)
    r, t = np.meshgrid(np.linspace(0, 1, 28), np.linspace(0, 2 * np.pi, 96, endpoint=False), indexing="ij")
    rings_and_gores = (np.sin(6 * r) + np.cos(12 * t)).astype(np.float32)
    samples = np.stack([rings_and_gores + rng.normal(0, s, r.shape).astype(np.float32) for s in (0.0, 0.3, 1.0, 3.0)])
    samples[2, :, :30] = np.nan  # part of the grid out of the frame
    samples[3, :, :70] = np.nan  # most of it: not judged
    batch = explained_shares_many(samples)
    single = [float(explained_shares(s[None])[0][0]) for s in samples]
    np.testing.assert_allclose(batch, single, atol=1e-6)
    assert batch[0] == pytest.approx(1.0, abs=1e-6) and batch[3] == 0.0 and batch[0] > batch[1] > 0.5


def test_the_votes_peak_at_a_ring_and_spoke_pattern_centre():
    h, w = 160, 200
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    cx, cy = 113.0, 71.0
    rr, angle = np.hypot(x - cx, y - cy), np.arctan2(y - cy, x - cx)
    image = np.where(rr < 45, 140 + 60 * np.sign(np.cos(8 * angle)), 200.0)  # gores of two tones, the sky beyond
    image = np.clip(image + np.random.default_rng(0).normal(0, 2, image.shape), 0, 255).astype(np.uint8)
    grey = cv2.cvtColor(cv2.cvtColor(image, cv2.COLOR_GRAY2BGR), cv2.COLOR_BGR2GRAY)
    noise = FilmNoise(np.dstack([grey] * 3))
    peaks = vote_peaks(np.dstack([grey] * 3), (0, 0, w, h), (40.0, 50.0), 1, 8.0, 3, noise)
    assert peaks and math.hypot(peaks[0][0] - cx, peaks[0][1] - cy) < 3.0


def test_the_mad_factor_is_a_gaussians():
    rng = np.random.default_rng(1)
    values = rng.normal(0, 2.0, 200_000)
    assert np.median(np.abs(values)) / MAD_PER_SIGMA == pytest.approx(2.0, rel=0.01)

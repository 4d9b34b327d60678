"""drogue.signal's fits, on signals of known content."""

from __future__ import annotations

import numpy as np
import pytest

from drogue.signal import fit_sinusoid, second_difference_noise


def test_a_fitted_sinusoid_finds_its_amplitude_and_frequency_under_a_drift():
    t = np.arange(0, 3.5, 0.005)
    y = 31.0 - 0.3 * t + 0.04 * t**2 + 0.25 * np.sin(2 * np.pi * 1.7 * t + 0.3)
    amplitude, hz = fit_sinusoid(t, y, detrend=2)
    assert amplitude == pytest.approx(0.25, rel=0.01) and hz == pytest.approx(1.7, rel=0.002)
    assert all(np.isnan(v) for v in fit_sinusoid(t[:5], y[:5]))


def test_a_short_record_is_fitted_only_with_waves_that_fit_in_it():
    """0.53 s of a noisy 1.2 Hz wave (a canopy measured on a few harsh frames): searched from 0.2 Hz, a 0.02 Hz wave
    of 1.2 km amplitude stood in for the offset; only frequencies with a whole cycle in the record are searched, the
    fit stays on the data's scale, and a record shorter than a cycle at the band's top gives none."""
    rng = np.random.default_rng(8)
    t = np.arange(400) / 200.0
    y = 32 + 0.35 * np.sin(2 * np.pi * 1.2 * t) + rng.normal(0, 0.3, t.size)
    y[106:] = np.nan
    amplitude, hz = fit_sinusoid(t, y)
    assert 1 / 0.53 - 0.01 <= hz <= 5.0 and amplitude < 0.5
    assert all(np.isnan(v) for v in fit_sinusoid(t[:40], y[:40]))  # 0.2 s: not a cycle at 5 Hz


def test_second_difference_noise_is_white_noises_sigma_and_ignores_a_smooth_trend():
    rng = np.random.default_rng(4)
    t = np.linspace(0, 3, 3000)
    noise = second_difference_noise(31.0 - 0.3 * t + 0.05 * t**2 + rng.normal(0, 0.02, t.size))
    assert noise == pytest.approx(0.02, rel=0.05)
    assert np.isnan(second_difference_noise(np.array([1.0, 2.0])))


def test_the_effective_samples_of_a_correlation_fall_with_both_series_smoothness():
    from drogue.signal import ar1_effective_samples, correlation_effective_samples

    rng = np.random.default_rng(3)
    white = rng.normal(size=2000)
    assert correlation_effective_samples(white, rng.normal(size=2000)) == pytest.approx(2000, rel=0.05)
    t = np.linspace(0, 2, 400)
    smooth = np.sin(2 * np.pi * t / 2.1)
    # two slow curves over one oscillation: a handful of independent samples, not 400
    assert correlation_effective_samples(smooth, np.cos(2 * np.pi * t / 2.1)) < 6
    # one smooth series and one white: the white one's independence carries it (Bartlett's product)
    assert correlation_effective_samples(smooth, rng.normal(size=400)) > 300
    assert ar1_effective_samples(white) == pytest.approx(2000, rel=0.08) and ar1_effective_samples(smooth) < 3


def test_ar1_noise_has_its_correlation_and_spread():
    from drogue.signal import ar1_noise, lag1_correlation

    e = ar1_noise(np.random.default_rng(3), 40000, 0.9, 0.01)
    assert abs(np.std(e) - 0.01) < 0.0006 and abs(lag1_correlation(e) - 0.9) < 0.01
    again = ar1_noise(np.random.default_rng(3), 40000, 0.9, 0.01)
    np.testing.assert_array_equal(e, again)

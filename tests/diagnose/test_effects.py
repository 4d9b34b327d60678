"""The effects' helpers: the start as the film's first frames show it, and the spline the re-simulations share."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from drogue.diagnose.effects import MIN_START_SAMPLES, _SplineWeights, measure_start
from drogue.signal import ar1_noise


def test_the_start_is_measured_from_the_first_frames_no_fit_uses_with_honest_sigmas():
    t = 46826.0 + np.arange(700) / 200
    pitch = 40 + 15 * np.sin(3.0 * (t - t[0]))  # 45 deg/s at the start
    yaw = 2 - 4 * np.cos(3.0 * (t - t[0]))
    start = measure_start(t, pitch, yaw, first_used_s=t[0] + 0.2, noise_deg=0.01)
    assert start.samples == 40 and start.bet_s == pytest.approx(t[0] + 0.0975)
    middle = start.bet_s - t[0]
    truth = [40 + 15 * np.sin(3 * middle), 2 - 4 * np.cos(3 * middle), 45 * np.cos(3 * middle), 12 * np.sin(3 * middle)]
    # exact data: the quadratic's own error over 0.2 s (the motion's third derivative: 0.4 deg/s of 45), which a
    # prediction taken through the same quadratic shares
    assert start.values[:2] == pytest.approx(truth[:2], abs=2e-3) and start.values[2:] == pytest.approx(truth[2:], abs=0.5)
    head = t < t[0] + 0.2
    assert start.of(pitch[head], yaw[head]) == pytest.approx(start.values, abs=1e-12)
    truth = start.values
    # with tracker-like noise (AR(1), 0.01 deg, 0.9 from frame to frame) the errors stay within their sigmas
    misses = []
    for seed in range(20):
        rng = np.random.default_rng(seed)
        noisy = measure_start(t, pitch + ar1_noise(rng, t.size, 0.9, 0.01), yaw + ar1_noise(rng, t.size, 0.9, 0.01), t[0] + 0.2, 0.01)
        misses.append(np.abs(noisy.values - truth) / noisy.sigmas)
    assert np.max(misses) < 4 and np.mean(np.array(misses) < 2) > 0.85
    assert noisy.weight_deg > 0.01  # the serial correlation weighs a start measurement above one sample's
    # too few first frames: no measurement
    assert measure_start(t, pitch, yaw, t[MIN_START_SAMPLES - 1], 0.01) is None


def test_the_shared_spline_is_the_cubic_spline_to_rounding():
    grid = np.linspace(0.0, 3.7, 741)
    values = np.array([np.sin(3 * grid), np.cos(2 * grid), grid**2 / 10])
    rough = np.random.default_rng(1).normal(0.0, 50.0, (2, grid.size))  # no smoothness: the band's worst case
    t = np.linspace(-0.1, 3.6, 700) + 0.0012
    weights = _SplineWeights.of(grid)
    inside = (t >= 0) & (t <= 3.7)
    for series, tolerance in ((values, 1e-10), (rough, 5e-9)):
        out = weights.apply(t, series)
        exact = CubicSpline(grid, series.T)(t).T
        assert np.max(np.abs(out[:, inside] - exact[:, inside])) < tolerance and np.isnan(out[:, ~inside]).all()
    assert _SplineWeights.of(grid.copy()) is weights
    # a grid shorter than the band: every knot in every row, the same spline
    short = np.array([0.0, 0.4, 1.0, 1.3, 2.0])
    assert np.allclose(
        _SplineWeights.of(short).apply(t, short[None] ** 3),
        CubicSpline(short, short**3)(t)[None] * np.where((t >= 0) & (t <= 2.0), 1.0, np.nan),
        equal_nan=True,
    )


def test_the_record_that_would_tell_two_sets_apart_is_flown_on_from_the_scenario():
    # two sets whose predictions differ by a constant 2 mdeg, on a record resolving 1 mdeg: told apart when the
    # difference reaches 2 x 2 sigmas x the resolution a longer record brings (shrinking as its square root), at
    # 4 times the record; 1 mdeg would take 16 times, beyond the 8 looked at
    from drogue.diagnose.alternatives import LONGER_RECORD_FACTOR, longer_record_s
    from drogue.diagnose.effects import GapContext
    from drogue.diagnose.selection import EffectFit
    from drogue.scenario import load_scenario
    from drogue.simulate import simulate

    scenario = load_scenario("pa1", ["initial.bet=13:00:26.245", "integration.duration_s=2.0", "integration.step_s=0.04"])
    reference = simulate(scenario, "legacy").series("sim")
    t = reference.bet_s[0] + np.arange(400) / 200
    context = GapContext(t, np.zeros(t.size), np.zeros(t.size), reference, scenario=scenario)

    def fit(bias: float) -> EffectFit:
        zero = {"pitch": 0.0, "yaw": 0.0}
        return EffectFit("angle_bias", ("angle_bias",), {}, {}, zero, zero, zero, zero, 0.0, 0.0, "measurement", t.size, x=(bias, bias))

    span = t[-1] - t[0]
    record, longest = longer_record_s(fit(0.0), fit(0.002), context, 0.001)
    assert longest == pytest.approx(LONGER_RECORD_FACTOR * span) and record == pytest.approx(4 * span, rel=0.01)
    assert longer_record_s(fit(0.0), fit(0.001), context, 0.001) == (None, longest)
    assert longer_record_s(fit(0.0), fit(0.002), GapContext(t, t * 0, t * 0, reference), 0.001) == (None, None)  # no scenario

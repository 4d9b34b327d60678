"""Signals: period and damping of a decaying oscillation (a damped-sinusoid fit, cross-checked by
the logarithmic decrement of its extrema), and a smooth series' noise from its second differences.

Low in the layers: the simulator, the comparison and the diagnosis all use it. Works on any
sampling: a 200 Hz track with lost frames (NaN samples are left out) or a published table with
a sample every 0.1 s. No I/O.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


@dataclass(frozen=True)
class Oscillation:
    """A decaying oscillation ``a exp(-zeta w t) cos(w_d t + phase) + b + c t`` fitted to a series.

    Attributes
    ----------
    period_s : float
        Damped period ``2 pi / w_d`` of the least-squares fit, s (NaN if the series
        does not oscillate).
    damping_ratio : float
        ``zeta`` of the fit (negative: the oscillation grows).
    amplitude : float
        ``a``, the envelope at the series' first sample, in the signal's units.
    log_decrement_period_s : float
        Twice the mean spacing of the extrema, s: the cross-check of ``period_s``.
    log_decrement_damping_ratio : float
        From the decay of the extrema's magnitudes (the logarithmic decrement).
    extrema : int
        Extrema (peaks and troughs) the cross-check used: at least 2 (one half cycle, a
        coarse figure), 3 or more over a full cycle.
    rms_residual : float
        RMS of the fit's residual, in the signal's units.
    samples : int
        Finite samples used.
    """

    period_s: float
    damping_ratio: float
    amplitude: float
    log_decrement_period_s: float
    log_decrement_damping_ratio: float
    extrema: int
    rms_residual: float
    samples: int

    @property
    def reported(self) -> bool:
        """Whether the period and damping rest on enough of the record to be reported: at least
        ``MIN_EXTREMA_REPORTED`` extrema (a whole cycle between the first and the last); fewer give
        figures half a cycle bends at will (2 extrema: a 3.4 s period and growth where 2.6 s and
        decay hold)."""
        return self.extrema >= MIN_EXTREMA_REPORTED and math.isfinite(self.period_s)

    def note(self) -> str:
        """ "" when reported, else what the figures rest on."""
        return "" if self.reported else f"rests on {self.extrema} extrema (fewer than {MIN_EXTREMA_REPORTED}: less than a whole cycle): not reported"

    def as_dict(self) -> dict[str, float | int]:
        """The figures as a JSON-ready mapping (NaN stays NaN; the JSON writers turn it into null)."""
        return {name: getattr(self, name) for name in self.__dataclass_fields__}


_NONE = float("nan")

#: Fewest extrema (half cycles) a period and damping are reported from: a whole cycle from the first to
#: the last, in a record of about two (the PA-1 drogue phase's 3.5-4 s hold 3 or 4).
MIN_EXTREMA_REPORTED = 3


def extrema(t: NDArray[np.float64], centred: NDArray[np.float64], hysteresis: float = 0.1) -> tuple[NDArray, NDArray]:
    """Times and magnitudes of the extrema of a (detrended) oscillation, one per half cycle.

    The half cycles are found from where the signal crosses +-``hysteresis`` times its
    largest magnitude (so noise near zero makes no extra extremum); each half cycle's
    extreme sample is refined by a parabola fitted to the samples within a fifth of
    the half cycle around it. A half cycle whose extreme is the record's first or last
    sample is cut by the record's ends and is left out.
    """
    top = float(np.max(np.abs(centred)))
    level = hysteresis * top
    sign = np.zeros(t.size, dtype=int)
    sign[centred > level] = 1
    sign[centred < -level] = -1
    known = np.nonzero(sign)[0]
    if known.size == 0:
        return np.empty(0), np.empty(0)
    # carry the last decided sign through the dead band
    state = sign[known][np.searchsorted(known, np.arange(t.size), side="right").clip(1) - 1]
    flips = np.nonzero(np.diff(state))[0] + 1
    bounds = np.concatenate([[0], flips, [t.size]])
    half_cycle = float(np.median(np.diff(t[flips]))) if flips.size >= 2 else float(t[-1] - t[0])
    times, peaks = [], []
    for a, b in zip(bounds[:-1], bounds[1:]):
        k = a + int(np.argmax(np.abs(centred[a:b])))
        if k == 0 or k == t.size - 1:
            continue
        near = np.abs(t - t[k]) <= max(0.2 * half_cycle, 0.0)
        near[max(k - 1, 0) : k + 2] = True  # at least the three samples around it
        tt, yy = t[near] - t[k], centred[near]
        c2, c1, c0 = np.polyfit(tt, yy, 2)
        shift = -c1 / (2 * c2) if c2 != 0 else 0.0
        if not (tt.min() <= shift <= tt.max()):
            shift = 0.0
        times.append(t[k] + shift)
        peaks.append(abs(c0 + c1 * shift + c2 * shift * shift))
    return np.asarray(times), np.asarray(peaks)


def extrema_count(time_s: ArrayLike, signal: ArrayLike, detrend: bool = True) -> int:
    """The extrema (one per half cycle, not cut by the record's ends) of a series less its linear trend
    (``detrend``) or less its mean (the series' own turning points: none on a monotonic stretch)."""
    t = np.asarray(time_s, dtype=np.float64)
    y = np.asarray(signal, dtype=np.float64)
    keep = np.isfinite(t) & np.isfinite(y)
    t, y = t[keep], y[keep]
    if t.size < 5:
        return 0
    t = t - t[0]
    centred = y - (np.polyval(np.polyfit(t, y, 1), t) if detrend else np.mean(y))
    if np.max(np.abs(centred)) <= 1e-9 * max(1.0, float(np.max(np.abs(y)))):
        return 0
    return int(extrema(t, centred)[0].size)


def fit_oscillation(time_s: ArrayLike, signal: ArrayLike, refine: bool = True) -> Oscillation:
    """Fit a decaying oscillation to a series.

    First from the extrema of the signal less its linear trend (the period from their
    spacing, the damping from the decay of their magnitudes: the logarithmic
    decrement); with ``refine``, then by least squares on
    ``a exp(-zeta w t) cos(w sqrt(1 - zeta^2) t + phase) + b + c t`` started there.

    Parameters
    ----------
    time_s : array_like, shape (T,)
        Sample times, s, increasing (any spacing).
    signal : array_like, shape (T,)
        Samples (an angle in deg, say); NaN samples are left out.
    refine : bool
        Fit the damped sinusoid; without it, ``period_s`` and ``damping_ratio`` are the
        logarithmic decrement's (what a Monte Carlo's per-run summary uses: 50x faster).

    Returns
    -------
    Oscillation
        NaN figures where the series does not oscillate (a straight line, or fewer
        than 2 extrema).
    """
    t_all = np.asarray(time_s, dtype=np.float64)
    y_all = np.asarray(signal, dtype=np.float64)
    keep = np.isfinite(t_all) & np.isfinite(y_all)
    t, y = t_all[keep], y_all[keep]
    nothing = Oscillation(_NONE, _NONE, _NONE, _NONE, _NONE, 0, _NONE, int(t.size))
    if t.size < 5:
        return nothing
    t0 = t[0]
    t = t - t0
    centred = y - np.polyval(np.polyfit(t, y, 1), t)
    if np.max(np.abs(centred)) <= 1e-9 * max(1.0, float(np.max(np.abs(y)))):
        return nothing  # a straight line: nothing oscillates
    when, peak = extrema(t, centred)
    if when.size < 2:
        return Oscillation(_NONE, _NONE, _NONE, _NONE, _NONE, int(when.size), _NONE, int(t.size))
    period = 2 * float(np.mean(np.diff(when)))
    decay = -np.polyfit(when, np.log(peak), 1)[0]  # sigma = zeta * w_n
    w_d = 2 * math.pi / period
    zeta = float(decay / math.hypot(decay, w_d))
    amplitude = float(peak[0] * math.exp(decay * when[0]))
    if not refine:
        return Oscillation(period, zeta, amplitude, period, zeta, int(when.size), _NONE, int(t.size))
    from scipy.optimize import least_squares  # scipy at first use: not in every command's start

    def model(x):
        a, z, w, phase, b, c = x
        return a * np.exp(-z * w * t) * np.cos(w * np.sqrt(max(1 - z * z, 1e-9)) * t + phase) + b + c * t

    # the first extremum's sign and time set the phase
    first = int(np.argmin(np.abs(t - when[0])))
    phase = -w_d * when[0] + (0.0 if centred[first] > 0 else math.pi)
    start = [amplitude, float(np.clip(zeta, -0.4, 0.8)), w_d / math.sqrt(max(1 - zeta * zeta, 1e-9)), phase, float(np.mean(y)), 0.0]
    fit = least_squares(lambda x: model(x) - y, start, bounds=([0, -0.5, 0.1, -np.inf, -np.inf, -np.inf], [np.inf, 0.9, 100, np.inf, np.inf, np.inf]))
    a_, z_, w_, *_ = fit.x
    rms = float(np.sqrt(np.mean(fit.fun**2)))
    return Oscillation(
        float(2 * math.pi / (w_ * math.sqrt(max(1 - z_ * z_, 1e-9)))), float(z_), float(a_), period, zeta, int(when.size), rms, int(t.size)
    )


def oscillation_period_and_damping(time_s: ArrayLike, signal: ArrayLike, refine: bool = True) -> tuple[float, float]:
    """``(period_s, damping_ratio)`` of :func:`fit_oscillation` (NaN, NaN if it does not oscillate)."""
    fit = fit_oscillation(time_s, signal, refine)
    return fit.period_s, fit.damping_ratio


#: The least noise the measured angles are taken to have, deg (a track's is about 0.01 deg).
MIN_NOISE_DEG = 0.01


def measurement_noise_deg(samples: np.ndarray) -> float:
    """The noise of a smooth series' samples, from their second differences (robustly: the median's
    scale), deg; at least :data:`MIN_NOISE_DEG`. Of a sparse series it overstates the noise (the motion's
    curvature shows), which is the cautious side where it weighs a fit (the start's match holds the weakly seen roll
    closer to the scenario's)."""
    if samples.size < 4:
        return 1.0
    return max(MIN_NOISE_DEG, second_difference_noise(samples))


def second_difference_noise(samples: np.ndarray) -> float:
    """The noise a sample of a smooth series, in its unit: the robust scale (the median's) of its second differences
    over sqrt(6), their share of white noise; NaN with fewer than 3 samples."""
    second = np.diff(samples, 2)
    if second.size == 0:
        return float("nan")
    return float(np.median(np.abs(second - np.median(second))) / 0.6745 / np.sqrt(6.0))


def fit_sinusoid(time_s: ArrayLike, signal: ArrayLike, low_hz: float = 0.2, high_hz: float = 5.0, detrend: int = 0) -> tuple[float, float]:
    """Amplitude and frequency of the sinusoid that best fits a signal (NaN samples left out).

    Least squares over a 0.005 Hz grid from ``low_hz`` to ``high_hz`` (a sinusoid plus a polynomial of degree
    ``detrend``: 0 a constant, 2 a slow drift left out), then refined by scipy's ``curve_fit`` where it converges
    within the band. Only frequencies with a whole cycle within the record are searched (over less, a slow wave
    stands in for the offset and the drift at any amplitude).

    Parameters
    ----------
    time_s, signal : array_like, shape (N,)
        Time (s) and the signal (any unit).
    low_hz, high_hz : float
        The band searched, Hz.
    detrend : int
        Degree of the polynomial fitted with it.

    Returns
    -------
    amplitude, frequency_hz : float
        In the signal's unit and Hz; NaN with fewer than 8 samples, or a record shorter than a cycle at ``high_hz``.
    """
    from scipy.optimize import curve_fit  # scipy at first use: not in every command's start

    t, y = np.asarray(time_s, dtype=np.float64), np.asarray(signal, dtype=np.float64)
    ok = np.isfinite(y) & np.isfinite(t)
    if ok.sum() < 8:
        return _NONE, _NONE
    t, y = t[ok] - t[ok][0], y[ok]
    low_hz = max(low_hz, 1.0 / max(t[-1], 1e-12))  # a cycle at least within the record
    if low_hz > high_hz:
        return _NONE, _NONE
    trend = np.vander(t / max(t[-1], 1e-12), detrend + 1)
    best = None
    for hz in np.arange(low_hz, high_hz + 1e-9, 0.005):
        design = np.column_stack([np.sin(2 * np.pi * hz * t), np.cos(2 * np.pi * hz * t), trend])
        coef = np.linalg.lstsq(design, y, rcond=None)[0]
        cost = float(np.sum((design @ coef - y) ** 2))
        if best is None or cost < best[0]:
            best = (cost, hz, coef)
    _, hz, coef = best
    y = y - trend @ coef[2:]

    def wave(x, amplitude, frequency, phase, offset):
        return amplitude * np.sin(2 * np.pi * frequency * x + phase) + offset

    grid = np.hypot(coef[0], coef[1]), hz
    try:
        (amplitude, frequency, _, _), _ = curve_fit(wave, t, y, p0=[grid[0], hz, np.arctan2(coef[1], coef[0]), 0.0], maxfev=5000)
    except RuntimeError:  # no better than the grid's: its best
        amplitude, frequency = grid
    if not low_hz <= abs(frequency) <= high_hz:  # refined out of the band (a short record's slow wave): the grid's
        amplitude, frequency = grid
    return abs(float(amplitude)), abs(float(frequency))


def ar1_noise(rng: np.random.Generator, n: int, rho: float, sigma: float) -> NDArray[np.float64]:
    """``n`` samples of stationary AR(1) noise: correlation ``rho`` from one sample to the next, standard
    deviation ``sigma`` (a tracker's residuals against a smooth reference look like this: 0.9 and 0.01 deg).

    Drawn one sample at a time from ``rng`` (so that a benchmark's draws stay what they were).
    """
    e = np.empty(n)
    e[0] = rng.normal(0, sigma)
    innovation = sigma * math.sqrt(1 - rho * rho)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + rng.normal(0, innovation)
    return e


def lag1_correlation(e: ArrayLike) -> float:
    """A series' lag-one autocorrelation, bias-corrected for its length (Marriott-Pope), within [0, 0.99]."""
    e = np.asarray(e, float)
    n = e.size
    centred = e - e.mean()
    power = float(np.sum(centred * centred))
    rho = float(np.sum(centred[1:] * centred[:-1]) / power) if power > 0 and n > 1 else 0.0
    return min(max(rho + (1 + 4 * rho) / max(n, 1), 0.0), 0.99)


def ar1_effective_samples(e: ArrayLike) -> float:
    """Effective sample count of a series taken as AR(1): n (1 - rho) / (1 + rho), rho its lag-one autocorrelation
    (:func:`lag1_correlation`); at least 2."""
    n = np.asarray(e).size
    rho = lag1_correlation(e)
    return max(n * (1 - rho) / (1 + rho), 2.0)


def integrated_effective_samples(e: ArrayLike) -> float:
    """Effective sample count of a series from its integrated autocorrelation time: n / (1 + 2 sum rho_k) over the
    lags up to the first that is not positive (Geyer's initial positive sequence); at least 2. Unlike
    :func:`ar1_effective_samples` it holds for a residual that is smooth between sparse samples (a reference clicked
    every 20th frame and interpolated: AR(1) reads 2 effective samples of 360, this about 18) as well as for
    AR(1) noise (where the two agree)."""
    x = np.asarray(e, float)
    x = x[np.isfinite(x)] - np.mean(x[np.isfinite(x)]) if np.isfinite(x).any() else x[:0]
    n = x.size
    if n < 4 or not np.any(x):
        return max(float(n), 2.0)
    spectrum = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(spectrum * np.conj(spectrum))[:n]
    acf = acf / acf[0]
    negative = np.nonzero(acf[1:] <= 0)[0]
    last = int(negative[0]) + 1 if negative.size else n
    tau = 1.0 + 2.0 * float(np.sum(acf[1:last]))
    return max(n / max(tau, 1.0), 2.0)


def correlation_effective_samples(x: ArrayLike, y: ArrayLike) -> float:
    """Effective sample count of the correlation of two autocorrelated series (Bartlett's, for AR(1) ones):
    n (1 - rho_x rho_y) / (1 + rho_x rho_y); at least 2."""
    n = np.asarray(x).size
    product = lag1_correlation(x) * lag1_correlation(y)
    return max(n * (1 - product) / (1 + product), 2.0)

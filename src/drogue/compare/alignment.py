"""The compare stage: two angle series aligned, per axis, by a bias and a time lag fitted together.

The convention (docs/conventions.md): ``measured(t) = reference(t - lag) + bias``, per axis; a positive
lag means the measured series lags. The paper chose its shifts by eye (+7 deg and
0.05 s in pitch, -1 deg and 0.12 s in yaw); here they are least-squares estimates with
uncertainties, on the inputs' own time base (BET seconds of day).

How (:func:`compare`):

* the reference is interpolated by cubic splines, one per stretch of samples without a
  gap (a NaN, or a step over 1.5 times its usual one), and never across a gap;
* the lag is first found on a grid over +-``max_lag_s`` (coarse, then fine around the
  best; the bias at each lag being the mean difference), then refined with the bias by
  Gauss-Newton on the measured samples the grid's best lag leaves inside the reference,
  sub-sample in lag;
* the uncertainties are the least-squares covariance corrected for coloured residuals
  (an autoregressive model of the residual, in a sandwich): the residuals of a 200 Hz
  track against a simulation are smooth, and the textbook formula, which takes them as
  independent, would make the uncertainties many times too small;
* the amplitude ratio is the measured series' standard deviation over the aligned
  reference's, on the same samples; each series' period and damping come from a
  damped-sinusoid fit cross-checked by the logarithmic decrement
  (:func:`~drogue.signal.fit_oscillation`), each on its own samples in
  the overlap.

Samples not measured (NaN), outside the reference or in one of its gaps are left out and
counted, never interpolated across. The same code serves a 200 Hz track and a table
with a sample every 0.1 s.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from drogue.angles import AngleSeries
from drogue.errors import DrogueError, StageOrderError
from drogue.runfile import ANGLES_SCHEMA, RunWriter, angles_schema, jsonable
from drogue.signal import Oscillation, extrema_count, fit_oscillation
from drogue.timebase import format_clock

AXES = ("pitch", "yaw")

#: The default lag search range, s: a quarter of the PA-1 oscillation's 2.1 s period, five times
#: the paper's largest shift (0.12 s); beyond half a period a lag is ambiguous.
DEFAULT_MAX_LAG_S = 0.5

#: Fewest samples an axis is aligned on.
MIN_SAMPLES = 5

#: Fewest samples of each series in the overlap that a lag is fitted on: fewer (two clicked frames)
#: cannot carry a lag, only a bias.
MIN_LAG_SAMPLES = 10

#: A lag is fitted only where the record can tell it from the bias: beyond this correlation of the two
#: estimates (a record with no extremum, a reference covering a monotonic stretch) the bias alone is fitted.
MAX_LAG_BIAS_CORRELATION = 0.95


class Interpolant:
    """A series' cubic-spline interpolant that never bridges a gap: NaN there and outside."""

    def __init__(self, t: NDArray[np.float64], y: NDArray[np.float64], max_gap_factor: float = 1.5):
        from scipy.interpolate import CubicSpline  # scipy at first use: not in every command's start

        ok = np.isfinite(y)
        step = float(np.median(np.diff(t))) if t.size >= 2 else 0.0
        # stretches: runs of finite samples with no step beyond max_gap_factor x the usual one
        breaks = np.ones(t.size, dtype=bool)
        breaks[1:] = ~ok[1:] | ~ok[:-1] | (np.diff(t) > max_gap_factor * step)
        starts = np.nonzero(breaks & ok)[0]
        stops = np.append(np.nonzero(~ok | breaks)[0], t.size)  # a stretch runs to the next break or gap (exclusive)
        self.segments: list[tuple[float, float, object]] = []
        for a in starts:
            b = int(stops[np.searchsorted(stops, a, side="right")])
            if b - a >= 2:
                self.segments.append((float(t[a]), float(t[b - 1]), CubicSpline(t[a:b], y[a:b])))
        self._starts = np.array([a for a, _, _ in self.segments])
        self._ends = np.array([b for _, b, _ in self.segments])
        self.t_start = float(t[0]) if t.size else math.nan
        self.t_end = float(t[-1]) if t.size else math.nan

    def __call__(self, t: NDArray[np.float64], nu: int = 0) -> NDArray[np.float64]:
        """Value (``nu=0``) or derivative (``nu=1``) at ``t``; NaN outside the stretches."""
        t = np.asarray(t, dtype=np.float64)
        out = np.full(t.shape, np.nan)
        if not self.segments:
            return out
        k = np.searchsorted(self._starts, t + 1e-12, side="right") - 1
        inside = (k >= 0) & (t <= self._ends[k.clip(0)] + 1e-12)
        for j in np.unique(k[inside]):
            pick = inside & (k == j)
            out[pick] = self.segments[j][2](t[pick], nu)
        return out


@dataclass(frozen=True)
class AxisAlignment:
    """The alignment of one axis (pitch or yaw, effective or one chute's).

    Attributes
    ----------
    axis : str
        "pitch" or "yaw".
    chute : str or None
        None for the effective drogue.
    bias_deg, bias_sigma_deg : float
        ``bias`` in measured = reference(t - lag) + bias, deg, and its standard uncertainty.
    lag_s, lag_sigma_s : float
        ``lag``, s (positive: the measured series lags), and its standard uncertainty.
    amplitude_ratio : float
        Standard deviation of the measured samples over that of the aligned reference at
        the same times (1: the same amplitude).
    rms_before_deg, rms_after_deg : float
        RMS of measured - reference before alignment (no lag, no bias; on the samples
        inside the reference) and after it (on the fitted samples), deg.
    samples : int
        Measured samples the alignment was fitted on.
    left_out : dict of str to int
        Measured samples not used: ``not_measured`` (NaN), ``outside_reference`` (at the
        fitted lag, beyond the reference's ends, or within four steps of the lag search of
        them), ``reference_gap`` (inside the reference's time range, in or within those
        steps of a stretch it does not cover: a NaN, or a step 1.5x its usual one). With
        ``samples`` they add up to the measured series' samples.
    lag_at_limit : bool
        The best lag lies at the edge of the search range (widen ``max_lag_s``).
    lag_fitted : bool
        False where the record cannot carry a lag (too few samples, no extremum in the
        overlap, or a lag inseparable from the bias): then ``lag_s`` is 0, ``lag_sigma_s``
        NaN, and only the bias is fitted.
    lag_note : str
        Why no lag was fitted ("" when one was); "paired at the reference's own samples" for
        a comparison at the reference's samples (manual clicks at their frames).
    """

    axis: str
    chute: str | None
    bias_deg: float
    bias_sigma_deg: float
    lag_s: float
    lag_sigma_s: float
    amplitude_ratio: float
    rms_before_deg: float
    rms_after_deg: float
    samples: int
    left_out: dict[str, int]
    lag_at_limit: bool
    lag_fitted: bool = True
    lag_note: str = ""

    def as_dict(self) -> dict:
        out = {
            k: getattr(self, k)
            for k in (
                "bias_deg",
                "bias_sigma_deg",
                "lag_s",
                "lag_sigma_s",
                "amplitude_ratio",
                "rms_before_deg",
                "rms_after_deg",
                "samples",
                "left_out",
                "lag_at_limit",
                "lag_fitted",
                "lag_note",
            )
        }
        out["lag_s"] = to_microsecond(out["lag_s"]) if np.isfinite(out["lag_s"]) else out["lag_s"]
        return out


def to_microsecond(time_s: float) -> float:
    """A time (BET seconds of day, or a lag) as printed: rounded to the microsecond, the MCAP log
    time's resolution and finer than any film's (46826.244999999995 reads 46826.245)."""
    return round(float(time_s), 6)


@dataclass(frozen=True)
class Comparison:
    """The compare stage's result (:func:`compare`).

    Attributes
    ----------
    measured, reference : AngleSeries
    axes : dict of str to AxisAlignment
        ``pitch`` and ``yaw`` of the effective drogue.
    chutes : dict of str to dict of str to AxisAlignment
        The same per chute, for the chutes both series have.
    oscillations : dict
        ``oscillations[side][axis]`` (side "measured" or "reference") and, per chute,
        ``oscillations[side][chute][axis]``: :class:`~drogue.signal.Oscillation`.
    overlap_s : (float, float)
        BET range both series cover, seconds of day.
    overlap_samples : int
        Measured samples in that range with a finite effective angle.
    max_lag_s : float
    warnings : list of str
    """

    measured: AngleSeries
    reference: AngleSeries
    axes: dict[str, AxisAlignment]
    chutes: dict[str, dict[str, AxisAlignment]]
    oscillations: dict
    overlap_s: tuple[float, float]
    overlap_samples: int
    max_lag_s: float
    warnings: list[str] = field(default_factory=list)

    def as_dict(self) -> dict:
        """The result as ``drogue compare --json`` prints it (docs/compare.md documents every key)."""

        def side(series: AngleSeries) -> dict:
            finite = np.isfinite(series.effective_pitch_deg) & np.isfinite(series.effective_yaw_deg)
            return {
                "source": series.source,
                "kind": series.kind,
                "samples": int(series.bet_s.size),
                "not_measured": int((~finite).sum()),
                "t_start_s": to_microsecond(series.bet_s[0]),
                "t_end_s": to_microsecond(series.bet_s[-1]),
                "chutes": list(series.chute_names),
                "partial": series.partial_reason,
            }

        def osc(side_name: str, chute: str | None = None) -> dict:
            figures = self.oscillations[side_name] if chute is None else self.oscillations[side_name][chute]
            return {axis: _oscillation_dict(figures[axis]) for axis in AXES}

        return {
            "measured": side(self.measured),
            "reference": side(self.reference),
            "overlap": {
                "t_start_s": to_microsecond(self.overlap_s[0]),
                "t_end_s": to_microsecond(self.overlap_s[1]),
                "samples": self.overlap_samples,
            },
            "max_lag_s": self.max_lag_s,
            "axes": {axis: a.as_dict() for axis, a in self.axes.items()},
            "series": {s: osc(s) for s in ("measured", "reference")},
            "chutes": {
                name: {"axes": {axis: a.as_dict() for axis, a in axes.items()}, "series": {s: osc(s, name) for s in ("measured", "reference")}}
                for name, axes in self.chutes.items()
            },
            "warnings": list(self.warnings),
        }

    def aligned_table(self) -> pd.DataFrame:
        """Per measured sample in the overlap: the measured angles, the reference at the same BET,
        the aligned reference (``reference(t - lag) + bias``) and both residuals, per axis
        (``pitch_...``, ``yaw_...``) and per chute (``<chute>_pitch_...``); NaN where left out."""
        t = self.measured.bet_s
        inside = (t >= self.overlap_s[0] - self.max_lag_s) & (t <= self.overlap_s[1] + self.max_lag_s)
        t = t[inside]
        table: dict[str, NDArray] = {"bet_s": t}
        groups = [(None, self.axes)] + list(self.chutes.items())
        for chute, axes in groups:
            prefix = "" if chute is None else f"{chute}_"
            for axis, a in axes.items():
                measured = self.measured.axis(axis, chute)[inside]
                reference = Interpolant(self.reference.bet_s, self.reference.axis(axis, chute))
                at_same = reference(t)
                aligned = reference(t - a.lag_s) + a.bias_deg
                table |= {
                    f"{prefix}{axis}_measured_deg": measured,
                    f"{prefix}{axis}_reference_deg": at_same,
                    f"{prefix}{axis}_aligned_reference_deg": aligned,
                    f"{prefix}{axis}_residual_before_deg": measured - at_same,
                    f"{prefix}{axis}_residual_after_deg": measured - aligned,
                }
        return pd.DataFrame(table)

    def aligned_reference(self) -> AngleSeries:
        """The reference shifted by each axis' lag and bias, sampled at the measured BETs in the overlap:
        what the paper's figures 9 and 11 plot ("including GEMASS data bias")."""
        table = self.aligned_table()
        names = tuple(self.chutes)
        return AngleSeries(
            bet_s=table.bet_s.to_numpy(),
            pitch_deg=np.array([table[f"{c}_pitch_aligned_reference_deg"] for c in names]).reshape(len(names), len(table)),
            yaw_deg=np.array([table[f"{c}_yaw_aligned_reference_deg"] for c in names]).reshape(len(names), len(table)),
            chute_names=names,
            source=f"{self.reference.source} (aligned)",
            kind=self.reference.kind,
            effective_pitch_deg=table.pitch_aligned_reference_deg.to_numpy(),
            effective_yaw_deg=table.yaw_aligned_reference_deg.to_numpy(),
        )


def _oscillation_dict(o: Oscillation) -> dict:
    return {
        "period_s": o.period_s,
        "damping_ratio": o.damping_ratio,
        "log_decrement_period_s": o.log_decrement_period_s,
        "log_decrement_damping_ratio": o.log_decrement_damping_ratio,
        "amplitude_deg": o.amplitude,
        "extrema": o.extrema,
        "fit_rms_deg": o.rms_residual,
        "samples": o.samples,
    }


def coloured_covariance(J: NDArray[np.float64], e: NDArray[np.float64]) -> NDArray[np.float64]:
    """Least-squares parameter covariance corrected for autocorrelated residuals.

    ``(J'J)^-1 J' Sigma J (J'J)^-1`` with ``Sigma`` the covariance of a first-order
    autoregressive process fitted to the residual (its variance, and its lag-one
    correlation with the small-sample bias ``(1 + 4 rho) / n`` added back), the samples
    taken as evenly spaced. For independent residuals this is the usual
    ``sigma^2 (J'J)^-1``. On residuals that are AR(1) noise of correlation 0 to 0.97 per
    sample the sigmas match the scatter of the estimates within 15 %; the Newey-West
    sandwich gave 0.6-0.75 of it at 0.9-0.97 (``tests/compare/test_compare.py``).

    Parameters
    ----------
    J : ndarray, shape (n, p)
        Jacobian of the residual.
    e : ndarray, shape (n,)
        Residual at the solution.
    """
    n = e.size
    centred = e - e.mean()
    power = float(np.sum(centred * centred))
    rho = float(np.sum(centred[1:] * centred[:-1]) / power) if power > 0 else 0.0
    rho = min(max(rho + (1 + 4 * rho) / n, 0.0), 0.999)
    # Sigma J without forming Sigma (n x n): sigma^2 rho^|i-j| is a forward plus a backward
    # exponential filter, less the diagonal counted twice
    forward, backward = np.empty_like(J), np.empty_like(J)
    for column in range(J.shape[1]):
        values = J[:, column].tolist()
        acc, out = 0.0, []
        for v in values:
            acc = v + rho * acc
            out.append(acc)
        forward[:, column] = out
        acc, out = 0.0, []
        for v in reversed(values):
            acc = v + rho * acc
            out.append(acc)
        backward[:, column] = out[::-1]
    sigma_j = float(np.var(e)) * (forward + backward - J)
    bread = np.linalg.pinv(J.T @ J)
    # small-sample correction: n / (n - p), as the textbook estimator's
    return bread @ (J.T @ sigma_j) @ bread * n / max(n - J.shape[1], 1)


def _bias_only(
    t: NDArray, y: NDArray, at_same: NDArray, axis: str, chute: str | None, note: str, not_measured: int, outside: int
) -> AxisAlignment | str:
    """``y = reference + bias`` on the samples where both are known (the reference's values at them
    given): the alignment of a record that cannot carry a lag."""
    use = np.isfinite(at_same)
    if use.sum() < 1:
        return "no sample overlaps the reference"
    e0 = y[use] - at_same[use]
    bias = float(np.mean(e0))
    e = e0 - bias
    sigma = float(np.sqrt(max(coloured_covariance(-np.ones((e.size, 1)), e)[0, 0], 0.0))) if e.size >= 2 else math.nan
    spread = float(np.std(at_same[use]))
    return AxisAlignment(
        axis=axis,
        chute=chute,
        bias_deg=bias,
        bias_sigma_deg=sigma,
        lag_s=0.0,
        lag_sigma_s=math.nan,
        amplitude_ratio=float(np.std(y[use]) / spread) if spread > 0 else math.nan,
        rms_before_deg=float(np.sqrt(np.mean(e0**2))),
        rms_after_deg=float(np.sqrt(np.mean(e**2))),
        samples=int(use.sum()),
        left_out={"not_measured": not_measured, "outside_reference": outside + int((~use).sum()), "reference_gap": 0},
        lag_at_limit=False,
        lag_fitted=False,
        lag_note=note,
    )


def _paired_axis(t: NDArray, y: NDArray, t_ref: NDArray, y_ref: NDArray, axis: str, chute: str | None) -> AxisAlignment | str:
    """``y = reference + bias`` at the reference's own samples, each paired with the measured sample at
    the same time (within half the measured series' step): manual clicks compared at their frames."""
    tolerance = 0.5 * _step(t) + 1e-6 if t.size >= 2 else 1e-6
    known = np.isfinite(y_ref)
    t_ref, y_ref = t_ref[known], y_ref[known]
    k = np.clip(np.searchsorted(t, t_ref), 1, max(t.size - 1, 1))
    k = np.where(np.abs(t[k - 1] - t_ref) <= np.abs(t[k] - t_ref), k - 1, k)
    near = np.abs(t[k] - t_ref) <= tolerance
    at = np.where(near, y[k], np.nan)
    measured = np.isfinite(at)
    outside = int((~near).sum())
    return _bias_only(
        t_ref[measured], at[measured], y_ref[measured], axis, chute, "paired at the reference's own samples", int((near & ~measured).sum()), outside
    )


def _lag_not_carried(t: NDArray, y: NDArray, t_ref: NDArray, y_ref: NDArray, start: float, end: float) -> str:
    """Why the overlap of the two series cannot carry a lag ("" if it can)."""
    ours = np.isfinite(y) & (t >= start) & (t <= end)
    theirs = np.isfinite(y_ref) & (t_ref >= start) & (t_ref <= end)
    fewest = int(min(ours.sum(), theirs.sum()))
    if fewest < MIN_LAG_SAMPLES:
        side = "reference" if theirs.sum() <= ours.sum() else "measured series"
        return f"bias only: {fewest} samples of the {side} in the overlap (a lag needs {MIN_LAG_SAMPLES})"
    if extrema_count(t[ours], y[ours], detrend=False) < 1:
        return "bias only: the overlap holds no extremum (less than half a cycle: a lag would trade with the bias)"
    return ""


def _align_axis(
    t: NDArray, y: NDArray, reference: Interpolant, max_lag_s: float, grid_step_s: float, axis: str, chute: str | None, no_lag: str = ""
) -> AxisAlignment | str:
    """Fit ``y(t) = reference(t - lag) + bias``; a sentence instead when it cannot be fitted. With
    ``no_lag`` (the reason), or where the fit cannot tell the lag from the bias, the bias alone."""
    measured = np.isfinite(y)
    not_measured = int((~measured).sum())
    t, y = t[measured], y[measured]
    before = reference(t)
    ok_before = np.isfinite(before)
    rms_before = float(np.sqrt(np.mean((y[ok_before] - before[ok_before]) ** 2))) if ok_before.any() else math.nan
    if no_lag:
        return _bias_only(t, y, before, axis, chute, no_lag, not_measured, 0)

    found = _best_lag(t, y, reference, max_lag_s, grid_step_s)
    if isinstance(found, str):
        return found
    fit = _fit_lag(t, y, reference, *found, grid_step_s)
    lag, bias, e, cov, use, reach = fit.lag_s, fit.bias_deg, fit.residual_deg, fit.covariance, fit.use, fit.reach
    correlation = cov[0, 1] / math.sqrt(cov[0, 0] * cov[1, 1]) if cov[0, 0] > 0 and cov[1, 1] > 0 else 0.0
    if abs(correlation) > MAX_LAG_BIAS_CORRELATION:
        return _bias_only(
            t, y, before, axis, chute, f"bias only: the record cannot tell a lag from the bias (correlation {correlation:+.3f})", not_measured, 0
        )
    tu, yu = t[use], y[use]
    aligned = reference(tu - lag) + bias
    spread = float(np.std(aligned))
    # the left-out samples, at the fitted lag: beyond the reference's ends (or within the refinement's
    # reach of them), else in or next to one of its gaps
    shifted = t - lag
    margin = float(reach.max() - reach.min()) + 1e-9
    outside = ~use & ((shifted < reference.t_start + margin) | (shifted > reference.t_end - margin))
    gap = ~use & ~outside
    return AxisAlignment(
        axis=axis,
        chute=chute,
        bias_deg=bias,
        bias_sigma_deg=float(math.sqrt(max(cov[1, 1], 0.0))),
        lag_s=lag,
        lag_sigma_s=float(math.sqrt(max(cov[0, 0], 0.0))),
        amplitude_ratio=float(np.std(yu) / spread) if spread > 0 else math.nan,
        rms_before_deg=rms_before,
        rms_after_deg=float(np.sqrt(np.mean(e**2))),
        samples=int(use.sum()),
        left_out={"not_measured": not_measured, "outside_reference": int(outside.sum()), "reference_gap": int(gap.sum())},
        lag_at_limit=bool(abs(lag) >= max_lag_s - grid_step_s),
    )


def _lag_scan(t: NDArray, y: NDArray, reference: Interpolant, lags: NDArray) -> tuple[NDArray, NDArray]:
    """At each lag (s): the samples inside the reference, and the residual's variance with the bias removed, deg^2."""
    counts, scores = np.zeros(lags.size, dtype=int), np.full(lags.size, np.inf)
    for i, lag in enumerate(lags):
        r = reference(t - lag)
        ok = np.isfinite(r)
        counts[i] = ok.sum()
        if counts[i] >= MIN_SAMPLES:
            d = y[ok] - r[ok]
            scores[i] = np.mean((d - d.mean()) ** 2)
    return counts, scores


def _best_lag(t: NDArray, y: NDArray, reference: Interpolant, max_lag_s: float, grid_step_s: float) -> tuple[NDArray, int] | str:
    """The lags of the fine grid (s) and the best of them, searched coarse then fine (the residual varies over a fraction
    of the oscillation's period, not over a frame); a sentence instead where too few samples overlap."""
    coarse = max(grid_step_s, max_lag_s / 40)
    lags = np.arange(-max_lag_s, max_lag_s + 0.5 * coarse, coarse)
    counts, scores = _lag_scan(t, y, reference, lags)
    if counts.max() < MIN_SAMPLES:
        return f"{int(counts.max())} samples overlap the reference (at least {MIN_SAMPLES} are needed)"
    most = counts.max()
    scores[counts < 0.5 * most] = np.inf  # a lag that keeps half the overlap cannot win by dropping samples
    around = lags[int(np.argmin(scores))]
    lags = np.arange(max(-max_lag_s, around - coarse), min(max_lag_s, around + coarse) + 0.5 * grid_step_s, grid_step_s)
    counts, scores = _lag_scan(t, y, reference, lags)
    scores[counts < 0.5 * most] = np.inf
    return lags, int(np.argmin(scores))


@dataclass(frozen=True)
class _LagFit:
    """A lag and a bias fitted by least squares: lag (s), bias (deg), the residual (deg) on the samples used, the
    covariance of (lag, bias) for coloured residuals, which samples were used (those inside the reference at every lag
    the refinement may reach) and those lags (s)."""

    lag_s: float
    bias_deg: float
    residual_deg: NDArray[np.float64]
    covariance: NDArray[np.float64]
    use: NDArray[np.bool_]
    reach: NDArray[np.float64]


def _fit_lag(t: NDArray, y: NDArray, reference: Interpolant, lags: NDArray, best: int, grid_step_s: float) -> _LagFit:
    """The lag refined between the grid's neighbours of ``lags[best]``, and the bias with it."""
    from scipy.optimize import least_squares  # scipy at first use: not in every command's start

    reach = lags[max(best - 2, 0) : best + 3]
    use = np.all([np.isfinite(reference(t - lag)) for lag in reach], axis=0)
    if use.sum() < MIN_SAMPLES:
        use = np.isfinite(reference(t - lags[best]))
        reach = lags[best : best + 1]
    tu, yu = t[use], y[use]

    def residual(x):
        return yu - reference(tu - x[0]) - x[1]

    def jacobian(x):
        return np.column_stack([reference(tu - x[0], nu=1), -np.ones_like(tu)])

    start = [lags[best], float(np.mean(yu - reference(tu - lags[best])))]
    lo, hi = float(reach.min()), float(reach.max())
    if hi > lo:
        fit = least_squares(residual, start, jac=jacobian, bounds=([lo, -np.inf], [hi, np.inf]), x_scale=[grid_step_s, 1.0])
        lag, bias = (float(v) for v in fit.x)
    else:
        lag, bias = start
    e = residual([lag, bias])
    return _LagFit(lag, bias, e, coloured_covariance(jacobian([lag, bias]), e), use, reach)


def _finite_range(series: AngleSeries) -> tuple[float, float]:
    ok = np.isfinite(series.effective_pitch_deg) & np.isfinite(series.effective_yaw_deg)
    if not ok.any():
        raise DrogueError(f"{series.source or 'series'}: no sample has both a pitch and a yaw")
    t = series.bet_s[ok]
    return float(t[0]), float(t[-1])


def _step(t: NDArray) -> float:
    return float(np.median(np.diff(t))) if t.size >= 2 else math.inf


def compare(measured: AngleSeries, reference: AngleSeries, max_lag_s: float = DEFAULT_MAX_LAG_S, paired: bool = False) -> Comparison:
    """Align ``measured`` on ``reference``, per axis: ``measured(t) = reference(t - lag) + bias``.

    A lag is fitted only where the overlap can carry one: at least ``MIN_LAG_SAMPLES``
    samples of each series, an extremum of the measured one, and a lag the fit can tell
    from the bias; elsewhere the bias alone (``AxisAlignment.lag_fitted`` False, with the
    reason in ``lag_note``).

    Parameters
    ----------
    measured, reference : AngleSeries
        On the same time base (BET seconds of day); any sampling, NaN where not measured.
        Per-chute axes are aligned for the chutes both have.
    max_lag_s : float
        The lag is searched within +-this, s.
    paired : bool
        Compare at the reference's own samples, each with the measured sample at its time
        (within half a measured step), bias only: manual clicks at their frames, which
        carry no lag of their own.

    Returns
    -------
    Comparison

    Raises
    ------
    DrogueError
        The series do not overlap in time (stating both ranges), or too few samples
        overlap to align the effective drogue's axes.
    """
    for name, series in (("measured", measured), ("reference", reference)):
        if not isinstance(series, AngleSeries):
            raise StageOrderError(
                f"compare: {name} must be an AngleSeries (read_angle_series, or .series() of a "
                f"tracked or simulated result), got {type(series).__name__}"
            )
    if not max_lag_s > 0:
        raise DrogueError(f"--max-lag-s {max_lag_s}: must be > 0")
    start, end = _overlap(measured, reference)
    warnings: list[str] = []
    axes, chutes = _alignments(measured, reference, max_lag_s, paired, (start, end), warnings)
    warnings += _lag_warnings(axes, chutes, max_lag_s)
    for series in (measured, reference):
        if series.partial_reason:
            warnings.append(f"{series.source}: the run file is partial ({series.partial_reason})")
    inside = (measured.bet_s >= start) & (measured.bet_s <= end)
    finite = np.isfinite(measured.effective_pitch_deg) & np.isfinite(measured.effective_yaw_deg)
    oscillations = {side: _oscillations(series, start, end, chutes) for side, series in (("measured", measured), ("reference", reference))}
    return Comparison(
        measured=measured,
        reference=reference,
        axes=axes,
        chutes=chutes,
        oscillations=oscillations,
        overlap_s=(start, end),
        overlap_samples=int((inside & finite).sum()),
        max_lag_s=max_lag_s,
        warnings=warnings,
    )


def _alignments(
    measured: AngleSeries, reference: AngleSeries, max_lag_s: float, paired: bool, overlap: tuple[float, float], warnings: list[str]
) -> tuple[dict[str, AxisAlignment], dict[str, dict[str, AxisAlignment]]]:
    """The effective drogue's axes aligned, then each chute's both series have (a chute that cannot be: a warning).

    Raises
    ------
    DrogueError
        An effective axis cannot be aligned.
    """
    grid_step = min(_step(measured.bet_s), _step(reference.bet_s), max_lag_s / 50) / 2

    def align(axis: str, chute: str | None) -> AxisAlignment | str:
        t, y, t_ref, y_ref = measured.bet_s, measured.axis(axis, chute), reference.bet_s, reference.axis(axis, chute)
        if paired:
            return _paired_axis(t, y, t_ref, y_ref, axis, chute)
        interpolant = Interpolant(t_ref, y_ref)
        return _align_axis(t, y, interpolant, max_lag_s, grid_step, axis, chute, _lag_not_carried(t, y, t_ref, y_ref, *overlap))

    axes: dict[str, AxisAlignment] = {}
    for axis in AXES:
        result = align(axis, None)
        if isinstance(result, str):
            raise DrogueError(f"{measured.source or 'measured'} against {reference.source or 'reference'}: effective {axis}: {result}")
        axes[axis] = result
    chutes: dict[str, dict[str, AxisAlignment]] = {}
    for chute in (c for c in measured.chute_names if c in reference.chute_names):
        per_axis = {}
        for axis in AXES:
            result = align(axis, chute)
            if isinstance(result, str):
                warnings.append(f"{chute} {axis} not aligned: {result}")
                break
            per_axis[axis] = result
        else:
            chutes[chute] = per_axis
    return axes, chutes


def _overlap(measured: AngleSeries, reference: AngleSeries) -> tuple[float, float]:
    """The BETs both series cover (their finite samples'), s; an error stating both ranges when they do not overlap."""
    m0, m1 = _finite_range(measured)
    r0, r1 = _finite_range(reference)
    start, end = max(m0, r0), min(m1, r1)
    if end <= start:
        raise DrogueError(
            f"the series do not overlap in time: measured {measured.source or 'series'} covers BET "
            f"{format_clock(m0)}..{format_clock(m1)}, reference {reference.source or 'series'} covers {format_clock(r0)}..{format_clock(r1)}"
        )
    return start, end


def _lag_warnings(axes: dict[str, AxisAlignment], chutes: dict[str, dict[str, AxisAlignment]], max_lag_s: float) -> list[str]:
    """A warning for every axis whose best lag sits at the edge of the search range."""
    out = []
    for group, name in [(axes, "effective")] + [(a, c) for c, a in chutes.items()]:
        for axis, a in group.items():
            if a.lag_at_limit:
                out.append(f"{name} {axis}: the best lag {a.lag_s:+.3f} s is at the edge of the search range (+-{max_lag_s} s): widen --max-lag-s")
    return out


def _oscillations(series: AngleSeries, start: float, end: float, chutes) -> dict:
    """The series' oscillation over the overlap, per effective axis and per aligned chute's axis."""
    window = (series.bet_s >= start) & (series.bet_s <= end)
    t = series.bet_s[window]
    out: dict = {axis: fit_oscillation(t, series.axis(axis)[window]) for axis in AXES}
    for chute in chutes:
        out[chute] = {axis: fit_oscillation(t, series.axis(axis, chute)[window]) for axis in AXES}
    return out


# --- the stage's output edge ------------------------------------------------------------------


def write_comparison(path, comparison: Comparison, provenance_record: dict) -> None:
    """Store a comparison as MCAP (atomically).

    * ``/compare/aligned`` (``drogue.ComparisonSample``): per measured sample, the
      columns of :meth:`Comparison.aligned_table` (measured, reference at the same BET,
      aligned reference, residuals before and after);
    * ``/compare/reference_aligned`` (``drogue.DrogueAngles``): the aligned reference as
      an angle series, so that Foxglove plots it beside the measured one and any drogue
      command reads it;
    * metadata ``comparison`` (the result's sections, as JSON text) and the attachment
      ``comparison.json`` (the whole result, as ``drogue compare --json`` prints it).
    """
    table = comparison.aligned_table()
    aligned = comparison.aligned_reference().table().rename(columns={"time_s": "bet_s"})
    result = comparison.as_dict()
    with RunWriter(path, provenance_record) as run:
        run.add_topic(
            "/compare/aligned",
            "drogue.ComparisonSample",
            {"title": "drogue.ComparisonSample", "type": "object", "properties": {k: {"type": "number"} for k in table.columns}},
        )
        run.add_topic("/compare/reference_aligned", ANGLES_SCHEMA, angles_schema(len(comparison.chutes)))
        run.write_frame("/compare/aligned", table)
        run.write_frame("/compare/reference_aligned", aligned)
        run.add_metadata("comparison", result)
        run.attach("comparison.json", json.dumps(jsonable(result), indent=2, allow_nan=False).encode(), "application/json")

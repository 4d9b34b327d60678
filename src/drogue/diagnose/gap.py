"""Where a gap lies: the windows in time where the residual concentrates, and how its size depends on the
drogue's position in the image, its angle, its rate and the oscillation's amplitude (:mod:`drogue.diagnose.diagnosis`).

No I/O; everything vectorized over samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drogue.angles import angles_to_direction
from drogue.camera import project_camera_points
from drogue.diagnose.effects import GapContext, GapModel
from drogue.signal import correlation_effective_samples, extrema

#: Windows: the residual's local RMS over a sliding span of this fraction of the record (and at least 3
#: samples) must exceed the global RMS by this factor; at most MAX_WINDOWS are reported.
WINDOW_SPAN_FRACTION = 0.08
WINDOW_FACTOR = 1.5
MAX_WINDOWS = 5


@dataclass(frozen=True)
class Window:
    """A stretch of time where the aligned residual of one axis concentrates.

    Attributes
    ----------
    axis : str
    t_start_s, t_end_s : float
        BET, seconds of day.
    rms_deg : float
        The residual's RMS inside the window, deg.
    excess_deg : float
        ``sqrt(rms_deg^2 - global^2)``: what the window has beyond the record's level, deg.
    """

    axis: str
    t_start_s: float
    t_end_s: float
    rms_deg: float
    excess_deg: float


@dataclass(frozen=True)
class Covariate:
    """How the size of one axis' aligned residual depends on a covariate.

    Attributes
    ----------
    name : str
        ``image_radius_px`` (the vents' distance from the principal point, distorted pixels),
        ``drogue_angle_deg`` (the effective drogue's angle from the body axis),
        ``angular_rate_deg_s`` (of the effective drogue's direction), ``amplitude_deg``
        (the oscillation's envelope, from its extrema).
    axis : str
    spearman : float
        Rank correlation of |residual| with the covariate (-1..1).
    slope_deg_per_unit : float
        Least-squares slope of |residual| against the covariate.
    bins : list of dict
        Quartiles of the covariate: ``lo``, ``hi``, ``rms_deg``, ``samples``.
    effective_samples : float
        The samples the correlation rests on, both series' autocorrelation allowed for (Bartlett's count): a smooth
        residual against a smooth covariate has few, however many samples the record holds.
    significant : bool
        Whether the dependence passes its own test: the rank correlation beyond chance at 99 % on the effective
        samples (:data:`CORRELATION_Z` over their square root) and at least :data:`MIN_SPEARMAN`, and the quartiles'
        RMS apart by more than the noise floor. Only a significant covariate is given as evidence.
    """

    name: str
    axis: str
    spearman: float
    slope_deg_per_unit: float
    bins: list[dict]
    effective_samples: float = float("nan")
    significant: bool = False


#: A covariate's rank correlation is evidence at 99 % beyond chance (two-sided normal quantile, over the square root of
#: the effective samples less one) ...
CORRELATION_Z = 2.576
#: ... and at least this strong
MIN_SPEARMAN = 0.4


def residual_windows(t: NDArray, residual: dict[str, NDArray]) -> list[Window]:
    """The stretches where each axis' residual concentrates beyond its global level, tightest first.

    A sliding RMS over :data:`WINDOW_SPAN_FRACTION` of the record marks where it exceeds
    :data:`WINDOW_FACTOR` times the global RMS; each marked run is trimmed to the samples
    whose own squared residual exceeds the global mean square, and reported with its RMS
    and its excess over the global level. Few and tight: at most :data:`MAX_WINDOWS`, the
    largest excess first.
    """
    out = []
    n = t.size
    span = max(3, int(round(WINDOW_SPAN_FRACTION * n)))
    for axis, r in residual.items():
        ok = np.isfinite(r)
        if ok.sum() < 2 * span:
            continue
        level = float(np.sqrt(np.mean(r[ok] ** 2)))
        if level == 0:
            continue
        square = np.where(ok, r * r, 0.0)
        counts = np.convolve(ok.astype(float), np.ones(span), "same")
        local = np.sqrt(np.convolve(square, np.ones(span), "same") / np.maximum(counts, 1))
        marked = local > WINDOW_FACTOR * level
        edges = np.diff(np.concatenate([[0], marked.astype(int), [0]]))
        for a, b in zip(np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]):
            inside = np.arange(a, b)
            hot = inside[ok[inside] & (square[inside] > level * level)]
            if hot.size < 2:
                continue
            lo, hi = int(hot[0]), int(hot[-1])
            seg = r[lo : hi + 1][ok[lo : hi + 1]]
            rms = float(np.sqrt(np.mean(seg**2)))
            if rms <= level:
                continue
            out.append(Window(axis, float(t[lo]), float(t[hi]), rms, float(math.sqrt(rms * rms - level * level))))
    out.sort(key=lambda w: -w.excess_deg * math.sqrt(max(w.t_end_s - w.t_start_s, 1e-9)))
    return out[:MAX_WINDOWS]


def spearman(x: NDArray, y: NDArray) -> float:
    """Rank correlation of two samples (NaN when either is constant or there are fewer than 4)."""
    if x.size < 4 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    from scipy.stats import spearmanr  # scipy at first use: not in every command's start

    return float(spearmanr(x, y).statistic)


def _envelope(t: NDArray, angle: NDArray) -> NDArray:
    """The oscillation's amplitude against time: the extrema's magnitudes (about the trend), interpolated."""
    ok = np.isfinite(angle)
    if ok.sum() < 5:
        return np.full(t.size, np.nan)
    centred = angle[ok] - np.polyval(np.polyfit(t[ok] - t[ok][0], angle[ok], 1), t[ok] - t[ok][0])
    when, peak = extrema(t[ok], centred)
    if when.size == 0:
        return np.full(t.size, float(np.max(np.abs(centred))))
    return np.interp(t, when, peak)


def residual_covariates(context: GapContext, residual: dict[str, NDArray], floor_deg: float = 0.0) -> list[Covariate]:
    """How each axis' |residual| grows with the image position, the angle, the rate and the amplitude; each dependence
    tested (:attr:`Covariate.significant`), its quartiles' RMS apart by more than ``floor_deg`` (the noise floor, deg)."""
    t = context.bet_s
    reference_pitch, reference_yaw = GapModel(context, []).predict(np.empty(0))
    direction = angles_to_direction(reference_pitch, reference_yaw)
    values: dict[str, NDArray] = {"drogue_angle_deg": np.degrees(np.arccos(np.clip(direction[..., 0], -1, 1)))}
    rate = np.linalg.norm(np.gradient(direction, t, axis=0), axis=-1)
    values["angular_rate_deg_s"] = np.degrees(rate)
    values["amplitude_deg"] = np.hypot(_envelope(t, reference_pitch), _envelope(t, reference_yaw))
    if context.camera is not None and context.camera.mounting is not None and context.attach_points_m is not None:
        values["image_radius_px"] = _image_radius(context, reference_pitch, reference_yaw)
    out = []
    for name, x in values.items():
        for axis, r in residual.items():
            ok = np.isfinite(x) & np.isfinite(r)
            if ok.sum() < 8:
                continue
            size = np.abs(r[ok])
            xs = x[ok]
            slope = float(np.polyfit(xs, size, 1)[0]) if np.ptp(xs) > 0 else float("nan")
            edges = np.quantile(xs, [0, 0.25, 0.5, 0.75, 1.0])
            bins = []
            for lo, hi in zip(edges[:-1], edges[1:]):
                pick = (xs >= lo) & (xs <= hi)
                bins.append(
                    {
                        "lo": float(lo),
                        "hi": float(hi),
                        "rms_deg": float(np.sqrt(np.mean(r[ok][pick] ** 2))) if pick.any() else None,
                        "samples": int(pick.sum()),
                    }
                )
            rank = spearman(xs, size)
            n_eff = correlation_effective_samples(xs, size)
            spread = [b["rms_deg"] for b in bins if b["rms_deg"] is not None]
            significant = (
                bool(np.isfinite(rank))
                and abs(rank) >= max(MIN_SPEARMAN, CORRELATION_Z / math.sqrt(max(n_eff - 1.0, 1.0)))
                and len(spread) > 1
                and max(spread) - min(spread) > floor_deg
            )
            out.append(Covariate(name, axis, rank, slope, bins, n_eff, significant))
    return out


def _image_radius(context: GapContext, pitch: NDArray, yaw: NDArray) -> NDArray:
    """Mean distance of the vents' images from the principal point, distorted pixels, per sample."""
    camera = context.camera
    mounting = camera.require_mounting()
    reference = context.reference
    if reference.chute_names:
        chute_pitch, chute_yaw = GapModel(context, []).base_angles(reference, context.bet_s)
        chutes = list(zip(chute_pitch, chute_yaw))
        attach, trail = context.attach_points_m, context.trailing_distance_m
    else:
        chutes = [(pitch, yaw)]
        attach, trail = context.attach_points_m.mean(axis=0, keepdims=True), np.array([context.trailing_distance_m.mean()])
    radii = []
    for k, (p, y) in enumerate(chutes):
        vent = attach[k] + trail[k] * angles_to_direction(p, y)
        with np.errstate(invalid="ignore"):
            uv = project_camera_points(camera, (vent - mounting.position_m) @ mounting.rotation)
        radii.append(np.hypot(uv[:, 0] - camera.cx_px, uv[:, 1] - camera.cy_px))
    return np.mean(radii, axis=0)

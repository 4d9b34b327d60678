"""The canopy's centre of symmetry: where a drogue's vent is, whatever the canopy looks like.

Every drogue canopy is built round its vent: gores, seams and lines run out from it, ribbons,
bands and the rim run round it. Seen on the canopy's own polar grid about the true vent (the
points of the canopy's disk at radius r and angle theta, projected by the camera:
:attr:`~drogue.tracking.vent.geometry.VentGeometry.canopy_grid_px`), the image is therefore a sum
of a function of r (the rings) and a function of theta (the gores), whatever their colours,
widths or number; about any other point it is not. The share of the image's variance on the
grid that such a sum explains (:attr:`CanopyFit.symmetry`) peaks at the vent, and the canopy's
rim lies on the grid's unit circle all round (:attr:`CanopyFit.rim_fraction`): cues to find a
canopy (frame 0, re-acquisition) that need no vent hole, no colour and no template.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.tracking.vent.geometry import CANOPY_GRID_RADII
from drogue.tracking.vent.structure import MAD_PER_SIGMA, FilmNoise, channels, vote_peaks

#: Smoothing of the luminance before it is sampled (pixels; the colour differences get twice
#: that, as in the structure maps): grain is averaged, structure kept.
_BLUR_PX = 1.0
#: The closing that removes the suspension lines (thin and dark, they run to the confluence, not to the vent).
_CLOSING = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
#: Where on the grid the rim is looked for (fractions of the inflated radius): a canopy's outline
#: lies there whatever its look, within what the geometry's dome and a film's scale allow.
RIM_RADII = (0.85, 1.12)
#: A radial step counts as an edge when it is at least this many noise standard deviations.
RIM_SNR = 4.0
#: Spokes (:attr:`CanopyFit.spokes`) that count as a canopy's whole outline: gores of two tones or
#: dark seams give 0.25-0.7, clouds, the sky and the capsule at most 0.2.
FULL_SPOKES = 0.4


@dataclass(frozen=True)
class CanopyFit:
    """How well a canopy centred at a point explains the image there (:func:`canopy_fit`).

    Attributes
    ----------
    symmetry : float
        Share of the variance on the canopy's polar grid that rings plus gores explain (0..1).
    rim_fraction : float
        Share of the grid's angles whose strongest radial edge (at least :data:`RIM_SNR`
        noise sigmas) lies at the canopy's rim (:data:`RIM_RADII`): about 1 on a canopy in
        plain view, small for a cloud, a structure edge or the sky.
    channel : int
        The channel that carries the canopy best (0 luminance, 1-2 colour differences).
    spokes : float
        Share of the variance that the angular pattern explains at 4 or more cycles round
        the vent (gores, seams, lines: 12-24 cycles); a straight edge through the point, a
        cloud or the capsule's rim vary round it once or twice.
    in_view : float
        Share of the grid inside the image (0..1).
    """

    symmetry: float
    rim_fraction: float
    channel: int
    spokes: float = 0.0
    in_view: float = 1.0

    @property
    def score(self) -> float:
        """How clearly a canopy is centred here (0..1): the symmetry, times the rim fraction or, for a
        canopy whose fabric matches the sky (no rim to see), its spokes against :data:`FULL_SPOKES`."""
        return self.symmetry * max(self.rim_fraction, min(1.0, self.spokes / FULL_SPOKES))


@dataclass(frozen=True)
class CanopyCentre:
    """A canopy's centre of symmetry (:func:`centre_of_symmetry`).

    Attributes
    ----------
    u_px, v_px : float
        The vent, distorted pixels.
    fit : CanopyFit
        The canopy's fit there.
    sigma_px : float
        Its uncertainty per axis, pixels, from the peak's curvature against the residual.
    """

    u_px: float
    v_px: float
    fit: CanopyFit
    sigma_px: float


@functools.lru_cache(maxsize=4)
def _level_gains(ndim: int) -> tuple[float, ...]:
    """Per channel, gradient noise over level noise for white noise through the same closing, blur and
    Sobel as :class:`FilmNoise` measures: turns its gradient sigmas into level sigmas."""
    rng = np.random.default_rng(0)
    noise = rng.normal(128.0, 4.0, (256, 256, 3) if ndim == 3 else (256, 256)).astype(np.float32)
    gains = []
    for c in _prepared(noise):
        g = np.concatenate([cv2.Sobel(c, cv2.CV_32F, 1, 0, ksize=3).ravel(), cv2.Sobel(c, cv2.CV_32F, 0, 1, ksize=3).ravel()])
        gains.append(float(np.median(np.abs(g)) / MAD_PER_SIGMA / c.std()))
    return tuple(gains)


def _prepared(image: NDArray) -> list[NDArray[np.float32]]:
    """The channels closed and blurred as they are sampled."""
    return [
        cv2.GaussianBlur(cv2.morphologyEx(c, cv2.MORPH_CLOSE, _CLOSING), (0, 0), _BLUR_PX if i == 0 else 2 * _BLUR_PX)
        for i, c in enumerate(channels(image))
    ]


class CanopyImage:
    """A frame's channels prepared for sampling on canopy grids, with each channel's level noise.

    Parameters
    ----------
    image : ndarray, shape (h, w, 3) or (h, w), uint8
        A frame (or a region of one, with ``origin`` its top-left pixel in the frame).
    noise : FilmNoise
        The film's noise (which of its channels carry anything, and how much noise).
    origin : (int, int)
    """

    def __init__(self, image: NDArray[np.uint8], noise: FilmNoise, origin: tuple[int, int] = (0, 0)):
        gradient_sigmas = noise.sigmas(1, _BLUR_PX, _CLOSING)
        gains = _level_gains(image.ndim)
        kept = [i for i, s in enumerate(gradient_sigmas) if s > 0] or [0]
        prepared = _prepared(image)
        self.channels = [prepared[i] for i in kept]
        self.channel_ids = kept
        #: level noise per kept channel, levels
        self.sigmas = [max(gradient_sigmas[i], 1e-3) / gains[i] for i in kept]
        self.origin = origin

    def samples(self, u: float, v: float, grid: NDArray[np.float32], channel: int | None = None) -> NDArray[np.float32]:
        """The kept channels (or one of them, by its place in :attr:`channels`) on the grid about (u, v),
        frame pixels: shape (channels, radii, angles), in noise standard deviations; NaN where the
        grid leaves the image (a canopy partly out of the frame)."""
        map_x = grid[..., 0] + np.float32(u - self.origin[0])
        map_y = grid[..., 1] + np.float32(v - self.origin[1])
        which = range(len(self.channels)) if channel is None else [channel]
        out = np.stack(
            [cv2.remap(self.channels[k], map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE) / np.float32(self.sigmas[k]) for k in which]
        )
        h, w = self.channels[0].shape
        outside = (map_x < 0) | (map_y < 0) | (map_x > w - 1) | (map_y > h - 1)
        if outside.any():
            out[:, outside] = np.nan
        return out

    def samples_about(self, u: float, v: float, offsets: NDArray[np.float64], grid: NDArray[np.float32], channel: int) -> NDArray[np.float32]:
        """One channel on the grid about each of many points (u + du, v + dv), in one pass:
        shape (points, radii, angles), as :meth:`samples` gives each."""
        du = (np.float32(u - self.origin[0]) + offsets[:, 0].astype(np.float32))[:, None, None]
        dv = (np.float32(v - self.origin[1]) + offsets[:, 1].astype(np.float32))[:, None, None]
        map_x, map_y = grid[None, ..., 0] + du, grid[None, ..., 1] + dv
        n, radii, angles = map_x.shape
        out = cv2.remap(
            self.channels[channel],
            map_x.reshape(n * radii, angles),
            map_y.reshape(n * radii, angles),
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        ).reshape(n, radii, angles) / np.float32(self.sigmas[channel])
        h, w = self.channels[0].shape
        outside = (map_x < 0) | (map_y < 0) | (map_x > w - 1) | (map_y > h - 1)
        if outside.any():
            out[outside] = np.nan
        return out


#: How far a canopy's crop reaches beyond the region its vent may be in, as a share of the canopy's major axis:
#: its grid reaches 1.15 of the inflated radius about the vent, and the search moves the vent across the region.
CANOPY_CROP_REACH = 0.75

#: Below this share of its grid in the image, a canopy is not judged (nothing is explained).
MIN_IN_VIEW = 0.5


def explained_shares(samples: NDArray[np.float32]) -> tuple[NDArray, NDArray]:
    """Per channel: the explained share of the variance and the explained variance per sample (noise units).

    Rings plus gores is fitted by row and column means; with samples missing (NaN: out of the
    frame) by a few rounds of backfitting over the ones there.
    """
    valid = ~np.isnan(samples[0])
    n = int(valid.sum())
    if n < MIN_IN_VIEW * valid.size:
        zero = np.zeros(samples.shape[0])
        return zero, zero
    if n == valid.size:
        centred = samples - samples.mean(axis=(1, 2), keepdims=True)
        residual = centred - centred.mean(axis=2, keepdims=True) - centred.mean(axis=1, keepdims=True)
    else:
        centred = np.where(valid, samples - np.nanmean(samples, axis=(1, 2), keepdims=True), 0.0)
        residual = _backfitted_residual(centred, valid.astype(np.float32))
    total = np.einsum("crt,crt->c", centred, centred)
    unexplained = np.einsum("crt,crt->c", residual, residual)
    return 1.0 - unexplained / np.maximum(total, 1e-9), (total - unexplained) / n


def _backfitted_residual(centred: NDArray, weight: NDArray[np.float32]) -> NDArray:
    """What rings plus gores leave of samples (..., radii, angles) with some missing (``weight`` 0, broadcast
    against them): a few rounds of backfitting row and column means over the samples there."""
    rows, cols = np.maximum(weight.sum(axis=-1, keepdims=True), 1), np.maximum(weight.sum(axis=-2, keepdims=True), 1)
    gores = 0.0
    for _ in range(4):
        rings = ((centred - gores) * weight).sum(axis=-1, keepdims=True) / rows
        gores = ((centred - rings) * weight).sum(axis=-2, keepdims=True) / cols
    return (centred - rings - gores) * weight


def explained_shares_many(samples: NDArray[np.float32]) -> NDArray[np.float64]:
    """:func:`explained_shares`'s explained share for each of many one-channel sample sets (points, radii, angles) at once."""
    full = ~np.isnan(samples).any(axis=(1, 2))
    out = np.zeros(samples.shape[0])
    if full.any():
        centred = samples[full] - samples[full].mean(axis=(1, 2), keepdims=True)
        residual = centred - centred.mean(axis=2, keepdims=True) - centred.mean(axis=1, keepdims=True)
        total = np.einsum("nrt,nrt->n", centred, centred)
        out[full] = 1.0 - np.einsum("nrt,nrt->n", residual, residual) / np.maximum(total, 1e-9)
    if (~full).any():  # grids partly out of the frame: backfitted over the samples there, all at once
        part = samples[~full]
        valid = ~np.isnan(part)
        weight = valid.astype(np.float32)
        counts = weight.sum(axis=(1, 2))
        with np.errstate(invalid="ignore", divide="ignore"):
            centred = np.where(valid, part - np.nanmean(part, axis=(1, 2), keepdims=True), 0.0).astype(np.float32)
        residual = _backfitted_residual(centred, weight)
        total = np.einsum("nrt,nrt->n", centred, centred)
        share = 1.0 - np.einsum("nrt,nrt->n", residual, residual) / np.maximum(total, 1e-9)
        out[~full] = np.where(counts >= MIN_IN_VIEW * valid[0].size, share, 0.0)
    return out


_RIM = (CANOPY_GRID_RADII >= RIM_RADII[0]) & (CANOPY_GRID_RADII <= RIM_RADII[1])
_INSIDE = (CANOPY_GRID_RADII >= 0.6) & (CANOPY_GRID_RADII <= 0.8)
_OUTSIDE = CANOPY_GRID_RADII > 1.1


def _spokes(profile: NDArray[np.float32]) -> float:
    """Share of a channel's variance on the grid in its angular mean's components of 4 or more cycles
    (0 unless every angle is at least half in view)."""
    valid = ~np.isnan(profile)
    counts = valid.sum(axis=0)
    if counts.min() < MIN_IN_VIEW * profile.shape[0]:
        return 0.0  # an angle mostly out of the frame: the frame's edge would make spokes of its own
    centred = np.where(valid, profile - np.nanmean(profile), 0.0)
    angular = centred.sum(axis=0) / counts
    spectrum = np.fft.rfft(angular)
    spectrum[:4] = 0
    fine = np.fft.irfft(spectrum, n=angular.size)
    total = float(np.sum(centred**2))
    return float(np.sum(counts * fine**2) / total) if total > 0 else 0.0


def canopy_fit(samples: NDArray[np.float32]) -> CanopyFit:
    """Fit rings plus gores to polar samples (:meth:`CanopyImage.samples`), in the channel that explains most.

    The channel is the one whose explained variance is largest in its own noise units (a
    canopy may show in the luminance, in its colour, or both; a channel with nothing in it
    must not win by explaining all of its nothing).
    """
    share, explained = explained_shares(samples)
    k = int(np.argmax(explained))
    profile = samples[k]
    spokes = _spokes(profile)
    in_view = float(np.mean(~np.isnan(profile)))
    # steps over two grid radii (an edge between samples is not split), per angle: the rim is there
    # when its step is an edge, at least half the strongest (a ring or band may be as strong), and
    # sharp: most of the change from the canopy to the sky beyond it (a cloud's edge is soft)
    # (angles whose profile leaves the frame are not judged)
    seen = ~np.isnan(profile).any(axis=0)
    if seen.sum() < MIN_IN_VIEW * seen.size:
        return CanopyFit(symmetry=float(share[k]), rim_fraction=0.0, channel=k, spokes=spokes, in_view=in_view)
    profile = profile[:, seen]
    steps = np.abs(profile[2:] - profile[:-2])
    at_rim = steps[_RIM[1:-1]].max(axis=0)
    contrast = np.abs(profile[_INSIDE].mean(axis=0) - profile[_OUTSIDE].mean(axis=0))
    # the edge is judged against the noise the grid itself shows (neighbouring samples round each ring),
    # where that exceeds the film's: compression can flatten a channel's sky below its texture
    local = float(np.median(np.abs(np.diff(profile, axis=1)))) / 0.954  # the MAD of a difference of two: 0.954 sigma
    on_rim = (at_rim >= RIM_SNR * max(1.0, local)) & (at_rim >= 0.5 * steps.max(axis=0)) & (at_rim >= 0.5 * contrast)
    return CanopyFit(symmetry=float(share[k]), rim_fraction=float(on_rim.mean()), channel=k, spokes=spokes, in_view=in_view)


def centre_of_symmetry(
    canopy: CanopyImage, u: float, v: float, grid_at: Callable[[float, float], NDArray[np.float32]], reach_px: float, step_px: float | None = None
) -> CanopyCentre:
    """The point within ``reach_px`` of (u, v) about which the canopy's image is most symmetric.

    The channel is chosen at the guess (:func:`canopy_fit`) and kept. A coarse search over a
    square grid of points ``step_px`` apart (default a quarter of the reach, at most 4 px),
    again about its best point when that lies on the square's edge (twice at most: the guess
    may be further off than the reach), then ever finer steps about the best point down to
    0.25 px, and a paraboloid through the last 3x3 values for the sub-pixel peak.

    Parameters
    ----------
    canopy : CanopyImage
    u, v : float
        The guess, frame pixels.
    grid_at : callable (u, v) -> ndarray (radii, angles, 2)
        The canopy's polar grid as offsets from a vent seen at (u, v).
    reach_px : float
        How far off the guess may be, pixels.
    step_px : float or None
    """
    grid = grid_at(u, v)
    channel = canopy_fit(canopy.samples(u, v, grid)).channel
    cache: dict[tuple[float, float], float] = {}

    def values(points: list[tuple[float, float]]) -> list[float]:
        """The explained share about each point, the ones not yet known sampled and fitted in one pass."""
        keys = [(round(du, 3), round(dv, 3)) for du, dv in points]
        new = list(dict.fromkeys(k for k in keys if k not in cache))
        if new:
            shares = explained_shares_many(canopy.samples_about(u, v, np.array(new, dtype=np.float64), grid, channel))
            cache.update(zip(new, shares.tolist()))
        return [cache[k] for k in keys]

    def best_of(points: list[tuple[float, float]]) -> tuple[float, float]:
        scores = values(points)
        return points[int(np.argmax(scores))]  # the first of equals, as max() over them would give

    step = min(4.0, reach_px / 4) if step_px is None else step_px
    n = max(1, int(math.ceil(reach_px / step)))
    best = (0.0, 0.0)
    for _ in range(3):  # a best point on the square's edge: the peak may lie beyond, so look again about it
        centre = best
        best = best_of([(centre[0] + i * step, centre[1] + j * step) for i in range(-n, n + 1) for j in range(-n, n + 1)])
        if max(abs(best[0] - centre[0]), abs(best[1] - centre[1])) < n * step - 1e-9:
            break
    while step > 0.25:
        step /= 2
        best = best_of([(best[0] + i * step, best[1] + j * step) for i in (-1, 0, 1) for j in (-1, 0, 1)])
    # a paraboloid through the 3x3 values about the best point, by central differences: the explained share is a
    # smooth function computed exactly, sampled 0.25 px apart about its maximum, where they are exact to second order;
    # the correlation peak (correlate.paraboloid_peak) is a noisy surface on whole pixels, which a least-squares
    # paraboloid over all nine values smooths
    z = np.array(values([(best[0] + i * step, best[1] + j * step) for j in (-1, 0, 1) for i in (-1, 0, 1)])).reshape(3, 3)
    gx = (z[1, 2] - z[1, 0]) / 2
    gy = (z[2, 1] - z[0, 1]) / 2
    hxx = z[1, 2] - 2 * z[1, 1] + z[1, 0]
    hyy = z[2, 1] - 2 * z[1, 1] + z[0, 1]
    hxy = (z[2, 2] - z[2, 0] - z[0, 2] + z[0, 0]) / 4
    det = hxx * hyy - hxy * hxy
    du = dv = 0.0
    if det > 0 and hxx < 0:
        du = float(np.clip(-(hyy * gx - hxy * gy) / det, -1, 1))
        dv = float(np.clip(-(hxx * gy - hxy * gx) / det, -1, 1))
    uc, vc = u + best[0] + du * step, v + best[1] + dv * step
    fit = canopy_fit(canopy.samples(uc, vc, grid))
    # the peak's width: where the explained share drops by the unexplained share over the
    # number of grid cells, per axis
    curvature = -0.5 * (hxx + hyy) / (step * step) if (hxx + hyy) < 0 else 0.0
    cells = grid.shape[0] * grid.shape[1]
    sigma = math.sqrt((1 - float(z[1, 1])) / cells / curvature) if curvature > 0 else float("inf")
    return CanopyCentre(u_px=uc, v_px=vc, fit=fit, sigma_px=sigma)


#: A point is taken for a canopy's centre when its :attr:`CanopyFit.score` is at least this (a drogue in
#: plain view scores 0.7-1 on pa1-grade film and 0.33-0.9 in harsh grain; sky, clouds and the
#: capsule up to 0.7, so candidates are ranked, and this only rules out what is no canopy at all).
CANOPY_MIN_SCORE = 0.25


#: A canopy is found (at the start, again after it was lost) only with this much of its grid in the frame:
#: nearly the whole of it. Part of a canopy at the frame's edge has too little of its rim and gores to tell its
#: centre, and a point on that part can pass for one (the rim's arc in view matching the grid's).
IN_VIEW_TO_FIND = 0.97


def canopy_crop(image: NDArray[np.uint8], noise: FilmNoise, region: tuple[float, float, float, float], margin_px: float) -> CanopyImage:
    """A :class:`CanopyImage` of a region of a frame (x0, y0, x1, y1), ``margin_px`` wider all round (clipped)."""
    h, w = image.shape[:2]
    x0, y0 = max(0, int(region[0] - margin_px)), max(0, int(region[1] - margin_px))
    x1, y1 = min(w, int(region[2] + margin_px) + 1), min(h, int(region[3] + margin_px) + 1)
    return CanopyImage(image[y0:y1, x0:x1], noise, origin=(x0, y0))


def canopy_centre_near(
    image: NDArray[np.uint8],
    noise: FilmNoise,
    geometry: Callable,
    u: float,
    v: float,
    reach_px: float,
    step_px: float | None = None,
    min_score: float = CANOPY_MIN_SCORE,
) -> CanopyCentre | None:
    """The canopy's centre of symmetry within ``reach_px`` of (u, v) (:func:`centre_of_symmetry`), or None
    without the canopy's grid or where no canopy shows (its score under ``min_score``).

    ``geometry`` is :func:`~drogue.tracking.vent.geometry.vent_geometry`'s callable (u, v) -> VentGeometry.
    """
    g = geometry(u, v)
    if g.canopy_grid_px is None:
        return None
    canopy = canopy_crop(image, noise, (u - reach_px, v - reach_px, u + reach_px, v + reach_px), CANOPY_CROP_REACH * g.canopy_axes_px[0])
    centre = centre_of_symmetry(canopy, u, v, lambda a, b: geometry(a, b).canopy_grid_px, reach_px=reach_px, step_px=step_px)
    return centre if centre.fit.score >= min_score else None


def find_canopies(
    image: NDArray[np.uint8],
    region: tuple[int, int, int, int],
    geometry: Callable,
    vent_px: float,
    noise: FilmNoise,
    max_canopies: int,
    exclude: list[tuple[float, float]] = (),
    peaks: int | None = None,
) -> list[CanopyCentre]:
    """Canopies in a region of a frame, best first: where edges vote for a centre, refined to the
    centre of symmetry and scored there (:class:`CanopyFit`).

    Parameters
    ----------
    image : ndarray, shape (height, width, 3) or (height, width), uint8
    region : (x0, y0, x1, y1)
        Pixels where a vent may be (clipped to the frame).
    geometry : callable (u, v) -> VentGeometry
        The vent's predicted geometry at a pixel (:func:`~drogue.tracking.vent.geometry.vent_geometry`).
    vent_px : float
        Apparent vent diameter, pixels.
    noise : FilmNoise
    max_canopies : int
        How many canopies may be there.
    exclude : list of (u, v)
        Vents known elsewhere (tracked): a centre within half a canopy diameter of one is
        that canopy, and does not hide another one near it; a vote peak closer than that less the refinement's
        reach is not refined.
    peaks : int or None
        Vote peaks refined from each of the two vote maps, strongest first (None: ``max_canopies`` + 4,
        what finding the drogues by themselves needs: a riser or the capsule's rim can outvote one).

    Returns
    -------
    list of CanopyCentre
        Scoring at least :data:`CANOPY_MIN_SCORE` with :data:`IN_VIEW_TO_FIND` of the canopy in
        the frame, best first, each at least 0.7 of a canopy
        diameter from every better one (two vents that close would put each canopy over the
        other's vent).
    """
    h, w = image.shape[:2]
    x0, y0, x1, y1 = max(0, int(region[0])), max(0, int(region[1])), min(w, int(region[2])), min(h, int(region[3]))
    if x1 - x0 < 32 or y1 - y0 < 32:
        return []

    def size_at(u: float, v: float) -> float:
        major, minor = geometry(u, v).canopy_axes_px
        return math.sqrt(major * minor)

    # the canopy's size over the region (off the axis the projection stretches it, to twice at the corners)
    sizes = [size_at(x, y) for x in np.linspace(x0, x1 - 1, 5) for y in np.linspace(y0, y1 - 1, 5)]
    # votes on a copy at which the smallest canopy image in the region is 24 px or more across
    scale = int(max(1, min(16, min(sizes) / 24)))
    reach = max(6.0, 3 * scale + vent_px / 2)  # the votes' peak lies within a few map pixels and half a vent of the vent
    near_excluded = lambda u, v, margin=0.0: any(math.hypot(u - a, v - b) <= size_at(a, b) / 2 - margin for a, b in exclude)  # noqa: E731
    radii = (min(sizes) / 2 / scale, max(sizes) / 2 / scale)
    # a peak that close to a known vent that even its refinement's reach leaves it on that canopy is not refined
    peaks = [
        p
        for p in vote_peaks(image, (x0, y0, x1, y1), radii, scale, vent_px, max_canopies + 4 if peaks is None else peaks, noise)
        if not near_excluded(*p, margin=reach)
    ]
    if not peaks:
        return []
    axes = max(max(geometry(x, y).canopy_axes_px) for x in (x0, x1 - 1) for y in (y0, y1 - 1))
    canopy = canopy_crop(image, noise, (x0, y0, x1, y1), CANOPY_CROP_REACH * axes)
    found: list[CanopyCentre] = []
    for pu, pv in peaks:
        centre = centre_of_symmetry(canopy, pu, pv, lambda u, v: geometry(u, v).canopy_grid_px, reach_px=reach)
        if (
            centre.fit.score >= CANOPY_MIN_SCORE
            and centre.fit.in_view >= IN_VIEW_TO_FIND
            and x0 <= centre.u_px < x1
            and y0 <= centre.v_px < y1
            and not near_excluded(centre.u_px, centre.v_px)
        ):
            found.append(centre)
    return _apart(found, size_at)[:max_canopies]


def _apart(found: list[CanopyCentre], size_at: Callable[[float, float], float]) -> list[CanopyCentre]:
    """The centres best first, each at least 0.7 of a canopy's size (``size_at(u, v)``, pixels) from every better one."""
    kept: list[CanopyCentre] = []
    for centre in sorted(found, key=lambda c: -c.fit.score):
        if all(math.hypot(centre.u_px - k.u_px, centre.v_px - k.v_px) > 0.7 * size_at(k.u_px, k.v_px) for k in kept):
            kept.append(centre)
    return kept

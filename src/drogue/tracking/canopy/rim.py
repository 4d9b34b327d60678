"""A canopy's rim on one frame: searched along rays from its vent and fitted as an ellipse in the tangent plane of
the vent's line of sight (what :mod:`drogue.tracking.canopy.state` reads the canopy's state from).

To read the rim without the lens's stretch, every edge point's ray is turned so that the vent's ray is the optical
axis, and put on the plane at unit distance along it (:class:`VentView`). Per canopy and frame (:func:`fit_rim`):

1. Where the rim is expected: on a canopy's first frame (or after a frame it was not measured on) the ellipse most
   rays agree on, from the strongest colour steps along :data:`RIM_RAYS` rays from the vent, from 0.6 to 1.45 of
   the predicted radius (:func:`rim_candidates`, :func:`_ransac`); afterwards the last frame's.
2. :func:`rim_points`: on each ray, the outermost strong colour step within :data:`REFINE_PX` of it, to a fraction
   of a pixel (several canopies in one pass); the points in the tangent plane, an ellipse fitted (OpenCV's direct
   least squares), points more than :data:`OUTLIER_SIGMAS` robust sigmas off it dropped and the fit repeated, or,
   where the points part into rings, the outer ring kept (:func:`_outer_ring`); searched twice after a first fit.
   Rays whose rim would lie outside the frame, or over the other canopy, are not searched.
3. A probe, on a first fit and the frames just after it (:func:`rim_points_beyond`): the strong steps further out,
   to :data:`PROBE_PX`; where they lie on one ellipse, the rim is there (:func:`_further_ring`): a first fit can
   lock on an inner ring, and the search after it moves only :data:`REFINE_PX` a frame.

Arrays in, records out.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from enum import IntEnum

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera, undistort_pixels

#: Rays from the vent along which the rim is looked for.
RIM_RAYS = 72
#: The stretch of each ray searched, as fractions of the canopy's predicted radius along it.
SEARCH_FRACTIONS = (0.6, 1.45)
#: How far beyond where the rim is expected a first fit's search, and the searches for PROBE_FRAMES after it, look
#: for a further ring of steps (px): a first fit can lock on an inner ring, a steady search only moves REFINE_PX.
PROBE_PX = 14.0
#: Parallel lines, a pixel apart, averaged into each ray's profile.
PROFILE_WIDTH = 5
#: Sampling step along a ray, pixels.
STEP_PX = 0.5
#: The windows either side of a point whose mean colours make its step, pixels.
STEP_WINDOW_PX = 4.0
#: An edge weaker than this share of the ray's strongest is not the rim.
EDGE_SHARE = 0.35
#: Candidate rim points kept on each ray for the first fit.
CANDIDATES = 3
#: Ellipses tried for a first fit (:func:`_ransac`), and their random generator's seed. On `harsh` a first fit's
#: outcome still turns on the draws (150, 300 and 600 of them: chute 1's angular diameter 3.0, 0.50 and 0.54 % RMS,
#: a frame's wrong first fit or not); 300 drawn at once cost a tenth of 150 drawn one by one.
RANSAC_ITERATIONS = 300
RANSAC_SEED = 20100506
#: A candidate this close to an ellipse supports it, pixels.
INLIER_PX = 1.0
#: The rim's step is placed by the colour gradient (a derivative of a Gaussian of this sigma, pixels) within
#: LOCATE_REACH_PX of it: the centre of its upper half.
LOCATE_SIGMA_PX = 0.8
LOCATE_REACH_PX = 1.5
#: Next to a fitted rim, the outermost step at least this share of the strongest there is the rim.
RIM_SHARE = 0.5
#: After the first fit, each ray is searched this far either side of the fitted rim, pixels.
REFINE_PX = 7.0
#: Rays used, of those searched, below which a fit is not made.
MIN_POINTS = 16
#: A fit needs rim points spread over at least this much of the ellipse's turn, degrees.
MIN_SPAN_DEG = 200.0
#: Outliers: points further from the fitted ellipse than this many robust sigmas (and than 0.5 px).
OUTLIER_SIGMAS = 3.0
#: Points spread wider than this (3 robust sigmas, pixels) may part into rings (:func:`_outer_ring`): the outer one is
#: kept where its points lie on their ellipse to within half of it.
ENVELOPE_PX = 2.0


class RimStatus(IntEnum):
    """How a canopy's rim was measured on a frame."""

    FITTED = 0  #: the whole rim seen (at least 3/4 of the rays), fitted
    PARTIAL = 1  #: fitted on part of it (out of the frame, or behind the other canopy)
    NONE = 2  #: not measured: the vent was not, or too little of the rim was seen


@dataclass(frozen=True)
class Ellipse:
    """An ellipse on a vent's tangent plane, in the units of the points it was fitted to: tangent units, or those
    times the focal length (pixels at the focal length) inside the fits.

    Attributes
    ----------
    centre : ndarray, shape (2,)
    semi_major, semi_minor : float
        Its semi-axes, ``semi_major >= semi_minor``.
    major_angle : float
        The major axis's angle from the plane's x, radians.
    """

    centre: NDArray[np.float64]
    semi_major: float
    semi_minor: float
    major_angle: float

    def scaled(self, factor: float) -> Ellipse:
        """The same ellipse in units ``factor`` times smaller (its lengths times ``factor``)."""
        return Ellipse(self.centre * factor, self.semi_major * factor, self.semi_minor * factor, self.major_angle)


@dataclass(frozen=True)
class EllipseFit:
    """An ellipse fitted through tangent-plane points with the outliers dropped (:func:`_robust_fit`).

    Attributes
    ----------
    ellipse : Ellipse
        Tangent units.
    kept : ndarray of bool, shape (N,)
        The points the fit kept.
    residual_px : float
        RMS distance of the kept points from the ellipse, pixels at the focal length.
    """

    ellipse: Ellipse
    kept: NDArray[np.bool_]
    residual_px: float


@dataclass(frozen=True)
class _Ring:
    """Rim points on the tangent plane (RIM_RAYS, 2; NaN where none) and their fit."""

    points_t: NDArray[np.float64]
    fit: EllipseFit


@dataclass(frozen=True)
class RimFit:
    """A canopy's rim fitted as an ellipse in the tangent plane of the vent's line of sight.

    Tangent-plane coordinates are tangents of angles from the vent's ray (radians for small ones); ``basis``
    turns camera-frame vectors into the vent frame (rows: its x, y and z = the vent's ray).

    Attributes
    ----------
    basis : ndarray, shape (3, 3)
        Camera frame to vent frame.
    centre_t : (float, float)
        The ellipse's centre, tangent plane (the vent is at 0, 0).
    semi_major_t, semi_minor_t : float
        Its semi-axes, tangent plane.
    minor_direction_t : (float, float)
        Unit vector along its minor axis, tangent plane.
    major_angle : float
        The major axis's angle from the tangent plane's x, radians.
    sigma_axis_t, sigma_centre_t : float
        One-sigma uncertainty of a semi-axis and of the centre (each coordinate), tangent plane.
    residual_px : float
        Robust RMS distance of the rim points from the ellipse, pixels (at the focal length).
    points : int
        Rim points the fit kept.
    seen : float
        Share of the :data:`RIM_RAYS` rays on which the rim could be looked for (in the frame, not covered).
    """

    basis: NDArray[np.float64]
    centre_t: tuple[float, float]
    semi_major_t: float
    semi_minor_t: float
    minor_direction_t: tuple[float, float]
    major_angle: float
    sigma_axis_t: float
    sigma_centre_t: float
    residual_px: float
    points: int
    seen: float

    @property
    def status(self) -> RimStatus:
        return RimStatus.FITTED if self.seen >= 0.75 else RimStatus.PARTIAL

    @property
    def ellipse(self) -> Ellipse:
        """The rim's ellipse, tangent units."""
        return Ellipse(np.asarray(self.centre_t), self.semi_major_t, self.semi_minor_t, self.major_angle)


def _profiles(image: NDArray[np.uint8], u: float, v: float, directions: NDArray[np.float64], radii: NDArray[np.float64]) -> NDArray[np.float32]:
    """Colour profiles along rays: (rays, samples, channels), bilinear, each the mean of :data:`PROFILE_WIDTH` parallel
    lines a pixel apart (across the ray: the grain averaged, the rim, nearly square to the ray, kept sharp)."""
    across = np.column_stack([-directions[:, 1], directions[:, 0]])
    offsets = (np.arange(PROFILE_WIDTH) - (PROFILE_WIDTH - 1) / 2)[:, None, None]
    # the parallel lines' maps stacked, one remap for them all
    u, v = np.reshape(u, (1, -1, 1)), np.reshape(v, (1, -1, 1))  # one vent, or one per ray
    map_x = (u + directions[None, :, None, 0] * radii + offsets * across[None, :, None, 0]).astype(np.float32)
    map_y = (v + directions[None, :, None, 1] * radii + offsets * across[None, :, None, 1]).astype(np.float32)
    shape = map_x.shape
    samples = cv2.remap(image, map_x.reshape(-1, shape[-1]), map_y.reshape(-1, shape[-1]), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    samples = samples.reshape(shape + (-1,))
    return samples.sum(axis=0, dtype=np.float32) / PROFILE_WIDTH


def _edge_strength(profiles: NDArray[np.float32]) -> NDArray[np.float32]:
    """Per ray and sample, how strongly the colour steps there: the difference of the mean colours over
    :data:`STEP_WINDOW_PX` inside and outside it (its magnitude over the channels), levels. A step edge (the canopy
    against the sky) gives its whole contrast; a thin line across the ray (a suspension line) only its width's
    share of the window. Zero within a window of either end."""
    if profiles.ndim == 2:
        profiles = profiles[..., None]
    w = int(round(STEP_WINDOW_PX / STEP_PX))
    n = profiles.shape[1]
    step = np.zeros(profiles.shape[:2], np.float32)
    if n > 2 * w:
        difference = _step_matrix(n) @ profiles  # (rays, n - 2w, channels): inside less outside, at samples w..n-w-1
        step[:, w : n - w] = np.sqrt(np.sum(difference * difference, axis=-1))
    return step


@functools.cache
def _step_matrix(n: int) -> NDArray[np.float32]:
    """(n - 2w, n): row k gives sample ``k + w``'s step, the mean of the w samples before it (inside) less the mean
    of the w after it (outside), w = :data:`STEP_WINDOW_PX` in samples."""
    w = int(round(STEP_WINDOW_PX / STEP_PX))
    matrix = np.zeros((n - 2 * w, n), np.float32)
    for k in range(n - 2 * w):
        matrix[k, k : k + w] = 1.0 / w
        matrix[k, k + w + 1 : k + 2 * w + 1] = -1.0 / w
    return matrix


def _sub_sample_peak(strength: NDArray[np.float32], i: int, j: int) -> float:
    """The peak of ``strength[i]`` near sample ``j`` to a fraction of a sample (a parabola through three)."""
    if j <= 0 or j >= strength.shape[1] - 1:
        return float(j)
    a, b, c = float(strength[i, j - 1]), float(strength[i, j]), float(strength[i, j + 1])
    den = a - 2 * b + c
    return j + (0.5 * (a - c) / den if den < 0 else 0.0)


def _ray_directions() -> NDArray[np.float64]:
    """The :data:`RIM_RAYS` rays' unit directions in the image (RIM_RAYS, 2), evenly spaced from +u (read-only)."""
    return _DIRECTIONS


_DIRECTIONS = np.column_stack([np.cos(2 * np.pi * np.arange(RIM_RAYS) / RIM_RAYS), np.sin(2 * np.pi * np.arange(RIM_RAYS) / RIM_RAYS)])
_DIRECTIONS.setflags(write=False)


def _peaks(strength: NDArray[np.float32], window: NDArray[np.bool_]) -> NDArray[np.intp]:
    """The local maxima of one ray's step strength inside ``window`` (sample indices)."""
    idx = np.nonzero(window)[0]
    if idx.size < 3:
        return idx[:0]
    s = strength[idx]
    return idx[1:-1][(s[1:-1] >= s[:-2]) & (s[1:-1] > s[2:])]


def rim_candidates(
    image: NDArray[np.uint8], u: float, v: float, radius_px: NDArray[np.float64], blocked: NDArray[np.bool_] | None = None
) -> NDArray[np.float64]:
    """Where the rim may be on each of :data:`RIM_RAYS` rays from the vent at (u, v): the :data:`CANDIDATES`
    strongest colour steps (at least :data:`EDGE_SHARE` of the ray's strongest) from :data:`SEARCH_FRACTIONS` of
    the predicted radius ``radius_px`` (RIM_RAYS,) on, pixels.

    Returns
    -------
    ndarray, shape (RIM_RAYS, CANDIDATES, 2)
        Film pixels, strongest first; NaN where fewer were found, or on ``blocked`` rays.
    """
    directions = _ray_directions()
    low, high = SEARCH_FRACTIONS[0] * radius_px.min(), SEARCH_FRACTIONS[1] * radius_px.max()
    steps = np.arange(low, high + STEP_PX, STEP_PX)
    strength = _edge_strength(_profiles(image, u, v, directions, steps[None, :]))
    out = np.full((RIM_RAYS, CANDIDATES, 2), np.nan)
    for i in range(RIM_RAYS):
        if blocked is not None and blocked[i]:
            continue
        peaks = _peaks(strength[i], (steps >= SEARCH_FRACTIONS[0] * radius_px[i]) & (steps <= SEARCH_FRACTIONS[1] * radius_px[i]))
        if peaks.size == 0:
            continue
        peaks = peaks[strength[i, peaks] >= EDGE_SHARE * strength[i, peaks].max()]
        for k, j in enumerate(peaks[np.argsort(strength[i, peaks])[::-1]][:CANDIDATES]):
            r = low + _sub_sample_peak(strength, i, int(j)) * STEP_PX
            out[i, k] = (u + directions[i, 0] * r, v + directions[i, 1] * r)
    return out


def rim_points(
    image: NDArray[np.uint8],
    u: float | NDArray[np.float64],
    v: float | NDArray[np.float64],
    near_px: NDArray[np.float64],
    blocked: NDArray[np.bool_] | None = None,
) -> NDArray[np.float64]:
    """The rim's point on each of :data:`RIM_RAYS` rays from the vent at (u, v): the outermost colour step within
    :data:`REFINE_PX` of ``near_px`` (RIM_RAYS,), where the rim is expected along each ray, pixels, of those at least
    :data:`RIM_SHARE` of the strongest there. Several vents at once: ``u``, ``v`` (C,), ``near_px`` and ``blocked``
    (C, RIM_RAYS) (one pass over them all: the per-call cost is most of a canopy's).

    Returns
    -------
    ndarray, shape (RIM_RAYS, 2) or (C, RIM_RAYS, 2)
        Film pixels; NaN where no step was found, or on ``blocked`` rays.
    """
    return _rim_steps(image, u, v, near_px, blocked, 0.0)[0]


def rim_points_beyond(
    image: NDArray[np.uint8],
    u: float | NDArray[np.float64],
    v: float | NDArray[np.float64],
    near_px: NDArray[np.float64],
    blocked: NDArray[np.bool_] | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """:func:`rim_points`, and on each ray where it found one the outermost step as strong further out, up to
    :data:`PROBE_PX` from ``near_px`` (NaN where none): where the search locked on an inner ring (a ribbon's edge,
    the canopy's own edge pale against the sky), the rim lies there. Shapes as :func:`rim_points`'s, twice."""
    return _rim_steps(image, u, v, near_px, blocked, PROBE_PX)


def _rim_steps(
    image: NDArray[np.uint8],
    u: float | NDArray[np.float64],
    v: float | NDArray[np.float64],
    near_px: NDArray[np.float64],
    blocked: NDArray[np.bool_] | None,
    beyond_px: float,
):
    """:func:`rim_points` and, with ``beyond_px`` past :data:`REFINE_PX`, :func:`rim_points_beyond`'s further steps
    (else None in their place)."""
    several = np.ndim(u) > 0
    vents = np.size(u)
    directions = np.tile(_ray_directions(), (vents, 1)) if several else _ray_directions()
    us = np.repeat(np.asarray(u, dtype=np.float64), RIM_RAYS) if several else u
    vs = np.repeat(np.asarray(v, dtype=np.float64), RIM_RAYS) if several else v
    near_px = np.reshape(near_px, -1)
    reach = REFINE_PX + STEP_WINDOW_PX + STEP_PX
    offsets = np.arange(-reach, max(REFINE_PX, beyond_px) + STEP_WINDOW_PX + STEP_PX + STEP_PX / 2, STEP_PX)
    near = np.where(np.isfinite(near_px), near_px, reach + 1.0)
    profiles = _profiles(image, us, vs, directions, np.maximum(near[:, None] + offsets[None, :], 0.0))
    strength = _edge_strength(profiles)
    inner = np.abs(offsets) <= REFINE_PX
    local = np.zeros(strength.shape, bool)
    local[:, 1:-1] = (strength[:, 1:-1] >= strength[:, :-2]) & (strength[:, 1:-1] > strength[:, 2:])
    score = np.where(local & inner[None, :], strength, -1.0)
    # the outermost strong step: the canopy's edge against the sky, not a band's inner edge (a skirt band
    # darker than the fabric steps twice, and more strongly on its inside against white gores)
    threshold = RIM_SHARE * score.max(axis=1, keepdims=True)
    strong = score >= threshold
    j = strong.shape[1] - 1 - np.argmax(strong[:, ::-1], axis=1)
    rows = np.arange(len(near))
    found = score[rows, j] > 0
    if blocked is not None:
        found &= ~np.reshape(blocked, -1)
    found &= np.isfinite(near_px)
    points = _located(profiles, offsets, j, near, us, vs, directions, found)
    shape = (vents, RIM_RAYS, 2) if several else (RIM_RAYS, 2)
    if beyond_px <= REFINE_PX:
        return points.reshape(shape), None
    # beyond the window: as strong a step further out, on a ray whose window found one
    outside = (offsets > REFINE_PX) & (offsets <= beyond_px)
    score_out = np.where(local & outside[None, :], strength, -1.0)
    strong_out = (score_out >= threshold) & (score_out > 0)
    j_out = strong_out.shape[1] - 1 - np.argmax(strong_out[:, ::-1], axis=1)
    found_out = found & strong_out[rows, j_out]
    further = _located(profiles, offsets, j_out, near, us, vs, directions, found_out)
    return points.reshape(shape), further.reshape(shape)


def _located(profiles, offsets, j, near, us, vs, directions, found) -> NDArray[np.float64]:
    """The steps at samples ``j`` (one a ray) placed by the colour gradient next to them: film pixels (rays, 2), NaN
    where not ``found``."""
    # placed by the colour gradient next to it (a derivative of a Gaussian of LOCATE_SIGMA_PX): the step's windows,
    # wider than a skirt band, would pull it towards the band's other edge by a few tenths of a pixel
    span = int(round(LOCATE_REACH_PX / STEP_PX))
    first = np.minimum(np.maximum(j - span, 1), profiles.shape[1] - 2 - 2 * span)
    columns = first[:, None] + np.arange(2 * span + 1)[None, :]
    # the centre of the gradient's upper half there: the edge of a sharp step, the middle of one smeared by the motion
    window = _gradient_at(profiles, first, 2 * span + 1)
    weight = np.maximum(window - 0.5 * window.max(axis=1, keepdims=True), 0.0)
    centre = np.sum(weight * offsets[columns], axis=1) / np.maximum(weight.sum(axis=1), 1e-9)
    r = near + centre
    points = np.column_stack([us + directions[:, 0] * r, vs + directions[:, 1] * r])
    points[~found] = np.nan
    return points


def _gradient_kernel() -> NDArray[np.float64]:
    """The derivative-of-a-Gaussian weights (sigma :data:`LOCATE_SIGMA_PX`, in samples) scipy's
    ``gaussian_filter1d(order=1)`` correlates with, centre at ``len // 2``."""
    sigma = LOCATE_SIGMA_PX / STEP_PX
    radius = int(4.0 * sigma + 0.5)
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    phi = np.exp(-0.5 * x * x / sigma**2)
    phi /= phi.sum()
    return (-x / sigma**2 * phi)[::-1].copy()  # correlation weights (the convolution kernel reversed)


_GRADIENT_KERNEL = _gradient_kernel()


def _gradient_at(profiles: NDArray[np.float32], first: NDArray[np.intp], count: int) -> NDArray[np.float64]:
    """The colour gradient's magnitude along each ray at ``count`` consecutive samples from ``first`` (rays,): the
    profiles (rays, samples, channels) correlated with :data:`_GRADIENT_KERNEL`, the ends repeated (as scipy's
    ``gaussian_filter1d(mode="nearest")``), there only: (rays, count)."""
    radius = _GRADIENT_KERNEL.size // 2
    taps = np.clip(first[:, None] + np.arange(-radius, count + radius), 0, profiles.shape[1] - 1)
    segment = profiles[np.arange(profiles.shape[0])[:, None], taps].astype(np.float64)  # (rays, count + 2 radius, channels)
    gradient = _gradient_matrix(count) @ segment  # (rays, count, channels)
    return np.sqrt(np.sum(gradient * gradient, axis=-1))


@functools.cache
def _gradient_matrix(count: int) -> NDArray[np.float64]:
    """(count, count + 2 radius): row k correlates :data:`_GRADIENT_KERNEL` with the segment's samples k..k + 2 radius."""
    size = _GRADIENT_KERNEL.size
    matrix = np.zeros((count, count + size - 1))
    for k in range(count):
        matrix[k, k : k + size] = _GRADIENT_KERNEL
    return matrix


def _ransac(candidates_t: NDArray[np.float64], radius: float) -> Ellipse | None:
    """The ellipse most rays agree on, from candidates (RIM_RAYS, CANDIDATES, 2) in tangent units times the focal
    length: :data:`RANSAC_ITERATIONS` ellipses through 5 candidates of 5 rays (seeded: the same frame gives the
    same answer), each scored by the rays with a candidate within :data:`INLIER_PX` of it. Ellipses whose
    semi-major axis is not within :data:`SEARCH_FRACTIONS` of ``radius``, or flatter than 1:3, are not taken.
    Every draw is made at once, and every ellipse scored at once."""
    finite = np.isfinite(candidates_t[..., 0])
    counts = finite.sum(axis=1)
    rays = np.nonzero(counts)[0]
    if rays.size < MIN_POINTS:
        return None
    rng = np.random.default_rng(RANSAC_SEED)
    # each draw's 5 rays (distinct: the 5 smallest of a random key per ray), and one of each ray's candidates
    chosen = rays[np.argpartition(rng.random((RANSAC_ITERATIONS, rays.size)), 5, axis=1)[:, :5]]
    first_finite = np.argsort(~finite, axis=1, kind="stable")  # each ray's candidates, the found ones first
    picked = first_finite[chosen, (rng.random(chosen.shape) * counts[chosen]).astype(np.intp)]
    fits = [_ellipse(sample) for sample in candidates_t[chosen, picked]]
    fits = [f for f in fits if f is not None and SEARCH_FRACTIONS[0] * radius <= f.semi_major <= SEARCH_FRACTIONS[1] * radius]
    fits = [f for f in fits if f.semi_minor >= f.semi_major / 3]
    if not fits:
        return None
    near = np.abs(_distances_many(candidates_t[finite], fits)) <= INLIER_PX  # (fits, candidates)
    starts = np.searchsorted(np.nonzero(finite)[0], rays)  # each ray's first candidate (they are in ray order)
    scores = np.logical_or.reduceat(near, starts, axis=1).sum(axis=1)  # the rays that support each fit
    best = int(np.argmax(scores))
    return fits[best] if scores[best] >= MIN_POINTS else None


def vent_basis(ray: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rows x, y, z of the vent frame: z the vent's ray (unit), x as near the camera's x as it can be."""
    z0, z1, z2 = (float(c) for c in ray)
    n = math.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
    z0, z1, z2 = z0 / n, z1 / n, z2 / n
    x0, x1, x2 = 1.0 - z0 * z0, -z0 * z1, -z0 * z2
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    x0, x1, x2 = x0 / n, x1 / n, x2 / n
    return np.array([[x0, x1, x2], [z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0], [z0, z1, z2]])


def _tangent(camera: Camera, basis: NDArray[np.float64], uv: NDArray[np.float64]) -> NDArray[np.float64]:
    """Film pixels (N, 2) on the vent's tangent plane (N, 2)."""
    xy = undistort_pixels(camera, uv)
    rays = np.column_stack([xy, np.ones(len(xy))]) @ basis.T
    return rays[:, :2] / rays[:, 2:3]


def _ellipse(points: NDArray[np.float64]) -> Ellipse | None:
    """cv2.fitEllipseDirect on points (N, 2), in their units; None where it fits none."""
    try:
        (cx, cy), (w, h), angle = cv2.fitEllipseDirect(points.astype(np.float32).reshape(-1, 1, 2))
    except cv2.error:
        return None
    if not (np.isfinite(w) and np.isfinite(h)) or w <= 0 or h <= 0:
        return None
    theta = math.radians(angle)
    if w >= h:
        return Ellipse(np.array([cx, cy]), w / 2, h / 2, theta)
    return Ellipse(np.array([cx, cy]), h / 2, w / 2, theta + math.pi / 2)


def _distances(points: NDArray[np.float64], ellipse: Ellipse) -> NDArray[np.float64]:
    """Signed distance of points (N, 2) from the ellipse along their ray from its centre (outside positive), in the
    points' units (the ellipse's)."""
    return _distances_many(points, [ellipse])[0]


def _distances_many(points: NDArray[np.float64], ellipses: list[Ellipse]) -> NDArray[np.float64]:
    """:func:`_distances` of points (N, 2) from each of several ellipses at once: (len(ellipses), N)."""
    centre = np.array([e.centre for e in ellipses])[:, None, :]  # (E, 1, 2)
    c = np.array([math.cos(e.major_angle) for e in ellipses])[:, None]
    s = np.array([math.sin(e.major_angle) for e in ellipses])[:, None]
    a, b = np.array([e.semi_major for e in ellipses])[:, None], np.array([e.semi_minor for e in ellipses])[:, None]
    d = points[None, :, :] - centre
    x, y = d[..., 0] * c + d[..., 1] * s, -d[..., 0] * s + d[..., 1] * c
    rho = np.hypot(x, y)
    # the ellipse crosses the point's ray at rho / sqrt((x/a)^2 + (y/b)^2)
    return rho * (1.0 - 1.0 / np.sqrt(np.maximum((x / a) ** 2 + (y / b) ** 2, 1e-24)))


def _robust_fit(points_t: NDArray[np.float64], scale: float) -> EllipseFit | None:
    """An ellipse through tangent-plane points (N, 2; NaN where none), outliers dropped, or None (``scale``: the focal
    length, pixels, in whose units the fit's numbers are taken)."""
    finite = np.isfinite(points_t[:, 0])
    scaled = points_t[finite] * scale
    kept = finite.copy()
    fit = None
    for _ in range(4):
        if kept.sum() < MIN_POINTS:
            return None
        fit = _ellipse(scaled[kept[finite]])
        if fit is None:
            return None
        d = np.full(points_t.shape[0], np.inf)
        d[finite] = _distances(scaled, fit)
        spread = 1.4826 * _median(np.abs(d[kept]))
        ring = _outer_ring(scaled, finite, kept, d) if OUTLIER_SIGMAS * spread > ENVELOPE_PX else None
        # points parted into rings: the outer one kept (a search can only err inward); else the outliers dropped
        inliers = ring if ring is not None else np.abs(d) <= max(OUTLIER_SIGMAS * spread, 0.5)
        if np.array_equal(inliers, kept):
            break
        kept = inliers
    residual = float(np.sqrt(np.mean(d[kept] ** 2)))
    return EllipseFit(fit.scaled(1.0 / scale), kept, residual)


def _outer_ring(scaled: NDArray[np.float64], finite: NDArray[np.bool_], kept: NDArray[np.bool_], d: NDArray[np.float64]):
    """Whether points spread wide about their ellipse are two rings, not noise: an inner edge taken on the rays where
    the canopy's edge is not on the film (a pale skirt band on a pale sky) puts those rays' points inside the rim, the
    others on it. The points within :data:`ENVELOPE_PX` of the upper quartile of the residuals are fitted again, a few
    times (the fit moves out onto the outer ring); if they then lie on their ellipse to within ``ENVELOPE_PX`` / 2
    (3 robust sigmas) they are the rim; grain leaves them as spread as before. Returns the points kept, or None."""
    band = kept
    for i in range(4):
        top = float(np.percentile(d[band], 75))
        moved = kept & (np.abs(d - top) <= ENVELOPE_PX)
        if i > 0 and np.array_equal(moved, band):  # the same points: the same fit again
            break
        band = moved
        if band.sum() < MIN_POINTS:
            return None
        fit = _ellipse(scaled[band[finite]])
        if fit is None:
            return None
        d = np.full(d.shape, np.inf)
        d[finite] = _distances(scaled, fit)
    on = band & (np.abs(d) <= ENVELOPE_PX)
    if on.sum() < MIN_POINTS or OUTLIER_SIGMAS * 1.4826 * _median(np.abs(d[on])) > ENVELOPE_PX / 2:
        return None
    return on


def _fitted(camera: Camera, basis: NDArray[np.float64], points_px: NDArray[np.float64], scale: float) -> _Ring | None:
    """Film-pixel rim points (RIM_RAYS, 2; NaN where none) on the tangent plane, and their :func:`_robust_fit`; None
    where fewer than :data:`MIN_POINTS` were found or no ellipse fits them."""
    valid = np.isfinite(points_px[:, 0])
    if valid.sum() < MIN_POINTS:
        return None
    points_t = np.full((RIM_RAYS, 2), np.nan)
    points_t[valid] = _tangent(camera, basis, points_px[valid])
    fit = _robust_fit(points_t, scale)
    return None if fit is None else _Ring(points_t, fit)


def _further_ring(
    camera: Camera, basis: NDArray[np.float64], points_t: NDArray[np.float64], further: NDArray[np.float64], scale: float
) -> _Ring | None:
    """Where the strong steps beyond the searched window (``further``, film pixels (RIM_RAYS, 2), NaN where none) lie
    on one ellipse, within :data:`ENVELOPE_PX` / 2 (3 robust sigmas) on :data:`MIN_POINTS` rays or more, the rim is
    further out than searched: those points in place of the window's (``points_t``, tangent plane (RIM_RAYS, 2)),
    fitted again (:func:`_robust_fit`: the window's points left inside are an inner ring). Returns the points and
    the fit, or None where there is no such ring."""
    found = _fitted(camera, basis, further, scale)
    if found is None:
        return None
    further_t, on = found.points_t, found.fit.kept
    d = _distances(further_t[on], found.fit.ellipse) * scale
    if on.sum() < MIN_POINTS or OUTLIER_SIGMAS * 1.4826 * _median(np.abs(d)) > ENVELOPE_PX / 2:
        return None
    merged = points_t.copy()
    merged[on] = further_t[on]
    fit = _robust_fit(merged, scale)
    return None if fit is None else _Ring(merged, fit)


def _median(values: NDArray[np.float64]) -> float:
    """``np.median`` of a 1-D array, by partition (a tenth of its cost on a few dozen values)."""
    n = values.size
    half = n // 2
    if n % 2:
        return float(np.partition(values, half)[half])
    low, high = np.partition(values, (half - 1, half))[half - 1 : half + 1]
    return float(0.5 * (low + high))


def _span_deg(points_t: NDArray[np.float64], centre: NDArray[np.float64]) -> float:
    """How much of the turn about ``centre`` the points cover, degrees (360 less the widest gap)."""
    angles = np.sort(np.degrees(np.arctan2(points_t[:, 1] - centre[1], points_t[:, 0] - centre[0])))
    if angles.size < 2:
        return 0.0
    gaps = np.diff(np.concatenate([angles, angles[:1] + 360]))
    return 360.0 - float(gaps.max())


def _first_guess(image: NDArray[np.uint8], search: RimSearch) -> Ellipse | None:
    """Where a rim not fitted on the frame before is: the ellipse most rays' candidate steps agree on (tangent
    units), or None."""
    camera, view = search.view.camera, search.view
    scale = camera.fx_px
    candidates = rim_candidates(image, view.u, view.v, search.expected_px, search.blocked)
    finite = np.isfinite(candidates[..., 0])
    candidates_t = np.full(candidates.shape, np.nan)
    candidates_t[finite] = _tangent(camera, view.basis, candidates[finite]) * scale
    guess = _ransac(candidates_t, search.radius_t * scale)
    return None if guess is None else guess.scaled(1.0 / scale)


def fit_rim(image: NDArray[np.uint8], search: RimSearch, probe: bool = False) -> RimFit | None:
    """The canopy's rim around the vent, fitted as an ellipse in the vent's tangent plane.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        The film's frame (its own, distorted pixels: the points are undistorted by the camera model).
    search : RimSearch
        Where the vent is seen, the canopy's predicted size, the rays not searched, and the rim on the frame just
        before, if any (then the rim is searched next to its shape, else from scratch).
    probe : bool
        Each search also looks for a further ring up to :data:`PROBE_PX` out (:func:`rim_points_beyond`); the fit
        moves out to it where it lies on one ellipse.

    Returns
    -------
    RimFit or None
        None where fewer than :data:`MIN_POINTS` rim points, or points spanning less than
        :data:`MIN_SPAN_DEG` of the turn, were found.
    """
    searched = np.ones(RIM_RAYS, bool) if search.blocked is None else ~search.blocked
    if searched.sum() < MIN_POINTS:
        return None
    view, camera, previous = search.view, search.view.camera, search.previous
    scale = camera.fx_px  # tangent units as pixels at the focal length, for the fit's numbers
    hypothesis = _first_guess(image, search) if previous is None else previous.ellipse
    if hypothesis is None:
        return None
    ring = None
    for i in range(2 if previous is None else 1):  # search next to the hypothesis and fit (after a first fit: twice)
        steady = i == 0 and previous is not None  # next to the rim before: where the search expects it
        if steady and search.points_px is not None:
            points, further = search.points_px, search.further_px
        else:
            near = search.expected_px if steady else view.ray_radii(hypothesis)
            points, further = _rim_steps(image, view.u, view.v, near, search.blocked, PROBE_PX if probe else 0.0)
        ring = _fitted(camera, view.basis, points, scale)
        if ring is None:
            return None
        if further is not None:
            ring = _further_ring(camera, view.basis, ring.points_t, further, scale) or ring
        hypothesis = ring.fit.ellipse
    return _rim_fit(ring, view, searched, scale)


def _rim_fit(ring: _Ring, view: VentView, searched: NDArray[np.bool_], scale: float) -> RimFit | None:
    """The :class:`RimFit` of a fitted ring, or None where its points span less than :data:`MIN_SPAN_DEG`."""
    fit, ellipse = ring.fit, ring.fit.ellipse
    if _span_deg(ring.points_t[fit.kept], ellipse.centre) < MIN_SPAN_DEG:
        return None
    n = int(fit.kept.sum())
    sigma = fit.residual_px / scale
    theta = ellipse.major_angle
    return RimFit(
        basis=view.basis,
        centre_t=(float(ellipse.centre[0]), float(ellipse.centre[1])),
        semi_major_t=float(ellipse.semi_major),
        semi_minor_t=float(ellipse.semi_minor),
        minor_direction_t=(-math.sin(theta), math.cos(theta)),
        major_angle=float(theta),
        sigma_axis_t=sigma * math.sqrt(2 / n),
        sigma_centre_t=sigma * math.sqrt(2 / n),
        residual_px=fit.residual_px,
        points=n,
        seen=float(searched.mean()),
    )


@dataclass(frozen=True)
class VentView:
    """A vent's line of sight on one frame: its tangent plane, and where the rays searched from the vent lie on it.

    Attributes
    ----------
    u, v : float
        The vent, film pixels.
    basis : ndarray, shape (3, 3)
        Camera frame to vent frame (:func:`vent_basis`).
    directions_t : ndarray, shape (RIM_RAYS, 2)
        Each film-pixel ray from the vent as a unit direction on the tangent plane: through where the ray's point
        at ``reach_px`` is seen (the lens bends a ray a little; over a canopy's radius, by a fraction of a pixel).
    """

    camera: Camera
    u: float
    v: float
    basis: NDArray[np.float64]
    directions_t: NDArray[np.float64]

    @classmethod
    def at(cls, camera: Camera, u: float, v: float, reach_px: float = 60.0) -> VentView:
        uv = np.vstack([[u, v], np.array([u, v]) + reach_px * _ray_directions()])
        xy = undistort_pixels(camera, uv)
        basis = vent_basis(np.array([xy[0, 0], xy[0, 1], 1.0]))
        rays = np.column_stack([xy[1:], np.ones(len(xy) - 1)]) @ basis.T
        ends = rays[:, :2] / rays[:, 2:3]
        return cls(camera, u, v, basis, ends / np.linalg.norm(ends, axis=1, keepdims=True))

    @property
    def ray_c(self) -> NDArray[np.float64]:
        """The vent's line of sight, a unit vector in the camera frame."""
        return self.basis[2]

    def ray_radii(self, ellipse: Ellipse) -> NDArray[np.float64]:
        """Where a tangent-plane ellipse (tangent units) crosses each of the :data:`RIM_RAYS` rays from the vent:
        its distance along each, film pixels (NaN where a ray misses it)."""
        w = self.directions_t
        c, s = math.cos(ellipse.major_angle), math.sin(ellipse.major_angle)
        turn = np.array([[c, s], [-s, c]])
        m = turn.T @ np.diag([1 / ellipse.semi_major**2, 1 / ellipse.semi_minor**2]) @ turn
        centre = np.asarray(ellipse.centre, dtype=np.float64)
        # |k w - centre|_M = 1 for the ray's k > 0
        wmw = np.einsum("ij,jk,ik->i", w, m, w)
        wmc = w @ (m @ centre)
        with np.errstate(invalid="ignore"):
            k = (wmc + np.sqrt(wmc**2 - wmw * (float(centre @ m @ centre) - 1))) / wmw
        seen = _from_tangent(self.camera, self.basis, k[:, None] * w)
        return np.hypot(seen[:, 0] - self.u, seen[:, 1] - self.v)


def _from_tangent(camera: Camera, basis: NDArray[np.float64], points_t: NDArray[np.float64]) -> NDArray[np.float64]:
    """Tangent-plane points (N, 2) back to film pixels (N, 2) (NaN for NaN points; all lie in front of the camera)."""
    rays = np.column_stack([points_t, np.ones(len(points_t))]) @ basis
    out = np.full((len(points_t), 2), np.nan)
    finite = np.isfinite(rays).all(axis=1)
    if finite.any():
        projected, _ = cv2.projectPoints(rays[finite].reshape(-1, 1, 3), _NO_ROTATION, _NO_ROTATION, camera.K, camera.D)
        out[finite] = projected.reshape(-1, 2)
    return out


_NO_ROTATION = np.zeros(3)


@dataclass
class RimSearch:
    """One canopy's rim looked for on one frame: what :func:`fit_rim` reads, made once per canopy and frame.

    Attributes
    ----------
    view : VentView
        Where the vent is seen.
    radius_t : float
        The canopy's predicted angular radius, ``R / r`` (radians): a first fit looks for the rim from 0.6 to 1.45
        of where a face-on disk of that size would be seen on each ray.
    blocked : ndarray of bool, shape (RIM_RAYS,), optional
        Rays whose rim is out of the frame or behind another canopy (set once every canopy's search is known).
    previous : RimFit, optional
        The rim on a frame just before: searched next to its shape (about the vent) instead of from scratch.
    points_px, further_px : ndarray, shape (RIM_RAYS, 2), optional
        With ``previous``: the rim points next to it, and their further steps if probed, where a search of several
        canopies at once found them already (:func:`rim_points`, :func:`rim_points_beyond`).
    """

    view: VentView
    radius_t: float
    blocked: NDArray[np.bool_] | None = None
    previous: RimFit | None = None
    points_px: NDArray[np.float64] | None = None
    further_px: NDArray[np.float64] | None = None

    @classmethod
    def at(cls, camera: Camera, u: float, v: float, radius_t: float, previous: RimFit | None = None) -> RimSearch:
        """The search about the vent at film pixel (u, v)."""
        return cls(VentView.at(camera, u, v), radius_t, previous=previous)

    @functools.cached_property
    def expected_px(self) -> NDArray[np.float64]:
        """Where the rim is expected on each ray, film pixels from the vent (RIM_RAYS,): the rim before's crossing,
        else a face-on disk's of the predicted size."""
        if self.previous is not None:
            return self.view.ray_radii(self.previous.ellipse)
        return self.view.ray_radii(Ellipse(np.zeros(2), self.radius_t, self.radius_t, 0.0))

"""The canopy's own state from the film: its rim fitted as an ellipse, and from it the canopy's angular diameter,
its range under a constant inflated diameter, and its axis's tilt from the line of sight.

A canopy of diameter D at range r is seen under the angle ``2 atan(D / 2 r)``; a canopy whose axis leans by theta
from the line of sight is seen as an ellipse whose minor axis is about ``cos(theta)`` of its major. To read both
without the lens's stretch, the rim is fitted in the *tangent plane of the vent's line of sight*: every edge point's
ray is turned so that the vent's ray is the optical axis, and put on the plane at unit distance along it
(:class:`VentView`); the circle the ellipse is the image of then follows exactly (:func:`circle_poses`).

Per canopy and frame (:class:`CanopyMeasurer`, :func:`fit_rim`):

1. Where the rim is expected: on a canopy's first frame (or after a frame it was not measured on) the ellipse most
   rays agree on, from the strongest colour steps along :data:`RIM_RAYS` rays from the vent, from 0.6 to 1.45 of
   the predicted radius (:func:`rim_candidates`, :func:`_ransac`); afterwards the last frame's.
2. :func:`rim_points`: on each ray, the outermost strong colour step within :data:`REFINE_PX` of it, to a fraction
   of a pixel; the points in the tangent plane, an ellipse fitted (OpenCV's direct least squares), points more
   than :data:`OUTLIER_SIGMAS` robust sigmas off it dropped and the fit repeated; searched twice after a first fit.
   Rays whose rim would lie outside the frame, or over the other canopy, are not searched.
3. :func:`canopy_state`: the range, the angular diameter and the tilt with their sigmas, and the axis's two
   readings (an ellipse does not say which way the canopy leans), the one the perspective points to first.

This module is part of the tracking stage's core: arrays in, records out.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from enum import IntEnum
from typing import NamedTuple

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.angles import angles_to_direction
from drogue.camera import Camera, body_to_camera, camera_to_body
from drogue.vehicle import Vehicle

#: Rays from the vent along which the rim is looked for.
RIM_RAYS = 72
#: The stretch of each ray searched, as fractions of the canopy's predicted radius along it.
SEARCH_FRACTIONS = (0.6, 1.45)
#: Parallel lines, a pixel apart, averaged into each ray's profile.
PROFILE_WIDTH = 3
#: Sampling step along a ray, pixels.
STEP_PX = 0.5
#: The windows either side of a point whose mean colours make its step, pixels.
STEP_WINDOW_PX = 4.0
#: An edge weaker than this share of the ray's strongest is not the rim.
EDGE_SHARE = 0.35
#: Candidate rim points kept on each ray for the first fit.
CANDIDATES = 3
#: Ellipses tried for a first fit (:func:`_ransac`), and their random generator's seed.
RANSAC_ITERATIONS = 150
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


class CanopyRow(NamedTuple):
    """One canopy on one frame, as stored (``/canopy/<chute>``); NaN where not measured.

    Angles in degrees, range in metres; ``axis_*`` the axis's direction in the body frame in the vent direction's
    convention (pitch, yaw), ``axis_other_*`` the ellipse's other reading, ``axis_resolved`` whether the
    perspective told them apart.
    """

    angular_diameter_deg: float
    angular_diameter_sigma_deg: float
    range_m: float
    range_sigma_m: float
    tilt_deg: float
    tilt_sigma_deg: float
    axis_pitch_deg: float
    axis_yaw_deg: float
    axis_other_pitch_deg: float
    axis_other_yaw_deg: float
    axis_resolved: bool
    semi_major_px: float
    semi_minor_px: float
    rim_residual_px: float
    rim_seen: float
    status: int

    @classmethod
    def none(cls) -> CanopyRow:
        nan = float("nan")
        return cls(nan, nan, nan, nan, nan, nan, nan, nan, nan, nan, False, nan, nan, nan, 0.0, int(RimStatus.NONE))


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
    several = np.ndim(u) > 0
    vents = np.size(u)
    directions = np.tile(_ray_directions(), (vents, 1)) if several else _ray_directions()
    us = np.repeat(np.asarray(u, dtype=np.float64), RIM_RAYS) if several else u
    vs = np.repeat(np.asarray(v, dtype=np.float64), RIM_RAYS) if several else v
    near_px = np.reshape(near_px, -1)
    reach = REFINE_PX + STEP_WINDOW_PX + STEP_PX
    offsets = np.arange(-reach, reach + STEP_PX / 2, STEP_PX)
    near = np.where(np.isfinite(near_px), near_px, reach + 1.0)
    profiles = _profiles(image, us, vs, directions, np.maximum(near[:, None] + offsets[None, :], 0.0))
    strength = _edge_strength(profiles)
    inner = np.abs(offsets) <= REFINE_PX
    local = np.zeros(strength.shape, bool)
    local[:, 1:-1] = (strength[:, 1:-1] >= strength[:, :-2]) & (strength[:, 1:-1] > strength[:, 2:])
    score = np.where(local & inner[None, :], strength, -1.0)
    # the outermost strong step: the canopy's edge against the sky, not a band's inner edge (a skirt band
    # darker than the fabric steps twice, and more strongly on its inside against white gores)
    strong = score >= RIM_SHARE * score.max(axis=1, keepdims=True)
    j = strong.shape[1] - 1 - np.argmax(strong[:, ::-1], axis=1)
    rows = np.arange(len(near))
    found = score[rows, j] > 0
    if blocked is not None:
        found &= ~np.reshape(blocked, -1)
    found &= np.isfinite(near_px)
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
    return points.reshape(vents, RIM_RAYS, 2) if several else points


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


def _ransac(candidates_t: NDArray[np.float64], radius: float) -> tuple[NDArray[np.float64], float, float, float] | None:
    """The ellipse most rays agree on, from candidates (RIM_RAYS, CANDIDATES, 2) in tangent units times the focal
    length: :data:`RANSAC_ITERATIONS` ellipses through 5 candidates of 5 rays (seeded: the same frame gives the
    same answer), each scored by the rays with a candidate within :data:`INLIER_PX` of it. Ellipses whose
    semi-major axis is not within :data:`SEARCH_FRACTIONS` of ``radius``, or flatter than 1:3, are not taken."""
    finite = np.isfinite(candidates_t[..., 0])
    rays = np.nonzero(finite.any(axis=1))[0]
    if rays.size < MIN_POINTS:
        return None
    flat = candidates_t[finite]
    owner = np.nonzero(finite)[0]
    rng = np.random.default_rng(RANSAC_SEED)
    best, best_score = None, 0
    for _ in range(RANSAC_ITERATIONS):
        chosen = rng.choice(rays, 5, replace=False)
        sample = np.array([candidates_t[i, rng.choice(np.nonzero(finite[i])[0])] for i in chosen])
        fit = _ellipse(sample)
        if fit is None:
            continue
        centre, a, b, theta = fit
        if not (SEARCH_FRACTIONS[0] * radius <= a <= SEARCH_FRACTIONS[1] * radius) or b < a / 3:
            continue
        near = np.abs(_distances(flat, centre, a, b, theta)) <= INLIER_PX
        score = np.unique(owner[near]).size
        if score > best_score:
            best, best_score = fit, score
    return best if best_score >= MIN_POINTS else None


def vent_basis(ray: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rows x, y, z of the vent frame: z the vent's ray (unit), x as near the camera's x as it can be."""
    z0, z1, z2 = (float(c) for c in ray)
    n = math.sqrt(z0 * z0 + z1 * z1 + z2 * z2)
    z0, z1, z2 = z0 / n, z1 / n, z2 / n
    x0, x1, x2 = 1.0 - z0 * z0, -z0 * z1, -z0 * z2
    n = math.sqrt(x0 * x0 + x1 * x1 + x2 * x2)
    x0, x1, x2 = x0 / n, x1 / n, x2 / n
    return np.array([[x0, x1, x2], [z1 * x2 - z2 * x1, z2 * x0 - z0 * x2, z0 * x1 - z1 * x0], [z0, z1, z2]])


#: cv2.undistortPoints iterated to convergence (its default stops after 5 steps): within 1e-6 px of the camera
#: model's own inverse (:func:`drogue.camera.undistort_pixels`) over the PA-1 frame, and several times faster.
_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 40, 1e-9)


def _ray(camera: Camera, u: float, v: float) -> NDArray[np.float64]:
    """The camera-frame ray (3,) through film pixel (u, v), not normalized."""
    xy = cv2.undistortPoints(np.array([[[u, v]]], np.float64), camera.K, camera.D, criteria=_UNDISTORT_CRITERIA).reshape(2)
    return np.array([xy[0], xy[1], 1.0])


def _tangent(camera: Camera, basis: NDArray[np.float64], uv: NDArray[np.float64]) -> NDArray[np.float64]:
    """Film pixels (N, 2) on the vent's tangent plane (N, 2)."""
    xy = cv2.undistortPoints(uv.reshape(-1, 1, 2).astype(np.float64), camera.K, camera.D, criteria=_UNDISTORT_CRITERIA).reshape(-1, 2)
    rays = np.column_stack([xy, np.ones(len(xy))]) @ basis.T
    return rays[:, :2] / rays[:, 2:3]


def _ellipse(points: NDArray[np.float64]) -> tuple[NDArray[np.float64], float, float, float] | None:
    """cv2.fitEllipseDirect on points (N, 2): centre, semi-axes a >= b, and the major axis's angle (radians)."""
    try:
        (cx, cy), (w, h), angle = cv2.fitEllipseDirect(points.astype(np.float32).reshape(-1, 1, 2))
    except cv2.error:
        return None
    if not (np.isfinite(w) and np.isfinite(h)) or w <= 0 or h <= 0:
        return None
    theta = math.radians(angle)
    if w >= h:
        return np.array([cx, cy]), w / 2, h / 2, theta
    return np.array([cx, cy]), h / 2, w / 2, theta + math.pi / 2


def _distances(points: NDArray[np.float64], centre: NDArray[np.float64], a: float, b: float, theta: float) -> NDArray[np.float64]:
    """Signed distance of points from the ellipse along their ray from its centre (outside positive), points' units."""
    d = points - centre
    c, s = math.cos(theta), math.sin(theta)
    x, y = d[:, 0] * c + d[:, 1] * s, -d[:, 0] * s + d[:, 1] * c
    rho = np.hypot(x, y)
    # the ellipse crosses the point's ray at rho / sqrt((x/a)^2 + (y/b)^2)
    return rho * (1.0 - 1.0 / np.sqrt(np.maximum((x / a) ** 2 + (y / b) ** 2, 1e-24)))


def _robust_fit(points_t: NDArray[np.float64], scale: float):
    """An ellipse through tangent-plane points, outliers dropped: (centre, a, b, theta, kept, robust sigma) or None."""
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
        centre, a, b, theta = fit
        d = np.full(points_t.shape[0], np.inf)
        d[finite] = _distances(scaled, centre, a, b, theta)
        spread = 1.4826 * _median(np.abs(d[kept]))
        ring = _outer_ring(scaled, finite, kept, d) if OUTLIER_SIGMAS * spread > ENVELOPE_PX else None
        # points parted into rings: the outer one kept (a search can only err inward); else the outliers dropped
        inliers = ring if ring is not None else np.abs(d) <= max(OUTLIER_SIGMAS * spread, 0.5)
        if np.array_equal(inliers, kept):
            break
        kept = inliers
    centre, a, b, theta = fit
    residual = float(np.sqrt(np.mean(d[kept] ** 2)))
    return centre / scale, a / scale, b / scale, theta, kept, residual


def _outer_ring(scaled: NDArray[np.float64], finite: NDArray[np.bool_], kept: NDArray[np.bool_], d: NDArray[np.float64]):
    """Whether points spread wide about their ellipse are two rings, not noise: an inner edge taken on the rays where
    the canopy's edge is not on the film (a pale skirt band on a pale sky) puts those rays' points inside the rim, the
    others on it. The points within :data:`ENVELOPE_PX` of the upper quartile of the residuals are fitted again, a few
    times (the fit moves out onto the outer ring); if they then lie on their ellipse to within ``ENVELOPE_PX`` / 2
    (3 robust sigmas) they are the rim; grain leaves them as spread as before. Returns the points kept, or None."""
    band = kept
    for _ in range(4):
        top = float(np.percentile(d[band], 75))
        band = kept & (np.abs(d - top) <= ENVELOPE_PX)
        if band.sum() < MIN_POINTS:
            return None
        fit = _ellipse(scaled[band[finite]])
        if fit is None:
            return None
        d = np.full(d.shape, np.inf)
        d[finite] = _distances(scaled, *fit)
    on = band & (np.abs(d) <= ENVELOPE_PX)
    if on.sum() < MIN_POINTS or OUTLIER_SIGMAS * 1.4826 * _median(np.abs(d[on])) > ENVELOPE_PX / 2:
        return None
    return on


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


def _first_guess(image: NDArray[np.uint8], view: VentView, camera: Camera, radius_t: float, blocked: NDArray[np.bool_] | None):
    """Where a rim not fitted on the frame before is: the ellipse most rays' candidate steps agree on (centre, a, b,
    major axis's angle; tangent plane), or None."""
    scale = camera.fx_px
    radius_px = view.ray_radii(np.zeros(2), radius_t, radius_t, 0.0)
    candidates = rim_candidates(image, view.u, view.v, radius_px, blocked)
    finite = np.isfinite(candidates[..., 0])
    candidates_t = np.full(candidates.shape, np.nan)
    candidates_t[finite] = _tangent(camera, view.basis, candidates[finite]) * scale
    guess = _ransac(candidates_t, radius_t * scale)
    if guess is None:
        return None
    centre, a, b, theta = guess
    return centre / scale, a / scale, b / scale, theta


def fit_rim(
    image: NDArray[np.uint8],
    u: float,
    v: float,
    camera: Camera,
    radius_t: float,
    blocked: NDArray[np.bool_] | None = None,
    previous: RimFit | None = None,
    view: VentView | None = None,
    expected_px: NDArray[np.float64] | None = None,
    points_px: NDArray[np.float64] | None = None,
) -> RimFit | None:
    """The canopy's rim around the vent at film pixel (u, v), fitted as an ellipse in the vent's tangent plane.

    Parameters
    ----------
    image : ndarray, shape (H, W, 3), uint8
        The film's frame (its own, distorted pixels: the points are undistorted by the camera model).
    u, v : float
        The vent, film pixels.
    camera : Camera
    radius_t : float
        The canopy's predicted angular radius, ``R / r`` (radians): the rim is looked for from 0.6 to 1.45 of
        where a face-on disk of that size would be seen on each ray.
    blocked : ndarray of bool, shape (RIM_RAYS,), optional
        Rays whose rim is out of the frame or behind another canopy.
    previous : RimFit, optional
        The rim on a frame just before: searched next to its shape (about the vent) instead of from scratch.
    view : VentView, optional
        The vent's :class:`VentView` (made here if not given).
    expected_px : ndarray, shape (RIM_RAYS,), optional
        Where ``previous`` crosses each ray (``view.ray_radii`` of it), if already known.
    points_px : ndarray, shape (RIM_RAYS, 2), optional
        With ``previous``: the rim points next to ``expected_px``, if already found (:func:`rim_points` of several
        canopies at once).

    Returns
    -------
    RimFit or None
        None where fewer than :data:`MIN_POINTS` rim points, or points spanning less than
        :data:`MIN_SPAN_DEG` of the turn, were found.
    """
    searched = np.ones(RIM_RAYS, bool) if blocked is None else ~blocked
    if searched.sum() < MIN_POINTS:
        return None
    view = view or VentView.at(camera, u, v)
    basis = view.basis
    scale = camera.fx_px  # tangent units as pixels at the focal length, for the fit's numbers
    if previous is None:
        hypothesis = _first_guess(image, view, camera, radius_t, blocked)
        if hypothesis is None:
            return None
    else:
        hypothesis = (np.asarray(previous.centre_t), previous.semi_major_t, previous.semi_minor_t, previous.major_angle)
    fit = None
    for i in range(2 if previous is None else 1):  # search next to the hypothesis and fit (after a first fit: twice)
        near = expected_px if i == 0 and previous is not None and expected_px is not None else view.ray_radii(*hypothesis)
        points = points_px if i == 0 and previous is not None and points_px is not None else rim_points(image, u, v, near, blocked)
        valid = np.isfinite(points[:, 0])
        if valid.sum() < MIN_POINTS:
            return None
        points_t = np.full((RIM_RAYS, 2), np.nan)
        points_t[valid] = _tangent(camera, basis, points[valid])
        fit = _robust_fit(points_t, scale)
        if fit is None:
            return None
        hypothesis = fit[:4]
    centre, a, b, theta, kept, residual = fit
    if _span_deg(points_t[kept], centre) < MIN_SPAN_DEG:
        return None
    n = int(kept.sum())
    sigma = residual / scale
    return RimFit(
        basis=basis,
        centre_t=(float(centre[0]), float(centre[1])),
        semi_major_t=float(a),
        semi_minor_t=float(b),
        minor_direction_t=(-math.sin(theta), math.cos(theta)),
        major_angle=float(theta),
        sigma_axis_t=sigma * math.sqrt(2 / n),
        sigma_centre_t=sigma * math.sqrt(2 / n),
        residual_px=residual,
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
        xy = cv2.undistortPoints(uv.reshape(-1, 1, 2), camera.K, camera.D, criteria=_UNDISTORT_CRITERIA).reshape(-1, 2)
        basis = vent_basis(np.array([xy[0, 0], xy[0, 1], 1.0]))
        rays = np.column_stack([xy[1:], np.ones(len(xy) - 1)]) @ basis.T
        ends = rays[:, :2] / rays[:, 2:3]
        return cls(camera, u, v, basis, ends / np.linalg.norm(ends, axis=1, keepdims=True))

    @property
    def ray_c(self) -> NDArray[np.float64]:
        """The vent's line of sight, a unit vector in the camera frame."""
        return self.basis[2]

    def ray_radii(self, centre_t: NDArray[np.float64], a: float, b: float, theta: float) -> NDArray[np.float64]:
        """Where a tangent-plane ellipse (centre, semi-axes a, b, major axis at ``theta``) crosses each of the
        :data:`RIM_RAYS` rays from the vent: its distance along each, film pixels (NaN where a ray misses it)."""
        w = self.directions_t
        c, s = math.cos(theta), math.sin(theta)
        turn = np.array([[c, s], [-s, c]])
        m = turn.T @ np.diag([1 / a**2, 1 / b**2]) @ turn
        centre = np.asarray(centre_t, dtype=np.float64)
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


def ellipse_conic(centre: tuple[float, float], a: float, b: float, theta: float) -> NDArray[np.float64]:
    """The 3x3 symmetric matrix Q of an ellipse (centre, semi-axes a, b, major axis at ``theta`` rad): the points
    (x, y) on it are those with ``[x, y, 1] Q [x, y, 1]^T = 0``."""
    c, s = math.cos(theta), math.sin(theta)
    turn = np.array([[c, s], [-s, c]])
    m = turn.T @ np.diag([1 / a**2, 1 / b**2]) @ turn
    x0 = np.asarray(centre, dtype=np.float64)
    q = np.zeros((3, 3))
    q[:2, :2] = m
    q[:2, 2] = q[2, :2] = -m @ x0
    q[2, 2] = x0 @ m @ x0 - 1
    return q


def circle_poses(conic: NDArray[np.float64], radius: float) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """The two circles of ``radius`` that a camera at the origin sees as ``conic`` (on the plane at unit distance):
    each one's centre and unit normal (the normal pointing away from the camera).

    The cone of rays through the conic, ``X^T Q X = 0``, has eigenvalues l1 >= l2 > 0 > l3 (Q's sign chosen so) and
    eigenvectors V; the circles' normals are ``V [+-sqrt((l1 - l2)/(l1 - l3)), 0, -sqrt((l2 - l3)/(l1 - l3))]``
    and their centres ``z0 V [+-(l3/l2) sqrt((l1 - l2)/(l1 - l3)), 0, -(l1/l2) sqrt((l2 - l3)/(l1 - l3))]``,
    ``z0 = l2 radius / sqrt(-l1 l3)`` (Chen, Wu and Wada, ICPR 2004): exact, whatever the tilt and the
    perspective. The two are one reading per side the circle may lean to; they coincide face-on.
    """
    # OpenCV's symmetric eigen-solver: LAPACK's, through numpy, costs a millisecond on a 3x3 when its threads contend
    _, values, vectors = cv2.eigen(np.ascontiguousarray(conic, dtype=np.float64))
    values, vectors = values.ravel(), vectors.T  # columns: the eigenvectors
    if (values > 0).sum() == 1:
        values = -values
    order = np.argsort(values)[::-1]
    (l1, l2, l3), vectors = values[order], vectors[:, order]
    g, h = math.sqrt(max(l1 - l2, 0.0) / (l1 - l3)), math.sqrt((l2 - l3) / (l1 - l3))
    z0 = l2 * radius / math.sqrt(-l1 * l3)
    poses = []
    for side in (1.0, -1.0):
        normal = vectors @ np.array([side * g, 0.0, -h])
        centre = z0 * (vectors @ np.array([side * (l3 / l2) * g, 0.0, -(l1 / l2) * h]))
        if centre[2] < 0:
            centre = -centre
        if normal[2] < 0:
            normal = -normal
        poses.append((centre, normal))
    return poses


def canopy_state(
    rim: RimFit, camera: Camera, diameter_m: float, vent_sigma_px: float = 0.0, previous_axis_c: NDArray[np.float64] | None = None
) -> CanopyRow:
    """The canopy's angular diameter, range, tilt and axis from its rim.

    Parameters
    ----------
    rim : RimFit
    camera : Camera
    diameter_m : float
        The canopy's inflated diameter (the vehicle file's), metres: the range assumes it constant.
    vent_sigma_px : float
        The vent's own uncertainty (the tracker's), pixels: what the two readings' centres are told apart against.
    previous_axis_c : ndarray, shape (3,), optional
        The axis taken on the frame before, in the camera frame: where the perspective cannot tell the readings
        apart, the one nearer it is taken (the axis turns smoothly).

    Returns
    -------
    CanopyRow
        From the two circles of that diameter the rim's ellipse can be (:func:`circle_poses`, the same range
        either way): the range to the canopy's centre (m), the angular diameter ``2 atan(D / 2 range)`` (deg), the
        axis's tilt from the line of sight to the centre (deg), and its direction in the body frame. Which of
        the two: the canopy is taken flat with its vent at its centre (as the films ``drogue synth`` renders), so the
        reading whose centre is seen nearer the vent is taken where the two centres' images lie more than three
        joint sigmas of the rim's centre and the vent apart (:data:`RESOLVE_SIGMAS`; ``axis_resolved``: a near side
        looks larger, so the two part as the tilt grows), else the first; on later frames the one nearer the last
        frame's axis, turned over only on :data:`SWITCH_SIGMAS` (a vent a pixel off would turn it for a frame, and
        the frames after would follow it); both are kept.
        A domed canopy's vent stands off its rim's plane: there the readings' choice would need the dome's depth
        (not modelled).
    """
    a, b = rim.semi_major_t, min(rim.semi_minor_t, rim.semi_major_t)
    poses = circle_poses(ellipse_conic(rim.centre_t, a, b, rim.major_angle), diameter_m / 2)
    seen = [np.hypot(c[0] / c[2], c[1] / c[2]) for c, _ in poses]  # each centre's image from the vent's, tangent units
    joint = math.hypot(rim.sigma_centre_t, vent_sigma_px / camera.fx_px)
    nearer = int(np.argmin(seen))
    evidence = abs(seen[1] - seen[0]) / max(joint, 1e-12)  # for the reading whose centre is seen nearer the vent, in sigmas
    if previous_axis_c is not None:
        first = int(np.argmax([float(np.dot(rim.basis.T @ n, previous_axis_c)) for _, n in poses]))
        if first != nearer and evidence > SWITCH_SIGMAS:  # the axis turns smoothly: only strong evidence turns it over
            first = nearer
    else:
        first = nearer if evidence > RESOLVE_SIGMAS else 0
    resolved = first == nearer and evidence > RESOLVE_SIGMAS
    ordered = [poses[first], poses[1 - first]]
    centre, normal = ordered[0]
    range_m = float(np.linalg.norm(centre))
    tilt = math.acos(min(1.0, abs(float(np.dot(normal, centre / range_m)))))
    ratio = b / a
    sigma_ratio = ratio * math.hypot(rim.sigma_axis_t / a, rim.sigma_axis_t / b)
    angular = 2 * math.atan(diameter_m / 2 / range_m)
    from drogue.angles import direction_to_angles

    (p0, p1), (y0, y1) = direction_to_angles(camera_to_body(camera, np.array([n for _, n in ordered]) @ rim.basis))
    return CanopyRow(
        angular_diameter_deg=math.degrees(angular),
        angular_diameter_sigma_deg=math.degrees(2 * rim.sigma_axis_t / (1 + a * a)),
        range_m=range_m,
        range_sigma_m=range_m * rim.sigma_axis_t / a,
        tilt_deg=math.degrees(tilt),
        tilt_sigma_deg=math.degrees(sigma_ratio / max(math.sin(tilt), 1e-3)),
        axis_pitch_deg=float(p0),
        axis_yaw_deg=float(y0),
        axis_other_pitch_deg=float(p1),
        axis_other_yaw_deg=float(y1),
        axis_resolved=bool(resolved),
        semi_major_px=a * camera.fx_px,
        semi_minor_px=b * camera.fx_px,
        rim_residual_px=rim.residual_px,
        rim_seen=rim.seen,
        status=int(rim.status),
    )


#: The two readings of a rim are told apart by where the vent is seen, by this many joint sigmas of the rim's centre
#: and the vent; an axis followed from frame to frame is turned over to the other reading only on SWITCH_SIGMAS.
RESOLVE_SIGMAS = 3.0
SWITCH_SIGMAS = 6.0
#: A rim fitted on a frame this many frames before is searched next to; older ones are not (a first fit again).
PREVIOUS_FRAMES = 2
#: A fit whose rim points lie further than this from its ellipse (robust RMS, pixels) is not taken.
MAX_RESIDUAL_PX = 2.5


class CanopyMeasurer:
    """Every chute's canopy measured on each frame next to its tracked vent (the state: each rim's last fit).

    Rays whose rim would fall out of the frame, or over another canopy (where the geometry puts it about that
    canopy's vent, with the search's margin), are not searched; a fit of less than :data:`MIN_POINTS` rays, less
    than :data:`MIN_SPAN_DEG` of the turn, or a residual above :data:`MAX_RESIDUAL_PX`, is no measurement.
    """

    def __init__(self, camera: Camera, vehicle: Vehicle):
        self.camera, self.vehicle = camera, vehicle
        mounting = camera.require_mounting()
        self._rotation, self._position = mounting.rotation, mounting.position_m  # camera to body, the camera in B
        self.previous: list[tuple[int, RimFit] | None] = [None] * len(vehicle.chutes)
        self.axis: list[NDArray[np.float64] | None] = [None] * len(vehicle.chutes)  # each canopy's last axis taken (camera frame)

    def measure(
        self, f: int, image: NDArray[np.uint8], vents: list[tuple[float, float] | None], vent_sigmas_px: list[float] | None = None
    ) -> list[CanopyRow]:
        """Each chute's :class:`CanopyRow` on frame ``f`` (film pixels; ``vents``: each chute's measured vent, or None;
        ``vent_sigmas_px``: their uncertainties, pixels)."""
        seen = []  # per chute: (view, the last fit or None, the predicted angular radius, where its rim is expected) or None
        for c, chute in enumerate(self.vehicle.chutes):
            if vents[c] is None:
                seen.append(None)
                continue
            u, v = vents[c]
            earlier = self.previous[c]
            previous = earlier[1] if earlier is not None and 0 < abs(f - earlier[0]) <= PREVIOUS_FRAMES else None
            view = VentView.at(self.camera, u, v)
            radius_t = chute.inflated_diameter_m / 2 / self._range_m(c, view.ray_c)
            if previous is not None:
                expected = view.ray_radii(np.asarray(previous.centre_t), previous.semi_major_t, previous.semi_minor_t, previous.major_angle)
            else:
                expected = view.ray_radii(np.zeros(2), radius_t, radius_t, 0.0)
            seen.append((view, previous, radius_t, expected))
        blocked = [None if s is None else self._blocked(c, seen, image.shape) for c, s in enumerate(seen)]
        # the rims next to the last frame's, of every canopy at once
        steady = [c for c, s in enumerate(seen) if s is not None and s[1] is not None]
        found = {}
        if steady:
            points = rim_points(
                image,
                np.array([seen[c][0].u for c in steady]),
                np.array([seen[c][0].v for c in steady]),
                np.array([seen[c][3] for c in steady]),
                np.array([blocked[c] for c in steady]),
            )
            found = dict(zip(steady, points))
        rows = []
        for c, chute in enumerate(self.vehicle.chutes):
            if seen[c] is None:
                rows.append(CanopyRow.none())
                continue
            view, previous, radius_t, expected = seen[c]
            rim = fit_rim(image, view.u, view.v, self.camera, radius_t, blocked[c], previous, view, expected, found.get(c))
            if rim is None and previous is not None:
                rim = fit_rim(image, view.u, view.v, self.camera, radius_t, blocked[c], view=view)
            if (
                rim is None
                or rim.residual_px > MAX_RESIDUAL_PX
                or not (SEARCH_FRACTIONS[0] * radius_t <= rim.semi_major_t <= SEARCH_FRACTIONS[1] * radius_t)
            ):
                self.previous[c] = None
                rows.append(CanopyRow.none())
                continue
            self.previous[c] = (f, rim)
            sigma = float(vent_sigmas_px[c]) if vent_sigmas_px is not None and np.isfinite(vent_sigmas_px[c]) else 0.0
            row = canopy_state(rim, self.camera, chute.inflated_diameter_m, sigma, self.axis[c] if previous is not None else None)
            self.axis[c] = body_to_camera(self.camera, angles_to_direction(row.axis_pitch_deg, row.axis_yaw_deg))
            rows.append(row)
        return rows

    def _range_m(self, c: int, ray_c: NDArray[np.float64]) -> float:
        """The camera to chute ``c``'s vent seen along ``ray_c`` (unit, camera frame), the vent at the trailing distance
        from the attach point (the far intersection of the ray with that sphere, as the vent's direction takes it), m."""
        chute = self.vehicle.chutes[c]
        ray = self._rotation @ ray_c
        offset = self._position - chute.attach_point_m
        b = float(ray @ offset)
        return -b + math.sqrt(max(b * b - (float(offset @ offset) - chute.trailing_distance_m**2), 0.0))

    @staticmethod
    def _blocked(c: int, seen: list, shape: tuple[int, ...]) -> NDArray[np.bool_]:
        """The rays of chute ``c`` whose search (where its rim is expected, out to the search's reach; on a first fit
        out to :data:`SEARCH_FRACTIONS`) leaves the frame, or whose rim lies over another canopy (within its expected
        rim, with the search's margin): behind it, or in front of it, where the rim lies against the other's fabric
        and the other's own rim may cross it (searched, those took a canopy's angular diameter on ``harsh`` from
        0.5 to 2.4 % RMS)."""
        view, previous, _, expected = seen[c]
        margin = REFINE_PX + STEP_WINDOW_PX
        directions = _ray_directions()
        reach = (expected if previous is not None else expected * SEARCH_FRACTIONS[1]) + margin
        x, y = view.u + directions[:, 0] * reach, view.v + directions[:, 1] * reach
        blocked = (x < 1) | (y < 1) | (x > shape[1] - 2) | (y > shape[0] - 2) | ~np.isfinite(expected)
        rim_x, rim_y = view.u + directions[:, 0] * expected, view.v + directions[:, 1] * expected
        for o, other in enumerate(seen):
            if o == c or other is None:
                continue
            other_view, _, _, other_expected = other
            angle = np.arctan2(rim_y - other_view.v, rim_x - other_view.u) % (2 * np.pi)
            # the other's rim along the direction from its vent to each of this rim's points
            their_rim = np.interp(angle, 2 * np.pi * np.arange(RIM_RAYS) / RIM_RAYS, other_expected, period=2 * np.pi)
            blocked |= np.hypot(rim_x - other_view.u, rim_y - other_view.v) < their_rim + margin
        return blocked

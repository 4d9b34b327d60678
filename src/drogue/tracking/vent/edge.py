"""The vent hole's edge, fitted to sub-pixel: the measurement every tracked sample is refined by."""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class VentFit:
    """The vent hole's edge fitted by an ellipse (the image of the vent circle).

    Attributes
    ----------
    u_px, v_px : float
        Ellipse centre, pixels.
    axes_px : (float, float)
        Full axes of the ellipse, pixels.
    angle_deg : float
    residual_px : float
        RMS distance of the inlier edge points from the ellipse, pixels.
    inliers : int
        Edge points kept (of 72 rays).
    """

    u_px: float
    v_px: float
    axes_px: tuple[float, float]
    angle_deg: float
    residual_px: float
    inliers: int


_RAYS = 72
CLOSING_3PX = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))


def fit_vent_edge(
    gray: NDArray,
    u: float,
    v: float,
    vent_diameter_px: float,
    iterations: int = 2,
    exclude_toward: tuple[float, float] | None = None,
    exclude_half_angle_deg: float = 35.0,
    shape: tuple[float, float] | None = None,
) -> VentFit | None:
    """Fit the edge between the bright vent hole and the dark vent band near (u, v).

    After a grey closing (which removes dark features thinner than 3 px, the
    suspension lines), rays from the current centre find, each, where the
    brightness falls below halfway between that ray's hole level (its brightest
    point inside the nominal radius) and the vent band (its darkest point beyond);
    an ellipse is fitted to those edge points with outliers (a riser across the
    hole, a cloud edge) rejected. The ellipse centre is the image of the vent
    centre up to perspective and distortion, which move it by up to about 0.1 px
    far off the axis (:attr:`drogue.tracking.vent.geometry.VentGeometry.outline_offset_px`
    gives the correction).

    ``exclude_toward`` is a pixel (the image of the suspension lines' confluence)
    whose direction from the vent is left out: there the lines merge into a dark
    wedge and the riser starts, and they pull the edge inward.

    ``shape`` = (minor/major axis ratio, major-axis angle in degrees) is the vent
    outline's shape as the camera model predicts it; with it only the centre and the
    size are fitted (a circle fit in the frame where the predicted ellipse is a
    circle), which stays well determined on the partial arc that the exclusion
    leaves.

    Returns None when the hole is not clearly visible (occluded, out of the frame,
    too little contrast).
    """
    r = vent_diameter_px / 2
    reach = int(np.ceil(r * 2.6)) + 3
    x0, y0 = int(round(u)) - reach, int(round(v)) - reach
    if x0 < 0 or y0 < 0 or x0 + 2 * reach + 1 > gray.shape[1] or y0 + 2 * reach + 1 > gray.shape[0]:
        return None
    window = gray[y0 : y0 + 2 * reach + 1, x0 : x0 + 2 * reach + 1]
    if window.dtype != np.float32:
        window = window.astype(np.float32)
    # a grey closing removes dark features thinner than the structuring element (suspension
    # lines crossing the hole) and keeps the wider vent band and its edge where they are
    window = cv2.morphologyEx(window, cv2.MORPH_CLOSE, CLOSING_3PX)
    window = cv2.GaussianBlur(window, (0, 0), 0.6)
    rays = _ray_geometry(round(r, 3))
    cu, cv_ = u - x0, v - y0
    fit: VentFit | None = None
    for _ in range(iterations):
        away = None
        if exclude_toward is not None:  # the direction of the confluence, left out
            away = math.atan2(exclude_toward[1] - (y0 + cv_), exclude_toward[0] - (x0 + cu))
        points = _edge_points(window, cu, cv_, rays, away, exclude_half_angle_deg)
        if points is None:
            return None
        fitted = _fit_known_shape(points, shape) if shape is not None else _fit_free_ellipse(points)
        if fitted is None:
            return None
        ex, ey, a_ax, b_ax, ang, residual, keep = fitted
        if not (0.5 * vent_diameter_px < a_ax < 2.5 * vent_diameter_px and 0.5 * vent_diameter_px < b_ax < 2.5 * vent_diameter_px):
            return None
        moved = math.hypot(ex - cu, ey - cv_)
        cu, cv_ = ex, ey
        kept = residual[keep]
        fit = VentFit(
            u_px=x0 + ex,
            v_px=y0 + ey,
            axes_px=(a_ax, b_ax),
            angle_deg=ang,
            residual_px=math.sqrt(float(np.dot(kept, kept)) / max(1, kept.size)),
            inliers=int(kept.size),
        )
        if moved < 0.02:
            break
    return fit


@dataclass(frozen=True)
class _Rays:
    cos: NDArray[np.float64]
    sin: NDArray[np.float64]
    steps: NDArray[np.float32]
    step: float
    dx: NDArray[np.float32]  # (rays, steps) offsets of the samples from the centre
    dy: NDArray[np.float32]
    index: NDArray[np.int64]  # (1, steps)
    first_band: int  # first sample beyond 0.7 r
    inside: int  # samples inside r


@functools.lru_cache(maxsize=64)
def _ray_geometry(r: float) -> _Rays:
    """The fixed sampling pattern of :func:`fit_vent_edge` for a nominal radius r (pixels)."""
    angles = np.linspace(0, 2 * np.pi, _RAYS, endpoint=False)
    step = 0.25
    steps = np.arange(0.2 * r, 2.4 * r, step, dtype=np.float32)
    cos, sin = np.cos(angles), np.sin(angles)
    return _Rays(
        cos=cos,
        sin=sin,
        steps=steps,
        step=step,
        dx=(cos[:, None] * steps[None, :]).astype(np.float32),
        dy=(sin[:, None] * steps[None, :]).astype(np.float32),
        index=np.arange(steps.size)[None, :],
        first_band=int(np.argmax(steps > 0.7 * r)),
        inside=max(1, int(np.sum(steps < r))),
    )


#: The edge points' outlier rule, one for both fits: the spread is 1.25 x their mean absolute residual
#: (a Gaussian's sigma, from its mean absolute deviation), at least :data:`EDGE_SPREAD_FLOOR_PX` (a sharp
#: edge's sub-pixel scatter, so a near-perfect fit does not reject its own points); inward points (a line or the
#: riser crossing the edge pulls it in) are rejected beyond 1.5 spreads, outward ones only beyond 3; a fit
#: keeps at least :data:`MIN_EDGE_POINTS` of the 64 rays.
EDGE_SPREAD_FLOOR_PX = 0.25
MIN_EDGE_POINTS = 10


def _inliers(residual: NDArray, keep: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """The edge points within the outlier rule's bounds of the fit, its spread measured on ``keep``."""
    spread = max(EDGE_SPREAD_FLOOR_PX, 1.25 * float(np.abs(residual[keep]).sum()) / max(1, int(keep.sum())))
    return (residual > -1.5 * spread) & (residual < 3.0 * spread)


def _edge_points(
    window: NDArray[np.float32], cu: float, cv_: float, rays: _Rays, away: float | None, exclude_half_angle_deg: float
) -> NDArray[np.float32] | None:
    """The hole's edge along every ray from (cu, cv_) (window pixels) that shows it, shape (n, 2); None with
    fewer than a fit's worth. ``away`` (radians) is the direction left out, within ``exclude_half_angle_deg``."""
    steps, step = rays.steps, rays.step
    rows = np.arange(_RAYS)
    xs = np.float32(cu) + rays.dx
    ys = np.float32(cv_) + rays.dy
    profiles = cv2.remap(window, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    # per ray: the band is the darkest point beyond 0.7 r; the edge is where, walking back in
    # from there, the brightness rises above halfway to the hole's
    darkest = rays.first_band + np.argmin(profiles[:, rays.first_band :], axis=1)
    # the hole's level per ray: its brightest point inside the nominal radius (the lines
    # converging on the confluence darken the hole unevenly; a level common to all rays
    # would move the edge outward where the hole is clear, inward where it is crossed)
    hole_ray = profiles[:, : rays.inside].max(axis=1)
    band = profiles[rows, darkest]
    mid = (hole_ray + band) * 0.5
    # walking in from the darkest point: the last index at or below mid before a brighter one
    brighter = (profiles > mid[:, None]) & (rays.index < darkest[:, None])
    last = steps.size - 1 - np.argmax(brighter[:, ::-1], axis=1)
    ok = brighter[rows, last] & (hole_ray - band >= 15) & (last + 1 < steps.size)
    if away is not None:
        ok &= rays.cos * math.cos(away) + rays.sin * math.sin(away) < math.cos(math.radians(exclude_half_angle_deg))
    jj = np.minimum(last, steps.size - 2)
    a_val, b_val = profiles[rows, jj], profiles[rows, jj + 1]
    # the edge between samples jj (above mid) and jj + 1 (at or below it) on every kept ray
    drop = a_val - b_val
    ok &= drop > 0
    rad = steps[jj] + step * (a_val - mid) / np.where(ok, drop, np.float32(1))
    if ok.sum() < MIN_EDGE_POINTS + 2:  # the rays with an edge: a fit's worth, and two to reject
        return None
    points = np.empty((int(ok.sum()), 2), np.float32)
    points[:, 0] = cu + rays.cos[ok] * rad[ok]
    points[:, 1] = cv_ + rays.sin[ok] * rad[ok]
    return points


def _fit_free_ellipse(points: NDArray):
    """Fit, reject, refit a free ellipse: occlusion (a line, the riser) only ever pulls the edge
    inward, so inward points are rejected hard, outward ones only when far out.

    Returns (cx, cy, axis_a, axis_b, angle_deg, residual, keep).
    """
    (ex, ey), (a_ax, b_ax), ang = cv2.fitEllipse(points)
    residual = _ellipse_residual(points, ex, ey, a_ax / 2, b_ax / 2, ang)
    keep = np.ones(len(points), bool)
    for _ in range(2):
        candidate = _inliers(residual, keep)
        if candidate.sum() < MIN_EDGE_POINTS or np.array_equal(candidate, keep):
            break
        keep = candidate
        (ex, ey), (a_ax, b_ax), ang = cv2.fitEllipse(points[keep])
        residual = _ellipse_residual(points, ex, ey, a_ax / 2, b_ax / 2, ang)
    return ex, ey, a_ax, b_ax, ang, residual, keep


def _fit_known_shape(points: NDArray, shape: tuple[float, float]):
    """Centre and size of an ellipse of known axis ratio and orientation through edge points.

    In the frame rotated by the major-axis angle and stretched along the minor axis
    by 1/ratio, the ellipse is a circle: a linear (Kasa) circle fit there, with
    inward outliers rejected as in the free fit. Returns
    (cx, cy, major, minor, angle_deg, residual, keep) or None.
    """
    ratio, angle = shape
    t = math.radians(angle)
    c, s = math.cos(t), math.sin(t)
    x = (points[:, 0] * c + points[:, 1] * s).astype(np.float64)
    y = (-points[:, 0] * s + points[:, 1] * c).astype(np.float64) / ratio
    # centre the coordinates (conditioning), then solve the 3x3 normal equations of
    # x^2 + y^2 = p x + q y + r0 in closed form
    mx, my = float(x.sum()) / len(x), float(y.sum()) / len(y)
    x, y = x - mx, y - my
    rho2 = x * x + y * y
    columns = np.stack([x * x, x * y, y * y, x * rho2, y * rho2, rho2, x, y])  # the sums the normal equations need
    keep = np.ones(len(points), bool)
    for _ in range(3):
        sxx, sxy, syy, sxr, syr, sr, sx, sy = (columns @ keep.astype(np.float64)).tolist()
        n = float(keep.sum())
        p, q, r0 = solve_3x3([[sxx, sxy, sx], [sxy, syy, sy], [sx, sy, n]], [sxr, syr, sr])
        if not math.isfinite(p):
            return None
        cx, cy = p / 2, q / 2
        radius = math.sqrt(max(r0 + cx * cx + cy * cy, 1e-9))
        residual = np.hypot(x - cx, y - cy) - radius  # in stretched units; close to pixels for ratio ~ 1
        candidate = _inliers(residual, keep)
        if candidate.sum() < MIN_EDGE_POINTS or np.array_equal(candidate, keep):
            break
        keep = candidate
    if keep.sum() < MIN_EDGE_POINTS:
        return None
    cx, cy = cx + mx, cy + my
    ux = cx * c - cy * ratio * s
    uy = cx * s + cy * ratio * c
    return ux, uy, 2 * radius, 2 * radius * ratio, angle, residual, keep


def solve_3x3(a: list[list[float]], b: list[float]) -> tuple[float, float, float]:
    """The 3x3 linear system a x = b by Cramer's rule on plain floats (NaNs if singular)."""
    (a00, a01, a02), (a10, a11, a12), (a20, a21, a22) = a
    c0, c1, c2 = a11 * a22 - a12 * a21, a12 * a20 - a10 * a22, a10 * a21 - a11 * a20
    det = a00 * c0 + a01 * c1 + a02 * c2
    if det == 0.0 or not math.isfinite(det):
        return float("nan"), float("nan"), float("nan")
    b0, b1, b2 = b
    x0 = (b0 * c0 + a01 * (a12 * b2 - b1 * a22) + a02 * (b1 * a21 - a11 * b2)) / det
    x1 = (a00 * (b1 * a22 - a12 * b2) + b0 * c1 + a02 * (a10 * b2 - b1 * a20)) / det
    x2 = (a00 * (a11 * b2 - b1 * a21) + a01 * (b1 * a20 - a10 * b2) + b0 * c2) / det
    return x0, x1, x2


def _ellipse_residual(points: NDArray, cx: float, cy: float, a: float, b: float, angle_deg: float) -> NDArray:
    """Approximate signed distance of points from an ellipse (radial, in pixels)."""
    t = np.radians(angle_deg)
    dx, dy = points[:, 0] - cx, points[:, 1] - cy
    x = dx * np.cos(t) + dy * np.sin(t)
    y = -dx * np.sin(t) + dy * np.cos(t)
    rho = np.hypot(x, y)
    phi = np.arctan2(y, x)
    radius = a * b / np.sqrt((b * np.cos(phi)) ** 2 + (a * np.sin(phi)) ** 2)
    return rho - radius

"""The detect stage: find both drogues, and their vents, in a frame by themselves.

Canopies stand out against the sky by their texture (gores, tapes and ribbons give
strong local contrast where sky and clouds are smooth). A texture-energy map at
a fraction of the canopy's expected size (known from the camera and vehicle:
``f D / L`` pixels) gives one blob per canopy; inside each, the vent (the bright
hole at the apex, ringed by the dark vent band) is located by correlation with a
model of that ring, then refined to a sub-pixel centre.

In grain too heavy for the texture (and the vent hole), a colour film still shows
the gores: their edges converge on the vent (:func:`find_vents_by_gores`), which
is how a vent lost for long is found again, and the start's fallback.

Identities: the chute whose attach point lies further along +y_B is given the
detection with the larger yaw (risers attached either side of the symmetry plane
spread apart on their sides), unless the user gives ``--init`` in vehicle order.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera, pixels_to_angles
from drogue.errors import DrogueError
from drogue.vehicle import Vehicle


@dataclass(frozen=True)
class VentDetection:
    """A drogue found in a frame.

    Attributes
    ----------
    chute : str
        Chute name (vehicle order).
    u_px, v_px : float
        Vent centre, distorted pixels.
    canopy_diameter_px : float
        Apparent canopy diameter the detector saw, pixels.
    score : float
        Correlation of the vent model at the vent (-1..1), or, for a vent found by its
        gores (:func:`find_vents_by_gores`, when the grain hides the texture), the gores'
        radial fraction (0..1).
    frame : int
    """

    chute: str
    u_px: float
    v_px: float
    canopy_diameter_px: float
    score: float
    frame: int


def expected_sizes_px(camera: Camera, vehicle: Vehicle) -> tuple[float, float]:
    """Apparent canopy and vent diameters at the nominal trailing distance, pixels (chute 1)."""
    chute = vehicle.chutes[0]
    return (camera.fx_px * chute.inflated_diameter_m / chute.trailing_distance_m,
            camera.fx_px * chute.vent_diameter_m / chute.trailing_distance_m)  # fmt: skip


def vent_model(vent_diameter_px: float, size: int | None = None) -> NDArray[np.float32]:
    """A vent as the tracker expects it: a bright hole in a dark band, on mid-grey fabric.

    Returns a square float32 template (odd size) centred on the vent.
    """
    r = vent_diameter_px / 2
    size = size or int(2 * np.ceil(r * 2.4) + 1)
    c = (size - 1) / 2
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    rho = np.hypot(xx - c, yy - c)
    hole = np.clip(r - rho + 0.5, 0, 1)
    band = np.clip(r * 1.65 - rho + 0.5, 0, 1) - hole
    return (0.55 * (1 - hole - band) + 1.0 * hole + 0.15 * band).astype(np.float32)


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
_CLOSING = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))


def fit_vent_edge(gray: NDArray, u: float, v: float, vent_diameter_px: float, iterations: int = 2,
                  exclude_toward: tuple[float, float] | None = None, exclude_half_angle_deg: float = 35.0,
                  shape: tuple[float, float] | None = None) -> VentFit | None:  # fmt: skip
    """Fit the edge between the bright vent hole and the dark vent band near (u, v).

    After a grey closing (which removes dark features thinner than 3 px, the
    suspension lines), rays from the current centre find, each, where the
    brightness falls below halfway between that ray's hole level (its brightest
    point inside the nominal radius) and the vent band (its darkest point beyond);
    an ellipse is fitted to those edge points with outliers (a riser across the
    hole, a cloud edge) rejected. The ellipse centre is the image of the vent
    centre up to perspective and distortion, which move it by up to about 0.1 px
    far off the axis (:attr:`drogue.tracking.correlate.VentGeometry.outline_offset_px`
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
    window = cv2.morphologyEx(window, cv2.MORPH_CLOSE, _CLOSING)
    window = cv2.GaussianBlur(window, (0, 0), 0.6)
    rays = _ray_geometry(round(r, 3))
    steps, step = rays.steps, rays.step
    rows = np.arange(_RAYS)
    cu, cv_ = u - x0, v - y0
    fit: VentFit | None = None
    for _ in range(iterations):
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
        if exclude_toward is not None:
            # left out: the rays within the half-angle of the confluence's direction
            away = math.atan2(exclude_toward[1] - (y0 + cv_), exclude_toward[0] - (x0 + cu))
            ok &= rays.cos * math.cos(away) + rays.sin * math.sin(away) < math.cos(math.radians(exclude_half_angle_deg))
        jj = np.minimum(last, steps.size - 2)
        a_val, b_val = profiles[rows, jj], profiles[rows, jj + 1]
        # the edge between samples jj (above mid) and jj + 1 (at or below it) on every kept ray
        drop = a_val - b_val
        ok &= drop > 0
        rad = steps[jj] + step * (a_val - mid) / np.where(ok, drop, np.float32(1))
        if ok.sum() < 12:
            return None
        points = np.empty((int(ok.sum()), 2), np.float32)
        points[:, 0] = cu + rays.cos[ok] * rad[ok]
        points[:, 1] = cv_ + rays.sin[ok] * rad[ok]
        fitted = _fit_known_shape(points, shape) if shape is not None else _fit_free_ellipse(points)
        if fitted is None:
            return None
        ex, ey, a_ax, b_ax, ang, residual, keep = fitted
        if not (0.5 * vent_diameter_px < a_ax < 2.5 * vent_diameter_px and 0.5 * vent_diameter_px < b_ax < 2.5 * vent_diameter_px):
            return None
        moved = math.hypot(ex - cu, ey - cv_)
        cu, cv_ = ex, ey
        kept = residual[keep]
        fit = VentFit(u_px=x0 + ex, v_px=y0 + ey, axes_px=(a_ax, b_ax), angle_deg=ang,
                      residual_px=math.sqrt(float(np.dot(kept, kept)) / max(1, kept.size)), inliers=int(kept.size))  # fmt: skip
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
    return _Rays(cos=cos, sin=sin, steps=steps, step=step,
                 dx=(cos[:, None] * steps[None, :]).astype(np.float32), dy=(sin[:, None] * steps[None, :]).astype(np.float32),
                 index=np.arange(steps.size)[None, :], first_band=int(np.argmax(steps > 0.7 * r)), inside=max(1, int(np.sum(steps < r))))  # fmt: skip


def _fit_free_ellipse(points: NDArray):
    """Fit, reject, refit a free ellipse: occlusion (a line, the riser) only ever pulls the edge
    inward, so inward points are rejected hard, outward ones only when far out.

    Returns (cx, cy, axis_a, axis_b, angle_deg, residual, keep).
    """
    (ex, ey), (a_ax, b_ax), ang = cv2.fitEllipse(points)
    residual = _ellipse_residual(points, ex, ey, a_ax / 2, b_ax / 2, ang)
    spread = max(0.3, 1.25 * float(np.mean(np.abs(residual))))
    keep = np.ones(len(points), bool)
    for _ in range(2):
        candidate = (residual > -1.5 * spread) & (residual < 3.0 * spread)
        if candidate.sum() < 12 or np.array_equal(candidate, keep):
            break
        keep = candidate
        (ex, ey), (a_ax, b_ax), ang = cv2.fitEllipse(points[keep])
        residual = _ellipse_residual(points, ex, ey, a_ax / 2, b_ax / 2, ang)
        spread = max(0.3, 1.25 * float(np.mean(np.abs(residual[keep]))))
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
        p, q, r0 = _solve3([[sxx, sxy, sx], [sxy, syy, sy], [sx, sy, n]], [sxr, syr, sr])
        if not math.isfinite(p):
            return None
        cx, cy = p / 2, q / 2
        radius = math.sqrt(max(r0 + cx * cx + cy * cy, 1e-9))
        residual = np.hypot(x - cx, y - cy) - radius  # in stretched units; close to pixels for ratio ~ 1
        spread = max(0.25, 1.25 * float(np.abs(residual[keep]).sum()) / n)
        candidate = (residual > -1.5 * spread) & (residual < 3.0 * spread)
        if candidate.sum() < 10 or np.array_equal(candidate, keep):
            break
        keep = candidate
    if keep.sum() < 10:
        return None
    cx, cy = cx + mx, cy + my
    ux = cx * c - cy * ratio * s
    uy = cx * s + cy * ratio * c
    return ux, uy, 2 * radius, 2 * radius * ratio, angle, residual, keep


def _solve3(a: list[list[float]], b: list[float]) -> tuple[float, float, float]:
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


def texture_map(gray: NDArray[np.uint8], scale: int, canopy_diameter_px: float) -> NDArray[np.float32]:
    """Local texture energy on a frame downsampled by ``scale`` (canopies are bright on it)."""
    small = cv2.resize(gray, (gray.shape[1] // scale, gray.shape[0] // scale), interpolation=cv2.INTER_AREA).astype(np.float32)
    detail = small - cv2.GaussianBlur(small, (0, 0), 1.5)
    energy = cv2.GaussianBlur(detail * detail, (0, 0), max(1.0, canopy_diameter_px / scale / 6))
    return energy


@dataclass(frozen=True)
class GoreVent:
    """A vent found where the canopy's gores converge (:func:`find_vents_by_gores`).

    Attributes
    ----------
    u_px, v_px : float
        The point the gore edges converge on, distorted pixels (1-3 px from the vent
        centre on one frame, median about 2 px on the harsh films: the fabric's colour is
        sampled at half resolution by the film's encoding; unbiased).
    radial_fraction : float
        Share of the gore-edge strength within 0.12-0.75 canopy radii that points at the
        vent (within 11.5 deg): about 0.68 on a vent, 0.42 elsewhere (harsh films).
    coverage : float
        Share of the 12 sectors around it that hold such radial edges (0..1).
    """

    u_px: float
    v_px: float
    radial_fraction: float
    coverage: float

    @property
    def convergence(self) -> float:
        """How clearly the gores converge here: radial fraction times coverage (0..1; on the harsh
        preset's films about 0.55 on vents, 0.2 elsewhere)."""
        return self.radial_fraction * self.coverage


def fabric_contrast(bgr: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """The coloured gores' contrast against the sky and clouds, levels (0 on sky and cloud).

    Red minus blue, less a margin of 8 levels, floored at 0: the sky is blue (negative),
    clouds are white (a few levels at most), the coloured (orange) gores tens of levels
    above both. Film grain, which is in the luminance, cancels out; that is what makes
    this map usable in grain too heavy for the grey image.

    Returns
    -------
    ndarray, shape (height, width), uint8
        max(r - b - 8, 0), exact (one ``cv2.transform`` pass: its saturation to uint8 is the floor).
    """
    return cv2.transform(bgr, _RED_MINUS_BLUE)


_RED_MINUS_BLUE = np.array([[-1.0, 0.0, 1.0, -8.0]], np.float32)  # on (b, g, r, 1)


def _gore_edges(bgr: NDArray[np.uint8], blur_px: float,
                closing: NDArray[np.uint8]) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]:  # fmt: skip
    # a closing removes the suspension lines crossing the gores (thin and dark: they run to the
    # confluence, not to the vent) and keeps the edges between gores
    contrast = cv2.morphologyEx(fabric_contrast(bgr), cv2.MORPH_CLOSE, closing)
    contrast = cv2.GaussianBlur(contrast.astype(np.float32), (0, 0), blur_px)
    gx = cv2.Sobel(contrast, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(contrast, cv2.CV_32F, 0, 1, ksize=3)
    return gx, gy, cv2.magnitude(gx, gy)


#: The closing that removes suspension lines from the full-size contrast map (the half-size one uses
#: the vent fit's 3x3 :data:`_CLOSING`).
_LINE_CLOSING = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5))
#: A vent found by its gores is taken as one when its :attr:`GoreVent.convergence` is at least this.
GORE_MIN_CONVERGENCE = 0.33
#: Sobel magnitude (3x3, levels x 8 per pixel) above which a gore edge takes part.
_GORE_EDGE = 30.0


def converge_on_gores(image: NDArray[np.uint8], u: float, v: float, canopy_px: float, iterations: int = 10) -> GoreVent | None:
    """Refine a vent guess to the point its gore edges converge on (least squares on full pixels).

    Each gore edge is a line through the apex; the point closest to all edge lines within
    0.12-0.75 canopy radii of the current estimate (Cauchy-weighted, so edges that do not
    point at it, the rim and another canopy's gores, count little) is the next estimate.

    Parameters
    ----------
    image : ndarray, shape (height, width, 3), uint8
        BGR frame (or a part of one, in its own pixels).
    u, v : float
        The guess, pixels.
    canopy_px : float
        Apparent canopy diameter there, pixels (0.4 of it either side of the guess is read).
    iterations : int
        Least-squares rounds at most (it stops once the point moves less than 0.01 px).

    Returns
    -------
    GoreVent or None
        None where fewer than 50 gore-edge pixels are in reach (no coloured canopy there).
    """
    radius = canopy_px / 2
    half = int(radius * 0.8) + 3
    h, w = image.shape[:2]
    x0, y0 = max(0, int(u) - half), max(0, int(v) - half)
    x1, y1 = min(w, int(u) + half + 1), min(h, int(v) + half + 1)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    gx, gy, magnitude = _gore_edges(image[y0:y1, x0:x1], 1.2, _LINE_CLOSING)
    ys, xs = np.nonzero(magnitude > _GORE_EDGE)
    if xs.size < 50:
        return None
    m = magnitude[ys, xs].astype(np.float64)
    nx, ny = gx[ys, xs] / m, gy[ys, xs] / m
    xs, ys = xs.astype(np.float64), ys.astype(np.float64)
    offset = nx * xs + ny * ys  # each edge line: nx x + ny y = offset
    # the normal equations' terms per edge, fixed over the rounds: a weighted sum of each per round
    terms = np.stack([nx * nx, nx * ny, ny * ny, nx * offset, ny * offset], axis=1)
    inner_sq, outer_sq = (0.12 * radius) ** 2, (0.75 * radius) ** 2
    cu, cv_ = u - x0, v - y0
    for i in range(iterations):
        dx, dy = xs - cu, ys - cv_
        rho_sq = dx * dx + dy * dy
        distance = nx * dx + ny * dy  # from the edge line (sign irrelevant)
        scale = 3.0 if i < 3 else 1.5
        weight = m * ((rho_sq > inner_sq) & (rho_sq < outer_sq)) / (1 + (distance / scale) ** 2)
        a11, a12, a22, b1, b2 = (weight @ terms).tolist()
        det = a11 * a22 - a12 * a12
        if det <= 1e-9:
            return None
        nu, nv = (a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det
        moved = math.hypot(nu - cu, nv - cv_)
        cu, cv_ = nu, nv
        if moved < 0.01:
            break
    dx, dy = xs - cu, ys - cv_
    rho = np.hypot(dx, dy)
    inside = (rho > 0.12 * radius) & (rho < 0.75 * radius)
    radial = inside & (np.abs(nx * dx + ny * dy) < 0.2 * np.maximum(rho, 1e-3))
    total = float(m[inside].sum())
    if total <= 0:
        return None
    sectors = np.unique(((np.arctan2(dy[radial], dx[radial]) + np.pi) / (2 * np.pi) * 12).astype(int) % 12).size
    return GoreVent(u_px=x0 + cu, v_px=y0 + cv_, radial_fraction=float(m[radial].sum()) / total, coverage=sectors / 12)


def find_vents_by_gores(image: NDArray[np.uint8], region: tuple[int, int, int, int],
                        canopy_px: float | Callable[[float, float], float], vent_px: float, max_vents: int = 4) -> list[GoreVent]:  # fmt: skip
    """Vents in a region of a colour frame, found where the canopies' gore edges converge.

    The edges between coloured and white gores run straight to the vent. On a half-size
    copy of :func:`fabric_contrast` every edge pixel votes along its edge line, 0.12 to
    0.75 canopy radii either side; the vote peaks are refined on the full-size frame by
    :func:`converge_on_gores`. This finds vents the grey image cannot show, under grain
    that buries the vent hole, and it needs no template, so it finds a vent again after
    its canopy has turned. A region much larger than a canopy is first cut down to the
    coloured blobs in it (the canopies, on an eighth-size copy), each searched on its
    own. A grey (monochrome) film has no fabric colour: nothing is found.

    Parameters
    ----------
    image : ndarray, shape (height, width, 3), uint8
        BGR frame.
    region : (x0, y0, x1, y1)
        Pixels to search (clipped to the frame).
    canopy_px : float or callable (u, v) -> float
        Apparent canopy diameter, pixels, or that diameter at a pixel: off the axis the
        projection stretches the canopy's image (to about twice at the edge of the PA-1
        frame), and the votes must reach as far as its gores run.
    vent_px : float
        Apparent vent diameter, pixels.
    max_vents : int
        Vote peaks tried per searched area, strongest first.

    Returns
    -------
    list of GoreVent
        Best (largest radial fraction) first, one per 1.5 vent diameters.
    """
    if image.ndim != 3:
        return []
    size_at = canopy_px if callable(canopy_px) else (lambda u, v: float(canopy_px))
    h, w = image.shape[:2]
    x0, y0, x1, y1 = max(0, int(region[0])), max(0, int(region[1])), min(w, int(region[2])), min(h, int(region[3]))
    if x1 - x0 < 32 or y1 - y0 < 32:
        return []
    size = max(size_at(x, y) for x in (x0, x1 - 1) for y in (y0, y1 - 1))
    if max(x1 - x0, y1 - y0) <= 3 * size:
        areas = [(x0, y0, x1, y1)]
    else:
        areas = _canopy_blobs(image, (x0, y0, x1, y1), size_at)
    found: list[GoreVent] = []
    for area in areas:
        for vent in _gore_votes(image, area, size_at, vent_px, max_vents):
            if all(math.hypot(vent.u_px - f.u_px, vent.v_px - f.v_px) > 1.5 * vent_px for f in found):
                found.append(vent)
    return sorted(found, key=lambda f: -f.radial_fraction)


def _canopy_blobs(image: NDArray[np.uint8], region: tuple[int, int, int, int],
                  size_at: Callable[[float, float], float]) -> list[tuple[int, int, int, int]]:  # fmt: skip
    """Boxes around the coloured blobs (canopies, alone or overlapping) in a region, widened by a third of a canopy."""
    x0, y0, x1, y1 = region
    scale = 8
    small = cv2.resize(image[y0:y1, x0:x1], (max(1, (x1 - x0) // scale), max(1, (y1 - y0) // scale)), interpolation=cv2.INTER_AREA)
    mask = (fabric_contrast(small) > 0).astype(np.uint8)
    mask = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (5, 5)))
    count, _, stats, _ = cv2.connectedComponentsWithStats(mask)
    boxes = []
    for left, top, width, height, area in stats[1:count].tolist():
        u, v = x0 + (left + width / 2) * scale, y0 + (top + height / 2) * scale
        size = size_at(u, v)
        if area * scale * scale < 0.02 * size * size:  # specks: less than a few gores' worth
            continue
        grow = size / 3
        boxes.append((max(x0, int(x0 + left * scale - grow)), max(y0, int(y0 + top * scale - grow)),
                      min(x1, int(x0 + (left + width) * scale + grow)), min(y1, int(y0 + (top + height) * scale + grow))))  # fmt: skip
    return boxes


def _gore_votes(image: NDArray[np.uint8], area: tuple[int, int, int, int], size_at: Callable[[float, float], float],
                vent_px: float, max_vents: int) -> list[GoreVent]:  # fmt: skip
    """The gore-line votes over one area and their peaks, refined, in peak order (see :func:`find_vents_by_gores`)."""
    x0, y0, x1, y1 = area
    scale = 2  # votes on a half-size copy
    if (x1 - x0) // scale < 16 or (y1 - y0) // scale < 16:
        return []
    small = cv2.resize(image[y0:y1, x0:x1], ((x1 - x0) // scale, (y1 - y0) // scale), interpolation=cv2.INTER_AREA)
    gx, gy, magnitude = _gore_edges(small, 0.8, _CLOSING)
    ys, xs = np.nonzero(magnitude > _GORE_EDGE)
    if xs.size == 0:
        return []
    m = magnitude[ys, xs]
    ex, ey = -gy[ys, xs] / m, gx[ys, xs] / m  # along each edge
    sh, sw = magnitude.shape
    # as far as the gores of the largest canopy image in the area run
    radius = max(size_at(x, y) for x in (x0, x1 - 1) for y in (y0, y1 - 1)) / 2 / scale
    reach = np.arange(0.12 * radius, 0.75 * radius, 1.0, dtype=np.float32)
    reach = np.concatenate([reach, -reach])
    px = np.rint(xs[:, None] + ex[:, None] * reach).astype(np.int32)
    py = np.rint(ys[:, None] + ey[:, None] * reach).astype(np.int32)
    inside = (px.view(np.uint32) < sw) & (py.view(np.uint32) < sh)  # negatives wrap to above the size
    votes = np.bincount((py * sw + px)[inside], minlength=sh * sw).astype(np.float32).reshape(sh, sw)
    votes = cv2.GaussianBlur(votes, (0, 0), 1.0)
    found: list[GoreVent] = []
    separation = 1.5 * vent_px
    for _ in range(max_vents):
        _, peak, _, (qx, qy) = cv2.minMaxLoc(votes)
        if peak <= 0:
            break
        cv2.circle(votes, (qx, qy), max(1, int(separation / scale)), 0.0, -1)
        pu, pv = x0 + qx * scale + (scale - 1) / 2, y0 + qy * scale + (scale - 1) / 2
        vent = converge_on_gores(image, pu, pv, size_at(pu, pv))
        if vent is not None and x0 <= vent.u_px < x1 and y0 <= vent.v_px < y1:
            found.append(vent)  # near-duplicates are dropped by find_vents_by_gores, across all areas
    return found


def riser_darkness(gray: NDArray, u: float, v: float, canopy_px: float, directions_deg: list[float]) -> list[float]:
    """How dark the image is along given directions from a vent, against its surroundings.

    The riser runs from the suspension lines' confluence (in front of the vent, seen from
    the capsule) to its attach point, so it crosses the canopy's image from the vent
    toward the image of the confluence, which is different for each chute (the attach
    points are either side of the capsule): a dark band along one chute's direction and
    not along the other's tells which chute a vent is. Mean brightness along 120
    directions, 0.15 to 0.7 canopy radii out, smoothed over 15 deg; the darkness of a
    direction is the median of those less its own.

    Parameters
    ----------
    gray : ndarray, shape (height, width)
        Grey frame.
    u, v : float
        The vent, pixels.
    canopy_px : float
        Apparent canopy diameter, pixels.
    directions_deg : list of float
        atan2(dv, du) of each direction, degrees (image axes: v down).

    Returns
    -------
    list of float
        Darkness along each direction, grey levels (about 50 on a riser, 0 on fabric).
    """
    angles, radii = _riser_rays(round(canopy_px / 2, 1))
    xs = (np.float32(u) + np.cos(angles)[:, None] * radii).astype(np.float32)
    ys = (np.float32(v) + np.sin(angles)[:, None] * radii).astype(np.float32)
    source = gray if gray.dtype == np.float32 else gray.astype(np.float32)
    profile = cv2.remap(source, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).mean(axis=1)
    smooth = np.convolve(np.r_[profile[-2:], profile, profile[:2]], np.ones(5) / 5, "valid")
    level = float(np.median(smooth))
    step = 360.0 / angles.size
    return [level - float(smooth[int(round((d % 360.0) / step)) % angles.size]) for d in directions_deg]


@functools.lru_cache(maxsize=8)
def _riser_rays(radius_px: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    return np.radians(np.arange(0.0, 360.0, 3.0)), np.arange(0.15 * radius_px, 0.7 * radius_px, 1.0)


def find_drogues(image: NDArray[np.uint8], camera: Camera, vehicle: Vehicle, frame: int = 0) -> list[VentDetection]:
    """Find every chute's vent in a frame, in vehicle order.

    Parameters
    ----------
    image : ndarray, shape (height, width, 3) or (height, width), uint8
    camera : Camera
    vehicle : Vehicle
    frame : int
        Frame number, for messages.

    Raises
    ------
    DrogueError
        If fewer canopies than the vehicle has chutes can be told apart, naming
        the frame (``--init`` gives the vents by hand).
    """
    gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    canopy_px, vent_px = expected_sizes_px(camera, vehicle)
    scale = max(1, min(4, int(canopy_px // 30)))  # the canopy ~30 texture pixels across or more
    energy = texture_map(gray, scale, canopy_px)
    # matched filter: a canopy-sized disk on the texture map; its peaks are canopy candidates
    radius = max(2, int(round(canopy_px / scale / 2)))
    disk = np.zeros((2 * radius + 1, 2 * radius + 1), np.float32)
    cv2.circle(disk, (radius, radius), radius, 1.0, -1)
    response = cv2.filter2D(energy, -1, disk / disk.sum(), borderType=cv2.BORDER_CONSTANT)
    candidates = []
    suppress = response.copy()
    for _ in range(3 * len(vehicle.chutes) + 2):
        _, peak, _, (px, py) = cv2.minMaxLoc(suppress)
        if peak <= 0:
            break
        candidates.append((px * scale + (scale - 1) / 2, py * scale + (scale - 1) / 2))
        cv2.circle(suppress, (px, py), int(radius * 1.2), 0.0, -1)
    model = vent_model(vent_px)
    candidates_found = []
    yy, xx = np.mgrid[0 : energy.shape[0], 0 : energy.shape[1]]
    for cu, cv_ in candidates:
        # near the candidate first; then wider (the disk filter's peak can sit a third of a canopy off
        # its centre, toward the risers), the balance check below rejecting what is not a canopy's vent
        vent = locate_vent(gray, cu, cv_, canopy_px / 4, vent_px, model) or locate_vent(gray, cu, cv_, canopy_px / 2.5, vent_px, model)
        if vent is None or vent[2] < 0.2:
            continue
        # a vent sits at the centre of its canopy: the texture around it is balanced
        sx, sy = (vent[0] - (scale - 1) / 2) / scale, (vent[1] - (scale - 1) / 2) / scale
        near = np.hypot(xx - sx, yy - sy) < canopy_px / scale / 2
        weight = energy * near
        balance = np.hypot((weight * xx).sum() / weight.sum() - sx, (weight * yy).sum() / weight.sum() - sy) * scale
        if balance < canopy_px / 10:
            candidates_found.append((vent, balance))
    # best first; one vent per canopy (vents closer than 0.7 of a canopy diameter are the same canopy's:
    # two vents that close would put each canopy over the other's vent)
    found: list[tuple[float, float, float]] = []
    for vent, _ in sorted(candidates_found, key=lambda item: item[1]):
        if all(np.hypot(vent[0] - f[0], vent[1] - f[1]) > 0.7 * canopy_px for f in found):
            found.append(vent)
    n = len(vehicle.chutes)
    if len(found) < n and image.ndim == 3:
        # heavy grain hides the texture and the vent hole; the gores' colour is not hidden
        gores: list[tuple[float, float, float]] = []
        for g in find_vents_by_gores(image, (0, 0, image.shape[1], image.shape[0]), canopy_px, vent_px, max_vents=3 * n):
            if g.convergence >= GORE_MIN_CONVERGENCE and all(
                np.hypot(g.u_px - f[0], g.v_px - f[1]) > canopy_px / 2 for f in gores
            ):
                gores.append((g.u_px, g.v_px, g.radial_fraction))
        if len(gores) >= n:
            found = gores
    if len(found) < n:
        raise DrogueError(
            f"frame {frame}: found {len(found)} drogue vents, the vehicle has {n} "
            "(overlapping, out of view or too faint); give them with --init u,v u,v"
        )
    found = found[:n]
    return assign_identities(found, [canopy_px] * n, camera, vehicle, frame)


def locate_vent(gray: NDArray[np.uint8], u: float, v: float, search_px: float, vent_px: float,
                model: NDArray[np.float32] | None = None) -> tuple[float, float, float] | None:  # fmt: skip
    """Vent centre near (u, v): vent-model correlation over ``search_px``, then the hole's centroid.

    Returns (u, v, score) or None.
    """
    model = vent_model(vent_px) if model is None else model
    half = model.shape[0] // 2
    r = int(np.ceil(search_px)) + half
    x0, y0 = max(0, int(u) - r), max(0, int(v) - r)
    x1, y1 = min(gray.shape[1], int(u) + r + 1), min(gray.shape[0], int(v) + r + 1)
    window = gray[y0:y1, x0:x1].astype(np.float32)
    if window.shape[0] <= model.shape[0] or window.shape[1] <= model.shape[1]:
        return None
    response = cv2.matchTemplate(window, model, cv2.TM_CCOEFF_NORMED)
    _, score, _, (px, py) = cv2.minMaxLoc(response)
    cu, cv_ = x0 + px + half, y0 + py + half
    fit = fit_vent_edge(gray, cu, cv_, vent_px)
    if fit is None:
        return None
    return fit.u_px, fit.v_px, float(score)


def assign_identities(points: list[tuple[float, float, float]], diameters: list[float], camera: Camera,
                      vehicle: Vehicle, frame: int) -> list[VentDetection]:  # fmt: skip
    """Give detections the vehicle's chute names: larger yaw to the chute further along +y_B."""
    uv = np.array([[p[0], p[1]] for p in points])
    _, yaw = pixels_to_angles(camera, uv)
    by_yaw = np.argsort(-yaw)
    by_side = sorted(range(len(vehicle.chutes)), key=lambda i: -vehicle.chutes[i].attach_point_body_m[1])
    out: list[VentDetection | None] = [None] * len(vehicle.chutes)
    for chute_index, detection_index in zip(by_side, by_yaw):
        u, v, score = points[detection_index]
        out[chute_index] = VentDetection(chute=vehicle.chutes[chute_index].name, u_px=u, v_px=v,
                                         canopy_diameter_px=diameters[detection_index], score=score, frame=frame)  # fmt: skip
    return [d for d in out if d is not None]

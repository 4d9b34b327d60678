"""Vents found where the canopy's gores converge: the start's and re-acquisition's cue, and the drift anchor."""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.tracking.vent_edge import CLOSING_3PX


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
#: the vent fit's 3x3 :data:`CLOSING_3PX`).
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
    gx, gy, magnitude = _gore_edges(small, 0.8, CLOSING_3PX)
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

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
    """A vent found where the canopy's radial edges converge (:func:`find_vents_by_gores`).

    Attributes
    ----------
    u_px, v_px : float
        The point the radial edges (gore edges, seam tapes) converge on, distorted pixels.
    radial_fraction : float
        Share of the edge strength within 0.12-1.2 canopy radii that runs at the point
        (the edge within 11.5 deg of it, inside the rim): the gores and seams.
    ring_fraction : float
        Share that runs across the direction to the point (ribbons, bands, the vent and
        skirt bands, the rim: rings around it).
    coverage : float
        Share of the 12 sectors around the point that hold a fair share of those radial and
        ring edges (at least a quarter of an even share; 0..1): a canopy's structure runs all
        round its vent, one long edge through the point fills two sectors.
    """

    u_px: float
    v_px: float
    radial_fraction: float
    ring_fraction: float
    coverage: float

    @property
    def convergence(self) -> float:
        """How clearly a canopy is centred here: the radial and ring share times the coverage (0..1;
        random edges give about 0.25 times their coverage)."""
        return (self.radial_fraction + self.ring_fraction) * self.coverage


#: The structure map's channels, from BGR: luminance, and two colour differences (red minus blue,
#: green minus the mean of red and blue). Film grain is in the luminance; the fabric's colour, where
#: there is one, is in the differences, which grain leaves alone.
_CHANNELS = np.array([[0.114, 0.587, 0.299], [-1.0, 0.0, 1.0], [-0.5, 1.0, -0.5]], np.float32)


def _channels(image: NDArray[np.uint8]) -> list[NDArray[np.float32]]:
    """The structure map's channels of a BGR (or grey) image, float32 levels."""
    if image.ndim == 2:
        return [image.astype(np.float32)]
    return list(cv2.split(cv2.transform(image.astype(np.float32), _CHANNELS)))


def _channel_gradients(image: NDArray[np.uint8], blur_px: float, closing: NDArray[np.uint8]) -> list[tuple[NDArray, NDArray]]:
    """Per channel, the Sobel gradients after a closing (which removes the suspension lines crossing
    the gores: thin and dark, they run to the confluence, not to the vent) and a blur: ``blur_px``
    for the luminance, twice that for the colour differences (video keeps colour at half the
    resolution, and its compression blocks show there most)."""
    out = []
    for i, channel in enumerate(_channels(image)):
        channel = cv2.GaussianBlur(cv2.morphologyEx(channel, cv2.MORPH_CLOSE, closing), (0, 0), blur_px if i == 0 else 2 * blur_px)
        out.append((cv2.Sobel(channel, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(channel, cv2.CV_32F, 0, 1, ksize=3)))
    return out


class FilmNoise:
    """The film's noise in each channel of the structure map, measured on one whole frame.

    A frame is mostly sky, so the median size of a channel's gradient over it is its noise
    (a Gaussian's median absolute value is 0.6745 sigma), whatever made the noise: grain of
    any size, the scanner, compression. Measured for each way the map is made (scale, blur,
    closing) the first time it is asked for, on the same frame.

    Parameters
    ----------
    frame : ndarray, shape (height, width, 3) or (height, width), uint8
        A whole frame of the film (BGR or grey).
    """

    def __init__(self, frame: NDArray[np.uint8]):
        self._frame = frame
        self._sigmas: dict[tuple, tuple[float, ...]] = {}

    def sigmas(self, scale: int, blur_px: float, closing: NDArray[np.uint8]) -> tuple[float, ...]:
        """Gradient noise per channel (levels x Sobel gain) of the map made at 1/``scale`` size; 0 for a silent channel."""
        key = (scale, blur_px, closing.shape)
        if key not in self._sigmas:
            frame = self._frame
            if scale > 1:
                frame = cv2.resize(frame, (frame.shape[1] // scale, frame.shape[0] // scale), interpolation=cv2.INTER_AREA)
            sigmas = []
            floors = _quantization_sigmas(blur_px, closing.shape, frame.ndim)
            for (gx, gy), floor in zip(_channel_gradients(frame, blur_px, closing), floors):
                # a channel that never changes more than its 8-bit rounding does carries nothing (a
                # monochrome film's colour differences); no channel is trusted beyond its rounding
                # (a render without grain there, or compression that flattens the sky, would make its
                # smoothest shading look like edges)
                silent = float(np.percentile(np.abs(gx[::3, ::3]), 99.9)) <= 2 * floor
                sigmas.append(0.0 if silent else max(_gradient_sigma(gx, gy), floor))
            self._sigmas[key] = tuple(sigmas)
        return self._sigmas[key]

    @property
    def colour(self) -> bool:
        """Whether the film has colour (its colour-difference channels are not silent)."""
        return any(s > 0 for s in self.sigmas(1, 1.2, _LINE_CLOSING)[1:])


def _gradient_sigma(gx: NDArray[np.float32], gy: NDArray[np.float32]) -> float:
    """Robust standard deviation of a channel's gradient components (median absolute value / 0.6745)."""
    return float(np.median(np.abs(np.concatenate([gx[::3, ::3].ravel(), gy[::3, ::3].ravel()])))) / 0.6745


@functools.lru_cache(maxsize=16)
def _quantization_sigmas(blur_px: float, closing_shape: tuple[int, int], ndim: int) -> tuple[float, ...]:
    """Each channel's gradient noise from 8-bit rounding alone (uniform +-0.5 level per colour
    channel), through the same closing, blur and Sobel: the least noise a channel can have."""
    rng = np.random.default_rng(0)
    shape = (256, 256, 3) if ndim == 3 else (256, 256)
    rounding = (rng.uniform(-0.5, 0.5, shape) + 128).astype(np.float32)
    closing = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, closing_shape[::-1])
    return tuple(_gradient_sigma(gx, gy) for gx, gy in _channel_gradients(rounding, blur_px, closing))


#: The two structure maps: the luminance, and the colour (the two colour differences together).
MAPS = ("luma", "colour")


Gradients = tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float32]]


def structure_gradients(image: NDArray[np.uint8], noise: FilmNoise | None, scale: int, blur_px: float,
                        closing: NDArray[np.uint8], kind: str = "luma") -> Gradients:  # fmt: skip
    """The image's edges in the luminance or in the colour, in units of their own noise.

    Two maps, never mixed: a frame's luminance carries its structure at full resolution
    (and all of it on a monochrome film); its colour, where the fabric has one, survives
    grain that buries the luminance, but video keeps it at half resolution with
    compression blocks that the sky's noise does not show, so weighing the two by their
    noise would let those blocks drown the luminance. The colour map combines the two
    colour differences as Di Zenzo's multi-channel gradient (the direction and strength
    of the largest change of the channel vector), each divided by its noise.

    Parameters
    ----------
    image : ndarray, shape (h, w, 3) or (h, w), uint8
        A frame or part of one, already at 1/``scale`` size.
    noise : FilmNoise or None
        The film's noise; None measures it on ``image`` itself (a whole frame).
    scale, blur_px, closing
        How the map is made (the noise is measured the same way).
    kind : {"luma", "colour"}

    Returns
    -------
    gx, gy, magnitude : ndarray, shape (h, w), float32
        The gradient (its sign is arbitrary: an edge's orientation is what counts) and its
        size, in noise standard deviations (zeros for a film without that map).
    """
    noise = FilmNoise(image) if noise is None else noise
    sigmas = noise.sigmas(scale, blur_px, closing)
    wanted = (0,) if kind == "luma" else (1, 2)
    exx = eyy = exy = None
    for i, ((gx, gy), sigma) in enumerate(zip(_channel_gradients(image, blur_px, closing), sigmas)):
        if i not in wanted or sigma <= 0:
            continue
        gx, gy = gx * np.float32(1 / sigma), gy * np.float32(1 / sigma)
        exx = gx * gx if exx is None else exx + gx * gx
        eyy = gy * gy if eyy is None else eyy + gy * gy
        exy = gx * gy if exy is None else exy + gx * gy
    if exx is None:
        zero = np.zeros(image.shape[:2], np.float32)
        return zero, zero, zero
    half_diff = (exx - eyy) * np.float32(0.5)
    magnitude = np.sqrt((exx + eyy) * np.float32(0.5) + np.sqrt(half_diff * half_diff + exy * exy))
    angle = np.float32(0.5) * cv2.phase(2 * half_diff, 2 * exy)  # the dominant eigenvector's direction
    gx, gy = cv2.polarToCart(magnitude, angle)
    return gx, gy, magnitude


#: The closing that removes suspension lines from the full-size map (the half-size one uses the
#: vent fit's 3x3 :data:`CLOSING_3PX`).
_LINE_CLOSING = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
#: A vent found by its gores is taken as one when its :attr:`GoreVent.convergence` is at least this.
GORE_MIN_CONVERGENCE = 0.33
#: Edge strength, in noise standard deviations of the structure map, above which an edge takes part
#: (noise alone exceeds it on about one pixel in a thousand).
EDGE_SNR = 5.0


def converge_on_gores(image: NDArray[np.uint8], u: float, v: float, canopy_px: float, iterations: int = 20,
                      noise: FilmNoise | None = None, start_scale_px: float = 3.0) -> GoreVent | None:  # fmt: skip
    """Refine a vent guess to the point a canopy's radial edges converge on, in whichever structure
    map (luminance or colour, :func:`structure_gradients`) shows the canopy more clearly.

    See :func:`_converge` for the method and the parameters.
    """
    noise = FilmNoise(image) if noise is None else noise
    best = None
    for kind in MAPS if noise.colour else MAPS[:1]:
        found = _converge(image, u, v, canopy_px, iterations, noise, start_scale_px, kind)
        if found is not None and (best is None or found.convergence > best.convergence):
            best = found
    return best


def _converge(image: NDArray[np.uint8], u: float, v: float, canopy_px: float, iterations: int,
              noise: FilmNoise, start_scale_px: float, kind: str) -> GoreVent | None:  # fmt: skip
    """One structure map's convergence point near a guess (least squares on full pixels).

    Each gore edge is a line through the apex; the point closest to all edge lines within
    0.12-0.75 canopy radii of the current estimate (Cauchy-weighted, so edges that do not
    point at it, the rim and another canopy's gores, count little) is the next estimate.

    Parameters
    ----------
    image : ndarray, shape (height, width, 3) or (height, width), uint8
        BGR or grey frame (or a part of one, in its own pixels).
    u, v : float
        The guess, pixels.
    canopy_px : float
        Apparent canopy diameter there, pixels (0.625 of it either side of the guess is read).
    iterations : int
        Least-squares rounds at most (it stops once the point moves less than 0.01 px).
    noise : FilmNoise or None
        The film's noise (None: measured on ``image``, which must then be a whole frame).
    start_scale_px : float
        How far off the guess may be, pixels: the robust weights' first scale.

    Returns
    -------
    GoreVent or None
        None where fewer than 50 edge pixels are in reach (no canopy there).
    """
    radius = canopy_px / 2
    half = int(radius * 1.25) + 3
    h, w = image.shape[:2]
    x0, y0 = max(0, int(u) - half), max(0, int(v) - half)
    x1, y1 = min(w, int(u) + half + 1), min(h, int(v) + half + 1)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    gx, gy, magnitude = structure_gradients(image[y0:y1, x0:x1], noise, 1, 1.2, _LINE_CLOSING, kind)
    ys, xs = np.nonzero(magnitude > EDGE_SNR)
    if xs.size < 50:
        return None
    m = magnitude[ys, xs].astype(np.float64)
    nx, ny = gx[ys, xs] / m, gy[ys, xs] / m
    xs, ys = xs.astype(np.float64), ys.astype(np.float64)
    # each edge pixel gives two lines that pass through the centre of a canopy: its edge line if it is
    # a gore edge or a seam (nx x + ny y = nx xs + ny ys), its gradient line if it lies on a ring, a
    # ribbon, a band, the rim (-ny x + nx y = -ny xs + nx ys); the normal equations' terms per line
    along = nx * xs + ny * ys
    across = nx * ys - ny * xs
    edge_terms = np.stack([nx * nx, nx * ny, ny * ny, nx * along, ny * along], axis=1)
    ring_terms = np.stack([ny * ny, -nx * ny, nx * nx, -ny * across, nx * across], axis=1)
    cu, cv_ = u - x0, v - y0

    def solve(rings: bool, first_scale: float, rounds: int) -> tuple[float, float] | None:
        pu, pv = cu, cv_
        for i in range(rounds):
            dx, dy = xs - pu, ys - pv
            rho_sq = dx * dx + dy * dy
            # the Cauchy scale shrinks from the guess's own uncertainty to 1.5 px: lines through the
            # centre a guess lies off count, not only those that run past both
            scale = max(1.5, first_scale * 0.6**i)
            near = m * ((rho_sq > inner_sq) & (rho_sq < outer_sq))
            sums = (near / (1 + ((nx * dx + ny * dy) / scale) ** 2)) @ edge_terms
            if rings:
                round_ = m * ((rho_sq > inner_sq) & (rho_sq < rim_sq))
                sums = sums + (round_ / (1 + ((nx * dy - ny * dx) / scale) ** 2)) @ ring_terms
            a11, a12, a22, b1, b2 = sums.tolist()
            det = a11 * a22 - a12 * a12
            if det <= 1e-9:
                return None
            nu, nv = (a22 * b1 - a12 * b2) / det, (a11 * b2 - a12 * b1) / det
            moved = math.hypot(nu - pu, nv - pv)
            pu, pv = nu, nv
            if moved < 0.01 and scale == 1.5:
                break
        return pu, pv

    inner_sq, outer_sq, rim_sq = (0.12 * radius) ** 2, (0.75 * radius) ** 2, (1.2 * radius) ** 2
    # both kinds of line find the centre from a rough guess (a canopy's rings alone would draw the gore
    # lines' solution to wherever their tangents cross); the gore lines alone then finish it, being
    # exact under perspective, where a ring's normals pass only near its centre
    found = solve(True, start_scale_px, iterations)
    if found is None:
        return None
    cu, cv_ = found
    polished = solve(False, 1.5, iterations)
    if polished is not None and math.hypot(polished[0] - cu, polished[1] - cv_) < 3.0:
        cu, cv_ = polished
    dx, dy = xs - cu, ys - cv_
    rho = np.hypot(dx, dy)
    # scored out to past the rim, which is a ring round the vent on every canopy
    inside = (rho > 0.12 * radius) & (rho < 1.2 * radius)
    tolerance = 0.2 * np.maximum(rho, 1e-3)  # sin(11.5 deg)
    radial = inside & (rho < radius) & (np.abs(nx * dx + ny * dy) < tolerance)
    ring = inside & (np.abs(nx * dy - ny * dx) < 0.5 * tolerance)  # tighter: rings run past many points
    total = float(m[inside].sum())
    if total <= 0:
        return None
    either = radial | ring
    sector = ((np.arctan2(dy[either], dx[either]) + np.pi) / (2 * np.pi) * 12).astype(int) % 12
    strength = np.bincount(sector, weights=m[either], minlength=12)
    sectors = int(np.sum(strength >= 0.25 * strength.sum() / 12))
    return GoreVent(u_px=x0 + cu, v_px=y0 + cv_, radial_fraction=float(m[radial].sum()) / total,
                    ring_fraction=float(m[ring].sum()) / total, coverage=sectors / 12)  # fmt: skip


def find_vents_by_gores(image: NDArray[np.uint8], region: tuple[int, int, int, int],
                        canopy_px: float | Callable[[float, float], float], vent_px: float, max_vents: int = 4,
                        noise: FilmNoise | None = None) -> list[GoreVent]:  # fmt: skip
    """Vents in a region of a frame, found where the canopies' radial edges converge.

    The edges between gores of different colour or brightness, and the tapes on their
    seams, run straight to the vent (perspective keeps lines straight). On a half-size
    copy of the structure map (:func:`structure_gradients`: every channel, in units of
    its noise) every edge pixel votes along its edge line and along its gradient (the
    ribbons and bands are rings around the vent), 0.12 to 0.75 canopy radii either side;
    the vote peaks are refined on the full-size frame by
    :func:`converge_on_gores`. This needs neither a vent hole nor a template, so it finds
    vents the grain hides and a vent again after its canopy has turned.

    Parameters
    ----------
    image : ndarray, shape (height, width, 3) or (height, width), uint8
        BGR or grey frame.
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
    noise : FilmNoise or None
        The film's noise (None: measured on ``image``, a whole frame).

    Returns
    -------
    list of GoreVent
        Best (largest :attr:`~GoreVent.convergence`) first, one per 1.5 vent diameters.
    """
    noise = FilmNoise(image) if noise is None else noise
    size_at = canopy_px if callable(canopy_px) else (lambda u, v: float(canopy_px))
    h, w = image.shape[:2]
    x0, y0, x1, y1 = max(0, int(region[0])), max(0, int(region[1])), min(w, int(region[2])), min(h, int(region[3]))
    if x1 - x0 < 32 or y1 - y0 < 32:
        return []
    sizes = [size_at(x, y) for x in (x0, x1 - 1) for y in (y0, y1 - 1)]
    # votes on a copy at which the smallest canopy image in the region is 24 px or more across
    scale = int(max(1, min(8, min(sizes) / 24)))
    found: list[GoreVent] = []
    for pu, pv in vote_peaks(image, (x0, y0, x1, y1), max(sizes) / 2 / scale, scale, vent_px, 2 * max_vents + 2, noise):
        vent = converge_on_gores(image, pu, pv, size_at(pu, pv), noise=noise, start_scale_px=2.0 * scale + 2)
        if (vent is not None and x0 <= vent.u_px < x1 and y0 <= vent.v_px < y1
                and all(math.hypot(vent.u_px - f.u_px, vent.v_px - f.v_px) > 1.5 * vent_px for f in found)):  # fmt: skip
            found.append(vent)
    return sorted(found, key=lambda f: -f.convergence)


def vote_peaks(image: NDArray[np.uint8], area: tuple[int, int, int, int], radius: float, scale: int, vent_px: float,
                peaks: int, noise: FilmNoise) -> list[tuple[float, float]]:  # fmt: skip
    """Where edges vote for a canopy's centre, strongest first, full-size pixels (see :func:`find_vents_by_gores`).

    On the structure map at 1/``scale`` size every edge pixel votes along its edge line (a
    gore edge or a seam runs to the vent) and along its gradient (a ribbon or band is a
    ring around it), ``radius`` (a canopy's, in map pixels) times 0.12 to 0.75 either side.
    """
    x0, y0, x1, y1 = area
    if (x1 - x0) // scale < 16 or (y1 - y0) // scale < 16:
        return []
    small = image[y0:y1, x0:x1]
    if scale > 1:
        small = cv2.resize(small, ((x1 - x0) // scale, (y1 - y0) // scale), interpolation=cv2.INTER_AREA)
    sh, sw = small.shape[:2]
    # along an edge to 0.75 radii (a gore edge or seam runs to the vent), along a gradient to 1.1 (the rim
    # too is a ring about the vent: on a canopy of one colour it may be the only edge there is)
    along_edge = np.arange(0.12 * radius, 0.75 * radius, 1.0, dtype=np.float32)
    along_gradient = np.arange(0.12 * radius, 1.1 * radius, 1.0, dtype=np.float32)
    votes = np.zeros(sh * sw, np.float32)
    for kind in MAPS if noise.colour else MAPS[:1]:
        gx, gy, magnitude = structure_gradients(small, noise, scale, 0.8, CLOSING_3PX, kind)
        ys, xs = np.nonzero(magnitude > EDGE_SNR)
        if xs.size == 0:
            continue
        m = magnitude[ys, xs]
        nx, ny = gx[ys, xs] / m, gy[ys, xs] / m
        for ex, ey, reach in ((-ny, nx, along_edge), (nx, ny, along_gradient)):
            reach = np.concatenate([reach, -reach])
            px = np.rint(xs[:, None] + ex[:, None] * reach).astype(np.int32)
            py = np.rint(ys[:, None] + ey[:, None] * reach).astype(np.int32)
            inside = (px.view(np.uint32) < sw) & (py.view(np.uint32) < sh)  # negatives wrap to above the size
            votes += np.bincount((py * sw + px)[inside], minlength=sh * sw).astype(np.float32)
    votes = cv2.GaussianBlur(votes.reshape(sh, sw), (0, 0), 1.0)
    out: list[tuple[float, float]] = []
    separation = max(1, int(max(1.5 * vent_px / scale, radius / 2)))
    for _ in range(peaks):
        _, peak, _, (qx, qy) = cv2.minMaxLoc(votes)
        if peak <= 0:
            break
        cv2.circle(votes, (qx, qy), separation, 0.0, -1)
        out.append((x0 + qx * scale + (scale - 1) / 2, y0 + qy * scale + (scale - 1) / 2))
    return out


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

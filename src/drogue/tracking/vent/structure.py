"""A film's structure, whatever its look: its noise per channel, edge maps in units of that noise, where
a canopy's edges vote for its centre (the candidates :mod:`drogue.tracking.vent.symmetry` judges), and the
riser's darkness that tells one chute from another."""

from __future__ import annotations

import functools

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.tracking.vent.edge import CLOSING_3PX

#: A Gaussian's median absolute deviation in standard deviations (0.6745 sigma): the robust sigma of a
#: sample is its median absolute deviation over this.
MAD_PER_SIGMA = 0.6745

#: The structure map's channels, from BGR: luminance, and two colour differences (red minus blue,
#: green minus the mean of red and blue). Film grain is in the luminance; the fabric's colour, where
#: there is one, is in the differences, which grain leaves alone.
_CHANNELS = np.array([[0.114, 0.587, 0.299], [-1.0, 0.0, 1.0], [-0.5, 1.0, -0.5]], np.float32)


def channels(image: NDArray[np.uint8]) -> list[NDArray[np.float32]]:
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
    for i, channel in enumerate(channels(image)):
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
    return float(np.median(np.abs(np.concatenate([gx[::3, ::3].ravel(), gy[::3, ::3].ravel()])))) / MAD_PER_SIGMA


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


def structure_gradients(
    image: NDArray[np.uint8], noise: FilmNoise | None, scale: int, blur_px: float, closing: NDArray[np.uint8], kind: str = "luma"
) -> Gradients:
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


#: The closing (removing thin dark lines) of the map on which a film's colour is judged.
_LINE_CLOSING = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
#: Edge strength, in noise standard deviations of the structure map, above which an edge takes part
#: in the votes (noise alone exceeds it on about two pixels in a thousand: many fewer than a canopy's edges, and
#: in grain that buries the luminance a canopy's gores may be no stronger than 4-5).
EDGE_SNR = 3.5


def vote_peaks(
    image: NDArray[np.uint8], area: tuple[int, int, int, int], radii: tuple[float, float], scale: int, vent_px: float, peaks: int, noise: FilmNoise
) -> list[tuple[float, float]]:
    """Where edges vote for a canopy's centre, full-size pixels: ``peaks`` of the votes, strongest
    first, then ``peaks`` of their blob measure.

    On the structure map at 1/``scale`` size every edge pixel votes along its edge line (a
    gore edge or a seam runs to the vent) from 0.12 of the smallest canopy radius in the area
    to 0.75 of the largest (``radii``, map pixels), and along its gradient (a ribbon, a band,
    the rim: rings round the vent) to 1.1 of the largest, either side.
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
    along_edge = np.arange(0.12 * radii[0], 0.75 * radii[1], 1.0, dtype=np.float32)
    along_gradient = np.arange(0.12 * radii[0], 1.1 * radii[1], 1.0, dtype=np.float32)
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
    # a canopy's votes pile up in a compact peak; a long straight edge's (the capsule's rim, a cloud
    # bank's) along a ridge, whose crest can outvote a canopy. So peaks are taken both on the votes
    # and on the smaller curvature across them (a blob detector's measure), which a ridge lacks
    smooth = cv2.GaussianBlur(votes, (0, 0), max(1.5, 0.15 * radii[0]))
    dxx = cv2.Sobel(smooth, cv2.CV_32F, 2, 0, ksize=3)
    dyy = cv2.Sobel(smooth, cv2.CV_32F, 0, 2, ksize=3)
    dxy = cv2.Sobel(smooth, cv2.CV_32F, 1, 1, ksize=3)
    blobs = np.maximum(0.0, 0.5 * (-dxx - dyy) - np.sqrt(0.25 * (dxx - dyy) ** 2 + dxy * dxy))
    out: list[tuple[float, float]] = []
    separation = max(1, int(max(1.5 * vent_px / scale, radii[0] / 2)))
    for vote_map in (votes, blobs):
        for _ in range(peaks):
            _, peak, _, (qx, qy) = cv2.minMaxLoc(vote_map)
            if peak <= 0:
                break
            cv2.circle(vote_map, (qx, qy), separation, 0.0, -1)
            u, v = x0 + qx * scale + (scale - 1) / 2, y0 + qy * scale + (scale - 1) / 2
            if all(abs(u - a) + abs(v - b) > scale for a, b in out):
                out.append((u, v))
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

"""The gate weave, registered against what the frame shows fixed to the camera (a part of the vehicle, the gate's
edge in an overscanned transfer): each frame's shift on the film, measured and taken out of the vents before
angles are made. What TEMA and its peers call camera-motion compensation from fixed reference points.

Everything in a frame (the sky, the drogues, the vehicle in view) moves on the film with the weave; only what is
fixed to the camera does nothing else. Over a warm-up of :data:`WARMUP_FRAMES` frames, the fixed pixels are those
where the warm-up's mean image (each frame's median gain brought to the first's) has an edge above
:data:`EDGE_OVER_NOISE` times a sky pixel's frame-to-frame standard deviation, and the pixel's own standard deviation
stays under :data:`STEADY_NOISE` of that plus :data:`STEADY_PX` of its gradient (steady to a quarter pixel: a
drifting cloud's edge, a canopy's, moves far more); a few isolated pixels are dropped. Each frame's shift is then
one Lucas-Kanade fit of those pixels against the warm-up's mean, with the frame's gain and offset, and the weave is
that shift less its mean over the first :data:`REFERENCE_FRAMES` frames (the weave has no mean of its own).

Registered only when it can be trusted: enough fixed pixels, edges in more than one direction, and the fixed
pixels' two halves (left and right) agreeing frame by frame; otherwise nothing is taken out, and the reason is
kept (:attr:`WeaveRegistration.reason`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numpy as np
from numpy.typing import NDArray

#: Frames whose steadiness picks the fixed pixels (every other one is sampled).
WARMUP_FRAMES = 32
#: Frames whose mean shift is the weave's zero (the angles are written once it is known).
REFERENCE_FRAMES = 200
#: The blur the images are registered at, px (a Gaussian's sigma: the grain's own scale smoothed).
BLUR_PX = 1.2
#: A fixed pixel's edge, against a sky pixel's frame-to-frame standard deviation.
EDGE_OVER_NOISE = 4.0
#: A fixed pixel's own frame-to-frame standard deviation: this many sky pixels' plus STEADY_PX of its gradient.
STEADY_NOISE, STEADY_PX = 1.5, 0.25
#: The fewest fixed pixels to register against, and the smallest group of them kept.
MIN_PIXELS, MIN_GROUP = 500, 50
#: The most the fixed pixels' two halves may disagree (RMS over the warm-up), px.
MAX_HALVES_PX = 0.05
#: Lucas-Kanade steps a frame at most (each after the first warps the image by the shift so far).
STEPS = 2
#: The smallest ratio of the edges' weakest direction to their strongest (both directions pinned).
MIN_CONDITION = 0.05


@dataclass(frozen=True)
class FixedPixels:
    """The pixels registered against, in a box of the frame.

    Attributes
    ----------
    box : (int, int, int, int)
        Rows and columns ``y0, y1, x0, x1`` of the frame.
    mask : ndarray of bool, shape (y1 - y0, x1 - x0)
    template : ndarray of float32, shape (y1 - y0, x1 - x0)
        The warm-up's mean image, blurred, levels.
    design : ndarray, shape (P, 4)
        Per fixed pixel: the template's gradient (x, y), levels/px, 1, and the template's level (gain and offset).
    """

    box: tuple[int, int, int, int]
    mask: NDArray[np.bool_]
    template: NDArray[np.float32]
    design: NDArray[np.float64]
    normal: NDArray[np.float64] = field(init=False, repr=False)  # the least-squares fit's inverse normal matrix
    grid: tuple[NDArray[np.float32], NDArray[np.float32]] = field(init=False, repr=False)  # the box's pixel columns and rows

    def __post_init__(self) -> None:
        object.__setattr__(self, "normal", np.linalg.inv(self.design.T @ self.design))
        ys, xs = np.mgrid[0 : self.mask.shape[0], 0 : self.mask.shape[1]].astype(np.float32)
        object.__setattr__(self, "grid", (xs, ys))

    @property
    def pixels(self) -> int:
        return int(self.mask.sum())


def _grey(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    return cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image


def _blurred(image: NDArray) -> NDArray[np.float32]:
    return cv2.GaussianBlur(image.astype(np.float32), (0, 0), BLUR_PX)


def _gradient(image: NDArray[np.float32]) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    return cv2.Sobel(image, cv2.CV_32F, 1, 0, ksize=3) / 8, cv2.Sobel(image, cv2.CV_32F, 0, 1, ksize=3) / 8


class _SteadyStatistics:
    """The mean and standard deviation per pixel of blurred frames added one at a time, each frame's median gain
    brought to the first's (flicker out), without holding the frames."""

    def __init__(self) -> None:
        self.count, self.gain0 = 0, 0.0
        self.total: NDArray[np.float32] | None = None
        self.squares: NDArray[np.float32] | None = None

    def add(self, grey: NDArray[np.uint8]) -> None:
        blurred = _blurred(grey)
        gain = float(np.median(grey[::8, ::8])) or 1.0
        if self.total is None:
            self.gain0, self.total, self.squares = gain, np.zeros_like(blurred), np.zeros_like(blurred)
        blurred *= np.float32(self.gain0 / gain)
        self.total += blurred
        self.squares += blurred * blurred
        self.count += 1

    def mean_and_spread(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        mean = self.total / self.count
        return mean, np.sqrt(np.maximum(self.squares / self.count - mean * mean, 0.0))


def find_fixed_pixels(frames: list[NDArray[np.uint8]], statistics: _SteadyStatistics | None = None) -> tuple[FixedPixels | None, str]:
    """The pixels fixed to the camera in a warm-up's grey frames, or None and why not.

    Parameters
    ----------
    frames : list of ndarray, shape (H, W), uint8
        Consecutive frames (every other one is used).
    statistics : _SteadyStatistics, optional
        Those frames' statistics, gathered already as they came.
    """
    if statistics is None:
        statistics = _SteadyStatistics()
        for grey in frames[::2]:
            statistics.add(grey)
    mean, spread = statistics.mean_and_spread()
    gx, gy = _gradient(mean)
    edge = np.hypot(gx, gy)
    noise = float(np.median(spread))  # mostly sky: the frame-to-frame noise of a pixel that does not move
    fixed = (edge > EDGE_OVER_NOISE * noise) & (spread < STEADY_NOISE * noise + STEADY_PX * edge)
    border = 8
    fixed[:border], fixed[-border:], fixed[:, :border], fixed[:, -border:] = False, False, False, False
    count, labels, stats, _ = cv2.connectedComponentsWithStats(fixed.astype(np.uint8), connectivity=8)
    small = np.flatnonzero(stats[:, cv2.CC_STAT_AREA] < MIN_GROUP)
    fixed &= ~np.isin(labels, small[small > 0])
    if fixed.sum() < MIN_PIXELS:
        return None, f"no fixed feature in view ({int(fixed.sum())} steady edge pixels, {MIN_PIXELS} needed)"
    rows, cols = np.nonzero(fixed)
    y0, y1, x0, x1 = rows.min() - 2, rows.max() + 3, cols.min() - 2, cols.max() + 3
    mask, template = fixed[y0:y1, x0:x1], mean[y0:y1, x0:x1]
    design = np.column_stack([gx[y0:y1, x0:x1][mask], gy[y0:y1, x0:x1][mask], np.ones(int(mask.sum())), template[mask]]).astype(np.float64)
    strength = np.linalg.eigvalsh(design[:, :2].T @ design[:, :2])
    if strength[0] < MIN_CONDITION * strength[1]:
        return None, "the fixed feature's edges run one way only: its shift along them is not pinned"
    return FixedPixels((int(y0), int(y1), int(x0), int(x1)), mask, template.astype(np.float32), design), ""


def frame_shift(fixed: FixedPixels, grey: NDArray[np.uint8], pixels: NDArray[np.bool_] | None = None, boxed: bool = False) -> NDArray[np.float64]:
    """The frame's shift on the film against the fixed pixels' template, (dx, dy) px (the image content moved
    by +d), by Lucas-Kanade with the frame's gain and offset; ``pixels`` a subset of the fixed ones; ``grey`` the
    whole frame, or with ``boxed`` only the fixed pixels' box of it."""
    y0, y1, x0, x1 = fixed.box
    image = _blurred(grey if boxed else grey[y0:y1, x0:x1])
    design, normal = fixed.design, fixed.normal
    if pixels is not None:
        design = design[pixels]
        normal = np.linalg.inv(design.T @ design)
    xs, ys = fixed.grid
    d = np.zeros(2)
    for step in range(STEPS):
        warped = image if step == 0 else cv2.remap(image, xs + np.float32(d[0]), ys + np.float32(d[1]), cv2.INTER_LINEAR)
        residual = (warped - fixed.template)[fixed.mask]
        update = -(normal @ (design.T @ (residual if pixels is None else residual[pixels])))
        d += update[:2]
        if np.abs(update[:2]).max() < 1e-3:
            break
    return d


class WeaveRegistration:
    """Each frame's weave, from the frames fed in order: nothing until the warm-up has picked the fixed pixels
    (:func:`find_fixed_pixels`), then every frame's shift as it comes; the weave (the shift less its mean over the
    first :data:`REFERENCE_FRAMES`) is :meth:`weave_px` from then on, for every frame fed."""

    def __init__(self, warmup_frames: int = WARMUP_FRAMES, reference_frames: int = REFERENCE_FRAMES):
        self.warmup_frames, self.reference_frames = warmup_frames, reference_frames
        self._pending: list[NDArray[np.uint8]] = []
        self._statistics = _SteadyStatistics()
        self.fixed: FixedPixels | None = None
        self.reason = ""
        self.decided = False
        self._shifts: list[NDArray[np.float64]] = []
        self._zero: NDArray[np.float64] | None = None  # the mean shift over the reference's frames, once they are in
        self.halves_px = float("nan")

    def feed(self, image: NDArray[np.uint8]) -> None:
        """The next frame (BGR or grey)."""
        if not self.decided:
            grey = _grey(image)
            if len(self._pending) % 2 == 0:
                self._statistics.add(grey)
            self._pending.append(grey)
            if len(self._pending) >= self.warmup_frames:
                self._decide()
            return
        if self.fixed is not None:
            y0, y1, x0, x1 = self.fixed.box
            self._shifts.append(frame_shift(self.fixed, _grey(image[y0:y1, x0:x1]), boxed=True))

    def end_of_film(self) -> None:
        """Decide with the frames there are, if the film ended within the warm-up."""
        if not self.decided:
            self._decide()

    def _decide(self) -> None:
        frames, self._pending = self._pending, []
        self.decided = True
        if len(frames) < 8:
            self.reason = f"a film of {len(frames)} frames is too short to find what is fixed to the camera"
            return
        fixed, self.reason = find_fixed_pixels(frames, self._statistics)
        self._statistics = _SteadyStatistics()  # its sums freed
        if fixed is None:
            return
        columns = np.nonzero(fixed.mask)[1]
        left = columns < np.median(columns)
        shifts, apart = [], []
        for grey in frames:
            shifts.append(frame_shift(fixed, grey))
            apart.append(frame_shift(fixed, grey, left) - frame_shift(fixed, grey, ~left))
        disagreement = float(np.sqrt(np.mean(np.square(apart)) / 2))  # each half's own, of the difference's two
        if disagreement > MAX_HALVES_PX:
            self.reason = f"the fixed feature's two halves disagree by {disagreement:.3f} px (more than {MAX_HALVES_PX} px): not one rigid feature"
            return
        self.fixed, self._shifts = fixed, shifts
        self.halves_px = disagreement

    @property
    def registered(self) -> bool:
        """Whether a fixed feature is registered against (once decided)."""
        return self.fixed is not None

    def known(self, frames_fed: int, ended: bool = False) -> int:
        """How many of the frames fed have their weave settled (all once the reference's frames are in, or the
        film has ended; all, at once, where nothing is registered)."""
        if not self.decided:
            return 0
        if self.fixed is None or ended or len(self._shifts) >= self.reference_frames:
            return frames_fed
        return 0

    def weave_px(self, first: int, stop: int) -> NDArray[np.float64]:
        """The weave of frames ``first`` to ``stop - 1``, shape (n, 2), px (zeros where nothing is registered)."""
        if self.fixed is None:
            return np.zeros((stop - first, 2))
        if self._zero is None or len(self._shifts) < self.reference_frames:  # settled once the reference's frames are in
            self._zero = np.mean(self._shifts[: self.reference_frames], axis=0)
        return np.asarray(self._shifts[first:stop]) - self._zero

    def record(self) -> dict:
        """What the run file's metadata says of it."""
        if self.fixed is None:
            return {"registered": False, "reason": self.reason or "not decided"}
        shifts = np.asarray(self._shifts)
        return {
            "registered": True,
            "fixed_pixels": self.fixed.pixels,
            "box_px": list(self.fixed.box),
            "halves_disagree_px": round(self.halves_px, 4),
            "weave_rms_px": [round(float(v), 4) for v in np.sqrt(np.mean(np.square(shifts - shifts[: self.reference_frames].mean(axis=0)), axis=0))],
            "reference_frames": min(self.reference_frames, len(shifts)),
        }

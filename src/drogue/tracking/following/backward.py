"""The forward-backward check: each finished segment of the forward track tracked backwards on crops kept from the
forward pass; their disagreement per frame shows drift and lock-on to the wrong thing."""

from __future__ import annotations

import sys
from collections.abc import Generator
from dataclasses import replace

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.tracking.status import MEASURED
from drogue.tracking.vent.correlate import TrackerSettings, VentTracker


class CropStore:
    """Grey crops around each forward estimate, kept for the backward pass (a few MB, not the film)."""

    def __init__(self, half: int, size: tuple[int, int]):
        self.half = half
        self.size = size  # (width, height) of the frames
        self.crops: list[list[tuple[int, int, NDArray[np.uint8]] | None]] = []

    def add(self, image: NDArray[np.uint8], positions: list[tuple[float, float] | None]) -> None:
        row = []
        for pos in positions:
            if pos is None or not np.isfinite(pos[0]):
                row.append(None)
                continue
            x0, y0 = int(round(pos[0])) - self.half, int(round(pos[1])) - self.half
            crop = image[max(0, y0) : y0 + 2 * self.half + 1, max(0, x0) : x0 + 2 * self.half + 1]
            crop = cv2.cvtColor(crop, cv2.COLOR_BGR2GRAY) if crop.ndim == 3 else crop.copy()
            row.append((max(0, x0), max(0, y0), crop))
        self.crops.append(row)


#: Frames per backward-pass segment: each segment is tracked backwards, from its last frame, a few
#: steps per frame while the forward pass tracks the next one.
FB_SEGMENT_FRAMES = 100


def backward_pass(
    u_px: NDArray,
    v_px: NDArray,
    measured: NDArray,
    crops: list,
    size: tuple[int, int],
    settings: TrackerSettings,
    geometries: list | None = None,
    stride: int = 1,
) -> NDArray[np.float64]:
    """Track each vent backwards from its last measured frame on stored crops; |forward - backward| per frame.

    The backward pass is the same tracker started afresh from the segment's last
    frame: a forward track that locked onto the wrong thing, or crept, shows as
    disagreement (a correlation-only backward pass was tried: its own creep, up to
    3 px over 400 frames, would be reported as the forward track's).

    Parameters
    ----------
    u_px, v_px : ndarray, shape (C, n)
        The forward track over the segment.
    measured : ndarray of bool, shape (C, n)
    crops : list of n lists of C (x0, y0, crop) or None
    size : (width, height) of the frames
    stride : int
        Frames per backward step.

    Returns
    -------
    ndarray, shape (C, n)
        Pixels; NaN where either pass has no measurement (and between strides).
    """
    steps = _backward_steps(u_px, v_px, measured, crops, size, settings, geometries, stride)
    while True:
        try:
            next(steps)
        except StopIteration as done:
            return done.value


def _backward_steps(
    u_px: NDArray,
    v_px: NDArray,
    measured: NDArray,
    crops: list,
    size: tuple[int, int],
    settings: TrackerSettings,
    geometries: list | None,
    stride: int,
) -> Generator[None, None, NDArray[np.float64]]:
    """:func:`backward_pass` one tracker step at a time: yields after each step, returns the errors."""
    C, n = u_px.shape
    error = np.full((C, n), np.nan)
    for c in range(C):
        indices = np.nonzero(measured[c])[0]
        if indices.size < 3 or crops[int(indices[-1])][c] is None:
            continue
        last = int(indices[-1])
        # the crops hold the vent's neighbourhood, not the whole canopy: no canopy anchor
        tracker = VentTracker(
            f"chute{c + 1}",
            replace(settings, canopy_anchor=replace(settings.canopy_anchor, after_frames=sys.maxsize)),
            geometry=geometries[c] if geometries else None,
        )

        full = np.zeros((size[1], size[0]), np.uint8)  # one frame-sized canvas, only the crop's area rewritten
        written: list[tuple[slice, slice]] = []

        def canvas(f: int) -> NDArray[np.uint8] | None:
            item = crops[f][c]
            if item is None:
                return None
            if written:
                full[written.pop()] = 0
            x0, y0, crop = item
            area = (slice(y0, y0 + crop.shape[0]), slice(x0, x0 + crop.shape[1]))
            full[area] = crop
            written.append(area)
            return full

        # the forward track's motion into the last frame predicts the first backward step
        before = int(indices[-2])
        tracker.start(
            canvas(last), last, float(u_px[c, last]), float(v_px[c, last]), previous=(before, float(u_px[c, before]), float(v_px[c, before]))
        )
        error[c, last] = 0.0
        for f in range(last - stride, -1, -stride):
            image = canvas(f)
            if image is None or not measured[c, f]:
                continue
            sample = tracker.step(image, f)
            if sample.status in MEASURED:
                error[c, f] = float(np.hypot(sample.u_px - u_px[c, f], sample.v_px - v_px[c, f]))
            yield
    return error


class BackwardPasses:
    """The backward pass of each finished segment, run a few steps per forward frame.

    Interleaved with the forward pass in the same thread: the decoder already keeps
    both cores busy, so a worker process would only add its start-up (a third of a
    second of imports) and the pickling of the crops; spread evenly over the next
    segment, the steps never hold up the decoder either.
    """

    def __init__(self, settings: TrackerSettings, geometries: list, size: tuple[int, int], stride: int):
        self._settings, self._geometries, self._size, self._stride = settings, geometries, size, stride
        # steps per forward frame: a segment's backward steps done within the next segment
        self._steps_per_frame = int(np.ceil(len(geometries) / stride)) + 1
        self._pending: list[tuple[int, Generator]] = []
        self._results: list[tuple[int, NDArray[np.float64]]] = []

    def submit(self, start: int, rows: list, crops: list) -> None:
        """Queue the segment of ``rows`` (per frame, per chute (u, v, sigma, score, psr, status)) from frame ``start``."""
        data = np.array(rows, dtype=np.float64)  # (n, C, 6)
        status = data[:, :, 5].T.astype(np.int64)
        measured = np.isin(status, MEASURED)
        steps = _backward_steps(
            data[:, :, 0].T.copy(), data[:, :, 1].T.copy(), measured, list(crops), self._size, self._settings, self._geometries, self._stride
        )
        self._pending.append((start, steps))

    def advance(self, steps: int | None = None) -> None:
        """Run a forward frame's share of the pending steps (all of them with ``steps=-1``)."""
        budget = self._steps_per_frame if steps is None else steps
        while self._pending and budget != 0:
            start, generator = self._pending[0]
            try:
                next(generator)
                budget -= 1
            except StopIteration as done:
                self._results.append((start, done.value))
                self._pending.pop(0)

    def collect(self, error: NDArray[np.float64], finish: bool = True) -> NDArray[np.float64]:
        """Fill ``error`` (C, F) with the segments' results, finishing the pending ones first
        (or leaving them NaN: ``finish=False``, for a partial run)."""
        if finish:
            self.advance(-1)
        error = error.copy()
        for start, segment in self._results:
            error[:, start : start + segment.shape[1]] = segment
        return error

"""Films transferred with pulldown: repeated frames found and dropped, combed frames found and deinterlaced.

A high-speed film is digitized one film frame per video frame, but a transfer made for video
(24 frames/s to 29.97) repeats frames (progressive pulldown: A B B C D) or fields (2:3 field
pulldown: A/A B/B B/C C/D D/D, two of every five frames *combed*, their two fields from
different film frames). Counting video frames as film frames then runs film time 25 % too
slowly and tracks every repeated frame twice.

:func:`scan_pulldown` reads the film once, before it is tracked, and finds

- repeated frames: a frame whose change from the one before is below a quarter of the
  film's median frame-to-frame change (the repeat of a frame is the same picture, its grain
  and all) at the phase of a cadence one in five frames, or below a tenth of it anywhere
  (an H.264 scan's quiet frames change by a fifth, at no phase: :func:`progressive_repeats`);
  they are dropped from the track and listed;
- combed frames: a frame one of whose fields repeats the previous frame's same field while
  the other does not (the B/C of a 2:3 cadence), and the frame after it when the cadence is
  regular (C/D).

With ``deinterlace``, every frame is replaced by its top field, its other lines interpolated
(:func:`~drogue.tracking.frames.video.top_field`): the combed B/C becomes B again, a repeat that is dropped, and C/D becomes
C, so a 2:3 film yields each film frame once, at half the vertical resolution.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.tracking.frames.video import DUPLICATE_RATIO

#: A frame changing less than this fraction of the film's median frame-to-frame change repeats the one before.
REPEAT_RATIO = 0.25
#: A field changing less than this fraction of its frame's other field repeats the previous frame's field.
FIELD_REPEAT_RATIO = 0.35
#: The 2:3 pulldown's cycle, in video frames (4 film frames in 5 video frames).
PULLDOWN_CYCLE = 5


@dataclass(frozen=True)
class Pulldown:
    """What a scan of a film found.

    Attributes
    ----------
    video_frames : int
        Frames in the movie.
    repeated_frames : tuple of int
        Video frames that repeat the frame before (dropped from the track).
    combed_frames : tuple of int
        Video frames whose two fields come from different film frames.
    deinterlaced : bool
        Whether the scan (and the track) took each frame's top field.
    film : str
        The film scanned (for messages).
    """

    video_frames: int
    repeated_frames: tuple[int, ...]
    combed_frames: tuple[int, ...]
    deinterlaced: bool = False
    film: str = ""

    @property
    def film_frames(self) -> int:
        """Film frames the movie holds once its repeats are dropped."""
        return self.video_frames - len(self.repeated_frames)

    def warnings(self) -> list[str]:
        """One line for combed frames left as they are (not deinterlaced)."""
        if self.combed_frames and not self.deinterlaced:
            first = ", ".join(str(f) for f in self.combed_frames[:5])
            return [
                f"{self.film}: {len(self.combed_frames)} of {self.video_frames} frames are interlaced (combed: a field pulldown; "
                f"frames {first}...): their two fields are different film frames; --deinterlace tracks each frame's top field"
            ]
        return []

    def as_dict(self) -> dict:
        return {
            "video_frames": self.video_frames,
            "repeated_frames": list(self.repeated_frames),
            "combed_frames": list(self.combed_frames),
            "deinterlaced": self.deinterlaced,
        }


def _fields(image: NDArray[np.uint8], rows: int = 16) -> tuple[NDArray[np.int16], NDArray[np.int16]]:
    """Samples of the top and the bottom field: ``rows`` pairs of adjacent lines spread over the frame,
    every 4th pixel, the green channel (grey for a grey film)."""
    step = max(2, (image.shape[0] // rows) & ~1)
    y = np.arange(step // 2 & ~1, image.shape[0] - 1, step)
    plane = image[..., 1] if image.ndim == 3 else image
    return plane[y, ::4].astype(np.int16), plane[y + 1, ::4].astype(np.int16)


def scan_pulldown(path: str | os.PathLike, deinterlace: bool = False, progress: Callable[[int, int], None] | None = None) -> Pulldown:
    """Read a film once and find its repeated and its combed frames (see the module's text).

    Parameters
    ----------
    path : path
    deinterlace : bool
        Judge repeats on each frame's top field (what the track then sees).
    progress : callable(done, total), optional
    """
    capture = cv2.VideoCapture(str(path))
    total = max(0, int(capture.get(cv2.CAP_PROP_FRAME_COUNT)))
    top_change, bottom_change = [np.nan], [np.nan]
    previous = None
    n = 0
    try:
        while True:
            ok, image = capture.read()
            if not ok or image is None:
                break
            fields = _fields(image)
            if previous is not None:
                top_change.append(float(np.mean(np.abs(fields[0] - previous[0]))))
                bottom_change.append(float(np.mean(np.abs(fields[1] - previous[1]))))
            previous = fields
            n += 1
            if progress is not None and n % 25 == 0:
                progress(n, total)
    finally:
        capture.release()
    top, bottom = np.asarray(top_change), np.asarray(bottom_change)
    typical = float(np.nanmedian((top + bottom) / 2)) if n > 2 else 0.0
    if not typical > 0:
        return Pulldown(n, (), (), deinterlace, str(path))
    cadence = field_cadence(top, bottom)
    if cadence is None:  # progressive: a repeated frame is the same picture, both its fields unchanged
        repeated = progressive_repeats((top + bottom) / 2 / typical)
        return Pulldown(n, tuple(int(k) for k in repeated), (), deinterlace, str(path))
    combed_phase, top_repeat_phase = cadence
    frames = np.arange(n)
    combed = frames[(frames % PULLDOWN_CYCLE == combed_phase) | (frames % PULLDOWN_CYCLE == (combed_phase + 1) % PULLDOWN_CYCLE)]
    # a deinterlaced track sees each frame's top field: the frames whose top field repeats the previous one's are repeats
    repeated = frames[(frames % PULLDOWN_CYCLE == top_repeat_phase) & (frames > 0)] if deinterlace else np.empty(0, int)
    return Pulldown(n, tuple(int(k) for k in repeated), tuple(int(k) for k in combed), deinterlace, str(path))


def progressive_repeats(change: NDArray[np.float64]) -> NDArray[np.intp]:
    """The repeated frames of a progressive transfer, from each frame's change over the film's median (``change``).

    A pulldown repeats in its cadence, one frame in :data:`PULLDOWN_CYCLE`: where half the cycles or more have a frame
    below :data:`REPEAT_RATIO` at one phase, those are the repeats (a repeat re-encoded from an H.264 scan changes by up
    to a quarter of the median); elsewhere, and with no cadence at all, only a frame below the decoder's own
    :data:`~drogue.tracking.frames.video.DUPLICATE_RATIO` is (an H.264 scan's quiet frames change by a fifth of the median, at
    no phase in particular).
    """
    frames = np.arange(change.size)
    with np.errstate(invalid="ignore"):
        low = change < REPEAT_RATIO
        repeated = change < DUPLICATE_RATIO
    cycles = change.size // PULLDOWN_CYCLE
    if cycles:
        counts = [int(low[p::PULLDOWN_CYCLE].sum()) for p in range(PULLDOWN_CYCLE)]
        phase = int(np.argmax(counts))
        if counts[phase] >= max(2, cycles / 2):
            repeated |= low & (frames % PULLDOWN_CYCLE == phase)
    return np.nonzero(repeated)[0]


def field_cadence(top_change: NDArray[np.float64], bottom_change: NDArray[np.float64]) -> tuple[int, int] | None:
    """The phase of a 2:3 field pulldown in a film, or None if it has none.

    In A/A B/B B/C C/D D/D (top field first) the top field repeats the previous frame's at B/C
    and the bottom field at D/D, two frames later; a bottom-field-first transfer has them the
    other way round. Each frame's top and bottom field changes are compared within the frame
    (its two fields share its compression) as the log of their ratio, averaged over every
    cycle at each of the five phases: a pulldown shows one phase well below zero (a field
    repeats) and the phase two frames later well above, or the reverse.

    Returns
    -------
    (int, int) or None
        The phase (frame index mod 5) of the first combed frame (B/C; C/D follows it), and
        the phase of the frames whose top field repeats the previous frame's.
    """
    if top_change.size < 3 * PULLDOWN_CYCLE:
        return None
    with np.errstate(divide="ignore", invalid="ignore"):
        log_ratio = np.log((top_change + 1e-6) / (bottom_change + 1e-6))
    means = [float(np.nanmean(log_ratio[p::PULLDOWN_CYCLE])) for p in range(PULLDOWN_CYCLE)]
    threshold = float(np.log(1 / FIELD_REPEAT_RATIO)) / 2  # a field repeating: its change a fraction of the other's
    for p in range(PULLDOWN_CYCLE):
        later = (p + 2) % PULLDOWN_CYCLE
        others = [means[q] for q in range(PULLDOWN_CYCLE) if q not in (p, later)]
        if max(abs(m) for m in others) > threshold:
            continue
        if means[p] < -threshold and means[later] > threshold:  # top field first: B/C's top repeats, then D/D's bottom
            return p, p
        if means[p] > threshold and means[later] < -threshold:  # bottom field first: C/B's bottom repeats, then D/D's top
            return p, later
    return None

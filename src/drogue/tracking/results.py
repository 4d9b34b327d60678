"""The tracks of a film as records: one chute's sample on a frame (:class:`VentRow`), as the
pipeline collects them, and the correlate stage's result for the whole film (:class:`FilmTrack`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from drogue.tracking.frames.telecine import Pulldown
from drogue.tracking.frames.video import DecodeReport
from drogue.tracking.status import MEASURED, Status


class VentRow(NamedTuple):
    """One chute's sample on one frame, as collected (distorted film pixels unless frames were undistorted)."""

    u_px: float
    v_px: float
    sigma_px: float
    score: float
    psr: float
    status: int

    @classmethod
    def lost(cls) -> VentRow:
        """Not measured and not looked for yet (before the start): nothing extrapolated."""
        return cls(np.nan, np.nan, np.nan, np.nan, np.nan, int(Status.LOST))

    @classmethod
    def of(cls, sample) -> VentRow:
        """A tracker's :class:`~drogue.tracking.vent.correlate.Sample` as a row."""
        return cls(sample.u_px, sample.v_px, sample.sigma_px, sample.score, sample.psr, int(sample.status))

    @property
    def measured(self) -> bool:
        return self.status in MEASURED


@dataclass
class FilmTrack:
    """The correlate stage's result for one film: every frame, every chute.

    Arrays are (C, F) for C chutes and F frames; pixels are distorted film pixels.
    """

    chute_names: tuple[str, ...]
    frame: NDArray[np.int64]
    film_time_s: NDArray[np.float64]
    u_px: NDArray[np.float64]
    v_px: NDArray[np.float64]
    sigma_px: NDArray[np.float64]
    score: NDArray[np.float64]
    psr: NDArray[np.float64]
    status: NDArray[np.int64]
    fb_error_px: NDArray[np.float64]
    rekeys: list[int]
    decode: DecodeReport
    partial_reason: str = ""
    pulldown: Pulldown | None = None
    warnings: list[str] = field(default_factory=list)  # what the track found doubtful about its inputs (one line each)

    @property
    def measured(self) -> NDArray[np.bool_]:
        """(C, F): the vent was measured (tracked or re-acquired)."""
        return np.isin(self.status, MEASURED)


def dropped_frames(track: FilmTrack, ratio: float = 1.7, min_step_px: float = 1.0) -> list[int]:
    """Frames preceded by a missing exposure: every measured vent jumps into them by about twice its usual step."""
    steps = np.hypot(np.diff(track.u_px, axis=1), np.diff(track.v_px, axis=1))  # (C, F-1), step into frame i+1
    valid = track.measured[:, 1:] & track.measured[:, :-1]
    F = steps.shape[1]
    found = []
    for i in range(2, F - 2):
        votes = []
        for c in range(steps.shape[0]):
            around = [steps[c, j] for j in (i - 2, i - 1, i + 1, i + 2) if valid[c, j]]
            if valid[c, i] and len(around) >= 3:
                usual = float(np.median(around))
                votes.append(usual > min_step_px / ratio and steps[c, i] > ratio * usual and steps[c, i] > min_step_px)
        if votes and all(votes):
            found.append(i + 1)
    return found


def assemble(names, rows, fps, options, report, rekeys, partial, first_frame: int = 0) -> FilmTrack:
    data = np.array(rows, dtype=np.float64)  # (F, C, 6)
    frame = first_frame + np.arange(data.shape[0])
    return FilmTrack(
        chute_names=names,
        frame=frame,
        film_time_s=options.film_start_s + frame / fps,
        u_px=data[:, :, 0].T.copy(),
        v_px=data[:, :, 1].T.copy(),
        sigma_px=data[:, :, 2].T.copy(),
        score=data[:, :, 3].T.copy(),
        psr=data[:, :, 4].T.copy(),
        status=data[:, :, 5].T.astype(np.int64),
        fb_error_px=np.full((len(names), frame.size), np.nan),
        rekeys=rekeys,
        decode=report,
        partial_reason=partial,
    )

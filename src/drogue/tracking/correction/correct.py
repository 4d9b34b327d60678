"""A track corrected by hand: the tracker re-run from hand marks, forwards and backwards, so that it passes
through every mark, the rest of the track kept as it was.

From each new mark's frame the film's trackers (:class:`~drogue.tracking.following.trackers.FilmTracking`: every chute,
with the identity guard and the re-acquisition of lost vents) start again, the marked chutes on their marks
and the others where the track had them, and run forwards and backwards. A re-track in one direction ends

* before the chute's next mark (that mark's own re-track goes on from there), or
* once it has rejoined the track it corrects: agreeing with it for :data:`JOIN_FRAMES` frames in a row
  (both measured within ``max(AGREE_PX, 3 sigma)`` of each other, or both not measured); from there on
  the track is kept as it was (correcting one frame of a long film re-tracks a few dozen frames); not
  forwards from a mark that found the track measuring something else (its tracker remembered what it
  wrongly held, and may find it again after its next loss), or
* at the film's end.

Where a canopy the re-track has lost may stand in front of the vent (:func:`may_be_covered`), the vent
counts as lost there.

Between two marks the re-track forwards from the earlier and the one backwards from the later are
joined frame by frame: where both measure a vent and agree, their inverse-variance mean; where they
disagree, the one that started nearer (a tracker that takes the wrong thing does so at a distance from
where it was put right); where one of them measures it, that one. The track's own rows stay where a
re-track only coasts (no confident match) beside the track's vent, and wherever the re-track had lost
the vent since its mark (what it finds after that it finds by the re-acquisition the track has too),
unless that mark found the track measuring something else (a wrong start, a swap): then the
re-track's stands until it rejoins. On a marked frame the marked vent
is the mark (status ``marked``, the mark's own sigma). The two re-tracks' disagreement is the frames'
forward-backward error.

This module works on arrays and a frame source (the core); :mod:`drogue.tracking.correction.retrack` reads the
film and the earlier run file and writes the corrected one (the edge).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera
from drogue.tracking.correction.marks import Mark
from drogue.tracking.following.trackers import FilmTracking, Start
from drogue.tracking.options import TrackOptions
from drogue.tracking.results import FilmTrack, VentRow
from drogue.tracking.status import MEASURED, Status
from drogue.vehicle import Vehicle

#: Frames in a row a re-track must agree with the track it corrects before it hands back to it.
JOIN_FRAMES = 8
#: Two positions of a vent closer than this (or than 3 of their joint sigmas) agree, pixels.
AGREE_PX = 1.0
#: A re-track coasting (predicting) within this of the track's measured vent keeps the track's, pixels.
COAST_AGREE_PX = 3.0
#: How far a canopy the re-track has lost may have moved in the image since the track last measured it, pixels a frame.
LOST_CANOPY_PX_PER_FRAME = 2.0
#: A mark further than this many of its joint sigmas from the tracker's vent is reported.
FAR_SIGMAS = 3.0
#: Frames decoded at a time by a re-track (a backward one reads a chunk, then steps through it in reverse): the
#: first chunk's, and the most (each chunk twice the last).
FIRST_CHUNK_FRAMES = 12
CHUNK_FRAMES = 48

#: film frames first..last (inclusive) as the tracker sees them (undistorted where frames are)
FrameSource = Callable[[int, int], list[NDArray[np.uint8]]]


@dataclass(frozen=True)
class MarkReport:
    """What one mark did.

    Attributes
    ----------
    mark : Mark
    tracker_u_px, tracker_v_px : float
        Where the track had the vent on the mark's frame (NaN: not measured), film pixels.
    distance_px : float
        From there to the mark (NaN where the track did not measure the vent).
    sigmas : float
        That distance in the joint sigma of track and mark.
    far : bool
        Further than :data:`FAR_SIGMAS` sigmas, or the track had not measured the vent.
    changed_frames : (int, int) or None
        The first and last frame the correction around this mark changed (None: none).
    changed_count : int
        Frames changed there (a vent moved by more than ``max(AGREE_PX, 3 sigma)``, or measured where it was
        not, or no longer measured).
    """

    mark: Mark
    tracker_u_px: float
    tracker_v_px: float
    distance_px: float
    sigmas: float
    far: bool
    changed_frames: tuple[int, int] | None = None
    changed_count: int = 0

    def as_dict(self) -> dict:
        return {
            "mark": self.mark.as_dict(),
            "tracker_u_px": self.tracker_u_px,
            "tracker_v_px": self.tracker_v_px,
            "distance_px": self.distance_px,
            "sigmas": self.sigmas,
            "far": self.far,
            "changed_frames": list(self.changed_frames) if self.changed_frames else None,
            "changed_count": self.changed_count,
        }


@dataclass
class Correction:
    """A track corrected from hand marks.

    Attributes
    ----------
    track : FilmTrack
        The whole corrected track (tracker pixels, as the input's).
    retracked : ndarray of bool, shape (F,)
        Frames a re-track ran on.
    fb_error_px : ndarray, shape (C, F)
        On the re-tracked frames, the forward and backward re-tracks' disagreement (NaN where not both).
    reports : list of MarkReport
        One per new mark.
    """

    track: FilmTrack
    retracked: NDArray[np.bool_]
    fb_error_px: NDArray[np.float64]
    reports: list[MarkReport] = field(default_factory=list)

    @property
    def far(self) -> list[MarkReport]:
        return [r for r in self.reports if r.far]


def _agrees(a: VentRow, b_measured: bool, bu: float, bv: float, bsigma: float) -> bool:
    if a.measured != b_measured:
        return False
    if not a.measured:
        return True
    joint = math.hypot(a.sigma_px if math.isfinite(a.sigma_px) else 0.0, bsigma if math.isfinite(bsigma) else 0.0)
    return math.hypot(a.u_px - bu, a.v_px - bv) <= max(AGREE_PX, 3 * joint)


def _frames_in(source: FrameSource, first: int, stop: int, step: int) -> Iterator[tuple[int, NDArray[np.uint8]]]:
    """Frames first, first + step, ... up to ``stop`` (exclusive), decoded a chunk at a time: the first chunk of
    :data:`FIRST_CHUNK_FRAMES` (most re-tracks rejoin the track within it), each next one twice as long, up to
    :data:`CHUNK_FRAMES`. The next chunk is decoded in a thread while this one is tracked (the decoder lets go of
    the interpreter), as the whole track's frames are."""

    def chunk(f: int, size: int) -> tuple[list[int], object] | None:
        if f == stop:
            return None
        if step > 0:
            last = min(stop - 1, f + size - 1)
            return list(range(f, last + 1)), pool.submit(source, f, last)
        low = max(stop + 1, f - size + 1)
        return list(range(f, low - 1, -1)), pool.submit(lambda: list(reversed(source(low, f))))

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="retrack-decoder") as pool:
        size = FIRST_CHUNK_FRAMES
        pending = chunk(first, size)
        while pending is not None:
            frames, images = pending
            size = min(CHUNK_FRAMES, 2 * size)
            pending = chunk(frames[-1] + step, size)  # decoded while these are tracked
            yield from zip(frames, images.result())


class TrackRows:
    """The track being corrected, as arrays (C, F)."""

    def __init__(self, track: FilmTrack):
        self.u, self.v, self.sigma = track.u_px.copy(), track.v_px.copy(), track.sigma_px.copy()
        self.score, self.psr, self.status = track.score.copy(), track.psr.copy(), track.status.copy()
        self._measured_frames: dict[int, NDArray[np.intp]] = {}  # per chute, sorted; dropped when its rows change

    def measured(self, c: int, f: int) -> bool:
        return int(self.status[c, f]) in MEASURED

    def row(self, c: int, f: int) -> VentRow:
        return VentRow(self.u[c, f], self.v[c, f], self.sigma[c, f], self.score[c, f], self.psr[c, f], int(self.status[c, f]))

    def set(self, c: int, f: int, row: VentRow) -> None:
        self.u[c, f], self.v[c, f], self.sigma[c, f], self.score[c, f], self.psr[c, f], self.status[c, f] = row
        self._measured_frames.pop(c, None)

    def nearest_measured(self, c: int, f: int) -> int | None:
        """The frame nearest ``f`` on which chute ``c``'s vent is measured (the earlier of two as near), or None."""
        seen = self._measured_frames.get(c)
        if seen is None:
            seen = self._measured_frames[c] = np.nonzero(np.isin(self.status[c], MEASURED))[0]
        if seen.size == 0:
            return None
        i = int(np.searchsorted(seen, f))
        nearest = [int(seen[j]) for j in (i - 1, i) if 0 <= j < seen.size]
        return min(nearest, key=lambda g: abs(g - f))

    def nearest_seen(self, c: int, f: int) -> tuple[float, float] | None:
        g = self.nearest_measured(c, f)
        return None if g is None else (float(self.u[c, g]), float(self.v[c, g]))


def _starts(track: TrackRows, f: int, step: int, marked: dict[int, Mark], size: tuple[int, int]) -> list[Start]:
    """Where each chute's tracker starts on frame ``f`` for a re-track stepping ``step``."""
    starts = []
    back = f - step
    has_back = 0 <= back < track.u.shape[1]
    for c in range(track.u.shape[0]):
        mark = marked.get(c)
        velocity = None
        if has_back and track.measured(c, f) and track.measured(c, back):
            velocity = (track.u[c, f] - track.u[c, back], track.v[c, f] - track.v[c, back])
        if mark is not None:
            near = track.measured(c, f) and math.hypot(mark.u_px - track.u[c, f], mark.v_px - track.v[c, f]) < 20.0
            previous = (back, mark.u_px - velocity[0], mark.v_px - velocity[1]) if velocity is not None and near else None
            starts.append(Start(mark.u_px, mark.v_px, mark.sigma_px, marked=True, previous=previous))
        elif track.measured(c, f):
            previous = (back, track.u[c, back], track.v[c, back]) if velocity is not None else None
            starts.append(Start(track.u[c, f], track.v[c, f], track.sigma[c, f], previous=previous, row=track.row(c, f)))
        else:
            seen = track.nearest_seen(c, f) or (size[0] / 2, size[1] / 2)
            starts.append(Start(seen[0], seen[1], known=False))
    return starts


def _retrack(
    source: FrameSource,
    track: TrackRows,
    chute: int,
    f0: int,
    step: int,
    stop: int,
    by_frame: dict[int, dict[int, Mark]],
    camera: Camera,
    vehicle: Vehicle,
    options: TrackOptions,
    fps: float,
    progress: Callable[[int], None] | None,
    noise: list,
    join: bool = True,
) -> dict[int, tuple[VentRow, bool]]:
    """One re-track of ``chute`` from its mark on frame ``f0``, stepping ``step`` (+1 or -1) until ``stop`` (exclusive:
    the chute's next mark), or until it has rejoined the track: per frame its row, and whether the vent has been held
    since the mark (False once it was lost on the way: found again, it was by the re-acquisition the track has too).

    Every chute is tracked (the identity guard and the re-acquisition need them all), the others started where
    the track has them and on their own marks on the way; only ``chute``'s rows are kept. ``noise`` holds the film's
    noise once measured (on the first re-track's first frame), for the others. ``join=False``: it does not hand back
    on rejoining the track (it runs to ``stop``).
    """
    tracking = FilmTracking(camera, vehicle, replace(options, forward_backward=False), fps)
    rows: dict[int, tuple[VentRow, bool]] = {}
    agreeing, held = 0, True
    for f, image in _frames_in(source, f0, stop, step):
        if f == f0:
            tracking.start_at(f, image, _starts(track, f, step, by_frame.get(f, {}), camera.size), noise[0])
            noise[0] = tracking.noise
            continue
        tracking.feed(f, image)
        for c, m in by_frame.get(f, {}).items():  # another chute's mark on the way: its tracker starts again there
            if c != chute:
                tracking.restart(f, image, c, m.u_px, m.v_px, m.sigma_px)
        row = tracking.rows[-1][chute]
        if row.measured and may_be_covered(track, tracking, chute, f, row):
            row = VentRow.lost()
        held = held and row.status != Status.LOST
        rows[f] = (row, held)
        if progress is not None:
            progress(1)
        same = _agrees(row, track.measured(chute, f), track.u[chute, f], track.v[chute, f], track.sigma[chute, f])
        agreeing = agreeing + 1 if same else 0
        if join and agreeing >= JOIN_FRAMES:
            break
    return rows


def may_be_covered(track: TrackRows, tracking: FilmTracking, chute: int, f: int, row: VentRow) -> bool:
    """Whether a canopy the re-track has lost may stand in front of ``chute``'s vent on frame ``f``.

    The trackers' covering test needs the covering canopy measured; in a re-track another chute is often lost
    (started where the track had lost it, near a crossing), and a vent then followed into cover is the nearer
    canopy's fabric. Such a canopy is put where the track last measured it, nearest ``f``, grown by
    :data:`LOST_CANOPY_PX_PER_FRAME` for every frame since: if that reaches the vent and the canopy is the nearer,
    the vent may be hidden, and the re-track counts as having lost it (flagged, never reported).
    """
    u, v = row.u_px, row.v_px
    here = tracking.trackers[chute].geometry(u, v).range_m
    for o, other in enumerate(tracking.rows[-1]):
        if o == chute or other.measured:
            continue
        g = track.nearest_measured(o, f)
        if g is None:
            continue
        ou, ov = float(track.u[o, g]), float(track.v[o, g])
        near = tracking.trackers[o].geometry(ou, ov)
        reach = near.canopy_radius_px + LOST_CANOPY_PX_PER_FRAME * abs(f - g)
        if near.range_m < here and math.hypot(u - ou, v - ov) < reach:
            return True
    return False


def joined_retracks(forward: tuple[int, VentRow, bool] | None, backward: tuple[int, VentRow, bool] | None) -> tuple[VentRow, bool, float]:
    """One vent's row on a frame from the re-tracks forwards and backwards (each: frames from its mark, its row, held
    since the mark): the row, whether it was held since its mark, and the two's disagreement, pixels (NaN unless
    both measured the vent)."""
    if forward is None or backward is None:
        _, row, held = forward or backward
        return row, held, float("nan")
    (near_f, f, held_f), (near_b, b, held_b) = forward, backward
    # where they disagree: the one that held the vent since its mark, then the one that started nearer
    first, first_held = (f, held_f) if (not held_f, near_f) <= (not held_b, near_b) else (b, held_b)
    if f.measured and b.measured:
        gap = math.hypot(f.u_px - b.u_px, f.v_px - b.v_px)
        if not _agrees(f, True, b.u_px, b.v_px, b.sigma_px):
            return first, first_held, gap
        wf = 1 / max(f.sigma_px, 1e-3) ** 2 if math.isfinite(f.sigma_px) else 1.0
        wb = 1 / max(b.sigma_px, 1e-3) ** 2 if math.isfinite(b.sigma_px) else 1.0
        base = f if wf >= wb else b
        sigma = 1 / math.sqrt(wf + wb) if math.isfinite(f.sigma_px) and math.isfinite(b.sigma_px) else base.sigma_px
        mean = base._replace(u_px=(wf * f.u_px + wb * b.u_px) / (wf + wb), v_px=(wf * f.v_px + wb * b.v_px) / (wf + wb), sigma_px=sigma)
        return mean, held_f or held_b, gap
    if f.measured != b.measured:
        return (f, held_f, float("nan")) if f.measured else (b, held_b, float("nan"))
    return first, first_held, float("nan")


def kept_row(row: VentRow, held: bool, overrules: bool, track: TrackRows, c: int, f: int) -> VentRow:
    """A re-track's row, or the track's own where

    * the re-track had lost the vent since its mark and its mark did not overrule the track (the track was not
      measuring something else there: it had lost the vent, or agreed). What a re-track finds after a loss it
      finds by the re-acquisition the track has too, with less to go on (the other chutes started where the
      track had them): it neither replaces the track there nor fills its gaps; or
    * the re-track only coasted (no confident match) within :data:`COAST_AGREE_PX` of where the track measured
      the vent.
    """
    if not held and not overrules:
        return track.row(c, f)
    if track.measured(c, f) and not row.measured and math.hypot(track.u[c, f] - row.u_px, track.v[c, f] - row.v_px) <= COAST_AGREE_PX:
        return track.row(c, f)
    return row


def correct_track(
    track: FilmTrack,
    marks: list[Mark],
    new_marks: list[Mark],
    source: FrameSource,
    camera: Camera,
    vehicle: Vehicle,
    options: TrackOptions,
    fps: float,
    progress: Callable[[int], None] | None = None,
) -> Correction:
    """Correct ``track`` from hand marks: re-track each chute next to each of its ``new_marks``, so that the track
    passes through every one of ``marks`` (the earlier ones already hold in it).

    Parameters
    ----------
    track : FilmTrack
        The track to correct, in the tracker's pixels (undistorted where frames are).
    marks : list of Mark
        All the marks (tracker pixels); ``new_marks`` are those not yet applied to ``track``.
    source : callable
        ``source(first, last)``: the film's frames first..last as the tracker sees them.
    progress : callable, optional
        Called with 1 for every frame re-tracked.
    """
    names = list(track.chute_names)
    C, F = track.u_px.shape
    current, before = TrackRows(track), TrackRows(track)
    by_frame: dict[int, dict[int, Mark]] = {}
    for m in marks:
        by_frame.setdefault(m.frame, {})[names.index(m.chute)] = m
    retracked = np.zeros(F, bool)
    fb = np.full((C, F), np.nan)
    noise: list = [None]  # the film's noise, measured once
    for f, chutes in by_frame.items():
        for c, m in chutes.items():
            current.set(c, f, VentRow(m.u_px, m.v_px, m.sigma_px, np.nan, np.nan, int(Status.MARKED)))
    for c in range(C):  # chute by chute: a later chute's re-tracks start from the earlier ones' corrections
        own = sorted(f for f, chutes in by_frame.items() if c in chutes)
        forward: dict[int, tuple[int, VentRow, bool]] = {}
        backward: dict[int, tuple[int, VentRow, bool]] = {}
        overrules: dict[int, bool] = {}  # frame -> the mark that re-tracked it found the track measuring something else
        for mark in sorted((m for m in new_marks if m.chute == names[c]), key=lambda m: m.frame):
            m = mark.frame
            retracked[m] = True
            wrong = before.measured(c, m) and not _agrees(
                VentRow(mark.u_px, mark.v_px, mark.sigma_px, 1.0, 1.0, int(Status.TRACKED)), True, before.u[c, m], before.v[c, m], before.sigma[c, m]
            )
            later, earlier = [g for g in own if g > m], [g for g in own if g < m]
            for step, stop, out in ((1, later[0] if later else F, forward), (-1, earlier[-1] if earlier else -1, backward)):
                # forwards from a mark that found the track on something else, the track's later frames are not handed
                # back to: its tracker remembered what it wrongly held, and found that again after its next loss
                join = not (wrong and step > 0)
                retrack = _retrack(source, current, c, m, step, stop, by_frame, camera, vehicle, options, fps, progress, noise, join)
                for f, (row, held) in retrack.items():
                    out[f] = (abs(f - m), row, held)
                    overrules[f] = overrules.get(f, False) or wrong
        for f in sorted(set(forward) | set(backward)):
            retracked[f] = True
            row, held, fb[c, f] = joined_retracks(forward.get(f), backward.get(f))
            current.set(c, f, kept_row(row, held, overrules[f], current, c, f))
    corrected = replace(
        track,
        u_px=current.u,
        v_px=current.v,
        sigma_px=current.sigma,
        score=current.score,
        psr=current.psr,
        status=current.status,
        fb_error_px=np.where(retracked[None, :], fb, track.fb_error_px),
    )
    own_frames = {c: sorted(f for f, chutes in by_frame.items() if c in chutes) for c in range(C)}
    return Correction(corrected, retracked, fb, _reports(before, current, new_marks, names, own_frames))


def _changed(before: TrackRows, after: TrackRows) -> NDArray[np.bool_]:
    """(C, F): the frames where a vent moved by more than ``max(AGREE_PX, 3 sigma)``, or was measured on one and not the other."""
    mb, ma = np.isin(before.status, MEASURED), np.isin(after.status, MEASURED)
    with np.errstate(invalid="ignore"):
        moved = np.hypot(after.u - before.u, after.v - before.v) > np.maximum(AGREE_PX, 3 * np.nan_to_num(np.hypot(before.sigma, after.sigma)))
    return (mb != ma) | (mb & ma & moved)


def _reports(before: TrackRows, after: TrackRows, new_marks: list[Mark], names: list[str], own_frames: dict[int, list[int]]) -> list[MarkReport]:
    changed = _changed(before, after)  # (C, F)
    F = changed.shape[1]
    out = []
    for m in new_marks:
        c = names.index(m.chute)
        measured = before.measured(c, m.frame)
        u, v = (float(before.u[c, m.frame]), float(before.v[c, m.frame])) if measured else (math.nan, math.nan)
        distance = math.hypot(m.u_px - u, m.v_px - v) if measured else math.nan
        sigma = before.sigma[c, m.frame]
        joint = math.hypot(sigma if math.isfinite(sigma) else 0.0, m.sigma_px)
        sigmas = distance / joint if measured else math.nan
        lo = max([g for g in own_frames[c] if g < m.frame], default=-1) + 1
        hi = min([g for g in own_frames[c] if g > m.frame], default=F) - 1
        frames = np.nonzero(changed[c, lo : hi + 1])[0] + lo
        out.append(
            MarkReport(
                m,
                u,
                v,
                distance,
                sigmas,
                far=not measured or sigmas > FAR_SIGMAS,
                changed_frames=(int(frames[0]), int(frames[-1])) if frames.size else None,
                changed_count=int(frames.size),
            )
        )
    return out

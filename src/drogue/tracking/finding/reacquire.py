"""Re-acquisition of lost vents: found again as canopies' centres of symmetry, the identity told by the riser.

Part of the correlate stage (:mod:`drogue.tracking.vent.correlate` tracks a vent it holds; this finds
one it has lost); :func:`drogue.tracking.pipeline.track_film` calls it on every frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera
from drogue.tracking.finding.detect import expected_sizes_px
from drogue.tracking.status import MEASURED, Status
from drogue.tracking.vent.correlate import VentTracker, grey_crop
from drogue.tracking.vent.edge import fit_vent_edge
from drogue.tracking.vent.structure import FilmNoise, riser_darkness
from drogue.tracking.vent.symmetry import (
    CANOPY_CROP_REACH,
    CANOPY_MIN_SCORE,
    IN_VIEW_TO_FIND,
    CanopyCentre,
    canopy_centre_near,
    canopy_crop,
    canopy_fit,
    find_canopies,
)
from drogue.vehicle import Vehicle


@dataclass(frozen=True)
class Candidate:
    """A canopy found where a lost vent may be, awaiting confirmation.

    Attributes
    ----------
    u_px, v_px : float
        Where it was last found (or carried to), pixels.
    du_px, dv_px : float
        Its motion over the last frame, pixels a frame.
    hits : int
        Frames it has been found on.
    misses : int
        Frames since it was last found.
    """

    u_px: float
    v_px: float
    du_px: float = 0.0
    dv_px: float = 0.0
    hits: int = 1
    misses: int = 0

    @property
    def predicted(self) -> tuple[float, float]:
        return self.u_px + self.du_px, self.v_px + self.dv_px


class Reacquisition:
    """Finds lost vents again as canopies' centres of symmetry, with the identity told by the riser.

    A vent lost for more than a few frames cannot be found by its keyframe (the canopy has
    turned). Every frame, around where a lost vent is predicted (carried with the other
    vent's image motion, the search growing with the time lost), the canopies of
    :func:`~drogue.tracking.vent.symmetry.find_canopies` are candidates if

    * they clearly are canopies (:attr:`~drogue.tracking.vent.symmetry.CanopyFit.score` at least
      ``min_score``, and ``score_share`` of the chute's own canopy's at the start, :meth:`remember`:
      a point beside a canopy entering the frame can pass for a poor canopy),
    * they are not near a vent that is being tracked (half a canopy diameter),
    * when several vents are lost, the image is dark (a riser, ``min_riser_darkness``
      grey levels below the surroundings) along the direction this chute's riser would
      leave the vent in from there, and much less so (``riser_ratio``) along any other
      chute's: each chute's riser runs toward its own attach point, so the two chutes'
      directions differ by 30-100 deg, and a vent cannot be taken for the other chute's
      even when both are lost (with one lost and the others held, the identity is given);

    The whole region is searched on every ``search_every``-th frame, refining the strongest
    ``extra_peaks`` more vote peaks than there are lost vents in each vote map (away from the held
    vents' canopies); on the frames between, only
    the candidates already found are followed, each where its motion takes it (its centre of
    symmetry within ``confirm_px``): a candidate is found as soon, to within ``search_every`` - 1
    frames, at a fraction of the cost (a whole search refines a dozen vote peaks; a candidate followed is one).

    One is taken when it has been found on ``confirm_frames`` frames, each within
    ``confirm_px`` of where its motion (and the carry) predicts it, missing it on at most
    ``confirm_misses`` frames in a row (``confirmed_misses`` once confirmed, while it
    waits for the other lost vents to be confirmed too). Its position is the vent-edge fit
    started there, when the fit lands within 3 px (a sharp one within a third of a vent); else the canopy's centre of symmetry, if
    the canopy shows at least ``unfitted_share`` of its score at the start (a cloud or part of
    a canopy at the frame's edge can pass for a poor canopy, but has no vent hole).
    """

    min_score: float = CANOPY_MIN_SCORE
    score_share: float = 0.6
    unfitted_share: float = 0.85
    min_riser_darkness: float = 20.0
    riser_ratio: float = 0.4
    confirm_frames: int = 3
    confirm_px: float = 12.0
    confirm_misses: int = 2
    confirmed_misses: int = 8
    growth_px_per_frame: float = 6.0
    search_every: int = 4
    extra_peaks: int = 2
    #: scatter of the canopy's centre of symmetry about the vent where the vent-edge fit does not land, pixels
    centre_sigma_px: float = 1.0

    def __init__(self, camera: Camera, vehicle: Vehicle, trackers: list[VentTracker], vent_px: float, noise: FilmNoise | None = None):
        self._trackers = trackers
        self.noise = noise  # the film's (None: measured on the first frame searched)
        self._canopy_px = expected_sizes_px(camera, vehicle)[0]
        self._vent_px = vent_px
        self._pending: list[Candidate | None] = [None] * len(trackers)  # per chute, the candidate awaiting confirmation
        self._searched = -(10**9)  # the frame the whole region was last searched on
        self._seen: list[Candidate] = []  # the canopies that could be a lost vent's, found on the last frame
        self._scores: list[float | None] = [None] * len(trackers)  # per chute, its canopy's score at the start
        self._found_score = [0.0] * len(trackers)  # per chute, the score of its candidate when last found

    def carry(self, du: float, dv: float) -> None:
        """Move the candidates awaiting confirmation with the image motion of a tracked vent."""
        self._pending = [None if p is None else replace(p, u_px=p.u_px + du, v_px=p.v_px + dv) for p in self._pending]
        self._seen = [replace(p, u_px=p.u_px + du, v_px=p.v_px + dv) for p in self._seen]

    def search(self, image: NDArray[np.uint8], frame: int, samples: list) -> list:
        """Replace the samples of lost vents found again by re-acquired ones (``samples`` per chute)."""
        trackers, C = self._trackers, len(self._trackers)
        lost = [c for c in range(C) if trackers[c].lost and samples[c].status == Status.LOST]
        if not lost:
            return samples
        held = [(s.u_px, s.v_px) for s in samples if s.status in MEASURED]
        h, w = image.shape[:2]
        regions = {}
        for c in lost:
            pu, pv = trackers[c].predict(frame)
            reach = trackers[c].settings.reacquire_radius_px + self._canopy_px / 2 + self.growth_px_per_frame * trackers[c].frames_missed
            regions[c] = (max(0.0, pu - reach), max(0.0, pv - reach), min(w - 1.0, pu + reach), min(h - 1.0, pv + reach))
        if self.noise is None:
            self.noise = FilmNoise(image)
        if abs(frame - self._searched) >= self.search_every:  # forwards, or backwards (a re-track from a mark)
            # one detection over all the lost vents' regions
            self._searched = frame
            union = tuple(int(f(r[i] for r in regions.values())) for i, f in enumerate((min, min, max, max)))
            candidates = find_canopies(
                image, union, self._trackers[0].geometry, self._vent_px, self.noise, C + 1, exclude=held, peaks=len(lost) + self.extra_peaks
            )
        else:
            candidates = self._follow(image, [self._pending[c] for c in lost], held)
        least = min(self._least_score(c) for c in lost)
        self._seen = [Candidate(g.u_px, g.v_px) for g in candidates if g.fit.score >= least]
        if len(lost) == 1 and held:
            # the others are held (and their vents excluded above): a vent found is the lost one's.
            # The riser is not asked: on a canopy of dark and light gores it can point at the wrong
            # chute, and a film may not show it at all
            says = [lost[0]] * len(candidates)
        else:
            says = [self._riser_says(image, g.u_px, g.v_px) for g in candidates]
        confirmed: dict[int, tuple[float, float]] = {}
        for c in lost:
            x0, y0, x1, y1 = regions[c]
            found = [
                g
                for g, chute in zip(candidates, says)
                if chute == c and x0 <= g.u_px < x1 and y0 <= g.v_px < y1 and g.fit.score >= self._least_score(c)
            ]
            pending = self._pending[c]
            if pending is None:
                self._new_candidate(c, found)
            else:
                # the candidate's own motion predicts it (vents move up to ~10 px a frame)
                pu, pv = pending.predicted
                near = [g for g in found if math.hypot(g.u_px - pu, g.v_px - pv) < self.confirm_px]
                if near:
                    g = near[0]
                    self._pending[c] = Candidate(g.u_px, g.v_px, g.u_px - pending.u_px, g.v_px - pending.v_px, pending.hits + 1, 0)
                    self._found_score[c] = g.fit.score
                elif pending.misses < (self.confirm_misses if pending.hits < self.confirm_frames else self.confirmed_misses):
                    self._pending[c] = replace(pending, u_px=pu, v_px=pv, misses=pending.misses + 1)
                else:
                    self._new_candidate(c, found)
            pending = self._pending[c]
            if pending is not None and pending.hits >= self.confirm_frames:
                confirmed[c] = (pending.u_px, pending.v_px)
        if not held:
            # no vent is tracked: the riser of a chute hidden behind another canopy, crossing that
            # canopy's vent, could pass for the vent's own; so vents are taken up only when every
            # lost one that may be hidden in view (not last seen at the edge of the frame) is
            # confirmed, apart from the others, each with its own riser
            apart = all(
                math.hypot(confirmed[a][0] - confirmed[b][0], confirmed[a][1] - confirmed[b][1]) > self._canopy_px / 2
                for a in confirmed
                for b in confirmed
                if a < b
            )
            in_view = [c for c in lost if not self._left_the_view(image, trackers[c].predict(frame))]
            if any(c not in confirmed for c in in_view) or not apart:
                return samples
        out = list(samples)
        for c, (u, v) in confirmed.items():
            if self._pending[c].misses == 0:  # found on this frame
                self._pending[c] = None
                out[c] = self._take_up(image, frame, c, u, v) or out[c]
        return out

    def _new_candidate(self, c: int, found: list[CanopyCentre]) -> None:
        """Chute c's candidate: the best canopy found for it on this frame, if any."""
        self._pending[c] = Candidate(found[0].u_px, found[0].v_px) if found else None
        self._found_score[c] = found[0].fit.score if found else 0.0

    def _follow(self, image: NDArray[np.uint8], pending: list[Candidate | None], held: list[tuple[float, float]]) -> list[CanopyCentre]:
        """The candidates found again where their motion takes them, as :func:`find_canopies` would give them:
        clearly canopies, in view, not a held vent's canopy."""
        out: list[CanopyCentre] = []
        geometry = self._trackers[0].geometry
        pending = [p for p in pending if p is not None]
        # the pending candidates, then the other canopies seen on the last frame (one that is neither is found
        # on the next whole search)
        for candidate in pending + [s for s in self._seen if all(math.hypot(s.u_px - p.u_px, s.v_px - p.v_px) > self.confirm_px for p in pending)]:
            pu, pv = candidate.predicted
            centre = canopy_centre_near(image, self.noise, geometry, pu, pv, self.confirm_px)
            if (
                centre is None
                or centre.fit.in_view < IN_VIEW_TO_FIND
                or math.hypot(centre.u_px - pu, centre.v_px - pv) > self.confirm_px
                or any(math.hypot(centre.u_px - a, centre.v_px - b) <= self._canopy_px_at(a, b) / 2 for a, b in held)
            ):
                continue
            if all(math.hypot(centre.u_px - g.u_px, centre.v_px - g.v_px) > 0.7 * self._canopy_px_at(g.u_px, g.v_px) for g in out):
                out.append(centre)  # one canopy found from two candidates counts once, as find_canopies gives it
        return sorted(out, key=lambda g: -g.fit.score)

    def remember(self, image: NDArray[np.uint8], c: int, u: float, v: float) -> None:
        """Note how clearly chute c's canopy shows where its vent is known to be (the start): a
        canopy found again must show at least :attr:`score_share` of that."""
        g = self._trackers[c].geometry(u, v)
        if g.canopy_grid_px is None or self.noise is None:
            return
        canopy = canopy_crop(image, self.noise, (u, v, u, v), CANOPY_CROP_REACH * g.canopy_axes_px[0])
        self._scores[c] = canopy_fit(canopy.samples(u, v, g.canopy_grid_px)).score

    def _least_score(self, c: int) -> float:
        """The least score a canopy found again as chute c's must have."""
        remembered = self._scores[c]
        return self.min_score if remembered is None else max(self.min_score, self.score_share * remembered)

    def _canopy_px_at(self, u: float, v: float) -> float:
        """Apparent canopy size at a pixel (geometric mean of its image's axes), pixels."""
        major, minor = self._trackers[0].geometry(u, v).canopy_axes_px
        return math.sqrt(major * minor)

    def _left_the_view(self, image: NDArray[np.uint8], position: tuple[float, float]) -> bool:
        """A lost vent last seen (or carried) within a canopy radius of the frame's edge: it left the view."""
        h, w = image.shape[:2]
        margin = self._canopy_px / 2
        return not (margin <= position[0] <= w - 1 - margin and margin <= position[1] <= h - 1 - margin)

    def _take_up(self, image: NDArray[np.uint8], frame: int, c: int, u: float, v: float):
        """Restart chute c's tracker on the vent found at (u, v), refined by the vent-edge fit when it lands
        close; None (not taken) when it does not and the canopy shows less than ``unfitted_share`` of its start's score."""
        tracker = self._trackers[c]
        sigma = self.centre_sigma_px
        g = tracker.geometry(u, v)
        gray, x0, y0 = _grey_around(image, u, v, int(3 * self._vent_px) + 8)
        fit = fit_vent_edge(
            gray, u - x0, v - y0, self._vent_px, iterations=3, shape=g.shape, exclude_toward=(g.confluence_px[0] - x0, g.confluence_px[1] - y0)
        )
        shift = math.hypot(fit.u_px + x0 - u, fit.v_px + y0 - v) if fit is not None else float("inf")
        # within 3 px; or, a sharp fit (its edge residual under 0.3 px, not grain's), within a third of a vent: next
        # to another canopy the centre can be that far off
        if shift < 3.0 or (shift < self._vent_px / 3 and fit.residual_px < 0.3):
            u, v = fit.u_px + x0 - g.outline_offset_px[0], fit.v_px + y0 - g.outline_offset_px[1]
            sigma = tracker.settings.uncertainty.fitted_px(fit.residual_px, shift)  # the fit having moved the centre
        elif self._found_score[c] < self.unfitted_share * (self._scores[c] or 0.0):
            return None  # no vent hole where the centre is, and a poorer canopy than this chute's: not taken
        return tracker.reacquire(image, frame, u, v, sigma)

    def _riser_says(self, image: NDArray[np.uint8], u: float, v: float) -> int | None:
        """The chute whose riser leaves a vent at (u, v) (dark along its direction, not the others'), or None."""
        directions = []
        for tracker in self._trackers:
            g = tracker.geometry(u, v)
            directions.append(math.degrees(math.atan2(g.confluence_px[1] - v, g.confluence_px[0] - u)))
        size = self._canopy_px_at(u, v)
        gray, x0, y0 = _grey_around(image, u, v, int(0.35 * size) + 4)  # the riser is sampled to 0.7 radii
        darkness = riser_darkness(gray, u - x0, v - y0, size, directions)
        best = int(np.argmax(darkness))
        others = [d for c, d in enumerate(darkness) if c != best]
        return best if darkness[best] >= self.min_riser_darkness and max(others, default=0.0) < self.riser_ratio * darkness[best] else None


def _grey_around(image: NDArray[np.uint8], u: float, v: float, half: int) -> tuple[NDArray[np.float32], int, int]:
    """Grey crop of a frame within ``half`` pixels of (u, v) (clipped to the frame), and its origin."""
    x0, y0 = max(0, int(u) - half), max(0, int(v) - half)
    return grey_crop(image, x0, y0, int(u) + half + 1, int(v) + half + 1), x0, y0

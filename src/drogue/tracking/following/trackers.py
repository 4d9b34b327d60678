"""The trackers of one film fed frame by frame: the start (found, confirmed, or given), every frame's
step of every vent, the re-acquisition of lost ones, the rows collected.

:func:`drogue.tracking.pipeline.track_film` feeds it the film in order; a re-track from hand marks
(:mod:`drogue.tracking.correction.correct`) starts it on a marked frame (:meth:`FilmTracking.start_at`) and feeds it
frames forwards or backwards from there.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera
from drogue.errors import DrogueError
from drogue.tracking.finding.detect import expected_sizes_px
from drogue.tracking.finding.reacquire import Reacquisition
from drogue.tracking.finding.start import CONFIRM_FRAMES, StartConfirmation, initial_vents, not_started, refine_start
from drogue.tracking.following.backward import FB_SEGMENT_FRAMES, BackwardPasses, CropStore
from drogue.tracking.options import TrackOptions
from drogue.tracking.results import FilmTrack, VentRow, assemble
from drogue.tracking.status import MEASURED, Status
from drogue.tracking.vent.correlate import Sample, VentTracker
from drogue.tracking.vent.geometry import covering_matrix, vent_geometry
from drogue.tracking.vent.structure import FilmNoise
from drogue.vehicle import Vehicle


@dataclass(frozen=True)
class Start:
    """Where a tracker starts on a re-track's first frame.

    Attributes
    ----------
    u_px, v_px : float
        The vent, pixels (as tracked: distorted unless frames are undistorted); where it is not
        known, where it was last seen (the tracker starts lost).
    sigma_px : float
        Its uncertainty, pixels.
    known : bool
        The vent is there (a mark, or the track measured it); False: the tracker starts lost.
    marked : bool
        A hand mark gives it.
    previous : (frame, u, v) or None
        A position on a neighbouring frame, for the first step's velocity.
    row : VentRow or None
        The track's own row on that frame, kept as the start's sample where not marked.
    """

    u_px: float
    v_px: float
    sigma_px: float = float("nan")
    known: bool = True
    marked: bool = False
    previous: tuple[int, float, float] | None = None
    row: VentRow | None = None

    def row_sample(self, sample: Sample) -> Sample:
        """The start's sample: the track's own row where there is one."""
        if self.row is None:
            return sample
        r = self.row
        return replace(sample, u_px=r.u_px, v_px=r.v_px, sigma_px=r.sigma_px, score=r.score, psr=r.psr, status=Status(r.status))


#: A frame the pipeline is done with: its number, the frame as tracked, and per chute its sample (None: not started).
Done = tuple[int, NDArray[np.uint8], list[Sample] | None]


class FilmTracking:
    """The trackers of one film fed frame by frame: the start, every frame's step, the rows collected.

    :meth:`feed` takes a frame and gives back the frames it is done with: none while a start is
    being confirmed (those frames are held), all the held ones once it is.
    """

    def __init__(self, camera: Camera, vehicle: Vehicle, options: TrackOptions, fps: float):
        self.camera, self.vehicle, self.options, self.fps = camera, vehicle, options, fps
        names = tuple(c.name for c in vehicle.chutes)
        self.names = names
        _, self.vent_px = expected_sizes_px(camera, vehicle)
        settings = options.settings
        if settings.vent_diameter_px == 0:
            settings = replace(settings, vent_diameter_px=self.vent_px)
        self.settings = settings
        ideal = options.undistort == "frames"
        self.trackers = [VentTracker(n, settings, geometry=vent_geometry(camera, vehicle, c, ideal)) for c, n in enumerate(names)]
        self.reacquisition = Reacquisition(camera, vehicle, self.trackers, self.vent_px)
        self.rows: list[list[VentRow]] = []
        self.store = CropStore(settings.template_radius_px + settings.search_radius_px + 12, camera.size)
        # the backward passes share the forward trackers' geometry (and its cache)
        self.backward = (
            BackwardPasses(settings, [t.geometry for t in self.trackers], camera.size, options.backward_stride) if options.forward_backward else None
        )
        self.started = False
        self.noise: FilmNoise | None = None
        self.first_frame = 0
        self.detect_every = max(1, round(fps / 20))
        self.not_found: tuple[DrogueError, int] | None = None  # the last start that failed, and its frame
        self.confirming: StartConfirmation | None = None
        self._held: list[tuple[int, NDArray[np.uint8]]] = []

    # the start -----------------------------------------------------------------------------

    def feed(self, f: int, image: NDArray[np.uint8]) -> list[Done]:
        """Track frame ``f``; the frames done with (in order)."""
        if self.started:
            return [self._record(f, image, self._step(f, image))]
        if self.noise is None:
            self.noise = FilmNoise(image)  # the film's noise, measured once, for every structure map
            for t in self.trackers:
                t.noise = self.noise
            self.reacquisition.noise = self.noise
            self.first_frame = f
        done: list[Done] = []
        if self.confirming is not None:
            self._held.append((f, image))
            if self.confirming.found_again(image, [t.geometry for t in self.trackers], self.noise):
                return self._start_held() if self.confirming.confirmed else []
            # not found again: a start on something else; the frames before this one were not started
            self.not_found = (
                DrogueError(
                    f"frame {self.confirming.frame}: the drogues found there were not all found again on the "
                    f"next {CONFIRM_FRAMES - 1} frames; give them with --init u,v u,v"
                ),
                f,
            )
            self.confirming = None
            done = [self._record(g, held, None) for g, held in self._held[:-1]]
            self._held = []
        elif (f - self.first_frame) % self.detect_every and self.options.init is None:
            return [self._record(f, image, None)]
        last_chance = f - self.first_frame + self.detect_every > self.options.start_within_s * self.fps
        try:
            starts = initial_vents(image, self.camera, self.vehicle, self.options, f, self.vent_px, self.noise)
        except DrogueError as exc:
            if self.options.init is not None or last_chance:
                raise not_started(exc, self.first_frame, f) from None
            self.not_found = (exc, f)
            return done + [self._record(f, image, None)]
        if self.not_found is not None and last_chance and f - self.first_frame > self.options.start_within_s * self.fps:
            error, _ = self.not_found  # past the time a start may take: the last start that failed says why
            raise not_started(error, self.first_frame, f)
        self._held = [(f, image)]
        self.confirming = StartConfirmation([[(u, v) for u, v, _ in starts]], [score for _, _, score in starts], frame=f)
        if self.options.init is not None:  # given by hand: nothing to confirm
            return done + self._start_held()
        return done

    def end_of_film(self) -> list[Done]:
        """The film ended while a start was being confirmed: it is taken on the frames there are."""
        return self._start_held() if self.confirming is not None and not self.started else []

    def _start_held(self) -> list[Done]:
        """Start the trackers on the first frame held, and track the others."""
        (f, image), rest = self._held[0], self._held[1:]
        self._held, self.confirming, starts = [], None, self.confirming.positions[0]
        refined = [refine_start(image, u, v, self.vent_px, t.geometry, self.settings.uncertainty) for t, (u, v) in zip(self.trackers, starts)]
        samples = [t.start(image, f, u, v, sigma_px=s) for t, (u, v, s) in zip(self.trackers, refined)]
        for c, (u, v, _) in enumerate(refined):
            self.reacquisition.remember(image, c, u, v)
        self.started = True
        done = [self._record(f, image, self._reacquired(f, image, samples))]
        return done + [self._record(g, held, self._step(g, held)) for g, held in rest]

    def start_at(self, f: int, image: NDArray[np.uint8], starts: list[Start], noise: FilmNoise | None = None) -> list[Sample]:
        """Start every tracker on frame ``f`` where it is known (a re-track from a hand mark): per chute a
        :class:`Start`. Its sample on ``f`` is the start itself, status ``marked`` where a mark gave it.
        ``noise``: the film's, if measured already (else on this frame)."""
        if self.noise is None:
            self.noise = noise or FilmNoise(image)
            for t in self.trackers:
                t.noise = self.noise
            self.reacquisition.noise = self.noise
            self.first_frame = f
        samples = []
        for c, (tracker, start) in enumerate(zip(self.trackers, starts)):
            if not start.known:
                samples.append(tracker.start_lost(f, start.u_px, start.v_px))
                continue
            sample = tracker.start(image, f, start.u_px, start.v_px, previous=start.previous, sigma_px=start.sigma_px)
            self.reacquisition.remember(image, c, start.u_px, start.v_px)
            samples.append(replace(sample, status=Status.MARKED, score=np.nan, psr=np.nan) if start.marked else start.row_sample(sample))
        self.started = True
        self.rows.append([VentRow.of(s) for s in samples])
        return samples

    def restart(self, f: int, image: NDArray[np.uint8], c: int, u: float, v: float, sigma_px: float) -> None:
        """Chute ``c``'s tracker started again on a hand mark on frame ``f`` (already stepped into: its row becomes the mark)."""
        tracker = self.trackers[c]
        tracker.start(image, f, u, v, sigma_px=sigma_px)
        self.reacquisition.remember(image, c, u, v)
        self.rows[-1][c] = VentRow(u, v, sigma_px, np.nan, np.nan, int(Status.MARKED))

    # every frame ---------------------------------------------------------------------------

    def _step(self, f: int, image: NDArray[np.uint8]) -> list[Sample]:
        """Every vent tracked into frame ``f``, the lost ones looked for."""
        trackers, C = self.trackers, len(self.trackers)
        predicted = [t.predict(f) for t in trackers]
        geometry = [t.geometry(*p) for t, p in zip(trackers, predicted)]
        covering = covering_matrix([t.lost for t in trackers], predicted, geometry)
        hidden = [any(covering[n][c] for n in range(C)) for c in range(C)]
        samples = []
        for c, tracker in enumerate(trackers):
            # only a vent measured on the last frame guards its place (a coasting one's
            # prediction may run through the other vent), and not one that may be hidden
            # (its place is then the nearer canopy's fabric, a few pixels from that vent)
            avoid = [predicted[o] for o in range(C) if o != c and trackers[o].holding and not hidden[o]]
            samples.append(tracker.step(image, f, avoid, may_be_hidden=hidden[c], covers_other=any(covering[c])))
        return self._reacquired(f, image, samples)

    def _reacquired(self, f: int, image: NDArray[np.uint8], samples: list[Sample]) -> list[Sample]:
        """A lost vent is searched for where the image motion of a vent still measured takes it."""
        last = self.rows[-1] if self.rows else None
        moving = [o for o, s in enumerate(samples) if last is not None and s.status in MEASURED and last[o].measured]
        if moving:
            o = moving[0]
            du, dv = samples[o].u_px - last[o].u_px, samples[o].v_px - last[o].v_px
            for tracker in self.trackers:
                tracker.carry(du, dv)  # only moves the lost ones
            self.reacquisition.carry(du, dv)
        return self.reacquisition.search(image, f, samples)

    def _record(self, f: int, image: NDArray[np.uint8], samples: list[Sample] | None) -> Done:
        """The frame's rows (all lost before the start: nothing extrapolated), its crops for the backward passes."""
        C = len(self.trackers)
        if samples is None:
            self.rows.append([VentRow.lost()] * C)
            if self.backward is not None:
                self.store.add(image, [None] * C)
        else:
            self.rows.append([VentRow.of(s) for s in samples])
            if self.backward is not None:
                self.store.add(image, [(s.u_px, s.v_px) if s.status in MEASURED else None for s in samples])
        if self.backward is not None and samples is not None:
            if len(self.store.crops) == FB_SEGMENT_FRAMES:
                self.backward.submit(len(self.rows) - FB_SEGMENT_FRAMES, self.rows[-FB_SEGMENT_FRAMES:], self.store.crops)
                self.store.crops = []
            self.backward.advance()
        return f, image, samples

    def track(self, report, partial: str) -> FilmTrack:
        """The film's track from the rows, with the backward passes' drift."""
        track = assemble(self.names, self.rows, self.fps, self.options, report, [t.rekeys for t in self.trackers], partial)
        if self.backward is not None:
            crops = self.store.crops
            if not partial and len(crops) >= 3:
                self.backward.submit(len(self.rows) - len(crops), self.rows[-len(crops) :], crops)
            track.fb_error_px = self.backward.collect(track.fb_error_px, finish=not partial)  # the tracker's own pixels
        return track

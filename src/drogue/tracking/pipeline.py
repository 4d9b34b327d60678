"""The tracking pipeline: film -> vents on every frame -> attach-point angles on BET -> run file.

video (frames) -> start (detect, confirmed over the next frames) -> correlate (every frame, both
vents; re-acquisition of a lost one) -> undistort -> attach angles (through the vehicle geometry) ->
BET sync -> run file. Each stage is its own module; this one strings them together, and
:mod:`drogue.tracking.writer` does the writing (the edge).

The run file (``<out>/<film>.mcap``) holds:

* ``/camera/calibration`` (``foxglove.CameraCalibration``);
* ``/track/<chute>``: per frame the vent in distorted and undistorted pixels,
  its uncertainty, peak score and PSR, status (0 tracked, 1 coasted, 2 lost,
  3 re-acquired) and forward-backward disagreement;
* ``/drogue/angles`` (``drogue.DrogueAngles``): per chute and effective pitch and
  yaw with uncertainties, NaN (null) where a vent was not measured;
* ``/camera/image`` + ``/camera/annotations`` every Nth frame, with the tracked
  vents drawn (Foxglove shows the film with the tracks on it);
* metadata: ``provenance``, ``sync`` (the relation used and every cross-check),
  ``decode`` (frame count, faults, duplicated and dropped frames),
  ``tracking`` (settings, keyframe renewals, forward-backward drift, the
  camera-to-attach-point correction), ``run_status``.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Generator
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera, undistort_frame
from drogue.errors import DrogueError, PartialRunError, RunInterrupted
from drogue.sync import Sync
from drogue.timebase import FrameRate, is_video_rate, resolve_frame_rate
from drogue.tracking.attach_angles import TrackedAngles
from drogue.tracking.backward import FB_SEGMENT_FRAMES, BackwardPasses, CropStore
from drogue.tracking.correlate import MEASURED, Sample, VentTracker
from drogue.tracking.detect import expected_sizes_px
from drogue.tracking.geometry import covering_matrix, vent_geometry
from drogue.tracking.options import TrackOptions
from drogue.tracking.reacquire import Reacquisition
from drogue.tracking.results import FilmTrack, VentRow, assemble
from drogue.tracking.start import CONFIRM_FRAMES, StartConfirmation, check_init, initial_vents, not_started, refine_start
from drogue.tracking.structure import FilmNoise
from drogue.tracking.telecine import Pulldown, scan_pulldown
from drogue.tracking.video import FilmReader, probe
from drogue.tracking.writer import ResultStream, annotation, to_film_pixels
from drogue.vehicle import Vehicle


def track_film(
    path: str | os.PathLike,
    out_path: str | os.PathLike,
    camera: Camera,
    vehicle: Vehicle,
    sync: Sync,
    options: TrackOptions | None = None,
    provenance_record: dict | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> tuple[FilmTrack, TrackedAngles]:
    """Track one film and write its run file (atomically; partial on a fault or Ctrl-C).

    Raises
    ------
    DrogueError
        Resolution different from the calibration's, drogues not found on the
        first frame, or a decoding fault (after the partial run file is written).
    """
    options = TrackOptions() if options is None else options
    # OpenCV's thread pool only pays on whole frames: on the tracker's crops (a few thousand
    # pixels) its workers cost 0.7 ms of CPU per frame more than they save, taken from the decoder
    with _opencv_threads(None if options.undistort == "frames" else 0):
        return _track_film(path, out_path, camera, vehicle, sync, options, provenance_record, progress)


@contextlib.contextmanager
def _opencv_threads(threads: int | None) -> Generator[None, None, None]:
    """OpenCV's own parallelism set to ``threads`` (0: none, the caller's thread only) for a while."""
    if threads is None:
        yield
        return
    previous = cv2.getNumThreads()
    cv2.setNumThreads(threads)
    try:
        yield
    finally:
        cv2.setNumThreads(previous)


@dataclass
class _Film:
    """A film opened and checked against the calibration, before any output is touched."""

    camera: Camera  # scaled to the film's resolution where asked
    rate: FrameRate
    pulldown: Pulldown | None
    reader: FilmReader

    @property
    def fps(self) -> float:
        return self.rate.fps


def _open_film(path, camera: Camera, vehicle: Vehicle, options: TrackOptions) -> _Film:
    info = probe(path)
    if (info.width_px, info.height_px) != camera.size:
        if not options.scale_calibration:
            raise DrogueError(
                f"{path}: the film is {info.width_px}x{info.height_px} but calibration {camera.source or camera.name} is "
                f"{camera.width_px}x{camera.height_px}; give a calibration for this scan, or --scale-calibration"
            )
        from drogue.camera import scaled_to

        camera = scaled_to(camera, info.width_px, info.height_px)
    rate = resolve_frame_rate(str(path), info.fps, options.fps, camera.frame_rate_fps, camera.source)
    check_init(options, vehicle, camera.size)
    pulldown = None
    if is_video_rate(info.fps) and rate.note:  # a movie for video playing a faster camera: a transfer with pulldown?
        pulldown = scan_pulldown(path, options.deinterlace)
    elif options.deinterlace:
        pulldown = Pulldown(info.frame_count, (), (), deinterlaced=True, film=str(path))
    reader = FilmReader(path, fps=rate.fps, skip=pulldown.repeated_frames if pulldown else (), deinterlace=options.deinterlace)
    reader.film_frame_count  # noqa: B018 -- every input checked before the run file is touched
    return _Film(camera, rate, pulldown, reader)


#: A frame the pipeline is done with: its number, the frame as tracked, and per chute its sample (None: not started).
Done = tuple[int, NDArray[np.uint8], list[Sample] | None]


class _FilmTracking:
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
            self.store.add(image, [None] * C)
        else:
            self.rows.append([VentRow.of(s) for s in samples])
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


def _track_film(
    path,
    out_path,
    camera: Camera,
    vehicle: Vehicle,
    sync: Sync,
    options: TrackOptions,
    provenance_record: dict | None,
    progress: Callable[[int, int], None] | None,
) -> tuple[FilmTrack, TrackedAngles]:
    from drogue.runfile import RunWriter, camera_calibration_message, compressed_image_message, provenance

    film = _open_film(path, camera, vehicle, options)
    camera, fps, reader = film.camera, film.fps, film.reader
    frame_count = reader.film_frame_count
    tracking = _FilmTracking(camera, vehicle, options, fps)
    names = tracking.names
    partial = ""
    film_images: dict[int, NDArray[np.uint8]] = {}  # the film's frames held with a start being confirmed, for the previews
    with RunWriter(Path(out_path), provenance_record or provenance(inputs=[path])) as run:
        results = _open_run(run, camera, vehicle, sync, options, film, names)

        def write(done: list[Done]) -> None:
            for f, _, samples in done:
                shown_image = film_images.pop(f)
                if samples is not None and options.image_every > 0 and f % options.image_every == 0:
                    bet = sync.bet(options.film_start_s + f / fps)
                    run.write("/camera/image", bet, compressed_image_message(_preview(shown_image, options.image_scale), bet, quality=80))
                    shown = [(n, *to_film_pixels(camera, options, s.u_px, s.v_px), int(s.status)) for n, s in zip(names, samples)]
                    run.write("/camera/annotations", bet, annotation(shown, bet, options.image_scale))
            results.block(tracking.rows, reader.report)

        try:
            for frame in reader:
                f = frame.index
                if tracking.noise is None:
                    bet = sync.bet(options.film_start_s + f / fps)
                    run.write("/camera/calibration", bet, camera_calibration_message(camera, bet))
                film_images[f] = frame.image
                image = undistort_frame(camera, frame.image) if options.undistort == "frames" else frame.image
                write(tracking.feed(f, image))
                if progress is not None:
                    progress(f + 1, frame_count)
            write(tracking.end_of_film())
        except KeyboardInterrupt:
            partial = "interrupted by the user"
        except DrogueError:
            if not tracking.started:  # nothing tracked: no partial file, and an earlier run file stays as it was
                run.discard()
            raise
        finally:
            reader.close()
        if reader.report.decode_error and not partial:
            partial = reader.report.decode_error
        if not tracking.rows:
            run.discard()
            raise DrogueError(partial or f"{path}: no frame could be decoded")
        if not tracking.started and not partial:
            run.discard()
            error, frame = tracking.not_found
            raise not_started(error, tracking.first_frame, frame)  # the film ended first
        track = tracking.track(reader.report, partial)
        track.pulldown = film.pulldown
        if options.undistort == "frames":
            track.u_px, track.v_px = to_film_pixels(camera, options, track.u_px, track.v_px)
        results.block(tracking.rows, reader.report, flush=True)
        angles = results.angles()
        results.finish(track, angles)
        if partial:
            kept = run.close(partial_reason=partial)
    rows = len(tracking.rows)
    if partial == "interrupted by the user":
        raise RunInterrupted(f"{path}: interrupted by the user at frame {rows} (partial run file kept: {kept})", kept)
    if partial:
        raise PartialRunError(f"{partial} ({rows} frames tracked; partial run file kept: {kept})", kept)
    return track, angles


def _open_run(run, camera: Camera, vehicle: Vehicle, sync: Sync, options: TrackOptions, film: _Film, names: tuple[str, ...]) -> ResultStream:
    """The run file's topics, the frame rate and the calibration and vehicle files, before the first frame."""
    run.add_topic("/camera/calibration", "foxglove.CameraCalibration")
    results = ResultStream(run, names, camera, vehicle, sync, options, film.fps)
    run.add_metadata("frame_rate", film.rate.as_dict() | (film.pulldown.as_dict() if film.pulldown else {}))
    if options.image_every > 0:
        run.add_topic("/camera/image", "foxglove.CompressedImage")
        run.add_topic("/camera/annotations", "foxglove.ImageAnnotations")
    if camera.source and Path(camera.source).is_file():
        run.attach_file(camera.source, name="calibration.yaml")
    if vehicle.source and Path(vehicle.source).is_file():
        run.attach_file(vehicle.source, name="vehicle.yaml")
    return results


def _preview(image: NDArray[np.uint8], scale: float) -> NDArray[np.uint8]:
    """The frame as stored in the run file: ``scale`` times its size (area-averaged)."""
    if scale == 1.0:
        return image
    size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)

"""The tracking pipeline: film -> vents on every frame -> attach-point angles on BET -> run file.

video (frames) -> start (detect, confirmed over the next frames) -> correlate (every frame, both
vents; re-acquisition of a lost one) -> the weave taken out -> undistort -> attach angles (through the vehicle geometry) ->
BET sync -> run file. Each stage is its own module; this one strings them together, and
:mod:`drogue.tracking.writer` does the writing (the edge).

The run file (``<out>/<film>.mcap``) holds:

* ``/camera/calibration`` (``foxglove.CameraCalibration``);
* ``/track/<chute>``: per frame the vent in distorted and undistorted pixels,
  its uncertainty, peak score and PSR, status (0 tracked, 1 coasted, 2 lost,
  3 re-acquired) and forward-backward disagreement;
* ``/drogue/angles`` (``drogue.DrogueAngles``): per chute and effective pitch and
  yaw with uncertainties, NaN (null) where a vent was not measured, made with the gate weave taken out;
* ``/track/weave``: per frame the gate weave registered against what is fixed to the camera, where something
  is (:mod:`drogue.tracking.frames.weave`);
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
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera, scaled_to, undistort_frame
from drogue.errors import DrogueError, PartialRunError, RunInterrupted
from drogue.runfile import RunWriter, camera_calibration_message, compressed_image_message, provenance
from drogue.sync import Sync
from drogue.timebase import FrameRate, is_video_rate, resolve_frame_rate
from drogue.tracking.attach_angles import TrackedAngles
from drogue.tracking.canopy.state import CanopyMeasurer, CanopyRow
from drogue.tracking.finding.start import canopy_sizes, check_init, not_started, size_mismatch
from drogue.tracking.following.trackers import Done, FilmTracking
from drogue.tracking.frames.telecine import Pulldown, scan_pulldown
from drogue.tracking.frames.video import FilmReader, probe
from drogue.tracking.frames.weave import WeaveRegistration
from drogue.tracking.options import TrackOptions
from drogue.tracking.results import FilmTrack
from drogue.tracking.status import MEASURED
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
    film = _open_film(path, camera, vehicle, options)
    camera, fps, reader = film.camera, film.fps, film.reader
    frame_count = reader.film_frame_count
    tracking = FilmTracking(camera, vehicle, options, fps)
    measurer = CanopyMeasurer(camera, vehicle) if options.canopy else None  # (its camera's mounting checked before any output)
    weave = WeaveRegistration() if options.register_weave else None
    partial = ""
    with RunWriter(Path(out_path), provenance_record or provenance(inputs=[path])) as run:
        results = _open_run(run, camera, vehicle, sync, options, film, tracking.names, weave)
        frames = _FrameWriter(run, results, tracking, reader, sync, options, fps, measurer, weave)
        try:
            for frame in reader:
                f = frame.index
                if weave is not None:
                    weave.feed(frame.image)
                if tracking.noise is None:
                    bet = sync.bet(options.film_start_s + f / fps)
                    run.write("/camera/calibration", bet, camera_calibration_message(camera, bet))
                frames.images[f] = frame.image
                image = undistort_frame(camera, frame.image) if options.undistort == "frames" else frame.image
                frames.write(tracking.feed(f, image))
                if progress is not None:
                    progress(f + 1, frame_count)
            frames.write(tracking.end_of_film())
        except KeyboardInterrupt:
            partial = "interrupted by the user"
        except DrogueError:
            if not tracking.started:  # nothing tracked: no partial file, and an earlier run file stays as it was
                run.discard()
            raise
        finally:
            reader.close()
        partial = partial or reader.report.decode_error
        _require_tracked(run, tracking, path, partial)
        track = tracking.track(reader.report, partial)
        track.pulldown, track.warnings = film.pulldown, frames.warnings
        if options.undistort == "frames":
            track.u_px, track.v_px = to_film_pixels(camera, options, track.u_px, track.v_px)
        angles = frames.finish(track)
        if partial:
            kept = run.close(partial_reason=partial)
    rows = len(tracking.rows)
    if partial == "interrupted by the user":
        raise RunInterrupted(f"{path}: interrupted by the user at frame {rows} (partial run file kept: {kept})", kept)
    if partial:
        raise PartialRunError(f"{partial} ({rows} frames tracked; partial run file kept: {kept})", kept)
    return track, angles


def _require_tracked(run, tracking: FilmTracking, path, partial: str) -> None:
    """The run file discarded and the film's error raised where nothing was tracked: no frame decoded, or the film
    ended before a start was found (an earlier run file then stays as it was)."""
    if not tracking.rows:
        run.discard()
        raise DrogueError(partial or f"{path}: no frame could be decoded")
    if not tracking.started and not partial:
        run.discard()
        error, frame = tracking.not_found
        raise not_started(error, tracking.first_frame, frame)


class _FrameWriter:
    """What each frame the trackers are done with leaves in the run file: its preview and annotations (every
    ``image_every``), its canopies (``--canopy``), the start frame's canopy-size check, and the tracks and angles
    block by block. ``images`` holds the film's frames until they are done (a start is confirmed over several)."""

    def __init__(
        self,
        run,
        results: ResultStream,
        tracking: FilmTracking,
        reader: FilmReader,
        sync: Sync,
        options: TrackOptions,
        fps: float,
        measurer: CanopyMeasurer | None,
        weave: WeaveRegistration | None = None,
    ):
        self.run, self.results, self.tracking, self.reader, self.weave = run, results, tracking, reader, weave
        self.camera, self.vehicle = tracking.camera, tracking.vehicle
        self.sync, self.options, self.fps, self.measurer = sync, options, fps, measurer
        self.images: dict[int, NDArray[np.uint8]] = {}
        self.canopies: list[list[CanopyRow]] = []  # each frame's, as many as the track's rows
        self.warnings: list[str] = []
        self.sized = False

    def write(self, done: list[Done]) -> None:
        options, names = self.options, self.tracking.names
        for f, _, samples in done:
            shown_image = self.images.pop(f)
            if samples is not None and not self.sized:  # the start frame: its canopies against the vehicle file's
                self.sized = True
                self.warnings.extend(_size_check(self.camera, self.vehicle, options, shown_image, samples))
            if self.measurer is not None:
                self.canopies.append(_canopies(self.measurer, self.camera, options, f, shown_image, samples, len(names)))
            if samples is not None and options.image_every > 0 and f % options.image_every == 0:
                bet = self.sync.bet(options.film_start_s + f / self.fps)
                self.run.write("/camera/image", bet, compressed_image_message(_preview(shown_image, options.image_scale), bet, quality=80))
                shown = [(n, *to_film_pixels(self.camera, options, s.u_px, s.v_px), int(s.status)) for n, s in zip(names, samples)]
                self.run.write("/camera/annotations", bet, annotation(shown, bet, options.image_scale))
        self.results.block(self.tracking.rows, self.reader.report, self.canopies if self.measurer else None)

    def finish(self, track: FilmTrack) -> TrackedAngles:
        """The last block flushed and the run's summary written: the track's angles."""
        if self.weave is not None:
            self.weave.end_of_film()
        self.results.block(self.tracking.rows, self.reader.report, self.canopies if self.measurer else None, flush=True)
        angles = self.results.angles()
        weave = self.weave.record() if self.weave is not None else {"registered": False, "reason": "not asked for (--no-weave)"}
        self.results.finish(track, angles, {"weave": weave})
        return angles


def _canopies(measurer: CanopyMeasurer, camera: Camera, options: TrackOptions, f: int, image, samples, chutes: int) -> list[CanopyRow]:
    """Frame ``f``'s canopies measured next to its measured vents (film pixels, on the film's own frame)."""
    if samples is None:
        return [CanopyRow.none()] * chutes
    vents = []
    for s in samples:
        if s.status in MEASURED:
            u, v = to_film_pixels(camera, options, np.array([s.u_px]), np.array([s.v_px]))
            vents.append((float(u[0]), float(v[0])))
        else:
            vents.append(None)
    return measurer.measure(f, image, vents, [s.sigma_px for s in samples])


def _size_check(camera: Camera, vehicle: Vehicle, options: TrackOptions, image, samples) -> list[str]:
    """The start frame's canopies against the vehicle file's: one line if they are certainly not its size."""
    if not all(s.status in MEASURED for s in samples):
        return []
    u, v = to_film_pixels(camera, options, np.array([s.u_px for s in samples]), np.array([s.v_px for s in samples]))
    note = size_mismatch(canopy_sizes(image, camera, vehicle, list(zip(u.tolist(), v.tolist()))), vehicle)
    return [note] if note else []


def _open_run(
    run, camera: Camera, vehicle: Vehicle, sync: Sync, options: TrackOptions, film: _Film, names: tuple[str, ...], weave=None
) -> ResultStream:
    """The run file's topics, the frame rate and the calibration and vehicle files, before the first frame."""
    run.add_topic("/camera/calibration", "foxglove.CameraCalibration")
    results = ResultStream(run, names, camera, vehicle, sync, options, film.fps, weave)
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

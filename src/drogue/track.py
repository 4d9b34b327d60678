"""The tracking pipeline: film -> vents on every frame -> attach-point angles on BET -> run file.

video (frames) -> detect (first frame) -> correlate (every frame, both vents) ->
undistort -> angles (at each attach point, through the vehicle geometry) -> BET
sync -> run file. Each stage is its own module; this one strings them together
and does the writing (the edge).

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
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from numpy.typing import NDArray

from drogue.angles import AngleSeries, angles_to_direction, direction_to_angles, effective_direction, ray_to_riser_direction
from drogue.camera import Camera, camera_to_body, pixels_to_camera_rays, pixels_to_undistorted_pixels, undistort_frame, undistorted_pixels_to_pixels
from drogue.errors import DrogueError, PartialRunError, RunInterrupted
from drogue.sync import Sync
from drogue.timebase import is_video_rate, resolve_frame_rate
from drogue.tracking.backward import FB_SEGMENT_FRAMES, BackwardPasses, CropStore
from drogue.tracking.correlate import MEASURED, Status, TrackerSettings, UncertaintyModel, VentTracker, grey_crop
from drogue.tracking.detect import expected_sizes_px, find_drogues
from drogue.tracking.geometry import covering_matrix, vent_geometry
from drogue.tracking.reacquire import Reacquisition
from drogue.tracking.structure import FilmNoise
from drogue.tracking.telecine import Pulldown, scan_pulldown
from drogue.tracking.vent_edge import fit_vent_edge
from drogue.tracking.video import DecodeReport, FilmReader, probe
from drogue.vehicle import Vehicle

#: PA-1 film time of the bundled sample's first frame (the paper's "drogues in view").
PA1_FILM_START = "01:39:31.355"
PA1_SYNC = "BET=film+11:20:54.890"


@dataclass(frozen=True)
class TrackOptions:
    """How to track a film.

    Attributes
    ----------
    init : list of (u, v) or None
        Vent pixels on the first frame, in vehicle chute order; None finds them.
    undistort : "points" or "frames"
        Track on the film as it is and undistort the tracked points (default), or
        undistort every frame first and track on the ideal view.
    image_every : int
        Store every Nth frame (JPEG) with the track annotations; 0 stores none.
    image_scale : float
        Size of the stored frames relative to the film's (0.5: 960x540 for a 1080p
        scan, a third of the cost of full size, which would take a quarter of the
        tracking's time); the annotations are drawn at the same scale.
    film_start_s : float
        Film time of the first frame, s.
    fps : float or None
        The camera's frame rate, frames/s: film time is frame / fps (default: the camera
        file's, else the container's unless it is a video rate: :func:`drogue.timebase.resolve_frame_rate`).
    settings : TrackerSettings
    forward_backward : bool
        Run the backward pass to measure drift.
    backward_stride : int
        The backward pass steps this many frames at a time (the forward pass steps every
        frame): 4 quarters its cost and still re-tracks every segment end to end, so
        drift and lock-on to the wrong thing still show; the forward-backward
        disagreement is then reported on every fourth frame (50 a second at 200 frames/s).
    scale_calibration : bool
        A film scanned at another resolution than the calibration's is tracked with
        the calibration scaled to it (otherwise it is refused).
    start_within_s : float
        Without ``init``: how far into the film (s of film) both drogues are looked for, on
        every 20th of a second, when they are not both in view on the first frame; the
        frames before they are found are recorded with both vents lost.
    deinterlace : bool
        Track each frame's top field (a transfer with a field pulldown: its combed frames).
    """

    init: list[tuple[float, float]] | None = None
    undistort: Literal["points", "frames"] = "points"
    image_every: int = 10
    image_scale: float = 0.5
    film_start_s: float = 0.0
    fps: float | None = None
    settings: TrackerSettings = field(default_factory=TrackerSettings)
    forward_backward: bool = True
    backward_stride: int = 4
    scale_calibration: bool = False
    start_within_s: float = 2.0
    deinterlace: bool = False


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

    @property
    def measured(self) -> NDArray[np.bool_]:
        """(C, F): the vent was measured (tracked or re-acquired)."""
        return np.isin(self.status, MEASURED)


@dataclass
class TrackedAngles:
    """The angles stage's result: attach-point angles with uncertainties, NaN where unmeasured."""

    chute_names: tuple[str, ...]
    bet_s: NDArray[np.float64]
    pitch_deg: NDArray[np.float64]        # (C, F)
    yaw_deg: NDArray[np.float64]
    sigma_pitch_deg: NDArray[np.float64]
    sigma_yaw_deg: NDArray[np.float64]
    u_ideal_px: NDArray[np.float64]
    v_ideal_px: NDArray[np.float64]
    effective_pitch_deg: NDArray[np.float64]  # (F,)
    effective_yaw_deg: NDArray[np.float64]
    sigma_effective_pitch_deg: NDArray[np.float64]
    sigma_effective_yaw_deg: NDArray[np.float64]
    attach_correction_deg: NDArray[np.float64]  # (C, F) angle between camera ray and riser direction

    def series(self, source: str = "") -> AngleSeries:
        """The angles as the series type the analysis stages take (NaN where a vent was not measured)."""
        return AngleSeries(bet_s=self.bet_s, pitch_deg=self.pitch_deg, yaw_deg=self.yaw_deg, chute_names=self.chute_names,
                           source=source, effective_pitch_deg=self.effective_pitch_deg,
                           effective_yaw_deg=self.effective_yaw_deg, kind="tracked")  # fmt: skip


def riser_angles(camera: Camera, vehicle: Vehicle, c: int, uv: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """Attach-point pitch and yaw (deg) of chute ``c``'s vent seen at distorted pixels ``uv`` (..., 2), and the
    angle between the camera ray and the riser direction (deg): the camera model, through the vehicle geometry."""
    chute = vehicle.chutes[c]
    mounting = camera.require_mounting()
    rays = camera_to_body(camera, pixels_to_camera_rays(camera, uv))
    d = ray_to_riser_direction(mounting.position_m, rays, chute.attach_point_m, chute.trailing_distance_m)
    pitch, yaw = direction_to_angles(d)
    correction = np.degrees(np.arccos(np.clip(np.sum(d * rays, axis=-1), -1, 1)))
    return pitch, yaw, correction


def track_angles(track: FilmTrack, camera: Camera, vehicle: Vehicle, sync: Sync) -> TrackedAngles:
    """Convert a film's tracks into attach-point drogue angles on BET.

    Pixel -> undistorted ray (camera model) -> body frame (mounting) -> the vent on
    that ray at the trailing distance from the attach point -> pitch, yaw. The
    pixel uncertainty is propagated by the local derivatives of the angles.
    """
    if not isinstance(track, FilmTrack):
        raise TypeError(f"track_angles needs a FilmTrack (from track_film), got {type(track).__name__}")
    C, F = track.u_px.shape
    pitch = np.full((C, F), np.nan)
    yaw, s_pitch, s_yaw, correction = (np.full((C, F), np.nan) for _ in range(4))
    ideal = np.full((C, F, 2), np.nan)
    measured = track.measured
    for c in range(C):
        keep = measured[c]
        if not keep.any():
            continue
        uv = np.stack([track.u_px[c, keep], track.v_px[c, keep]], axis=-1)
        p, y, corr = riser_angles(camera, vehicle, c, uv)
        h = 0.5
        pu, yu, _ = riser_angles(camera, vehicle, c, uv + [h, 0])
        pv, yv, _ = riser_angles(camera, vehicle, c, uv + [0, h])
        sigma = track.sigma_px[c, keep]
        pitch[c, keep], yaw[c, keep], correction[c, keep] = p, y, corr
        s_pitch[c, keep] = sigma * np.hypot((pu - p) / h, (pv - p) / h)
        s_yaw[c, keep] = sigma * np.hypot((yu - y) / h, (yv - y) / h)
        ideal[c, keep] = pixels_to_undistorted_pixels(camera, uv)
    eff_pitch, eff_yaw = direction_to_angles(effective_direction(*angles_to_direction(pitch, yaw)))
    # chutes' errors independent; the effective angle is close to their mean
    s_eff_pitch = np.sqrt(np.sum(s_pitch**2, axis=0)) / C
    s_eff_yaw = np.sqrt(np.sum(s_yaw**2, axis=0)) / C
    return TrackedAngles(
        chute_names=track.chute_names, bet_s=sync.bet(track.film_time_s), pitch_deg=pitch, yaw_deg=yaw,
        sigma_pitch_deg=s_pitch, sigma_yaw_deg=s_yaw, u_ideal_px=ideal[..., 0], v_ideal_px=ideal[..., 1],
        effective_pitch_deg=eff_pitch, effective_yaw_deg=eff_yaw, sigma_effective_pitch_deg=s_eff_pitch,
        sigma_effective_yaw_deg=s_eff_yaw, attach_correction_deg=correction,
    )  # fmt: skip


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


def _annotation(track_samples: list[tuple[str, float, float, int]], bet_s: float, scale: float = 1.0) -> dict:
    """``foxglove.ImageAnnotations`` of the vents (film pixels) on an image ``scale`` times the film's size."""
    from drogue.timebase import foxglove_time

    colours = {0: (0.1, 1.0, 0.2), 1: (1.0, 0.8, 0.0), 2: (1.0, 0.1, 0.1), 3: (0.2, 0.7, 1.0)}
    names = {0: "tracked", 1: "coasted", 2: "lost", 3: "re-acquired"}
    stamp = foxglove_time(bet_s)
    circles, texts = [], []
    for name, u, v, status in track_samples:
        if not np.isfinite(u):
            continue
        r, g, b = colours[status]
        # Foxglove's pixel origin is the top-left corner of the top-left pixel: half a pixel from OpenCV's
        x, y = (u + 0.5) * scale, (v + 0.5) * scale
        circles.append({"timestamp": stamp, "position": {"x": x, "y": y}, "diameter": 24.0 * scale, "thickness": 2.0,
                        "fill_color": {"r": 0, "g": 0, "b": 0, "a": 0}, "outline_color": {"r": r, "g": g, "b": b, "a": 1.0}})  # fmt: skip
        texts.append({"timestamp": stamp, "position": {"x": x + 16 * scale, "y": y - 15 * scale}, "text": f"{name} {names[status]}",
                      "font_size": 14.0, "text_color": {"r": r, "g": g, "b": b, "a": 1.0},
                      "background_color": {"r": 0, "g": 0, "b": 0, "a": 0.5}})  # fmt: skip
    return {"circles": circles, "points": [], "texts": texts}


def track_film(path: str | os.PathLike, out_path: str | os.PathLike, camera: Camera, vehicle: Vehicle, sync: Sync,
               options: TrackOptions = TrackOptions(), provenance_record: dict | None = None,
               progress: Callable[[int, int], None] | None = None) -> tuple[FilmTrack, TrackedAngles]:  # fmt: skip
    """Track one film and write its run file (atomically; partial on a fault or Ctrl-C).

    Raises
    ------
    DrogueError
        Resolution different from the calibration's, drogues not found on the
        first frame, or a decoding fault (after the partial run file is written).
    """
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


def _track_film(path, out_path, camera: Camera, vehicle: Vehicle, sync: Sync, options: TrackOptions,
                provenance_record: dict | None, progress: Callable[[int, int], None] | None) -> tuple[FilmTrack, TrackedAngles]:  # fmt: skip
    from drogue.runfile import RunWriter, camera_calibration_message, compressed_image_message, provenance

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
    fps = rate.fps
    _check_init(options, vehicle, camera.size)
    pulldown = None
    if is_video_rate(info.fps) and rate.note:  # a movie for video playing a faster camera: a transfer with pulldown?
        pulldown = scan_pulldown(path, options.deinterlace)
    elif options.deinterlace:
        pulldown = Pulldown(info.frame_count, (), (), deinterlaced=True, film=str(path))
    reader = FilmReader(path, fps=fps, skip=pulldown.repeated_frames if pulldown else (), deinterlace=options.deinterlace)
    frame_count = reader.film_frame_count  # every input checked before the run file is touched
    names = tuple(c.name for c in vehicle.chutes)
    C = len(names)
    _, vent_px = expected_sizes_px(camera, vehicle)
    settings = options.settings
    if settings.vent_diameter_px == 0:
        from dataclasses import replace

        settings = replace(settings, vent_diameter_px=vent_px)
    ideal = options.undistort == "frames"
    trackers = [VentTracker(n, settings, geometry=vent_geometry(camera, vehicle, c, ideal)) for c, n in enumerate(names)]
    reacquisition = Reacquisition(camera, vehicle, trackers, vent_px)
    rows: list[list] = []  # per frame: [(u, v, sigma, score, psr, status) per chute]
    store = CropStore(settings.template_radius_px + settings.search_radius_px + 12, camera.size)
    # the backward passes share the forward trackers' geometry (and its cache)
    backward = BackwardPasses(settings, [t.geometry for t in trackers], camera.size, options.backward_stride) if options.forward_backward else None
    record = provenance_record or provenance(inputs=[path])
    out_path = Path(out_path)
    partial = ""
    with RunWriter(out_path, record) as run:
        run.add_topic("/camera/calibration", "foxglove.CameraCalibration")
        results = ResultStream(run, names, camera, vehicle, sync, options, fps)
        run.add_metadata("frame_rate", rate.as_dict() | (pulldown.as_dict() if pulldown else {}))
        if options.image_every > 0:
            run.add_topic("/camera/image", "foxglove.CompressedImage")
            run.add_topic("/camera/annotations", "foxglove.ImageAnnotations")
        if camera.source and Path(camera.source).is_file():
            run.attach_file(camera.source, name="calibration.yaml")
        if vehicle.source and Path(vehicle.source).is_file():
            run.attach_file(vehicle.source, name="vehicle.yaml")
        started = False
        noise = None
        first_frame, detect_every = 0, max(1, round(fps / 20))
        not_found: tuple[DrogueError, int] | None = None  # the last start that failed, and its frame
        try:
            for frame in reader:
                f = frame.index
                image = undistort_frame(camera, frame.image) if options.undistort == "frames" else frame.image
                bet = sync.bet(options.film_start_s + f / fps)
                if not started:
                    if noise is None:
                        run.write("/camera/calibration", bet, camera_calibration_message(camera, bet))
                        noise = FilmNoise(image)  # the film's noise, measured once, for every structure map
                        for t in trackers:
                            t.noise = noise
                        reacquisition.noise = noise
                        first_frame = f
                    starts = None
                    if options.init is not None or (f - first_frame) % detect_every == 0:
                        try:
                            starts = _initial_vents(image, camera, vehicle, options, f, vent_px, noise)
                        except DrogueError as exc:
                            if options.init is not None or f - first_frame + detect_every > options.start_within_s * fps:
                                raise _not_started(exc, first_frame, f) from None
                            not_found = (exc, f)
                    if starts is None:  # not both in view yet: both lost, nothing extrapolated
                        rows.append([(np.nan, np.nan, np.nan, np.nan, np.nan, int(Status.LOST))] * C)
                        store.add(image, [None] * C)
                        results.block(rows, reader.report)
                        if progress is not None:
                            progress(f + 1, frame_count)
                        continue
                    starts = [_refine_start(image, u, v, vent_px, t.geometry, settings.uncertainty) for t, (u, v) in zip(trackers, starts)]
                    samples = [t.start(image, f, u, v, sigma_px=s) for t, (u, v, s) in zip(trackers, starts)]
                    for c, (u, v, _) in enumerate(starts):
                        reacquisition.remember(image, c, u, v)
                    started = True
                else:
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
                # a lost vent is searched for where the image motion of a vent still measured takes it
                moving = [o for o in range(C) if rows and samples[o].status in MEASURED and rows[-1][o][5] in MEASURED]
                if moving:
                    du, dv = samples[moving[0]].u_px - rows[-1][moving[0]][0], samples[moving[0]].v_px - rows[-1][moving[0]][1]
                    for tracker in trackers:
                        tracker.carry(du, dv)  # only moves the lost ones
                    reacquisition.carry(du, dv)
                samples = reacquisition.search(image, f, samples)
                rows.append([(s.u_px, s.v_px, s.sigma_px, s.score, s.psr, int(s.status)) for s in samples])
                store.add(image, [(s.u_px, s.v_px) if s.status in MEASURED else None for s in samples])
                if backward is not None and len(store.crops) == FB_SEGMENT_FRAMES:
                    backward.submit(len(rows) - FB_SEGMENT_FRAMES, rows[-FB_SEGMENT_FRAMES:], store.crops)
                    store.crops = []
                if backward is not None:
                    backward.advance()
                if options.image_every > 0 and f % options.image_every == 0:
                    run.write("/camera/image", bet, compressed_image_message(_preview(frame.image, options.image_scale), bet, quality=80))
                    shown = [(n, *_to_film_pixels(camera, options, s.u_px, s.v_px), int(s.status)) for n, s in zip(names, samples)]
                    run.write("/camera/annotations", bet, _annotation(shown, bet, options.image_scale))
                results.block(rows, reader.report)
                if progress is not None:
                    progress(f + 1, frame_count)
        except KeyboardInterrupt:
            partial = "interrupted by the user"
        except DrogueError:
            if not started:  # nothing tracked: no partial file, and an earlier run file stays as it was
                run.discard()
            raise
        finally:
            reader.close()
        if reader.report.decode_error and not partial:
            partial = reader.report.decode_error
        if not rows:
            run.discard()
            raise DrogueError(partial or f"{path}: no frame could be decoded")
        if not started and not partial:
            run.discard()
            raise _not_started(not_found[0], first_frame, not_found[1])  # the film ended first
        track = _assemble(names, rows, fps, options, reader.report, [t.rekeys for t in trackers], partial)
        track.pulldown = pulldown
        if backward is not None:
            if not partial and len(store.crops) >= 3:
                backward.submit(len(rows) - len(store.crops), rows[-len(store.crops):], store.crops)
            track.fb_error_px = backward.collect(track.fb_error_px, finish=not partial)  # the tracker's own pixels
        if options.undistort == "frames":
            track.u_px, track.v_px = _to_film_pixels(camera, options, track.u_px, track.v_px)
        results.block(rows, reader.report, flush=True)
        angles = results.angles()
        results.finish(track, angles)
        if partial:
            kept = run.close(partial_reason=partial)
    if partial == "interrupted by the user":
        raise RunInterrupted(f"{path}: interrupted by the user at frame {len(rows)} (partial run file kept: {kept})", kept)
    if partial:
        raise PartialRunError(f"{partial} ({len(rows)} frames tracked; partial run file kept: {kept})", kept)
    return track, angles


def _check_init(options: TrackOptions, vehicle: Vehicle, size: tuple[int, int]) -> None:
    """``--init``'s vents, one per chute and inside the frame (film pixels)."""
    if options.init is None:
        return
    if len(options.init) != len(vehicle.chutes):
        raise DrogueError(f"--init: {len(options.init)} vents given, the vehicle has {len(vehicle.chutes)} chutes")
    width, height = size
    for (u, v), chute in zip(options.init, vehicle.chutes):
        if not (0 <= u < width and 0 <= v < height):
            raise DrogueError(f"--init {u:g},{v:g}: outside the {width}x{height} frame ({chute.name})")


def _not_started(error: DrogueError, first_frame: int, frame: int) -> DrogueError:
    """The detector's error, saying which frames were searched when there were several."""
    return DrogueError(f"{error}" + (f" (looked for on frames {first_frame}-{frame})" if frame > first_frame else ""))


def _preview(image: NDArray[np.uint8], scale: float) -> NDArray[np.uint8]:
    """The frame as stored in the run file: ``scale`` times its size (area-averaged)."""
    if scale == 1.0:
        return image
    size = (max(1, round(image.shape[1] * scale)), max(1, round(image.shape[0] * scale)))
    return cv2.resize(image, size, interpolation=cv2.INTER_AREA if scale < 1 else cv2.INTER_LINEAR)


def _to_film_pixels(camera: Camera, options: TrackOptions, u, v):
    """Tracker pixels -> distorted film pixels (a no-op unless frames were undistorted)."""
    if options.undistort != "frames":
        return u, v
    uv = undistorted_pixels_to_pixels(camera, np.stack([np.asarray(u, float), np.asarray(v, float)], axis=-1))
    return uv[..., 0], uv[..., 1]


def _initial_vents(image: NDArray[np.uint8], camera: Camera, vehicle: Vehicle, options: TrackOptions, frame: int,
                   vent_px: float, noise: FilmNoise) -> list[tuple[float, float]]:  # fmt: skip
    if options.init is None:
        detections = find_drogues(image, camera, vehicle, frame, noise)
        return [(d.u_px, d.v_px) for d in detections]
    out = []
    gray = grey_crop(image, 0, 0, image.shape[1], image.shape[0])
    for u, v in options.init:  # checked by _check_init before the run file was opened
        if options.undistort == "frames":
            u, v = pixels_to_undistorted_pixels(camera, np.array([u, v]))
        fit = fit_vent_edge(gray, float(u), float(v), vent_px, iterations=3)
        if fit is None or np.hypot(fit.u_px - u, fit.v_px - v) > 2 * vent_px:
            out.append((float(u), float(v)))
        else:
            out.append((fit.u_px, fit.v_px))
    return out


def _refine_start(image: NDArray[np.uint8], u: float, v: float, vent_px: float, geometry,
                  uncertainty: UncertaintyModel) -> tuple[float, float, float]:  # fmt: skip
    """The first frame's vent, refitted with the geometry (as every later frame is), and its sigma (pixels).

    Fitted, the sigma is the fit's as on any frame (its residual, and how far it moved the start
    the detector or ``--init`` gave: a rough start costs sigma, never a silent bias); not fitted,
    the start stands with a quarter of the vent's diameter, the scale of the detectors' scatter.
    """
    gray = grey_crop(image, 0, 0, image.shape[1], image.shape[0])
    g = geometry(u, v)
    fit = fit_vent_edge(gray, u, v, vent_px, iterations=3, shape=g.shape, exclude_toward=g.confluence_px)
    shift = np.hypot(fit.u_px - u, fit.v_px - v) if fit is not None else np.inf
    if shift > max(2.0, vent_px / 3):  # the detectors' scatter is a few pixels; a fit further off is another edge
        return u, v, vent_px / 4
    return fit.u_px - g.outline_offset_px[0], fit.v_px - g.outline_offset_px[1], uncertainty.fitted_px(fit.residual_px, shift)


def _assemble(names, rows, fps, options, report, rekeys, partial, first_frame: int = 0) -> FilmTrack:
    data = np.array(rows, dtype=np.float64)  # (F, C, 6)
    frame = first_frame + np.arange(data.shape[0])
    return FilmTrack(
        chute_names=names, frame=frame, film_time_s=options.film_start_s + frame / fps,
        u_px=data[:, :, 0].T.copy(), v_px=data[:, :, 1].T.copy(), sigma_px=data[:, :, 2].T.copy(),
        score=data[:, :, 3].T.copy(), psr=data[:, :, 4].T.copy(), status=data[:, :, 5].T.astype(np.int64),
        fb_error_px=np.full((len(names), frame.size), np.nan), rekeys=rekeys, decode=report, partial_reason=partial,
    )  # fmt: skip


def track_summary(track: FilmTrack, angles: TrackedAngles, sync: Sync) -> dict:
    """Per chute: frames measured/coasted/lost, forward-backward drift, the attach-point correction."""
    out: dict = {"frames": int(track.frame.size), "partial": track.partial_reason, "duplicated_frames": track.decode.duplicated_frames(),
                 "dropped_before_frames": dropped_frames(track), "timestamp_faults": track.decode.timestamp_faults,
                 "sync": {"used": sync.used, "bet_minus_film_s": sync.bet_minus_film_s,
                          "checks": [asdict(c) for c in sync.checks]}, "chutes": {},
                 "repeated_frames": list(track.pulldown.repeated_frames) if track.pulldown else [],
                 "frame_warnings": track.pulldown.warnings() if track.pulldown else []}  # fmt: skip
    for c, name in enumerate(track.chute_names):
        status = track.status[c]
        fb = track.fb_error_px[c]
        corr = angles.attach_correction_deg[c]
        out["chutes"][name] = {
            "tracked": int((status == Status.TRACKED).sum()), "coasted": int((status == Status.COASTED).sum()),
            "lost": int((status == Status.LOST).sum()), "reacquired": int((status == Status.REACQUIRED).sum()),
            "keyframe_renewals": int(track.rekeys[c]),
            "median_sigma_px": float(np.nanmedian(track.sigma_px[c])) if np.isfinite(track.sigma_px[c]).any() else None,
            "fb_rms_px": float(np.sqrt(np.nanmean(fb**2))) if np.isfinite(fb).any() else None,
            "fb_max_px": float(np.nanmax(fb)) if np.isfinite(fb).any() else None,
            "attach_correction_mean_deg": float(np.nanmean(corr)) if np.isfinite(corr).any() else None,
            "attach_correction_max_deg": float(np.nanmax(corr)) if np.isfinite(corr).any() else None,
        }  # fmt: skip
    return out


STREAM_FRAMES = 25
"""Frames per block of tracks and angles written as the film is tracked (1/8 s of PA-1 film;
with the run file's 32 KB chunks, a killed run is recoverable to within its last ~60 frames,
at 0.2 ms of CPU a frame: a block's tables cost ~5 ms whatever their length)."""


class ResultStream:
    """The run file's tracks and angles, written block by block as the frames are tracked.

    Every sample's angles depend on that sample alone, so the blocks' angles are the whole
    film's to within 1e-7 deg (OpenCV's iterative point undistortion rounds by the batch it
    is handed); :meth:`angles` gives them back joined, as written. The forward-backward drift, known only when the backward
    passes end, goes to its own topic ``/track/forward_backward`` at the end (the
    ``fb_error_px`` field of ``/track/<chute>`` stays null).
    """

    def __init__(self, run, names: tuple[str, ...], camera: Camera, vehicle: Vehicle, sync: Sync, options: TrackOptions, fps: float):
        from drogue.runfile import ANGLES_SCHEMA, angles_schema

        self.run, self.names, self.camera, self.vehicle, self.sync, self.options, self.fps = run, names, camera, vehicle, sync, options, fps
        self.written = 0
        self.blocks: list[TrackedAngles] = []
        track_schema = {"title": "drogue.VentTrack", "type": "object", "properties": {
            k: {"type": "number"} for k in ("bet_s", "frame", "film_time_s", "u_px", "v_px", "u_ideal_px", "v_ideal_px",
                                             "sigma_px", "score", "psr", "status", "fb_error_px")}}  # fmt: skip
        schema = angles_schema(len(names))
        for n in range(1, len(names) + 1):
            for key in ("sigma_pitch_deg", "sigma_yaw_deg", "status"):
                schema["properties"][f"chute{n}_{key}"] = {"type": "number"}
        schema["properties"]["sigma_pitch_deg"] = {"type": "number"}
        schema["properties"]["sigma_yaw_deg"] = {"type": "number"}
        run.add_topic("/drogue/angles", ANGLES_SCHEMA, schema)
        for name in names:
            run.add_topic(f"/track/{name}", "drogue.VentTrack", track_schema)

    def block(self, rows: list, report: DecodeReport, flush: bool = False) -> None:
        """Write the rows not yet written, if a block's worth (or all of them with ``flush``)."""
        if len(rows) - self.written < (1 if flush else STREAM_FRAMES):
            return
        start = self.written
        track = _assemble(self.names, rows[start:], self.fps, self.options, report, [0] * len(self.names), "", first_frame=start)
        if self.options.undistort == "frames":
            track.u_px, track.v_px = _to_film_pixels(self.camera, self.options, track.u_px, track.v_px)
        angles = track_angles(track, self.camera, self.vehicle, self.sync)
        self._write(track, angles)
        self.blocks.append(angles)
        self.written = len(rows)
        self.run.flush()

    def _write(self, track: FilmTrack, angles: TrackedAngles) -> None:
        import pandas as pd

        table = {"bet_s": angles.bet_s, "pitch_deg": angles.effective_pitch_deg, "yaw_deg": angles.effective_yaw_deg,
                 "sigma_pitch_deg": angles.sigma_effective_pitch_deg, "sigma_yaw_deg": angles.sigma_effective_yaw_deg}  # fmt: skip
        tables = {}
        for c, name in enumerate(self.names):
            table |= {f"{name}_pitch_deg": angles.pitch_deg[c], f"{name}_yaw_deg": angles.yaw_deg[c],
                      f"{name}_sigma_pitch_deg": angles.sigma_pitch_deg[c], f"{name}_sigma_yaw_deg": angles.sigma_yaw_deg[c],
                      f"{name}_status": track.status[c].astype(np.int64)}  # fmt: skip
            tables[f"/track/{name}"] = pd.DataFrame({
                "bet_s": angles.bet_s, "frame": track.frame.astype(np.int64), "film_time_s": track.film_time_s,
                "u_px": track.u_px[c], "v_px": track.v_px[c], "u_ideal_px": angles.u_ideal_px[c], "v_ideal_px": angles.v_ideal_px[c],
                "sigma_px": track.sigma_px[c], "score": track.score[c], "psr": track.psr[c],
                "status": track.status[c].astype(np.int64), "fb_error_px": np.full(track.frame.size, np.nan)})  # fmt: skip
        tables["/drogue/angles"] = pd.DataFrame(table)
        self.run.write_frames(tables)  # frame by frame across the topics: a cut leaves them equal, to one frame

    def angles(self) -> TrackedAngles:
        """The angles of every block written, joined: what the run file holds."""
        from dataclasses import fields

        joined = {}
        for f in fields(TrackedAngles):
            values = [getattr(b, f.name) for b in self.blocks]
            joined[f.name] = np.concatenate(values, axis=-1) if isinstance(values[0], np.ndarray) else values[0]
        return TrackedAngles(**joined)

    def finish(self, track: FilmTrack, angles: TrackedAngles) -> None:
        """The forward-backward drift and the film's records, once it is all tracked."""
        import pandas as pd

        names, sync, options = self.names, self.sync, self.options
        self.run.add_topic("/track/forward_backward", "drogue.ForwardBackward", {"title": "drogue.ForwardBackward", "type": "object",
                           "properties": {k: {"type": "number"} for k in ("bet_s", "frame", *[f"{n}_fb_error_px" for n in names])}})  # fmt: skip
        drift = {f"{n}_fb_error_px": track.fb_error_px[c] for c, n in enumerate(names)}
        self.run.write_frame("/track/forward_backward", pd.DataFrame({"bet_s": angles.bet_s, "frame": track.frame.astype(np.int64)} | drift))
        summary = track_summary(track, angles, sync)
        self.run.add_metadata("sync", {"used": sync.used, "bet_minus_film_s": sync.bet_minus_film_s, "checks": summary["sync"]["checks"],
                                       "warnings": sync.warnings()})  # fmt: skip
        self.run.add_metadata("decode", {"frames": summary["frames"], "container_frame_count": track.decode.frames_read,
                                         "error": track.decode.decode_error, "duplicated_frames": summary["duplicated_frames"],
                                         "dropped_before_frames": summary["dropped_before_frames"],
                                         "timestamp_faults": summary["timestamp_faults"]})  # fmt: skip
        self.run.add_metadata("tracking", {"options": {k: v for k, v in asdict(options).items() if k != "init"} | {"init": options.init},
                                           "chutes": summary["chutes"]})  # fmt: skip

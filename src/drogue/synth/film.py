"""A whole synthetic film: planned from its spec, rendered in order, written atomically, with its truth files."""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import threading
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
from numpy.typing import NDArray

from drogue.angles import AngleSeries, CanopySeries
from drogue.atomic import write_atomic
from drogue.camera import Camera
from drogue.errors import DrogueError
from drogue.runfile import ANGLES_SCHEMA, RunWriter, angles_schema, camera_calibration_message
from drogue.synth.looks import PRESETS, FilmLook, family_for, film_look, film_vehicle
from drogue.synth.render import FramePlan, SceneRenderer, plan_frames
from drogue.synth.truth import compute_truth
from drogue.synth.world import CanopyMotion, ConingMotion, FilmClock, FlownCanopy, FrameTiming, Perturbations, perturbed_camera, plan_timing
from drogue.timebase import format_clock
from drogue.vehicle import Vehicle
from drogue.videofile import VideoWriter


@dataclass(frozen=True)
class SynthSpec:
    """Everything that decides a synthetic film (with the camera and vehicle files)."""

    preset: str = "pa1"
    frames: int = 700
    seed: int = 1
    clock: FilmClock = FilmClock()
    perturbations: Perturbations = Perturbations()
    allow_out_of_frame: bool | None = None  # None: the preset decides
    look: str | None = None  # an appearance family (LOOK_FAMILIES) or "random", drawn on the preset's look; None: the preset's
    canopy: CanopyMotion = CanopyMotion()  # the canopies' own motion on their risers (stretch, lean); default none

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class SynthFilm:
    """A planned film: truth and the renderer's inputs, before any pixel is drawn."""

    spec: SynthSpec
    camera_true: Camera
    vehicle: Vehicle  # the vehicle the film shows (the look may scale its canopies: film_vehicle)
    look: FilmLook
    series: AngleSeries
    timing: FrameTiming
    plan: FramePlan
    truth: pd.DataFrame
    bet_zero_s: float
    motion: ConingMotion | None = None  # the coning motion flown (None: the angle series given)
    flown_canopy: CanopySeries | None = None  # the canopies as the flight gave them (None: spec.canopy)

    @property
    def look_family(self) -> str | None:
        """The appearance family drawn (``random`` resolved), or None for the preset's own look."""
        return None if self.spec.look is None else family_for(self.spec.look, self.spec.seed).name


def plan_film(
    spec: SynthSpec,
    camera: Camera,
    vehicle: Vehicle,
    series: AngleSeries | None = None,
    look: FilmLook | None = None,
    flown_canopy: CanopySeries | None = None,
) -> SynthFilm:
    """Plan a film: timing, motion, truth and every random draw; check the truth is renderable.

    Parameters
    ----------
    spec : SynthSpec
    camera : Camera
        The calibration (the perturbations are applied on top for rendering).
    vehicle : Vehicle
    series : AngleSeries or None
        Per-chute angles (``--angles``); None uses the preset's coning motion.
    look : FilmLook or None
        Overrides the preset's look and ``spec.look`` (the preset's motion is kept).
    flown_canopy : CanopySeries or None
        The canopies' riser lengths and axes as the flight of ``series`` gave them (a simulated run's
        ``/sim/canopy``), in place of ``spec.canopy``.

    Raises
    ------
    DrogueError
        An unknown preset, an angle series that does not cover the film or does
        not name the vehicle's chutes, or a vent that leaves the frame when that
        is not allowed (naming the frame, chute and BET).
    """
    if spec.preset not in PRESETS:
        raise DrogueError(f"--preset {spec.preset!r}: unknown (choose from {', '.join(PRESETS)})")
    preset = PRESETS[spec.preset]
    look = film_look(spec.preset, spec.look, spec.seed) if look is None else look
    vehicle = film_vehicle(vehicle, look)
    motion = preset.motion
    if look.canopy_scale > 1:
        # larger canopies at the same distance would overlap in space: the chutes fly further apart
        motion = replace(motion, spread_yaw_deg=motion.spread_yaw_deg * look.canopy_scale)
    camera_true = perturbed_camera(camera, spec.perturbations)
    timing = plan_timing(spec.frames, spec.clock, spec.perturbations)
    names = tuple(c.name for c in vehicle.chutes)
    half = look.exposure_s / 2
    given = series
    if series is None:
        bet_zero = float(timing.bet_s[0])
        grid = np.arange(timing.bet_s[0] - 0.05, timing.bet_s[-1] + 0.05, 0.001)
        series = motion.series(grid, names, bet_zero)
    else:
        series = _given_motion(series, names, timing, half, spec)
        bet_zero = float(series.bet_s[0])
    canopy = spec.canopy
    if flown_canopy is not None:
        if spec.canopy != CanopyMotion():
            raise DrogueError(f"{flown_canopy.source}: its canopies are flown: give no riser stretch or canopy lean with it")
        canopy = FlownCanopy(flown_canopy)
        canopy.check(vehicle.chutes, timing.bet_s[0] - half, timing.bet_s[-1] + half)
    plan = plan_frames(camera_true, vehicle, series, timing, look, spec.seed, bet_zero, canopy)
    truth = compute_truth(camera_true, vehicle, series, timing, look, plan.weave_px, bet_zero, canopy)
    if not (preset.leaves_frame if spec.allow_out_of_frame is None else spec.allow_out_of_frame):
        _require_in_frame(truth, vehicle, series.source)
    return SynthFilm(
        spec=spec,
        camera_true=camera_true,
        vehicle=vehicle,
        look=look,
        series=series,
        timing=timing,
        plan=plan,
        truth=truth,
        bet_zero_s=bet_zero,
        motion=motion if given is None else None,
        flown_canopy=flown_canopy,
    )


def _given_motion(series: AngleSeries, names: tuple[str, ...], timing, half_exposure_s: float, spec: SynthSpec) -> AngleSeries:
    """A given angle series in the vehicle's chute order, checked to cover the film's exposures.

    Raises
    ------
    DrogueError
        It lacks one of the vehicle's chutes, or does not cover the film (naming both ranges).
    """
    missing = [n for n in names if n not in series.chute_names]
    if missing:
        raise DrogueError(f"{series.source}: no angles for chute(s) {', '.join(missing)} of the vehicle (have: {', '.join(series.chute_names)})")
    order = [series.chute_names.index(n) for n in names]
    series = replace(series, pitch_deg=series.pitch_deg[order], yaw_deg=series.yaw_deg[order], chute_names=names)
    series.check()
    first, last = timing.bet_s[0] - half_exposure_s, timing.bet_s[-1] + half_exposure_s
    if first < series.bet_s[0] or last > series.bet_s[-1]:
        raise DrogueError(
            f"{series.source}: covers BET {format_clock(series.bet_s[0])}..{format_clock(series.bet_s[-1])} but the "
            f"film needs {format_clock(first)}..{format_clock(last)} "
            f"({spec.frames} frames from film time {format_clock(spec.clock.film_start_s)})"
        )
    return series


def _require_in_frame(truth: pd.DataFrame, vehicle: Vehicle, source: str) -> None:
    """Every vent in the frame on every frame, or a :class:`DrogueError` naming the first that leaves it."""
    for chute in vehicle.chutes:
        out = np.nonzero(~truth[f"{chute.name}_vent_in_frame"].to_numpy())[0]
        if out.size:
            f = int(out[0])
            raise DrogueError(
                f"{source}: {chute.name}'s vent leaves the frame at frame {f} (BET {format_clock(truth.bet_s[f])}, "
                f"pitch {truth[f'{chute.name}_pitch_deg'][f]:.1f} deg, yaw {truth[f'{chute.name}_yaw_deg'][f]:.1f} deg); "
                "pass --allow-out-of-frame to render it with the frames marked out of view"
            )


# worker-process state: the renderer is built once in the parent and inherited by fork
_WORKER: dict[str, object] = {}


def _render_in_worker(f: int) -> NDArray[np.uint8]:
    renderer: SceneRenderer = _WORKER["renderer"]  # type: ignore[assignment]
    return renderer.render(_WORKER["plan"], f)  # type: ignore[arg-type]


def render_frames(film: SynthFilm, workers: int = 1) -> Iterator[NDArray[np.uint8]]:
    """Yield the film's frames in order (BGR uint8), rendered by ``workers`` processes.

    1 (the default) renders in this process, where OpenCV already spreads each
    remap and warp over the cores; more processes only pay off on many cores,
    since every 6 MB frame must be sent back (``0`` = one per core). The frames
    are the same bit for bit whatever the number of workers.
    """
    renderer = SceneRenderer(film.camera_true, film.vehicle, film.look, film.spec.seed)
    n = film.timing.exposure.size
    duplicate = film.timing.duplicate
    workers = (os.cpu_count() or 1) if workers <= 0 else workers
    previous: NDArray[np.uint8] | None = None
    if workers == 1 or n < 4:
        for f in range(n):
            # a duplicated frame is the same film frame scanned twice: the same image, grain and all
            previous = previous if duplicate[f] and previous is not None else renderer.render(film.plan, f)
            yield previous
        return

    _WORKER["renderer"], _WORKER["plan"] = renderer, film.plan
    try:
        with mp.get_context("fork").Pool(workers) as pool:
            for f, image in enumerate(pool.imap(_render_in_worker, range(n), chunksize=2)):
                previous = previous if duplicate[f] and previous is not None else image
                yield previous
    finally:
        _WORKER.clear()


#: The codecs a synthetic film is written in: MPEG-4 Part 2 (OpenCV's mp4v, the benchmarks' films) or H.264
FILM_CODECS = ("mp4v", "h264")


class _Mp4vWriter:
    """OpenCV's MPEG-4 Part 2 writer, with :class:`~drogue.videofile.VideoWriter`'s two methods."""

    def __init__(self, path: Path, fps: float, size: tuple[int, int]):
        self._writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
        if not self._writer.isOpened():
            raise DrogueError(f"{path}: OpenCV cannot open an mp4v video writer here")
        self.write = self._writer.write

    def close(self) -> None:
        self._writer.release()


def write_film(
    film: SynthFilm,
    path: str | os.PathLike,
    workers: int = 1,
    progress: Callable[[int], None] | None = None,
    codec: str = "mp4v",
    crf: int = 18,
) -> None:
    """Render the film into a QuickTime ``.mov``, atomically.

    Rendering and encoding overlap (the encoder runs in a thread, fed through a
    short queue). The video is written under a temporary name, its frame count
    checked on reading back, then renamed into place.

    Parameters
    ----------
    codec : str
        ``"mp4v"`` (MPEG-4 Part 2, OpenCV's writer: the benchmarks' films) or ``"h264"`` (libx264
        through PyAV, no B-frames, a keyframe every quarter second of film, for cheap seeks).
    crf : int
        H.264's constant rate factor (18: visually lossless).
    """
    if codec not in FILM_CODECS:
        raise DrogueError(f"codec {codec!r}: one of {', '.join(FILM_CODECS)}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.stem}.{os.getpid()}.partial{path.suffix}")
    cam = film.camera_true
    fps = film.spec.clock.fps
    if codec == "h264":
        writer = VideoWriter(tmp, fps, cam.size, crf=crf, preset="medium", keyframe_interval=max(1, int(round(fps / 4))))
    else:
        writer = _Mp4vWriter(tmp, fps, cam.size)

    frames: queue.Queue = queue.Queue(maxsize=4)
    failure: list[BaseException] = []

    def encode() -> None:
        while (frame := frames.get()) is not None:
            try:
                writer.write(frame)
            except BaseException as exc:  # surfaced in the main thread
                failure.append(exc)

    encoder = threading.Thread(target=encode, name="synth-encoder", daemon=True)
    encoder.start()
    try:
        for i, frame in enumerate(render_frames(film, workers)):
            if failure:
                raise failure[0]
            frames.put(frame)
            if progress is not None:
                progress(i + 1)
    except BaseException:
        frames.put(None)
        encoder.join()
        writer.close()
        tmp.unlink(missing_ok=True)
        raise
    frames.put(None)
    encoder.join()
    writer.close()
    if failure:
        tmp.unlink(missing_ok=True)
        raise failure[0]
    check = cv2.VideoCapture(str(tmp))
    count = int(check.get(cv2.CAP_PROP_FRAME_COUNT))
    check.release()
    if count != film.timing.exposure.size:
        tmp.unlink(missing_ok=True)
        raise DrogueError(f"{path}: wrote {film.timing.exposure.size} frames but the file reads back {count}")
    os.replace(tmp, path)


def truth_angle_table(film: SynthFilm) -> pd.DataFrame:
    """The truth as a drogue angle series (``drogue.DrogueAngles`` fields), one row per frame."""
    names = [c.name for c in film.vehicle.chutes]
    columns = ["bet_s", "pitch_deg", "yaw_deg"] + [f"{n}_{a}" for n in names for a in ("pitch_deg", "yaw_deg")]
    return film.truth[columns]


def write_truth(film: SynthFilm, stem: os.PathLike | str, provenance_record: dict, attachments: dict[str, bytes]) -> tuple[str, str]:
    """Write the truth of a film as ``<stem>.truth.mcap`` and ``<stem>.truth.csv`` (atomically).

    The MCAP holds ``/truth/angles`` (a ``drogue.DrogueAngles`` series on the true
    BET), ``/truth/frames`` (every truth column per frame) and
    ``/camera/calibration`` (the rendered world's camera), with metadata records
    ``synth`` (the spec, the look, the motion), ``perturbations`` and
    ``camera_true``, and the calibration and vehicle files attached.
    """
    stem = Path(stem)
    mcap_path = stem.with_name(stem.name + ".truth.mcap")
    csv_path = stem.with_name(stem.name + ".truth.csv")
    truth = film.truth
    frames_schema = {
        "title": "drogue.SynthTruthFrame",
        "type": "object",
        "properties": {c: {"type": "boolean" if truth[c].dtype == bool else "number"} for c in truth.columns},
    }
    with RunWriter(mcap_path, provenance_record) as run:
        run.add_topic("/camera/calibration", "foxglove.CameraCalibration")
        run.add_topic("/truth/angles", ANGLES_SCHEMA, angles_schema(len(film.vehicle.chutes)))
        run.add_topic("/truth/frames", "drogue.SynthTruthFrame", frames_schema)
        run.write("/camera/calibration", float(truth.bet_s.iloc[0]), camera_calibration_message(film.camera_true, float(truth.bet_s.iloc[0])))
        run.write_frame("/truth/angles", truth_angle_table(film))
        run.write_frame("/truth/frames", truth)
        run.add_metadata(
            "synth",
            {
                "spec": film.spec.to_dict(),
                "look": asdict(film.look),
                "motion": asdict(film.motion) if film.motion is not None else None,
                "look_family": film.look_family,
                "angles_source": film.series.source,
                "bet_zero_s": film.bet_zero_s,
            },
        )
        run.add_metadata("perturbations", asdict(film.spec.perturbations))
        cam = film.camera_true
        run.add_metadata(
            "camera_true",
            {
                "fx_px": cam.fx_px,
                "fy_px": cam.fy_px,
                "cx_px": cam.cx_px,
                "cy_px": cam.cy_px,
                "D": list(cam.D),
                "R_body_from_camera": cam.require_mounting().R_body_from_camera,
                "camera_position_body_m": cam.require_mounting().camera_position_body_m,
            },
        )
        for name, data in attachments.items():
            run.attach(name, data, "application/yaml" if name.endswith((".yaml", ".yml")) else "text/csv")
    write_atomic(csv_path, truth.to_csv(index=False, float_format="%.6f"))
    return str(mcap_path), str(csv_path)

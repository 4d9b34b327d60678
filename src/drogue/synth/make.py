"""A synthetic film made from files (``drogue synth``): the calibration, the vehicle and the motion read, the film
planned (every input checked before anything is written), rendered, and its truth written beside it."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

from drogue.calibration import default_camera_path, load_camera, write_yaml_atomic
from drogue.errors import DrogueError
from drogue.runfile import provenance, read_angle_series, read_canopy_series, read_run
from drogue.synth.film import SynthFilm, SynthSpec, plan_film, write_film, write_truth
from drogue.synth.looks import PRESETS, film_look
from drogue.synth.world import PA1_BET_MINUS_FILM_S, PA1_FILM_START_S, PA1_FPS, CanopyMotion, FilmClock, Perturbations, splayed
from drogue.vehicle import Vehicle, default_vehicle_path, load_vehicle, vehicle_file_dict


@dataclass(frozen=True)
class FilmRequest:
    """A film to make.

    Attributes
    ----------
    out : Path
        The film, QuickTime ``.mov``; its truth is written beside it (``.truth.mcap``, ``.truth.csv``).
    preset : str
        The look of the film and its built-in motion (``clean``, ``pa1``, ``harsh``).
    look : str, optional
        A look family (:data:`~drogue.synth.LOOK_FAMILIES`) on top of the preset's noise.
    angles : Path, optional
        The motion: an angle series (a simulated run, a table) instead of the built-in coning; a simulated run's
        canopies are flown too.
    splay_deg : float
        Spreads the chutes of ``angles`` apart by this much each way, deg.
    frames, seed : int
    calib, vehicle : Path, optional
        Default: the shipped PA-1 files.
    fps : float
        The camera's rate, frames/s.
    film_start_s : float, optional
        Film time of the first frame, s (default: PA-1's, or the start of ``angles``).
    bet_minus_film_s : float
        The nominal sync: BET = film time + this, s.
    perturbations : Perturbations
        What the rendered world does that the files do not say.
    allow_out_of_frame : bool, optional
        Render a vent leaving the frame (default: the harsh preset only).
    grain : float, optional
        Film grain sigma, 8-bit levels (default: the preset's).
    canopy : CanopyMotion
    solid_skirt : bool
    gate_edge_px : float
        The camera gate's edge in view this far inside the frame, px (0: none).
    codec : str
        ``mp4v`` or ``h264``.
    crf : int
        H.264's constant rate factor.
    workers : int
        Render processes (0: one per core).
    """

    out: Path
    preset: str = "pa1"
    look: str | None = None
    angles: Path | None = None
    splay_deg: float = 0.0
    frames: int = 700
    seed: int = 1
    calib: Path | None = None
    vehicle: Path | None = None
    fps: float = PA1_FPS
    film_start_s: float | None = None
    bet_minus_film_s: float = PA1_BET_MINUS_FILM_S
    perturbations: Perturbations = field(default_factory=Perturbations)
    allow_out_of_frame: bool | None = None
    grain: float | None = None
    canopy: CanopyMotion = field(default_factory=CanopyMotion)
    solid_skirt: bool = False
    gate_edge_px: float = 0.0
    codec: str = "mp4v"
    crf: int = 18
    workers: int = 1


@dataclass(frozen=True)
class PlannedFilm:
    """A request checked and planned: the film, the files it was made from, the vehicle the files give and its path."""

    request: FilmRequest
    film: SynthFilm
    inputs: list[Path]
    vehicle: Vehicle
    vehicle_path: Path


@dataclass(frozen=True)
class MadeFilm:
    """A film written with its truth: the plan, the truth files, the vehicle file written where the film's look shows
    other canopies than the vehicle file's (else None), and the seconds rendering took."""

    plan: PlannedFilm
    truth_mcap: str
    truth_csv: str
    vehicle_file: Path | None
    render_s: float

    def summary(self) -> dict:
        """What ``drogue synth --json`` prints."""
        film, request, vehicle = self.plan.film, self.plan.request, self.plan.vehicle
        truth = film.truth
        return {
            "film": str(request.out),
            "truth_mcap": self.truth_mcap,
            "truth_csv": self.truth_csv,
            "frames": request.frames,
            "preset": request.preset,
            "seed": request.seed,
            "render_frames_per_s": round(request.frames / self.render_s, 2),
            "size_mb": round(request.out.stat().st_size / 1e6, 2),
            "bet_start": truth.bet_s.iloc[0],
            "bet_end": truth.bet_s.iloc[-1],
            "out_of_frame": {c.name: int((~truth[f"{c.name}_vent_in_frame"]).sum()) for c in vehicle.chutes},
            "occluded": {c.name: int(truth[f"{c.name}_occluded"].sum()) for c in vehicle.chutes},
            "perturbations": request.perturbations.any,
            "look": film.look_family,
            "canopy_motion": f"flown ({film.flown_canopy.source})" if film.flown_canopy is not None else asdict(film.spec.canopy),
            "vehicle_file": str(self.vehicle_file) if self.vehicle_file else None,
        }


def plan_request(request: FilmRequest) -> PlannedFilm:
    """Every input read and checked, and the film planned; nothing written.

    Raises
    ------
    DrogueError
        The film not named ``.mov``, a file that cannot be read, a negative grain, a splay without ``angles``.
    """
    if request.out.suffix.lower() != ".mov":
        raise DrogueError(f"{request.out}: the film is written as QuickTime .mov; name it OUT.mov")
    calib_path = request.calib or default_camera_path()
    vehicle_path = request.vehicle or default_vehicle_path()
    camera, vehicle = load_camera(calib_path), load_vehicle(vehicle_path)
    series = read_angle_series(request.angles) if request.angles else None
    if request.film_start_s is not None:
        start = request.film_start_s
    elif series is not None:
        start = float(series.bet_s[0]) - request.bet_minus_film_s + PRESETS[request.preset].look.exposure_s
    else:
        start = PA1_FILM_START_S
    spec = SynthSpec(
        preset=request.preset,
        frames=request.frames,
        seed=request.seed,
        clock=FilmClock(request.fps, start, request.bet_minus_film_s),
        perturbations=request.perturbations,
        allow_out_of_frame=request.allow_out_of_frame,
        look=request.look,
        canopy=request.canopy,
    )
    look = film_look(request.preset, request.look, request.seed)
    if request.grain is not None:
        if request.grain < 0:
            raise DrogueError(f"--grain {request.grain}: must be >= 0")
        look = replace(look, grain_sigma=request.grain)
    if request.solid_skirt:
        look = replace(look, solid_skirt=True)
    if request.gate_edge_px:
        if not 0 < request.gate_edge_px <= 200:
            raise DrogueError(f"--gate-edge {request.gate_edge_px:g}: the gate's edge lies 0-200 px inside the frame")
        look = replace(look, gate_edge_px=float(request.gate_edge_px))
    flown = None
    if request.angles is not None and request.angles.suffix.lower() == ".mcap" and "/sim/canopy" in read_run(request.angles).topics:
        flown = read_canopy_series(request.angles)  # a simulated run's canopies are flown; a track's are not
    if request.splay_deg:
        if series is None:
            raise DrogueError(f"--splay {request.splay_deg:g}: spreads the chutes of --angles; the built-in motion is spread already")
        series, flown = splayed(series, vehicle, request.splay_deg, flown)
    film = plan_film(spec, camera, vehicle, series, look=look, flown_canopy=flown)
    inputs = [Path(calib_path), Path(vehicle_path)] + ([request.angles] if request.angles else [])
    return PlannedFilm(request, film, inputs, vehicle, Path(vehicle_path))


def make_film(plan: PlannedFilm, progress: Callable[[int], None] | None = None) -> MadeFilm:
    """Render the planned film (``progress(frames_done)``) and write its truth beside it, with the vehicle its look
    shows where that is not the vehicle file's."""
    request, film = plan.request, plan.film
    started = time.perf_counter()
    write_film(film, request.out, workers=request.workers, progress=progress, codec=request.codec, crf=request.crf)
    render_s = time.perf_counter() - started
    inputs = list(plan.inputs)
    vehicle_out = None
    if film.vehicle != plan.vehicle:
        vehicle_out = write_yaml_atomic(
            request.out.with_suffix(".vehicle.yaml"),
            vehicle_file_dict(film.vehicle),
            header=f"the vehicle film {request.out.name} shows: {plan.vehicle_path} with its look's canopies",
        )
        inputs.append(vehicle_out)
    attachments = {Path(p).name: Path(p).read_bytes() for p in inputs}
    truth_mcap, truth_csv = write_truth(film, request.out.with_suffix(""), provenance(inputs=inputs), attachments)
    return MadeFilm(plan, truth_mcap, truth_csv, vehicle_out, render_s)

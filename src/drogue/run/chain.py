"""From a film to its diagnosed report (``drogue run``): every stage of one film in its own folder, each re-run only
when what it was made from changed (:mod:`~drogue.run.manifest`).

The stages, in order, each writing into the film's folder ``OUT/<film stem>/``:

==============  =================================================================  ===============================
stage           what it does                                                       writes
==============  =================================================================  ===============================
``track``       both vents on every frame, pitch and yaw on BET (``drogue track``)  ``<stem>.mcap``
``identify``    the scenario's uncertain numbers fitted to the record by output     ``identified.yaml``,
                error, with the start (``drogue identify``; :data:`DEFAULT_FREE`)   ``identification.json``
``simulate``    the scenario as given (its start matched on the film) and the       ``sim_given.mcap``,
                identified one, flown (``drogue simulate``)                         ``sim_identified.mcap``
``diagnose``    what the identified model still leaves, which effect causes it      ``diagnosis.mcap``
                (``drogue diagnose --scenario identified.yaml``)
``report``      the report of all of it (``drogue report``)                         ``report/``
``layout``      a Foxglove layout of the tracked run and its diagnosis              ``foxglove_layout.json``
``video``       with ``--video``: the film with the tracks drawn                   ``<stem>.annotated.mp4``
==============  =================================================================  ===============================

Every input is read and checked before any output is touched; a stage's outputs replace the earlier ones only when
whole; the manifest holds a stage only once its outputs are.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from drogue import pa1
from drogue.errors import DrogueError
from drogue.run.manifest import Manifest, StageRecord, read_manifest, stage_key, stamp_file

#: What identification frees by default: what a drogue-angle record pins (the pitch and yaw inertias against the
#: drogues' restoring moment, the damping, each drogue's pull); the start is fitted with them.
DEFAULT_FREE = ("capsule.inertia_kg_m2.1", "capsule.inertia_kg_m2.2", "aero.cmq_factor", "chutes.0.cds_m2", "chutes.1.cds_m2")
STAGES = ("track", "identify", "simulate", "diagnose", "report", "layout", "video")


@dataclass(frozen=True)
class RunRequest:
    """What ``drogue run`` is given.

    Attributes
    ----------
    films : tuple of str
        The films (each gets its folder ``out/<stem>``).
    out : Path
        The folder the films' folders go in.
    scenario : str
        The scenario (a file, or a shipped name) the flight is compared with.
    model : str
        The drogue model flown.
    calib, vehicle : Path, optional
        The calibration and vehicle files (default: the shipped PA-1 ones).
    sync, sync_pairs : tuple of str
        ``BET=film+HH:MM:SS.sss`` offsets and ``FILM=BET`` pairs (default: the PA-1 offset).
    film_start : str
        Film time of the first frame.
    fps : float, optional
        The camera's frame rate, frames/s.
    canopy : bool
        Also measure each canopy's rim beside its vent, every frame (``drogue track --canopy``).
    trajectory : Path, optional
        A best-estimated trajectory: pins the start's altitude and velocity in identification and the wind in the
        diagnosis.
    manual : Path, optional
        Manual clicks for the report.
    references : tuple of Path
        Other angle series for the report (a truth, a published table).
    free : tuple of str
        The scenario keys identification fits with the start.
    effects : tuple of str, optional
        Only these candidate effects in the diagnosis (default: every one the inputs allow).
    video : bool
        Also write the annotated film.
    force : tuple of str
        Stages to run again even where current.
    jobs : int
        Processes for the diagnosis's dynamics candidates (one where films run side by side).
    parallel : int
        Films run side by side in local processes (1: one after another here).
    scheduler : str, optional
        A Dask scheduler's address: the films run on its cluster (every worker reaching the films and ``out`` by the
        same paths).
    """

    films: tuple[str, ...]
    out: Path = Path("out")
    scenario: str = "pa1"
    model: str = "legacy"
    calib: Path | None = None
    vehicle: Path | None = None
    sync: tuple[str, ...] = ()
    sync_pairs: tuple[str, ...] = ()
    film_start: str = pa1.FILM_START
    fps: float | None = None
    canopy: bool = False
    trajectory: Path | None = None
    manual: Path | None = None
    references: tuple[Path, ...] = ()
    free: tuple[str, ...] = DEFAULT_FREE
    effects: tuple[str, ...] | None = None
    video: bool = False
    force: tuple[str, ...] = ()
    jobs: int = 2
    parallel: int = 1
    scheduler: str | None = None


@dataclass
class FilmRun:
    """One film's run: its folder and manifest, the stages run and reused (with seconds), and its headline."""

    film: str
    folder: Path
    ran: dict[str, float] = field(default_factory=dict)
    reused: list[str] = field(default_factory=list)
    headline: str = ""
    error: str = ""

    def as_dict(self) -> dict:
        return {"film": self.film, "folder": str(self.folder), "ran": self.ran, "reused": self.reused, "headline": self.headline, "error": self.error}


@dataclass
class _Checked:
    """A request's inputs read and checked: the camera and vehicle files, the scenario file, the sync texts."""

    calib: Path
    vehicle: Path
    scenario: Path
    sync: tuple[str, ...]


def free_keys(free: tuple[str, ...]) -> tuple[str, ...]:
    """The free keys, each item of ``free`` possibly several comma-separated."""
    return tuple(k.strip() for item in free for k in item.split(",") if k.strip())


def check_request(request: RunRequest) -> _Checked:
    """Every input of the request read and checked, nothing written.

    Raises
    ------
    DrogueError
        A film that does not open, a stage to force that is not one, or a calibration, vehicle, sync, scenario,
        trajectory, record or free key that cannot be read (one line, naming it).
    """
    from drogue.calibration import default_camera_path
    from drogue.campaign.films import check_inputs
    from drogue.identify.output_error import free_values, parameter_bounds
    from drogue.runfile import read_angle_series
    from drogue.scenario import load_scenario, resolve_scenario_path
    from drogue.trajectory import read_trajectory
    from drogue.vehicle import default_vehicle_path

    unknown = [s for s in request.force if s not in STAGES]
    if unknown:
        raise DrogueError(f"--force {', '.join(unknown)}: not a stage (the stages: {', '.join(STAGES)})")
    if not request.films:
        raise DrogueError("give a film: drogue run FILM [FILM...]")
    for film in request.films:
        if not Path(film).is_file():
            raise DrogueError(f"{film}: film not found")
    stems = [Path(f).stem for f in request.films]
    twice = sorted({s for s in stems if stems.count(s) > 1})
    if twice:
        raise DrogueError(f"two films named {twice[0]}: each film's folder is OUT/<its name>; rename one, or run them with different --out")
    calib = Path(request.calib) if request.calib else default_camera_path()
    vehicle = Path(request.vehicle) if request.vehicle else default_vehicle_path()
    sync = request.sync or (() if request.sync_pairs else (pa1.SYNC,))
    check_inputs(list(request.films), str(calib), str(vehicle), sync, request.sync_pairs)
    scenario_path = resolve_scenario_path(request.scenario)
    scenario = load_scenario(scenario_path)
    for key, value in zip(free := free_keys(request.free), free_values(scenario, free)):
        parameter_bounds(key, value)
    if request.effects is not None:
        from drogue.diagnose import EFFECTS

        unknown = [e for e in request.effects if e not in EFFECTS]
        if unknown:
            raise DrogueError(f"--effects {', '.join(unknown)}: not a candidate effect (they are: {', '.join(EFFECTS)})")
    if request.trajectory is not None:
        read_trajectory(request.trajectory)
    for series in [request.manual, *request.references]:
        if series is not None:
            read_angle_series(series)
    return _Checked(calib, vehicle, scenario_path, sync)


class _Stages:
    """One film's stages against its manifest: each run where it is not current, its record kept when it is whole."""

    def __init__(self, request: RunRequest, checked: _Checked, film: str, on_stage: Callable[[str, str, float], None] | None, on_progress=None):
        self.request, self.checked, self.film = request, checked, film
        self.folder = Path(request.out) / Path(film).stem
        self.manifest: Manifest = read_manifest(self.folder)
        self.result = FilmRun(film, self.folder)
        self.on_stage = on_stage or (lambda stage, what, seconds: None)
        self.on_progress = on_progress or (lambda what, done, total: None)  # ("frames" tracked | "sets" fitted, done, of)

    def output(self, stage: str, role: str) -> Path:
        return self.folder / self.manifest.stages[stage].outputs[role].path

    def digest(self, stage: str, role: str) -> str:
        return self.manifest.stages[stage].outputs[role].sha256

    def file(self, path) -> str | None:
        return None if path is None else self.manifest.digest(path)

    def run(self, name: str, inputs: dict, make: Callable[[], dict[str, Path] | tuple[dict[str, Path], str]]) -> None:
        """The stage ``name`` made by ``make`` (which writes its outputs whole and returns them by role, with what it
        found in a sentence where it says one), unless the manifest holds it with these inputs and its outputs are as
        it wrote them."""
        key = stage_key(inputs)
        if name not in self.request.force and self.manifest.current(name, key) is not None:
            self.result.reused.append(name)
            self.on_stage(name, "reused", 0.0)
            return
        self.manifest.forget(name)
        self.on_stage(name, "running", 0.0)
        started = time.perf_counter()
        made = make()
        outputs, note = made if isinstance(made, tuple) else (made, "")
        seconds = time.perf_counter() - started
        stamps = {role: stamp_file(path, name=str(Path(path).relative_to(self.folder))) for role, path in outputs.items()}
        self.manifest.record(StageRecord(name, key, inputs, stamps, round(seconds, 3), note=note))
        self.result.ran[name] = round(seconds, 2)
        self.on_stage(name, "done", seconds)


def run_films(
    request: RunRequest,
    on_stage: Callable[[str, str, str, float], None] | None = None,
    on_progress: Callable[[str, str, int, int], None] | None = None,
) -> list[FilmRun]:
    """Every film of the request through every stage (:func:`run_film`): one after another here, or side by side in
    ``parallel`` local processes or on the ``scheduler``'s cluster; a film that fails is reported in its
    :class:`FilmRun` and the others go on. Every input is checked first, for all films. With several films, the
    campaign summary of ``out`` is written at the end (``campaign.csv``, ``index.html``: ``drogue campaign summary``).
    ``on_stage(film, stage, "running" | "done" | "reused", seconds)``; ``on_progress(film, what, done, total)`` as the
    film is tracked (``"frames"``) and diagnosed (``"sets"`` fitted).

    Raises
    ------
    DrogueError
        An input that cannot be read (nothing is written then).
    """
    checked = check_request(request)
    films = list(request.films)
    if len(films) > 1 and (request.parallel > 1 or request.scheduler):
        out = _run_elsewhere(request, checked, on_stage, on_progress)
    else:
        out = []
        for film in films:
            stage = None if on_stage is None else (lambda s, w, t, f=film: on_stage(f, s, w, t))
            progress = None if on_progress is None else (lambda what, done, total, f=film: on_progress(f, what, done, total))
            try:
                out.append(_run_checked(request, checked, film, stage, progress))
            except DrogueError as exc:
                out.append(FilmRun(film, Path(request.out) / Path(film).stem, error=_error_of(film, str(exc))))
    if len(films) > 1 and any(not r.error for r in out):
        from drogue.campaign.summary import summarize_campaign, write_summary

        write_summary(summarize_campaign(request.out))
    return out


def _run_elsewhere(request: RunRequest, checked: _Checked, on_stage, on_progress) -> list[FilmRun]:
    """The films side by side (:func:`drogue.engine.run_tasks`), their progress reported back here."""
    from drogue.engine import run_tasks

    def on_report(item: tuple) -> None:
        film, kind, *rest = item
        if kind == "stage" and on_stage is not None:
            on_stage(film, rest[0], rest[1], rest[2])
        elif kind == "progress" and on_progress is not None:
            on_progress(film, rest[0], rest[1], rest[2])

    single = replace(request, jobs=1)  # a film's diagnosis in its own process: no pool inside a pool
    outcomes = run_tasks(
        film_task,
        [(single, checked, film) for film in request.films],
        list(request.films),
        scheduler=request.scheduler,
        jobs=request.parallel,
        reports=True,
        on_report=on_report,
    )
    return [
        FilmRun(o.key, Path(request.out) / Path(o.key).stem, error=_error_of(o.key, o.error))
        if o.error
        else FilmRun(**{**o.value, "folder": Path(o.value["folder"])})
        for o in outcomes
    ]


def _error_of(film: str, text: str) -> str:
    """A film's error as its one line, without the film's name at its head (the command names the film)."""
    return text.splitlines()[0].removeprefix(f"{film}: ")


def film_task(request: RunRequest, checked: _Checked, film: str, reporter) -> dict:
    """One film's run as a campaign task (a process of the pool, a Dask worker): :meth:`FilmRun.as_dict`, its
    progress put to ``reporter`` as ``(film, "stage", stage, what, seconds)`` and ``(film, "progress", what, done, total)``."""
    result = _run_checked(
        request,
        checked,
        film,
        lambda stage, what, seconds: reporter.put((film, "stage", stage, what, seconds)),
        lambda what, done, total: reporter.put((film, "progress", what, done, total)),
    )
    return result.as_dict()


def run_film(request: RunRequest, film: str, on_stage: Callable[[str, str, float], None] | None = None) -> FilmRun:
    """One film from the film to its diagnosed report, each stage reused where current (the module's table).

    Parameters
    ----------
    request : RunRequest
    film : str
        One of the request's films.
    on_stage : callable, optional
        ``on_stage(stage, "running" | "done" | "reused", seconds)``.

    Raises
    ------
    DrogueError
        An input that cannot be read (nothing is written then), or a stage that fails (its earlier outputs stay).
    """
    return _run_checked(request, check_request(request), film, on_stage)


def _run_checked(request: RunRequest, checked: _Checked, film: str, on_stage, on_progress=None) -> FilmRun:
    from drogue.run import steps

    stages = _Stages(request, checked, film, on_stage, on_progress)
    stages.manifest.film = str(Path(film).resolve())
    steps.track(stages)
    steps.identify(stages)
    steps.simulate(stages)
    steps.diagnose(stages)
    steps.report(stages)
    steps.layout(stages)
    if request.video:
        steps.video(stages)
    stages.result.headline = stages.manifest.stages["diagnose"].note
    return stages.result

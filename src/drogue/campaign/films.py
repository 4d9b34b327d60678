"""Many films tracked (``drogue track``): the films named or matched, every input checked before any output is
touched, each film a :class:`~drogue.campaign.tasks.FilmJob` run here or on a Dask cluster, the results in the films'
order, and the leftovers of interrupted attempts cleaned up."""

from __future__ import annotations

import glob
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

from drogue import pa1
from drogue import sync as sync_stage
from drogue.calibration import default_camera_path, load_camera
from drogue.campaign.tasks import FilmJob, FilmResult, is_url, leftovers_of, remove_superseded_partials, track_task
from drogue.engine import run_tasks
from drogue.errors import DrogueError
from drogue.tracking.frames.video import probe
from drogue.tracking.options import TrackOptions
from drogue.vehicle import default_vehicle_path, load_vehicle


@dataclass(frozen=True)
class TrackRequest:
    """Films to track, as the command line gives them.

    Attributes
    ----------
    films : tuple of str
        Films or glob patterns (local, or fsspec URLs such as ``s3://bucket/*.mov``).
    out_dir : str
        The folder for the run files (``<film>.mcap``).
    options : TrackOptions
    calib, vehicle : str, optional
        The calibration and vehicle files (default: the shipped PA-1 ones).
    sync_texts, pair_texts : tuple of str
        BET offsets and event pairs (default: the PA-1 offset, where neither is given).
    marks : str, optional
        Hand marks the track must pass through (one film only).
    jobs : int
        Films tracked in parallel on this machine (0: up to 2).
    scheduler : str, optional
        A Dask scheduler's address: the films are tracked on its cluster, every path made absolute.
    argv : tuple of str
        The command line, for each run file's provenance.
    """

    films: tuple[str, ...]
    out_dir: str
    options: TrackOptions = field(default_factory=TrackOptions)
    calib: str | None = None
    vehicle: str | None = None
    sync_texts: tuple[str, ...] = ()
    pair_texts: tuple[str, ...] = ()
    marks: str | None = None
    jobs: int = 0
    scheduler: str | None = None
    argv: tuple[str, ...] = ()


@dataclass(frozen=True)
class TrackPlan:
    """The films checked and their jobs: ``films`` in the order given, ``refused`` those that do not open (film: why,
    when several were given), ``jobs`` one a film tracked, and the ``leftovers`` of earlier interrupted runs of them."""

    films: list[str]
    refused: dict[str, str]
    jobs: list[FilmJob]
    leftovers: list[Path]
    scheduler: str | None
    parallel: int


@dataclass(frozen=True)
class TrackedFilms:
    """Every film's :class:`FilmResult`, in the order given, and the leftovers of this campaign's interrupted attempts
    removed."""

    results: list[FilmResult]
    removed: list[Path]


def expand_films(patterns: tuple[str, ...] | list[str]) -> list[str]:
    """Films named or matched by glob patterns (local, or fsspec URLs).

    Raises
    ------
    DrogueError
        A pattern matches no film.
    """
    films: list[str] = []
    for pattern in patterns:
        wild = any(ch in pattern for ch in "*?[")
        if wild and is_url(pattern):
            import fsspec  # fsspec only for a URL

            fs, path = fsspec.core.url_to_fs(pattern)
            protocol = pattern.split("://", 1)[0]
            matched = [f"{protocol}://{m}" for m in sorted(fs.glob(path))]
        elif wild and not Path(pattern).exists():
            matched = sorted(glob.glob(pattern))
        else:
            matched = [pattern]
        if not matched:
            raise DrogueError(f"{pattern}: no film matches")
        films += matched
    return films


def plan_tracking(request: TrackRequest) -> TrackPlan:
    """The request's films expanded and every input checked, before any output is touched.

    Raises
    ------
    DrogueError
        No film matches a pattern, marks given for several films or not found, a bad calibration, vehicle or sync
        entry, or the one film given not a readable video.
    """
    films = expand_films(request.films)
    if request.marks is not None:
        if len(films) != 1:
            raise DrogueError(f"--marks {request.marks}: marks are one film's; give one film ({len(films)} given)")
        if not Path(request.marks).is_file():
            raise DrogueError(f"--marks {request.marks}: marks file not found")
    calib = request.calib or str(default_camera_path())
    vehicle = request.vehicle or str(default_vehicle_path())
    sync_texts = request.sync_texts if request.sync_texts or request.pair_texts else (pa1.SYNC,)
    refused = check_inputs(films, calib, vehicle, sync_texts, request.pair_texts)
    tracked = [f for f in films if f not in refused]
    out_dir, marks = request.out_dir, _absolute(request.marks) if request.marks else None
    if request.scheduler:  # the workers' working folders are not this one: paths from the root
        tracked, out_dir = [_absolute(f) for f in tracked], _absolute(out_dir)
        calib, vehicle = _absolute(calib), _absolute(vehicle)
    job = FilmJob("", out_dir, calib, vehicle, request.options, tuple(sync_texts), tuple(request.pair_texts), tuple(request.argv), marks)
    jobs = [replace(job, film=f) for f in tracked]
    parallel = request.jobs or min(2, len(jobs))
    return TrackPlan(films, refused, jobs, leftovers_of([j.film for j in jobs], out_dir), request.scheduler, parallel)


def track_planned(plan: TrackPlan, on_report: Callable[[tuple], None] | None = None, on_done: Callable[[str], None] | None = None) -> TrackedFilms:
    """Track the plan's films (``on_report``: a film's progress, ``(film, done, total, frames_per_s, worker)``;
    ``on_done``: a film finished), then remove the leftovers of this campaign's interrupted attempts at films that
    were written whole since."""
    started = time.time()
    keys = [j.film for j in plan.jobs]
    outcomes = run_tasks(
        track_task, [(j,) for j in plan.jobs], keys, scheduler=plan.scheduler, jobs=plan.parallel, reports=True, on_report=on_report, on_done=on_done
    )
    done = {o.key: o.value if not o.error else FilmResult(o.key, "", o.error) for o in outcomes}
    key_of = dict(zip([f for f in plan.films if f not in plan.refused], keys))
    results = [FilmResult(f, "", plan.refused[f]) if f in plan.refused else done[key_of[f]] for f in plan.films]
    written = [Path(r.out) for r in results if not r.error and r.out and not is_url(r.out)]
    return TrackedFilms(results, remove_superseded_partials(written, since=started))


def check_inputs(films: list[str], calib: str, vehicle: str, sync_texts: tuple[str, ...], pair_texts: tuple[str, ...]) -> dict[str, str]:
    """Every input checked before any progress is drawn or output touched: the calibration and vehicle files load, the
    sync entries parse, each local film opens as a video (a film on a URL is checked by its task). One film that does
    not open is the command's error; of several, those that do not are returned (film: why), the others tracked.

    Raises
    ------
    DrogueError
        A bad calibration, vehicle or sync entry, or the one film given not a readable video.
    """
    if not is_url(calib):
        load_camera(calib)
    if not is_url(vehicle):
        load_vehicle(vehicle)
    for text in sync_texts:
        sync_stage.parse_offset(text)
    for text in pair_texts:
        sync_stage.parse_pair(text)
    unreadable = {}
    for film in films:
        if is_url(film):
            continue
        try:
            probe(film)
        except DrogueError as exc:
            if len(films) == 1:
                raise
            unreadable[film] = str(exc)
    return unreadable


def _absolute(path: str) -> str:
    return path if is_url(path) else str(Path(path).resolve())

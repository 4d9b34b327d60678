"""The campaign's tasks: one film tracked, one Monte Carlo batch flown (each a module-level
function a worker process or a Dask worker can import), and the paths they read and write.

Paths are local files, or fsspec URLs (``s3://bucket/films/a.mov``, ``ssh://host/...``)
for a cluster without a shared folder: a film at a URL is copied to the worker's
temporary folder, its run file is written there and then put beside the URL given as
the output folder, under a temporary name renamed at the end, so a reader never sees
half a file.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from drogue import sync as sync_stage
from drogue.calibration import load_camera
from drogue.errors import DrogueError, PartialRunError, RunInterrupted
from drogue.runfile import provenance
from drogue.runfile.integrity import leftover_partials
from drogue.timebase import resolve_frame_rate
from drogue.tracking.correction.retrack import track_with_marks
from drogue.tracking.frames.video import probe
from drogue.tracking.options import TrackOptions
from drogue.tracking.pipeline import track_film
from drogue.tracking.writer import track_summary
from drogue.vehicle import load_vehicle


def is_url(path: str) -> bool:
    """Whether ``path`` names a file through an fsspec protocol other than the local disk."""
    protocol, _, rest = str(path).partition("://")
    return bool(rest) and protocol not in ("file", "local")


def local_path(path: str) -> str:
    """A local path for ``path`` (``file://`` stripped)."""
    return str(path)[len("file://") :] if str(path).startswith("file://") else str(path)


@contextlib.contextmanager
def film_here(film: str) -> Iterator[str]:
    """The film as a local file for the duration: itself, or a temporary copy of a URL.

    Raises
    ------
    DrogueError
        The URL cannot be read.
    """
    if not is_url(film):
        yield local_path(film)
        return
    import fsspec  # fsspec only for a URL

    with tempfile.TemporaryDirectory(prefix="drogue-film-") as folder:
        target = os.path.join(folder, film.rstrip("/").rsplit("/", 1)[-1])
        try:
            fs, remote = fsspec.core.url_to_fs(film)
            fs.get_file(remote, target)
        except (OSError, ValueError, ImportError) as exc:
            raise DrogueError(f"{film}: cannot be read ({exc})") from None
        yield target


def put_atomically(local_file: str, url: str) -> None:
    """Copy ``local_file`` to ``url`` under a temporary name, then rename it into place.

    Raises
    ------
    DrogueError
        The URL cannot be written.
    """
    import fsspec  # fsspec only for a URL

    try:
        fs, remote = fsspec.core.url_to_fs(url)
        folder, _, name = remote.rpartition("/")
        partial = f"{folder}/.{name}.partial" if folder else f".{name}.partial"
        fs.put_file(local_file, partial)
        fs.mv(partial, remote)
    except (OSError, ValueError, ImportError) as exc:
        raise DrogueError(f"{url}: cannot be written ({exc})") from None


@dataclass(frozen=True)
class FilmJob:
    """One film to track, as a worker (a local process, a Dask worker) receives it: every path as the worker reaches
    it (a local path or an fsspec URL).

    Attributes
    ----------
    film : str
    out_dir : str
        The folder for ``<film stem>.mcap``.
    calib, vehicle : str
        The calibration and vehicle files.
    options : TrackOptions
    sync_texts, pair_texts : tuple of str
        ``BET=film+HH:MM:SS.sss`` offsets and ``FILM=BET`` pairs, cross-checked (:mod:`drogue.sync`).
    argv : tuple of str
        The command line, for the run file's provenance.
    marks : str, optional
        A hand marks file the track must pass through.
    """

    film: str
    out_dir: str
    calib: str
    vehicle: str
    options: TrackOptions
    sync_texts: tuple[str, ...] = ()
    pair_texts: tuple[str, ...] = ()
    argv: tuple[str, ...] = ()
    marks: str | None = None


@dataclass(frozen=True)
class FilmResult:
    """One film's outcome.

    Attributes
    ----------
    film : str
    out : str
        The run file written; a partial one kept after an error; "" where none was.
    error : str
        "" when the film was tracked whole; else the one-line error.
    summary : dict
        The track's summary (:func:`~drogue.tracking.writer.track_summary`, with ``seconds``, ``warnings``,
        ``frame_rate`` and, for a track corrected by hand, ``marks``); empty after an error.
    """

    film: str
    out: str
    error: str
    summary: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        """The result as ``--json`` prints it: ``film``, ``out``, ``error`` and the summary's keys."""
        return {"film": self.film, "out": self.out, "error": self.error, **self.summary}


def track_task(job: FilmJob, reporter=None) -> FilmResult:
    """Track one film into ``<out_dir>/<film stem>.mcap`` (through its hand marks, if any).

    ``reporter.put((film, frames_done, frames_total, frames_per_s))`` every 10 frames. A :class:`DrogueError` (a bad
    film, a failed start) is returned as the result's ``error``, with the run file kept if one was written (marked
    partial).
    """
    film, out_dir, options = job.film, job.out_dir, job.options
    started = time.perf_counter()
    stem = Path(film.rstrip("/").rsplit("/", 1)[-1]).stem
    remote_out = is_url(out_dir)
    out_name = f"{out_dir.rstrip('/')}/{stem}.mcap" if remote_out else str(Path(local_path(out_dir)) / f"{stem}.mcap")
    try:
        with film_here(film) as here, tempfile.TemporaryDirectory(prefix="drogue-run-") if remote_out else contextlib.nullcontext() as staging:
            out_path = Path(staging) / f"{stem}.mcap" if remote_out else Path(out_name)
            camera, vehicle = load_camera(local_path(job.calib)), load_vehicle(local_path(job.vehicle))
            info = probe(here)
            rate = resolve_frame_rate(film, info.fps, options.fps, camera.frame_rate_fps, camera.source)
            entries = [sync_stage.parse_offset(t) for t in job.sync_texts] + [sync_stage.parse_pair(t) for t in job.pair_texts]
            sync = sync_stage.resolve(entries, rate.fps, film_start_s=options.film_start_s, record_frames=info.frame_count, rate_source=rate.source)

            def progress(done: int, total: int) -> None:
                if reporter is not None and (done % 10 == 0 or done == total):
                    reporter.put((film, done, total, done / max(1e-9, time.perf_counter() - started)))

            inputs = [here, local_path(job.calib), local_path(job.vehicle)] + ([local_path(job.marks)] if job.marks else [])
            record = provenance(inputs, list(job.argv))
            corrected = {}
            if job.marks:
                marks = local_path(job.marks)
                done = track_with_marks(here, out_path, marks, camera, vehicle, sync, options, rate.fps, record, progress)
                track, angles = done.track, done.angles
                corrected = {"marks": {"note": done.note, "reports": [r.as_dict() for r in done.correction.reports]}}
            else:
                track, angles = track_film(here, out_path, camera, vehicle, sync, options, record, progress)
            if remote_out:
                put_atomically(str(out_path), out_name)
        summary = track_summary(track, angles, sync)
        summary.update(
            seconds=time.perf_counter() - started, warnings=sync.warnings() + summary["frame_warnings"], frame_rate=rate.as_dict(), **corrected
        )
        return FilmResult(film, out_name, "", summary)
    except DrogueError as exc:
        kept = str(exc.kept) if isinstance(exc, PartialRunError) and not remote_out else ""
        return FilmResult(film, kept, str(exc))
    except RunInterrupted as exc:
        return FilmResult(film, "" if remote_out else str(exc.kept), str(exc))
    except KeyboardInterrupt:
        return FilmResult(film, "", f"{film}: interrupted by the user before a frame was tracked")


def remove_superseded_partials(outputs: list[Path], since: float = 0.0) -> list[Path]:
    """Delete the partial files that attempts of this campaign (begun at ``since``, a
    ``time.time()``) left beside run files that were then written whole: a lost worker's or a
    killed process's. Older leftovers are kept for ``drogue recover``. The paths deleted."""
    removed = []
    for out in outputs:
        for leftover in out.parent.glob(f".{out.name}.*.partial"):
            if since <= leftover.stat().st_mtime <= out.stat().st_mtime:
                leftover.unlink(missing_ok=True)
                removed.append(leftover)
    return removed


def leftovers_of(films: list[str], out_dir: str) -> list[Path]:
    """Partial files earlier interrupted runs of these films left in ``out_dir`` (local folders only)."""

    if is_url(out_dir):
        return []
    names = {f".{Path(film.rstrip('/').rsplit('/', 1)[-1]).stem}.mcap." for film in films}
    return [p for p in leftover_partials(local_path(out_dir)) if any(p.name.startswith(n) for n in names)]

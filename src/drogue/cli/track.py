"""``track`` / ``drogue track``: both drogue vents on every frame of many films, in parallel."""

from __future__ import annotations

import sys
from pathlib import Path

import click
from rich.console import Console
from rich.table import Table

from drogue.cli.common import DrogueError, cli, console, parse_clock_option, print_json


def _expand_films(patterns: tuple[str, ...]) -> list[Path]:
    import glob

    films: list[Path] = []
    for pattern in patterns:
        if any(ch in pattern for ch in "*?[") and not Path(pattern).exists():
            matched = sorted(glob.glob(pattern))
            if not matched:
                raise DrogueError(f"{pattern}: no film matches")
            films += [Path(m) for m in matched]
        else:
            films.append(Path(pattern))
    return films


def _parse_init(values: tuple[str, ...]) -> list[tuple[float, float]] | None:
    if not values:
        return None
    points = []
    for value in " ".join(values).split():
        try:
            u, v = (float(x) for x in value.split(","))
        except ValueError:
            raise DrogueError(f"--init {value!r}: expected u,v pixels, e.g. --init 1634,454 --init 1567,656") from None
        points.append((u, v))
    return points


def _track_one(film: str, out: str, calib: str, vehicle: str, options: dict, sync_texts: list, pair_texts: list,
               argv: list, messages=None) -> dict:  # fmt: skip
    """Track one film (in a worker process); returns its summary, or its error."""
    import time

    from drogue import sync as sync_stage
    from drogue.calibration import load_camera
    from drogue.runfile import provenance
    from drogue.track import TrackOptions, track_film, track_summary
    from drogue.vehicle import load_vehicle

    started = time.perf_counter()
    out_path = Path(out) / (Path(film).stem + ".mcap")
    try:
        camera, vehicle_geometry = load_camera(calib), load_vehicle(vehicle)
        opts = TrackOptions(**options)
        from drogue.tracking.video import probe

        fps = options.get("fps") or probe(film).fps
        entries = [sync_stage.parse_offset(t) for t in sync_texts] + [sync_stage.parse_pair(t) for t in pair_texts]
        sync = sync_stage.resolve(entries, fps)

        def progress(done: int, total: int) -> None:
            if messages is not None and (done % 10 == 0 or done == total):
                messages.put((film, done, total, done / max(1e-9, time.perf_counter() - started)))

        track, angles = track_film(film, out_path, camera, vehicle_geometry, sync, opts,
                                   provenance(inputs=[film, calib, vehicle], argv=argv), progress)  # fmt: skip
        summary = track_summary(track, angles, sync)
        summary.update(film=film, out=str(out_path), error="", seconds=time.perf_counter() - started, warnings=sync.warnings())
        return summary
    except DrogueError as exc:
        return {"film": film, "out": str(out_path) if out_path.exists() else "", "error": str(exc)}
    except KeyboardInterrupt:
        return {"film": film, "out": str(out_path) if out_path.exists() else "", "error": "interrupted by the user (partial run file kept)"}


@cli.command("track")
@click.argument("films", nargs=-1, required=True)
@click.option("--calib", "calib_file", type=click.Path(path_type=Path), default=None, help="Camera calibration [default: PA-1].")
@click.option("--vehicle", "vehicle_file", type=click.Path(path_type=Path), default=None, help="Vehicle geometry [default: PA-1].")
@click.option("--out", "out_dir", type=click.Path(path_type=Path), default=Path("out"), show_default=True,
              help="Folder for the run files (<film>.mcap).")
@click.option("--init", "init", multiple=True, help="Vent pixels u,v on the first frame, one per chute in vehicle order.")
@click.option("--film-start", default="01:39:31.355", show_default=True, help="Film time of the first frame (the PA-1 film's).")
@click.option("--sync", "sync_texts", multiple=True, help="BET=film+HH:MM:SS.sss [default: the PA-1 offset, if no --sync-pair].")
@click.option("--sync-pair", "pair_texts", multiple=True, help="FILM=BET correspondence (repeatable); all are cross-checked.")
@click.option("--fps", type=float, default=None, help="Frame rate [default: the container's].")
@click.option("--undistort", type=click.Choice(["points", "frames"]), default="points", show_default=True,
              help="Undistort the tracked points, or every frame before tracking.")
@click.option("--image-every", type=int, default=10, show_default=True, help="Store every Nth frame with the tracks drawn (0: none).")
@click.option("--image-scale", type=click.FloatRange(0.05, 1.0), default=0.5, show_default=True,
              help="Size of the stored frames relative to the film's (1: full size).")
@click.option("--no-forward-backward", is_flag=True, help="Skip the backward drift check.")
@click.option("--scale-calibration", is_flag=True, help="Scale the calibration to a film scanned at another resolution.")
@click.option("--jobs", type=int, default=0, help="Films tracked in parallel [default: up to 2].")
@click.option("--json", "as_json", is_flag=True, help="Print the summaries as JSON.")
def track_command(films: tuple[str, ...], calib_file: Path | None, vehicle_file: Path | None, out_dir: Path,
                  init: tuple[str, ...], film_start: str, sync_texts: tuple[str, ...], pair_texts: tuple[str, ...],
                  fps: float | None, undistort: str, image_every: int, image_scale: float, no_forward_backward: bool, scale_calibration: bool,
                  jobs: int, as_json: bool) -> None:  # fmt: skip
    """Track both drogue vents on every frame of FILMS (files or globs) into MCAP run files."""
    import concurrent.futures as cf
    import multiprocessing as mp
    import queue as queue_module

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn

    from drogue.calibration import default_camera_path
    from drogue.vehicle import default_vehicle_path

    paths = _expand_films(films)
    calib = str(calib_file or default_camera_path())
    vehicle = str(vehicle_file or default_vehicle_path())
    if not sync_texts and not pair_texts:
        from drogue.track import PA1_SYNC

        sync_texts = (PA1_SYNC,)
    options = {"init": _parse_init(init), "undistort": undistort, "image_every": image_every, "image_scale": image_scale,
               "film_start_s": parse_clock_option(film_start, "--film-start"), "fps": fps,
               "forward_backward": not no_forward_backward, "scale_calibration": scale_calibration}  # fmt: skip
    argv = [Path(sys.argv[0]).name, *sys.argv[1:]]
    jobs = jobs or min(2, len(paths))
    results: list[dict] = []
    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[fps]} frames/s"),
                  console=Console(stderr=True), disable=as_json) as bar:  # fmt: skip
        tasks = {str(p): bar.add_task(p.name, total=None, fps="-") for p in paths}
        args = [(str(p), str(out_dir), calib, vehicle, options, list(sync_texts), list(pair_texts), argv) for p in paths]
        if jobs == 1:
            # in this process: the progress reports update the bar as they come
            for a in args:
                results.append(_track_one(*a, _BarUpdates(bar, tasks)))
        else:
            with mp.Manager() as manager, cf.ProcessPoolExecutor(jobs, mp_context=mp.get_context("spawn")) as pool:
                messages = manager.Queue()
                futures = [pool.submit(_track_one, *a, messages) for a in args]
                while not all(f.done() for f in futures):
                    _drain(messages, bar, tasks, queue_module, timeout=0.2)
                results = [f.result() for f in futures]
                _drain(messages, bar, tasks, queue_module)
    failed = [r for r in results if r["error"]]
    if as_json:
        print_json(results)
    else:
        table = Table("film", "frames", *[f"{c}: tracked/lost" for c in _chute_names(results)], "FB drift max", "attach corr.", "run file", "problem")
        for r in results:
            if r["error"]:
                table.add_row(Path(r["film"]).name, "-", *["-"] * len(_chute_names(results)), "-", "-", r["out"] or "-", r["error"])
                continue
            chutes = r["chutes"]
            fb = max((c["fb_max_px"] or 0.0) for c in chutes.values())
            corr = max((c["attach_correction_max_deg"] or 0.0) for c in chutes.values())
            cells = [f"{c['tracked'] + c['reacquired']}/{c['lost']}" for c in chutes.values()]
            notes = r["warnings"] + ([f"duplicated frames {r['duplicated_frames'][:5]}"] if r["duplicated_frames"] else []) \
                + ([f"dropped before frames {r['dropped_before_frames'][:5]}"] if r["dropped_before_frames"] else [])  # fmt: skip
            table.add_row(Path(r["film"]).name, str(r["frames"]), *cells, f"{fb:.2f} px", f"{corr:.2f} deg", r["out"], "; ".join(notes))
        console.print(table)
    if failed:
        for r in failed:
            click.echo(f"Error: {r['error']}", err=True)
        sys.exit(1)


def _chute_names(results: list[dict]) -> list[str]:
    for r in results:
        if not r["error"]:
            return list(r["chutes"])
    return []


class _BarUpdates:
    """Progress reports of a film tracked in this process, straight to its bar (a queue's ``put``)."""

    def __init__(self, bar, tasks: dict):
        self.bar, self.tasks = bar, tasks

    def put(self, report: tuple[str, int, int, float]) -> None:
        film, done, total, fps = report
        self.bar.update(self.tasks[film], completed=done, total=total or None, fps=f"{fps:.0f}")


def _drain(messages, bar, tasks, queue_module, timeout: float = 0.0) -> None:
    while True:
        try:
            film, done, total, fps = messages.get(timeout=timeout) if timeout else messages.get_nowait()
        except queue_module.Empty:
            return
        timeout = 0.0
        bar.update(tasks[film], completed=done, total=total or None, fps=f"{fps:.0f}")


def track_main() -> None:
    """Entry point of the ``track`` console script: ``track video.mov`` is ``drogue track video.mov``."""
    track_command(prog_name="track")



"""The ``drogue`` command line: a thin layer over the stages.

Every user error is a :class:`~drogue.errors.DrogueError`, printed as one line
(``Error: <file>: <field>: <what>``) with exit status 1; ``--json`` on any command
that produces numbers prints them as JSON on stdout.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click
from rich.console import Console
from rich.table import Table

from drogue import __version__
from drogue.errors import DrogueError

#: Tables and summaries; written to a file or a pipe (a batch log), 140 columns instead of rich's 80,
#: which cut the track summary's film names and run files to a few letters
console = Console(highlight=False, width=None if sys.stdout.isatty() else 140)


class _Group(click.Group):
    """A click group that turns DrogueError into a one-line message, never a traceback."""

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except DrogueError as exc:
            raise click.ClickException(str(exc)) from None


def _command_line() -> str:
    import shlex

    return shlex.join(["drogue", *sys.argv[1:]])


def _print_json(data: Any) -> None:
    click.echo(json.dumps(data, indent=2, default=str))


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="drogue")
def cli() -> None:
    """Drogue parachute motion from on-board film: calibrate, store, inspect."""


# --- calib -----------------------------------------------------------------------------


@cli.group(cls=_Group)
def calib() -> None:
    """Camera calibration files: inspect, fit from a lens curve, calibrate from checkerboards."""


@calib.command("info")
@click.argument("file", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the numbers as JSON.")
def calib_info(file: Path, as_json: bool) -> None:
    """Show a calibration FILE: intrinsics, distortion, mounting, border distortion."""
    from drogue.calibration import camera_summary, read_camera_file

    summary = camera_summary(read_camera_file(file))
    if as_json:
        _print_json(summary)
        return
    table = Table(title=f"{file}  {summary['name']}", show_header=False)
    for key in ("width", "height", "fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3", "lens_focal_length_mm"):
        table.add_row(key, f"{summary[key]}")
    table.add_row("max_border_distortion_px", f"{summary['max_border_distortion_px']:.2f}")
    mounting = summary["mounting"]
    if mounting:
        table.add_row("R_body_from_camera", "\n".join(" ".join(f"{v:+.6f}" for v in row) for row in mounting["R_body_from_camera"]))
        table.add_row("camera_position_body_m", " ".join(f"{v:+.3f}" for v in mounting["camera_position_body_m"]))
    else:
        table.add_row("mounting", "none (needed before tracking)")
    console.print(table)


@calib.command("fit-curve")
@click.argument("curve", type=click.Path(path_type=Path))
@click.option("--out", "out", required=True, type=click.Path(path_type=Path), help="Calibration file to write.")
@click.option(
    "--base",
    type=click.Path(path_type=Path),
    default=None,
    help="Calibration whose image size, intrinsics, lens focal length and mounting are kept "
    "[default: the shipped PA-1 camera].",
)
@click.option("--json", "as_json", is_flag=True, help="Print the fit as JSON.")
def calib_fit_curve(curve: Path, out: Path, base: Path | None, as_json: bool) -> None:
    """Fit k1, k2, k3 to a radial distortion CURVE (CSV: radius_mm, displacement_mm)."""
    from dataclasses import replace

    from drogue.calibration import (
        camera_file_dict, check_distortion_invertible, default_camera_path,
        fit_radial_curve, read_camera_file, read_radial_curve, write_yaml_atomic,
    )  # fmt: skip
    from drogue.camera import max_border_distortion_px
    from drogue.runfile import sha256_file

    base_file = read_camera_file(base or default_camera_path())
    if base_file.lens_focal_length_mm is None:
        raise DrogueError(f"{base_file.path}: field 'intrinsics.lens_focal_length_mm' is needed to read a curve in mm")
    radial = read_radial_curve(curve)
    fit = fit_radial_curve(radial, base_file.lens_focal_length_mm, base_file.camera.fx_px)
    camera = replace(base_file.camera, k1=fit.k1, k2=fit.k2, p1=0.0, p2=0.0, k3=fit.k3, source=str(out))
    check_distortion_invertible(camera, f"fit of {curve}")
    fit_record = {
        "curve": curve.name,
        "curve_sha256": sha256_file(curve),
        "points": fit.points,
        "rms_residual_px": round(fit.rms_residual_px, 4),
        "max_residual_px": round(fit.max_residual_px, 4),
    }
    data = camera_file_dict(
        camera,
        lens_focal_length_mm=base_file.lens_focal_length_mm,
        distortion_source=f"k1, k2, k3 fitted to the radial curve {curve.name} by `drogue calib fit-curve`; p1 = p2 = 0",
        distortion_fit=fit_record,
        mounting_source=base_file.mounting_source,
        notes=base_file.notes,
    )
    write_yaml_atomic(out, data, header=f"drogue camera calibration, written by: {_command_line()}")
    result = {**fit_record, "k1": fit.k1, "k2": fit.k2, "k3": fit.k3, "out": str(out),
              "max_border_distortion_px": round(max_border_distortion_px(camera), 3)}  # fmt: skip
    if as_json:
        _print_json(result)
    else:
        console.print(
            f"fitted {fit.points} points of {curve}: k1={fit.k1:.6g} k2={fit.k2:.6g} k3={fit.k3:.6g}; "
            f"residual RMS {fit.rms_residual_px:.4f} px, max {fit.max_residual_px:.4f} px; "
            f"border distortion {result['max_border_distortion_px']:.2f} px -> {out}"
        )


@calib.command("checkerboard")
@click.argument("images", nargs=-1, required=True, type=click.Path(path_type=Path))
@click.option("--pattern", required=True, help="Inner corners as COLSxROWS, e.g. 9x6.")
@click.option("--square-mm", required=True, type=float, help="Side of one square, mm.")
@click.option("--out", "out", required=True, type=click.Path(path_type=Path), help="Calibration file to write.")
@click.option("--mounting-from", type=click.Path(path_type=Path), default=None,
              help="Copy the mounting (camera pose on the capsule) from this calibration file.")  # fmt: skip
@click.option("--name", default="", help="Label for the camera.")
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def calib_checkerboard(images: tuple[Path, ...], pattern: str, square_mm: float, out: Path,
                       mounting_from: Path | None, name: str, as_json: bool) -> None:  # fmt: skip
    """Calibrate a camera from checkerboard IMAGES (cv2.calibrateCamera)."""
    from dataclasses import replace

    from drogue.calibration import (
        calibrate_checkerboard, camera_file_dict, check_distortion_invertible, parse_pattern,
        read_camera_file, write_yaml_atomic,
    )  # fmt: skip
    from drogue.camera import max_border_distortion_px

    result = calibrate_checkerboard(images, parse_pattern(pattern), square_mm, name=name)
    camera = replace(result.camera, source=str(out))
    mounting_source = ""
    if mounting_from is not None:
        donor = read_camera_file(mounting_from)
        camera = replace(camera, mounting=donor.camera.mounting)
        mounting_source = f"copied from {mounting_from}: {donor.mounting_source}"
    check_distortion_invertible(camera, f"checkerboard calibration of {len(result.used_images)} images")
    data = camera_file_dict(
        camera,
        distortion_source=f"cv2.calibrateCamera on {len(result.used_images)} checkerboard images "
        f"({pattern}, {square_mm} mm), RMS reprojection {result.rms_reprojection_px:.3f} px",
        mounting_source=mounting_source,
    )
    write_yaml_atomic(out, data, header=f"drogue camera calibration, written by: {_command_line()}")
    summary = {
        "out": str(out), "rms_reprojection_px": result.rms_reprojection_px,
        "used_images": len(result.used_images), "skipped_images": result.skipped_images,
        "fx": camera.fx_px, "fy": camera.fy_px, "cx": camera.cx_px, "cy": camera.cy_px,
        "k1": camera.k1, "k2": camera.k2, "p1": camera.p1, "p2": camera.p2, "k3": camera.k3,
        "max_border_distortion_px": round(max_border_distortion_px(camera), 3),
    }  # fmt: skip
    if as_json:
        _print_json(summary)
        return
    for skipped in result.skipped_images:
        click.echo(f"warning: {skipped}: checkerboard {pattern} not found, image skipped", err=True)
    console.print(
        f"calibrated from {len(result.used_images)} images: fx={camera.fx_px:.2f} fy={camera.fy_px:.2f} "
        f"cx={camera.cx_px:.2f} cy={camera.cy_px:.2f} k1={camera.k1:.5f} k2={camera.k2:.5f}; "
        f"RMS reprojection {result.rms_reprojection_px:.3f} px -> {out}"
    )
    if camera.mounting is None:
        click.echo(f"note: {out} has no mounting; add it (or use --mounting-from) before tracking", err=True)


# --- synth ---------------------------------------------------------------------------------


def _floats(text: str | None, count: int, option: str) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise DrogueError(f"{option} {text!r}: expected {count} comma-separated numbers") from None
    if len(values) != count:
        raise DrogueError(f"{option} {text!r}: expected {count} comma-separated numbers, got {len(values)}")
    return values


def _ints(text: str | None, option: str) -> tuple[int, ...]:
    if not text:
        return ()
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise DrogueError(f"{option} {text!r}: expected comma-separated exposure numbers") from None


def _clock(text: str, option: str) -> float:
    from drogue.timebase import parse_clock

    try:
        return parse_clock(text)
    except ValueError as exc:
        raise DrogueError(f"{option}: {exc}") from None


@cli.command("synth")
@click.argument("out", type=click.Path(path_type=Path))
@click.option("--preset", type=click.Choice(["clean", "pa1", "harsh"]), default="pa1", show_default=True,
              help="Look of the film (and its built-in motion).")
@click.option("--motion", type=click.Choice(["coning"]), default="coning", show_default=True,
              help="Built-in motion, used unless --angles is given.")
@click.option("--angles", "angles_file", type=click.Path(path_type=Path), default=None,
              help="Per-chute pitch/yaw against BET: an interchange CSV or a run file.")
@click.option("--frames", type=int, default=700, show_default=True, help="Frames to render.")
@click.option("--seed", type=int, default=1, show_default=True)
@click.option("--calib", "calib_file", type=click.Path(path_type=Path), default=None, help="Camera calibration [default: PA-1].")
@click.option("--vehicle", "vehicle_file", type=click.Path(path_type=Path), default=None, help="Vehicle geometry [default: PA-1].")
@click.option("--fps", type=float, default=200.0, show_default=True)
@click.option("--film-start", default=None, help="Film time of the first frame [default: 01:39:31.355, or the start of --angles].")
@click.option("--sync-offset", default="11:20:54.890", show_default=True, help="Nominal sync: BET = film time + this.")
@click.option("--mounting-error-deg", default=None, help="Reality: camera rotation error RX,RY,RZ (deg, camera axes).")
@click.option("--lens-error", default=None, help="Reality: added to k1,k2,p1,p2,k3.")
@click.option("--clock-offset-s", type=float, default=0.0, help="Reality: true BET minus nominal BET, s.")
@click.option("--clock-drift-ppm", type=float, default=0.0, help="Reality: film clock rate error, ppm.")
@click.option("--drop-exposures", default=None, help="Reality: exposures missing from the film, e.g. 120,121.")
@click.option("--duplicate-exposures", default=None, help="Reality: exposures scanned twice.")
@click.option("--allow-out-of-frame/--no-allow-out-of-frame", default=None,
              help="Render a vent that leaves the frame (marked in the truth) [default: only the harsh preset].")
@click.option("--grain", type=float, default=None, help="Film grain sigma in 8-bit levels [default: the preset's].")
@click.option("--workers", type=int, default=1, show_default=True, help="Render processes (0 = one per core).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def synth_command(out: Path, preset: str, motion: str, angles_file: Path | None, frames: int, seed: int,
                  calib_file: Path | None, vehicle_file: Path | None, fps: float, film_start: str | None,
                  sync_offset: str, mounting_error_deg: str | None, lens_error: str | None, clock_offset_s: float,
                  clock_drift_ppm: float, drop_exposures: str | None, duplicate_exposures: str | None,
                  allow_out_of_frame: bool | None, grain: float | None, workers: int, as_json: bool) -> None:
    """Render a synthetic drogue film OUT (.mov) with its exact truth (OUT.truth.mcap, OUT.truth.csv)."""
    import time

    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from drogue import synth
    from drogue.calibration import default_camera_path, load_camera
    from drogue.runfile import provenance, read_angle_series
    from drogue.vehicle import default_vehicle_path, load_vehicle

    if out.suffix.lower() != ".mov":
        raise DrogueError(f"{out}: the film is written as QuickTime .mov (mp4v); name it OUT.mov")
    calib_path = calib_file or default_camera_path()
    vehicle_path = vehicle_file or default_vehicle_path()
    camera, vehicle = load_camera(calib_path), load_vehicle(vehicle_path)
    series = read_angle_series(angles_file) if angles_file else None
    offset = _clock(sync_offset, "--sync-offset")
    if film_start is not None:
        start = _clock(film_start, "--film-start")
    elif series is not None:
        start = float(series.bet_s[0]) - offset + synth.PRESETS[preset].look.exposure_s
    else:
        start = synth.PA1_FILM_START_S
    perturbations = synth.Perturbations(
        mounting_error_deg=_floats(mounting_error_deg, 3, "--mounting-error-deg") or (0.0, 0.0, 0.0),
        lens_error=_floats(lens_error, 5, "--lens-error") or (0.0,) * 5,
        clock_offset_s=clock_offset_s,
        clock_drift_ppm=clock_drift_ppm,
        dropped_exposures=_ints(drop_exposures, "--drop-exposures"),
        duplicated_exposures=_ints(duplicate_exposures, "--duplicate-exposures"),
    )
    spec = synth.SynthSpec(preset=preset, frames=frames, seed=seed, clock=synth.FilmClock(fps, start, offset),
                           perturbations=perturbations, allow_out_of_frame=allow_out_of_frame)
    look = synth.PRESETS[preset].look
    if grain is not None:
        if grain < 0:
            raise DrogueError(f"--grain {grain}: must be >= 0")
        from dataclasses import replace

        look = replace(look, grain_sigma=grain)
    film = synth.plan_film(spec, camera, vehicle, series, look=look)
    inputs = [calib_path, vehicle_path] + ([angles_file] if angles_file else [])
    started = time.perf_counter()
    with Progress(TextColumn(f"[bold]{out.name}"), BarColumn(), MofNCompleteColumn(),
                  TextColumn("{task.fields[fps]} frames/s"), TimeRemainingColumn(),
                  console=Console(stderr=True), disable=as_json, transient=False) as bar:
        task = bar.add_task("render", total=frames, fps="-")

        def progress(done: int) -> None:
            elapsed = time.perf_counter() - started
            bar.update(task, completed=done, fps=f"{done / elapsed:.1f}" if elapsed > 0 else "-")

        synth.write_film(film, out, workers=workers, progress=progress)
    elapsed = time.perf_counter() - started
    attachments = {Path(p).name: Path(p).read_bytes() for p in inputs}
    truth_mcap, truth_csv = synth.write_truth(film, out.with_suffix(""), provenance(inputs=inputs), attachments)
    truth = film.truth
    summary = {
        "film": str(out), "truth_mcap": truth_mcap, "truth_csv": truth_csv, "frames": frames, "preset": preset,
        "seed": seed, "render_frames_per_s": round(frames / elapsed, 2), "size_mb": round(out.stat().st_size / 1e6, 2),
        "bet_start": truth.bet_s.iloc[0], "bet_end": truth.bet_s.iloc[-1],
        "out_of_frame": {c.name: int((~truth[f"{c.name}_vent_in_frame"]).sum()) for c in vehicle.chutes},
        "occluded": {c.name: int(truth[f"{c.name}_occluded"].sum()) for c in vehicle.chutes},
        "perturbations": perturbations.any,
    }  # fmt: skip
    if as_json:
        _print_json(summary)
    else:
        from drogue.timebase import format_clock

        console.print(f"{out}: {frames} frames, BET {format_clock(summary['bet_start'])}..{format_clock(summary['bet_end'])}, "
                      f"{summary['size_mb']} MB, {summary['render_frames_per_s']} frames/s; truth {truth_mcap}, {truth_csv}")  # fmt: skip
        for c in vehicle.chutes:
            if summary["out_of_frame"][c.name] or summary["occluded"][c.name]:
                console.print(f"  {c.name}: vent out of frame in {summary['out_of_frame'][c.name]} frames, "
                              f"behind the other canopy in {summary['occluded'][c.name]}")  # fmt: skip


# --- track -------------------------------------------------------------------------------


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
        from drogue.video import probe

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
               "film_start_s": _clock(film_start, "--film-start"), "fps": fps,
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
        _print_json(results)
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


# --- run files ----------------------------------------------------------------------------


@cli.command("info")
@click.argument("run", type=click.Path(path_type=Path))
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def info(run: Path, as_json: bool) -> None:
    """Summarize a RUN.mcap file: status, topics, message counts and BET range."""
    from drogue.runfile import read_run
    from drogue.timebase import format_clock

    r = read_run(run)
    topics = [
        {"topic": t.topic, "schema": t.schema_name, "messages": t.message_count,
         "start_bet_s": t.start_bet_s, "end_bet_s": t.end_bet_s}  # fmt: skip
        for t in r.topics.values()
    ]
    starts = [t.start_bet_s for t in r.topics.values() if t.start_bet_s is not None]
    ends = [t.end_bet_s for t in r.topics.values() if t.end_bet_s is not None]
    summary = {
        "file": str(run),
        "status": r.status,
        "status_reason": r.metadata.get("run_status", {}).get("reason", ""),
        "test_date": r.test_date.isoformat(),
        "start_bet_s": min(starts) if starts else None,
        "end_bet_s": max(ends) if ends else None,
        "topics": topics,
        "metadata": sorted(r.metadata),
        "attachments": sorted(r.attachments),
        "provenance": r.metadata.get("provenance", {}),
    }
    if as_json:
        _print_json(summary)
        return
    bet = (lambda s: "-" if s is None else format_clock(s))
    status = summary["status"] + (f" ({summary['status_reason']})" if summary["status_reason"] else "")
    console.print(f"[bold]{run}[/bold]  status: {status}  test date {summary['test_date']}  "
                  f"BET {bet(summary['start_bet_s'])} .. {bet(summary['end_bet_s'])}")  # fmt: skip
    table = Table("topic", "schema", "messages", "first BET", "last BET")
    for t in topics:
        table.add_row(t["topic"], t["schema"], str(t["messages"]), bet(t["start_bet_s"]), bet(t["end_bet_s"]))
    console.print(table)
    if summary["attachments"]:
        console.print("attachments: " + ", ".join(summary["attachments"]))
    prov = summary["provenance"]
    if prov:
        console.print(f"written by drogue {prov.get('drogue_version', '?')} "
                      f"(git {prov.get('git_commit', '')[:10] or 'n/a'}): {prov.get('command_line', '')}")  # fmt: skip


@cli.command("simulate")
@click.argument("scenario", default="pa1")
@click.option("--model", type=click.Choice(["legacy", "equivalent", "cg_aligned", "two_body"]), default="legacy", show_default=True,
              help="Drogue model.")
@click.option("--out", "out", type=click.Path(path_type=Path), default=Path("out/sim.mcap"), show_default=True, help="Run file to write.")
@click.option("--set", "overrides", multiple=True, help="Change a scenario key: KEY=VALUE (dotted, e.g. chutes.0.cds_m2=18.5).")
@click.option("--csv", "as_csv", is_flag=True, help="Also write the angles and states (or bands and summaries) as CSV beside --out.")
@click.option("--monte-carlo", "runs", type=int, default=0, help="Fly N dispersed runs (needs --disperse).")
@click.option("--disperse", "disperse_file", type=click.Path(path_type=Path), default=None, help="Dispersion file (drogue.dispersions/1).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def simulate_command(scenario: str, model: str, out: Path, overrides: tuple[str, ...], as_csv: bool, runs: int,
                     disperse_file: Path | None, as_json: bool) -> None:  # fmt: skip
    """Fly a SCENARIO (a file, or a shipped one: pa1) under drogues and write its run file."""
    import time

    from drogue import simulate as sim
    from drogue.runfile import provenance
    from drogue.scenario import disperse, load_scenario, read_dispersions, resolve_scenario_path

    path = resolve_scenario_path(scenario)
    sc = load_scenario(path, list(overrides))
    out.parent.mkdir(parents=True, exist_ok=True)
    record = provenance(inputs=[path] + ([disperse_file] if disperse_file else []))
    started = time.perf_counter()
    if runs or disperse_file:
        if runs <= 0 or disperse_file is None:
            raise DrogueError("--monte-carlo N and --disperse FILE go together (N > 0)")
        dispersions, seed = read_dispersions(disperse_file)
        mc = sim.monte_carlo(disperse(sc, dispersions, runs, seed), model)
        bands = sim.write_monte_carlo_run(out, mc, sc, record)
        elapsed = time.perf_counter() - started
        written = [str(out)]
        if as_csv:
            for table, suffix in ((bands, "bands"), (mc.summary, "summary")):
                target = out.with_name(f"{out.stem}_{suffix}.csv")
                table.to_csv(target, index=False, float_format="%.6f")
                written.append(str(target))
        ok = mc.summary[~mc.summary.diverged]
        summary = {"scenario": sc.name, "model": model, "runs": runs, "diverged": len(mc.diverged), "seconds": round(elapsed, 3),
                   "files": written, "period_s_median": float(ok.period_s.median()) if len(ok) else None,
                   "damping_ratio_median": float(ok.damping_ratio.median()) if len(ok) else None,
                   "pitch_deg_range": [float(ok.pitch_min_deg.min()), float(ok.pitch_max_deg.max())] if len(ok) else None,
                   "yaw_deg_range": [float(ok.yaw_min_deg.min()), float(ok.yaw_max_deg.max())] if len(ok) else None}  # fmt: skip
    else:
        result = sim.simulate(sc, model)
        sim.write_sim_run(out, result, sc, record)
        elapsed = time.perf_counter() - started
        written = [str(out)]
        if as_csv:
            for table, suffix in ((result.series().table(), "angles"), (sim.state_table(result), "state")):
                target = out.with_name(f"{out.stem}_{suffix}.csv")
                table.to_csv(target, index=False, float_format="%.6f")
                written.append(str(target))
        period, damping = sim.oscillation_period_and_damping(result.time_s, result.effective_pitch_deg)
        summary = {"scenario": sc.name, "model": model, "seconds": round(elapsed, 3), "files": written,
                   "bet_start": result.bet_s[0], "bet_end": result.bet_s[-1], "samples": int(result.bet_s.size),
                   "pitch_deg_range": [float(result.effective_pitch_deg.min()), float(result.effective_pitch_deg.max())],
                   "yaw_deg_range": [float(result.effective_yaw_deg.min()), float(result.effective_yaw_deg.max())],
                   "total_aoa_max_deg": float(result.total_aoa_deg.max()), "period_s": period, "damping_ratio": damping}  # fmt: skip
    if as_json:
        _print_json(summary)
        return
    from drogue.timebase import format_clock

    if "runs" in summary:
        figures = (f"; median period {summary['period_s_median']:.3f} s, damping ratio {summary['damping_ratio_median']:.4f}"
                   if summary["period_s_median"] is not None else "")  # fmt: skip
        console.print(f"{sc.name} / {model}: {runs} runs in {summary['seconds']} s, {summary['diverged']} diverged{figures}")
    else:
        console.print(f"{sc.name} / {model}: BET {format_clock(summary['bet_start'])}..{format_clock(summary['bet_end'])}, "
                      f"{summary['samples']} samples in {summary['seconds']} s; effective pitch {summary['pitch_deg_range'][0]:.1f}.."
                      f"{summary['pitch_deg_range'][1]:.1f} deg, yaw {summary['yaw_deg_range'][0]:.1f}..{summary['yaw_deg_range'][1]:.1f} deg, "
                      f"period {summary['period_s']:.3f} s, damping ratio {summary['damping_ratio']:.4f}")  # fmt: skip
    for f in written:
        console.print(f"wrote {f}")


@cli.command("export")
@click.argument("run", type=click.Path(path_type=Path))
@click.option("--csv", "csv_dir", required=True, type=click.Path(path_type=Path),
              help="Folder for the interchange CSVs (time_s, pitch_deg, yaw_deg, per-chute columns).")  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="List the files written as JSON.")
def export(run: Path, csv_dir: Path, as_json: bool) -> None:
    """Export a RUN.mcap's angle series as interchange CSVs."""
    from drogue.runfile import export_csv, read_run

    written = export_csv(read_run(run), csv_dir)
    if as_json:
        _print_json([str(p) for p in written])
    else:
        for path in written:
            console.print(f"wrote {path}")


def main() -> None:
    """Entry point of the ``drogue`` console script."""
    cli(prog_name="drogue")


if __name__ == "__main__":
    sys.exit(main())

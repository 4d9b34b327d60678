"""``drogue synth``: synthetic drogue films with their exact truth."""

from __future__ import annotations

import contextlib
import time
from pathlib import Path

import click
from rich.console import Console

from drogue import pa1
from drogue.cli.common import (
    DrogueError,
    cli,
    console,
    parse_clock_option,
    parse_floats,
    parse_ints,
    print_json,
)


@cli.command("synth")
@click.argument("out", type=click.Path(path_type=Path))
@click.option(
    "--preset", type=click.Choice(["clean", "pa1", "harsh"]), default="pa1", show_default=True, help="Look of the film (and its built-in motion)."
)
@click.option(
    "--look",
    "look_name",
    default=None,
    metavar="NAME|random",
    help="Appearance family drawn from the seed on the preset's noise (pa1, orange-white, grey-white, one-colour, "
    "faint-vent, banded, dark-vent, wide-gaps, overcast; random picks one) [default: the preset's own look]. "
    "A look that scales the canopies writes OUT.vehicle.yaml: track the film with it.",
)
@click.option("--motion", type=click.Choice(["coning"]), default="coning", show_default=True, help="Built-in motion, used unless --angles is given.")
@click.option(
    "--angles",
    "angles_file",
    type=click.Path(path_type=Path),
    default=None,
    help="Per-chute pitch/yaw against BET: an interchange CSV or a run file. A simulated run's canopies "
    "(/sim/canopy: the two-body riser's stretch, each canopy's axis) are flown too.",
)
@click.option(
    "--splay",
    "splay_deg",
    type=float,
    default=0.0,
    show_default=True,
    help="Spread --angles' chutes this many deg each way in yaw (a simulator flies its drogues side by side; real ones fly apart).",
)
@click.option("--frames", type=int, default=700, show_default=True, help="Frames to render.")
@click.option("--seed", type=int, default=1, show_default=True)
@click.option("--calib", "calib_file", type=click.Path(path_type=Path), default=None, help="Camera calibration [default: PA-1].")
@click.option("--vehicle", "vehicle_file", type=click.Path(path_type=Path), default=None, help="Vehicle geometry [default: PA-1].")
@click.option("--fps", type=float, default=200.0, show_default=True)
@click.option("--film-start", default=None, help=f"Film time of the first frame [default: {pa1.FILM_START}, or the start of --angles].")
@click.option("--sync-offset", default=pa1.BET_MINUS_FILM, show_default=True, help="Nominal sync: BET = film time + this.")
@click.option("--mounting-error-deg", default=None, help="Reality: camera rotation error RX,RY,RZ (deg, camera axes).")
@click.option("--lens-error", default=None, help="Reality: added to k1,k2,p1,p2,k3.")
@click.option("--clock-offset-s", type=float, default=0.0, help="Reality: true BET minus nominal BET, s.")
@click.option("--clock-drift-ppm", type=float, default=0.0, help="Reality: film clock rate error, ppm.")
@click.option("--drop-exposures", default=None, help="Reality: exposures missing from the film, e.g. 120,121.")
@click.option("--duplicate-exposures", default=None, help="Reality: exposures scanned twice.")
@click.option(
    "--allow-out-of-frame/--no-allow-out-of-frame",
    default=None,
    help="Render a vent that leaves the frame (marked in the truth) [default: only the harsh preset].",
)
@click.option("--grain", type=float, default=None, help="Film grain sigma in 8-bit levels [default: the preset's].")
@click.option(
    "--solid-skirt", is_flag=True, help="The canopies' skirt band solid, as a ribbon drogue's is [default: the last ribbon gap runs to the edge]."
)
@click.option(
    "--gate-edge",
    "gate_edge_px",
    type=float,
    default=0.0,
    metavar="PX",
    help="Show the camera gate's edge this far inside the frame, px (an overscanned transfer: fixed to the camera, it "
    "weaves with the image) [default: none].",
)
@click.option(
    "--riser-stretch",
    default=None,
    metavar="M,HZ",
    help="The canopies' risers stretch and spring back: amplitude (m) and frequency (Hz), e.g. 0.4,1.2 [default: rigid].",
)
@click.option(
    "--canopy-lean",
    default=None,
    metavar="DEG,HZ",
    help="The canopies' axes lean from their risers: amplitude (deg) and frequency (Hz), e.g. 20,0.4 [default: along the riser].",
)
@click.option(
    "--codec",
    type=click.Choice(["mp4v", "h264"]),
    default="mp4v",
    show_default=True,
    help="MPEG-4 Part 2 (OpenCV's; the benchmarks' films) or H.264 (libx264, a fifth of the size at --crf 18).",
)
@click.option("--crf", type=click.IntRange(0, 51), default=18, show_default=True, help="H.264's constant rate factor (18: visually lossless).")
@click.option("--workers", type=int, default=1, show_default=True, help="Render processes (0 = one per core).")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def synth_command(
    out: Path,
    preset: str,
    look_name: str | None,
    motion: str,
    angles_file: Path | None,
    splay_deg: float,
    frames: int,
    seed: int,
    calib_file: Path | None,
    vehicle_file: Path | None,
    fps: float,
    film_start: str | None,
    sync_offset: str,
    mounting_error_deg: str | None,
    lens_error: str | None,
    clock_offset_s: float,
    clock_drift_ppm: float,
    drop_exposures: str | None,
    duplicate_exposures: str | None,
    allow_out_of_frame: bool | None,
    grain: float | None,
    solid_skirt: bool,
    gate_edge_px: float,
    riser_stretch: str | None,
    canopy_lean: str | None,
    codec: str,
    crf: int,
    workers: int,
    as_json: bool,
) -> None:
    """Render a synthetic drogue film OUT (.mov) with its exact truth (OUT.truth.mcap, OUT.truth.csv)."""
    from drogue import synth
    from drogue.synth.make import FilmRequest, make_film, plan_request

    perturbations = synth.Perturbations(
        mounting_error_deg=parse_floats(mounting_error_deg, 3, "--mounting-error-deg") or (0.0, 0.0, 0.0),
        lens_error=parse_floats(lens_error, 5, "--lens-error") or (0.0,) * 5,
        clock_offset_s=clock_offset_s,
        clock_drift_ppm=clock_drift_ppm,
        dropped_exposures=parse_ints(drop_exposures, "--drop-exposures"),
        duplicated_exposures=parse_ints(duplicate_exposures, "--duplicate-exposures"),
    )
    request = FilmRequest(
        out=out,
        preset=preset,
        look=look_name,
        angles=angles_file,
        splay_deg=splay_deg,
        frames=frames,
        seed=seed,
        calib=calib_file,
        vehicle=vehicle_file,
        fps=fps,
        bet_minus_film_s=parse_clock_option(sync_offset, "--sync-offset"),
        film_start_s=parse_clock_option(film_start, "--film-start") if film_start is not None else None,
        perturbations=perturbations,
        allow_out_of_frame=allow_out_of_frame,
        grain=grain,
        canopy=_canopy_motion(riser_stretch, canopy_lean),
        solid_skirt=solid_skirt,
        gate_edge_px=gate_edge_px,
        codec=codec,
        crf=crf,
        workers=workers,
    )
    plan = plan_request(request)
    with _render_bar(out, frames, as_json) as progress:
        made = make_film(plan, progress)
    summary = made.summary()
    if as_json:
        print_json(summary)
    else:
        _print_summary(summary, plan.film, plan.vehicle, out)


def _canopy_motion(riser_stretch: str | None, canopy_lean: str | None):
    """``--riser-stretch`` and ``--canopy-lean`` as the film's :class:`~drogue.synth.CanopyMotion`."""
    from drogue import synth

    stretch = parse_floats(riser_stretch, 2, "--riser-stretch") or (0.0, synth.CanopyMotion.stretch_hz)
    lean = parse_floats(canopy_lean, 2, "--canopy-lean") or (0.0, synth.CanopyMotion.tilt_hz)
    for name, (amplitude, hz) in (("--riser-stretch", stretch), ("--canopy-lean", lean)):
        if amplitude < 0 or hz <= 0:
            raise DrogueError(f"{name} {amplitude:g},{hz:g}: the amplitude must be >= 0 and the frequency > 0 Hz")
    if lean[0] >= 80:
        raise DrogueError(f"--canopy-lean {lean[0]:g},{lean[1]:g}: a canopy leaning 80 deg or more from its riser is edge-on")
    return synth.CanopyMotion(stretch_m=stretch[0], stretch_hz=stretch[1], tilt_deg=lean[0], tilt_hz=lean[1])


@contextlib.contextmanager
def _render_bar(out: Path, frames: int, as_json: bool):
    """A progress bar over the frames rendered (none with --json): yields the ``progress(frames_done)`` to call."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    started = time.perf_counter()
    with Progress(
        TextColumn(f"[bold]{out.name}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[fps]} frames/s"),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        disable=as_json,
        transient=False,
    ) as bar:
        task = bar.add_task("render", total=frames, fps="-")

        def progress(done: int) -> None:
            elapsed = time.perf_counter() - started
            bar.update(task, completed=done, fps=f"{done / elapsed:.1f}" if elapsed > 0 else "-")

        yield progress


def _print_summary(summary: dict, film, vehicle, out: Path) -> None:
    from drogue.timebase import format_clock

    vehicle_out = summary["vehicle_file"]
    console.print(
        f"{out}: {summary['frames']} frames, BET {format_clock(summary['bet_start'])}..{format_clock(summary['bet_end'])}, "
        f"{summary['size_mb']} MB, {summary['render_frames_per_s']} frames/s; "
        f"truth {summary['truth_mcap']}, {summary['truth_csv']}"
    )
    if film.look_family is not None:
        console.print(
            f"  look: {film.look_family}"
            + (f"; the canopies it shows are in {vehicle_out}: track with --vehicle {vehicle_out}" if vehicle_out else "")
        )
    for c in vehicle.chutes:
        if summary["out_of_frame"][c.name] or summary["occluded"][c.name]:
            console.print(
                f"  {c.name}: vent out of frame in {summary['out_of_frame'][c.name]} frames, behind the other canopy in {summary['occluded'][c.name]}"
            )

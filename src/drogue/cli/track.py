"""``track`` / ``drogue track``: both drogue vents on every frame of many films, in parallel."""

from __future__ import annotations

import sys
from pathlib import Path

import click
from rich.table import Table

from drogue.cli.common import HELP_OPTIONS, Command, DrogueError, cli, console, film_input_options, parse_clock_option, print_json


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


@cli.command("track", cls=Command, context_settings=HELP_OPTIONS)
@click.argument("films", nargs=-1, required=True)
@film_input_options
@click.option(
    "--out", "out_dir", type=click.Path(path_type=Path), default=Path("out"), show_default=True, help="Folder for the run files (<film>.mcap)."
)
@click.option("--init", "init", multiple=True, help="Vent pixels u,v on the first frame, one per chute in vehicle order.")
@click.option(
    "--marks",
    "marks_file",
    type=click.Path(path_type=Path),
    default=None,
    help="Hand marks the track must pass through (CSV: frame, chute, u_px, v_px[, sigma_px] on the film's pixels); with an "
    "earlier run file of the film in --out, only the frames next to new marks are re-tracked.",
)
@click.option(
    "--fps",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="The camera's frame rate, frames/s: film time is frame / fps [default: the camera file's (PA-1: 200), else the "
    "container's unless it is a video rate].",
)
@click.option(
    "--undistort",
    type=click.Choice(["points", "frames"]),
    default="points",
    show_default=True,
    help="Undistort the tracked points, or every frame before tracking.",
)
@click.option(
    "--image-every", type=click.IntRange(min=0), default=10, show_default=True, help="Store every Nth frame with the tracks drawn (0: none)."
)
@click.option(
    "--image-scale",
    type=click.FloatRange(0.05, 1.0),
    default=0.5,
    show_default=True,
    help="Size of the stored frames relative to the film's (1: full size).",
)
@click.option("--no-forward-backward", is_flag=True, help="Skip the backward drift check.")
@click.option("--deinterlace", is_flag=True, help="Track each frame's top field (a transfer with a field pulldown: combed frames).")
@click.option("--canopy", is_flag=True, help="Also measure each canopy on every frame: angular diameter, range, tilt and axis (/canopy/<chute>).")
@click.option(
    "--no-weave",
    is_flag=True,
    help="Do not register the gate weave against what the frame shows fixed to the camera [default: registered where found].",
)
@click.option("--scale-calibration", is_flag=True, help="Scale the calibration to a film scanned at another resolution.")
@click.option("--jobs", type=click.IntRange(min=0), default=0, help="Films tracked in parallel on this machine [default: up to 2].")
@click.option(
    "--scheduler",
    default=None,
    metavar="ADDRESS",
    help="Track the films on the Dask cluster whose scheduler is here (tcp://host:8786); every worker must reach "
    "the films, the calibration and --out by the same paths (or fsspec URLs).",
)
@click.option("--json", "as_json", is_flag=True, help="Print the summaries as JSON.")
def track_command(
    films: tuple[str, ...],
    calib_file: Path | None,
    vehicle_file: Path | None,
    out_dir: Path,
    init: tuple[str, ...],
    marks_file: Path | None,
    film_start: str,
    sync_texts: tuple[str, ...],
    pair_texts: tuple[str, ...],
    fps: float | None,
    undistort: str,
    image_every: int,
    image_scale: float,
    no_forward_backward: bool,
    deinterlace: bool,
    canopy: bool,
    no_weave: bool,
    scale_calibration: bool,
    jobs: int,
    scheduler: str | None,
    as_json: bool,
) -> None:
    """Track both drogue vents on every frame of FILMS (files or globs) into MCAP run files."""
    from drogue.campaign.films import TrackRequest, plan_tracking, track_planned
    from drogue.campaign.progress import CampaignBar
    from drogue.tracking.options import TrackOptions

    options = TrackOptions(
        init=_parse_init(init),
        undistort=undistort,
        image_every=image_every,
        image_scale=image_scale,
        film_start_s=parse_clock_option(film_start, "--film-start"),
        fps=fps,
        forward_backward=not no_forward_backward,
        scale_calibration=scale_calibration,
        deinterlace=deinterlace,
        canopy=canopy,
        register_weave=not no_weave,
    )
    request = TrackRequest(
        films=films,
        out_dir=str(out_dir),
        options=options,
        calib=str(calib_file) if calib_file else None,
        vehicle=str(vehicle_file) if vehicle_file else None,
        sync_texts=sync_texts,
        pair_texts=pair_texts,
        marks=str(marks_file) if marks_file else None,
        jobs=jobs,
        scheduler=scheduler,
        argv=(Path(sys.argv[0]).name, *sys.argv[1:]),
    )
    plan = plan_tracking(request)
    for leftover in plan.leftovers:
        click.echo(
            f"warning: {leftover}: a leftover of an interrupted run of this film; `drogue recover {leftover}` "
            "writes what it holds into a run file (it is left as it is)",
            err=True,
        )
    with CampaignBar([j.film for j in plan.jobs], "films", quiet=as_json) as bar:
        tracked = track_planned(plan, on_report=bar.report, on_done=bar.done)
    _print_results(tracked, as_json)
    failed = [r for r in tracked.results if r.error]
    if failed:
        for r in failed:
            click.echo(f"Error: {r.error}", err=True)
        sys.exit(1)


def _print_results(tracked, as_json: bool) -> None:
    """The films' results: as JSON, or a table, what the hand marks did, and each film's notes and warnings."""
    results = tracked.results
    if as_json:
        print_json([r.as_dict() for r in results])
        return
    if tracked.removed:
        names = ", ".join(p.name for p in tracked.removed)
        console.print(f"removed {len(tracked.removed)} leftovers of interrupted attempts at films tracked since: {names}")
    _print_table(results)
    for r in results:
        if r.error:
            continue
        name = Path(r.film).name
        if r.summary.get("marks"):
            _print_marks(name, r.summary["marks"])
        if r.summary.get("frame_rate", {}).get("note"):
            click.echo(f"note: {name}: {r.summary['frame_rate']['note']}", err=True)
        for line in r.summary.get("frame_warnings", []):
            click.echo(f"warning: {line}", err=True)


def _print_table(results: list) -> None:
    """The films in a table (a chute's "measured/not measured" frames: coasted and lost alike are not measured), then each
    run file's path whole, below it (a table cuts a long path to fit the terminal)."""
    names = _chute_names(results)
    table = Table("film", "frames", *[f"{c}: measured/not" for c in names], "FB drift max", "attach corr.", "problem")
    for result in results:
        if result.error:
            table.add_row(Path(result.film).name, "-", *["-"] * len(names), "-", "-", result.error)
            continue
        r = result.summary
        chutes = r["chutes"]
        fb = max((c["fb_max_px"] or 0.0) for c in chutes.values())
        corr = max((c["attach_correction_max_deg"] or 0.0) for c in chutes.values())
        measured = {n: c["tracked"] + c["reacquired"] + c.get("marked", 0) for n, c in chutes.items()}
        cells = [f"{measured[n]}/{r['frames'] - measured[n]}" for n in chutes]
        notes = (
            r["warnings"]
            + [f"{n} measured on {m} of {r['frames']} frames" for n, m in measured.items() if m < 0.5 * r["frames"]]
            + ([f"duplicated frames {r['duplicated_frames'][:5]}"] if r["duplicated_frames"] else [])
            + ([f"{len(r['repeated_frames'])} repeated video frames dropped (pulldown)"] if r.get("repeated_frames") else [])
            + ([f"dropped before frames {r['dropped_before_frames'][:5]}"] if r["dropped_before_frames"] else [])
        )
        table.add_row(Path(result.film).name, str(r["frames"]), *cells, f"{fb:.2f} px", f"{corr:.2f} deg", "; ".join(notes))
    console.print(table)
    for r in results:
        if r.out:
            click.echo(f"{Path(r.film).name}: {r.out}" + (" (partial)" if r.error else ""))


def _chute_names(results: list) -> list[str]:
    for r in results:
        if not r.error:
            return list(r.summary["chutes"])
    return []


def _print_marks(film: str, marks: dict) -> None:
    """What the hand marks did: one line, then one per mark far from where the tracker had the vent."""
    console.print(f"{film}: corrected by hand: {marks['note']}")
    for r in marks["reports"]:
        if not r["far"]:
            continue
        m = r["mark"]
        where = (
            "the tracker had not measured the vent"
            if r["distance_px"] is None or r["distance_px"] != r["distance_px"]
            else f"{r['distance_px']:.1f} px ({r['sigmas']:.0f} sigma) from the tracker's vent"
        )
        changed = (
            f"frames {r['changed_frames'][0]}..{r['changed_frames'][1]} changed ({r['changed_count']})" if r["changed_frames"] else "no frame changed"
        )
        console.print(f"  mark {m['chute']} frame {m['frame']} ({m['u_px']:.1f}, {m['v_px']:.1f}): {where}; {changed}")

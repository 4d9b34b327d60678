"""``drogue run``: films to their diagnosed reports in one command, each stage reused while its inputs are unchanged."""

from __future__ import annotations

import sys
from pathlib import Path

import click

from drogue.cli.common import HELP_OPTIONS, Command, cli, film_input_options, print_json, progress_bar

_STAGES_HELP = """Each film gets its folder OUT/<film stem> with a manifest (run.json) of what every stage was given and
wrote; run again, only the stages whose inputs changed run (--force STAGE runs one anyway):

\b
  track     both vents on every frame, pitch and yaw on BET   (--calib --vehicle --sync --sync-pair --film-start --fps
            --canopy)
  identify  the scenario's uncertain numbers and the start fitted to the record by output error
            (--scenario --model --free --trajectory)
  simulate  the scenario as given, its start matched on the film, and as identified (--scenario --model)
  diagnose  what the identified model, flown from its identified start, still leaves and which effect causes it
            (--model --trajectory --effects --jobs)
  report    all of it in one report, HTML and PDF (--manual --reference)
  layout    a Foxglove layout (foxglove_layout.json) of the tracked run and its diagnosis
  video     with --video: the film with the tracks drawn
"""


@cli.command("run", cls=Command, context_settings=HELP_OPTIONS, epilog=_STAGES_HELP)
@click.argument("films", nargs=-1, required=True)
@film_input_options
@click.option("--scenario", default="pa1", show_default=True, help="The scenario the flight is compared with (a file, or a shipped name).")
@click.option(
    "--model",
    type=click.Choice(["legacy", "equivalent", "cg_aligned", "two_body"]),
    default="legacy",
    show_default=True,
    help="The drogue model flown.",
)
@click.option(
    "--fps", type=click.FloatRange(min=0, min_open=True), default=None, help="The camera's frame rate, frames/s [default: the camera file's]."
)
@click.option("--canopy", is_flag=True, help="Also measure each canopy's rim beside its vent, every frame (its range and size).")
@click.option(
    "--trajectory",
    "trajectory_path",
    type=click.Path(path_type=Path),
    default=None,
    help="A best-estimated trajectory (CSV: time_s or bet, altitude_m, velocity_east/north/up_m_s): pins the start in "
    "identification and the wind in the diagnosis.",
)
@click.option("--manual", type=click.Path(path_type=Path), default=None, help="Manual clicks for the report (run file or interchange CSV).")
@click.option(
    "--reference",
    "references",
    multiple=True,
    type=click.Path(path_type=Path),
    help="Any other angle series for the report (a truth, a table); repeatable.",
)
@click.option(
    "--free",
    "free",
    multiple=True,
    metavar="KEY[,KEY...]",
    help="Scenario numbers identification fits with the start [default: the two inertias a drogue record pins, the Cm_q factor, both CdS].",
)
@click.option("--effects", "effect_names", default=None, help="Only these candidate effects in the diagnosis, comma-separated [default: all].")
@click.option("--video", is_flag=True, help="Also write the film with the tracks drawn (<film>.annotated.mp4).")
@click.option("--force", "force", multiple=True, metavar="STAGE", help="Run this stage again even where its inputs are unchanged (repeatable).")
@click.option(
    "--out", "out_dir", type=click.Path(path_type=Path), default=Path("out"), show_default=True, help="The folder the films' folders go in."
)
@click.option("--jobs", type=click.IntRange(min=1), default=2, show_default=True, help="Processes for the diagnosis's dynamics candidates.")
@click.option(
    "--parallel",
    type=click.IntRange(min=1),
    default=1,
    show_default=True,
    help="Films run side by side in local processes (each diagnosis then in one).",
)
@click.option(
    "--scheduler",
    default=None,
    metavar="ADDRESS",
    help="Run the films on the Dask cluster whose scheduler is here (tcp://host:8786); every worker must reach the films "
    "and --out by the same paths.",
)
@click.option("--json", "as_json", is_flag=True, help="Print each film's stages and headline as JSON (no progress lines).")
def run_command(
    films: tuple[str, ...],
    scenario: str,
    model: str,
    calib_file: Path | None,
    vehicle_file: Path | None,
    sync_texts: tuple[str, ...],
    pair_texts: tuple[str, ...],
    film_start: str,
    fps: float | None,
    canopy: bool,
    trajectory_path: Path | None,
    manual: Path | None,
    references: tuple[Path, ...],
    free: tuple[str, ...],
    effect_names: str | None,
    video: bool,
    force: tuple[str, ...],
    out_dir: Path,
    jobs: int,
    parallel: int,
    scheduler: str | None,
    as_json: bool,
) -> None:
    """From FILMS to their diagnosed reports: track, identify, simulate, diagnose, report (docs/run.md)."""
    from drogue.run import DEFAULT_FREE, RunRequest, run_films

    request = RunRequest(
        films=films,
        out=out_dir,
        scenario=scenario,
        model=model,
        calib=calib_file,
        vehicle=vehicle_file,
        sync=sync_texts,
        sync_pairs=pair_texts,
        film_start=film_start,
        fps=fps,
        canopy=canopy,
        trajectory=trajectory_path,
        manual=manual,
        references=references,
        free=free or DEFAULT_FREE,
        effects=tuple(n.strip() for n in effect_names.split(",") if n.strip()) if effect_names else None,
        video=video,
        force=force,
        jobs=jobs,
        parallel=parallel,
        scheduler=scheduler,
    )
    with _Progress(quiet=as_json) as progress:
        results = run_films(request, progress.on_stage, progress.on_progress)
    _print_results(results, out_dir, as_json)
    failed = [r for r in results if r.error]
    for r in failed:
        click.echo(f"Error: {r.film}: {r.error}", err=True)
    if failed:
        sys.exit(1)


class _Progress:
    """A line as each stage starts and ends (or is reused), and on a terminal a bar with its ETA over the tracking's
    frames and the diagnosis's sets (in a log, the lines say enough); nothing when ``quiet``."""

    def __init__(self, quiet: bool):
        self.quiet = quiet
        self.bar = progress_bar(quiet)
        self.console = self.bar.console
        self.rows: dict[str, int] = {}  # a bar a film and a kind of work

    def __enter__(self) -> _Progress:
        self.bar.start()
        return self

    def __exit__(self, *exc) -> None:
        self.bar.stop()

    def on_stage(self, film: str, stage: str, what: str, seconds: float) -> None:
        if self.quiet:
            return
        name = Path(film).stem
        text = {"running": f"{stage} ...", "reused": f"{stage} reused (its inputs are unchanged)"}.get(what, f"{stage} done in {seconds:.1f} s")
        self.console.print(f"{name}: {text}", highlight=False)

    def on_progress(self, film: str, what: str, done: int, total: int) -> None:
        key = f"{film}/{what}"
        if key not in self.rows:
            label = {"frames": "tracking frames", "sets": "diagnosing: sets fitted"}.get(what, what)
            self.rows[key] = self.bar.add_task(f"{Path(film).stem}: {label}", total=total or None)
        self.bar.update(self.rows[key], completed=done, total=total or None)


def _print_results(results: list, out_dir: Path, as_json: bool) -> None:
    """Each film's folder with its headline and report (or all as JSON), and the campaign's table where there is one."""
    if as_json:
        print_json([r.as_dict() for r in results])
        return
    for r in results:
        if not r.error:
            click.echo(f"{r.folder}: {r.headline} (report: {r.folder / 'report' / 'report.html'})")
    if len(results) > 1 and (out_dir / "index.html").is_file():
        click.echo(f"the films in one table: {out_dir / 'index.html'} ({out_dir / 'campaign.csv'})")

"""``drogue simulate``: one run or a Monte Carlo of a scenario under drogues."""

from __future__ import annotations

import contextlib
from pathlib import Path

import click

from drogue.cli.common import cli, console, print_json


@cli.command("simulate")
@click.argument("scenario", default="pa1")
@click.option(
    "--model", type=click.Choice(["legacy", "equivalent", "cg_aligned", "two_body"]), default="legacy", show_default=True, help="Drogue model."
)
@click.option("--out", "out", type=click.Path(path_type=Path), default=Path("out/sim.mcap"), show_default=True, help="Run file to write.")
@click.option("--set", "overrides", multiple=True, help="Change a scenario key: KEY=VALUE (dotted, e.g. chutes.0.cds_m2=18.5).")
@click.option("--csv", "as_csv", is_flag=True, help="Also write the angles and states (or bands and summaries) as CSV beside --out.")
@click.option("--monte-carlo", "runs", type=int, default=0, help="Fly N dispersed runs.")
@click.option(
    "--disperse",
    "disperse_file",
    type=click.Path(path_type=Path),
    default=None,
    help="Dispersion file (drogue.dispersions/1) [default: the scenario's dispersions_file].",
)
@click.option(
    "--match",
    "match_file",
    type=click.Path(path_type=Path),
    default=None,
    help="Start where this run (a tracked run file or an angle CSV) starts: the initial drogue angles and rates are fitted to its first part.",
)
@click.option("--match-window-s", type=float, default=0.5, show_default=True, help="Length of the run's first part that --match fits, s.")
@click.option(
    "--scheduler",
    default=None,
    metavar="ADDRESS",
    help="Fly the Monte Carlo's batches on the Dask cluster whose scheduler is here (tcp://host:8786).",
)
@click.option(
    "--jobs",
    type=int,
    default=1,
    show_default=True,
    help="Local processes for the Monte Carlo's batches (1 is fastest on one machine: BENCHMARKS.md).",
)
@click.option(
    "--calib",
    "calib_file",
    type=click.Path(path_type=Path),
    default=None,
    help="Camera calibration whose mounting places the camera for the canopies' ranges (/sim/canopy) [default: the --match run's, else PA-1's].",
)
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def simulate_command(
    scenario: str,
    model: str,
    out: Path,
    overrides: tuple[str, ...],
    as_csv: bool,
    runs: int,
    disperse_file: Path | None,
    match_file: Path | None,
    match_window_s: float,
    scheduler: str | None,
    jobs: int,
    calib_file: Path | None,
    as_json: bool,
) -> None:
    """Fly a SCENARIO (a file, or a shipped one: pa1) under drogues and write its run file."""
    from drogue.simulate.flights import SimulateRequest, fly_planned, plan_flight

    request = SimulateRequest(scenario, out, model, overrides, as_csv, runs, disperse_file, match_file, match_window_s, scheduler, jobs, calib_file)
    plan = plan_flight(request)  # every input read before any output is touched
    with _monte_carlo_bar(runs, scheduler, quiet=as_json or not runs) as on_done:
        flown = fly_planned(plan, on_done)
    if as_json:
        print_json(flown.summary)
        return
    _print_summary(flown.summary, flown.scenario, model, flown.match)


def _print_summary(summary: dict, sc, model: str, match) -> None:
    from drogue.timebase import format_clock

    if match is not None:
        before, after = match.scenario, match.matched
        console.print(
            f"start matched to {match.source}: BET {format_clock(match.bet_start_s)}, {match.samples} samples in the first "
            f"{match.window_s:g} s; drogue pitch {before['drogue_pitch_deg']:.2f} -> {after['drogue_pitch_deg']:.2f} deg, "
            f"yaw {before['drogue_yaw_deg']:.2f} -> {after['drogue_yaw_deg']:.2f} deg, body rates q "
            f"{before['body_rates_deg_s'][1]:.1f} -> {after['body_rates_deg_s'][1]:.1f}, r {before['body_rates_deg_s'][2]:.1f} -> "
            f"{after['body_rates_deg_s'][2]:.1f} deg/s; residual RMS pitch {match.residual_rms_deg['pitch']:.3f}, "
            f"yaw {match.residual_rms_deg['yaw']:.3f} deg"
        )
    if "runs" in summary:
        figures = (
            f"; median period {summary['period_s_median']:.3f} s, damping ratio {summary['damping_ratio_median']:.4f}"
            if summary["period_s_median"] is not None
            else ""
        )
        console.print(
            f"{sc.name} / {model}: {summary['runs']} runs in {summary['seconds']} s on {summary['flown_on']}, {summary['diverged']} diverged{figures}"
        )
    else:
        console.print(
            f"{sc.name} / {model}: BET {format_clock(summary['bet_start'])}..{format_clock(summary['bet_end'])}, "
            f"{summary['samples']} samples in {summary['seconds']} s; effective pitch {summary['pitch_deg_range'][0]:.1f}.."
            f"{summary['pitch_deg_range'][1]:.1f} deg, yaw {summary['yaw_deg_range'][0]:.1f}..{summary['yaw_deg_range'][1]:.1f} deg, "
            f"period {summary['period_s']:.3f} s, damping ratio {summary['damping_ratio']:.4f}"
        )
    for f in summary["files"]:
        console.print(f"wrote {f}")


@contextlib.contextmanager
def _monte_carlo_bar(runs: int, scheduler: str | None, quiet: bool):
    """One bar over a Monte Carlo's runs with each batch's status: yields the ``on_done`` to give its batches."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn("Monte Carlo runs"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[last]}"),
        console=Console(stderr=True),
        disable=quiet,
    ) as bar:
        task = bar.add_task("runs", total=runs, last=f"on {scheduler}" if scheduler else "")

        def done(runs_done: int, total: int, outcome) -> None:
            status = f"failed: {outcome.error}" if outcome.error else f"done on {outcome.worker}"
            bar.update(task, completed=runs_done, last=f"{outcome.key} {status}")

        yield done


@cli.command("identify")
@click.option(
    "--measured",
    "measured_path",
    required=True,
    type=click.Path(path_type=Path),
    help="The record: a run file (track, simulate) or an angle table (interchange CSV; a table every 0.1 s will do).",
)
@click.option("--scenario", default="pa1", show_default=True, help="Scenario to fit (a file, or a shipped one).")
@click.option(
    "--model", type=click.Choice(["legacy", "equivalent", "cg_aligned", "two_body"]), default="legacy", show_default=True, help="Drogue model flown."
)
@click.option(
    "--free",
    "free",
    multiple=True,
    required=True,
    metavar="KEY[,KEY...]",
    help="Scenario parameters to fit with the start (dotted keys, as --set takes them: capsule.inertia_kg_m2.1, aero.cmq_factor, chutes.0.cds_m2).",
)
@click.option("--set", "overrides", multiple=True, help="Change a scenario key before fitting: KEY=VALUE.")
@click.option(
    "--trajectory",
    "trajectory_path",
    type=click.Path(path_type=Path),
    default=None,
    help="A best-estimated trajectory (CSV: time_s or bet, altitude_m, velocity_east/north/up_m_s): the start's altitude and "
    "velocity are taken from it.",
)
@click.option(
    "--out",
    "out",
    type=click.Path(path_type=Path),
    default=None,
    help="Write the fitted scenario here (a scenario file simulate, compare, report and diagnose take).",
)
@click.option(
    "--report",
    "report_dir",
    type=click.Path(path_type=Path),
    default=None,
    help="Write the report of the measured run (a tracked run file) with the identification's section into this folder.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the identification as JSON.")
def identify_command(
    measured_path: Path,
    scenario: str,
    model: str,
    free: tuple[str, ...],
    overrides: tuple[str, ...],
    trajectory_path: Path | None,
    out: Path | None,
    report_dir: Path | None,
    as_json: bool,
) -> None:
    """Fit the start and named scenario parameters to a whole record by output error (docs/identify.md)."""
    import time

    from drogue.identify.files import IdentifyRequest, identify_files
    from drogue.scenario import write_scenario

    request = IdentifyRequest(measured_path, scenario, free, model, overrides, trajectory_path, for_report=report_dir is not None)
    started = time.perf_counter()
    identified = identify_files(request)
    elapsed = time.perf_counter() - started
    sc, fitted, result = identified.scenario, identified.fitted, identified.identification
    written: dict[str, list[str]] = {}
    if report_dir is not None:
        from drogue.report import build_report, write_report

        written = write_report(build_report(measured_path, identification=result), report_dir)
    if out is not None:
        write_scenario(
            out,
            fitted,
            header=f"drogue identify: {sc.name} ({model} model) fitted to {measured_path} by output error; the fitted numbers' sources say so.",
        )
    if as_json:
        print_json(result.as_dict() | {"seconds": round(elapsed, 2), "scenario_file": str(out) if out else None, "report": written or None})
        return
    from rich.table import Table

    table = Table(title=f"{sc.name} / {model} fitted to {result.source}: {result.samples} samples, {elapsed:.1f} s")
    for column in ("number", "before", "fitted", "sigma", "bounds"):
        table.add_column(column, justify="left" if column in ("number", "bounds") else "right")
    for n in result.numbers:
        bounds = "" if n.key.startswith("initial.") else f"[{n.low:.4g}, {n.high:.4g}]" + (" at bound" if n.at_bound else "")
        table.add_row(n.key, f"{n.before:.5g}", f"{n.value:.5g}", f"{n.sigma:.2g}", bounds)
    console.print(table)
    r, w = result.residual_rms_deg, result.withheld_rms_deg
    console.print(
        f"residual RMS: pitch {r['before']['pitch']:.3f} -> {r['pitch']:.3f} deg, yaw {r['before']['yaw']:.3f} -> {r['yaw']:.3f} deg; "
        f"withheld: fitted on the first half, the second {w['second_half']:.3f} deg "
        f"(the whole fit there {w['second_half_in_sample']:.3f}), "
        f"on the second, the first {w['first_half']:.3f} deg ({w['first_half_in_sample']:.3f})"
    )
    for warning in result.warnings:
        if out is not None:  # the command to run next names the scenario just written
            warning = warning.replace("--scenario FITTED.yaml` (the scenario identify --out wrote)", f"--scenario {out}`")
        console.print(f"[yellow]warning:[/yellow] {warning}")
    if out is not None:
        console.print(f"wrote {out}")
    if written:
        console.print(f"wrote {written['html'][0]}, {written['pdf'][0]}")

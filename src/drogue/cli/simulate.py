"""``drogue simulate``: one run or a Monte Carlo of a scenario under drogues."""

from __future__ import annotations

from pathlib import Path

import click

from drogue.cli.common import DrogueError, cli, console, print_json, run_attachments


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
    import time

    from drogue.runfile import provenance
    from drogue.scenario import default_dispersions_path, load_scenario, read_dispersions, resolve_scenario_path

    path = resolve_scenario_path(scenario)
    sc = load_scenario(path, list(overrides))
    if runs < 0 or (disperse_file is not None and runs <= 0):
        raise DrogueError("--monte-carlo N: the number of runs, N > 0 (--disperse FILE says what to disperse)")
    if runs and disperse_file is None:
        disperse_file = default_dispersions_path(sc)
        if disperse_file is None:
            raise DrogueError(f"{path}: names no dispersions_file: give --disperse FILE with --monte-carlo")
    dispersions, seed = read_dispersions(disperse_file) if runs else ([], 0)  # every input read before any output is touched
    measured = None
    if match_file is not None:
        from drogue.runfile import read_angle_series

        measured = read_angle_series(match_file)
    camera = _camera(calib_file, match_file)
    record = provenance(inputs=[path] + ([disperse_file] if disperse_file else []) + ([match_file] if match_file else []))
    started = time.perf_counter()
    match = None
    if measured is not None:
        from drogue.simulate.match import match_start

        sc, match = match_start(sc, measured, model, match_window_s)
    extra = {"match": match.as_dict()} if match else None
    if runs:
        summary = _flown_monte_carlo(sc, model, out, dispersions, runs, seed, record, extra, scheduler, jobs, as_csv, as_json, started)
    else:
        summary = _flown_once(sc, model, out, record, extra, as_csv, started, camera)
    if match is not None:
        summary["match"] = match.as_dict()
    if as_json:
        print_json(summary)
        return
    _print_summary(summary, sc, model, match)


def _flown_monte_carlo(
    sc,
    model: str,
    out: Path,
    dispersions,
    runs: int,
    seed: int,
    record: dict,
    extra,
    scheduler,
    jobs: int,
    as_csv: bool,
    as_json: bool,
    started: float,
) -> dict:
    """The dispersed runs flown and written (with the bands' and the summary's CSVs on --csv): the summary."""
    import time

    from drogue import simulate as sim
    from drogue.atomic import write_atomic
    from drogue.scenario import disperse

    mc = _monte_carlo(disperse(sc, dispersions, runs, seed), model, scheduler, jobs, as_json)
    bands = sim.write_monte_carlo_run(out, mc, sc, record, extra_metadata=extra)
    elapsed = time.perf_counter() - started
    written = [str(out)]
    if as_csv:
        for table, suffix in ((bands, "bands"), (mc.summary, "summary")):
            target = out.with_name(f"{out.stem}_{suffix}.csv")
            write_atomic(target, table.to_csv(index=False, float_format="%.6f"))
            written.append(str(target))
    ok = mc.summary[~mc.summary.diverged]
    return {
        "scenario": sc.name,
        "model": model,
        "runs": runs,
        "diverged": len(mc.diverged),
        "seconds": round(elapsed, 3),
        "flown_on": scheduler or ("this process" if jobs <= 1 else f"{jobs} local processes"),
        "files": written,
        "period_s_median": float(ok.period_s.median()) if len(ok) else None,
        "damping_ratio_median": float(ok.damping_ratio.median()) if len(ok) else None,
        "pitch_deg_range": [float(ok.pitch_min_deg.min()), float(ok.pitch_max_deg.max())] if len(ok) else None,
        "yaw_deg_range": [float(ok.yaw_min_deg.min()), float(ok.yaw_max_deg.max())] if len(ok) else None,
    }


def _camera(calib_file: Path | None, match_file: Path | None):
    """The camera that places the canopies' ranges: ``--calib``, the ``--match`` run's attached calibration, PA-1's."""
    from drogue.calibration import load_camera

    if calib_file is None and match_file is not None:
        attached, _ = run_attachments(match_file)
        if attached is not None:
            return attached
    return load_camera(calib_file)


def _flown_once(sc, model: str, out: Path, record: dict, extra, as_csv: bool, started: float, camera=None) -> dict:
    """One run flown and written (with the angles' and the state's CSVs on --csv): the summary."""
    import time

    from drogue import simulate as sim
    from drogue.atomic import write_atomic

    result = sim.simulate(sc, model)
    sim.write_sim_run(out, result, sc, record, extra_metadata=extra, camera=camera)
    elapsed = time.perf_counter() - started
    written = [str(out)]
    if as_csv:
        tables = ((result.series().table(), "angles"), (sim.state_table(result), "state"), (sim.canopy_table(result, sc, camera), "canopy"))
        for table, suffix in tables:
            target = out.with_name(f"{out.stem}_{suffix}.csv")
            write_atomic(target, table.to_csv(index=False, float_format="%.6f"))
            written.append(str(target))
    period, damping = sim.oscillation_period_and_damping(result.time_s, result.effective_pitch_deg)
    return {
        "scenario": sc.name,
        "model": model,
        "seconds": round(elapsed, 3),
        "files": written,
        "bet_start": result.bet_s[0],
        "bet_end": result.bet_s[-1],
        "samples": int(result.bet_s.size),
        "pitch_deg_range": [float(result.effective_pitch_deg.min()), float(result.effective_pitch_deg.max())],
        "yaw_deg_range": [float(result.effective_yaw_deg.min()), float(result.effective_yaw_deg.max())],
        "total_aoa_max_deg": float(result.total_aoa_deg.max()),
        "period_s": period,
        "damping_ratio": damping,
    }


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


def _monte_carlo(scenarios: list, model: str, scheduler: str | None, jobs: int, quiet: bool):
    """The Monte Carlo in batches, with one bar over its runs and each batch's status."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from drogue.simulate import MONTE_CARLO_FIELDS, monte_carlo_batches

    with Progress(
        TextColumn("Monte Carlo runs"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[last]}"),
        console=Console(stderr=True),
        disable=quiet,
    ) as bar:
        task = bar.add_task("runs", total=len(scenarios), last=f"on {scheduler}" if scheduler else "")

        def done(runs_done: int, total: int, outcome) -> None:
            status = f"failed: {outcome.error}" if outcome.error else f"done on {outcome.worker}"
            bar.update(task, completed=runs_done, last=f"{outcome.key} {status}")

        return monte_carlo_batches(scenarios, model, scheduler=scheduler, jobs=jobs, on_done=done, fields=MONTE_CARLO_FIELDS)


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

    from drogue.identify import identify
    from drogue.runfile import read_angle_series
    from drogue.scenario import load_scenario, resolve_scenario_path, write_scenario

    keys = [k.strip() for item in free for k in item.split(",") if k.strip()]
    path = resolve_scenario_path(scenario)
    sc = load_scenario(path, list(overrides))
    measured = read_angle_series(measured_path)  # every input read before any output is touched
    trajectory = None
    if trajectory_path is not None:
        from drogue.trajectory import read_trajectory

        trajectory = read_trajectory(trajectory_path)
    if report_dir is not None and measured.kind != "tracked":
        raise DrogueError(f"--report: {measured_path} is not a tracked run (the report is of `track`'s run file)")
    started = time.perf_counter()
    fitted, result = identify(sc, measured, keys, model, trajectory)
    elapsed = time.perf_counter() - started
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

"""``drogue compare`` and ``drogue report``: tracked, manual and simulated angles aligned and reported."""

from __future__ import annotations

from pathlib import Path

import click
from rich.table import Table

from drogue.cli.common import DrogueError, cli, console, print_json, progress_bar


def _number(value: float, digits: int) -> str:
    return "-" if value is None or value != value else f"{value:.{digits}f}"


def _comparison_tables(result: dict) -> list[Table]:
    """The comparison as rich tables: the alignment per axis, then each series' period and damping."""
    from drogue.report.tables import plus_minus
    from drogue.timebase import format_clock

    overlap = result["overlap"]
    m, r = result["measured"], result["reference"]
    title = (
        f"measured {m['source']} ({m['kind'] or 'series'}) against reference {r['source']} ({r['kind'] or 'series'}); "
        f"overlap BET {format_clock(overlap['t_start_s'])}..{format_clock(overlap['t_end_s'])}, {overlap['samples']} samples"
    )
    alignment = Table(
        "axis",
        "bias, deg",
        "lag, s",
        "amplitude ratio",
        "RMS before -> after, deg",
        "samples",
        "left out (not measured / outside / gap)",
        title=title,
    )
    rows = [("effective", result["axes"])] + [(name, c["axes"]) for name, c in result["chutes"].items()]
    for name, axes in rows:
        for axis, a in axes.items():
            left = a["left_out"]
            lag = plus_minus(a["lag_s"], a["lag_sigma_s"], 4) if a["lag_fitted"] else a["lag_note"]
            alignment.add_row(
                f"{name} {axis}",
                plus_minus(a["bias_deg"], a["bias_sigma_deg"], 3),
                lag,
                _number(a["amplitude_ratio"], 3),
                f"{a['rms_before_deg']:.3f} -> {a['rms_after_deg']:.3f}",
                str(a["samples"]),
                f"{left['not_measured']} / {left['outside_reference']} / {left['reference_gap']}",
            )
    figures = Table(
        "series",
        "axis",
        "period, s (fit / log. decrement)",
        "damping ratio (fit / log. decrement)",
        "extrema",
        title="period and damping in the overlap",
    )
    from drogue.signal import MIN_EXTREMA_REPORTED

    for side in ("measured", "reference"):
        for axis, o in result["series"][side].items():
            if o["extrema"] < MIN_EXTREMA_REPORTED:  # half a cycle bends both figures at will
                figures.add_row(side, axis, "not reported", "not reported", f"{o['extrema']} (fewer than {MIN_EXTREMA_REPORTED})")
                continue
            figures.add_row(
                side,
                axis,
                f"{_number(o['period_s'], 3)} / {_number(o['log_decrement_period_s'], 3)}",
                f"{_number(o['damping_ratio'], 4)} / {_number(o['log_decrement_damping_ratio'], 4)}",
                str(o["extrema"]),
            )
    return [alignment, figures]


def _canopy_table(canopy: dict) -> Table:
    table = Table("chute", "quantity", "mean / RMS difference", "change measured / reference", "oscillation measured / reference", "samples")
    table.title = "the canopies' own state (measured - reference; the oscillation: amplitude at frequency, a slow drift left out)"
    for name, quantities in canopy.items():
        for quantity, q in quantities.items():
            m, r = q["measured_oscillation"], q["reference_oscillation"]
            table.add_row(
                name,
                f"{quantity[: -len(q['unit']) - 1]}, {q['unit']}",
                f"{q['mean_difference']:+.3f} / {q['rms_difference']:.3f}",
                f"{q['measured_change']:+.3f} / {q['reference_change']:+.3f}",
                f"{m['amplitude']:.3f} at {m['frequency_hz']:.2f} Hz / {r['amplitude']:.3f} at {r['frequency_hz']:.2f} Hz",
                str(q["samples"]),
            )
    return table


@cli.command("compare")
@click.option(
    "--measured",
    "measured_path",
    required=True,
    type=click.Path(path_type=Path),
    help="Run file (track, simulate, Monte Carlo) or interchange CSV: the series that is measured(t).",
)
@click.option(
    "--reference",
    "reference_path",
    required=True,
    type=click.Path(path_type=Path),
    help="Run file or interchange CSV: the series that is reference(t - lag) + bias.",
)
@click.option("--max-lag-s", type=click.FloatRange(min=0, min_open=True), default=0.5, show_default=True, help="Search the lag within +-this, s.")
@click.option(
    "--out",
    "out",
    type=click.Path(path_type=Path),
    default=None,
    help="Also store the aligned series, the residuals and the result in this MCAP file.",
)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def compare_command(measured_path: Path, reference_path: Path, max_lag_s: float, out: Path | None, as_json: bool) -> None:
    """Align a measured angle series on a reference: measured(t) = reference(t - lag) + bias, per axis; where both hold
    the canopies' own state (track --canopy, a simulated run, a film's truth), their riser length, range and axis too."""
    from drogue.compare import compare, write_comparison
    from drogue.runfile import canopy_series_if_readable, provenance, read_angle_series

    measured, reference = read_angle_series(measured_path), read_angle_series(reference_path)
    unread: list[str] = []
    canopies = canopy_series_if_readable(measured_path, unread), canopy_series_if_readable(reference_path, unread)
    comparison = compare(measured, reference, max_lag_s=max_lag_s)
    result = comparison.as_dict()
    result["warnings"] += unread
    if None not in canopies:
        from drogue.compare import canopy_report, compare_canopies

        result |= canopy_report(compare_canopies(*canopies))
    if out is not None:
        write_comparison(out, comparison, provenance(inputs=[measured_path, reference_path]))
    if as_json:
        print_json(result)
        return
    for table in _comparison_tables(result):
        console.print(table)
    if "canopy" in result:
        console.print(_canopy_table(result["canopy"]))
        for line in result["canopy_findings"]:
            console.print(line)
    for warning in result["warnings"]:
        console.print(f"warning: {warning}")
    if out is not None:
        console.print(f"wrote {out}")


@cli.command("report")
@click.argument("run", type=click.Path(path_type=Path))
@click.option(
    "--sim", "sims", multiple=True, type=click.Path(path_type=Path), help="A simulated run or Monte Carlo (drogue simulate) to overlay; repeatable."
)
@click.option("--manual", type=click.Path(path_type=Path), default=None, help="Manual clicks: an angle series (run file or interchange CSV).")
@click.option(
    "--reference",
    "references",
    multiple=True,
    type=click.Path(path_type=Path),
    help="Any other angle series to overlay (a published table, another tracker): CSV or run file; repeatable.",
)
@click.option(
    "--diagnosis",
    "diagnosis_file",
    type=click.Path(path_type=Path),
    default=None,
    help="A stored diagnosis (drogue diagnose --out) for the report's diagnosis section.",
)
@click.option(
    "--max-lag-s", type=click.FloatRange(min=0, min_open=True), default=0.5, show_default=True, help="Search each alignment's lag within +-this, s."
)
@click.option("-o", "--out", "out_dir", required=True, type=click.Path(path_type=Path), help="Folder to write the report into.")
@click.option("--json", "as_json", is_flag=True, help="Print the files written and the alignments as JSON.")
def report_command(
    run: Path,
    sims: tuple[Path, ...],
    manual: Path | None,
    references: tuple[Path, ...],
    diagnosis_file: Path | None,
    max_lag_s: float,
    out_dir: Path,
    as_json: bool,
) -> None:
    """Write the test report of a tracked RUN: every source overlaid and aligned, as HTML, PDF, PNG, SVG and CSV."""
    import time

    from drogue.report import build_report, write_report
    from drogue.report.tables import plus_minus

    started = time.perf_counter()
    diagnosis = None
    if diagnosis_file is not None:
        from drogue.diagnose import read_diagnosis

        diagnosis = read_diagnosis(diagnosis_file)
    with console.status("building the report") if not as_json else _nothing():
        report = build_report(run, list(sims), manual, list(references), max_lag_s=max_lag_s, diagnosis=diagnosis)
        written = write_report(report, out_dir)
    elapsed = time.perf_counter() - started
    if as_json:
        alignments = {s.label: s.comparison.as_dict()["axes"] for s in report.sources if s.comparison is not None}
        print_json(
            {
                "status": report.status_line,
                "partial": report.partial,
                "seconds": round(elapsed, 2),
                "files": written,
                "alignments": alignments,
                "warnings": report.warnings,
            }
        )
        return
    console.print(report.status_line)
    for source in report.sources:
        if source.comparison is not None:
            shifts = "; ".join(
                f"{axis} {plus_minus(a.bias_deg, a.bias_sigma_deg, 2)} deg, "
                + (f"{plus_minus(a.lag_s, a.lag_sigma_s, 3)} s" if a.lag_fitted else a.lag_note)
                for axis, a in source.comparison.axes.items()
            )
            console.print(f"  {source.label}: {shifts}")
    for warning in report.warnings:
        console.print(f"warning: {warning}")
    console.print(
        f"wrote {written['html'][0]}, {written['pdf'][0]}, {len(written['figures'])} figure files, {len(written['tables'])} tables in {elapsed:.1f} s"
    )


def _nothing():
    import contextlib

    return contextlib.nullcontext()


def _diagnosis_tables(result: dict) -> list[Table]:
    from drogue.timebase import format_clock

    axes = Table("axis", "RMS, deg", "bias, deg", "lag, s", "amplitude ratio", "RMS after bias and lag, deg", title="the gap, per axis")
    for axis, a in result["axes"].items():
        axes.add_row(
            axis,
            f"{a['rms_deg']:.4f}",
            f"{a['bias_deg']:+.4f}",
            f"{a['lag_s']:+.4f}",
            _number(a["amplitude_ratio"], 3),
            f"{a['rms_after_alignment_deg']:.4f}",
        )
    effects = Table(
        "effect",
        "side",
        "parameters",
        "RMS after, deg (pitch / yaw)",
        "withheld before -> after, deg",
        "BIC delta",
        title="candidate effects, each alone, best on withheld data first",
    )
    for e in result["effects"]:
        params = ", ".join(f"{k} {v:.4g} ± {e['param_sigmas'][k]:.2g}" for k, v in e["params"].items())
        held_before = (e["heldout_rms_before_deg"]["pitch"] ** 2 + e["heldout_rms_before_deg"]["yaw"] ** 2) ** 0.5 / 2**0.5
        held_after = (e["heldout_rms_after_deg"]["pitch"] ** 2 + e["heldout_rms_after_deg"]["yaw"] ** 2) ** 0.5 / 2**0.5
        effects.add_row(
            e["name"],
            e["side"],
            params,
            f"{e['rms_after_deg']['pitch']:.4f} / {e['rms_after_deg']['yaw']:.4f}",
            f"{held_before:.4f} -> {held_after:.4f}",
            f"{e['bic_delta']:+.0f}",
        )
    windows = Table("axis", "from", "to", "RMS, deg", "above the record, deg", title="where in time the gap concentrates")
    for w in result["windows"]:
        windows.add_row(w["axis"], format_clock(w["t_start_s"]), format_clock(w["t_end_s"]), f"{w['rms_deg']:.4f}", f"{w['excess_deg']:.4f}")
    tables = [axes, effects, windows]
    if len(result["alternatives"]) > 1:
        alternatives = Table("rank", "effects", "withheld, deg", "told apart by", title="sets the record cannot tell apart (the first selected)")
        for k, a in enumerate(result["alternatives"]):
            longer = [f"a record of {a['record_s_to_tell_apart']:.1f} s"] if a["record_s_to_tell_apart"] else []
            alternatives.add_row(str(k + 1), " + ".join(a["effects"]), f"{a['heldout_rms_deg']:.4f}", "; ".join(longer + a["would_tell_apart"]))
        tables.append(alternatives)
    return tables


@cli.command("diagnose")
@click.option(
    "--measured", "measured_path", type=click.Path(path_type=Path), default=None, help="Run file or interchange CSV: the measurement (a tracked run)."
)
@click.option(
    "--reference",
    "reference_path",
    type=click.Path(path_type=Path),
    default=None,
    help="Run file or interchange CSV: the simulation (or any series) it is compared with [default: the --scenario "
    "flown from the start matched to the measurement].",
)
@click.option("--scenario", default=None, help="A scenario (file or shipped name) to re-simulate for the dynamics effects.")
@click.option(
    "--model",
    type=click.Choice(["legacy", "equivalent", "cg_aligned", "two_body"]),
    default="legacy",
    show_default=True,
    help="The drogue model the scenario is flown with.",
)
@click.option(
    "--calib",
    "calib_file",
    type=click.Path(path_type=Path),
    default=None,
    help="The calibration the measurement was made with [default: the one attached to a tracked run].",
)
@click.option(
    "--vehicle",
    "vehicle_file",
    type=click.Path(path_type=Path),
    default=None,
    help="The vehicle file [default: the one attached to a tracked run, else PA-1].",
)
@click.option(
    "--trajectory",
    "trajectory_path",
    type=click.Path(path_type=Path),
    default=None,
    help="A best-estimated trajectory (CSV: time_s or bet, altitude_m, velocity_east/north/up_m_s): with --scenario, the "
    "start's altitude and ground velocity come from it and its velocity is fitted beside the angles (it pins a wind).",
)
@click.option("--effects", "effect_names", default=None, help="Only these candidate effects, comma-separated [default: all].")
@click.option("--out", "out", type=click.Path(path_type=Path), default=None, help="Store the residuals, the corrections and the result as MCAP.")
@click.option(
    "--report",
    "report_dir",
    type=click.Path(path_type=Path),
    default=None,
    help="Write the report of the measured run with the diagnosis section into this folder.",
)
@click.option(
    "--keep-start",
    is_flag=True,
    help="With --scenario: fly it from its own start (one fitted to this record already: drogue identify's), not one matched on "
    "the record's first half second.",
)
@click.option("--jobs", type=int, default=2, show_default=True, help="Processes for the dynamics candidates (or the benchmark's cases).")
@click.option("--benchmark", is_flag=True, help="Instead: prove the diagnosis blind on drawn cases with hidden effects.")
@click.option("--cases", type=int, default=28, show_default=True, help="--benchmark: how many cases.")
@click.option("--seed", type=int, default=1, show_default=True, help="--benchmark: the cases' seed.")
@click.option("--film-cases", type=int, default=4, show_default=True, help="--benchmark: of them, how many go through a rendered film and `track`.")
@click.option("--two-effect-cases", "two", type=int, default=0, show_default=True, help="--benchmark: and this many cases with two hidden effects.")
@click.option("--three-effect-cases", "three", type=int, default=0, show_default=True, help="--benchmark: and this many with three.")
@click.option(
    "--record-s",
    type=click.FloatRange(min=1.0),
    default=3.5,
    show_default=True,
    help="--benchmark: each case's record, s (the paper's Appendix A span; 7 shows what a longer film buys).",
)
@click.option(
    "--scheduler", default=None, metavar="ADDRESS", help="--benchmark: run the cases on the Dask cluster whose scheduler is here (tcp://host:8786)."
)
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def diagnose_command(
    measured_path: Path | None,
    reference_path: Path | None,
    scenario: str | None,
    model: str,
    calib_file: Path | None,
    vehicle_file: Path | None,
    trajectory_path: Path | None,
    effect_names: str | None,
    out: Path | None,
    report_dir: Path | None,
    keep_start: bool,
    jobs: int,
    benchmark: bool,
    cases: int,
    seed: int,
    film_cases: int,
    two: int,
    three: int,
    record_s: float,
    scheduler: str | None,
    as_json: bool,
) -> None:
    """Where the gap between a measurement and its reference lies, which effect causes it, how far it shrinks (on withheld data)."""
    import time

    from drogue.diagnose import write_diagnosis
    from drogue.diagnose.files import DiagnoseRequest, diagnose_files
    from drogue.runfile import provenance

    if benchmark:
        _diagnose_benchmark(cases, seed, film_cases, jobs, scheduler, as_json, two, three, record_s)
        return
    if scheduler:
        raise DrogueError("--scheduler goes with --benchmark (one diagnosis runs its candidates in --jobs local processes)")
    if measured_path is None:
        raise DrogueError("give the measurement to diagnose: --measured FILE (or --benchmark)")
    candidates = tuple(n.strip() for n in effect_names.split(",") if n.strip()) if effect_names else None
    if keep_start and scenario is None:
        raise DrogueError("--keep-start goes with --scenario (the start of the scenario flown)")
    request = DiagnoseRequest(
        measured_path, reference_path, scenario, model, calib_file, vehicle_file, trajectory_path, candidates, jobs, keep_start=keep_start
    )
    started = time.perf_counter()
    with progress_bar(as_json) as bar:
        task = bar.add_task("diagnosing: sets fitted", total=None)
        diagnosed = diagnose_files(request, lambda done, total: bar.update(task, completed=done, total=total))
    result = diagnosed.diagnosis.as_dict() | {"seconds": round(time.perf_counter() - started, 2)}
    result["warnings"] += diagnosed.warnings
    if out is not None:
        write_diagnosis(out, diagnosed.diagnosis, provenance(inputs=diagnosed.inputs))
    written = {}
    if report_dir is not None:
        from drogue.report import build_report, write_report

        report = build_report(measured_path, sims=[reference_path] if reference_path else [], diagnosis=diagnosed.diagnosis)
        written = write_report(report, report_dir)
    if as_json:
        print_json(result | ({"report": written} if written else {}))
        return
    _print_diagnosis(result)
    if out is not None:
        console.print(f"wrote {out}")
    if written:
        console.print(f"wrote {written['html'][0]}, {written['pdf'][0]}")


def _print_diagnosis(result: dict) -> None:
    """The verdict, the tables, then every finding, what was not tried, what was left out and every warning, a line each."""
    console.print(f"[bold]{result['verdict']}[/bold]")
    for table in _diagnosis_tables(result):
        console.print(table)
    for line in result["evidence"]:
        console.print(f"evidence: {line}")
    for line in result["canopy_findings"]:
        console.print(f"canopy: {line}")
    for item in result["not_tried"]:
        console.print(f"not tried: {item['name']}: {item['reason']}")
    for item in result["unseen"]:
        console.print(f"unseen: {item['name']}: {item['reason']}")
    for line in result["left_out"]:
        console.print(f"left out: {line}")
    for warning in result["warnings"]:
        console.print(f"warning: {warning}")


def _diagnose_benchmark(
    cases: int, seed: int, film_cases: int, jobs: int, scheduler: str | None, as_json: bool, two: int = 0, three: int = 0, record_s: float = 3.5
) -> None:
    """``drogue diagnose --benchmark``: the cases with their progress, then the score."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from drogue.campaign.blind_diagnosis import run_benchmark

    with Progress(
        TextColumn("diagnosing blind cases"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TextColumn("{task.fields[last]}"),
        console=Console(stderr=True),
        disable=as_json,
    ) as bar:
        task = bar.add_task("cases", total=cases + two + three, last="")

        def progress(done: int, total: int, case, where: str) -> None:
            hidden = "+".join(case.hidden) or "none"
            on = "" if where in ("local", "cluster") else f" (on {where})"
            bar.update(task, completed=done, last=f"case {case.index}: {hidden} -> {'+'.join(case.selected) or 'none'}{on}")

        done, result = run_benchmark(
            cases, seed, film_cases, jobs=jobs, progress=progress, scheduler=scheduler, two=two, three=three, record_s=record_s
        )
    result["case_list"] = [c.as_dict() for c in done]
    if as_json:
        print_json(result)
        return
    title = f"diagnosis benchmark: {result['cases']} cases (seed {seed}, {record_s:g} s records), {result['film_cases']} through a film"
    table = Table("figure", "value", title=title)
    for key in (
        "identification_accuracy",
        "false_selection_rate",
        "false_selection_rate_with_systematic",
        "two_effects_all_found",
        "three_effects_all_found",
        "no_spurious_effect",
        "no_spurious_effect_several",
        "params_within_15_percent",
        "param_relative_error_median",
        "params_within_15_percent_several",
        "wind_with_trajectory_within_15_percent",
        "shrink_median",
    ):
        table.add_row(key, _number(result[key], 3) if result[key] is not None else "-")
    for key, value in result["seconds_per_diagnosis"].items():
        table.add_row(
            f"seconds per diagnosis, {key.replace('_', '-')}", "-" if value is None else f"median {value['median']:.1f}, max {value['max']:.1f}"
        )
    console.print(table)
    per = Table("hidden effect", "cases", "first choice right", "params within 15 %", title="per effect")
    for name, row in result["per_effect"].items():
        per.add_row(
            name,
            str(row["cases"]),
            str(row["first_choice_right"]),
            _number(row["params_within_15_percent"], 2) if row["params_within_15_percent"] is not None else "-",
        )
    console.print(per)
    for r in result["params_not_identifiable"]:
        console.print(
            f"case {r['case']}: {r['effect']} {r['param']} not identifiable: {r['fitted']:.4g} ± {r['sigma']:.2g} "
            f"(true {r['true']:.4g}){' with a trajectory' if r['trajectory'] else ''}"
        )
    for error in result["errors"]:
        console.print(f"case {error['case']} failed: {error['error']}")

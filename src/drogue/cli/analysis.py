"""``drogue compare`` and ``drogue report``: tracked, manual and simulated angles aligned and reported."""

from __future__ import annotations

from pathlib import Path

import click
from rich.table import Table

from drogue.cli.common import cli, console, print_json


def _number(value: float, digits: int) -> str:
    return "-" if value is None or value != value else f"{value:.{digits}f}"


def _comparison_tables(result: dict) -> list[Table]:
    """The comparison as rich tables: the alignment per axis, then each series' period and damping."""
    from drogue.timebase import format_clock

    overlap = result["overlap"]
    m, r = result["measured"], result["reference"]
    title = (f"measured {m['source']} ({m['kind'] or 'series'}) against reference {r['source']} ({r['kind'] or 'series'}); "
             f"overlap BET {format_clock(overlap['t_start_s'])}..{format_clock(overlap['t_end_s'])}, {overlap['samples']} samples")  # fmt: skip
    alignment = Table("axis", "bias, deg", "lag, s", "amplitude ratio", "RMS before -> after, deg", "samples",
                      "left out (not measured / outside / gap)", title=title)  # fmt: skip
    rows = [("effective", result["axes"])] + [(name, c["axes"]) for name, c in result["chutes"].items()]
    for name, axes in rows:
        for axis, a in axes.items():
            left = a["left_out"]
            alignment.add_row(f"{name} {axis}", f"{a['bias_deg']:+.3f} ± {a['bias_sigma_deg']:.3f}",
                              f"{a['lag_s']:+.4f} ± {a['lag_sigma_s']:.4f}", _number(a["amplitude_ratio"], 3),
                              f"{a['rms_before_deg']:.3f} -> {a['rms_after_deg']:.3f}", str(a["samples"]),
                              f"{left['not_measured']} / {left['outside_reference']} / {left['reference_gap']}")  # fmt: skip
    figures = Table("series", "axis", "period, s (fit / log. decrement)", "damping ratio (fit / log. decrement)", "extrema",
                    title="period and damping in the overlap")  # fmt: skip
    for side in ("measured", "reference"):
        for axis, o in result["series"][side].items():
            figures.add_row(side, axis, f"{_number(o['period_s'], 3)} / {_number(o['log_decrement_period_s'], 3)}",
                            f"{_number(o['damping_ratio'], 4)} / {_number(o['log_decrement_damping_ratio'], 4)}", str(o["extrema"]))  # fmt: skip
    return [alignment, figures]


@cli.command("compare")
@click.option("--measured", "measured_path", required=True, type=click.Path(path_type=Path),
              help="Run file (track, simulate, Monte Carlo) or interchange CSV: the series that is measured(t).")  # fmt: skip
@click.option("--reference", "reference_path", required=True, type=click.Path(path_type=Path),
              help="Run file or interchange CSV: the series that is reference(t - lag) + bias.")  # fmt: skip
@click.option("--max-lag-s", type=click.FloatRange(min=0, min_open=True), default=0.5, show_default=True,
              help="Search the lag within +-this, s.")  # fmt: skip
@click.option("--out", "out", type=click.Path(path_type=Path), default=None,
              help="Also store the aligned series, the residuals and the result in this MCAP file.")  # fmt: skip
@click.option("--json", "as_json", is_flag=True, help="Print the result as JSON.")
def compare_command(measured_path: Path, reference_path: Path, max_lag_s: float, out: Path | None, as_json: bool) -> None:
    """Align a measured angle series on a reference: measured(t) = reference(t - lag) + bias, per axis."""
    from drogue.analysis.compare import compare, write_comparison
    from drogue.runfile import provenance, read_angle_series

    measured, reference = read_angle_series(measured_path), read_angle_series(reference_path)
    comparison = compare(measured, reference, max_lag_s=max_lag_s)
    result = comparison.as_dict()
    if out is not None:
        write_comparison(out, comparison, provenance(inputs=[measured_path, reference_path]))
    if as_json:
        print_json(result)
        return
    for table in _comparison_tables(result):
        console.print(table)
    for warning in result["warnings"]:
        console.print(f"warning: {warning}")
    if out is not None:
        console.print(f"wrote {out}")


@cli.command("report")
@click.argument("run", type=click.Path(path_type=Path))
@click.option("--sim", "sims", multiple=True, type=click.Path(path_type=Path),
              help="A simulated run or Monte Carlo (drogue simulate) to overlay; repeatable.")  # fmt: skip
@click.option("--manual", type=click.Path(path_type=Path), default=None, help="Manual clicks: an angle series (run file or interchange CSV).")
@click.option("--reference", "references", multiple=True, type=click.Path(path_type=Path),
              help="Any other angle series to overlay (a published table, another tracker): CSV or run file; repeatable.")  # fmt: skip
@click.option("--max-lag-s", type=click.FloatRange(min=0, min_open=True), default=0.5, show_default=True,
              help="Search each alignment's lag within +-this, s.")  # fmt: skip
@click.option("-o", "--out", "out_dir", required=True, type=click.Path(path_type=Path), help="Folder to write the report into.")
@click.option("--json", "as_json", is_flag=True, help="Print the files written and the alignments as JSON.")
def report_command(run: Path, sims: tuple[Path, ...], manual: Path | None, references: tuple[Path, ...], max_lag_s: float,
                   out_dir: Path, as_json: bool) -> None:  # fmt: skip
    """Write the test report of a tracked RUN: every source overlaid and aligned, as HTML, PDF, PNG, SVG and CSV."""
    import time

    from drogue.analysis.report import build_report, write_report

    started = time.perf_counter()
    with console.status("building the report") if not as_json else _nothing():
        report = build_report(run, list(sims), manual, list(references), max_lag_s=max_lag_s)
        written = write_report(report, out_dir)
    elapsed = time.perf_counter() - started
    if as_json:
        alignments = {s.label: s.comparison.as_dict()["axes"] for s in report.sources if s.comparison is not None}
        print_json({"status": report.status_line, "partial": report.partial, "seconds": round(elapsed, 2), "files": written,
                    "alignments": alignments, "warnings": report.warnings})  # fmt: skip
        return
    console.print(report.status_line)
    for source in report.sources:
        if source.comparison is not None:
            shifts = "; ".join(f"{axis} {a.bias_deg:+.2f} ± {a.bias_sigma_deg:.2f} deg, {a.lag_s:+.3f} ± {a.lag_sigma_s:.3f} s"
                               for axis, a in source.comparison.axes.items())  # fmt: skip
            console.print(f"  {source.label}: {shifts}")
    for warning in report.warnings:
        console.print(f"warning: {warning}")
    console.print(f"wrote {written['html'][0]}, {written['pdf'][0]}, {len(written['figures'])} figure files, "
                  f"{len(written['tables'])} tables in {elapsed:.1f} s")  # fmt: skip


def _nothing():
    import contextlib

    return contextlib.nullcontext()

"""``drogue campaign summary``: every film of an output folder in one table, CSV and HTML."""

from __future__ import annotations

from pathlib import Path

import click
from rich.table import Table

from drogue.cli.common import Group, cli, console, print_json


@cli.group("campaign", cls=Group)
def campaign() -> None:
    """A campaign's films, as a whole."""


@campaign.command("summary")
@click.argument("folder", type=click.Path(path_type=Path))
@click.option("--reports", "make_reports", is_flag=True, help="First write the report of every film that has none (reports/<film>/).")
@click.option("--jobs", type=int, default=2, show_default=True, help="--reports: local processes.")
@click.option("--scheduler", default=None, metavar="ADDRESS", help="--reports: write them on the Dask cluster whose scheduler is here.")
@click.option("--json", "as_json", is_flag=True, help="Print the table as JSON records.")
def summary_command(folder: Path, make_reports: bool, jobs: int, scheduler: str | None, as_json: bool) -> None:
    """Summarize every run file in FOLDER: FOLDER/campaign.csv and FOLDER/index.html, linking each film's report."""
    from drogue.campaign.progress import CampaignBar
    from drogue.campaign.summary import summarize_campaign, write_reports, write_summary

    summary = summarize_campaign(folder)
    failed = []
    if make_reports:
        pending = summary.table[summary.table.status.isin(["complete", "partial"]) & (summary.table.report.fillna("") == "")]
        with CampaignBar(list(pending.run_file), "reports", quiet=as_json or pending.empty) as bar:
            outcomes = write_reports(summary, scheduler=scheduler, jobs=jobs, on_done=bar.done)
        failed = [o for o in outcomes if o.error]
        summary = summarize_campaign(folder)
    written = write_summary(summary)
    if as_json:
        print_json(
            {
                "files": [str(p) for p in written],
                "films": summary.table.replace({float("nan"): None}).to_dict("records"),
                "not_tracked": summary.not_tracked,
                "report_errors": [o.error for o in failed],
            }
        )
        return
    table = Table(
        "run file",
        "status",
        "frames",
        *[f"{c}: measured/lost/re-acq." for c in summary.chute_names],
        "sync worst",
        "pitch, deg",
        "yaw, deg",
        "report",
        "problem",
    )
    for r in summary.table.to_dict("records"):
        cells = [
            f"{_number(r, c + '_measured', '.0f')}/{_number(r, c + '_lost', '.0f')}/{_number(r, c + '_reacquired', '.0f')}"
            for c in summary.chute_names
        ]
        table.add_row(
            r["run_file"],
            r["status"],
            _number(r, "frames", ".0f"),
            *cells,
            f"{_number(r, 'sync_disagreement_max_s', '+.3f')} s",
            f"{_number(r, 'pitch_min_deg', '.1f')}..{_number(r, 'pitch_max_deg', '.1f')}",
            f"{_number(r, 'yaw_min_deg', '.1f')}..{_number(r, 'yaw_max_deg', '.1f')}",
            "yes" if isinstance(r["report"], str) and r["report"] else "-",
            r["problem"] if isinstance(r["problem"], str) else "",
        )
    console.print(table)
    for outcome in failed:
        console.print(f"report not written: {outcome.error}")
    if summary.not_tracked:
        console.print(f"left out {len(summary.not_tracked)} run files that are not tracked films: {', '.join(summary.not_tracked)}")
    console.print("wrote " + ", ".join(str(p) for p in written))


def _number(row: dict, key: str, fmt: str) -> str:
    value = row.get(key)
    return "-" if value is None or value != value else format(value, fmt)

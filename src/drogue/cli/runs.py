"""``drogue info`` and ``drogue export``: run files inspected and exported."""

from __future__ import annotations

from pathlib import Path

import click
from rich.table import Table

from drogue.cli.common import cli, console, print_json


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
        print_json(summary)
        return
    def bet(s: float | None) -> str:
        return "-" if s is None else format_clock(s)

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
        print_json([str(p) for p in written])
    else:
        for path in written:
            console.print(f"wrote {path}")



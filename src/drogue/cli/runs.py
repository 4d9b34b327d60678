"""``drogue info`` and ``drogue export``: run files inspected and exported."""

from __future__ import annotations

from pathlib import Path

import click
from rich.table import Table

from drogue.cli.common import DrogueError, cli, console, print_json


@cli.command("info")
@click.argument("run", type=click.Path(path_type=Path))
@click.option("--check", is_flag=True, help="Validate the whole file (every CRC, the summary against the content) and say if it is sound.")
@click.option("--json", "as_json", is_flag=True, help="Print the summary as JSON.")
def info(run: Path, check: bool, as_json: bool) -> None:
    """Summarize a RUN.mcap file: status, topics, message counts and BET range (a folder: its run files and leftovers)."""
    from drogue.runfile import CANOPY_SCHEMA, read_run, run_summary
    from drogue.timebase import format_clock

    if run.is_dir():
        _folder_info(run, as_json)
        return
    if check:
        _check(run, as_json)
        return
    r = read_run(run)
    summary = run_summary(r, run)
    topics = summary["topics"]
    if as_json:
        print_json(summary)
        return

    def bet(s: float | None) -> str:
        return "-" if s is None else format_clock(s)

    status = summary["status"] + (f" ({summary['status_reason']})" if summary["status_reason"] else "")
    console.print(
        f"[bold]{run}[/bold]  status: {status}  test date {summary['test_date']}  BET {bet(summary['start_bet_s'])} .. {bet(summary['end_bet_s'])}"
    )
    table = Table("topic", "schema", "messages", "first BET", "last BET")
    for t in topics:
        table.add_row(t["topic"], t["schema"], str(t["messages"]), bet(t["start_bet_s"]), bet(t["end_bet_s"]))
    console.print(table)
    if summary["attachments"]:
        console.print("attachments: " + ", ".join(summary["attachments"]))
    rate = summary["frame_rate"]
    if rate:
        container = f"; the container's {rate['container_fps']:g}" if rate.get("container_fps") else ""
        repeats = rate.get("repeated_frames") or []
        dropped = f"; {len(repeats)} repeated video frames dropped (pulldown)" if repeats else ""
        console.print(f"frame rate: {rate['fps']:g} frames/s, from the {rate['source']}{container}{dropped}")
    if r.hand_marks:
        by_chute: dict[str, list[str]] = {}
        for m in r.hand_marks:
            by_chute.setdefault(m["chute"], []).append(str(m["frame"]))
        where = "; ".join(f"{c} frame{'s' * (len(f) > 1)} {', '.join(f)}" for c, f in by_chute.items())
        retracked = r.metadata_json("tracking", "retracked_frames", None)
        console.print(
            f"corrected by hand: {len(r.hand_marks)} mark{'s' * (len(r.hand_marks) != 1)} ({where}); {retracked} frames re-tracked from them"
        )
    for topic in r.topics_with_schema(CANOPY_SCHEMA):
        table = r.frame(topic)
        measured = table.status.to_numpy(dtype=int) != 2
        line = f"canopy {topic.rsplit('/', 1)[-1]}: measured on {int(measured.sum())} of {len(table)} frames"
        if measured.any():
            ranges, tilts = table.range_m.to_numpy(dtype=float)[measured], table.tilt_deg.to_numpy(dtype=float)[measured]
            line += f"; range {ranges.min():.2f}..{ranges.max():.2f} m, axis tilt {tilts.min():.1f}..{tilts.max():.1f} deg from the line of sight"
        console.print(line)
    prov = summary["provenance"]
    if prov:
        console.print(
            f"written by drogue {prov.get('drogue_version', '?')} (git {prov.get('git_commit', '')[:10] or 'n/a'}): {prov.get('command_line', '')}"
        )


@cli.command("export")
@click.argument("run", type=click.Path(path_type=Path))
@click.option(
    "--csv",
    "csv_dir",
    type=click.Path(path_type=Path),
    default=None,
    help="Folder for the interchange CSVs (time_s, pitch_deg, yaw_deg, per-chute columns).",
)
@click.option(
    "--video",
    "video",
    type=click.Path(path_type=Path),
    default=None,
    help="The film with each vent's track, uncertainty, status and the angles drawn on every frame: H.264 in the container "
    "the extension names (.mp4, .mov, .mkv, .avi).",
)
@click.option(
    "--film", "film", type=click.Path(path_type=Path), default=None, help="The film the run was tracked from [default: the one its provenance names]."
)
@click.option("--undistorted", is_flag=True, help="Draw on the undistorted frames (the ideal pixels).")
@click.option("--scale", type=click.FloatRange(0.1, 1.0), default=1.0, show_default=True, help="The video's size over the film's.")
@click.option(
    "--playback-fps",
    type=click.FloatRange(min=0, min_open=True),
    default=None,
    help="The rate the video plays at, frames/s (e.g. 30: a 200 frames/s record 6.7 times slower, for a briefing) [default: the record's].",
)
@click.option("--json", "as_json", is_flag=True, help="List the files written as JSON.")
def export(
    run: Path, csv_dir: Path | None, video: Path | None, film: Path | None, undistorted: bool, scale: float, playback_fps: float | None, as_json: bool
) -> None:
    """Export a RUN.mcap's angle series as interchange CSVs (--csv), or its film with the tracks drawn (--video)."""
    from drogue.runfile import export_csv, read_run
    from drogue.videofile import container_of

    if csv_dir is None and video is None:
        raise DrogueError("export: give --csv DIR, --video OUT.mp4, or both")
    if video is not None:
        container_of(video)
    elif playback_fps is not None:
        raise DrogueError("--playback-fps is the rate of the --video: give --video OUT.mp4")
    recorded = read_run(run)
    written = []
    if video is not None:
        written.append(_export_video(recorded, video, film, undistorted, scale, playback_fps, as_json))
    if csv_dir is not None:
        written += [str(p) for p in export_csv(recorded, csv_dir)]
    if as_json:
        print_json(written)
    else:
        for path in written:
            console.print(f"wrote {path}")


def _export_video(run, video: Path, film: Path | None, undistorted: bool, scale: float, playback_fps: float | None, quiet: bool) -> str:
    """``export --video``: the film drawn over, with a progress bar; the path written."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from drogue.report.overlay import film_of, overlay_rows, write_overlay_video
    from drogue.tracking.correction.retrack import belongs

    overlay_rows(run, None, False)  # a tracked run, checked before the film is opened
    film = film or film_of(run)
    if film is None:
        raise DrogueError(f"{run.path}: the film it was tracked from is not here: give it with --film")
    if not Path(film).is_file():
        raise DrogueError(f"--film {film}: video file not found")
    why = belongs(Path(film), run)
    if why:  # a re-encoding of the film is drawn on all the same: the frame count is checked as it is drawn
        click.echo(f"warning: {why}; drawing on it", err=True)
    with Progress(
        TextColumn(f"drawing {Path(film).name}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=Console(stderr=True),
        disable=quiet,
    ) as bar:
        task = bar.add_task("frames", total=None)
        result = write_overlay_video(
            run,
            film,
            video,
            run.camera(),
            undistorted,
            scale,
            lambda done, total: bar.update(task, completed=done, total=total),
            playback_fps,
        )
    if not quiet:
        plays = f", playing at {result['playback_fps']:g}" if result["playback_fps"] != result["fps"] else ""
        width, height = result["size"]
        console.print(f"{result['frames']} frames recorded at {result['fps']:g} frames/s{plays}, {width}x{height}, {result['codec']}")
    return result["out"]


def _check(run: Path, as_json: bool) -> None:
    """``drogue info --check``: the record-by-record scan's verdict; exit 1 if the file is not sound."""
    from drogue.runfile.integrity import scan_run

    scan = scan_run(run)
    counts = {scan.topic(k): n for k, n in sorted(scan.message_counts.items())}
    result = {
        "file": str(run),
        "sound": scan.sound,
        "finished": scan.finished,
        "verdict": scan.verdict(),
        "chunks": scan.chunks,
        "chunks_damaged": scan.chunks_damaged,
        "messages": counts,
        "metadata": [m.name for m in scan.metadata],
        "attachments": [a.name for a in scan.attachments],
        "damage": [
            {"offset": d.offset, "record": d.record, "detail": d.detail, "topics": list(d.topics), "lost_messages": d.lost_messages}
            for d in scan.damage
        ],
    }
    if as_json:
        print_json(result)
    else:
        console.print(f"[bold]{run}[/bold]: {scan.verdict() if scan.sound else 'NOT SOUND: ' + scan.verdict()}")
        for d in scan.damage[1:]:
            console.print(f"  {d.describe()}")
        if not scan.sound and sum(counts.values()):
            console.print(
                f"  sound parts: {sum(counts.values())} messages, {len(result['metadata'])} metadata records, "
                f"{len(result['attachments'])} attachments: `drogue recover {run}` writes them into a run file"
            )
        elif not scan.sound:
            console.print("  no message in it is sound, so nothing can be recovered")
    if not scan.sound:
        raise SystemExit(1)


def _folder_info(folder: Path, as_json: bool) -> None:
    """``drogue info DIR``: each run file's status in a line, and the leftovers of interrupted runs."""
    from drogue.errors import DrogueError
    from drogue.runfile import read_run
    from drogue.runfile.integrity import leftover_partials

    rows = []
    for path in sorted(folder.glob("*.mcap")):
        try:
            r = read_run(path)
            reason = r.metadata.get("run_status", {}).get("reason", "")
            rows.append({"file": str(path), "status": r.status, "reason": reason, "topics": len(r.topics)})
        except DrogueError as exc:
            rows.append({"file": str(path), "status": "unreadable", "reason": str(exc), "topics": 0})
    leftovers = [
        {"file": str(p), "status": "leftover", "reason": f"left by an interrupted run: `drogue recover {p}`", "topics": 0}
        for p in leftover_partials(folder)
    ]
    if as_json:
        print_json(rows + leftovers)
        return
    table = Table("file", "status", "topics", "note")
    for row in rows + leftovers:
        table.add_row(Path(row["file"]).name, row["status"], str(row["topics"] or "-"), row["reason"])
    console.print(table)
    for row in leftovers:
        console.print(
            f"{row['file']}: a leftover of an interrupted run (killed, or its machine lost): "
            f"`drogue recover {row['file']}` writes what it holds into a run file"
        )


@cli.command("recover")
@click.argument("damaged", type=click.Path(path_type=Path))
@click.option(
    "-o", "--out", "out", type=click.Path(path_type=Path), default=None, help="The recovered run file [default: <name>.recovered.mcap beside it]."
)
@click.option("--json", "as_json", is_flag=True, help="Print what was kept and lost as JSON.")
def recover(damaged: Path, out: Path | None, as_json: bool) -> None:
    """Write every sound message, schema, metadata record and attachment of a DAMAGED or cut-off run file
    (or a .partial left by a killed run) into a new run file, marked partial with what was kept and lost."""
    from drogue.runfile.integrity import recover_run

    result = recover_run(damaged, out)
    if as_json:
        print_json(result.as_dict())
        return
    console.print(f"wrote {result.out}: {result.reason}")
    for line in result.damage:
        console.print(f"  {line}")
    topics = ", ".join(f"{t} {n}" for t, n in result.topics_kept.items())
    console.print(
        f"  kept: {topics or 'no messages'}; metadata {', '.join(result.metadata_kept) or 'none'}; "
        f"attachments {', '.join(result.attachments_kept) or 'none'}"
    )

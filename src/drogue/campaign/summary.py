"""Every film of a campaign's output folder in one table (``drogue campaign summary``), as CSV
and as an HTML index that links each film's report.

One row per tracked run file: its status, frames, per chute how many were measured, lost
and re-acquired (each re-acquisition is an identity check by the riser), the
forward-backward drift, the sync cross-checks' largest disagreement, the effective angles'
ranges, and the link to the film's report if one was written (``reports/<film>/report.html``
beside the run files, :func:`write_reports`). A file that cannot be read is a row that says
why; a leftover ``.partial`` of an interrupted run is a row too.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import numpy as np
import pandas as pd

from drogue import __version__
from drogue.atomic import write_atomic
from drogue.engine import run_tasks
from drogue.errors import DrogueError
from drogue.report import build_report, write_report
from drogue.runfile import read_run
from drogue.runfile.integrity import leftover_partials
from drogue.timebase import format_clock

REPORTS_FOLDER = "reports"
"""Each film's report goes to ``<folder>/reports/<run file stem>/report.html``."""


@dataclass
class CampaignSummary:
    """The folder's films.

    Attributes
    ----------
    folder : Path
    table : DataFrame
        One row per run file (columns in ``docs/campaign.md``).
    chute_names : tuple of str
    not_tracked : list of str
        Run files in the folder that are not tracked films (simulations, comparisons), left out.
    """

    folder: Path
    table: pd.DataFrame
    chute_names: tuple[str, ...]
    not_tracked: list[str]


#: A film's folder of ``drogue run`` (``<folder>/<stem>/``) holds this manifest beside ``<stem>.mcap``.
RUN_MANIFEST = "run.json"


def _report_path(folder: Path, run_path: Path) -> Path:
    if run_path.parent.resolve() != folder.resolve():  # a film's folder of `drogue run`: its own report
        return run_path.parent / "report" / "report.html"
    return folder / REPORTS_FOLDER / run_path.stem / "report.html"


def _run_folders(folder: Path) -> list[Path]:
    """The tracked run files of the films' folders ``drogue run`` made in ``folder`` (``<stem>/<stem>.mcap``)."""
    return sorted(p / f"{p.name}.mcap" for p in folder.iterdir() if p.is_dir() and (p / RUN_MANIFEST).is_file() and (p / f"{p.name}.mcap").is_file())


def _headline(run_path: Path) -> str:
    """The diagnosis's first sentence a film's folder of ``drogue run`` keeps in its manifest ("" where none)."""
    import json

    try:
        return str(json.loads((run_path.parent / RUN_MANIFEST).read_text())["stages"]["diagnose"].get("note", ""))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return ""


def film_row(path: Path, folder: Path) -> tuple[dict, tuple[str, ...]]:
    """One run file's row (and its chutes' names); a file that cannot be read gives a row saying why."""
    row: dict = {"run_file": os.path.relpath(path, folder), "status": "", "problem": ""}
    try:
        run = read_run(path)
    except DrogueError as exc:
        row.update(status="unreadable", problem=str(exc))
        return row, ()
    chutes = run.metadata_json("tracking", "chutes", {})
    if not chutes or "/drogue/angles" not in run.topics:
        row.update(status="not tracked")
        return row, ()
    inputs = run.metadata_json("provenance", "input_sha256", {})
    films = [p for p in inputs if not p.endswith((".yaml", ".yml", ".json"))] if isinstance(inputs, dict) else []
    row.update(
        film=Path(films[0]).name if films else "",
        status=run.status,
        problem=run.metadata.get("run_status", {}).get("reason", ""),
        frames=run.metadata_json("decode", "frames", None),
    )
    row["hand_marks"] = len(run.hand_marks)
    for name, c in chutes.items():
        row[f"{name}_measured"] = c.get("tracked", 0) + c.get("reacquired", 0) + c.get("marked", 0)
        row[f"{name}_lost"] = c.get("lost")
        row[f"{name}_reacquired"] = c.get("reacquired")
        row[f"{name}_fb_max_px"] = c.get("fb_max_px")
    checks = run.metadata_json("sync", "checks", [])
    worst = max(checks, key=lambda c: abs(c.get("disagreement_s") or 0.0)) if checks else None
    row["sync_used"] = run.metadata.get("sync", {}).get("used", "")
    row["sync_disagreement_max_s"] = None if worst is None else worst.get("disagreement_s")
    row["sync_disagreement_max_frames"] = None if worst is None else worst.get("disagreement_frames")
    angles = run.frame("/drogue/angles")
    row["bet_start_s"], row["bet_end_s"] = float(angles.bet_s.iloc[0]), float(angles.bet_s.iloc[-1])
    for axis in ("pitch", "yaw"):
        values = pd.to_numeric(angles[f"{axis}_deg"], errors="coerce").to_numpy(dtype=float)
        finite = values[np.isfinite(values)]
        row[f"{axis}_min_deg"] = float(finite.min()) if finite.size else None
        row[f"{axis}_max_deg"] = float(finite.max()) if finite.size else None
    report = _report_path(folder, path)
    row["report"] = os.path.relpath(report, folder) if report.exists() else ""
    row["diagnosis"] = _headline(path) if path.parent.resolve() != folder.resolve() else ""
    return row, tuple(chutes)


def summarize_campaign(folder: str | os.PathLike) -> CampaignSummary:
    """Read every run file (``*.mcap``) in ``folder``, and of every film's folder ``drogue run`` made in it
    (``<stem>/<stem>.mcap``, with its report and its diagnosis's first sentence): one row each, sorted by name.

    Raises
    ------
    DrogueError
        The folder does not exist or holds no run file.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DrogueError(f"{folder}: not a folder")
    runs = sorted(folder.glob("*.mcap")) + _run_folders(folder)
    leftovers = list(leftover_partials(folder))
    if not runs and not leftovers:
        raise DrogueError(f"{folder}: no run file (*.mcap) in it")
    rows, names, others = [], (), []
    for path in runs:
        row, chutes = film_row(path, folder)
        if row["status"] == "not tracked":
            others.append(path.name)
            continue
        rows.append(row)
        names = names or chutes
    for path in leftovers:
        rows.append(
            {
                "run_file": path.name,
                "status": "leftover",
                "problem": f"left by an interrupted run: `drogue recover {path}` keeps what it holds, or track the film again",
            }
        )
    columns = ["run_file", "film", "status", "frames", "hand_marks"]
    for name in names:
        columns += [f"{name}_measured", f"{name}_lost", f"{name}_reacquired", f"{name}_fb_max_px"]
    columns += [
        "sync_used",
        "sync_disagreement_max_s",
        "sync_disagreement_max_frames",
        "bet_start_s",
        "bet_end_s",
        "pitch_min_deg",
        "pitch_max_deg",
        "yaw_min_deg",
        "yaw_max_deg",
        "report",
        "diagnosis",
        "problem",
    ]
    if not rows:
        raise DrogueError(f"{folder}: no tracked run file in it ({len(others)} others: {', '.join(others[:3])})")
    table = pd.DataFrame(rows).reindex(columns=columns)
    return CampaignSummary(folder, table, names, others)


def write_summary(summary: CampaignSummary, csv_path: str | os.PathLike | None = None, html_path: str | os.PathLike | None = None) -> list[Path]:
    """Write the table as CSV (``campaign.csv``) and the HTML index (``index.html``) into the
    folder (or where given), each under a temporary name renamed into place."""
    from jinja2 import Environment, select_autoescape  # jinja2 at first use: only a page written from a template needs it

    csv_target = Path(csv_path) if csv_path else summary.folder / "campaign.csv"
    html_target = Path(html_path) if html_path else summary.folder / "index.html"
    template_dir = files("drogue.campaign") / "templates"
    environment = Environment(autoescape=select_autoescape(["html"]))
    page = environment.from_string((template_dir / "index.html").read_text(encoding="utf-8"))
    rows = summary.table.replace({np.nan: None}).to_dict("records")
    html = page.render(
        folder=str(summary.folder),
        rows=rows,
        chutes=summary.chute_names,
        version=__version__,
        css=(template_dir / "index.css").read_text(encoding="utf-8"),
        clock=format_clock,
        count={"films": sum(r["status"] in ("complete", "partial") for r in rows), "problems": sum(bool(r["problem"]) for r in rows)},
    )
    written = []
    for target, data in ((csv_target, summary.table.to_csv(index=False, float_format="%.6g")), (html_target, html)):
        written.append(write_atomic(target, data))
    return written


def report_task(run_path: str, report_dir: str) -> str:
    """Write one film's report (``drogue report RUN -o DIR``); the page's path."""
    return write_report(build_report(run_path), report_dir)["html"][0]


def write_reports(summary: CampaignSummary, scheduler: str | None = None, jobs: int = 1, on_done=None) -> list:
    """Write the report of every tracked run of the summary that has none yet, as a campaign
    (``jobs`` local processes or the Dask cluster at ``scheduler``); the
    :class:`~drogue.engine.Outcome` of each. Rerun :func:`summarize_campaign` to link them."""
    folder = summary.folder.resolve()
    tracked = summary.table[summary.table.status.isin(["complete", "partial"]) & (summary.table.report.fillna("") == "")]
    runs = [folder / name for name in tracked.run_file]
    inputs = [(str(p), str(_report_path(folder, p).parent)) for p in runs]
    return run_tasks(report_task, inputs, [p.name for p in runs], scheduler=scheduler, jobs=jobs, on_done=on_done)

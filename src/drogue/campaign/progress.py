"""One progress display over a whole campaign: a bar for the campaign, a line per task with
its own bar and status (queued, running and where, restarted, done, failed)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from drogue.engine import Outcome


class CampaignBar:
    """The display of a campaign of ``keys`` (its tasks), to stderr; nothing if ``quiet``.

    Feed it the tasks' reports (``report((key, done, total, per_s[, worker]))``) and their
    outcomes (``done(outcome)``): the callbacks of :func:`drogue.engine.run_tasks`.
    """

    def __init__(self, keys: Sequence[str], noun: str = "films", quiet: bool = False):
        self.progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TextColumn("{task.fields[status]}"),
            console=Console(stderr=True),
            disable=quiet,
        )
        label = noun if len(keys) != 1 else noun.removesuffix("s")
        self.campaign = self.progress.add_task(f"[bold]campaign: {len(keys)} {label}", total=len(keys), status="")
        self.rows = {key: self.progress.add_task(Path(key).name, total=None, status="queued") for key in keys}
        self.where: dict[str, str] = {}
        self.finished = {"done": 0, "failed": 0}

    def __enter__(self) -> CampaignBar:
        self.progress.start()
        return self

    def __exit__(self, *exc) -> None:
        self.progress.stop()

    def report(self, item: tuple) -> None:
        key, done, total, per_s = item[:4]
        worker = item[4] if len(item) > 4 else "local"
        before = self.where.get(key)
        restarted = before is not None and before != worker
        self.where[key] = worker
        status = f"{per_s:.0f}/s" + ("" if worker == "local" else f" on {worker}") + (" (restarted: the first worker was lost)" if restarted else "")
        self.progress.update(self.rows[key], completed=done, total=total or None, status=status)

    def done(self, outcome: Outcome) -> None:
        failed = bool(outcome.error) or bool(isinstance(outcome.value, dict) and outcome.value.get("error"))
        self.finished["failed" if failed else "done"] += 1
        error = outcome.error or (outcome.value.get("error", "") if isinstance(outcome.value, dict) else "")
        row = self.rows[outcome.key]
        if next(t for t in self.progress.tasks if t.id == row).total is None:  # a task without reports (a report, a batch): whole at once
            self.progress.update(row, total=1, completed=1)
        self.progress.update(
            row,
            status=f"[red]failed: {error}" if failed else "[green]done" + ("" if outcome.worker in ("local", "cluster") else f" on {outcome.worker}"),
        )
        finished = self.finished["done"] + self.finished["failed"]
        self.progress.update(
            self.campaign,
            completed=finished,
            status=f"{self.finished['done']} done, {self.finished['failed']} failed" if self.finished["failed"] else "",
        )

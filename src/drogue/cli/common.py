"""What every ``drogue`` command shares: the group, the one-line errors, JSON and table output, option parsing.

Every user error is a :class:`~drogue.errors.DrogueError`, printed as one line
(``Error: <file>: <field>: <what>``) with exit status 1; ``--json`` on any command
that produces numbers prints them as JSON on stdout.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import click
from rich.console import Console

from drogue import __version__, pa1
from drogue.errors import DrogueError

#: Tables and summaries; written to a file or a pipe (a batch log), 140 columns instead of rich's 80,
#: which cut the track summary's film names and run files to a few letters
console = Console(highlight=False, width=None if sys.stdout.isatty() else 140)


class _OneLineErrors:
    """Every user error one line with exit status 1, never a traceback nor click's usage block (status 2): a
    DrogueError, and a value click refuses (a missing argument, an option out of its range, an unknown option)."""

    def make_context(self, info_name, args, parent=None, **extra) -> click.Context:
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except click.UsageError as exc:
            raise _one_line(exc, info_name) from None

    def invoke(self, ctx: click.Context) -> Any:
        try:
            return super().invoke(ctx)
        except DrogueError as exc:
            raise click.ClickException(str(exc)) from None
        except click.UsageError as exc:  # a group's unknown command
            raise _one_line(exc, ctx.command_path) from None


def _one_line(exc: click.UsageError, where: str) -> click.ClickException:
    """click's usage error as one line, naming the command's help."""
    where = exc.ctx.command_path if exc.ctx is not None else where
    return click.ClickException(f"{exc.format_message()} (`{where} -h` for the options)")


class Command(_OneLineErrors, click.Command):
    """A command run on its own (``track``), or one of the group's: its errors one line."""


class Group(_OneLineErrors, click.Group):
    """The ``drogue`` group: every subcommand's and subgroup's errors one line."""

    command_class = Command
    group_class = type  # a subgroup is a Group too


HELP_OPTIONS = {"help_option_names": ["-h", "--help"]}


def command_line() -> str:
    import shlex

    return shlex.join(["drogue", *sys.argv[1:]])


def print_json(data: Any) -> None:
    """JSON on stdout: numpy values made plain, NaN as null (strict JSON), anything else as text."""
    from drogue.runfile import jsonable

    click.echo(json.dumps(jsonable(data), indent=2, default=str, allow_nan=False))


@click.group(cls=Group, context_settings=HELP_OPTIONS)
@click.version_option(__version__, prog_name="drogue")
def cli() -> None:
    """Drogue parachute motion from on-board film, in one pipeline (run: a film to its diagnosed report,
    each stage reused while its inputs are unchanged): track both vents on every frame
    (track), fly the Apollo legacy drogue model from where the film starts (simulate), compare,
    report, diagnose the sim-to-real gap, verify the tracker by hand in the browser (verify), at
    campaign scale; run files in MCAP (info, export, recover). `drogue COMMAND -h` for each."""


def parse_floats(text: str | None, count: int, option: str) -> tuple[float, ...] | None:
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise DrogueError(f"{option} {text!r}: expected {count} comma-separated numbers") from None
    if len(values) != count:
        raise DrogueError(f"{option} {text!r}: expected {count} comma-separated numbers, got {len(values)}")
    return values


def parse_ints(text: str | None, option: str) -> tuple[int, ...]:
    if not text:
        return ()
    try:
        return tuple(int(v) for v in text.split(","))
    except ValueError:
        raise DrogueError(f"{option} {text!r}: expected comma-separated exposure numbers") from None


def parse_clock_option(text: str, option: str) -> float:
    from drogue.timebase import parse_clock

    try:
        return parse_clock(text)
    except ValueError as exc:
        raise DrogueError(f"{option}: {exc}") from None


def film_input_options(function):
    """The options that say how a film is read (``track``, ``run``): its calibration and vehicle, its sync to BET and
    its first frame's film time, as ``calib_file``, ``vehicle_file``, ``sync_texts``, ``pair_texts``, ``film_start``."""
    options = [
        click.option("--calib", "calib_file", type=click.Path(path_type=Path), default=None, help="Camera calibration [default: PA-1]."),
        click.option("--vehicle", "vehicle_file", type=click.Path(path_type=Path), default=None, help="Vehicle geometry [default: PA-1]."),
        click.option("--film-start", default=pa1.FILM_START, show_default=True, help="Film time of the first frame (the PA-1 film's)."),
        click.option("--sync", "sync_texts", multiple=True, help="BET=film+HH:MM:SS.sss [default: the PA-1 offset, if no --sync-pair]."),
        click.option("--sync-pair", "pair_texts", multiple=True, help="FILM=BET correspondence (repeatable); all are cross-checked."),
    ]
    for option in reversed(options):
        function = option(function)
    return function


def progress_bar(quiet: bool = False):
    """A bar with its ETA to stderr, only on a terminal (in a log it draws nothing; the command's own lines say enough)
    and not when ``quiet``; it vanishes when done."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    console = Console(stderr=True)
    columns = (TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    return Progress(*columns, console=console, disable=quiet or not console.is_terminal, transient=True)

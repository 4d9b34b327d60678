"""The ``drogue`` command line: a thin layer over the stages, one module per command group.

Every user error is a :class:`~drogue.errors.DrogueError`, printed as one line
(``Error: <file>: <field>: <what>``) with exit status 1; ``--json`` on any command
that produces numbers prints them as JSON on stdout.
"""

from drogue.cli import analysis, calib, campaign, run, runs, simulate, synth, track, verify  # noqa: F401  (each registers its commands)
from drogue.cli.common import cli
from drogue.cli.track import track_command

__all__ = ["cli", "main", "track_main"]


def main() -> None:
    """Entry point of the ``drogue`` console script."""
    cli(prog_name="drogue")


def track_main() -> None:
    """Entry point of the ``track`` console script: ``track video.mov`` is ``drogue track video.mov``."""
    track_command(prog_name="track")

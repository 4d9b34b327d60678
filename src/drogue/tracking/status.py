"""A tracked sample's status: what the tracker says of each vent on each frame, stored as these integers in
run files and read by everything downstream (the report, the video export, the verify page)."""

from __future__ import annotations

from enum import IntEnum


class Status(IntEnum):
    """Per-sample track status (stored as these integers in run files)."""

    TRACKED = 0
    COASTED = 1
    LOST = 2
    REACQUIRED = 3
    MARKED = 4  # taken from a hand mark (``track --marks``), with the mark's own uncertainty


#: The statuses of a measured sample (the others are only predicted).
MEASURED = (Status.TRACKED, Status.REACQUIRED, Status.MARKED)

"""The BET sync stage: film time to the test's time base, every correspondence cross-checked.

The paper gives two sync forms for PA-1 that do not agree: an offset
(``BET = film + 11:20:54.890``) and event pairs (film 39:29.865 <-> BET
13:00:24.763 at drogue release; film 39:31.355 <-> BET 13:00:26.493 at "drogues in
view"). This stage takes any number of them, uses the first (an offset if one is
given, else the first pair) and reports how far every other one disagrees, in
seconds and in frames; it never silently picks one.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

from drogue.errors import DrogueError
from drogue.timebase import format_clock, parse_clock

_OFFSET = re.compile(r"^\s*BET\s*=\s*film\s*([+-])\s*(\S+)\s*$", re.I)


@dataclass(frozen=True)
class SyncEntry:
    """One correspondence: an offset, or a film time and the BET it matches."""

    label: str
    bet_minus_film_s: float
    film_s: float | None = None
    bet_s: float | None = None


@dataclass(frozen=True)
class SyncCheck:
    """How far one correspondence disagrees with the one used."""

    label: str
    disagreement_s: float
    disagreement_frames: float
    note: str = ""


@dataclass(frozen=True)
class Sync:
    """The film-to-BET relation in use, and the cross-checks of the others.

    Attributes
    ----------
    bet_minus_film_s : float
        BET = film time + this, seconds.
    used : str
        The correspondence it came from.
    checks : list of SyncCheck
    """

    bet_minus_film_s: float
    used: str
    checks: list[SyncCheck] = field(default_factory=list)

    def bet(self, film_s: float) -> float:
        """BET of a film time, seconds of day."""
        return film_s + self.bet_minus_film_s

    def warnings(self, tolerance_frames: float = 0.5) -> list[str]:
        """One line per correspondence that disagrees by more than ``tolerance_frames``."""
        return [
            f"sync {c.label} disagrees with {self.used} by {c.disagreement_s * 1000:+.1f} ms ({c.disagreement_frames:+.1f} frames){c.note}"
            for c in self.checks
            if abs(c.disagreement_frames) > tolerance_frames
        ]


def parse_offset(text: str) -> SyncEntry:
    """``"BET=film+11:20:54.890"`` -> an offset entry."""
    match = _OFFSET.match(text)
    if not match:
        raise DrogueError(f"--sync {text!r}: expected BET=film+HH:MM:SS.sss (or BET=film-...)")
    sign, value = match.groups()
    try:
        offset = parse_clock(value)
    except ValueError as exc:
        raise DrogueError(f"--sync {text!r}: {exc}") from None
    return SyncEntry(label=f"BET=film{sign}{value}", bet_minus_film_s=offset if sign == "+" else -offset)


def parse_pair(text: str) -> SyncEntry:
    """``"39:29.865=13:00:24.763"`` (FILM=BET) -> a pair entry."""
    parts = text.split("=")
    if len(parts) != 2:
        raise DrogueError(f"--sync-pair {text!r}: expected FILM=BET, e.g. 01:39:29.865=13:00:24.763")
    try:
        film, bet = parse_clock(parts[0]), parse_clock(parts[1])
    except ValueError as exc:
        raise DrogueError(f"--sync-pair {text!r}: {exc}") from None
    return SyncEntry(label=f"film {parts[0].strip()} = BET {parts[1].strip()}", bet_minus_film_s=bet - film, film_s=film, bet_s=bet)


def resolve(entries: list[SyncEntry], fps: float) -> Sync:
    """Use the first entry; cross-check the others against it.

    A disagreement of (nearly) whole hours is flagged as a likely film-clock
    hour mismatch (the PA-1 film's timestamps show minutes and seconds only).
    """
    if not entries:
        raise DrogueError("no film-to-BET sync: give --sync BET=film+HH:MM:SS.sss or --sync-pair FILM=BET")
    offsets = [e for e in entries if e.film_s is None]
    first = offsets[0] if offsets else entries[0]
    checks = []
    for entry in entries:
        if entry is first:
            continue
        gap = entry.bet_minus_film_s - first.bet_minus_film_s
        hours = round(gap / 3600)
        note = ""
        if hours and abs(gap - hours * 3600) < 1.0:
            note = f" (that is {hours:+d} h {format_clock(abs(gap - hours * 3600))[6:]}: the film clock's hour?)"
        checks.append(SyncCheck(label=entry.label, disagreement_s=gap, disagreement_frames=gap * fps, note=note))
    return Sync(bet_minus_film_s=first.bet_minus_film_s, used=first.label, checks=checks)

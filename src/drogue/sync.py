"""The BET sync stage: film time to the test's time base, every correspondence cross-checked.

The paper gives two sync forms for PA-1 that do not agree: an offset
(``BET = film + 11:20:54.890``) and event pairs (film 39:29.865 <-> BET
13:00:24.763 at drogue release; film 39:31.355 <-> BET 13:00:26.493 at "drogues in
view"). This stage takes any number of them, uses the first (an offset if one is
given, else the first pair) and reports how far every other one disagrees, in
seconds and in frames; it never silently picks one.

A pair's film side is a film time (``01:39:29.865``) or a frame number (``frame:120``,
at film time = film start + frame / fps). Two or more pairs imply a frame rate (the
film time they span over the BET they span, times the rate in use): one that disagrees
with the rate in use by more than a frame over the record is an error giving the rate
that fits them.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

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
    frame: int | None = None
    """A pair given by frame number: its film time is film start + frame / fps (set by :func:`resolve`)."""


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
    """``"39:29.865=13:00:24.763"`` (FILM=BET) or ``"frame:120=13:00:24.763"`` -> a pair entry."""
    parts = text.split("=")
    if len(parts) != 2:
        raise DrogueError(f"--sync-pair {text!r}: expected FILM=BET, e.g. 01:39:29.865=13:00:24.763 or frame:120=13:00:24.763")
    film_text = parts[0].strip()
    try:
        bet = parse_clock(parts[1])
        if film_text.lower().startswith("frame:"):
            frame = int(film_text[len("frame:") :])
            if frame < 0:
                raise ValueError(f"frame {frame} is negative")
            return SyncEntry(label=f"frame {frame} = BET {parts[1].strip()}", bet_minus_film_s=float("nan"), bet_s=bet, frame=frame)
        film = parse_clock(film_text)
    except ValueError as exc:
        raise DrogueError(f"--sync-pair {text!r}: {exc}") from None
    return SyncEntry(label=f"film {film_text} = BET {parts[1].strip()}", bet_minus_film_s=bet - film, film_s=film, bet_s=bet)


def implied_frame_rate(entries: list[SyncEntry], fps: float) -> float | None:
    """The frame rate two or more resolved pairs imply (the rate in use times the film time they span
    over the BET they span, a least-squares slope); None with fewer than two pairs."""
    pairs = [(e.film_s, e.bet_s) for e in entries if e.film_s is not None and e.bet_s is not None]
    if len(pairs) < 2:
        return None
    film, bet = np.array(pairs, dtype=float).T
    if np.ptp(bet) <= 0:
        raise DrogueError("--sync-pair: two pairs give the same BET: they cannot both hold")
    slope = float(np.polyfit(bet, film, 1)[0])
    return fps * slope


def resolve(entries: list[SyncEntry], fps: float, film_start_s: float = 0.0, record_frames: int = 0, rate_source: str = "") -> Sync:
    """Use the first entry; cross-check the others against it.

    A disagreement of (nearly) whole hours is flagged as a likely film-clock
    hour mismatch (the PA-1 film's timestamps show minutes and seconds only).
    Pairs given by frame number take their film time from ``film_start_s`` and ``fps``.

    Raises
    ------
    DrogueError
        No entry; or, with ``record_frames``, two or more pairs implying a frame rate that
        drifts from ``fps`` by more than one frame over the record (the message gives the
        rate that fits them).
    """
    if not entries:
        raise DrogueError("no film-to-BET sync: give --sync BET=film+HH:MM:SS.sss or --sync-pair FILM=BET")
    entries = [
        e if e.frame is None else SyncEntry(e.label, e.bet_s - (film_start_s + e.frame / fps), film_start_s + e.frame / fps, e.bet_s, e.frame)
        for e in entries
    ]
    implied = implied_frame_rate(entries, fps)
    if implied is not None and record_frames:
        drift = record_frames * (implied / fps - 1)
        if abs(drift) > 1:
            n = sum(e.bet_s is not None for e in entries)
            raise DrogueError(
                f"--sync-pair: the {n} pairs imply {implied:.6g} frames/s, not the {fps:g} in use"
                f"{f' ({rate_source})' if rate_source else ''}: {drift:+.1f} frames over the record's {record_frames}; "
                f"pass --fps {implied:.6g}, or check the pairs"
            )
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

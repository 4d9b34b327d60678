"""Clocks: film time, BET, and the MCAP log time.

* Film time: seconds on the film's own clock (its frame timestamps).
* BET: seconds of day on the test's time base, written ``HH:MM:SS.sss``.
* MCAP log time: BET as nanoseconds since the Unix epoch on the test date (UTC),
  so Foxglove's timeline shows the test's real clock.
"""

from __future__ import annotations

import datetime as dt
import math
import re

import numpy as np

#: The PA-1 flight date: BET seconds of day are counted from its midnight (UTC).
PA1_TEST_DATE = dt.date(2010, 5, 6)

_CLOCK = re.compile(r"^\s*([+-])?\s*(?:(\d+):)?(?:(\d+):)?(\d+(?:\.\d*)?)\s*$")


def parse_clock(text: str) -> float:
    """``"13:00:24.763"``, ``"39:29.865"`` or ``"46824.763"`` -> seconds.

    Fields are hours, minutes and seconds from the right; a leading ``-`` negates.

    Raises
    ------
    ValueError
        For anything else (the caller names the option or field).
    """
    match = _CLOCK.match(str(text))
    if not match:
        raise ValueError(f"{text!r} is not a clock time (HH:MM:SS.sss, MM:SS.sss or seconds)")
    sign, first, second, seconds = match.groups()
    if second is None:
        hours, minutes = 0, int(first or 0)
    else:
        hours, minutes = int(first), int(second)
    if (second is not None and minutes >= 60) or (first is not None and float(seconds) >= 60):
        raise ValueError(f"{text!r}: minutes and seconds must be below 60")
    value = hours * 3600 + minutes * 60 + float(seconds)
    return -value if sign == "-" else value


def format_clock(seconds: float) -> str:
    """Seconds as ``HH:MM:SS.sss`` (BET seconds of day, a film timecode)."""
    if not math.isfinite(seconds):
        return "nan"
    sign = "-" if seconds < 0 else ""
    millis = int(round(abs(seconds) * 1000))
    hours, rest = divmod(millis, 3_600_000)
    minutes, rest = divmod(rest, 60_000)
    return f"{sign}{hours:02d}:{minutes:02d}:{rest / 1000:06.3f}"


def _epoch_ns(test_date: dt.date) -> int:
    midnight = dt.datetime(test_date.year, test_date.month, test_date.day, tzinfo=dt.UTC)
    return int(midnight.timestamp()) * 1_000_000_000


def bet_to_log_time_ns(bet_s: float, test_date: dt.date = PA1_TEST_DATE) -> int:
    """BET seconds of day -> MCAP log time (ns since the Unix epoch)."""
    if not math.isfinite(bet_s):
        raise ValueError(f"BET must be finite, got {bet_s}")
    return _epoch_ns(test_date) + int(round(bet_s * 1e9))


def log_time_ns_to_bet(log_time_ns: int | np.ndarray, test_date: dt.date = PA1_TEST_DATE) -> float | np.ndarray:
    """MCAP log time (ns since the Unix epoch) -> BET seconds of day."""
    return (np.asarray(log_time_ns, dtype=np.int64) - _epoch_ns(test_date)) / 1e9


def foxglove_time(bet_s: float, test_date: dt.date = PA1_TEST_DATE) -> dict[str, int]:
    """A Foxglove ``{sec, nsec}`` timestamp for a BET."""
    sec, nsec = divmod(bet_to_log_time_ns(bet_s, test_date), 1_000_000_000)
    return {"sec": int(sec), "nsec": int(nsec)}

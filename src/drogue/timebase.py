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
from dataclasses import dataclass

import numpy as np

from drogue.errors import DrogueError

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


# --- the camera's frame rate ------------------------------------------------------------------

#: The rates a digitized film plays at (frames/s): one film frame per video frame, whatever the camera ran at.
VIDEO_RATES_FPS = (23.976, 24.0, 25.0, 29.97, 30.0, 50.0, 59.94, 60.0)


def is_video_rate(fps: float, tolerance: float = 2e-3) -> bool:
    """Whether ``fps`` is one of the rates a movie plays at (within ``tolerance``, relative)."""
    return any(abs(fps - rate) <= tolerance * rate for rate in VIDEO_RATES_FPS)


@dataclass(frozen=True)
class FrameRate:
    """The rate film time is counted at: frame index / ``fps`` from the film's start.

    Attributes
    ----------
    fps : float
        Frames per second of the camera (what film time runs at).
    source : str
        Where it came from: ``"--fps"``, ``"camera file <path>"`` (with its own source) or ``"container"``.
    container_fps : float
        What the movie's container declares (0 if nothing).
    note : str
        The one line a user is told when the container's rate is not the one used ("" otherwise).
    """

    fps: float
    source: str
    container_fps: float
    note: str = ""

    def as_dict(self) -> dict:
        return {"fps": self.fps, "source": self.source, "container_fps": self.container_fps, "note": self.note}


def resolve_frame_rate(
    film: str, container_fps: float, given_fps: float | None = None, camera_fps: float | None = None, camera_source: str = ""
) -> FrameRate:
    """The camera's frame rate for a film: ``--fps`` over the camera file's over the container's.

    A digitized 16 mm film plays at a video rate (29.97, 25, 24 frames/s), one film frame per video
    frame, whatever the camera ran at (PA-1's: 200 frames/s): taking the container's rate then counts
    film time 6.7x too slowly. So a container at a video rate is never taken for the camera's rate:
    with nothing else known, it is an error asking for ``--fps``.

    Raises
    ------
    DrogueError
        No rate from ``--fps`` or the camera file, and a container at a video rate (or none).
    """

    def differs(a: float, b: float) -> bool:
        return b > 0 and abs(a - b) > 1e-3 * a

    if given_fps is not None:
        if not given_fps > 0:
            raise DrogueError(f"--fps {given_fps:g}: must be > 0 (the camera's frames per second)")
        note = f"container {container_fps:g} frames/s, --fps {given_fps:g}: using --fps" if differs(given_fps, container_fps) else ""
        return FrameRate(float(given_fps), "--fps", container_fps, note)
    if camera_fps:
        note = f"container {container_fps:g} frames/s, camera {camera_fps:g}: using the camera's" if differs(camera_fps, container_fps) else ""
        return FrameRate(float(camera_fps), f"camera file {camera_source}".strip(), container_fps, note)
    if not container_fps > 0:
        raise DrogueError(f"{film}: the container gives no frame rate and the camera file none: pass --fps (the camera's frames per second)")
    if is_video_rate(container_fps):
        raise DrogueError(
            f"{film}: the container plays at {container_fps:g} frames/s, a video rate, and the camera file does not say "
            "how fast the camera ran: pass --fps (the camera's frames per second; PA-1's: 200)"
        )
    return FrameRate(float(container_fps), "container", container_fps)

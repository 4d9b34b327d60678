"""A manual verification session: the sampled frames of a film, the clicks made on them, and what they measure.

Every click is an event appended to a journal (``<run>.clicks.jsonl``, one JSON line each,
flushed and synced to disk before the click is acknowledged), so a server killed with
``kill -9`` loses nothing: the state is the journal replayed. Appends from several browser
tabs are serialized by a lock in the one server, and only one server may hold a session
(an exclusive ``flock`` on ``<run>.verify.lock``, which the kernel releases when its holder
dies, however it dies).

Events (``kind``): ``vent`` (a vent's centre), ``rim`` (a point on the canopy's rim, for
its inflated diameter in the frame), ``not_visible`` (the chute cannot be seen), ``undo``
(takes back the frame's latest event still standing). A later ``vent`` or ``not_visible``
of the same chute on the same frame replaces an earlier one. Pixels are stored as clicked,
with the view they were clicked on (``undistorted``: the ideal pinhole view with the same
K; ``raw``: the film as it is).
"""

from __future__ import annotations

import datetime as dt
import json
import os
import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from drogue.camera import Camera, pixels_to_undistorted_pixels, undistorted_pixels_to_pixels
from drogue.errors import DrogueError

KINDS = ("vent", "rim", "not_visible", "undo")
VIEWS = ("undistorted", "raw")


@dataclass
class ChuteMarks:
    """What a frame's clicks say of one chute."""

    vent: tuple[float, float, str] | None = None  # u, v as clicked, and the view
    not_visible: bool = False
    rim: list[tuple[float, float, str]] = field(default_factory=list)

    @property
    def done(self) -> bool:
        return self.vent is not None or self.not_visible


def replay(events: list[dict], chutes: tuple[str, ...]) -> dict[int, dict[str, ChuteMarks]]:
    """The marks on each frame after the events in order (an ``undo`` takes back the frame's latest standing event)."""
    stacks: dict[int, list[dict]] = {}
    for event in events:
        frame = int(event["frame"])
        if event["kind"] == "undo":
            if stacks.get(frame):
                stacks[frame].pop()
        else:
            stacks.setdefault(frame, []).append(event)
    state: dict[int, dict[str, ChuteMarks]] = {}
    for frame, stack in stacks.items():
        marks = {c: ChuteMarks() for c in chutes}
        for event in stack:
            m = marks[event["chute"]]
            if event["kind"] == "vent":
                m.vent, m.not_visible = (float(event["u_px"]), float(event["v_px"]), event["view"]), False
            elif event["kind"] == "not_visible":
                m.vent, m.not_visible = None, True
            elif event["kind"] == "rim":
                m.rim.append((float(event["u_px"]), float(event["v_px"]), event["view"]))
        state[frame] = marks
    return state


class Journal:
    """The session's append-only click journal (``<run>.clicks.jsonl``)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._lock = threading.Lock()
        self.events = self._read()

    def _read(self) -> list[dict]:
        if not self.path.exists():
            return []
        events = []
        lines = self.path.read_bytes().split(b"\n")
        for number, line in enumerate(lines, start=1):
            if not line.strip():
                continue
            try:
                events.append(json.loads(line))
            except json.JSONDecodeError:
                if number == len(lines) or (number == len(lines) - 1 and not lines[-1].strip()):
                    break  # the last line, cut off by a crash mid-write: the clicks before it stand
                raise DrogueError(f"{self.path}: line {number} is not a click event (the journal is damaged)") from None
        return events

    def append(self, event: dict) -> dict:
        """Append one validated event, flushed and synced before it returns; its sequence number is set here."""
        with self._lock:
            event = dict(event, seq=len(self.events) + 1, time_utc=dt.datetime.now(dt.UTC).isoformat(timespec="milliseconds"))
            line = (json.dumps(event, allow_nan=False) + "\n").encode()
            with open(self.path, "ab") as f:
                f.write(line)
                f.flush()
                os.fsync(f.fileno())
            self.events.append(event)
            return event


class SessionLock:
    """The one server of a session: an exclusive ``flock`` on ``<run>.verify.lock`` (released by the kernel when the
    holder dies). The file records the holder's pid and URL, for the message a second server gets."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._file = None

    def acquire(self, url: str) -> None:
        import fcntl  # POSIX's file locks, imported where used

        handle = open(self.path, "a+")
        os.chmod(self.path, 0o600)  # it holds the page's URL and so its token
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "another process"
            handle.close()
            raise DrogueError(f"{self.path}: a verify server already holds this session ({holder}); open it there, or stop it first") from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"pid {os.getpid()}, {url}")
        handle.flush()
        self._file = handle

    def release(self) -> None:
        if self._file is not None:
            import fcntl  # POSIX's file locks, imported where used

            fcntl.flock(self._file, fcntl.LOCK_UN)
            self._file.close()
            self._file = None


def to_both(camera: Camera, u: float, v: float, view: str) -> tuple[NDArray, NDArray]:
    """A clicked point as (film pixels, undistorted pixels)."""
    p = np.array([u, v], float)
    if view == "undistorted":
        return undistorted_pixels_to_pixels(camera, p), p
    return p, pixels_to_undistorted_pixels(camera, p)


def validate_event(event: dict, frames: list[int], chutes: tuple[str, ...], size: tuple[int, int]) -> dict:
    """A click event from a browser or a CSV, checked: one line naming the field at fault."""
    try:
        kind = str(event.get("kind", "vent"))
        frame = int(event["frame"])
    except (KeyError, TypeError, ValueError):
        raise DrogueError("a click needs a frame number") from None
    if kind not in KINDS:
        raise DrogueError(f"frame {frame}: unknown click kind {kind!r} (one of {', '.join(KINDS)})")
    if frame not in frames:
        raise DrogueError(f"frame {frame} is not one of the session's sampled frames")
    out = {"frame": frame, "kind": kind, "client": str(event.get("client", ""))[:64]}
    if kind == "undo":
        return out
    chute = str(event.get("chute", ""))
    if chute not in chutes:
        raise DrogueError(f"frame {frame}: unknown chute {chute!r} (the vehicle's: {', '.join(chutes)})")
    out["chute"] = chute
    if kind == "not_visible":
        return out
    view = str(event.get("view", "undistorted"))
    if view not in VIEWS:
        raise DrogueError(f"frame {frame}: unknown view {view!r} (undistorted or raw)")
    try:
        u, v = float(event["u_px"]), float(event["v_px"])
    except (KeyError, TypeError, ValueError):
        raise DrogueError(f"frame {frame}: a {kind} click needs u_px and v_px") from None
    width, height = size
    if not (np.isfinite(u) and np.isfinite(v) and -0.5 <= u <= width - 0.5 and -0.5 <= v <= height - 0.5):
        raise DrogueError(f"frame {frame}: the click ({u:.1f}, {v:.1f}) is outside the {width}x{height} image")
    return out | {"view": view, "u_px": u, "v_px": v}

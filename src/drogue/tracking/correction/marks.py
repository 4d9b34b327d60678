"""Hand marks on a film: a vent's position on a frame, given by a person (the verify page's correction mode, or any
tool), that the tracker must pass through (``track --marks``; the re-track is :mod:`drogue.tracking.correction.correct`).

A marks file is CSV: ``frame``, ``chute`` (the vehicle's name, or its number from 1), ``u_px``, ``v_px`` on the
film's own pixels (distorted, OpenCV's pixel centres), and optionally ``sigma_px``, the mark's uncertainty
(default :data:`MARK_SIGMA_PX`). Lines starting with ``#`` are comments.
"""

from __future__ import annotations

import io
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

import pandas as pd

from drogue.atomic import write_atomic
from drogue.errors import DrogueError

#: A careful click on a magnified frame: where the vent's centre is, to half a pixel (1-sigma), pixels.
MARK_SIGMA_PX = 0.5

COLUMNS = ("frame", "chute", "u_px", "v_px", "sigma_px")


@dataclass(frozen=True, order=True)
class Mark:
    """One chute's vent on one frame, placed by hand.

    Attributes
    ----------
    frame : int
        Film frame number (from 0).
    chute : str
        The chute's name in the vehicle file.
    u_px, v_px : float
        The vent's centre on the film as it is (distorted pixels).
    sigma_px : float
        The mark's uncertainty (1-sigma, per axis), pixels.
    """

    frame: int
    chute: str
    u_px: float
    v_px: float
    sigma_px: float = MARK_SIGMA_PX

    def as_dict(self) -> dict:
        return asdict(self)


def read_marks(path: str | os.PathLike, chutes: tuple[str, ...], frame_count: int | None = None, size: tuple[int, int] | None = None) -> list[Mark]:
    """The marks of a CSV file, checked: a one-line error naming the file, the row and the field at fault.

    Parameters
    ----------
    chutes : tuple of str
        The vehicle's chute names (a mark may give a chute's number from 1 instead).
    frame_count : int, optional
        The film's frames: a mark past them is refused.
    size : (width, height), optional
        The film's size in pixels: a mark outside it is refused.
    """
    path = Path(path)
    try:
        table = pd.read_csv(path, comment="#", skipinitialspace=True, dtype={"chute": str})
    except FileNotFoundError:
        raise DrogueError(f"{path}: marks file not found") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise DrogueError(f"{path}: not a readable marks CSV ({str(exc).splitlines()[0]})") from None
    missing = [c for c in COLUMNS[:4] if c not in table.columns]
    if missing:
        raise DrogueError(f"{path}: column '{missing[0]}' is missing (frame, chute, u_px, v_px[, sigma_px])")
    marks: list[Mark] = []
    seen: dict[tuple[int, str], int] = {}
    for row, record in enumerate(table.to_dict(orient="records"), start=2):  # row 1 is the header
        mark = _mark(record, chutes, f"{path}: row {row}")
        if frame_count is not None and mark.frame >= frame_count:
            raise DrogueError(f"{path}: row {row}: frame {mark.frame} is past the film's last ({frame_count - 1})")
        if size is not None and not (-0.5 <= mark.u_px <= size[0] - 0.5 and -0.5 <= mark.v_px <= size[1] - 0.5):
            raise DrogueError(f"{path}: row {row}: ({mark.u_px:.1f}, {mark.v_px:.1f}) is outside the {size[0]}x{size[1]} film")
        key = (mark.frame, mark.chute)
        if key in seen:
            raise DrogueError(f"{path}: row {row}: {mark.chute} on frame {mark.frame} is marked twice (rows {seen[key]} and {row})")
        seen[key] = row
        marks.append(mark)
    return sorted(marks)


def _mark(record: dict, chutes: tuple[str, ...], where: str) -> Mark:
    try:
        frame_value = float(record["frame"])
    except (TypeError, ValueError):
        raise DrogueError(f"{where}: frame {record['frame']!r} is not a frame number") from None
    if not math.isfinite(frame_value) or frame_value != int(frame_value) or frame_value < 0:
        raise DrogueError(f"{where}: frame {record['frame']!r} is not a frame number")
    chute = str(record["chute"]).strip()
    if chute not in chutes:
        if chute.isdigit() and 1 <= int(chute) <= len(chutes):
            chute = chutes[int(chute) - 1]
        else:
            raise DrogueError(f"{where}: unknown chute {chute!r} (the vehicle's: {', '.join(chutes)}, or 1..{len(chutes)})")
    values = {}
    for name in ("u_px", "v_px", "sigma_px"):
        raw = record.get(name, MARK_SIGMA_PX if name == "sigma_px" else None)
        if name == "sigma_px" and isinstance(raw, float) and math.isnan(raw):
            raw = MARK_SIGMA_PX
        try:
            values[name] = float(raw)
        except (TypeError, ValueError):
            raise DrogueError(f"{where}: {name} {raw!r} is not a number") from None
        if not math.isfinite(values[name]):
            raise DrogueError(f"{where}: {name} is empty or not finite")
    if values["sigma_px"] <= 0:
        raise DrogueError(f"{where}: sigma_px {values['sigma_px']} must be positive")
    return Mark(int(frame_value), chute, values["u_px"], values["v_px"], values["sigma_px"])


def marks_csv(marks: list[Mark]) -> str:
    """The marks as a marks file's text."""
    out = io.StringIO()
    out.write(",".join(COLUMNS) + "\n")
    for m in sorted(marks):
        out.write(f"{m.frame},{m.chute},{m.u_px:.3f},{m.v_px:.3f},{m.sigma_px:.3f}\n")
    return out.getvalue()


def write_marks(path: str | os.PathLike, marks: list[Mark]) -> Path:
    """Write a marks file atomically (an earlier one is replaced only by a whole new one)."""
    return write_atomic(path, marks_csv(marks))


def marks_from_records(records: list[dict]) -> list[Mark]:
    """Marks as a run file's metadata holds them (:meth:`Mark.as_dict`)."""
    return sorted(Mark(int(r["frame"]), str(r["chute"]), float(r["u_px"]), float(r["v_px"]), float(r["sigma_px"])) for r in records)

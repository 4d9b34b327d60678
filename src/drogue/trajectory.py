"""A best-estimated trajectory (BET): the capsule's altitude and ground-relative velocity on BET.

The file is a CSV with a header: ``time_s`` (BET, seconds of day; or ``bet`` as ``HH:MM:SS.sss``),
``altitude_m``, ``velocity_east_m_s``, ``velocity_north_m_s``, ``velocity_up_m_s`` (the simulator's
frame E, docs/conventions.md), in any sampling; other columns are ignored. It pins what the
drogue angles cannot: the start's altitude and velocity.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from drogue.errors import DrogueError
from drogue.timebase import format_clock, parse_clock

COLUMNS = ("altitude_m", "velocity_east_m_s", "velocity_north_m_s", "velocity_up_m_s")


@dataclass(frozen=True)
class Trajectory:
    """The capsule's altitude and velocity on BET (N samples, increasing).

    Attributes
    ----------
    bet_s : ndarray (N,)
        BET, seconds of day.
    altitude_m : ndarray (N,)
    velocity_m_s : ndarray (3, N)
        Ground-relative velocity, east, north, up, m/s.
    source : str
    """

    bet_s: NDArray[np.float64]
    altitude_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    source: str = ""

    def at(self, bet_s: float) -> tuple[float, tuple[float, float, float]]:
        """Altitude (m) and velocity (m/s, E) at a BET, interpolated linearly.

        Raises
        ------
        DrogueError
            A BET outside the trajectory's span (naming both).
        """
        if not self.bet_s[0] - 1e-6 <= bet_s <= self.bet_s[-1] + 1e-6:
            raise DrogueError(f"{self.source}: covers BET {format_clock(self.bet_s[0])}..{format_clock(self.bet_s[-1])}, not {format_clock(bet_s)}")
        velocity = tuple(float(np.interp(bet_s, self.bet_s, self.velocity_m_s[i])) for i in range(3))
        return float(np.interp(bet_s, self.bet_s, self.altitude_m)), velocity  # type: ignore[return-value]


def read_trajectory(path: str | os.PathLike) -> Trajectory:
    """Read a trajectory CSV (the module's docstring says its columns).

    Raises
    ------
    DrogueError
        One line naming the file and the column or row at fault.
    """
    path = Path(path)
    try:
        table = pd.read_csv(path)
    except FileNotFoundError:
        raise DrogueError(f"{path}: trajectory file not found") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise DrogueError(f"{path}: not a CSV trajectory ({str(exc).splitlines()[0]})") from None
    missing = [c for c in COLUMNS if c not in table.columns]
    if missing or not ({"time_s", "bet"} & set(table.columns)):
        need = ", ".join(([] if {"time_s", "bet"} & set(table.columns) else ["time_s (or bet)"]) + missing)
        raise DrogueError(f"{path}: trajectory column(s) missing: {need} (expected time_s or bet, {', '.join(COLUMNS)})")
    if "time_s" in table.columns:
        bet = pd.to_numeric(table.time_s, errors="coerce").to_numpy(float)
    else:
        try:
            bet = np.array([parse_clock(str(v)) for v in table.bet])
        except ValueError as exc:
            raise DrogueError(f"{path}: column bet: {exc}") from None
    values = {}
    for name in ("time_s", *COLUMNS):
        column = bet if name == "time_s" else pd.to_numeric(table[name], errors="coerce").to_numpy(float)
        bad = np.nonzero(~np.isfinite(column))[0]
        if bad.size:
            raise DrogueError(f"{path}: row {bad[0] + 2}: {name if name != 'time_s' or 'time_s' in table.columns else 'bet'} is not a number")
        values[name] = column
    if bet.size < 2 or np.any(np.diff(bet) <= 0):
        row = int(np.argmax(np.diff(bet) <= 0)) + 3 if bet.size >= 2 else 2
        raise DrogueError(f"{path}: row {row}: BET must increase (at least 2 rows)")
    velocity = np.stack([values["velocity_east_m_s"], values["velocity_north_m_s"], values["velocity_up_m_s"]])
    return Trajectory(bet_s=bet, altitude_m=values["altitude_m"], velocity_m_s=velocity, source=str(path))

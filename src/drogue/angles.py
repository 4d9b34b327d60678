"""The drogue-angle convention: body-frame directions <-> pitch and yaw.

docs/conventions.md fixes it, after the reference paper's equations 17 and 18:

* ``d`` is the unit vector from a drogue's attach point toward its canopy, in the
  capsule body frame B (x_B along the symmetry axis toward the apex and the
  drogues);
* pitch ``phi = atan2(d_z, d_x)``, yaw ``xi = atan2(d_y, d_x)``, in degrees;
* the *effective* drogue is the normalized mean of the chutes' unit vectors (the
  paper's average tension vector).

Everything here is vectorized over leading dimensions and does no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from numpy.typing import ArrayLike, NDArray

from drogue.errors import DrogueError
from drogue.timebase import format_clock

if TYPE_CHECKING:
    import pandas as pd


def direction_to_angles(direction_b: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pitch and yaw of body-frame directions.

    Parameters
    ----------
    direction_b : array_like, shape (..., 3)
        Directions in the body frame B (need not be unit length).

    Returns
    -------
    pitch_deg, yaw_deg : ndarray, shape (...)
        ``atan2(d_z, d_x)`` and ``atan2(d_y, d_x)`` in degrees.
    """
    d = np.asarray(direction_b, dtype=np.float64)
    if d.shape[-1:] != (3,):
        raise ValueError(f"direction_b must have shape (..., 3), got {d.shape}")
    pitch_deg = np.degrees(np.arctan2(d[..., 2], d[..., 0]))
    yaw_deg = np.degrees(np.arctan2(d[..., 1], d[..., 0]))
    return pitch_deg, yaw_deg


def angles_to_direction(pitch_deg: ArrayLike, yaw_deg: ArrayLike) -> NDArray[np.float64]:
    """Unit body-frame direction with the given pitch and yaw.

    The inverse of :func:`direction_to_angles` for ``|pitch|, |yaw| < 90`` deg
    (the direction then has ``d_x > 0``): ``d ~ (1, tan(yaw), tan(pitch))``.

    Parameters
    ----------
    pitch_deg, yaw_deg : array_like, shape (...)
        Pitch and yaw in degrees; they broadcast against each other.

    Returns
    -------
    ndarray, shape (..., 3)
        Unit vectors in the body frame B.
    """
    phi = np.radians(np.asarray(pitch_deg, dtype=np.float64))
    xi = np.radians(np.asarray(yaw_deg, dtype=np.float64))
    phi, xi = np.broadcast_arrays(phi, xi)
    # (cos phi cos xi, cos phi sin xi, sin phi cos xi) has d_z/d_x = tan phi and
    # d_y/d_x = tan xi, and stays finite at +-90 deg where tan does not.
    d = np.stack([np.cos(phi) * np.cos(xi), np.cos(phi) * np.sin(xi), np.sin(phi) * np.cos(xi)], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def effective_direction(*directions_b: ArrayLike) -> NDArray[np.float64]:
    """The effective drogue: the normalized mean of the chutes' unit vectors.

    Parameters
    ----------
    *directions_b : array_like, shape (..., 3)
        One body-frame direction array per chute (normalized here first).

    Returns
    -------
    ndarray, shape (..., 3)
        Unit vectors of the average tension direction. NaN where any chute is NaN.
    """
    if not directions_b:
        raise ValueError("effective_direction needs at least one chute direction")
    units = [np.asarray(d, dtype=np.float64) for d in directions_b]
    units = [d / np.linalg.norm(d, axis=-1, keepdims=True) for d in units]
    mean = np.mean(np.stack(units, axis=0), axis=0)
    return mean / np.linalg.norm(mean, axis=-1, keepdims=True)


# --- angle series ---------------------------------------------------------------------------


#: What produced a series (for labels and messages): the tracker, the simulator, a Monte Carlo's
#: median, manual clicks, a table from elsewhere (a CSV), the synthetic film's truth.
SERIES_KINDS = ("tracked", "simulated", "monte_carlo", "manual", "table", "truth")


@dataclass(frozen=True)
class AngleSeries:
    """Drogue angles against BET: what tracking measures, simulation predicts, a person
    clicks and the synthetic film generator renders; the one series type between stages.

    Samples that were not measured (a lost vent, a gap in a table) are NaN: readers
    keep them so that every consumer can count what it leaves out.

    Attributes
    ----------
    bet_s : ndarray, shape (N,)
        BET, seconds of day, strictly increasing.
    pitch_deg, yaw_deg : ndarray, shape (C, N)
        Per-chute pitch and yaw, degrees; C may be 0 (a table of the effective drogue only).
    chute_names : tuple of str, length C
    source : str
        Where the series came from (file path or generator), for messages.
    effective_pitch_deg, effective_yaw_deg : ndarray, shape (N,), optional
        The effective drogue's (the normalized mean direction of the chutes'); computed
        from the chutes when not given. NaN where any chute is NaN.
    kind : str
        One of :data:`SERIES_KINDS`, or "" when unknown.
    partial_reason : str
        Why the run file it came from is partial (a decode fault, Ctrl-C), or "".
    """

    bet_s: NDArray[np.float64]
    pitch_deg: NDArray[np.float64]
    yaw_deg: NDArray[np.float64]
    chute_names: tuple[str, ...]
    source: str = ""
    effective_pitch_deg: NDArray[np.float64] | None = None
    effective_yaw_deg: NDArray[np.float64] | None = None
    kind: str = ""
    partial_reason: str = ""

    def __post_init__(self) -> None:
        n = np.shape(self.bet_s)[0]
        c = len(self.chute_names)
        for name in ("pitch_deg", "yaw_deg"):
            if np.shape(getattr(self, name)) != (c, n):
                raise ValueError(f"AngleSeries.{name} must have shape (chutes, samples) = ({c}, {n}), got {np.shape(getattr(self, name))}")
        if self.kind and self.kind not in SERIES_KINDS:
            raise ValueError(f"AngleSeries.kind must be one of {SERIES_KINDS}, got {self.kind!r}")
        if (self.effective_pitch_deg is None) != (self.effective_yaw_deg is None):
            raise ValueError("AngleSeries: give both effective_pitch_deg and effective_yaw_deg, or neither")
        if self.effective_pitch_deg is None:
            if c == 0:
                raise ValueError("AngleSeries: a series without chutes needs effective_pitch_deg and effective_yaw_deg")
            with np.errstate(invalid="ignore"):
                pitch, yaw = direction_to_angles(effective_direction(*self.directions_b))
            object.__setattr__(self, "effective_pitch_deg", pitch)
            object.__setattr__(self, "effective_yaw_deg", yaw)
        for name in ("effective_pitch_deg", "effective_yaw_deg"):
            value = np.asarray(getattr(self, name), dtype=np.float64)
            if value.shape != (n,):
                raise ValueError(f"AngleSeries.{name} must have shape ({n},), got {value.shape}")
            object.__setattr__(self, name, value)

    @property
    def directions_b(self) -> NDArray[np.float64]:
        """Unit riser directions, shape (C, N, 3)."""
        return angles_to_direction(self.pitch_deg, self.yaw_deg)

    def axis(self, name: str, chute: str | None = None) -> NDArray[np.float64]:
        """One angle: ``name`` "pitch" or "yaw", of ``chute`` (None: the effective drogue), shape (N,)."""
        if name not in ("pitch", "yaw"):
            raise ValueError(f"axis must be 'pitch' or 'yaw', got {name!r}")
        if chute is None:
            return self.effective_pitch_deg if name == "pitch" else self.effective_yaw_deg
        c = self.chute_names.index(chute)
        return (self.pitch_deg if name == "pitch" else self.yaw_deg)[c]

    @property
    def label(self) -> str:
        """A short name for legends and tables: the kind and the file's stem."""
        stem = Path(self.source).stem if self.source else ""
        return " ".join(part for part in (self.kind, stem) if part) or "series"

    def check(self, max_gap_factor: float = 1.5) -> None:
        """Refuse a series that would make silently wrong results where every sample is
        needed (a film rendered from it).

        Raises
        ------
        DrogueError
            Naming the source and the sample: no per-chute angles, NaN or infinite
            angles, BET not strictly increasing, or a gap (a step longer than
            ``max_gap_factor`` times the median step).
        """
        where = self.source or "angle series"
        if not self.chute_names:
            raise DrogueError(f"{where}: no per-chute columns (<chute>_pitch_deg, <chute>_yaw_deg), e.g. chute1_pitch_deg")
        if self.bet_s.size < 2:
            raise DrogueError(f"{where}: an angle series needs at least 2 samples, got {self.bet_s.size}")
        if not np.all(np.isfinite(self.bet_s)):
            i = int(np.nonzero(~np.isfinite(self.bet_s))[0][0])
            raise DrogueError(f"{where}: sample {i}: time is not a finite number")
        for c, chute in enumerate(self.chute_names):
            for name in ("pitch_deg", "yaw_deg"):
                bad = np.nonzero(~np.isfinite(getattr(self, name)[c]))[0]
                if bad.size:
                    i = int(bad[0])
                    raise DrogueError(f"{where}: {chute}_{name} is missing or NaN at sample {i} (BET {format_clock(self.bet_s[i])})")
        steps = np.diff(self.bet_s)
        if np.any(steps <= 0):
            i = int(np.nonzero(steps <= 0)[0][0]) + 1
            raise DrogueError(f"{where}: time is not strictly increasing at sample {i} (BET {format_clock(self.bet_s[i])})")
        median = float(np.median(steps))
        gaps = np.nonzero(steps > max_gap_factor * median)[0]
        if gaps.size:
            i = int(gaps[0])
            raise DrogueError(
                f"{where}: gap of {steps[i]:.4f} s after BET {format_clock(self.bet_s[i])} (sample {i}; the series' step is {median:.4f} s)"
            )

    def at(self, bet_s: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Per-chute pitch and yaw interpolated (cubic spline) at the given BETs, shape (C, M) each.

        For a series that passed :meth:`check` (no NaN, no gap).

        Raises
        ------
        DrogueError
            If any requested time lies outside the series.
        """
        from scipy.interpolate import CubicSpline  # scipy at first use: not in every command's start

        t = np.asarray(bet_s, dtype=np.float64)
        lo, hi = self.bet_s[0], self.bet_s[-1]
        if t.size and (t.min() < lo - 1e-9 or t.max() > hi + 1e-9):
            raise DrogueError(
                f"{self.source or 'angle series'}: covers BET {format_clock(lo)}..{format_clock(hi)}, "
                f"but {format_clock(t.min())}..{format_clock(t.max())} is needed"
            )
        pitch = CubicSpline(self.bet_s, self.pitch_deg, axis=1)(t)
        yaw = CubicSpline(self.bet_s, self.yaw_deg, axis=1)(t)
        return pitch, yaw

    def table(self) -> pd.DataFrame:
        """The series in the interchange form of docs/conventions.md: ``time_s`` (BET seconds of day),
        ``pitch_deg``, ``yaw_deg`` (effective), then ``<chute>_pitch_deg``, ``<chute>_yaw_deg``."""
        table = {"time_s": self.bet_s, "pitch_deg": self.effective_pitch_deg, "yaw_deg": self.effective_yaw_deg}
        for c, name in enumerate(self.chute_names):
            table[f"{name}_pitch_deg"] = self.pitch_deg[c]
            table[f"{name}_yaw_deg"] = self.yaw_deg[c]
        return pd.DataFrame(table)


# --- camera rays -> attach-point directions --------------------------------------------------


def ray_to_riser_direction(
    camera_position_m: ArrayLike, ray_b: ArrayLike, attach_point_m: ArrayLike, trailing_distance_m: float
) -> NDArray[np.float64]:
    """Riser direction from the attach point, for a vent seen along a camera ray.

    The vent lies on the camera ray ``c + s r`` and at ``trailing_distance_m`` from
    the attach point ``a``; the far intersection of the ray with that sphere is
    the vent, and ``d = (vent - a) / L``. The paper (limitation 3) took ``d = r``.

    Parameters
    ----------
    camera_position_m : array_like, shape (3,)
        Camera position in B, metres.
    ray_b : array_like, shape (..., 3)
        Unit camera rays in B.
    attach_point_m : array_like, shape (3,)
    trailing_distance_m : float

    Returns
    -------
    ndarray, shape (..., 3)
        Unit riser directions; NaN where the ray misses the sphere.
    """
    c = np.asarray(camera_position_m, dtype=np.float64)
    a = np.asarray(attach_point_m, dtype=np.float64)
    r = np.asarray(ray_b, dtype=np.float64)
    r = r / np.linalg.norm(r, axis=-1, keepdims=True)
    offset = c - a
    b = np.sum(r * offset, axis=-1)
    disc = b * b - (np.dot(offset, offset) - trailing_distance_m**2)
    with np.errstate(invalid="ignore"):
        s = -b + np.sqrt(disc)
    vent = c + s[..., None] * r
    return (vent - a) / trailing_distance_m


def angle_between_deg(a: ArrayLike, b: ArrayLike) -> NDArray[np.float64]:
    """The angle between unit vectors ``a`` and ``b`` (..., 3), degrees, shape (...)."""
    return np.degrees(np.arccos(np.clip(np.sum(np.asarray(a) * np.asarray(b), axis=-1), -1.0, 1.0)))


def range_to_riser_length(
    camera_position_m: ArrayLike, riser_direction_b: ArrayLike, attach_point_m: ArrayLike, trailing_distance_m: float, range_m: ArrayLike
) -> NDArray[np.float64]:
    """Attach point to vent, for a vent seen at a measured range.

    The vent direction a tracker reports (``riser_direction_b``) put the vent at ``trailing_distance_m`` from the
    attach point (:func:`ray_to_riser_direction`); the camera ray through it is the one the vent was seen on. The
    vent at ``range_m`` along that ray lies ``|c + range r - a|`` from the attach point.

    Parameters
    ----------
    camera_position_m, attach_point_m : array_like, shape (3,)
        In B, metres.
    riser_direction_b : array_like, shape (..., 3)
        Unit riser directions as reported at the trailing distance.
    trailing_distance_m : float
    range_m : array_like, shape (...)
        Camera to vent, metres.

    Returns
    -------
    ndarray, shape (...)
        The riser's length, metres (NaN where the range is).
    """
    c = np.asarray(camera_position_m, dtype=np.float64)
    a = np.asarray(attach_point_m, dtype=np.float64)
    d = np.asarray(riser_direction_b, dtype=np.float64)
    ray = a + trailing_distance_m * d - c
    ray = ray / np.linalg.norm(ray, axis=-1, keepdims=True)
    vent = c + np.asarray(range_m, dtype=np.float64)[..., None] * ray
    return np.linalg.norm(vent - a, axis=-1)


# --- canopy series ---------------------------------------------------------------------------


#: The per-chute quantities of a :class:`CanopySeries`, with their units.
CANOPY_QUANTITIES = {
    "range_m": "m",
    "riser_length_m": "m",
    "axis_pitch_deg": "deg",
    "axis_yaw_deg": "deg",
    "axis_from_riser_deg": "deg",
}


@dataclass(frozen=True)
class CanopySeries:
    """Each canopy's own state against BET: what ``track --canopy`` measures, the simulator predicts and a synthetic
    film's truth states, beside the vent directions of an :class:`AngleSeries`.

    Attributes
    ----------
    bet_s : ndarray, shape (N,)
        BET, seconds of day, strictly increasing.
    quantities : dict of str to ndarray, shape (C, N)
        Some of :data:`CANOPY_QUANTITIES`: ``range_m`` (camera to vent, m), ``riser_length_m`` (attach point to
        vent, m), ``axis_pitch_deg``/``axis_yaw_deg`` (the canopy's axis in B, the vent's angle convention) and
        ``axis_from_riser_deg`` (the axis's angle from the riser line). NaN where not measured.
    chute_names : tuple of str, length C
    source : str
    kind : str
        One of :data:`SERIES_KINDS`, or "".
    """

    bet_s: NDArray[np.float64]
    quantities: dict[str, NDArray[np.float64]]
    chute_names: tuple[str, ...]
    source: str = ""
    kind: str = ""

    def __post_init__(self) -> None:
        shape = (len(self.chute_names), np.shape(self.bet_s)[0])
        for name, values in self.quantities.items():
            if name not in CANOPY_QUANTITIES:
                raise ValueError(f"CanopySeries: unknown quantity {name!r} (choose from {', '.join(CANOPY_QUANTITIES)})")
            if np.shape(values) != shape:
                raise ValueError(f"CanopySeries.{name} must have shape (chutes, samples) = {shape}, got {np.shape(values)}")

    def axis_b(self, chute: int) -> NDArray[np.float64]:
        """The canopy axis of chute index ``chute`` as unit vectors in B, shape (N, 3)."""
        return angles_to_direction(self.quantities["axis_pitch_deg"][chute], self.quantities["axis_yaw_deg"][chute])

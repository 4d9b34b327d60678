"""The compiled kernel's Python side: scenarios packed into its columns, its output grid, a batch split
over threads, and its outputs named.

:mod:`drogue.simulate.kernel` owns the columns (its docstring has them); this module writes each
scenario's numbers into them by name, so that the two cannot drift apart.
"""

from __future__ import annotations

import math
import os
import sys
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import NDArray

from drogue.errors import DrogueError
from drogue.scenario import Scenario
from drogue.simulate.kernel import (
    ADDED_MASS,
    AIR_VOLUME,
    ALIGN,
    ALTITUDE,
    AREA,
    ARM,
    ATTACH,
    ATTITUDE,
    CANOPY_MASS,
    CDS,
    CHUTE_COLUMNS,
    CHUTES,
    DAMPING,
    DENSITY,
    FACTORS,
    FLOWN,
    GRAVITY,
    GROUND,
    GUST,
    INERTIA,
    LENGTH,
    MASS,
    MODEL_CODES,
    MRP,
    NOT_FINITE,
    QUATERNION,
    RATE,
    RATES,
    RISER_TOO_SOFT,
    STIFFNESS,
    TRAIL,
    VELOCITY,
    WAKE,
    WIND,
    fly_runs,
)

# --- scenarios packed ----------------------------------------------------------------------


@dataclass(frozen=True)
class Packed:
    """Runs as the kernel reads them (:mod:`drogue.simulate.kernel` has the layout).

    Attributes
    ----------
    parameters : ndarray (N, CHUTES + C * CHUTE_COLUMNS)
    aoa_deg : ndarray (K,)
    aero : ndarray (N, 4, K)
        ca, cn, cm, cmq per run.
    profile : ndarray (N, 3, P)
        The wind profile: altitude m, east and north m/s (P = 0: none).
    schedule : ndarray (N, C, 2, S)
        Each chute's CdS fraction schedule: time s, fraction.
    schedule_length : ndarray (C,) of int64
        Its rows per chute (0: none).
    """

    parameters: NDArray[np.float64]
    aoa_deg: NDArray[np.float64]
    aero: NDArray[np.float64]
    profile: NDArray[np.float64]
    schedule: NDArray[np.float64]
    schedule_length: NDArray[np.int64]


def _row(s: Scenario) -> list[float]:
    """A scenario's numbers, each in its kernel column."""
    row = [0.0] * (CHUTES + CHUTE_COLUMNS * len(s.chutes))
    row[MASS] = s.mass_kg
    row[INERTIA : INERTIA + 3] = s.inertia_kg_m2.tolist()
    row[AREA], row[LENGTH] = s.reference_area_m2, s.reference_length_m
    row[MRP : MRP + 3] = s.aero.moment_reference_point_m.tolist()
    row[FACTORS : FACTORS + 4] = s.aero_factors
    row[GRAVITY] = s.gravity_m_s2
    row[DENSITY] = math.nan if s.density_kg_m3 is None else s.density_kg_m3
    row[WIND : WIND + 3] = s.wind_m_s.tolist()
    row[GUST : GUST + 5] = [math.nan] * 5 if s.gust is None else [s.gust[0], s.gust[1], *s.gust[2].tolist()]
    row[ALTITUDE] = s.altitude_m
    row[VELOCITY : VELOCITY + 3] = s.velocity_m_s.tolist()
    row[ATTITUDE : ATTITUDE + 3] = s.drogue_pitch_deg, s.drogue_yaw_deg, s.roll_deg
    row[RATES : RATES + 3] = s.body_rates_rad_s.tolist()
    for i, c in enumerate(s.chutes):
        b = CHUTES + CHUTE_COLUMNS * i
        row[b + ATTACH : b + ATTACH + 3] = c.attach_point_m.tolist()
        row[b + ARM], row[b + CDS], row[b + WAKE] = c.attach_arm_m, c.cds_m2, c.wake_q_ratio
        row[b + CANOPY_MASS], row[b + AIR_VOLUME], row[b + ADDED_MASS] = c.mass_kg, c.enclosed_air_m3, c.added_mass_coefficient
        row[b + STIFFNESS], row[b + DAMPING] = c.riser_stiffness_n_per_m, c.riser_damping_n_s_per_m
        row[b + TRAIL], row[b + ALIGN] = c.trailing_distance_m, c.legacy_alignment
    return row


def _schedule_rows(s: Scenario) -> tuple[int, ...]:
    return tuple(0 if c.cds_fraction_schedule is None else len(c.cds_fraction_schedule) for c in s.chutes)


def pack(scenarios: list[Scenario], like: Scenario | None = None) -> Packed:
    """Scenarios as the kernel's arrays, their tables shaped as ``like``'s (default: the first's).

    Raises
    ------
    DrogueError
        Runs that differ in a table's shape: the aero tables' angles of attack, the wind profile's rows,
        a chute's inflation schedule's rows.
    """
    first = like or scenarios[0]
    profile_rows = 0 if first.wind_profile is None else len(first.wind_profile)
    lengths = _schedule_rows(first)
    for s in scenarios:
        if not np.array_equal(s.aero.total_aoa_deg, first.aero.total_aoa_deg):
            raise DrogueError("Monte Carlo runs must share the aero tables' angles of attack")
        if (0 if s.wind_profile is None else len(s.wind_profile)) != profile_rows or _schedule_rows(s) != lengths:
            raise DrogueError("Monte Carlo runs must share the wind profile's and the inflation schedules' rows")
    n, chutes = len(scenarios), len(first.chutes)
    parameters = np.array([_row(s) for s in scenarios], dtype=np.float64)
    aero = np.empty((n, 4, len(first.aero.total_aoa_deg)))
    profile = np.zeros((n, 3, profile_rows))
    schedule = np.zeros((n, chutes, 2, max(lengths, default=0)))
    for k, s in enumerate(scenarios):
        a = s.aero
        aero[k] = (a.ca, a.cn, a.cm, a.cmq)
        if profile_rows:
            profile[k] = s.wind_profile.T
        for c, chute in enumerate(s.chutes):
            if lengths[c]:
                schedule[k, c, :, : lengths[c]] = chute.cds_fraction_schedule.T
    return Packed(parameters, np.asarray(first.aero.total_aoa_deg, dtype=np.float64), aero, profile, schedule, np.array(lengths, dtype=np.int64))


# --- the output grid -----------------------------------------------------------------------


@dataclass(frozen=True)
class Grid:
    """Integration steps and output samples, and where each sample falls among the steps.

    Attributes
    ----------
    steps : int
        RK4 steps; the states are known at ``steps + 1`` times k h.
    step_s : float
        h, s.
    time_s : ndarray (T,)
        The output samples, s since the start.
    interval : ndarray (T,) of int64
        The step interval [k h, (k + 1) h] each sample lies in.
    basis : ndarray (T, 4)
        Its cubic Hermite weights: value = b0 y_k + b1 y'_k + b2 y_k+1 + b3 y'_k+1 (the slopes per
        second, ``h`` folded into b1 and b3).
    resample : bool
        False when the samples are the steps themselves.
    """

    steps: int
    step_s: float
    time_s: NDArray[np.float64]
    interval: NDArray[np.int64]
    basis: NDArray[np.float64]
    resample: bool


@lru_cache(maxsize=32)
def output_grid(step_s: float, duration_s: float, output_rate_hz: float) -> Grid:
    """The grid of a scenario's integration and output settings."""
    steps = int(round(duration_s / step_s))
    t = np.arange(steps + 1) * step_s
    samples = int(math.floor(duration_s * output_rate_hz + 1e-9)) + 1
    grid = np.arange(samples) / output_rate_hz
    resample = not (samples == t.size and np.allclose(grid, t))
    interval = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, max(t.size - 2, 0)).astype(np.int64)
    u = (grid - t[interval]) / step_s
    basis = np.stack([2 * u**3 - 3 * u**2 + 1, (u**3 - 2 * u**2 + u) * step_s, -2 * u**3 + 3 * u**2, (u**3 - u**2) * step_s], axis=1)
    for array in (grid, interval, basis):
        array.setflags(write=False)
    return Grid(steps, step_s, grid, interval, np.ascontiguousarray(basis), resample)


# --- what came out ----------------------------------------------------------------------


def failure_text(status: int, value: float) -> str:
    """What stopped a run, in words, from the kernel's status and the value it reported."""
    if status == NOT_FINITE:
        return "the state became NaN or infinite"
    if status == QUATERNION:
        return f"the attitude quaternion's norm reached {value:.3g}"
    if status == RATE:
        return f"body rates reached {value:.3g} rad/s"
    if status == GROUND:
        return f"the capsule reached the ground (altitude {value:.1f} m)"
    raise ValueError(f"status {status} is not a failure")


# --- the output fields: the rows kernel.fields_at_steps writes, in its order -------------------


@dataclass(frozen=True)
class Field:
    """One output of a run: rows ``start`` to ``start + size`` of its (F, T) block, shaped ``shape`` per sample."""

    name: str
    start: int
    shape: tuple[int, ...]

    @property
    def size(self) -> int:
        return math.prod(self.shape)


@lru_cache(maxsize=8)
def output_fields(chutes: int) -> tuple[Field, ...]:
    """The kernel's output rows, in order: every :class:`~drogue.simulate.flight.SimResult` array field."""
    shapes = [
        ("pitch_deg", (chutes,)),
        ("yaw_deg", (chutes,)),
        ("effective_pitch_deg", ()),
        ("effective_yaw_deg", ()),
        ("total_aoa_deg", ()),
        ("body_rates_deg_s", (3,)),
        ("position_m", (3,)),
        ("velocity_m_s", (3,)),
        ("quaternion", (4,)),
        ("airspeed_m_s", ()),
        ("dynamic_pressure_pa", ()),
        ("chute_force_n", (chutes, 3)),
        ("riser_tension_n", (chutes,)),
        ("riser_length_m", (chutes,)),
        ("canopy_axis_b", (chutes, 3)),
    ]
    fields, start = [], 0
    for name, shape in shapes:
        fields.append(Field(name, start, shape))
        start += math.prod(shape)
    return tuple(fields)


@dataclass(frozen=True)
class Selection:
    """The output fields a batch resamples: their kernel rows, where each field's rows land in the block, and
    the blocks of rows that are unit vectors.

    Attributes
    ----------
    fields : tuple of Field
        Each requested field, its ``start`` its first row in the batch's block.
    rows : ndarray (R,) of int64
        The kernel's output rows (:func:`output_fields`), in the block's order.
    groups : ndarray (G, 2) of int64
        (first row, count) in the block of each unit vector: the quaternion, each canopy axis.
    """

    fields: tuple[Field, ...]
    rows: NDArray[np.int64]
    groups: NDArray[np.int64]


@lru_cache(maxsize=32)
def selection(chutes: int, names: tuple[str, ...] | None = None) -> Selection:
    """The output fields ``names`` (every field: None) of runs with ``chutes`` drogues.

    Raises
    ------
    DrogueError
        A name that is not a :class:`~drogue.simulate.SimResult` array field.
    """
    every = {f.name: f for f in output_fields(chutes)}
    unknown = sorted(set(names or ()) - set(every))
    if unknown:
        raise DrogueError(f"fields {', '.join(unknown)}: not simulated outputs (choose from {', '.join(every)})")
    chosen = [every[name] for name in every if names is None or name in names]
    fields, rows, groups, start = [], [], [], 0
    for f in chosen:
        fields.append(Field(f.name, start, f.shape))
        rows += range(f.start, f.start + f.size)
        if f.name == "quaternion":
            groups.append((start, 4))
        elif f.name == "canopy_axis_b":
            groups += [(start + 3 * c, 3) for c in range(chutes)]
        start += f.size
    return Selection(tuple(fields), np.array(rows, dtype=np.int64), np.array(groups, dtype=np.int64).reshape(-1, 2))


def field_views(block: NDArray[np.float64], fields: tuple[Field, ...]) -> dict[str, NDArray[np.float64]]:
    """The named fields of output blocks (..., R, T) as views: each (..., *shape, T)."""
    lead, samples = block.shape[:-2], block.shape[-1]
    return {f.name: block[..., f.start : f.start + f.size, :].reshape(*lead, *f.shape, samples) for f in fields}


# --- the batch, from Python ------------------------------------------------------------------------

#: Fewest runs per thread: below it a batch runs on one thread (starting one costs about as much as a run).
RUNS_PER_THREAD = 8


@dataclass(frozen=True)
class Flown:
    """A batch of N runs out of the kernel.

    Attributes
    ----------
    block : ndarray (N, F, T)
        Each run's output rows (:func:`field_views` names them) on the output grid.
    status, step : ndarray (N,) of int64
        How each run ended (:data:`~drogue.simulate.kernel.FLOWN` or the failed check) and the step that failed.
    value : ndarray (N,)
        The value that failed the check.
    """

    block: NDArray[np.float64]
    status: NDArray[np.int64]
    step: NDArray[np.int64]
    value: NDArray[np.float64]


def threads_available() -> int:
    """The threads a batch may use: ``DROGUE_SIMULATOR_THREADS``, else the cores this process may run on."""
    told = os.environ.get("DROGUE_SIMULATOR_THREADS", "")
    if told.isdigit() and int(told) > 0:
        return int(told)
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


#: After this long, a first call that has not returned is compiling the kernel: said once on stderr.
COMPILE_NOTICE_AFTER_S = 2.0


def _fly_packed(packed: Packed, model: int, grid: Grid, chosen: Selection, block: NDArray, result: NDArray) -> None:
    tables = (packed.aoa_deg, packed.aero, packed.profile, packed.schedule, packed.schedule_length)
    args = (packed.parameters, model, packed.schedule.shape[1], tables, grid.steps, grid.step_s, grid.resample)
    args += (grid.interval, grid.basis, grid.time_s, chosen.rows, chosen.groups, block, result)
    if fly_runs.signatures:
        fly_runs(0, block.shape[0], *args)
        return
    # the first call of this process: loaded from numba's cache in a fraction of a second, or compiled (once a machine)
    notice = threading.Timer(
        COMPILE_NOTICE_AFTER_S,
        lambda: print("drogue: compiling the simulator (its first run on this machine; cached for later runs) ...", file=sys.stderr, flush=True),
    )
    notice.daemon = True
    notice.start()
    try:
        fly_runs(0, block.shape[0], *args)
    finally:
        notice.cancel()


def fly(scenarios: list[Scenario], model: int, grid: Grid, chosen: Selection, threads: int | None = None) -> Flown:
    """Fly the scenarios with the model of code ``model`` on ``grid``, the ``chosen`` outputs resampled, split over
    ``threads``: packed a chunk at a time, each chunk flown (without the GIL) while the next is packed.

    Raises
    ------
    DrogueError
        Runs that differ in a table's shape (:func:`pack`).
    """
    n = len(scenarios)
    block = np.empty((n, chosen.rows.size, grid.time_s.size))
    result = np.zeros((n, 3))
    threads = max(1, min(threads or threads_available(), n // RUNS_PER_THREAD))
    if threads == 1:
        _fly_packed(pack(scenarios), model, grid, chosen, block, result)
    else:
        bounds = np.linspace(0, n, 4 * threads + 1).astype(int)
        with ThreadPoolExecutor(threads) as pool:
            flying = []
            for a, b in zip(bounds[:-1], bounds[1:]):
                chunk = pack(scenarios[a:b], like=scenarios[0])  # the first run's shapes are every chunk's
                flying.append(pool.submit(_fly_packed, chunk, model, grid, chosen, block[a:b], result[a:b]))
            for done in flying:
                done.result()
    return Flown(block, result[:, 0].astype(np.int64), result[:, 1].astype(np.int64), result[:, 2])


@dataclass(frozen=True)
class FlownRuns:
    """Scenarios flown: what :func:`drogue.simulate.simulate` and :func:`~drogue.simulate.monte_carlo` make
    their results of.

    Attributes
    ----------
    time_s : ndarray (T,)
        The output samples, s since the start.
    fields : dict of str to ndarray (N, ..., T)
        Every :class:`~drogue.simulate.SimResult` array field, views of one block; NaN from where a run diverged.
    diverged : dict of int to str
        Run -> "diverged at step n (t = ... s): why".
    """

    time_s: NDArray[np.float64]
    fields: dict[str, NDArray[np.float64]]
    diverged: dict[int, str]


def fly_scenarios(scenarios: list[Scenario], model: str, fields: tuple[str, ...] | None = None, threads: int | None = None) -> FlownRuns:
    """Fly scenarios (sharing their integration settings and chutes) with the drogue model ``model``; resample the
    output ``fields`` (names of :class:`~drogue.simulate.SimResult` array fields; None: all of them).

    Raises
    ------
    DrogueError
        A riser too soft for a run's initial drag (naming the scenario and the chute), or runs that differ in
        a table's shape, or a field that is not an output.
    """
    first = scenarios[0]
    grid = output_grid(first.step_s, first.duration_s, first.output_rate_hz)
    chosen = selection(len(first.chutes), None if fields is None else tuple(fields))
    flown = fly(scenarios, MODEL_CODES[model], grid, chosen, threads)
    soft = np.nonzero(flown.status == RISER_TOO_SOFT)[0]
    if soft.size:
        source, chute = scenarios[soft[0]].source, int(flown.value[soft[0]])
        raise DrogueError(
            f"{source}: chutes.{chute}: riser_stiffness_n_per_m is too low: the initial drag would stretch the riser by more than its own length"
        )
    diverged = {}
    for k in np.nonzero(flown.status != FLOWN)[0]:
        step = int(flown.step[k])
        diverged[int(k)] = f"diverged at step {step} (t = {step * first.step_s:.3f} s): {failure_text(int(flown.status[k]), float(flown.value[k]))}"
    return FlownRuns(grid.time_s, field_views(flown.block, chosen.fields), diverged)

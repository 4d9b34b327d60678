"""A scenario flown from files (``drogue simulate``): the scenario, its dispersions and the record to match read and
checked before any output is touched, then one run or a Monte Carlo flown and written with its CSVs."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from drogue.atomic import write_atomic
from drogue.calibration import load_camera
from drogue.camera import Camera
from drogue.errors import DrogueError
from drogue.runfile import provenance, read_angle_series, run_attachments
from drogue.scenario import Scenario, default_dispersions_path, disperse, load_scenario, read_dispersions, resolve_scenario_path
from drogue.simulate.files import canopy_table, state_table, write_monte_carlo_run, write_sim_run
from drogue.simulate.flight import MONTE_CARLO_FIELDS, monte_carlo_batches, oscillation_period_and_damping, simulate
from drogue.simulate.match import StartMatch, match_start


@dataclass(frozen=True)
class SimulateRequest:
    """A scenario to fly.

    Attributes
    ----------
    scenario : str
        A scenario file, or a shipped scenario's name (``pa1``).
    out : Path
        The run file.
    model : str
    overrides : tuple of str
        ``--set key=value`` changes to the scenario.
    csv : bool
        Also the angles', the state's and the canopies' CSVs (a Monte Carlo: its bands' and summary's).
    runs : int
        A Monte Carlo of this many runs (0: one run).
    dispersions : Path, optional
        What a Monte Carlo disperses (default: the scenario's ``dispersions_file``).
    match : Path, optional
        A record whose first ``match_window_s`` the start is fitted to.
    match_window_s : float
    scheduler : str, optional
        A Dask scheduler the Monte Carlo's batches are flown on.
    jobs : int
        Local processes for the Monte Carlo's batches.
    calib : Path, optional
        The camera that places the canopies' ranges (default: the matched run's attached one, else PA-1's).
    """

    scenario: str
    out: Path
    model: str = "legacy"
    overrides: tuple[str, ...] = ()
    csv: bool = False
    runs: int = 0
    dispersions: Path | None = None
    match: Path | None = None
    match_window_s: float = 0.5
    scheduler: str | None = None
    jobs: int = 1
    calib: Path | None = None


@dataclass(frozen=True)
class PlannedFlight:
    """A request's inputs read and checked: the scenario, the dispersions and their seed, the record to match, the
    camera and the provenance record."""

    request: SimulateRequest
    scenario: Scenario
    dispersions: list
    seed: int
    measured: object | None
    camera: Camera
    record: dict


@dataclass(frozen=True)
class FlownFiles:
    """What was flown: the scenario (matched to the record, if any), the match, and the summary ``--json`` prints."""

    scenario: Scenario
    match: StartMatch | None
    summary: dict


def plan_flight(request: SimulateRequest) -> PlannedFlight:
    """Every input read and checked, nothing written.

    Raises
    ------
    DrogueError
        A scenario, dispersions or record that cannot be read, or a Monte Carlo without a number of runs or dispersions.
    """
    path = resolve_scenario_path(request.scenario)
    scenario = load_scenario(path, list(request.overrides))
    runs, dispersions_path = request.runs, request.dispersions
    if runs < 0 or (dispersions_path is not None and runs <= 0):
        raise DrogueError("--monte-carlo N: the number of runs, N > 0 (--disperse FILE says what to disperse)")
    if runs and dispersions_path is None:
        dispersions_path = default_dispersions_path(scenario)
        if dispersions_path is None:
            raise DrogueError(f"{path}: names no dispersions_file: give --disperse FILE with --monte-carlo")
    dispersions, seed = read_dispersions(dispersions_path) if runs else ([], 0)
    measured = read_angle_series(request.match) if request.match is not None else None
    camera = _camera(request.calib, request.match)
    inputs = [path] + [p for p in (dispersions_path, request.match) if p is not None]
    return PlannedFlight(request, scenario, dispersions, seed, measured, camera, provenance(inputs=inputs))


def fly_planned(plan: PlannedFlight, on_done: Callable | None = None) -> FlownFiles:
    """The start matched to the record (if any), then one run or the Monte Carlo flown (``on_done(runs_done, total,
    outcome)`` after each batch) and written."""
    request, scenario = plan.request, plan.scenario
    started = time.perf_counter()
    match = None
    if plan.measured is not None:
        scenario, match = match_start(scenario, plan.measured, request.model, request.match_window_s)
    extra = {"match": match.as_dict()} if match else None
    if request.runs:
        summary = _monte_carlo(plan, scenario, extra, on_done, started)
    else:
        summary = _one_run(plan, scenario, extra, started)
    if match is not None:
        summary["match"] = match.as_dict()
    return FlownFiles(scenario, match, summary)


def _camera(calib: Path | None, match: Path | None) -> Camera:
    """The camera that places the canopies' ranges: ``calib``, the matched run's attached calibration, PA-1's."""
    attached = run_attachments(match).camera if calib is None and match is not None else None
    return attached if attached is not None else load_camera(calib)


def _one_run(plan: PlannedFlight, scenario: Scenario, extra: dict | None, started: float) -> dict:
    """One run flown and written (with the angles', the state's and the canopies' CSVs on ``csv``): the summary."""
    request, camera = plan.request, plan.camera
    result = simulate(scenario, request.model)
    write_sim_run(request.out, result, scenario, plan.record, extra_metadata=extra, camera=camera)
    elapsed = time.perf_counter() - started
    written = [str(request.out)]
    if request.csv:
        tables = ((result.series().table(), "angles"), (state_table(result), "state"), (canopy_table(result, scenario, camera), "canopy"))
        written += _csvs(request.out, tables)
    period, damping = oscillation_period_and_damping(result.time_s, result.effective_pitch_deg)
    return {
        "scenario": scenario.name,
        "model": request.model,
        "seconds": round(elapsed, 3),
        "files": written,
        "bet_start": result.bet_s[0],
        "bet_end": result.bet_s[-1],
        "samples": int(result.bet_s.size),
        "pitch_deg_range": [float(result.effective_pitch_deg.min()), float(result.effective_pitch_deg.max())],
        "yaw_deg_range": [float(result.effective_yaw_deg.min()), float(result.effective_yaw_deg.max())],
        "total_aoa_max_deg": float(result.total_aoa_deg.max()),
        "period_s": period,
        "damping_ratio": damping,
    }


def _monte_carlo(plan: PlannedFlight, scenario: Scenario, extra: dict | None, on_done: Callable | None, started: float) -> dict:
    """The dispersed runs flown and written (with the bands' and the summary's CSVs on ``csv``): the summary."""
    request = plan.request
    scenarios = disperse(scenario, plan.dispersions, request.runs, plan.seed)
    mc = monte_carlo_batches(scenarios, request.model, scheduler=request.scheduler, jobs=request.jobs, on_done=on_done, fields=MONTE_CARLO_FIELDS)
    bands = write_monte_carlo_run(request.out, mc, scenario, plan.record, extra_metadata=extra)
    elapsed = time.perf_counter() - started
    written = [str(request.out)] + (_csvs(request.out, ((bands, "bands"), (mc.summary, "summary"))) if request.csv else [])
    ok = mc.summary[~mc.summary.diverged]
    return {
        "scenario": scenario.name,
        "model": request.model,
        "runs": request.runs,
        "diverged": len(mc.diverged),
        "seconds": round(elapsed, 3),
        "flown_on": request.scheduler or ("this process" if request.jobs <= 1 else f"{request.jobs} local processes"),
        "files": written,
        "period_s_median": float(ok.period_s.median()) if len(ok) else None,
        "damping_ratio_median": float(ok.damping_ratio.median()) if len(ok) else None,
        "pitch_deg_range": [float(ok.pitch_min_deg.min()), float(ok.pitch_max_deg.max())] if len(ok) else None,
        "yaw_deg_range": [float(ok.yaw_min_deg.min()), float(ok.yaw_max_deg.max())] if len(ok) else None,
    }


def _csvs(out: Path, tables) -> list[str]:
    """Each (table, suffix) written beside ``out`` as ``<stem>_<suffix>.csv``: the paths."""
    written = []
    for table, suffix in tables:
        target = out.with_name(f"{out.stem}_{suffix}.csv")
        write_atomic(target, table.to_csv(index=False, float_format="%.6f"))
        written.append(str(target))
    return written

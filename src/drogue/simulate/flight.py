"""Flying scenarios: one run (:func:`simulate`) or a Monte Carlo in lockstep (:func:`monte_carlo`),
their results on the output grid, and the per-run summaries."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from drogue.angles import AngleSeries, effective_direction
from drogue.errors import DrogueError
from drogue.scenario import Scenario
from drogue.signal import oscillation_period_and_damping
from drogue.simulate.dynamics import MODELS, _Array, _initial_state, _integrate, _params, _Scalar

# --- results ------------------------------------------------------------------------------


@dataclass
class SimResult:
    """One simulated run, on the output grid (T samples).

    Attributes
    ----------
    model : str
    scenario : str
    chute_names : tuple of str
    bet_s : ndarray (T,)
        BET, seconds of day.
    pitch_deg, yaw_deg : ndarray (C, T)
        Per-chute drogue angles (the tracker's convention), deg.
    effective_pitch_deg, effective_yaw_deg : ndarray (T,)
        Of the normalized mean drogue direction, deg.
    total_aoa_deg : ndarray (T,)
    body_rates_deg_s : ndarray (3, T)
        p, q, r about x_B, y_B, z_B, deg/s.
    position_m, velocity_m_s : ndarray (3, T)
        CG in E (east, north, up), m and m/s.
    quaternion : ndarray (4, T)
        Attitude body -> E (w, x, y, z).
    airspeed_m_s, dynamic_pressure_pa : ndarray (T,)
    chute_force_n : ndarray (C, 3, T)
        Force of each chute on the capsule, in B, N.
    riser_tension_n : ndarray (C, T)
        The two-body riser's tension (NaN for the other models), N.
    riser_length_m : ndarray (C, T)
        Attach point to canopy (vent): the two-body riser's stretched length, the trailing distance for the
        models without a riser, m.
    canopy_axis_b : ndarray (C, 3, T)
        The canopy's axis (skirt towards vent) in B, unit vectors: along the flow past the canopy as the model
        has it (the two-body canopy's own airspeed; the attach point's for ``legacy`` and ``equivalent``, the
        CG's for ``cg_aligned``).
    """

    model: str
    scenario: str
    chute_names: tuple[str, ...]
    bet_s: NDArray[np.float64]
    pitch_deg: NDArray[np.float64]
    yaw_deg: NDArray[np.float64]
    effective_pitch_deg: NDArray[np.float64]
    effective_yaw_deg: NDArray[np.float64]
    total_aoa_deg: NDArray[np.float64]
    body_rates_deg_s: NDArray[np.float64]
    position_m: NDArray[np.float64]
    velocity_m_s: NDArray[np.float64]
    quaternion: NDArray[np.float64]
    airspeed_m_s: NDArray[np.float64]
    dynamic_pressure_pa: NDArray[np.float64]
    chute_force_n: NDArray[np.float64]
    riser_tension_n: NDArray[np.float64]
    riser_length_m: NDArray[np.float64]
    canopy_axis_b: NDArray[np.float64]

    @property
    def time_s(self) -> NDArray[np.float64]:
        """Seconds since the start."""
        return self.bet_s - self.bet_s[0]

    def series(self, source: str = "") -> AngleSeries:
        """The drogue angles as the series type the analysis stages take."""
        return AngleSeries(
            bet_s=self.bet_s,
            pitch_deg=self.pitch_deg,
            yaw_deg=self.yaw_deg,
            chute_names=self.chute_names,
            source=source or f"{self.scenario} {self.model}",
            effective_pitch_deg=self.effective_pitch_deg,
            effective_yaw_deg=self.effective_yaw_deg,
            kind="simulated",
        )


@dataclass
class MonteCarloResult:
    """N dispersed runs of one model: every :class:`SimResult` field with a leading run axis
    (``runs``), the per-run ``summary`` table and the ``diverged`` runs (run -> message)."""

    model: str
    scenario: str
    chute_names: tuple[str, ...]
    bet_s: NDArray[np.float64]
    fields: dict[str, NDArray[np.float64]]
    summary: pd.DataFrame
    diverged: dict[int, str] = field(default_factory=dict)

    def percentiles(self, name: str, q: tuple[float, ...] = (5.0, 50.0, 95.0)) -> NDArray[np.float64]:
        """Percentile bands of a (runs, T) field over the runs that did not diverge: (len(q), T)."""
        ok = np.array([k not in self.diverged for k in range(self.fields[name].shape[0])])
        return np.percentile(self.fields[name][ok], q, axis=0)


# --- running ------------------------------------------------------------------------------


def simulate(scenario: Scenario, model: str = "legacy") -> SimResult:
    """Fly one scenario with one drogue model.

    Raises
    ------
    DrogueError
        An unknown model, or a run that diverged (naming the step and time).
    """
    _check_model(model)
    p = _params([scenario], vector=False)
    state = _initial_state([scenario], p, model, vector=False)
    times, states, observed, failure = _integrate(state, p, model, scenario, _Scalar)
    if failure is not None:
        step, what = failure
        raise DrogueError(
            f"{scenario.source or scenario.name}: the {model} run diverged at step {step} "
            f"(t = {step * scenario.step_s:.3f} s): {what}; nothing was written"
        )
    fields = _assemble(times, states, observed, scenario, model)
    return SimResult(model=model, scenario=scenario.name, chute_names=tuple(c.name for c in scenario.chutes), **_resample(fields, scenario))


def monte_carlo(scenarios: list[Scenario], model: str = "legacy", keep_all_diverged: bool = False) -> MonteCarloResult:
    """Fly N scenarios (from :func:`drogue.scenario.disperse`) in lockstep, vectorized.

    Diverged runs are kept in ``diverged`` with their message; their samples are NaN.
    If all of them diverge, that is an error, unless ``keep_all_diverged`` (a batch of a
    larger Monte Carlo, :func:`monte_carlo_batches`).
    """
    _check_model(model)
    if not scenarios:
        raise DrogueError("Monte Carlo: no runs")
    first = scenarios[0]
    if len({(s.step_s, s.duration_s, s.output_rate_hz, s.bet_start_s, len(s.chutes)) for s in scenarios}) != 1:
        raise DrogueError("Monte Carlo runs must share the integration settings, the start and the chutes")
    p = _params(scenarios, vector=True)
    state = _initial_state(scenarios, p, model, vector=True)
    with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
        times, states, observed, failures = _integrate(state, p, model, first, _Array)
        fields = _assemble(times, states, observed, first, model)
        fields = _resample(fields, first)
    if len(failures) == len(scenarios) and not keep_all_diverged:
        raise _all_diverged(first.source or first.name, model, failures)
    bet = fields.pop("bet_s")
    fields = {name: np.moveaxis(values, -2, 0) for name, values in fields.items()}  # (runs, ..., T)
    summary = _summaries(bet, fields, tuple(c.name for c in first.chutes), failures)
    return MonteCarloResult(
        model=model,
        scenario=first.name,
        chute_names=tuple(c.name for c in first.chutes),
        bet_s=bet,
        fields=fields,
        summary=summary,
        diverged=failures,
    )


MONTE_CARLO_BATCH_RUNS = 250
"""Runs flown together in one task of a distributed Monte Carlo (each run's numbers do not
depend on which runs share its batch: the arithmetic is elementwise)."""


def monte_carlo_batches(
    scenarios: list[Scenario],
    model: str = "legacy",
    scheduler: str | None = None,
    jobs: int = 1,
    batch_runs: int = MONTE_CARLO_BATCH_RUNS,
    on_done=None,
) -> MonteCarloResult:
    """A Monte Carlo flown in batches of ``batch_runs``, in ``jobs`` local processes or on the
    Dask cluster at ``scheduler``; the same numbers as :func:`monte_carlo` on all the runs.

    ``on_done(runs_done, runs_total, outcome)`` after each batch.

    Raises
    ------
    DrogueError
        A batch failed (naming its runs), or every run diverged.
    """
    from drogue.engine import run_tasks

    _check_model(model)
    if not scenarios:
        raise DrogueError("Monte Carlo: no runs")
    starts = list(range(0, len(scenarios), max(1, batch_runs)))
    batches = [(scenarios[k : k + batch_runs], model) for k in starts]
    keys = [f"runs {k}..{min(k + batch_runs, len(scenarios)) - 1}" for k in starts]
    done = [0]

    def finished(outcome) -> None:
        done[0] += len(batches[keys.index(outcome.key)][0])
        if on_done is not None:
            on_done(done[0], len(scenarios), outcome)

    outcomes = run_tasks(monte_carlo, [(*batch, True) for batch in batches], keys, scheduler=scheduler, jobs=jobs, on_done=finished)
    failed = [o for o in outcomes if o.error]
    if failed:
        raise DrogueError(f"Monte Carlo: {len(failed)} of {len(outcomes)} batches failed: {failed[0].error}")
    return merge_monte_carlo([o.value for o in outcomes], scenarios[0].source or scenarios[0].name)


def merge_monte_carlo(parts: list[MonteCarloResult], source: str = "") -> MonteCarloResult:
    """One result of batches flown apart, in their order: the runs numbered on.

    Raises
    ------
    DrogueError
        Every run of every batch diverged.
    """
    template = parts[0]
    fields: dict[str, list] = {name: [] for name in template.fields}
    summaries, diverged, offset = [], {}, 0
    for part in parts:
        for name in fields:
            fields[name].append(part.fields[name])
        table = part.summary.copy()
        table["run"] = table["run"] + offset
        summaries.append(table)
        diverged |= {k + offset: message for k, message in part.diverged.items()}
        offset += part.summary.shape[0]
    if len(diverged) == offset:
        raise _all_diverged(source or template.scenario, template.model, diverged)
    return MonteCarloResult(
        model=template.model,
        scenario=template.scenario,
        chute_names=template.chute_names,
        bet_s=template.bet_s,
        fields={name: np.concatenate(v) for name, v in fields.items()},
        summary=pd.concat(summaries, ignore_index=True),
        diverged=diverged,
    )


def _all_diverged(source: str, model: str, failures: dict[int, str]) -> DrogueError:
    return DrogueError(
        f"{source}: Monte Carlo: all {len(failures)} {model} runs diverged (run {min(failures)}: {failures[min(failures)]}); nothing was written"
    )


def _check_model(model: str) -> None:
    if model not in MODELS:
        raise DrogueError(f"--model {model!r}: unknown (choose from {', '.join(MODELS)})")


def _assemble(times, states, observed, scenario: Scenario, model: str) -> dict[str, NDArray]:
    """Stack the per-step states and observables: arrays (..., steps) (with a run axis first
    for a Monte Carlo)."""
    t = np.asarray(times)
    S = np.moveaxis(np.array(states, dtype=np.float64), 0, -1)  # (components, [N,] steps)
    # every observable is a float (one run) or an (N,) array (the equations derive each from the state)
    O = np.moveaxis(np.array(observed, dtype=np.float64), 0, -1)  # (observables, [N,] steps)
    alpha, qbar, speed = O[0], O[1], O[2]
    C = len(scenario.chutes)
    chute = O[3:].reshape((C, 11) + O.shape[1:])  # (C, 11, [N,] steps)
    direction = chute[:, 0:3]
    pitch = np.degrees(np.arctan2(direction[:, 2], direction[:, 0]))
    yaw = np.degrees(np.arctan2(direction[:, 1], direction[:, 0]))
    unit = np.moveaxis(direction, 1, -1)  # (C, [N,] steps, 3)
    eff = effective_direction(*unit)
    out = {
        "bet_s": scenario.bet_start_s + t,
        "pitch_deg": pitch,
        "yaw_deg": yaw,
        "effective_pitch_deg": np.degrees(np.arctan2(eff[..., 2], eff[..., 0])),
        "effective_yaw_deg": np.degrees(np.arctan2(eff[..., 1], eff[..., 0])),
        "total_aoa_deg": np.degrees(alpha),
        "body_rates_deg_s": np.degrees(S[10:13]),
        "position_m": S[0:3],
        "velocity_m_s": S[3:6],
        "quaternion": S[6:10],
        "airspeed_m_s": speed,
        "dynamic_pressure_pa": qbar,
        "chute_force_n": chute[:, 3:6],
        "riser_tension_n": chute[:, 6] if model == "two_body" else np.full_like(chute[:, 6], np.nan),
        "riser_length_m": chute[:, 7],
        "canopy_axis_b": chute[:, 8:11],
    }
    return out


def _resample(fields: dict[str, NDArray], scenario: Scenario) -> dict[str, NDArray]:
    """From the integration steps to the output grid by cubic splines (exact at the steps)."""
    from scipy.interpolate import CubicSpline

    t = fields["bet_s"] - scenario.bet_start_s
    rate = scenario.output_rate_hz
    n = int(math.floor(scenario.duration_s * rate + 1e-9)) + 1
    grid = np.arange(n) / rate
    if n == t.size and np.allclose(grid, t):
        return fields
    out = {"bet_s": scenario.bet_start_s + grid}
    for name, values in fields.items():
        if name == "bet_s":
            continue
        finite = np.isfinite(values)
        if finite.all():
            out[name] = CubicSpline(t, values, axis=-1)(grid)
        else:  # diverged runs: each row has its own spline, NaN from where a run went NaN
            spline = CubicSpline(t, np.where(finite, values, 0.0), axis=-1)(grid)
            reach = np.apply_along_axis(lambda row: np.interp(grid, t, row), -1, finite.astype(float))
            out[name] = np.where(reach > 1 - 1e-9, spline, np.nan)
    if "quaternion" in out:
        out["quaternion"] = out["quaternion"] / np.linalg.norm(out["quaternion"], axis=0, keepdims=True)
    if "canopy_axis_b" in out:
        out["canopy_axis_b"] = out["canopy_axis_b"] / np.linalg.norm(out["canopy_axis_b"], axis=1, keepdims=True)
    return out


def _summaries(bet: NDArray, fields: dict[str, NDArray], names: tuple[str, ...], diverged: dict[int, str]) -> pd.DataFrame:
    """Per-run figures: effective pitch/yaw range, peak total angle of attack, oscillation period and
    damping of the effective pitch, final airspeed."""
    rows = []
    t = bet - bet[0]
    for k in range(fields["effective_pitch_deg"].shape[0]):
        pitch = fields["effective_pitch_deg"][k]
        yaw = fields["effective_yaw_deg"][k]
        row = {"run": k, "diverged": k in diverged, "message": diverged.get(k, "")}
        if k not in diverged:
            period, damping = oscillation_period_and_damping(t, pitch, refine=False)
            row.update(
                pitch_min_deg=float(pitch.min()),
                pitch_max_deg=float(pitch.max()),
                yaw_min_deg=float(yaw.min()),
                yaw_max_deg=float(yaw.max()),
                total_aoa_max_deg=float(fields["total_aoa_deg"][k].max()),
                period_s=period,
                damping_ratio=damping,
                final_airspeed_m_s=float(fields["airspeed_m_s"][k, -1]),
            )
        rows.append(row)
    return pd.DataFrame(rows)

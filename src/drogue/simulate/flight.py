"""Flying scenarios: one run (:func:`simulate`) or a Monte Carlo (:func:`monte_carlo`), both one batch of
the compiled kernel (:mod:`drogue.simulate.kernel`); their results on the output grid, and the per-run
summaries."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from drogue.angles import AngleSeries
from drogue.engine import run_tasks
from drogue.errors import DrogueError
from drogue.scenario import Scenario
from drogue.signal import oscillation_period_and_damping

if TYPE_CHECKING:
    from drogue.simulate.batch import FlownRuns

Model = Literal["legacy", "equivalent", "cg_aligned", "two_body"]
MODELS: tuple[str, ...] = ("legacy", "equivalent", "cg_aligned", "two_body")
"""The drogue models (:mod:`drogue.simulate` says what each is)."""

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


class MonteCarloResult:
    """N dispersed runs of one model: every :class:`SimResult` field with a leading run axis
    (``fields``), the diverged runs (run -> message) and the per-run ``summary`` table (computed
    when first asked for: the identification and the diagnosis fly batches that never need it).

    Attributes
    ----------
    model, scenario : str
    chute_names : tuple of str
    bet_s : ndarray (T,)
    fields : dict of str to ndarray (runs, ..., T)
    diverged : dict of int to str
    """

    def __init__(
        self,
        model: str,
        scenario: str,
        chute_names: tuple[str, ...],
        bet_s: NDArray[np.float64],
        fields: dict[str, NDArray[np.float64]],
        diverged: dict[int, str] | None = None,
    ):
        self.model, self.scenario, self.chute_names = model, scenario, chute_names
        self.bet_s, self.fields, self.diverged = bet_s, fields, dict(diverged or {})
        self._summary: pd.DataFrame | None = None

    @property
    def runs(self) -> int:
        return int(next(iter(self.fields.values())).shape[0])

    @property
    def summary(self) -> pd.DataFrame:
        """Per run: effective pitch and yaw ranges, peak total angle of attack, the effective pitch's period and
        damping ratio, final airspeed; ``diverged`` and its ``message``."""
        if self._summary is None:
            missing = [name for name in MONTE_CARLO_FIELDS[2:] if name not in self.fields]
            if missing:
                raise DrogueError(f"Monte Carlo summary: the runs were flown without {', '.join(missing)} (MONTE_CARLO_FIELDS has them)")
            self._summary = _summaries(self.bet_s, self.fields, self.diverged)
        return self._summary

    def percentiles(self, name: str, q: tuple[float, ...] = (5.0, 50.0, 95.0)) -> NDArray[np.float64]:
        """Percentile bands of a (runs, T) field over the runs that did not diverge: (len(q), T)."""
        ok = np.array([k not in self.diverged for k in range(self.fields[name].shape[0])])
        return np.percentile(self.fields[name][ok], q, axis=0)


# --- running ------------------------------------------------------------------------------


def _fly(scenarios: list[Scenario], model: str, fields: tuple[str, ...] | None = None) -> FlownRuns:
    """The runs through the compiled kernel: numba is imported here, at the first run, not with drogue."""
    from drogue.simulate.batch import fly_scenarios  # numba: at the first run, not with drogue

    return fly_scenarios(scenarios, model, fields)


def simulate(scenario: Scenario, model: str = "legacy") -> SimResult:
    """Fly one scenario with one drogue model.

    Raises
    ------
    DrogueError
        An unknown model, a riser too soft for the initial drag, or a run that diverged (naming the step and time).
    """
    _check_model(model)
    flown = _fly([scenario], model)
    if flown.diverged:
        raise DrogueError(f"{scenario.source or scenario.name}: the {model} run {flown.diverged[0]}; nothing was written")
    fields = {name: values[0] for name, values in flown.fields.items()}
    return SimResult(
        model=model, scenario=scenario.name, chute_names=tuple(c.name for c in scenario.chutes), bet_s=scenario.bet_start_s + flown.time_s, **fields
    )


def monte_carlo(
    scenarios: list[Scenario], model: str = "legacy", keep_all_diverged: bool = False, fields: tuple[str, ...] | None = None
) -> MonteCarloResult:
    """Fly N scenarios (from :func:`drogue.scenario.disperse`) as one batch of the compiled kernel.

    Diverged runs are kept in ``diverged`` with their message; their samples are NaN from where they
    diverged. If all of them diverge, that is an error, unless ``keep_all_diverged`` (a batch of a
    larger Monte Carlo, :func:`monte_carlo_batches`). ``fields`` names the :class:`SimResult` array fields
    kept (None: all; a Monte Carlo run file needs :data:`MONTE_CARLO_FIELDS`): what is not asked for is not
    resampled, nor held in memory (every field of 10,000 4 s runs is 2.4 GB).
    """
    _check_model(model)
    if not scenarios:
        raise DrogueError("Monte Carlo: no runs")
    first = scenarios[0]
    if len({(s.step_s, s.duration_s, s.output_rate_hz, s.bet_start_s, len(s.chutes)) for s in scenarios}) != 1:
        raise DrogueError("Monte Carlo runs must share the integration settings, the start and the chutes")
    flown = _fly(scenarios, model, fields)
    failures = flown.diverged
    if len(failures) == len(scenarios) and not keep_all_diverged:
        raise _all_diverged(first.source or first.name, model, failures)
    return MonteCarloResult(
        model=model,
        scenario=first.name,
        chute_names=tuple(c.name for c in first.chutes),
        bet_s=first.bet_start_s + flown.time_s,
        fields=flown.fields,
        diverged=failures,
    )


MONTE_CARLO_FIELDS = ("pitch_deg", "yaw_deg", "effective_pitch_deg", "effective_yaw_deg", "total_aoa_deg", "airspeed_m_s")
"""The fields a Monte Carlo run file reads: its bands all but the airspeed, the per-run summary the last four."""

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
    fields: tuple[str, ...] | None = None,
) -> MonteCarloResult:
    """A Monte Carlo flown in batches of ``batch_runs``, in ``jobs`` local processes or on the
    Dask cluster at ``scheduler``; the same numbers as :func:`monte_carlo` on all the runs.

    ``on_done(runs_done, runs_total, outcome)`` after each batch; ``fields`` as :func:`monte_carlo` has it.

    Raises
    ------
    DrogueError
        A batch failed (naming its runs), or every run diverged.
    """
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

    outcomes = run_tasks(monte_carlo, [(*batch, True, fields) for batch in batches], keys, scheduler=scheduler, jobs=jobs, on_done=finished)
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
    diverged, offset = {}, 0
    for part in parts:
        diverged |= {k + offset: message for k, message in part.diverged.items()}
        offset += part.runs
    if len(diverged) == offset:
        raise _all_diverged(source or template.scenario, template.model, diverged)
    return MonteCarloResult(
        model=template.model,
        scenario=template.scenario,
        chute_names=template.chute_names,
        bet_s=template.bet_s,
        fields={name: np.concatenate([part.fields[name] for part in parts]) for name in template.fields},
        diverged=diverged,
    )


def _all_diverged(source: str, model: str, failures: dict[int, str]) -> DrogueError:
    return DrogueError(
        f"{source}: Monte Carlo: all {len(failures)} {model} runs diverged (run {min(failures)}: {failures[min(failures)]}); nothing was written"
    )


def _check_model(model: str) -> None:
    if model not in MODELS:
        raise DrogueError(f"--model {model!r}: unknown (choose from {', '.join(MODELS)})")


def _summaries(bet: NDArray, fields: dict[str, NDArray], diverged: dict[int, str]) -> pd.DataFrame:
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


def standard_density(altitude_m):
    """Air density of the 1976 US Standard Atmosphere's troposphere (0-11 km), kg/m^3: the simulator's own
    (compiled: the first call imports numba).

    Parameters
    ----------
    altitude_m : float or ndarray
        Geopotential altitude above mean sea level, m.
    """
    from drogue.simulate.kernel import standard_density as compiled  # numba: at the first call

    return compiled(altitude_m)


def quaternion_to_matrix(q: NDArray) -> NDArray[np.float64]:
    """Rotation matrices body -> E of quaternions (..., 4) (w, x, y, z): (..., 3, 3)."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = (q[..., i] for i in range(4))
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
            np.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
            np.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )

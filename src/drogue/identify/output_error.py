"""Output-error identification: the start and named scenario parameters fitted over a whole record.

Before asking which unmodelled effect causes a gap (:mod:`drogue.diagnose.diagnosis`), the
model's known-but-uncertain numbers must fit the flight: a scenario's inertia, its aero
factors, the drogues' CdS are estimates. :func:`identify` flies the scenario from the start
:func:`~drogue.simulate.match.match_start` finds, and fits that start (drogue pitch and yaw, roll,
the three body rates) together with the named scenario parameters (any numeric key ``--set``
takes) to the whole record by output error: ``scipy.optimize.least_squares`` on the simulated
minus measured effective pitch and yaw, the Jacobian's columns flown as one vectorised batch
(:func:`~drogue.simulate.flight.monte_carlo`).

* Each parameter is bounded by what it may physically be (:func:`parameter_bounds`); a fit
  that needs a value at a bound says so: that is a finding about the model, not a calibration.
* Least squares on an oscillation has local minima: the fit grows the record (its first
  second, then two, then all of it, each stage from the last) and also starts from the
  scenario's values over the whole record; the best is kept and the others are reported.
* Sigmas from the Jacobian, corrected for correlated residuals
  (:func:`~drogue.compare.alignment.coloured_covariance`), the correlation matrix, and a warning
  for each pair the record cannot separate (:data:`CORRELATION_WARNING`).
* Judged on withheld data: fitted on one half of the record, scored on the other, both ways
  round, so that a user sees whether the fitted model predicts or only fits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from drogue.angles import AngleSeries
from drogue.compare.alignment import coloured_covariance
from drogue.errors import DrogueError, StageOrderError
from drogue.scenario import Scenario, apply_overrides, get_key, scenario_from_dict, scenario_values, with_numbers
from drogue.simulate.flight import monte_carlo
from drogue.simulate.match import match_start, pinned_to_trajectory
from drogue.trajectory import Trajectory

#: The start's numbers fitted with the free parameters: scenario keys, and their scales (deg, deg/s).
START_KEYS = (
    "initial.drogue_pitch_deg",
    "initial.drogue_yaw_deg",
    "initial.body_rates_deg_s.1",
    "initial.body_rates_deg_s.2",
    "initial.roll_deg",
    "initial.body_rates_deg_s.0",
)
_START_SCALE = np.array([1.0, 1.0, 10.0, 10.0, 10.0, 10.0])
_START_BOUNDS = (np.array([-89.0, -89.0, -2000.0, -2000.0, -720.0, -2000.0]), np.array([89.0, 89.0, 2000.0, 2000.0, 720.0, 2000.0]))

#: A pair of fitted numbers correlated beyond this cannot be told apart by the record.
CORRELATION_WARNING = 0.95

#: The record's lengths the growing fit stages through, s (then the whole record).
GROWING_STAGES_S = (1.0, 2.0)

#: Fewest measured samples an identification is fitted on, per free number (both angles count).
MIN_SAMPLES_PER_NUMBER = 3


def parameter_bounds(key: str, value: float) -> tuple[float, float]:
    """What a scenario parameter may physically be, as (low, high).

    * ``aero.*_factor``: 0 (the table's effect gone) to 5 (five times the estimate);
    * a quantity that must be positive (masses, inertias, areas, CdS, lengths, stiffness,
      damping): a fifth to five times the scenario's value, the span of the estimates it
      comes from (Apollo scaled, published CD0 ranges);
    * anything else: unbounded.

    Raises
    ------
    DrogueError
        A positive quantity whose scenario value is not positive.
    """
    leaf = key.split(".")
    name = next((part for part in reversed(leaf) if not part.lstrip("-").isdigit()), key)
    if key.startswith("aero.") and name.endswith("_factor"):
        return 0.0, 5.0
    positive = ("mass_kg", "inertia_kg_m2", "area_m2", "cds_m2", "length_m", "stiffness_n_per_m", "damping_n_s_per_m", "volume_m3")
    if any(name.endswith(p) for p in positive):
        if not value > 0:
            raise DrogueError(f"--free {key}: the scenario's value {value:g} is not positive")
        return value / 5.0, value * 5.0
    return -math.inf, math.inf


@dataclass(frozen=True)
class FittedNumber:
    """One fitted number: a scenario key, its value before and after, its sigma and bounds."""

    key: str
    before: float
    value: float
    sigma: float
    low: float
    high: float

    @property
    def at_bound(self) -> bool:
        span = self.high - self.low if math.isfinite(self.high - self.low) else max(1.0, abs(self.value))
        return abs(self.value - self.low) < 1e-3 * span or abs(self.high - self.value) < 1e-3 * span

    def as_dict(self) -> dict:
        return {
            "key": self.key,
            "before": self.before,
            "value": self.value,
            "sigma": self.sigma,
            "low": self.low,
            "high": self.high,
            "at_bound": self.at_bound,
        }


@dataclass(frozen=True)
class Identification:
    """The result of :func:`identify`.

    Attributes
    ----------
    numbers : list of FittedNumber
        The start's six numbers (:data:`START_KEYS`) then the free parameters, in order.
    correlation : ndarray, shape (n, n)
        Of the fitted numbers' estimates.
    residual_rms_deg : dict
        ``pitch`` and ``yaw``: RMS of simulated minus measured effective angles over the record, deg,
        ``before`` (the scenario with its start matched) and after the fit.
    withheld_rms_deg : dict
        ``first_half`` and ``second_half``: RMS over that half (both angles pooled) of the model fitted
        on the other half, deg; ``in_sample``: the whole-record fit's over the same samples.
    fits : list of dict
        Every fitting path tried (``path``, ``rms_deg``): the kept one is the best.
    warnings : list of str
        Pairs the record cannot separate, numbers at a bound.
    samples : int
    model, source : str
    curves : dict of ndarray
        On the record's samples: ``bet_s``, ``measured_pitch_deg`` / ``_yaw_deg``, ``before_pitch_deg`` / ``_yaw_deg``
        (the scenario, its start matched) and ``fitted_pitch_deg`` / ``_yaw_deg``, deg.
    """

    numbers: list[FittedNumber]
    correlation: NDArray[np.float64]
    residual_rms_deg: dict
    withheld_rms_deg: dict
    fits: list[dict]
    warnings: list[str]
    samples: int
    model: str
    source: str
    free: tuple[str, ...] = field(default=())
    curves: dict = field(default_factory=dict, repr=False)

    @property
    def summary(self) -> str:
        """One sentence: what was fitted, how far the residual fell, how the withheld halves fared."""
        r, w = self.residual_rms_deg, self.withheld_rms_deg
        return (
            f"{', '.join(self.free) or 'the start'} fitted with the start by output error ({self.model} model): residual RMS "
            f"{r['before']['pitch']:.3f} -> {r['pitch']:.3f} deg pitch, {r['before']['yaw']:.3f} -> {r['yaw']:.3f} deg yaw; each half "
            f"predicted from a fit to the other to {w['first_half']:.3f} and {w['second_half']:.3f} deg"
            + (f"; {len(self.warnings)} warning(s)" if self.warnings else "")
        )

    def as_dict(self) -> dict:
        return {
            "model": self.model,
            "source": self.source,
            "samples": self.samples,
            "free": list(self.free),
            "numbers": [n.as_dict() for n in self.numbers],
            "correlation": self.correlation.tolist(),
            "residual_rms_deg": self.residual_rms_deg,
            "withheld_rms_deg": self.withheld_rms_deg,
            "fits": self.fits,
            "warnings": self.warnings,
        }


class _Record:
    """The measured effective angles, and the scenario flown from numbers over them."""

    def __init__(self, matched: Scenario, measured: AngleSeries, free: tuple[str, ...], model: str):
        ok = np.isfinite(measured.effective_pitch_deg) & np.isfinite(measured.effective_yaw_deg)
        self.t, self.pitch, self.yaw = measured.bet_s[ok], measured.effective_pitch_deg[ok], measured.effective_yaw_deg[ok]
        self.matched, self.free, self.model = matched, free, model
        duration = max(matched.duration_s, float(self.t[-1] - self.t[0]) + 2 * matched.step_s)
        self.base = scenario_from_dict(
            apply_overrides(matched.raw, [f"integration.duration_s={duration!r}"], matched.source), matched.source, matched.vehicle
        )

    def scenario(self, x: NDArray[np.float64]) -> Scenario:
        pitch, yaw, q, r, roll, p = (float(v) for v in x[:6])
        numbers = {
            "initial.drogue_pitch_deg": min(max(pitch, -89.0), 89.0),
            "initial.drogue_yaw_deg": min(max(yaw, -89.0), 89.0),
            "initial.roll_deg": roll,
            "initial.body_rates_deg_s": [p, q, r],
        }
        numbers |= {key: float(v) for key, v in zip(self.free, x[6:])}
        return with_numbers(self.base, numbers)

    def flown(self, xs: list[NDArray[np.float64]]) -> NDArray[np.float64]:
        """Simulated minus measured effective pitch then yaw at every sample, for each set of numbers: (len(xs), 2n);
        a run that diverges gives large residuals (the fit steps away from it), not a stop."""
        result = monte_carlo([self.scenario(x) for x in xs], self.model, keep_all_diverged=True, fields=("effective_pitch_deg", "effective_yaw_deg"))
        out = np.empty((len(xs), 2 * self.t.size))
        for k in range(len(xs)):
            pitch = np.interp(self.t, result.bet_s, result.fields["effective_pitch_deg"][k])
            yaw = np.interp(self.t, result.bet_s, result.fields["effective_yaw_deg"][k])
            out[k] = np.concatenate([pitch - self.pitch, yaw - self.yaw])
        return np.where(np.isfinite(out), out, 1e3)

    def jacobian(self, x: NDArray[np.float64], steps: NDArray[np.float64], at: NDArray[np.float64]) -> NDArray[np.float64]:
        """Forward differences of :meth:`flown` about ``x`` (whose residual is ``at``), its columns flown as one batch: (2n, len(x))."""
        columns = self.flown([x + steps[i] * np.eye(x.size)[i] for i in range(x.size)])
        return ((columns - at) / steps[:, None]).T


def identify(
    scenario: Scenario, measured: AngleSeries, free: list[str], model: str = "legacy", trajectory: Trajectory | None = None
) -> tuple[Scenario, Identification]:
    """Fit the start and the ``free`` scenario parameters to a whole measured record by output error.

    Parameters
    ----------
    scenario : Scenario
        What to fly; every number not fitted stays its.
    measured : AngleSeries
        The record (a track, a simulated run, a table every 0.1 s), on BET; its effective angles are fitted.
    free : list of str
        Scenario keys to fit (dotted, as ``--set`` takes them: ``capsule.inertia_kg_m2.1``, ``aero.cmq_factor``,
        ``chutes.0.cds_m2``).
    model : str
        The drogue model flown.
    trajectory : Trajectory, optional
        A best-estimated trajectory: the start's altitude and ground velocity are taken from it at the
        record's first sample (not fitted; the scenario's wind makes the velocity air-relative), instead
        of the scenario's carried there.

    Returns
    -------
    scenario : Scenario
        The fitted scenario (its ``sources`` say what was fitted, to what, with which sigma).
    identification : Identification

    Raises
    ------
    DrogueError
        A free key the scenario does not have or that is not a number, one given twice or that is part of the
        start, or too few measured samples for the numbers fitted.
    """
    if not isinstance(measured, AngleSeries):
        raise StageOrderError(f"identify needs an AngleSeries (read_angle_series), got {type(measured).__name__}")
    free = tuple(free)
    where = measured.source or "measured series"
    before = free_values(scenario, free)
    matched, _ = match_start(scenario, measured, model)
    if trajectory is not None:
        matched = pinned_to_trajectory(matched, trajectory)
    record = _Record(matched, measured, free, model)
    n = record.t.size
    if 2 * n < MIN_SAMPLES_PER_NUMBER * (6 + len(free)):
        raise DrogueError(
            f"{where}: {n} measured samples for {6 + len(free)} numbers; identification needs at least "
            f"{math.ceil(MIN_SAMPLES_PER_NUMBER * (6 + len(free)) / 2)}"
        )
    x0, low, high, scale = _first_numbers(matched, free, before)
    steps = 1e-4 * scale
    fit = _Fit(record, steps, low, high, scale)
    x, e, fits = _two_paths(record, fit, x0)
    covariance = coloured_covariance(record.jacobian(x, steps, e), e)
    sigma = np.sqrt(np.clip(np.diag(covariance), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        correlation = covariance / np.outer(sigma, sigma)
    correlation = np.nan_to_num(correlation)
    keys = START_KEYS + free
    numbers = [FittedNumber(key, float(b), float(v), float(s), float(lo), float(hi)) for key, b, v, s, lo, hi in zip(keys, x0, x, sigma, low, high)]
    warnings = _warnings(keys, correlation, numbers[6:])
    e_before = record.flown([x0])[0]
    withheld = _withheld(record, fit, x, e)
    warnings += withheld_warning(withheld, where)
    identification = Identification(
        numbers=numbers,
        correlation=correlation,
        fits=fits,
        warnings=warnings,
        samples=int(n),
        model=model,
        source=where,
        free=free,
        residual_rms_deg={"before": {"pitch": _rms(e_before[:n]), "yaw": _rms(e_before[n:])}, "pitch": _rms(e[:n]), "yaw": _rms(e[n:])},
        withheld_rms_deg=withheld,
        curves=_curves(record, e_before, e),
    )
    return _with_sources(record.scenario(x), identification), identification


def _first_numbers(matched: Scenario, free: tuple[str, ...], before: list[float]) -> tuple[NDArray, NDArray, NDArray, NDArray]:
    """Where the fit starts (the matched start's six numbers, then the free ones' values), within its bounds, and
    each number's scale (the steps and the solver's units)."""
    start = np.array(
        [
            matched.drogue_pitch_deg,
            matched.drogue_yaw_deg,
            *np.degrees(matched.body_rates_rad_s)[[1, 2]],
            matched.roll_deg,
            np.degrees(matched.body_rates_rad_s)[0],
        ]
    )
    bounds = [parameter_bounds(key, value) for key, value in zip(free, before)]
    low = np.concatenate([_START_BOUNDS[0], [b[0] for b in bounds]])
    high = np.concatenate([_START_BOUNDS[1], [b[1] for b in bounds]])
    scale = np.concatenate([_START_SCALE, [max(abs(v), 1e-6) for v in before]])
    return np.clip(np.concatenate([start, before]), low, high), low, high, scale


def _curves(record: _Record, e_before: NDArray, e: NDArray) -> dict[str, NDArray]:
    """The measured angles, the flight before the fit and the fitted one, deg, on the record's BET (s)."""
    n = record.t.size
    return {
        "bet_s": record.t,
        "measured_pitch_deg": record.pitch,
        "measured_yaw_deg": record.yaw,
        "before_pitch_deg": record.pitch + e_before[:n],
        "before_yaw_deg": record.yaw + e_before[n:],
        "fitted_pitch_deg": record.pitch + e[:n],
        "fitted_yaw_deg": record.yaw + e[n:],
    }


def free_values(scenario: Scenario, free: tuple[str, ...]) -> list[float]:
    """The free keys' values in the scenario, each checked: given once, not the start's, a number (what
    :func:`identify` checks first; a caller checks its inputs before writing anything so).

    Raises
    ------
    DrogueError
        A key given twice, one of the start's, or one the scenario does not have as a number.
    """
    for key in free:
        if free.count(key) > 1:
            raise DrogueError(f"--free {key}: given twice")
        if key.startswith("initial."):
            raise DrogueError(
                f"--free {key}: the start is always fitted (drogue pitch and yaw, roll, body rates); name the scenario's physical parameters"
            )
    full = scenario_values(scenario)
    before = []
    for key in free:
        value = get_key(full, key, scenario.source, what="--free")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise DrogueError(
                f"--free {key}: not a number in {scenario.source or scenario.name} (name one value: capsule.inertia_kg_m2.1, chutes.0.cds_m2)"
            )
        before.append(float(value))
    return before


class _Fit:
    """Output-error least squares of the record's chosen samples, its Jacobian's columns flown as one batch."""

    def __init__(self, record: _Record, steps: NDArray, low: NDArray, high: NDArray, scale: NDArray):
        self.record, self.steps, self.low, self.high, self.scale = record, steps, low, high, scale

    def __call__(self, x_start: NDArray, samples: NDArray[np.bool_], evaluations: int = 60) -> NDArray:
        from scipy.optimize import least_squares  # scipy at first use: not in every command's start

        record, rows = self.record, np.concatenate([samples, samples])
        last: dict = {}  # the residual least_squares asked for last: it asks the Jacobian at that point

        def residual(x):
            last["x"], last["e"] = x.copy(), record.flown([x])[0]
            return last["e"][rows]

        def jacobian(x):
            at = last["e"] if "x" in last and np.array_equal(last["x"], x) else record.flown([x])[0]
            return record.jacobian(x, self.steps, at)[rows]

        return least_squares(residual, x_start, jac=jacobian, bounds=(self.low, self.high), x_scale=self.scale, max_nfev=evaluations).x


def _two_paths(record: _Record, fit: _Fit, x0: NDArray) -> tuple[NDArray, NDArray, list[dict]]:
    """The whole record fitted two ways, the record grown from its first seconds (each stage from the last) and
    directly from the scenario's values; the better kept. Returns its parameters, its residual and both paths' RMS."""
    everything = np.ones(record.t.size, bool)
    x = x0
    for length in GROWING_STAGES_S:
        stage = record.t <= record.t[0] + length
        if stage.sum() >= 3 * x0.size // 2 and not stage.all():
            x = fit(x, stage, evaluations=20)
    fits, best = [], None
    for path, candidate in (("grown from the first seconds", fit(x, everything)), ("from the scenario's values", fit(x0, everything))):
        e = record.flown([candidate])[0]
        fits.append({"path": path, "rms_deg": _rms(e)})
        if best is None or _rms(e) < _rms(best[1]):
            best = (candidate, e)
    return best[0], best[1], fits


def _warnings(keys: list[str], correlation: NDArray, fitted: list) -> list[str]:
    """Every pair the record cannot tell apart (|correlation| beyond CORRELATION_WARNING), every fitted number at a bound."""
    warnings = []
    for i in range(len(keys)):
        for j in range(i + 1, len(keys)):
            if abs(correlation[i, j]) > CORRELATION_WARNING:
                warnings.append(f"{keys[i]} and {keys[j]} are correlated {correlation[i, j]:+.2f}: the record cannot tell them apart")
    for number in fitted:
        if number.at_bound:
            warnings.append(
                f"{number.key} = {number.value:.4g} is at its bound [{number.low:.4g}, {number.high:.4g}]: the best fit needs "
                f"a value the parameter may not physically have (a finding about the model, not a calibration)"
            )
    return warnings


def _rms(values: NDArray) -> float:
    return float(np.sqrt(np.mean(values**2)))


def _withheld(record: _Record, fit, x: NDArray, in_sample: NDArray) -> dict:
    """Fitted on each half (from the whole record's fit, whose residual is ``in_sample``), scored on the other; the
    whole fit on the same samples."""
    n = record.t.size
    first = np.arange(n) < n // 2
    out = {}
    for name, train in (("second_half", first), ("first_half", ~first)):
        scored = np.concatenate([~train, ~train])
        e = record.flown([fit(x, train, evaluations=20)])[0]
        out[name] = _rms(e[scored])
        out[f"{name}_in_sample"] = _rms(in_sample[scored])
    return out


#: A withheld half predicted this many times worse than the whole fit does there says the fit does not generalise
WITHHELD_FACTOR = 2.0
#: ... where it is also worse by this much, deg (below it, both are the noise)
WITHHELD_MARGIN_DEG = 0.05


def withheld_warning(withheld: dict, source: str) -> list[str]:
    """One line where a half fitted on the other is predicted far worse than the whole fit does there: what the
    model lacks, or what the record cannot tell from the start, is for the diagnosis (docs/identify.md)."""
    worse = [
        name
        for name in ("first_half", "second_half")
        if withheld[name] > WITHHELD_FACTOR * withheld[f"{name}_in_sample"] and withheld[name] - withheld[f"{name}_in_sample"] > WITHHELD_MARGIN_DEG
    ]
    if not worse:
        return []
    return [
        f"the fit does not predict its withheld halves: {withheld['first_half']:.3f} / {withheld['second_half']:.3f} deg against "
        f"{withheld['first_half_in_sample']:.3f} / {withheld['second_half_in_sample']:.3f} deg in-sample, so the numbers fit the record "
        f"without explaining it (an effect the model lacks, or numbers the start absorbs): diagnose what is left, "
        f"`drogue diagnose --measured {source} --scenario FITTED.yaml` (the scenario identify --out wrote)"
    ]


def _with_sources(fitted: Scenario, identification: Identification) -> Scenario:
    """The fitted scenario, its ``sources`` saying of every fitted number where it came from."""
    raw = dict(fitted.raw)
    sources = dict(raw.get("sources") or {})
    for number in identification.numbers:
        sources[number.key] = (
            f"identified by output error ({identification.model} model) on {identification.source}: "
            f"{number.value:.6g} +- {number.sigma:.2g} (was {number.before:.6g})"
        )
    raw["sources"] = sources
    return scenario_from_dict(raw, fitted.source, fitted.vehicle)

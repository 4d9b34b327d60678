"""The diagnose stage: where the gap between a measurement and its reference lies, which effect causes it,
how far it shrinks once that effect is added, each judged on data withheld from the fit.

Given a measured series (a tracked run) and a reference (a simulation, a published table,
another measurement) on the same time base, :func:`diagnose`

* says where the gap lies: per axis (from :func:`~drogue.analysis.compare.compare`), in
  time (the windows where the aligned residual concentrates beyond its global level) and
  against covariates (the drogue's distance from the principal point in the image, the
  angle's size, the angular rate, the oscillation's amplitude);
* fits every candidate effect of :mod:`drogue.analysis.effects` that the inputs allow,
  alone, by least squares, with uncertainties corrected for correlated residuals;
  scores each on withheld data (two contiguous halves of the record, each fitted on the
  other) and by information criteria computed on the effective sample count;
* selects effects stepwise, as flight-test system identification does: the candidate
  that shrinks the withheld gap most is added while it shrinks it by at least
  :data:`MIN_HELDOUT_GAIN` and the Bayesian information criterion agrees; an effect that
  does not shrink the withheld gap is not selected, however well it fits, and on a
  record with no effect in it nothing is;
* says which side the gap is on (the measurement or the dynamics), with the evidence,
  and gives a verdict a test engineer can act on.

No I/O here; :func:`write_diagnosis` stores a result as MCAP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from drogue.analysis.compare import AXES, DEFAULT_MAX_LAG_S, Comparison, Interpolant, coloured_covariance, compare
from drogue.analysis.effects import EFFECTS, START, TRAJECTORY_SIGMA_M_S, Effect, GapContext, GapModel
from drogue.analysis.gap import Covariate, Window, residual_covariates, residual_windows
from drogue.angles import AngleSeries
from drogue.errors import DrogueError, StageOrderError
from drogue.simulate.match import MIN_NOISE_DEG, measurement_noise_deg
from drogue.trajectory import Trajectory

#: The least fraction of the withheld gap an effect must remove to be selected.
MIN_HELDOUT_GAIN = 0.10

#: The time-offset effect is searched within +-this, s, and the samples the reference does not cover this far
#: either side are left out of every fit (so that every trial lag sees the same samples).
LAG_REACH_S = 0.2

#: The fits' finite-difference step, in units of each parameter's typical size (Effect.scale).
FINITE_DIFFERENCE_STEP = 1e-6

#: The sigmas' (and the withheld refits') central-difference step, in units of each parameter's typical size.
SECANT_STEP = 0.02

#: The most Levenberg-Marquardt steps a re-simulating fit takes to refit on a withheld half.
HALF_REFIT_STEPS = 6

#: Fewest samples an effect is fitted on (per withheld half: half of them).
MIN_FIT_SAMPLES = 8

#: A selected set whose withheld residual stays above this many times the measurement's noise leaves the rest unexplained.
UNEXPLAINED_FACTOR = 3.0

#: Parameters this many typical sizes (Effect.scale) from doing nothing are flagged as implausible in the verdict.
IMPLAUSIBLE_SCALES = 10.0

#: A fitted parameter is identifiable when it lies this many sigmas from doing nothing (its sigma, from the whole
#: covariance, already carries what the refitted start can trade for it) and its correlation with every number of the
#: refitted start stays within IDENTIFIABLE_START_CORRELATION (beyond it, only the linearization tells them apart).
IDENTIFIABLE_SIGMAS = 3.0
IDENTIFIABLE_START_CORRELATION = 0.99

#: The noise floor: a gap whose RMS stays within this many times the measurement's noise on both axes is no gap,
#: and an effect is selected only if what it removes from the withheld gap (in quadrature: sqrt(before^2 - after^2))
#: is at least this many times the noise.
NOISE_FLOOR_FACTOR = 1.5

#: A fit with the start refitted whose withheld residual stays this many times its in-sample one, having removed less
#: than ABSORBING_REMOVED of the withheld gap, is the start absorbing the gap (it matches what it sees, and does not
#: predict the half it does not): not a cause. (A real effect beside another not yet modelled also predicts worse than
#: it fits, but takes the larger part of the withheld gap away.)
ABSORBING_FACTOR = 3.0
ABSORBING_REMOVED = 0.5



# --- results ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class EffectFit:
    """One candidate (or a set, for the stepwise steps) fitted in-sample and on withheld data.

    The RMS fields are per axis, ``{"pitch": ..., "yaw": ...}``, deg.
    """

    name: str
    effects: tuple[str, ...]
    params: dict[str, float]
    param_sigmas: dict[str, float]
    rms_before_deg: dict[str, float]
    rms_after_deg: dict[str, float]
    heldout_rms_before_deg: dict[str, float]
    heldout_rms_after_deg: dict[str, float]
    aic_delta: float
    bic_delta: float
    side: str
    samples: int
    x: tuple[float, ...] = ()
    unidentified: dict[str, str] = field(default_factory=dict)
    start_correlation: dict[str, float] = field(default_factory=dict)

    @property
    def identifiable(self) -> dict[str, bool]:
        """Per parameter: whether the record pins it (:data:`IDENTIFIABLE_SIGMAS`; ``unidentified`` says why not)."""
        return {name: name not in self.unidentified for name in self.params}

    @property
    def heldout_total_deg(self) -> float:
        return float(math.sqrt(np.mean([v * v for v in self.heldout_rms_after_deg.values()])))

    @property
    def heldout_before_total_deg(self) -> float:
        return float(math.sqrt(np.mean([v * v for v in self.heldout_rms_before_deg.values()])))

    def as_dict(self) -> dict:
        return {"name": self.name, "params": self.params, "param_sigmas": self.param_sigmas, "rms_before_deg": self.rms_before_deg,
                "rms_after_deg": self.rms_after_deg, "heldout_rms_before_deg": self.heldout_rms_before_deg,
                "heldout_rms_after_deg": self.heldout_rms_after_deg, "aic_delta": self.aic_delta, "bic_delta": self.bic_delta,
                "removed_fraction": _removed(self.rms_before_deg, self.rms_after_deg),
                "heldout_removed_fraction": _removed(self.heldout_rms_before_deg, self.heldout_rms_after_deg),
                "side": self.side, "samples": self.samples, "identifiable": self.identifiable, "unidentified": self.unidentified,
                "start_correlation": self.start_correlation}  # fmt: skip


def _removed(before: dict[str, float], after: dict[str, float]) -> dict[str, float]:
    """Per axis, the fraction of the RMS gap an effect removes (negative: it grows)."""
    return {axis: (1 - after[axis] / before[axis]) if before[axis] > 0 else 0.0 for axis in before}


@dataclass
class Diagnosis:
    """The diagnose stage's result (:func:`diagnose`); :meth:`as_dict` is ``drogue diagnose --json``."""

    comparison: Comparison
    samples: int
    windows: list[Window]
    covariates: list[Covariate]
    effects: list[EffectFit]
    not_tried: list[dict]
    selected: list[EffectFit]
    side: str
    evidence: list[str]
    verdict: str
    warnings: list[str] = field(default_factory=list)
    noise_deg: float = float("nan")
    model: GapModel | None = None
    context: GapContext | None = None
    absorbing: list[EffectFit] = field(default_factory=list)

    def as_dict(self) -> dict:
        c = self.comparison.as_dict()
        axes = {axis: {"rms_deg": a["rms_before_deg"], "bias_deg": a["bias_deg"], "bias_sigma_deg": a["bias_sigma_deg"], "lag_s": a["lag_s"],
                       "lag_sigma_s": a["lag_sigma_s"], "amplitude_ratio": a["amplitude_ratio"], "rms_after_alignment_deg": a["rms_after_deg"],
                       "period_difference_s": _difference(c, axis, "period_s"), "damping_difference": _difference(c, axis, "damping_ratio")}
                for axis, a in c["axes"].items()}  # fmt: skip
        return {
            "measured": c["measured"], "reference": c["reference"], "overlap": c["overlap"], "samples": self.samples, "axes": axes,
            "windows": [w.__dict__ for w in self.windows], "covariates": [cv.__dict__ for cv in self.covariates],
            "effects": [e.as_dict() for e in self.effects], "not_tried": self.not_tried,
            "selected": [{"name": s.effects[-1], "params": s.params, "param_sigmas": s.param_sigmas, "rms_after_deg": s.rms_after_deg,
                          "heldout_rms_after_deg": s.heldout_rms_after_deg, "bic_delta": s.bic_delta,
                          "removed_fraction": _removed(self.effects_baseline(s, "rms_before_deg"), s.rms_after_deg),
                          "heldout_removed_fraction": _removed(self.effects_baseline(s, "heldout_rms_before_deg"), s.heldout_rms_after_deg)}
                         for s in self.selected],
            "side": self.side, "evidence": self.evidence, "verdict": self.verdict, "actions": self.actions(), "noise_deg": self.noise_deg,
            "warnings": self.warnings,
        }  # fmt: skip

    def actions(self) -> list[dict]:
        """Per selected effect (the whole set's joint fit): its parameters with their sigmas, which of them the record
        pins (and why not the others), and what to do (:func:`action`; with identifiable values only); then the fits
        set aside as the start absorbing the gap."""
        if not self.selected:
            out = []
        else:
            last = self.selected[-1]
            scenario, camera = (self.context.scenario, self.context.camera) if self.context is not None else (None, None)
            out = [{"effect": name, "params": {k: last.params[k] for k in EFFECTS[name].params},
                    "param_sigmas": {k: last.param_sigmas[k] for k in EFFECTS[name].params},
                    "unidentified": {k: last.unidentified[k] for k in EFFECTS[name].params if k in last.unidentified},
                    "action": _effect_text(name, last, scenario, camera)} for name in named(last.effects)]  # fmt: skip
        for a in self.absorbing:
            out.append({"effect": " + ".join(named(a.effects)), "params": {k: a.params[k] for k in a.params if not k.startswith("start_")},
                        "param_sigmas": {}, "unidentified": {}, "action": "set aside: the start absorbing the gap, not a cause"})  # fmt: skip
        return out

    def effects_baseline(self, step: EffectFit, key: str) -> dict[str, float]:
        """The gap before the first selected step (what the selected set's fractions are of)."""
        return getattr(self.selected[0], key) if self.selected else getattr(step, key)

    def residuals(self) -> pd.DataFrame:
        """Per measured sample used: the measured angles, the reference's prediction, the selected effects'
        prediction, and the residuals before (raw), after alignment (bias and lag) and after the selected effects."""
        model, context = self.model, self.context
        t = context.bet_s
        base_p, base_y = GapModel(context, []).predict(np.empty(0))
        table = {"bet_s": t, "pitch_measured_deg": context.pitch_deg, "yaw_measured_deg": context.yaw_deg,
                 "pitch_reference_deg": base_p, "yaw_reference_deg": base_y}  # fmt: skip
        for axis, m, b in (("pitch", context.pitch_deg, base_p), ("yaw", context.yaw_deg, base_y)):
            a = self.comparison.axes[axis]
            aligned = Interpolant(self.comparison.reference.bet_s, self.comparison.reference.axis(axis))(t - a.lag_s) + a.bias_deg
            table[f"{axis}_residual_deg"] = m - b
            table[f"{axis}_residual_aligned_deg"] = m - aligned
        if self.selected and model is not None:
            p, y = model.predict(np.asarray(self.selected[-1].x))
            table |= {"pitch_corrected_reference_deg": p, "yaw_corrected_reference_deg": y,
                      "pitch_residual_corrected_deg": context.pitch_deg - p, "yaw_residual_corrected_deg": context.yaw_deg - y}  # fmt: skip
        return pd.DataFrame(table)


def _difference(c: dict, axis: str, key: str) -> float | None:
    m, r = c["series"]["measured"][axis][key], c["series"]["reference"][axis][key]
    return None if m is None or r is None or not (np.isfinite(m) and np.isfinite(r)) else float(m - r)


# --- which effect -----------------------------------------------------------------------------


def _ar1_effective(e: NDArray) -> float:
    """Effective sample count of a residual taken as AR(1): n (1 - rho) / (1 + rho), rho >= 0."""
    n = e.size
    centred = e - e.mean()
    power = float(np.sum(centred * centred))
    rho = float(np.sum(centred[1:] * centred[:-1]) / power) if power > 0 else 0.0
    rho = min(max(rho + (1 + 4 * rho) / n, 0.0), 0.99)
    return max(n * (1 - rho) / (1 + rho), 2.0)


class _Fitter:
    """Fits a GapModel on chosen samples; both axes weigh alike."""

    def __init__(self, model: GapModel, measured: NDArray, starts: dict[str, NDArray]):
        self.model = model
        self.measured = measured  # (2, N): pitch, yaw
        x0 = model.start()
        for name, value in starts.items():
            if name in model.slices:
                x0[model.slices[name]] = value
        self.x0 = x0
        # steps per parameter (scipy counts the steps, not the n + 1 evaluations of each finite-difference Jacobian):
        # a re-simulation costs 15-30 ms, a measurement-side prediction a fraction of a millisecond
        self.dynamics = model.dynamics
        self.budget = 4 if self.dynamics else 100

    def _velocity_rows(self, pick: NDArray) -> NDArray[np.bool_]:
        """The trajectory's velocity samples inside the picked angles' span (a half's fit sees only its half's
        velocity), east, north and up alike."""
        c = self.model.context
        at = c.trajectory_bet_s
        t = c.bet_s[pick]
        inside = (at >= t.min()) & (at <= t.max()) if t.size else np.zeros(at.size, bool)
        return np.tile(inside, 3)

    def residual(self, x: NDArray, pick: NDArray) -> NDArray:
        """Measured minus predicted angles at the picked samples (pitch then yaw, deg), then, when the scenario is
        re-simulated against a trajectory, its weighed velocity residual over their span."""
        rows = self._velocity_rows(pick) if self.dynamics and self.model.context.trajectory is not None else np.empty(0, bool)
        try:
            p, y = self.model.predict(x)
            velocity = self.model.velocity_residual(x)[rows] if rows.size else np.empty(0)
        except DrogueError:  # a re-simulation that diverges: a bad trial, not a stop
            return np.full(2 * int(pick.sum()) + int(rows.sum()), 1e3)
        r = np.concatenate([(self.measured[0] - p)[pick], (self.measured[1] - y)[pick], velocity])
        return np.where(np.isfinite(r), r, 1e3)

    def fit(self, pick: NDArray, x0: NDArray | None = None, evaluations: int | None = None, free: NDArray | None = None):
        """Least squares on the samples ``pick``, in units of each parameter's typical size (so one finite-difference
        step serves a lag in seconds and a wind in m/s alike), over the ``free`` parameters (default all; the
        others held at ``x0``). Returns the parameters and scipy's result (its Jacobian in the parameters' own units)."""
        from scipy.optimize import least_squares

        start = self.x0 if x0 is None else x0
        if self.model.size == 0:
            return start, None
        free = np.ones(self.model.size, dtype=bool) if free is None else free
        low, high = self.model.bounds()
        origin, scale = self.model.start(), self.model.scale()
        z_low, z_high = (low - origin) / scale, (high - origin) / scale
        # a start on a bound (a legacy alignment of 0) freezes the trust-region method's scaling there: start a hair inside
        z_start = np.clip((np.clip(start, low, high) - origin) / scale, z_low + 0.01, z_high - 0.01)

        def full(zf: NDArray) -> NDArray:
            z = z_start.copy()
            z[free] = zf
            return origin + scale * z

        def jacobian(zf: NDArray) -> NDArray:
            """Forward differences, their columns flown as one batch (a dynamics fit) and stepped inward at a bound."""
            steps = FINITE_DIFFERENCE_STEP * np.maximum(1.0, np.abs(zf))
            steps = np.where(zf + steps > z_high[free], -steps, steps)
            points = [zf + steps[i] * np.eye(zf.size)[i] for i in range(zf.size)]
            self.model.prefetch([full(zf)] + [full(p) for p in points])
            at = self.residual(full(zf), pick)
            return np.stack([(self.residual(full(p), pick) - at) / h for p, h in zip(points, steps)], axis=1)

        fit = least_squares(lambda zf: self.residual(full(zf), pick), z_start[free], bounds=(z_low[free], z_high[free]),
                            jac=jacobian if self.dynamics else "2-point", diff_step=FINITE_DIFFERENCE_STEP,
                            max_nfev=evaluations or self.budget * int(free.sum()))  # fmt: skip
        fit.jac = fit.jac / scale[free]  # d residual / d parameter
        return full(fit.x), fit

    def secant_jacobian(self, x: NDArray, pick: NDArray, free: NDArray) -> NDArray:
        """d residual / d parameter at ``x`` by central differences over SECANT_STEP typical sizes (a re-simulating
        model's runs flown as one batch): what the sigmas and the withheld refits use, as the record sees the
        parameters over their own scale, not the flight's fine-scale roughness (the crossflow's direction flips
        where the angle of attack crosses zero)."""
        index = np.nonzero(free)[0]
        low, high = self.model.bounds()
        steps = SECANT_STEP * self.model.scale()[index]
        plus = [np.minimum(x + steps[i] * np.eye(x.size)[k], high) for i, k in enumerate(index)]
        minus = [np.maximum(x - steps[i] * np.eye(x.size)[k], low) for i, k in enumerate(index)]
        self.model.prefetch(plus + minus)
        return np.stack([(self.residual(p, pick) - self.residual(m, pick)) / (p - m)[k]
                         for p, m, k in zip(plus, minus, index)], axis=1)  # fmt: skip

    def refit(self, train: NDArray, x_all: NDArray, free: NDArray) -> NDArray:
        """The parameters refitted on the samples ``train`` alone. A measurement-side fit (milliseconds) runs to
        convergence from the whole record's fit ``x_all``; a re-simulating one starts from the fit's own starting
        values instead (from ``x_all``, the record's other half would steer it wherever the train half is flat) and
        takes up to HALF_REFIT_STEPS Levenberg-Marquardt steps, each with its Jacobian flown as one batch and kept
        only if it lowers the train samples' residual."""
        if not self.dynamics:
            return self.fit(train, x_all, evaluations=8 * (int(free.sum()) + 1), free=free)[0]
        low, high = self.model.bounds()
        index = np.nonzero(free)[0]
        x = np.clip(np.asarray(self.x0, float), low, high)
        r = self.residual(x, train)
        cost = float(r @ r)
        for _ in range(HALF_REFIT_STEPS):
            jacobian = self.secant_jacobian(x, train, free)
            normal = jacobian.T @ jacobian
            damping = np.diag(np.diag(normal)) + 1e-12 * np.eye(index.size)
            for lam in (1e-4, 1e-2, 1.0):  # damped harder until the step lowers the residual
                delta = np.linalg.solve(normal + lam * damping, -jacobian.T @ r)
                trial = x.copy()
                trial[index] = np.clip(x[index] + delta, low[index], high[index])
                e = self.residual(trial, train)
                if float(e @ e) < cost:
                    break
            else:
                break
            converged = cost - float(e @ e) < 1e-4 * cost
            x, r, cost = trial, e, float(e @ e)
            if converged:
                break
        return x


def _axis_rms(measured: NDArray, predicted: tuple[NDArray, NDArray], pick: NDArray) -> dict[str, float]:
    return {axis: float(np.sqrt(np.mean((measured[k][pick] - predicted[k][pick]) ** 2))) for k, axis in enumerate(AXES)}


def _information(rss: float, rss0: float, n: int, n_eff: float, k: int) -> tuple[float, float]:
    """AIC and BIC of a model with k more parameters than the one it is compared with, on n_eff samples."""
    log_ratio = math.log(max(rss, 1e-300) / max(rss0, 1e-300))
    return n_eff * log_ratio + 2 * k, n_eff * log_ratio + k * math.log(max(n_eff, 2.0))


def evaluate(effects: list[Effect], context: GapContext, usable: NDArray, halves: tuple[NDArray, NDArray], starts: dict[str, NDArray],
             previous: EffectFit | None = None) -> EffectFit:  # fmt: skip
    """Fit a set of effects (every parameter free) in-sample and on withheld halves, each half refitted from the
    whole record's fit and scored on the other; compare with ``previous`` (the set without the last effect, on its
    own withheld score) or with the reference alone."""
    model = GapModel(context, effects)
    measured = np.stack([context.pitch_deg, context.yaw_deg])
    fitter = _Fitter(model, measured, starts)
    free = np.ones(model.size, dtype=bool)
    x_all, fit = fitter.fit(usable, free=free)
    minima = [(x_all, fit)]
    for effect in effects:  # an effect seen through its square near nothing: its fit also started either side
        for offset in effect.other_starts:
            x0 = x_all.copy()
            x0[model.slices[effect.name]] += np.asarray(offset) * np.asarray(effect.scale)
            minima.append(fitter.fit(usable, x0, free=free))
    x_all, fit = min(minima, key=lambda m: float(m[1].fun @ m[1].fun) if m[1] is not None else 0.0)
    predicted = model.predict(x_all)
    base = GapModel(context, []).predict(np.empty(0))
    heldout = [np.full(context.bet_s.size, np.nan), np.full(context.bet_s.size, np.nan)]
    for train, test in (halves, halves[::-1]):
        # each half refitted from the whole record's fit, scored on the other
        x_half = fitter.refit(train, x_all, free)
        p, y = model.predict(x_half)
        heldout[0][test], heldout[1][test] = p[test], y[test]
    withheld = halves[0] | halves[1]
    rms_after = _axis_rms(measured, predicted, usable)
    heldout_after = _axis_rms(measured, (heldout[0], heldout[1]), withheld)
    rms_before = previous.rms_after_deg if previous is not None else _axis_rms(measured, base, usable)
    heldout_before = _axis_rms(measured, base, withheld) if previous is None else previous.heldout_rms_after_deg
    pitch_error, yaw_error = (measured[0] - predicted[0])[usable], (measured[1] - predicted[1])[usable]
    e = np.concatenate([pitch_error, yaw_error])
    n = e.size
    n_eff = _ar1_effective(pitch_error) + _ar1_effective(yaw_error)  # the residual's own correlation, per axis
    rss = float(np.sum(e * e))
    rss0 = n * float(np.mean([v * v for v in rms_before.values()]))
    k_new = model.size - (sum(len(_effect(name).params) for name in previous.effects) if previous is not None else 0)
    aic, bic = _information(rss, rss0, n, n_eff, k_new)
    names = [p for eff in effects for p in eff.params]
    if fit is not None and fitter.dynamics:
        fit.jac = fitter.secant_jacobian(x_all, usable, free)
    sigmas, start_correlation = _sigmas(model, fit, free)
    nothing = model.start()
    # another minimum the record cannot tell from the best (within IDENTIFIABLE_SIGMAS^2 of chi-square on the effective
    # samples) leaves each parameter it puts elsewhere unidentified, however small its local sigma
    best_cost = float(fit.fun @ fit.fun) if fit is not None else 0.0
    rivals = [m for m, f in minima if f is not None and f is not fit
              and (float(f.fun @ f.fun) - best_cost) / max(best_cost / n_eff, 1e-300) < IDENTIFIABLE_SIGMAS**2]  # fmt: skip
    unidentified = {}
    for k, name in enumerate(names):
        if not np.isfinite(sigmas[k]):
            unidentified[name] = "no sigma"
        elif any(abs(r[k] - x_all[k]) > IDENTIFIABLE_SIGMAS * sigmas[k] for r in rivals):
            other = max((r[k] for r in rivals), key=lambda v: abs(v - x_all[k]))
            unidentified[name] = f"the record fits {other:.3g} as well"
        elif start_correlation[k] > IDENTIFIABLE_START_CORRELATION:
            unidentified[name] = f"correlated {start_correlation[k]:.2f} with the refitted start"
        elif abs(x_all[k] - nothing[k]) < IDENTIFIABLE_SIGMAS * sigmas[k]:
            unidentified[name] = f"within {IDENTIFIABLE_SIGMAS:g} sigmas of nothing"
    return EffectFit(
        name=effects[-1].name if effects else "reference", effects=tuple(e.name for e in effects),
        params={name: float(v) for name, v in zip(names, x_all)}, param_sigmas={name: float(v) for name, v in zip(names, sigmas)},
        rms_before_deg=rms_before, rms_after_deg=rms_after, heldout_rms_before_deg=heldout_before, heldout_rms_after_deg=heldout_after,
        aic_delta=float(aic), bic_delta=float(bic), side=effects[-1].side if effects else "", samples=int(usable.sum()),
        x=tuple(float(v) for v in x_all), unidentified=unidentified,
        start_correlation={name: float(v) for name, v in zip(names, start_correlation)},
    )  # fmt: skip


def _sigmas(model: GapModel, fit, free: NDArray[np.bool_]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Each parameter's sigma (NaN for one held, or without a fit) and its largest |correlation| with the refitted
    start's numbers (0 without them), from the fit's Jacobian corrected for correlated residuals."""
    sigmas, with_start = np.full(model.size, np.nan), np.zeros(model.size)
    if fit is None or fit.jac is None or fit.fun.size <= int(free.sum()):
        return sigmas, with_start
    index = np.nonzero(free)[0]
    with np.errstate(invalid="ignore", divide="ignore"):
        covariance = coloured_covariance(np.asarray(fit.jac, float), fit.fun)
        sd = np.sqrt(np.clip(np.diag(covariance), 0, None))
        correlation = np.nan_to_num(covariance / np.outer(sd, sd))
    sigmas[index] = sd
    start = model.slices.get("start")
    columns = [k for k, i in enumerate(index) if start is not None and start.start <= i < start.stop]
    for k, i in enumerate(index):
        if columns and k not in columns:
            with_start[i] = float(np.max(np.abs(correlation[k, columns])))
    return sigmas, with_start


def _stepwise(singles: list[EffectFit], tried: list[Effect], trial, context: GapContext, starts: dict, run,
              noise_deg: float) -> tuple[list[EffectFit], list[EffectFit]]:  # fmt: skip
    """Forward selection with joint refits, then backward elimination; returns the selected steps (each the joint
    fit of the effects chosen so far) and the dynamics fits set aside as the start absorbing the gap.

    Each step fits the chosen effects and a candidate together, every parameter free and started from the last
    fit's values (so that an effect chosen first gives back what it had absorbed of the next: a camera rotation of
    a clock lag), judged on the withheld halves against the chosen set's own withheld residual; the best accepted
    candidate (:func:`_accepted`) is added. Then each chosen effect is dropped in turn, the rest refitted jointly:
    one whose removal costs the withheld fit less than an effect must bring to be added goes, and the chain is
    refitted without it.
    """
    selected: list[EffectFit] = []
    absorbing: list[EffectFit] = []
    remaining = list(tried)
    steps = singles
    while remaining and steps:
        ranked = _ranked(steps)
        absorbing += [st for st in ranked if _absorbing(st) and _accepted(st, noise_deg) and st.name not in {a.name for a in absorbing}]
        best = next((st for st in ranked if _accepted(st, noise_deg) and not _absorbing(st)), None)
        if best is None:
            break
        selected.append(best)
        remaining = [e for e in remaining if e.name not in best.effects]
        steps = run([trial([_effect(n) for n in best.effects], e, best, _starts_of(best, context, starts)) for e in remaining])
    while len(named(selected[-1].effects) if selected else ()) >= 2:
        last = selected[-1]
        chosen = named(last.effects)
        reduced = run([trial([], None, None, _starts_of(last, context, starts), effects=[_effect(n) for n in chosen if n != drop])
                       for drop in chosen])  # fmt: skip
        kept = [(drop, fit) for drop, fit in zip(chosen, reduced) if fit is not None]
        weakest = min(kept, key=lambda pair: pair[1].heldout_total_deg, default=None)
        if weakest is None or _needed(last, weakest[1], noise_deg):
            break
        chain: list[EffectFit] = []
        for name in (n for n in chosen if n != weakest[0]):  # the chain refitted without it, in the order it was chosen
            call = trial([_effect(n) for n in chain[-1].effects] if chain else [], _effect(name), chain[-1] if chain else None,
                         _starts_of(last, context, starts))  # fmt: skip
            chain += run([call])
        selected = chain
    return selected, absorbing


def _starts_of(fit: EffectFit, context: GapContext, starts: dict) -> dict:
    """The starting values a fit's effects give the next fit (beside the comparison's lag and bias)."""
    chosen = [_effect(n) for n in fit.effects]
    slices = GapModel(context, chosen).slices
    return dict(starts) | {n: np.asarray(fit.x)[slices[n]] for n in fit.effects}


class _Evaluator:
    """Runs :func:`evaluate` on a list of argument tuples: the dynamics ones in ``jobs`` processes, the rest here."""

    def __init__(self, jobs: int):
        self.jobs = jobs
        self.pool = None
        self.failed: list[dict] = []

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        if self.pool is not None:
            self.pool.shutdown()

    def __call__(self, calls: list[tuple]) -> list[EffectFit]:
        heavy = [k for k, call in enumerate(calls) if any(e.side == "dynamics" for e in call[0])]
        out: list[EffectFit | None] = [None] * len(calls)
        if self.jobs > 1 and len(heavy) > 1:
            import concurrent.futures as cf
            import multiprocessing as mp

            if self.pool is None:
                self.pool = cf.ProcessPoolExecutor(self.jobs, mp_context=mp.get_context("spawn"))
            futures = {k: self.pool.submit(_evaluate_or_reason, *calls[k]) for k in heavy}
            for k, call in enumerate(calls):
                if k not in futures:
                    out[k] = _evaluate_or_reason(*call)
            for k, future in futures.items():
                out[k] = future.result()
        else:
            out = [_evaluate_or_reason(*call) for call in calls]
        for call, result in zip(calls, out):
            if isinstance(result, str):
                self.failed.append({"name": call[0][-1].name, "reason": result})
        return [r for r in out if not isinstance(r, str)]


def _evaluate_or_reason(*args) -> EffectFit | str:
    """:func:`evaluate`, or the reason it could not be fitted (too few samples, a singular fit): the candidate is
    then left out with it, never a crash."""
    try:
        return evaluate(*args)
    except (ValueError, np.linalg.LinAlgError, DrogueError) as exc:
        return f"could not be fitted: {str(exc).splitlines()[0]}"


def _ranked(fits: list[EffectFit]) -> list[EffectFit]:
    """Best on withheld data first; effects that cannot be told apart (their fits agree to 1e-4) in the library's order."""
    order = list(EFFECTS)
    return sorted(fits, key=lambda f: (round(math.log(max(f.heldout_total_deg, 1e-12)), 4), order.index(f.effects[-1]), f.bic_delta))


def _effect(name: str) -> Effect:
    return START if name == "start" else EFFECTS[name]


def named(effects: tuple[str, ...]) -> list[str]:
    """A fit's effects without the refitted start (which goes with every dynamics effect)."""
    return [n for n in effects if n != "start"]


def _accepted(step: EffectFit, noise_deg: float) -> bool:
    """A step is taken when it shrinks the withheld gap by MIN_HELDOUT_GAIN, the BIC agrees, and what it removes
    (in quadrature) is at least NOISE_FLOOR_FACTOR times the measurement's noise."""
    before, after = step.heldout_before_total_deg, step.heldout_total_deg
    removed = math.sqrt(max(before * before - after * after, 0.0))
    return after < (1 - MIN_HELDOUT_GAIN) * before and step.bic_delta < 0 and removed >= NOISE_FLOOR_FACTOR * noise_deg


def _needed(full: EffectFit, without: EffectFit, noise_deg: float) -> bool:
    """Whether the effect ``without`` lacks earns its place in ``full``: dropping it must cost the withheld fit what
    adding it would have had to bring (:func:`_accepted`'s gain and noise floor)."""
    before, after = without.heldout_total_deg, full.heldout_total_deg
    removed = math.sqrt(max(before * before - after * after, 0.0))
    return after < (1 - MIN_HELDOUT_GAIN) * before and removed >= NOISE_FLOOR_FACTOR * noise_deg


def _absorbing(step: EffectFit) -> bool:
    """A fit with the start refitted whose withheld residual stays ABSORBING_FACTOR times its in-sample one and which
    removes less than ABSORBING_REMOVED of the withheld gap: the start absorbing the gap, not a cause."""
    in_sample = float(math.sqrt(np.mean([v * v for v in step.rms_after_deg.values()])))
    return ("start" in step.effects and step.heldout_total_deg > ABSORBING_FACTOR * max(in_sample, 1e-12)
            and step.heldout_total_deg > (1 - ABSORBING_REMOVED) * step.heldout_before_total_deg)  # fmt: skip


# --- the whole diagnosis -------------------------------------------------------------------------


def diagnose(measured: AngleSeries, reference: AngleSeries, camera=None, vehicle=None, scenario=None, model: str = "legacy",
             candidates: list[str] | None = None, max_lag_s: float = DEFAULT_MAX_LAG_S, jobs: int = 1,
             trajectory: Trajectory | None = None) -> Diagnosis:  # fmt: skip
    """Diagnose the gap between ``measured`` and ``reference``.

    Parameters
    ----------
    measured, reference : AngleSeries
        On the same time base (BET seconds of day); any sampling, NaN where not measured.
    camera : Camera, optional
        The calibration the measurement was made with (its mounting too): for the camera
        effects and the image-position covariate.
    vehicle : Vehicle, optional
        The attach points and trailing distance (default: none; the camera effects need it).
    scenario : Scenario, optional
        Started where the measurement starts (:func:`drogue.simulate.match.match_start`):
        the dynamics effects re-simulate it with ``model``.
    candidates : list of str, optional
        The effects to try (default: every one the inputs allow).
    max_lag_s : float
        The comparison's lag search range, s.
    jobs : int
        Processes the dynamics candidates are fitted in (each re-simulates the scenario a few hundred
        times); the measurement candidates take milliseconds and stay in this one.
    trajectory : Trajectory, optional
        A best-estimated trajectory: ``scenario`` should start from it (:func:`~drogue.simulate.match.pinned_to_trajectory`),
        and its ground velocity over the record is fitted beside the angles by every re-simulation (weighed as
        :data:`~drogue.analysis.effects.TRAJECTORY_SIGMA_M_S` against the angles' noise), which pins a wind.

    Returns
    -------
    Diagnosis

    Raises
    ------
    DrogueError
        The series do not overlap (naming both ranges), too few samples to diagnose.
    """
    for name, series in (("measured", measured), ("reference", reference)):
        if not isinstance(series, AngleSeries):
            raise StageOrderError(f"diagnose: {name} must be an AngleSeries (read_angle_series, or .series() of a tracked or "
                                  f"simulated result), got {type(series).__name__}")  # fmt: skip
    comparison = compare(measured, reference, max_lag_s=max_lag_s)
    warnings = list(comparison.warnings)
    finite = np.isfinite(measured.effective_pitch_deg) & np.isfinite(measured.effective_yaw_deg)
    attach = trail = None
    if vehicle is not None:
        by_name = {c.name: c for c in vehicle.chutes}
        names = reference.chute_names or tuple(by_name)
        if all(n in by_name for n in names):
            attach = np.array([by_name[n].attach_point_m for n in names], float)
            trail = np.array([by_name[n].trailing_distance_m for n in names], float)
        else:
            warnings.append(f"the reference's chutes {', '.join(names)} are not the vehicle's ({', '.join(by_name)}): no camera effects")
    if trajectory is not None and scenario is None:
        warnings.append(f"{trajectory.source}: a trajectory pins the dynamics effects' start; without a scenario (--scenario) it is not used")
    t = measured.bet_s[finite]
    # the samples the reference covers LAG_REACH_S either side: every trial lag sees the same ones
    ref = Interpolant(reference.bet_s, reference.effective_pitch_deg)
    usable = np.isfinite(ref(t)) & np.isfinite(ref(t - LAG_REACH_S)) & np.isfinite(ref(t + LAG_REACH_S))
    if scenario is not None:
        usable &= t >= scenario.bet_start_s + LAG_REACH_S
    pitch, yaw = measured.effective_pitch_deg[finite], measured.effective_yaw_deg[finite]
    noise = _noise_deg(t, pitch, yaw, reference, usable)
    if trajectory is not None and scenario is not None:
        trajectory.at(float(t[0]))  # it must cover the record's start (naming both, else)
    context = GapContext(bet_s=t, pitch_deg=pitch, yaw_deg=yaw, reference=reference, camera=camera, attach_points_m=attach,
                         trailing_distance_m=trail, scenario=scenario, model=model,
                         trajectory=trajectory if scenario is not None else None,
                         velocity_weight_deg_per_m_s=noise / TRAJECTORY_SIGMA_M_S)  # fmt: skip
    if usable.sum() < 2 * MIN_FIT_SAMPLES:
        raise DrogueError(f"{measured.source or 'measured'}: only {int(usable.sum())} samples lie inside the reference "
                          f"{reference.source or ''} with {LAG_REACH_S} s to spare either side; a diagnosis needs {2 * MIN_FIT_SAMPLES}")  # fmt: skip
    index = np.nonzero(usable)[0]
    middle = index[index.size // 2]
    halves = (usable & (np.arange(t.size) < middle), usable & (np.arange(t.size) >= middle))
    # where the comparison puts the lag and the bias, the effects that are a lag and a bias start
    lag = float(np.clip(np.mean([comparison.axes[a].lag_s for a in AXES]), -LAG_REACH_S, LAG_REACH_S))
    starts = {"time_offset": np.array([lag]), "angle_bias": np.array([comparison.axes["pitch"].bias_deg, comparison.axes["yaw"].bias_deg])}
    tried, not_tried = [], []
    for name in candidates or list(EFFECTS):
        if name not in EFFECTS:
            raise DrogueError(f"--effects: unknown effect {name!r} (choose from {', '.join(EFFECTS)})")
        reason = context.available(EFFECTS[name])
        if reason:
            not_tried.append({"name": name, "reason": reason})
        else:
            tried.append(EFFECTS[name])
    # a dynamics effect changes the start that best matches the measurement: every fit with one refits the start too
    # (re-simulated), and a candidate alone is judged against the start refitted alone (else it would take the credit
    # for a better start); the measurement-side effects take the reference as it is, its start with it
    restarted = evaluate([START], context, usable, halves, starts) if any(e.side == "dynamics" for e in tried) else None
    if restarted is not None:  # the dynamics fits start from the refitted start
        starts = starts | {"start": np.asarray(restarted.x)}

    def with_start(effects: list[Effect]) -> list[Effect]:
        effects = [e for e in effects if e.name != "start"]
        return [START, *effects] if any(e.side == "dynamics" for e in effects) else effects

    def trial(chosen: list[Effect], effect: Effect | None, previous: EffectFit | None, step_starts: dict,
              effects: list[Effect] | None = None) -> tuple:  # fmt: skip
        """The arguments of :func:`evaluate` for a candidate alone, added to the chosen set (all refitted jointly),
        or a given set refitted jointly (``effects``: the backward elimination's); the start goes with each."""
        if effects is not None:
            return with_start(effects), context, usable, halves, step_starts, None
        if previous is None:  # a candidate alone, against the start refitted alone
            return with_start([effect]), context, usable, halves, step_starts, restarted if effect.side == "dynamics" else None
        return with_start([*chosen, effect]), context, usable, halves, step_starts, previous

    gap = max(comparison.axes[axis].rms_before_deg for axis in AXES)
    with _Evaluator(jobs) as run:
        singles = _ranked(run([trial([], e, None, starts) for e in tried]))
        selected, absorbing = ([], []) if gap <= NOISE_FLOOR_FACTOR * noise else _stepwise(singles, tried, trial, context, starts, run, noise)
    not_tried += [f for f in run.failed if f["name"] not in {e.name for e in singles}]
    final_model = GapModel(context, [_effect(n) for n in selected[-1].effects]) if selected else GapModel(context, [])
    # where the gap lies: the residual once the comparison's bias and lag are taken out
    residual = {}
    for axis, values in (("pitch", context.pitch_deg), ("yaw", context.yaw_deg)):
        a = comparison.axes[axis]
        aligned = Interpolant(reference.bet_s, reference.axis(axis))(t - a.lag_s) + a.bias_deg
        residual[axis] = np.where(usable, values - aligned, np.nan)
    windows = residual_windows(t, residual)
    covariates = residual_covariates(context, residual)
    side, evidence = _side(selected, covariates, noise, gap)
    diagnosis = Diagnosis(comparison=comparison, samples=int(usable.sum()), windows=windows, covariates=covariates, effects=singles,
                          not_tried=not_tried, selected=selected, side=side, evidence=evidence, verdict="", warnings=warnings,
                          noise_deg=noise, model=final_model, context=context, absorbing=absorbing)  # fmt: skip
    diagnosis.verdict = _verdict(diagnosis)
    return diagnosis


def _noise_deg(t: NDArray, pitch: NDArray, yaw: NDArray, reference: AngleSeries, usable: NDArray) -> float:
    """The measurement's noise, deg: from the second differences (:func:`~drogue.simulate.match.measurement_noise_deg`)
    of the measured minus the reference, not of the measured alone, so that the motion's own curvature (which a
    table every 0.1 s shows in its second differences) is taken out and only the gap's is left; the larger axis'."""
    if usable.sum() < 4:
        return MIN_NOISE_DEG
    out = []
    for measured, axis in ((pitch, reference.effective_pitch_deg), (yaw, reference.effective_yaw_deg)):
        gap = measured[usable] - Interpolant(reference.bet_s, axis)(t[usable])
        out.append(measurement_noise_deg(gap))
    return max(out)


def _side(selected: list[EffectFit], covariates: list[Covariate], noise_deg: float, gap_deg: float) -> tuple[str, list[str]]:
    evidence = []
    for step in selected:
        removed = 1 - step.heldout_total_deg / max(step.heldout_before_total_deg, 1e-12)
        evidence.append(f"{step.effects[-1]} ({EFFECTS[step.effects[-1]].side} side) removes {100 * removed:.0f} % of the withheld gap "
                        f"left before it (BIC {step.bic_delta:+.0f})")  # fmt: skip
    strongest: dict[str, Covariate] = {}
    for cv in covariates:
        if np.isfinite(cv.spearman) and (cv.name not in strongest or abs(cv.spearman) > abs(strongest[cv.name].spearman)):
            strongest[cv.name] = cv
    hints = {"image_radius_px": ("toward the frame's edges (the lens)", "toward the frame's centre"),
             "angular_rate_deg_s": ("with the angular rate (damping or time)", "as the angular rate falls"),
             "amplitude_deg": ("with the oscillation's amplitude (amplitude-dependent damping)", "as the oscillation's amplitude falls"),
             "drogue_angle_deg": ("with the drogue's angle", "as the drogue's angle falls")}  # fmt: skip
    for name, cv in sorted(strongest.items(), key=lambda kv: -abs(kv[1].spearman)):
        if abs(cv.spearman) >= 0.4:
            evidence.append(f"the {cv.axis} residual grows {hints[name][0 if cv.spearman > 0 else 1]}: rank correlation {cv.spearman:+.2f}")
    if not selected:
        if gap_deg <= NOISE_FLOOR_FACTOR * noise_deg:
            return "none", [f"the gap ({gap_deg:.2g} deg RMS) is within {NOISE_FLOOR_FACTOR:g} times the measurement's noise "
                            f"({noise_deg:.2g} deg): nothing to explain"]  # fmt: skip
        return "none", evidence or [f"no candidate effect shrinks the withheld gap by {100 * MIN_HELDOUT_GAIN:.0f} % (and by "
                                    f"{NOISE_FLOOR_FACTOR:g} times the noise) with the information criterion's agreement"]
    sides = {"measurement" if EFFECTS[s.effects[-1]].side in ("measurement", "kinematic") else "dynamics" for s in selected}
    return (sides.pop() if len(sides) == 1 else "both"), evidence


def action(name: str, params: dict[str, float], scenario=None, camera=None) -> str:
    """What to do about a selected effect with its fitted ``params``, and how: for a dynamics effect the ``--set``
    keys ``drogue simulate`` takes (from the diagnosed ``scenario``'s values)."""
    p = params
    if name == "angle_bias":
        return (f"offset the reference by {p['bias_pitch_deg']:+.3g} deg pitch and {p['bias_yaw_deg']:+.3g} deg yaw, or look for a "
                "flow-angle bias in the capsule's wake")  # fmt: skip
    if name == "time_offset":
        return f"re-check the film-to-BET sync: the measured clock lags by {p['lag_s']:+.4f} s (add it to track's --sync offset)"
    if name == "camera_misalignment":
        return (f"correct the calibration's camera mounting by the rotation ({p['rotation_x_deg']:+.3g}, {p['rotation_y_deg']:+.3g}, "
                f"{p['rotation_z_deg']:+.3g}) deg about the camera's x, y, z axes")  # fmt: skip
    if name == "lens_distortion":
        k1 = f": k1 {camera.k1 + p['delta_k1']:.5g} instead of {camera.k1:.5g}" if camera is not None else f" (k1 {p['delta_k1']:+.4g})"
        return f"recalibrate the lens{k1}"
    if name == "chute_averaging":
        return (f"compare per chute: the measured effective drogue weighs the first chute {p['first_chute_weight']:.2f}, not evenly "
                "(one chute's angles, or positions averaged)")  # fmt: skip
    chutes = list(getattr(scenario, "chutes", ()) or ())
    if name == "drogue_force":
        f = p["drogue_force_factor"]
        keys = " ".join(f"--set chutes.{k}.cds_m2={c.cds_m2 * f:.4g}" for k, c in enumerate(chutes))
        return (f"scale the drogues' pull by {f:.3f}: {keys} (or wake_q_ratio by the same factor: the angles see only their "
                "product)") if keys else f"scale the drogues' pull (wake_q_ratio x CdS) by {f:.3f}"  # fmt: skip
    if name == "wind":
        from drogue.analysis.effects import track_axes

        if scenario is None:
            return "add the fitted wind to the scenario's"
        along, right = track_axes(scenario)
        total = np.asarray(scenario.wind_m_s, float) + p["wind_along_track_m_s"] * along + p["wind_cross_track_m_s"] * right
        return (f"--set wind.velocity_m_s=[{total[0]:.3g}, {total[1]:.3g}, {total[2]:.3g}]: the scenario's wind "
                f"[{', '.join(f'{v:.3g}' for v in scenario.wind_m_s)}] m/s plus the fitted one (the value replaces the scenario's)")
    if name == "amplitude_dependent_cmq":
        if scenario is None:
            return "revise the capsule's Cm_q table (offset and amplitude dependence)"
        aoa = np.asarray(scenario.aero.total_aoa_deg, float)
        table = np.asarray(scenario.aero.cmq, float) + p["cmq_offset"] + p["cmq_slope_per_45deg"] * aoa / 45.0
        return f"revise the capsule's Cm_q table: --set aero.cmq=[{', '.join(f'{v:.3g}' for v in table)}]"
    if name == "legacy_alignment":
        keys = " ".join(f"--set chutes.{k}.legacy_alignment={p['legacy_alignment']:.3g}" for k in range(len(chutes)))
        return f"turn the two-body model's pull toward the attach-point velocity (the Apollo legacy premise): {keys}".rstrip(": ")
    raise ValueError(f"no action for {name}")


def _effect_text(name: str, fit: EffectFit, scenario, camera) -> str:
    """One selected effect in the verdict: its parameters with their sigmas, then what to do (only with identifiable
    values; a parameter that is not is given with what would pin it)."""
    effect = EFFECTS[name]
    numbers = ", ".join(f"{k} {fit.params[k]:.4g} ± {fit.param_sigmas[k]:.2g}" for k in effect.params)
    weak = [k for k in effect.params if k in fit.unidentified]
    text = f"{name} ({numbers})"
    if not weak:
        return f"{text}: {action(name, fit.params, scenario, camera)}"
    why = [f"{k} is not identifiable ({fit.unidentified[k]})" for k in weak]
    pin = " a best-estimated trajectory (--trajectory) would pin it" if name == "wind" else " a longer record, or one with more motion, would pin it"
    if len(weak) == len(effect.params):
        return f"{text}: {'; '.join(why)}, so no value is given to apply;{pin}"
    return f"{text}: {'; '.join(why)} (not a value to apply;{pin}); {action(name, fit.params, scenario, camera)} for the rest"


def _verdict(d: Diagnosis) -> str:
    rms = ", ".join(f"{axis} {d.comparison.axes[axis].rms_before_deg:.3g}" for axis in AXES)
    gap = max(d.comparison.axes[axis].rms_before_deg for axis in AXES)
    absorbed = ""
    if d.absorbing:
        a = d.absorbing[0]
        in_sample = math.sqrt(np.mean([v * v for v in a.rms_after_deg.values()]))
        absorbed = (f" {' + '.join(named(a.effects))} was set aside: it fits the record to {in_sample:.3g} deg in-sample but predicts "
                    f"the withheld halves only to {a.heldout_total_deg:.3g} deg (from {a.heldout_before_total_deg:.3g}): the start "
                    f"absorbing the gap, not a cause.")  # fmt: skip
    if not d.selected:
        tried = f" (tried {', '.join(e.name for e in d.effects)})" if d.effects else ""
        if gap <= NOISE_FLOOR_FACTOR * d.noise_deg:
            return (f"No gap beyond the measurement's noise: RMS {rms} deg, within {NOISE_FLOOR_FACTOR:g} times the noise of about "
                    f"{d.noise_deg:.2g} deg; nothing is selected{tried}.")  # fmt: skip
        if gap <= UNEXPLAINED_FACTOR * d.noise_deg:
            return (f"The measurement and the reference agree within the measurement's noise (RMS {rms} deg, noise about "
                    f"{d.noise_deg:.2g} deg){tried}.{absorbed}")
        return (f"No candidate effect explains the gap (RMS {rms} deg) on withheld data: none shrinks it by "
                f"{100 * MIN_HELDOUT_GAIN:.0f} % with the information criterion's agreement{tried}; the reference does not move like "
                f"the measurement (a model-structure difference, or an effect outside the library).{absorbed}")
    last = d.selected[-1]
    removed = 1 - last.heldout_total_deg / max(d.selected[0].heldout_before_total_deg, 1e-12)
    chosen = named(last.effects)
    scenario, camera = (d.context.scenario, d.context.camera) if d.context is not None else (None, None)
    text = (f"The gap (RMS {rms} deg) is on the {d.side} side: {' + '.join(chosen)} {'removes' if len(chosen) == 1 else 'remove'} "
            f"{100 * removed:.0f} % of it on withheld data. " + ". ".join(_effect_text(n, last, scenario, camera) for n in chosen))  # fmt: skip
    noise = d.noise_deg
    if last.heldout_total_deg > UNEXPLAINED_FACTOR * noise:
        text += (f". What remains ({last.heldout_total_deg:.3g} deg on withheld data, against the measurement's noise of about "
                 f"{noise:.2g} deg) no candidate explains: the reference does not move like the measurement")
    implausible = [k for e in chosen for k, start, scale in zip(EFFECTS[e].params, EFFECTS[e].start, EFFECTS[e].scale)
                   if abs(last.params[k] - start) > IMPLAUSIBLE_SCALES * scale]  # fmt: skip
    if implausible:
        text += f"; {', '.join(implausible)} {'is' if len(implausible) == 1 else 'are'} implausibly large: read as a symptom, not a value"
    return text + "." + absorbed


# --- the stage's output edge ------------------------------------------------------------------------


def write_diagnosis(path, diagnosis: Diagnosis, provenance_record: dict) -> None:
    """Store a diagnosis as MCAP (atomically): ``/diagnose/residuals`` (per sample: measured, reference, the
    residual raw, aligned and after the selected effects), ``/diagnose/corrected_reference``
    (``drogue.DrogueAngles``: the reference with the selected effects, for Foxglove's plots),
    ``/diagnose/correction/<k>_<effect>`` (each selected step's correction to the reference and the corrected
    angles), metadata ``diagnosis`` and the attachment ``diagnosis.json`` (``drogue diagnose --json``)."""
    import json

    from drogue.runfile import ANGLES_SCHEMA, RunWriter, angles_schema, jsonable

    table = diagnosis.residuals()
    result = diagnosis.as_dict()
    with RunWriter(path, provenance_record) as run:
        run.add_topic("/diagnose/residuals", "drogue.DiagnosisSample", {
            "title": "drogue.DiagnosisSample", "type": "object", "properties": {k: {"type": "number"} for k in table.columns}})  # fmt: skip
        run.write_frame("/diagnose/residuals", table)
        if "pitch_corrected_reference_deg" in table.columns:
            run.add_topic("/diagnose/corrected_reference", ANGLES_SCHEMA, angles_schema(0))
            run.write_frame("/diagnose/corrected_reference", pd.DataFrame({
                "bet_s": table.bet_s, "pitch_deg": table.pitch_corrected_reference_deg, "yaw_deg": table.yaw_corrected_reference_deg}))  # fmt: skip
        # each selected step's correction: what the effects chosen so far add to the reference, as a series
        context = diagnosis.context
        for k, step in enumerate(diagnosis.selected, start=1):
            topic = f"/diagnose/correction/{k}_{step.effects[-1]}"
            pitch, yaw = GapModel(context, [_effect(n) for n in step.effects]).predict(np.asarray(step.x))
            run.add_topic(topic, "drogue.DiagnosisCorrection", {"title": "drogue.DiagnosisCorrection", "type": "object", "properties": {
                k: {"type": "number"} for k in ("bet_s", "pitch_correction_deg", "yaw_correction_deg", "pitch_deg", "yaw_deg")}})  # fmt: skip
            run.write_frame(topic, pd.DataFrame({"bet_s": table.bet_s, "pitch_correction_deg": pitch - table.pitch_reference_deg,
                                                 "yaw_correction_deg": yaw - table.yaw_reference_deg,
                                                 "pitch_deg": pitch, "yaw_deg": yaw}))  # fmt: skip
        run.add_metadata("diagnosis", {k: v for k, v in result.items() if k in ("verdict", "side", "selected", "axes", "windows")})
        run.attach("diagnosis.json", json.dumps(jsonable(result), indent=2, allow_nan=False).encode(), "application/json")

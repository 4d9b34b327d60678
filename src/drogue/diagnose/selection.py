"""Fitting the candidate effects on withheld data, and selecting them (:mod:`drogue.diagnose.diagnosis`'s core).

:func:`evaluate` fits a set of effects (:mod:`drogue.diagnose.effects`) in-sample and on each
withheld half of the record, with sigmas corrected for correlated residuals and information
criteria on the effective sample count; :func:`stepwise` selects a set by forward selection
with joint refits and backward elimination, under the rules below (the withheld gain, the
noise floor, the start absorbing the gap). The re-simulating fits fly their Jacobians as one
batch of runs. No I/O.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing as mp
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from drogue.compare.alignment import AXES, coloured_covariance
from drogue.diagnose.effects import EFFECTS, START, Effect, GapContext, GapModel
from drogue.errors import DrogueError
from drogue.signal import ar1_effective_samples

#: The least fraction of the withheld gap an effect must remove to be selected.
MIN_HELDOUT_GAIN = 0.10

#: The fits' finite-difference step, in units of each parameter's typical size (Effect.scale).
FINITE_DIFFERENCE_STEP = 1e-6

#: A re-simulating fit stops when a step changes its cost or its parameters by less than this fraction (scipy's ftol and
#: xtol; its default 1e-8 takes about 60 % more runs for the same cost to four digits).
DYNAMICS_TOLERANCE = 1e-5

#: The sigmas' central-difference step, in units of each parameter's typical size.
SECANT_STEP = 0.02

#: A fitted parameter is identifiable when it lies this many sigmas from doing nothing (its sigma, from the whole
#: covariance, already carries what the refitted start can trade for it) and its correlation with every number of the
#: refitted start stays within IDENTIFIABLE_START_CORRELATION (beyond it, only the linearization tells them apart).
IDENTIFIABLE_SIGMAS = 3.0
IDENTIFIABLE_START_CORRELATION = 0.99

#: The noise floor: a gap whose RMS stays within this many times the measurement's noise on both axes is no gap,
#: and an effect is selected only if what it removes from the withheld gap (in quadrature: sqrt(before^2 - after^2))
#: is at least this many times the noise.
NOISE_FLOOR_FACTOR = 1.5

#: The most swaps of a chosen effect for another after the backward elimination (:func:`_swapped`).
MAX_SWAPS = 2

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
    fold_params: tuple[dict[str, tuple[float, ...]], ...] = ()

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
        return {
            "name": self.name,
            "params": self.params,
            "param_sigmas": self.param_sigmas,
            "rms_before_deg": self.rms_before_deg,
            "rms_after_deg": self.rms_after_deg,
            "heldout_rms_before_deg": self.heldout_rms_before_deg,
            "heldout_rms_after_deg": self.heldout_rms_after_deg,
            "aic_delta": self.aic_delta,
            "bic_delta": self.bic_delta,
            "removed_fraction": removed_fraction(self.rms_before_deg, self.rms_after_deg),
            "heldout_removed_fraction": removed_fraction(self.heldout_rms_before_deg, self.heldout_rms_after_deg),
            "side": self.side,
            "samples": self.samples,
            "identifiable": self.identifiable,
            "unidentified": self.unidentified,
            "start_correlation": self.start_correlation,
        }


def removed_fraction(before: dict[str, float], after: dict[str, float]) -> dict[str, float]:
    """Per axis, the fraction of the RMS gap an effect removes (negative: it grows)."""
    return {axis: (1 - after[axis] / before[axis]) if before[axis] > 0 else 0.0 for axis in before}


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
        self.tolerances = {"ftol": DYNAMICS_TOLERANCE, "xtol": DYNAMICS_TOLERANCE} if self.dynamics else {}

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
        from scipy.optimize import least_squares  # scipy at first use: not in every command's start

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

        fit = least_squares(
            lambda zf: self.residual(full(zf), pick),
            z_start[free],
            bounds=(z_low[free], z_high[free]),
            jac=jacobian if self.dynamics else "2-point",
            diff_step=FINITE_DIFFERENCE_STEP,
            max_nfev=evaluations or self.budget * int(free.sum()),
            **self.tolerances,
        )
        fit.jac = fit.jac / scale[free]  # d residual / d parameter
        return full(fit.x), fit

    def secant_jacobian(self, x: NDArray, pick: NDArray, free: NDArray) -> NDArray:
        """d residual / d parameter at ``x`` by central differences over SECANT_STEP typical sizes (a re-simulating
        model's runs flown as one batch): what the sigmas use, as the record sees the
        parameters over their own scale, not the flight's fine-scale roughness (the crossflow's direction flips
        where the angle of attack crosses zero)."""
        index = np.nonzero(free)[0]
        low, high = self.model.bounds()
        steps = SECANT_STEP * self.model.scale()[index]
        plus = [np.minimum(x + steps[i] * np.eye(x.size)[k], high) for i, k in enumerate(index)]
        minus = [np.maximum(x - steps[i] * np.eye(x.size)[k], low) for i, k in enumerate(index)]
        self.model.prefetch(plus + minus)
        return np.stack([(self.residual(p, pick) - self.residual(m, pick)) / (p - m)[k] for p, m, k in zip(plus, minus, index)], axis=1)

    def refit(self, train: NDArray, x_all: NDArray, free: NDArray, start: dict[str, tuple[float, ...]] | None = None) -> NDArray:
        """The parameters refitted on the samples ``train`` alone, by the whole record's fit (:meth:`fit`). A
        measurement-side fit starts from the whole record's fit ``x_all``; a re-simulating one never does (the record's
        other half would steer it wherever the train half is flat, and the start would seem to predict what it only
        fits): it starts from ``start``, the previous step's refit on this same half (per effect), and from the fit's
        own starting values for the rest (the start refitted alone, an effect at doing nothing). An effect new to the set that the
        record sees through its square near doing nothing (:attr:`Effect.other_starts`) and that is left where it
        started is refitted from its other starts too, the best on the train samples kept."""
        if not self.dynamics:
            return self.fit(train, x_all, evaluations=8 * (int(free.sum()) + 1), free=free)[0]
        low, high = self.model.bounds()
        x0 = np.asarray(self.x0, float).copy()
        for name, values in (start or {}).items():
            if name in self.model.slices:
                x0[self.model.slices[name]] = values
        x0 = np.clip(x0, low, high)

        def from_(x: NDArray) -> tuple[NDArray, float]:
            found, fit = self.fit(train, x, free=free)
            return found, float(fit.fun @ fit.fun)

        best = from_(x0)
        scale = self.model.scale()
        for effect in self.model.effects:
            at = self.model.slices[effect.name]
            if not effect.other_starts or (start and effect.name in start) or np.any(np.abs(best[0][at] - x0[at]) > 1e-6 * scale[at]):
                continue
            for offset in effect.other_starts:
                moved = x0.copy()
                moved[at] = np.clip(x0[at] + np.asarray(offset) * scale[at], low[at], high[at])
                best = min(best, from_(moved), key=lambda found: found[1])
        return best[0]


def _axis_rms(measured: NDArray, predicted: tuple[NDArray, NDArray], pick: NDArray) -> dict[str, float]:
    return {axis: float(np.sqrt(np.mean((measured[k][pick] - predicted[k][pick]) ** 2))) for k, axis in enumerate(AXES)}


def _information(rss: float, rss0: float, n: int, n_eff: float, k: int) -> tuple[float, float]:
    """AIC and BIC of a model with k more parameters than the one it is compared with, on n_eff samples."""
    log_ratio = math.log(max(rss, 1e-300) / max(rss0, 1e-300))
    return n_eff * log_ratio + 2 * k, n_eff * log_ratio + k * math.log(max(n_eff, 2.0))


def _minima(effects: list[Effect], model: GapModel, fitter: _Fitter, usable: NDArray, free: NDArray[np.bool_]) -> list[tuple]:
    """The in-sample fit, and for an effect seen through its square near nothing its fits started either side too:
    each (x, the solver's result)."""
    x_all, fit = fitter.fit(usable, free=free)
    minima = [(x_all, fit)]
    for effect in effects:
        for offset in effect.other_starts:
            x0 = x_all.copy()
            x0[model.slices[effect.name]] += np.asarray(offset) * np.asarray(effect.scale)
            minima.append(fitter.fit(usable, x0, free=free))
    return minima


def _withheld_fits(
    effects: list[Effect],
    model: GapModel,
    fitter: _Fitter,
    folds: tuple[NDArray, ...],
    x_all: NDArray,
    free: NDArray[np.bool_],
    fold_starts: tuple[dict, ...],
) -> tuple[list[NDArray], list[dict]]:
    """Each withheld fold predicted from a fit to the others (refitted from ``fold_starts``, else the whole record's
    fit): the withheld predictions per axis (deg, NaN outside the folds), and each fold's fit's parameters."""
    size = folds[0].size
    heldout = [np.full(size, np.nan), np.full(size, np.nan)]
    fold_params = []
    for k, test in enumerate(folds):
        train = np.zeros(size, dtype=bool)
        for j, other in enumerate(folds):
            if j != k:
                train |= other
        x_fold = fitter.refit(train, x_all, free, fold_starts[k] if fold_starts else None)
        fold_params.append({e.name: tuple(float(v) for v in x_fold[model.slices[e.name]]) for e in effects})
        p, y = model.predict(x_fold)
        heldout[0][test], heldout[1][test] = p[test], y[test]
    return heldout, fold_params


def _unidentified(
    names: list[str], x_all: NDArray, fit, minima: list[tuple], sigmas: NDArray, start_correlation: NDArray, nothing: NDArray, n_eff: float
) -> dict[str, str]:
    """Each parameter the record does not pin, with why: no sigma, another minimum as good, correlated with the
    refitted start, or within IDENTIFIABLE_SIGMAS of nothing."""
    # another minimum the record cannot tell from the best (within IDENTIFIABLE_SIGMAS^2 of chi-square on the effective
    # samples) leaves each parameter it puts elsewhere unidentified, however small its local sigma
    best_cost = float(fit.fun @ fit.fun) if fit is not None else 0.0
    rivals = [
        m
        for m, f in minima
        if f is not None and f is not fit and (float(f.fun @ f.fun) - best_cost) / max(best_cost / n_eff, 1e-300) < IDENTIFIABLE_SIGMAS**2
    ]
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
    return unidentified


def evaluate(
    effects: list[Effect],
    context: GapContext,
    usable: NDArray,
    folds: tuple[NDArray, ...],
    starts: dict[str, NDArray],
    previous: EffectFit | None = None,
    fold_starts: tuple[dict, ...] = (),
) -> EffectFit:
    """Fit a set of effects (every parameter free) in-sample and on withheld folds, each fold predicted from a fit to
    the others (a re-simulating fit from ``fold_starts``: the earlier step's refit without that fold); compare with
    ``previous`` (the set without the last effect, on its own withheld score) or with the reference alone."""
    model = GapModel(context, effects)
    measured = np.stack([context.pitch_deg, context.yaw_deg])
    fitter = _Fitter(model, measured, starts)
    free = np.ones(model.size, dtype=bool)
    minima = _minima(effects, model, fitter, usable, free)
    x_all, fit = min(minima, key=lambda m: float(m[1].fun @ m[1].fun) if m[1] is not None else 0.0)
    predicted = model.predict(x_all)
    base = GapModel(context, []).predict(np.empty(0))
    heldout, fold_params = _withheld_fits(effects, model, fitter, folds, x_all, free, fold_starts)
    withheld = np.logical_or.reduce(folds)
    rms_after = _axis_rms(measured, predicted, usable)
    heldout_after = _axis_rms(measured, (heldout[0], heldout[1]), withheld)
    rms_before = previous.rms_after_deg if previous is not None else _axis_rms(measured, base, usable)
    heldout_before = _axis_rms(measured, base, withheld) if previous is None else previous.heldout_rms_after_deg
    pitch_error, yaw_error = (measured[0] - predicted[0])[usable], (measured[1] - predicted[1])[usable]
    e = np.concatenate([pitch_error, yaw_error])
    n = e.size
    n_eff = ar1_effective_samples(pitch_error) + ar1_effective_samples(yaw_error)  # the residual's own correlation, per axis
    rss = float(np.sum(e * e))
    rss0 = n * float(np.mean([v * v for v in rms_before.values()]))
    k_new = model.size - (sum(len(effect_named(name).params) for name in previous.effects) if previous is not None else 0)
    aic, bic = _information(rss, rss0, n, n_eff, k_new)
    names = [p for eff in effects for p in eff.params]
    if fit is not None and fitter.dynamics:
        fit.jac = fitter.secant_jacobian(x_all, usable, free)
    sigmas, start_correlation = _sigmas(model, fit, free)
    unidentified = _unidentified(names, x_all, fit, minima, sigmas, start_correlation, model.start(), n_eff)
    return EffectFit(
        name=effects[-1].name if effects else "reference",
        effects=tuple(e.name for e in effects),
        params={name: float(v) for name, v in zip(names, x_all)},
        param_sigmas={name: float(v) for name, v in zip(names, sigmas)},
        rms_before_deg=rms_before,
        rms_after_deg=rms_after,
        heldout_rms_before_deg=heldout_before,
        heldout_rms_after_deg=heldout_after,
        aic_delta=float(aic),
        bic_delta=float(bic),
        side=effects[-1].side if effects else "",
        samples=int(usable.sum()),
        x=tuple(float(v) for v in x_all),
        unidentified=unidentified,
        start_correlation={name: float(v) for name, v in zip(names, start_correlation)},
        fold_params=tuple(fold_params),
    )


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


def stepwise(
    singles: list[EffectFit], tried: list[Effect], trial, context: GapContext, starts: dict, run, noise_deg: float, gap_deg: float
) -> tuple[list[EffectFit], list[EffectFit]]:
    """Forward selection with joint refits, backward elimination, then swaps; returns the selected steps (each the
    joint fit of the effects chosen so far) and the dynamics fits set aside as the start absorbing the gap.

    Each step fits the chosen effects and a candidate together, every parameter free and started from the last
    fit's values (so that an effect chosen first gives back what it had absorbed of the next: a camera rotation of
    a clock lag), judged on the withheld halves against the chosen set's own withheld residual; the best accepted
    candidate (:func:`accepted`) is added. After the first step only the candidates that shrank the withheld gap
    alone are tried (one that makes it worse alone has nothing of its own to add). Then each chosen effect is
    dropped in turn, the rest refitted jointly: one whose removal costs the withheld fit less than an effect must
    bring to be added goes, and the chain is refitted without it. Last, each chosen effect is swapped in turn for
    each such candidate of its kind (:func:`_swapped`). ``gap_deg``: the withheld gap before any effect (what a fit
    must take the larger part of not to be the start absorbing it, :func:`start_absorbs_gap`).
    """
    absorbs = lambda step: start_absorbs_gap(step, gap_deg)  # noqa: E731
    absorbing: list[EffectFit] = []
    # after the first step, only the candidates that shrank the withheld gap alone are tried beside the chosen ones
    helped = [f.name for f in ranked(singles) if f.heldout_total_deg < f.heldout_before_total_deg]
    again = lambda names, last: _chain(names, last, trial, context, starts, run)  # noqa: E731
    selected: list[EffectFit] = []
    remaining = list(tried)
    steps = singles
    while remaining and steps:
        order = ranked(steps)
        absorbing += [st for st in order if absorbs(st) and accepted(st, noise_deg) and st.name not in {a.name for a in absorbing}]
        best = next((st for st in order if accepted(st, noise_deg) and not absorbs(st)), None)
        if best is None:
            break
        selected.append(best)
        remaining = [e for e in remaining if e.name not in best.effects and e.name in helped]
        steps = run([trial([effect_named(n) for n in best.effects], e, best, _starts_of(best, context, starts)) for e in remaining])
    while len(named(selected[-1].effects) if selected else ()) >= 2:
        last = selected[-1]
        chosen = named(last.effects)
        reduced = run(
            [
                trial([], None, None, _starts_of(last, context, starts), effects=[effect_named(n) for n in chosen if n != drop], halves_from=last)
                for drop in chosen
            ]
        )
        kept = [(drop, fit) for drop, fit in zip(chosen, reduced) if fit is not None]
        weakest = min(kept, key=lambda pair: pair[1].heldout_total_deg, default=None)
        if weakest is None or needed(last, weakest[1], noise_deg):
            break
        selected = again([n for n in chosen if n != weakest[0]], last)
    return _swapped(selected, helped, trial, context, starts, run, again, absorbs), absorbing


def _swapped(selected: list[EffectFit], candidates: list[str], trial, context: GapContext, starts: dict, run, again, absorbs) -> list[EffectFit]:
    """The selected set with a chosen effect swapped for a candidate of its kind (the measurement side's for the
    measurement side's, a dynamics effect's for a dynamics effect's) while the swapped set, refitted jointly,
    predicts the withheld halves MIN_HELDOUT_GAIN better: forward selection takes the best effect alone first, and two
    effects together can be told better by another first one (a crosswind standing for a drogue force beside a camera
    rotation; a bias for a chute weighting). Up to MAX_SWAPS swaps; the chain is refitted in its order after each."""
    for _ in range(MAX_SWAPS):
        if not selected:
            break
        last = selected[-1]
        chosen = named(last.effects)
        pairs = [
            (drop, name)
            for drop in chosen
            for name in candidates
            if name not in chosen and (EFFECTS[name].side == "dynamics") == (EFFECTS[drop].side == "dynamics")
        ]
        fits = run(
            [
                trial(
                    [],
                    None,
                    None,
                    _starts_of(last, context, starts),
                    halves_from=last,
                    effects=[effect_named(name if n == drop else n) for n in chosen],
                )
                for drop, name in pairs
            ]
        )
        best = min((f for f in fits if not absorbs(f)), key=lambda f: f.heldout_total_deg, default=None)
        if best is None or best.heldout_total_deg >= (1 - MIN_HELDOUT_GAIN) * last.heldout_total_deg:
            break
        swapped = set(named(best.effects))
        order = [n if n in swapped else next(iter(swapped - set(chosen))) for n in chosen]
        selected = again(order, best)
    return selected


def _chain(names: list[str], last: EffectFit, trial, context: GapContext, starts: dict, run) -> list[EffectFit]:
    """The steps of a set refitted in the order given, each from ``last``'s values and each half from ``last``'s
    refit on it (what the backward elimination and the swaps leave)."""
    chain: list[EffectFit] = []
    for name in names:
        call = trial(
            [effect_named(n) for n in chain[-1].effects] if chain else [],
            effect_named(name),
            chain[-1] if chain else None,
            _starts_of(last, context, starts),
            halves_from=last,
        )
        chain += run([call])
    return chain


def _starts_of(fit: EffectFit, context: GapContext, starts: dict) -> dict:
    """The starting values a fit's effects give the next fit (beside the comparison's lag and bias)."""
    chosen = [effect_named(n) for n in fit.effects]
    slices = GapModel(context, chosen).slices
    return dict(starts) | {n: np.asarray(fit.x)[slices[n]] for n in fit.effects}


class Evaluator:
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


def ranked(fits: list[EffectFit]) -> list[EffectFit]:
    """Best on withheld data first; effects that cannot be told apart (their fits agree to 1e-4) in the library's order."""
    order = list(EFFECTS)
    return sorted(fits, key=lambda f: (round(math.log(max(f.heldout_total_deg, 1e-12)), 4), order.index(f.effects[-1]), f.bic_delta))


def effect_named(name: str) -> Effect:
    return START if name == "start" else EFFECTS[name]


def named(effects: tuple[str, ...]) -> list[str]:
    """A fit's effects without the refitted start (which goes with every dynamics effect)."""
    return [n for n in effects if n != "start"]


def _removed(before: float, after: float) -> float:
    """What a fit takes away from a gap, in quadrature: sqrt(before^2 - after^2), deg (0 if it grows)."""
    return math.sqrt(max(before * before - after * after, 0.0))


def _total(rms: dict[str, float]) -> float:
    return float(math.sqrt(np.mean([v * v for v in rms.values()])))


def accepted(step: EffectFit, noise_deg: float) -> bool:
    """A step is taken when it shrinks the withheld gap by MIN_HELDOUT_GAIN, the BIC agrees, and what it removes
    (in quadrature) is at least NOISE_FLOOR_FACTOR times the measurement's noise, on the withheld halves and in the
    record alike (a withheld gain the whole record's fit does not show is the smaller set's half refits falling
    short, not the effect)."""
    before, after = step.heldout_before_total_deg, step.heldout_total_deg
    floor = NOISE_FLOOR_FACTOR * noise_deg
    return (
        after < (1 - MIN_HELDOUT_GAIN) * before
        and step.bic_delta < 0
        and _removed(before, after) >= floor
        and _removed(_total(step.rms_before_deg), _total(step.rms_after_deg)) >= floor
    )


def needed(full: EffectFit, without: EffectFit, noise_deg: float) -> bool:
    """Whether the effect ``without`` lacks earns its place in ``full``: dropping it must cost the withheld fit what
    adding it would have had to bring (:func:`accepted`'s gain and noise floor, withheld and in the record)."""
    before, after = without.heldout_total_deg, full.heldout_total_deg
    floor = NOISE_FLOOR_FACTOR * noise_deg
    return (
        after < (1 - MIN_HELDOUT_GAIN) * before
        and _removed(before, after) >= floor
        and _removed(_total(without.rms_after_deg), _total(full.rms_after_deg)) >= floor
    )


def start_absorbs_gap(step: EffectFit, gap_deg: float) -> bool:
    """A fit with the start refitted whose withheld residual stays ABSORBING_FACTOR times its in-sample one and which
    removes less than ABSORBING_REMOVED of the withheld gap (``gap_deg`` before any effect, or before this step if
    larger: a later step is not judged on what the earlier ones left): the start absorbing the gap, not a cause."""
    return (
        "start" in step.effects
        and step.heldout_total_deg > ABSORBING_FACTOR * max(_total(step.rms_after_deg), 1e-12)
        and step.heldout_total_deg > (1 - ABSORBING_REMOVED) * max(gap_deg, step.heldout_before_total_deg)
    )

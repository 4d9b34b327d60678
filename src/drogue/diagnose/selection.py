"""Fitting a set of candidate effects on the record and on withheld blocks of it, and the rules one set must pass
against another (:mod:`drogue.diagnose.sets` searches the sets with them).

:func:`evaluate` fits a set of effects (:mod:`drogue.diagnose.effects`) on the whole record, with sigmas
corrected for correlated residuals and information criteria on the effective sample count, then predicts each
withheld fold (interleaved blocks, :func:`interleaved_folds`) from the fit refitted without it; :func:`beats`
says whether one set predicts the withheld blocks better than another by more than the noise can make;
:func:`start_absorbs_gap` sets aside a fit that only matches (the contiguous halves' test). The re-simulating fits
fly their Jacobians as one batch of runs. No I/O.
"""

from __future__ import annotations

import concurrent.futures as cf
import math
import multiprocessing as mp
import threading
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from drogue.compare.alignment import AXES, coloured_covariance
from drogue.diagnose.effects import EFFECTS, REMATCH, START, START_NAMES, Effect, GapContext, GapModel
from drogue.errors import DrogueError
from drogue.signal import ar1_effective_samples, integrated_effective_samples

#: The least fraction of the withheld gap an effect must remove to be selected.
MIN_HELDOUT_GAIN = 0.10

#: The fits' finite-difference step, in units of each parameter's typical size (Effect.scale).
FINITE_DIFFERENCE_STEP = 1e-6

#: A re-simulating fit stops when a step changes its cost or its parameters by less than this fraction (scipy's ftol and
#: xtol; its default 1e-8 takes about 60 % more runs for the same cost to four digits).
DYNAMICS_TOLERANCE = 1e-5

#: The fewest solver steps a fit is allowed, however few its parameters (a drogue force alone left at 4 steps is not
#: converged, and a camera rotation and a bias beside it took what it left).
MIN_EVALUATIONS = 30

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

#: One set beats another only where its withheld squared error is smaller by this many sigmas of the difference
#: (paired, sample by sample, on the AR(1) effective count of the difference): within it, the record cannot tell them apart.
DIFFERENCE_SIGMAS = 2.0

#: The withheld blocks: the record is cut into blocks of about BLOCK_S (shorter than the 2.1 s oscillation, so that
#: every fold's fit sees every phase of it and predicts by interpolation, not extrapolation), dealt in turn into at
#: most MAX_FOLDS folds, and at least MIN_BLOCKS of them.
BLOCK_S = 0.5
MAX_FOLDS = 7
MIN_BLOCKS = 4

#: A fit with the start refitted whose withheld residual stays this many times its in-sample one, having removed less
#: than ABSORBING_REMOVED of the withheld gap, is the start absorbing the gap (it matches what it sees, and does not
#: predict the half it does not): not a cause. (A real effect beside another not yet modelled also predicts worse than
#: it fits, but takes the larger part of the withheld gap away.)
ABSORBING_FACTOR = 3.0
ABSORBING_REMOVED = 0.5


# --- results ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class EffectFit:
    """One set of candidate effects fitted on the record and on withheld folds of it.

    The RMS fields are per axis, ``{"pitch": ..., "yaw": ...}``, deg; the ``before`` ones are the reference's, as
    given. ``heldout_error_deg`` holds each used sample's withheld error ((2, N): pitch, yaw, measured minus predicted,
    deg; NaN where not used), what :func:`told_apart` compares sample by sample; ``rss``: the in-sample sum of squares
    (angles only, deg^2); ``effective_samples``: the in-sample residual's effective count from its integrated
    autocorrelation time, both axes (:func:`~drogue.signal.integrated_effective_samples`).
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
    heldout_error_deg: NDArray[np.float64] | None = field(default=None, repr=False, compare=False)
    rss: float = float("nan")
    effective_samples: float = float("nan")
    halves_deg: float = float("nan")  # the contiguous halves' withheld RMS (deg), where the start-absorbing test ran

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
            "effects": list(self.effects),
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

    @classmethod
    def from_dict(cls, data: dict) -> EffectFit:
        """A fit as :meth:`as_dict` stored it (without its per-sample withheld errors)."""
        keys = ("name", "params", "param_sigmas", "rms_before_deg", "rms_after_deg", "heldout_rms_before_deg", "heldout_rms_after_deg")
        return cls(
            **{k: data[k] for k in keys},
            effects=tuple(data["effects"]),
            aic_delta=float(data["aic_delta"]),
            bic_delta=float(data["bic_delta"]),
            side=data["side"],
            samples=int(data["samples"]),
            unidentified=dict(data["unidentified"]),
            start_correlation=dict(data["start_correlation"]),
        )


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
        # the start's measurement weighs in proportion to what the angles leave (:meth:`fit`): set by the first fit
        self.hold: float | None = None if START_NAMES & set(model.slices) and model.context.start_measurement is not None else 1.0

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
        re-simulated against a trajectory, its weighed velocity residual over their span, then the start's
        measurement against the prediction (:meth:`~drogue.diagnose.effects.GapModel.start_rows`, a re-simulation's)."""
        rows = self._velocity_rows(pick) if self.dynamics and self.model.context.trajectory is not None else np.empty(0, bool)
        held = 4 if START_NAMES & set(self.model.slices) and self.model.context.start_measurement is not None else 0
        try:
            p, y, start = self.model.predict_with_start(x)
            velocity = self.model.velocity_residual(x)[rows] if rows.size else np.empty(0)
        except DrogueError:  # a re-simulation that diverges: a bad trial, not a stop
            return np.full(2 * int(pick.sum()) + int(rows.sum()) + held, 1e3)
        r = np.concatenate([(self.measured[0] - p)[pick], (self.measured[1] - y)[pick], velocity, -(self.hold or 1.0) * start])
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

        def solve(z0: NDArray):
            return least_squares(
                lambda zf: self.residual(full(zf), pick),
                z0,
                bounds=(z_low[free], z_high[free]),
                jac=jacobian if self.dynamics else "2-point",
                diff_step=FINITE_DIFFERENCE_STEP,
                max_nfev=evaluations or max(self.budget * int(free.sum()), MIN_EVALUATIONS),
                **self.tolerances,
            )

        adapt = self.hold is None
        self.hold = self.hold or 1.0
        fit = solve(z_start[free])
        if adapt:
            # a fit that leaves more than the noise weighs the start's measurement against what it leaves (the residual's
            # scale estimated, as for the angles): else a model that does not fit moves the start by a hundred sigmas to
            # trade it for the gap, which is what the measurement is there to stop
            angles = fit.fun[: 2 * int(pick.sum())]
            left = float(np.sqrt(np.mean(angles**2))) / self.model.context.start_measurement.noise_deg
            if left > 2.0:
                self.hold = left
                fit = solve(np.clip(fit.x, z_low[free], z_high[free]))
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

    def refit(self, train: NDArray, x_all: NDArray, free: NDArray) -> NDArray:
        """The parameters refitted on the samples ``train`` alone (a contiguous half: the start-absorbing test). A
        measurement-side fit starts from the whole record's fit ``x_all``; a re-simulating one never does (the record's
        other half would steer it wherever the train half is flat, and the start would seem to predict what it only
        fits): it starts from the fit's own starting values (the start as the comparison left it, an effect at doing
        nothing), and from an effect's other starts (:attr:`Effect.other_starts`) where it is left where it started,
        the best on the train samples kept."""
        if not self.dynamics:
            return self.fit(train, x_all, evaluations=8 * (int(free.sum()) + 1), free=free)[0]
        low, high = self.model.bounds()
        x0 = np.clip(np.asarray(self.x0, float), low, high)

        def from_(x: NDArray) -> tuple[NDArray, float]:
            found, fit = self.fit(train, x, free=free)
            return found, float(fit.fun @ fit.fun)

        best = from_(x0)
        scale = self.model.scale()
        for effect in self.model.effects:
            at = self.model.slices[effect.name]
            if not effect.other_starts or np.any(np.abs(best[0][at] - x0[at]) > 1e-6 * scale[at]):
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


def _minima(effects: list[Effect], model: GapModel, fitter: _Fitter, usable: NDArray, free: NDArray[np.bool_], explore) -> list[tuple]:
    """The in-sample fit, and for an effect seen through its square near nothing its fits started either side too
    (those named in ``explore``): each (x, the solver's result)."""
    x_all, fit = fitter.fit(usable, free=free)
    minima = [(x_all, fit)]
    for effect in effects:
        for offset in effect.other_starts if effect.name in explore else ():
            x0 = x_all.copy()
            x0[model.slices[effect.name]] += np.asarray(offset) * np.asarray(effect.scale)
            minima.append(fitter.fit(usable, x0, free=free))
    return minima


def interleaved_folds(t: NDArray[np.float64], usable: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], ...]:
    """The withheld folds: the used samples' span cut into equal blocks of about :data:`BLOCK_S` (at least
    :data:`MIN_BLOCKS`), dealt in turn into at most :data:`MAX_FOLDS` folds; each (N,) bool, together the used samples.

    Parameters
    ----------
    t : ndarray (N,)
        BET, s.
    usable : ndarray (N,) of bool
        The samples every fit uses.
    """
    index = np.nonzero(usable)[0]
    first, last = t[index[0]], t[index[-1]]
    blocks = max(MIN_BLOCKS, int(math.ceil((last - first) / BLOCK_S - 1e-9)))
    block = np.minimum(((t - first) / max(last - first, 1e-12) * blocks).astype(int), blocks - 1)
    folds = min(blocks, MAX_FOLDS)
    return tuple(usable & (block % folds == k) for k in range(folds))


def contiguous_halves(usable: NDArray[np.bool_]) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """The used samples' two contiguous halves (the start-absorbing test's, :func:`start_absorbs_gap`)."""
    index = np.nonzero(usable)[0]
    middle = index[index.size // 2]
    at = np.arange(usable.size)
    return usable & (at < middle), usable & (at >= middle)


#: The fractions of each fold's Gauss-Newton step tried (its train residual decides; one batch of runs).
STEP_FRACTIONS = (1.0, 0.5, 0.25, 0.1)


def _withheld_predictions(
    fitter: _Fitter, folds: tuple[NDArray, ...], usable: NDArray, x_all: NDArray, jacobian: NDArray, residual: NDArray
) -> list[NDArray]:
    """Each withheld fold predicted from the fit refitted without it: a Gauss-Newton step from the whole record's fit
    ``x_all`` over the other folds' rows (``jacobian``, d residual / d parameter, and ``residual`` at ``x_all``; the
    trajectory's and the start's rows stay in every fold's fit), of which the fraction (:data:`STEP_FRACTIONS`) with
    the least residual on those rows is taken (a parameter seen through its square can send a full step far), its
    prediction flown exactly (the fractions as one batch of runs). Removing a seventh of the record moves a converged
    fit by little, where one step is the refit to second order; a direction the train rows do not pin is left where it
    was. Returns pitch and yaw (deg, NaN outside the folds)."""
    model = fitter.model
    index = np.nonzero(usable)[0]
    extra = residual.size - 2 * index.size
    sample = np.concatenate([index, index, np.full(extra, -1)])
    scale = model.scale()
    low, high = model.bounds()
    scaled = jacobian * scale
    trials = []
    for test in folds:
        train = (sample < 0) | ~test[np.maximum(sample, 0)]
        # the normal equations in the parameters' typical sizes, solved over the directions the train rows pin
        normal, gradient = scaled[train].T @ scaled[train], scaled[train].T @ residual[train]
        values, vectors = np.linalg.eigh(normal)
        kept = values > 1e-10 * max(float(values[-1]), 1e-300)
        step = -vectors[:, kept] @ ((vectors[:, kept].T @ gradient) / values[kept])
        trials.append([np.clip(x_all + fraction * scale * step, low, high) for fraction in STEP_FRACTIONS])
    model.prefetch([x for fold in trials for x in fold])
    heldout = [np.full(usable.size, np.nan), np.full(usable.size, np.nan)]
    for test, candidates in zip(folds, trials):
        pick = usable & ~test
        costs = [float(np.sum(fitter.residual(x, pick) ** 2)) for x in candidates]
        x = candidates[int(np.argmin(costs))]
        try:
            p, y = model.predict(x)
        except DrogueError:  # the step's run diverges: this fold is not predicted (an infinite withheld error)
            p = y = np.full(usable.size, np.inf)
        heldout[0][test], heldout[1][test] = p[test], y[test]
    return heldout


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
    inherited: dict[str, str] | None = None,
) -> EffectFit:
    """Fit a set of effects (every parameter free, from ``starts`` where given) on the ``usable`` samples, and predict
    each withheld fold from the fit without it (:func:`_withheld_predictions`); the ``before`` figures are the
    reference's, as given. ``inherited``: an effect started from a smaller set's fit, with what that fit found of its
    parameters' other minima (per parameter, why it is not identifiable; empty where it found none): its other starts
    (:attr:`Effect.other_starts`) are not tried again, and what they found stands."""
    inherited = inherited or {}
    model = GapModel(context, effects)
    measured = np.stack([context.pitch_deg, context.yaw_deg])
    fitter = _Fitter(model, measured, starts)
    free = np.ones(model.size, dtype=bool)
    explore = {e.name for e in effects if not any(k in inherited for k in (e.name, *e.params))}
    minima = _minima(effects, model, fitter, usable, free, explore)
    x_all, fit = min(minima, key=lambda m: float(m[1].fun @ m[1].fun) if m[1] is not None else 0.0)
    predicted = model.predict(x_all)
    base = GapModel(context, []).predict(np.empty(0))
    if fit is not None and fitter.dynamics:
        fit.jac = fitter.secant_jacobian(x_all, usable, free)
    withheld = np.logical_or.reduce(folds)
    heldout = predicted if fit is None else _withheld_predictions(fitter, folds, usable, x_all, np.asarray(fit.jac, float), fit.fun)
    rms_after = _axis_rms(measured, predicted, usable)
    heldout_after = _axis_rms(measured, (heldout[0], heldout[1]), withheld)
    rms_before = _axis_rms(measured, base, usable)
    heldout_before = _axis_rms(measured, base, withheld)
    pitch_error, yaw_error = (measured[0] - predicted[0])[usable], (measured[1] - predicted[1])[usable]
    e = np.concatenate([pitch_error, yaw_error])
    n_eff = ar1_effective_samples(pitch_error) + ar1_effective_samples(yaw_error)  # the residual's own correlation, per axis
    independent = integrated_effective_samples(pitch_error) + integrated_effective_samples(yaw_error)
    rss = float(np.sum(e * e))
    rss0 = e.size * float(np.mean([v * v for v in rms_before.values()]))
    aic, bic = _information(rss, rss0, e.size, n_eff, model.size)
    names = [p for eff in effects for p in eff.params]
    sigmas, start_correlation = _sigmas(model, fit, free)
    unidentified = _unidentified(names, x_all, fit, minima, sigmas, start_correlation, model.start(), n_eff)
    unidentified |= {k: why for k, why in inherited.items() if k in names and k not in unidentified}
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
        heldout_error_deg=np.where(withheld, measured - np.stack(heldout), np.nan),
        rss=rss,
        effective_samples=float(independent),
    )


def withheld_halves_deg(fit: EffectFit, context: GapContext, usable: NDArray, starts: dict[str, NDArray]) -> float:
    """A fit's set refitted on each contiguous half of the record (:meth:`_Fitter.refit`) and judged on the other: the
    withheld RMS over both axes, deg (the start-absorbing test's, :func:`start_absorbs_gap`)."""
    model = GapModel(context, [effect_named(n) for n in fit.effects])
    measured = np.stack([context.pitch_deg, context.yaw_deg])
    fitter = _Fitter(model, measured, starts)
    free = np.ones(model.size, dtype=bool)
    halves = contiguous_halves(usable)
    heldout = [np.full(usable.size, np.nan), np.full(usable.size, np.nan)]
    for test, train in (halves, halves[::-1]):
        try:
            p, y = model.predict(fitter.refit(train, np.asarray(fit.x), free))
        except DrogueError:
            return float("inf")
        heldout[0][test], heldout[1][test] = p[test], y[test]
    return total_rms_deg(_axis_rms(measured, (heldout[0], heldout[1]), usable))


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
    start = next((model.slices[n] for n in START_NAMES if n in model.slices), None)
    columns = [k for k, i in enumerate(index) if start is not None and start.start <= i < start.stop]
    for k, i in enumerate(index):
        if columns and k not in columns:
            with_start[i] = float(np.max(np.abs(correlation[k, columns])))
    return sigmas, with_start


def _blas_limited():
    """Every BLAS numpy and scipy load (each wheel carries its own) held to one thread; what restores them (a pool's
    worker, whose initializer this is, keeps the limit for its life)."""
    import scipy.linalg  # noqa: F401  (loads scipy's BLAS, for the limit to reach it)
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


class Evaluator:
    """Runs :func:`evaluate` on a list of argument tuples: the dynamics ones in ``jobs`` processes, the rest here.

    BLAS runs one thread in every process while it is open: a fit's linear algebra is on matrices of a few thousand
    rows by a dozen columns, where a second thread only spins, and beside the other processes it took half the
    cores (the bundled sample's diagnosis took three times as long)."""

    def __init__(self, jobs: int, progress: Callable[[int, int], None] | None = None):
        self.jobs = jobs
        self.pool = None
        self.failed: list[dict] = []
        self._blas = None
        self.progress = progress  # (sets fitted, sets to fit) as each fit ends (from the pool's thread too)
        self.done, self.total = 0, 0
        self._lock = threading.Lock()

    def expect(self, total: int) -> None:
        """How many fits the search will ask for in all (for the progress)."""
        self.total = total
        if self.progress is not None:
            self.progress(self.done, self.total)

    def _fitted(self) -> None:
        with self._lock:
            self.done += 1
            if self.progress is not None:
                self.progress(self.done, max(self.total, self.done))

    def __enter__(self):
        self._blas = _blas_limited()
        return self

    def __exit__(self, *exc) -> None:
        if self.pool is not None:
            self.pool.shutdown()
        if self._blas is not None:
            self._blas.restore_original_limits()

    def __call__(self, calls: list[tuple]) -> list[EffectFit]:
        heavy = [k for k, call in enumerate(calls) if any(e.side == "dynamics" for e in call[0])]
        out: list[EffectFit | None] = [None] * len(calls)
        if self.jobs > 1 and len(heavy) > 1:
            if self.pool is None:
                self.pool = cf.ProcessPoolExecutor(self.jobs, mp_context=mp.get_context("spawn"), initializer=_blas_limited)
            futures = {k: self.pool.submit(_evaluate_or_reason, *calls[k]) for k in heavy}
            for future in futures.values():
                future.add_done_callback(lambda _: self._fitted())
            for k, call in enumerate(calls):
                if k not in futures:
                    out[k] = _evaluate_or_reason(*call)
                    self._fitted()
            for k, future in futures.items():
                out[k] = future.result()
        else:
            out = []
            for call in calls:
                out.append(_evaluate_or_reason(*call))
                self._fitted()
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
    """Best on withheld data first; sets that cannot be told apart (their fits agree to 1e-4) in the library's order."""
    order = list(EFFECTS)

    def key(f: EffectFit) -> tuple:
        return round(math.log(max(f.heldout_total_deg, 1e-12)), 4), [order.index(n) for n in f.effects if n in order], f.bic_delta

    return sorted(fits, key=key)


def effect_named(name: str) -> Effect:
    return REMATCH if name == REMATCH.name else EFFECTS[name]


def named(effects: tuple[str, ...]) -> list[str]:
    """A set's effects as the verdict names them: the start re-matched with a dynamics change is not one."""
    return [n for n in effects if n != REMATCH.name]


def canonical(names, start_matched: bool = False) -> frozenset[str]:
    """A set of candidates as it is fitted and compared: where the scenario's start was matched on the record
    (``start_matched``), every set with a dynamics effect re-matches it (:data:`~drogue.diagnose.effects.REMATCH`, in
    place of ``initial_state``)."""
    names = frozenset(names) - {REMATCH.name}
    if start_matched and any(EFFECTS[n].side == "dynamics" and n != START.name for n in names):
        return (names - {START.name}) | {REMATCH.name}
    return names


def _removed(before: float, after: float) -> float:
    """What a fit takes away from a gap, in quadrature: sqrt(before^2 - after^2), deg (0 if it grows)."""
    return math.sqrt(max(before * before - after * after, 0.0))


def total_rms_deg(rms: dict[str, float]) -> float:
    """Per-axis RMS figures (deg) as one: their quadratic mean."""
    return float(math.sqrt(np.mean([v * v for v in rms.values()])))


def resolution_deg(fits: list[EffectFit]) -> float:
    """What the record resolves of a mean over it, deg: the in-sample residual of the fit closest to the noise (the
    smallest residual) over the square root of its effective sample count (from its integrated autocorrelation
    time). A record whose every fit leaves a
    correlated residual, or whose reference scatters between sparse samples, resolves less."""
    best = min((f for f in fits if f.effects and np.isfinite(f.rss)), key=lambda f: f.rss, default=None)
    if best is None:
        return float("inf")
    return total_rms_deg(best.rms_after_deg) / math.sqrt(max(best.effective_samples, 1.0))


def paired_difference(better: EffectFit, worse: EffectFit, resolution: float) -> tuple[float, float]:
    """How much smaller ``better``'s withheld squared error is than ``worse``'s (the mean over samples and axes of the
    differences, deg^2), and that mean's sigma if the two predicted alike up to the noise: the difference of squares is
    (their predictions' difference) x (twice the error), so its noise is 2 x RMS(difference) x ``resolution``
    (:func:`resolution_deg`)."""
    a, b = better.heldout_error_deg, worse.heldout_error_deg
    if a is None or b is None:
        return 0.0, float("inf")
    both = np.all(np.isfinite(a), axis=0) & np.all(np.isfinite(b), axis=0)
    if both.sum() < 4:
        return 0.0, float("inf")
    a, b = a[:, both], b[:, both]
    mean = float(np.mean(b * b - a * a))
    return mean, 2.0 * float(np.sqrt(np.mean((b - a) ** 2))) * resolution


def told_apart(better: EffectFit, worse: EffectFit, resolution: float) -> bool:
    """Whether the record tells ``better`` from ``worse``: the withheld squared error smaller by DIFFERENCE_SIGMAS
    sigmas of the paired difference (:func:`paired_difference`)."""
    mean, sigma = paired_difference(better, worse, resolution)
    return mean > DIFFERENCE_SIGMAS * sigma


def beats(larger: EffectFit, smaller: EffectFit, noise_deg: float, resolution: float) -> bool:
    """Whether a set earns what it adds to a smaller one (or to the reference alone): it shrinks the withheld error by
    MIN_HELDOUT_GAIN, removes (in quadrature) at least NOISE_FLOOR_FACTOR times the measurement's noise from it and
    from the in-sample residual alike (a withheld gain the whole record's fit does not show is the smaller set's
    refits falling short, not the effect), and is told apart from it (:func:`told_apart`)."""
    before, after = smaller.heldout_total_deg, larger.heldout_total_deg
    floor = NOISE_FLOOR_FACTOR * noise_deg
    return (
        after < (1 - MIN_HELDOUT_GAIN) * before
        and _removed(before, after) >= floor
        and _removed(total_rms_deg(smaller.rms_after_deg), total_rms_deg(larger.rms_after_deg)) >= floor
        and told_apart(larger, smaller, resolution)
    )


def start_absorbs_gap(fit: EffectFit, halves_deg: float, gap_deg: float) -> bool:
    """A fit with the start refitted that predicts the record's contiguous halves (each from a fit to the other,
    ``halves_deg``, :func:`withheld_halves_deg`) ABSORBING_FACTOR times worse than it fits the whole, and removes less
    than ABSORBING_REMOVED of the gap ``gap_deg`` (the reference's, on the used samples): the start absorbing the gap,
    not a cause."""
    return (
        bool(START_NAMES & set(fit.effects))
        and halves_deg > ABSORBING_FACTOR * max(total_rms_deg(fit.rms_after_deg), 1e-12)
        and halves_deg > (1 - ABSORBING_REMOVED) * gap_deg
    )

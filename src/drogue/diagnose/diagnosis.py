"""The diagnose stage: where the gap between a measurement and its reference lies, which effect causes it,
how far it shrinks once that effect is added, each judged on data withheld from the fit.

Given a measured series (a tracked run) and a reference (a simulation, a published table,
another measurement) on the same time base, :func:`diagnose`

* says where the gap lies: per axis (from :func:`~drogue.compare.alignment.compare`), in
  time (the windows where the aligned residual concentrates beyond its global level) and
  against covariates (the drogue's distance from the principal point in the image, the
  angle's size, the angular rate, the oscillation's amplitude);
* fits every candidate effect of :mod:`drogue.diagnose.effects` that the inputs allow, and
  every set of up to three of them jointly, by least squares, with uncertainties corrected
  for correlated residuals, the start of every re-simulation held to what the film's first
  frames show; scores each on withheld data (interleaved blocks of the record, each
  predicted from a fit to the others) and by information criteria computed on the effective
  sample count (:mod:`drogue.diagnose.selection`);
* selects the set that beats every smaller subset of it on withheld data (by
  :data:`~drogue.diagnose.selection.MIN_HELDOUT_GAIN`, the noise floor, and beyond what the
  record's resolution can make) and that the record cannot tell from the best: the fewest
  effects first, the others listed as alternatives with what would tell them apart
  (:mod:`drogue.diagnose.sets`, :mod:`drogue.diagnose.alternatives`); a gap within the
  measurement's noise is no gap, and on a record with no effect in it nothing is selected;
* says which side the gap is on (the measurement or the dynamics), with the evidence, and
  gives a verdict a test engineer can act on: each effect's parameters, their sigmas, what to
  do (:mod:`drogue.diagnose.verdict`).

No I/O here; :func:`write_diagnosis` stores a result as MCAP.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from drogue.angles import AngleSeries, CanopySeries
from drogue.compare.alignment import AXES, DEFAULT_MAX_LAG_S, Comparison, Interpolant, compare
from drogue.compare.canopies import QuantityComparison, canopy_report, compare_canopies
from drogue.diagnose.alternatives import Alternative, alternatives_of
from drogue.diagnose.effects import EFFECTS, TRAJECTORY_SIGMA_M_S, Effect, GapContext, GapModel, measure_start
from drogue.diagnose.gap import Covariate, Window, residual_covariates, residual_windows
from drogue.diagnose.selection import (
    NOISE_FLOOR_FACTOR,
    EffectFit,
    Evaluator,
    effect_named,
    evaluate,
    interleaved_folds,
    named,
    ranked,
    removed_fraction,
)
from drogue.diagnose.sets import search_sets
from drogue.diagnose.verdict import effect_text, side_and_evidence, verdict_text
from drogue.errors import DrogueError, StageOrderError
from drogue.runfile import ANGLES_SCHEMA, RunWriter, angles_schema, jsonable
from drogue.scenario import Scenario
from drogue.signal import MIN_NOISE_DEG, measurement_noise_deg
from drogue.simulate import canopy_series, simulate
from drogue.simulate.match import match_start, pinned_to_trajectory
from drogue.timebase import format_clock
from drogue.trajectory import Trajectory

#: The time-offset effect is searched within +-this, s, and the samples the reference does not cover this far
#: either side are left out of every fit (so that every trial lag sees the same samples).
LAG_REACH_S = 0.2

#: Fewest samples an effect is fitted on (per withheld half: half of them).
MIN_FIT_SAMPLES = 8

# --- results ----------------------------------------------------------------------------------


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
    canopy: dict[str, dict[str, QuantityComparison]] = field(default_factory=dict)  # the canopies compared, where both sides have them
    left_out: list[str] = field(default_factory=list)  # the measured samples no fit uses, each stretch with why (one line each)
    alternatives: list[Alternative] = field(default_factory=list)  # the selected set first, then those the record cannot tell from it
    unseen: list[dict] = field(default_factory=list)  # causes the record cannot show, each with why and what would
    sets_fitted: int = 0

    def as_dict(self) -> dict:
        c = self.comparison.as_dict()
        axes = {
            axis: {
                "rms_deg": a["rms_before_deg"],
                "bias_deg": a["bias_deg"],
                "bias_sigma_deg": a["bias_sigma_deg"],
                "lag_s": a["lag_s"],
                "lag_sigma_s": a["lag_sigma_s"],
                "amplitude_ratio": a["amplitude_ratio"],
                "rms_after_alignment_deg": a["rms_after_deg"],
                "period_difference_s": _difference(c, axis, "period_s"),
                "damping_difference": _difference(c, axis, "damping_ratio"),
            }
            for axis, a in c["axes"].items()
        }
        return {
            "measured": c["measured"],
            "reference": c["reference"],
            "overlap": c["overlap"],
            "samples": self.samples,
            "axes": axes,
            "windows": [w.__dict__ for w in self.windows],
            "covariates": [cv.__dict__ for cv in self.covariates],
            "effects": [e.as_dict() for e in self.effects],
            "not_tried": self.not_tried,
            "selected": [
                s.as_dict()
                | {
                    "removed_fraction": removed_fraction(self.effects_baseline(s, "rms_before_deg"), s.rms_after_deg),
                    "heldout_removed_fraction": removed_fraction(self.effects_baseline(s, "heldout_rms_before_deg"), s.heldout_rms_after_deg),
                }
                for s in self.selected
            ],
            "alternatives": [a.as_dict() for a in self.alternatives],
            "unseen": self.unseen,
            "sets_fitted": self.sets_fitted,
            "start_measurement": self.context.start_measurement.as_dict() if self.context is not None and self.context.start_measurement else None,
            "side": self.side,
            "evidence": self.evidence,
            "verdict": self.verdict,
            "actions": self.actions(),
            "noise_deg": self.noise_deg,
            "left_out": self.left_out,
            "warnings": self.warnings,
            **canopy_report(self.canopy),
        }

    def actions(self) -> list[dict]:
        """Per selected effect (the whole set's joint fit): its parameters with their sigmas, which of them the record
        pins (and why not the others), and what to do (:func:`action`; with identifiable values only); then the fits
        set aside as the start absorbing the gap."""
        if not self.selected:
            out = []
        else:
            last = self.selected[-1]
            scenario, camera = (self.context.scenario, self.context.camera) if self.context is not None else (None, None)
            out = [
                {
                    "effect": name,
                    "params": {k: last.params[k] for k in EFFECTS[name].params},
                    "param_sigmas": {k: last.param_sigmas[k] for k in EFFECTS[name].params},
                    "unidentified": {k: last.unidentified[k] for k in EFFECTS[name].params if k in last.unidentified},
                    "action": effect_text(name, last, scenario, camera),
                }
                for name in named(last.effects)
            ]
        for a in self.absorbing:
            out.append(
                {
                    "effect": " + ".join(named(a.effects)),
                    "params": {k: a.params[k] for k in a.params if not k.startswith("start_")},
                    "param_sigmas": {},
                    "unidentified": {},
                    "action": "set aside: the start absorbing the gap, not a cause",
                }
            )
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
        table = {
            "bet_s": t,
            "pitch_measured_deg": context.pitch_deg,
            "yaw_measured_deg": context.yaw_deg,
            "pitch_reference_deg": base_p,
            "yaw_reference_deg": base_y,
        }
        for axis, m, b in (("pitch", context.pitch_deg, base_p), ("yaw", context.yaw_deg, base_y)):
            a = self.comparison.axes[axis]
            aligned = Interpolant(self.comparison.reference.bet_s, self.comparison.reference.axis(axis))(t - a.lag_s) + a.bias_deg
            table[f"{axis}_residual_deg"] = m - b
            table[f"{axis}_residual_aligned_deg"] = m - aligned
        if self.selected and model is not None:
            p, y = model.predict(np.asarray(self.selected[-1].x))
            table |= {
                "pitch_corrected_reference_deg": p,
                "yaw_corrected_reference_deg": y,
                "pitch_residual_corrected_deg": context.pitch_deg - p,
                "yaw_residual_corrected_deg": context.yaw_deg - y,
            }
        return pd.DataFrame(table)


def _difference(c: dict, axis: str, key: str) -> float | None:
    m, r = c["series"]["measured"][axis][key], c["series"]["reference"][axis][key]
    return None if m is None or r is None or not (np.isfinite(m) and np.isfinite(r)) else float(m - r)


# --- the whole diagnosis -------------------------------------------------------------------------


def diagnose(
    measured: AngleSeries,
    reference: AngleSeries,
    camera=None,
    vehicle=None,
    scenario=None,
    model: str = "legacy",
    candidates: list[str] | None = None,
    max_lag_s: float = DEFAULT_MAX_LAG_S,
    jobs: int = 1,
    trajectory: Trajectory | None = None,
    measured_canopy: CanopySeries | None = None,
    reference_canopy: CanopySeries | None = None,
    start_matched: bool = False,
    progress: Callable[[int, int], None] | None = None,
) -> Diagnosis:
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
        Processes the dynamics candidates are fitted in (each re-simulates a few hundred times; the others stay here).
    trajectory : Trajectory, optional
        A best-estimated trajectory: ``scenario`` should start from it (:func:`~drogue.simulate.match.pinned_to_trajectory`),
        and its ground velocity over the record is fitted beside the angles by every re-simulation (weighed as
        :data:`~drogue.diagnose.effects.TRAJECTORY_SIGMA_M_S` against the angles' noise), which pins a wind.
    measured_canopy, reference_canopy : CanopySeries, optional
        The canopies' own state on both sides (``track --canopy``, a simulated run's), compared beside the angles
        (:func:`~drogue.compare.canopies.compare_canopies`; what the riser's length shows: ``canopy_findings``).
    start_matched : bool
        Whether ``scenario``'s start was matched on ``measured`` itself (:func:`diagnose_against_scenario`): every
        dynamics set then re-matches it; else the scenario's start stands unless ``initial_state`` is selected.
    progress : callable, optional
        ``progress(sets fitted, sets to fit)`` as the search goes.

    Returns
    -------
    Diagnosis

    Raises
    ------
    DrogueError
        The series do not overlap (naming both ranges), too few samples to diagnose.
    """
    _require_series(measured=measured, reference=reference)
    comparison = compare(measured, reference, max_lag_s=max_lag_s)
    warnings = list(comparison.warnings)
    setup = _setup(measured, reference, camera, vehicle, scenario, model, trajectory, warnings, start_matched)
    context, usable, noise = setup.context, setup.usable, setup.noise_deg
    search = _search_effects(comparison, setup, candidates, jobs, progress)
    residual = _aligned_residual(comparison, reference, context, usable)
    covariates = residual_covariates(context, residual, NOISE_FLOOR_FACTOR * noise)
    canopy = compare_canopies(measured_canopy, reference_canopy) if measured_canopy is not None and reference_canopy is not None else {}
    return _diagnosis(comparison, setup, search, residual, covariates, warnings, canopy, scenario)


def _diagnosis(comparison: Comparison, setup: _Setup, search: _Search, residual, covariates, warnings, canopy, scenario) -> Diagnosis:
    """The :class:`Diagnosis` of what :func:`diagnose` found: the side, the evidence and the verdict from it."""
    context, usable, noise = setup.context, setup.usable, setup.noise_deg
    gap = max(comparison.axes[axis].rms_before_deg for axis in AXES)
    side, evidence = side_and_evidence(search.selected, covariates, noise, gap)
    return Diagnosis(
        comparison=comparison,
        samples=int(usable.sum()),
        windows=residual_windows(context.bet_s, residual),
        covariates=covariates,
        effects=search.singles,
        not_tried=search.not_tried,
        selected=search.selected,
        side=side,
        evidence=evidence,
        verdict=verdict_text(comparison, search.singles, search.selected, search.absorbing, side, noise, context, search.alternatives),
        warnings=warnings,
        noise_deg=noise,
        model=search.model,
        context=context,
        absorbing=search.absorbing,
        canopy=canopy,
        left_out=left_out_text(context.bet_s, usable, scenario),
        alternatives=search.alternatives,
        sets_fitted=search.sets_fitted,
    )


def _require_series(**series: AngleSeries) -> None:
    """Each an :class:`AngleSeries`, or a :class:`StageOrderError` naming it."""
    for name, value in series.items():
        if not isinstance(value, AngleSeries):
            raise StageOrderError(
                f"diagnose: {name} must be an AngleSeries (read_angle_series, or .series() of a tracked or "
                f"simulated result), got {type(value).__name__}"
            )


@dataclass(frozen=True)
class _Setup:
    """What every fit of a diagnosis shares: the gap's context, which samples the fits use, the measurement's noise
    (deg) and the folds every fit is judged on, each predicted from a fit to the others (interleaved blocks,
    :func:`~drogue.diagnose.selection.interleaved_folds`)."""

    context: GapContext
    usable: NDArray[np.bool_]
    noise_deg: float
    folds: tuple[NDArray[np.bool_], ...]


def _setup(
    measured: AngleSeries, reference: AngleSeries, camera, vehicle, scenario, model: str, trajectory, warnings: list[str], start_matched: bool = False
) -> _Setup:
    """The diagnosis's :class:`_Setup` (what cannot be used said in ``warnings``)."""
    attach, trail = _vehicle_geometry(vehicle, reference, warnings)
    if trajectory is not None and scenario is None:
        warnings.append(f"{trajectory.source}: a trajectory pins the dynamics effects' start; without a scenario (--scenario) it is not used")
    t, pitch, yaw, usable = _record(measured, reference, scenario)
    noise = _noise_deg(t, pitch, yaw, reference, usable)
    if trajectory is not None and scenario is not None:
        trajectory.at(float(t[0]))  # it must cover the record's start (naming both, else)
    context = GapContext(
        bet_s=t,
        pitch_deg=pitch,
        yaw_deg=yaw,
        reference=reference,
        camera=camera,
        attach_points_m=attach,
        trailing_distance_m=trail,
        scenario=scenario,
        model=model,
        trajectory=trajectory if scenario is not None else None,
        velocity_weight_deg_per_m_s=noise / TRAJECTORY_SIGMA_M_S,
        start_measurement=measure_start(t, pitch, yaw, float(t[usable][0]), noise) if scenario is not None else None,
        start_matched=start_matched and scenario is not None,
    )
    return _Setup(context, usable, noise, interleaved_folds(t, usable))


@dataclass(frozen=True)
class _Search:
    """The candidates fitted: each alone (best on withheld data first), those not tried (with why), the selected set
    (as nested steps), the alternatives the record cannot tell from it, the fits set aside as the start absorbing the
    gap, the selected set's model and the sets searched."""

    singles: list[EffectFit]
    not_tried: list[dict]
    selected: list[EffectFit]
    alternatives: list[Alternative]
    absorbing: list[EffectFit]
    model: GapModel
    sets_fitted: int


def _search_effects(comparison: Comparison, setup: _Setup, candidates: list[str] | None, jobs: int, progress=None) -> _Search:
    """Every candidate set fitted (:func:`~drogue.diagnose.sets.search_sets`; nothing selected where the gap is within
    the noise floor)."""
    context, usable, folds, noise = setup.context, setup.usable, setup.folds, setup.noise_deg
    # where the comparison puts the lag and the bias, the effects that are a lag and a bias start
    lag = float(np.clip(np.mean([comparison.axes[a].lag_s for a in AXES]), -LAG_REACH_S, LAG_REACH_S))
    starts = {"time_offset": np.array([lag]), "angle_bias": np.array([comparison.axes["pitch"].bias_deg, comparison.axes["yaw"].bias_deg])}
    tried, not_tried = _candidates(candidates, context)
    reference = evaluate([], context, usable, folds, starts)
    gap = max(comparison.axes[axis].rms_before_deg for axis in AXES)
    with Evaluator(jobs, progress) as run:
        found = search_sets(tried, context, usable, folds, starts, run, noise, reference, select=gap > NOISE_FLOOR_FACTOR * noise)
    singles = ranked([f for key, f in found.fits.items() if key and len(named(tuple(key))) == 1])
    not_tried += [f for f in run.failed if f["name"] not in {e.name for e in singles}]
    selected = found.selected
    model = GapModel(context, [effect_named(n) for n in selected[-1].effects]) if selected else GapModel(context, [])
    alternatives = alternatives_of(found.alternatives, context, found.resolution_deg)
    return _Search(singles, not_tried, selected, alternatives, found.absorbing, model, len(found.fits) - 1)


def diagnose_against_scenario(
    measured: AngleSeries,
    scenario: Scenario,
    model: str = "legacy",
    camera=None,
    vehicle=None,
    trajectory: Trajectory | None = None,
    candidates: list[str] | None = None,
    jobs: int = 1,
    measured_canopy: CanopySeries | None = None,
    reference: AngleSeries | None = None,
    reference_canopy: CanopySeries | None = None,
    progress: Callable[[int, int], None] | None = None,
    keep_start: bool = False,
) -> Diagnosis:
    """Diagnose ``measured`` with ``scenario`` started where the measurement starts: the start matched to the
    measurement's first half second (:func:`drogue.simulate.match.match_start`), or with ``keep_start`` the
    scenario's own (one fitted to this record already: an identified scenario's), pinned to the ``trajectory`` where
    there is one; the reference is ``reference``, or else that scenario flown with ``model`` (its canopies
    too); every candidate is tried, the dynamics ones re-simulating it (:func:`diagnose`). What
    ``drogue diagnose --scenario`` does (``drogue run`` keeps the identified start).
    """
    matched = scenario if keep_start else match_start(scenario, measured, model)[0]
    if trajectory is not None:
        matched = pinned_to_trajectory(matched, trajectory)
    own_reference = reference is None
    if reference is None:
        flown = simulate(matched, model)
        reference, reference_canopy = flown.series(f"{scenario.name} {model} (matched)"), canopy_series(flown, matched, camera)
    diagnosis = diagnose(
        measured,
        reference,
        camera=camera,
        vehicle=vehicle,
        scenario=matched,
        model=model,
        candidates=candidates,
        jobs=jobs,
        trajectory=trajectory,
        measured_canopy=measured_canopy,
        reference_canopy=reference_canopy,
        start_matched=True,
        progress=progress,
    )
    if own_reference and trajectory is None and "time_offset" not in {n for s in diagnosis.selected for n in s.effects}:
        diagnosis.unseen.append(CLOCK_UNSEEN)
        diagnosis.verdict += f" A clock offset is unseen here: {CLOCK_UNSEEN['reason']}; {CLOCK_UNSEEN['would_show']} would show it."
    return diagnosis


#: What a record matched on its own start cannot show (:func:`diagnose_against_scenario` without a trajectory).
CLOCK_UNSEEN = {
    "name": "time_offset",
    "reason": (
        "the scenario's start is matched on the film itself, so a film clock off BET moves the matched start with it, and "
        "over a few seconds the flight's speed and altitude change too little for the drogues' motion to show the shift"
    ),
    "would_show": (
        "a best-estimated trajectory (--trajectory), or a sync pair against an independent clock (an event seen on the film and in the BET),"
    ),
}


def _vehicle_geometry(vehicle, reference: AngleSeries, warnings: list[str]) -> tuple[NDArray | None, NDArray | None]:
    """The reference's chutes' attach points (C, 3), m, and trailing distances (C,), m, from the vehicle (None without
    one, or when the reference's chutes are not the vehicle's: then a warning, and no camera effects)."""
    if vehicle is None:
        return None, None
    by_name = {c.name: c for c in vehicle.chutes}
    names = reference.chute_names or tuple(by_name)
    if not all(n in by_name for n in names):
        warnings.append(f"the reference's chutes {', '.join(names)} are not the vehicle's ({', '.join(by_name)}): no camera effects")
        return None, None
    return (np.array([by_name[n].attach_point_m for n in names], float), np.array([by_name[n].trailing_distance_m for n in names], float))


def _record(measured: AngleSeries, reference: AngleSeries, scenario) -> tuple[NDArray, NDArray, NDArray, NDArray[np.bool_]]:
    """The measured samples' BET (s), effective pitch and yaw (deg), where both are finite, and which of them every fit
    uses: those the reference covers LAG_REACH_S either side (so that every trial lag sees the same ones), after the
    scenario's start by as much.

    Raises
    ------
    DrogueError
        Fewer than 2 MIN_FIT_SAMPLES of them.
    """
    finite = np.isfinite(measured.effective_pitch_deg) & np.isfinite(measured.effective_yaw_deg)
    t = measured.bet_s[finite]
    ref = Interpolant(reference.bet_s, reference.effective_pitch_deg)
    usable = np.isfinite(ref(t)) & np.isfinite(ref(t - LAG_REACH_S)) & np.isfinite(ref(t + LAG_REACH_S))
    if scenario is not None:
        usable &= t >= scenario.bet_start_s + LAG_REACH_S
    if usable.sum() < 2 * MIN_FIT_SAMPLES:
        raise DrogueError(
            f"{measured.source or 'measured'}: only {int(usable.sum())} samples lie inside the reference "
            f"{reference.source or ''} with {LAG_REACH_S} s to spare either side; a diagnosis needs {2 * MIN_FIT_SAMPLES}"
        )
    return t, measured.effective_pitch_deg[finite], measured.effective_yaw_deg[finite], usable


def left_out_text(t: NDArray[np.float64], usable: NDArray[np.bool_], scenario) -> list[str]:
    """The measured samples no fit uses, as one line per stretch: where (BET) and why (:func:`_record`)."""
    lines = []
    index = np.nonzero(usable)[0]
    if index.size == 0:
        return lines
    for part, where in ((slice(0, index[0]), "first"), (slice(index[-1] + 1, t.size), "last")):
        dropped = t[part]
        if dropped.size == 0:
            continue
        starts_here = where == "first" and scenario is not None and dropped[-1] < scenario.bet_start_s + LAG_REACH_S
        why = f"within {LAG_REACH_S:g} s of the simulation's start" if starts_here else f"the reference does not reach {LAG_REACH_S:g} s beyond them"
        lines.append(
            f"the {where} {dropped.size} of {t.size} samples (BET {format_clock(dropped[0])}..{format_clock(dropped[-1])}) are in no fit: "
            f"{why}, and every trial clock offset up to +-{LAG_REACH_S:g} s must see the same samples"
        )
    inside = int((~usable[index[0] : index[-1] + 1]).sum())
    if inside:
        lines.append(f"{inside} samples inside the record are in no fit: the reference has no value {LAG_REACH_S:g} s either side of them")
    return lines


def _candidates(candidates: list[str] | None, context: GapContext) -> tuple[list[Effect], list[dict]]:
    """The effects tried (default: every one the inputs allow), and those that cannot be, each with why."""
    tried, not_tried = [], []
    for name in candidates or list(EFFECTS):
        if name not in EFFECTS:
            raise DrogueError(f"--effects: unknown effect {name!r} (choose from {', '.join(EFFECTS)})")
        reason = context.available(EFFECTS[name])
        if reason:
            not_tried.append({"name": name, "reason": reason})
        else:
            tried.append(EFFECTS[name])
    return tried, not_tried


def _aligned_residual(comparison: Comparison, reference: AngleSeries, context: GapContext, usable: NDArray) -> dict[str, NDArray]:
    """Where the gap lies: per axis, the measured minus the reference once the comparison's bias and lag are taken
    out, deg (NaN where not used)."""
    residual = {}
    for axis, values in (("pitch", context.pitch_deg), ("yaw", context.yaw_deg)):
        a = comparison.axes[axis]
        aligned = Interpolant(reference.bet_s, reference.axis(axis))(context.bet_s - a.lag_s) + a.bias_deg
        residual[axis] = np.where(usable, values - aligned, np.nan)
    return residual


def _noise_deg(t: NDArray, pitch: NDArray, yaw: NDArray, reference: AngleSeries, usable: NDArray) -> float:
    """The measurement's noise, deg: from the second differences (:func:`~drogue.signal.measurement_noise_deg`)
    of the measured minus the reference, not of the measured alone, so that the motion's own curvature (which a
    table every 0.1 s shows in its second differences) is taken out and only the gap's is left; the larger axis'."""
    if usable.sum() < 4:
        return MIN_NOISE_DEG
    out = []
    for measured, axis in ((pitch, reference.effective_pitch_deg), (yaw, reference.effective_yaw_deg)):
        gap = measured[usable] - Interpolant(reference.bet_s, axis)(t[usable])
        out.append(measurement_noise_deg(gap))
    return max(out)


# --- the stage's output edge ------------------------------------------------------------------------


def write_diagnosis(path, diagnosis: Diagnosis, provenance_record: dict) -> None:
    """Store a diagnosis as MCAP (atomically): ``/diagnose/residuals`` (per sample: measured, reference, the
    residual raw, aligned and after the selected effects), ``/diagnose/corrected_reference``
    (``drogue.DrogueAngles``: the reference with the selected effects, for Foxglove's plots),
    ``/diagnose/correction/<k>_<effect>`` (each selected step's correction to the reference and the corrected
    angles), metadata ``diagnosis`` and the attachment ``diagnosis.json`` (``drogue diagnose --json``)."""

    table = diagnosis.residuals()
    result = diagnosis.as_dict()
    with RunWriter(path, provenance_record) as run:
        run.add_topic(
            "/diagnose/residuals",
            "drogue.DiagnosisSample",
            {"title": "drogue.DiagnosisSample", "type": "object", "properties": {k: {"type": "number"} for k in table.columns}},
        )
        run.write_frame("/diagnose/residuals", table)
        if "pitch_corrected_reference_deg" in table.columns:
            run.add_topic("/diagnose/corrected_reference", ANGLES_SCHEMA, angles_schema(0))
            run.write_frame(
                "/diagnose/corrected_reference",
                pd.DataFrame({"bet_s": table.bet_s, "pitch_deg": table.pitch_corrected_reference_deg, "yaw_deg": table.yaw_corrected_reference_deg}),
            )
        # each selected step's correction: what the effects chosen so far add to the reference, as a series
        context = diagnosis.context
        for k, step in enumerate(diagnosis.selected, start=1):
            topic = f"/diagnose/correction/{k}_{step.name}"
            pitch, yaw = GapModel(context, [effect_named(n) for n in step.effects]).predict(np.asarray(step.x))
            run.add_topic(
                topic,
                "drogue.DiagnosisCorrection",
                {
                    "title": "drogue.DiagnosisCorrection",
                    "type": "object",
                    "properties": {k: {"type": "number"} for k in ("bet_s", "pitch_correction_deg", "yaw_correction_deg", "pitch_deg", "yaw_deg")},
                },
            )
            run.write_frame(
                topic,
                pd.DataFrame(
                    {
                        "bet_s": table.bet_s,
                        "pitch_correction_deg": pitch - table.pitch_reference_deg,
                        "yaw_correction_deg": yaw - table.yaw_reference_deg,
                        "pitch_deg": pitch,
                        "yaw_deg": yaw,
                    }
                ),
            )
        run.add_metadata("diagnosis", {k: v for k, v in result.items() if k in ("verdict", "side", "selected", "axes", "windows")})
        run.attach("diagnosis.json", json.dumps(jsonable(result), indent=2, allow_nan=False).encode(), "application/json")

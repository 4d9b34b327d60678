"""The diagnosis proven blind: cases with hidden effects of realistic size, diagnosed without their label.

``drogue diagnose --benchmark`` (:func:`run_benchmark`) draws cases from a seed: a PA-1
legacy flight from a random start (its two canopies spread +-6 deg in yaw, as a
cluster's are), with one hidden effect, two, or none, plus measurement noise like the
tracker's (first-order autoregressive, 0.01 deg, correlation 0.9 from frame to frame,
on each axis). The measurement-side effects are applied by the forward model of
:mod:`drogue.analysis.effects`, the dynamics effects by flying the changed scenario;
the film cases go the whole way instead: the flight is rendered by ``drogue synth`` with
its own reality perturbations (a camera mounting error, a lens error, a clock offset)
and measured by ``track``, so neither the effect nor the noise comes from the
diagnosis's own code. The diagnosis sees the measured series, the nominal flight as the
reference, the nominal calibration and, for the dynamics cases, the scenario to
re-simulate (started where the measurement starts, as ``drogue diagnose --scenario``
does).

The score: the first choice on single-effect cases, a confusion matrix, parameter recovery,
the false-selection rate on effect-free cases, the shrink of the withheld gap, and the
time per diagnosis.
"""

from __future__ import annotations

import math
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from drogue.analysis.effects import EFFECTS, GapContext, GapModel, changed_scenario

#: Hidden effects' sizes: per parameter, the magnitude range drawn (a random sign unless the range is absolute).
SIZES = {
    "angle_bias": [(0.2, 1.5), (0.2, 1.5)],
    "time_offset": [(0.01, 0.08)],
    "camera_misalignment": [(0.1, 0.6), (0.1, 0.6), (0.1, 0.6)],
    "lens_distortion": [(0.002, 0.008)],
    "chute_averaging": [(0.1, 0.3)],  # away from 0.5
    "drogue_force": [(0.08, 0.25)],  # away from 1
    "wind": [(2.0, 6.0), (2.0, 6.0)],
    "amplitude_dependent_cmq": [(0.02, 0.06), (0.03, 0.1)],
    "legacy_alignment": [(0.3, 0.8)],  # absolute
}

#: Which hidden effects a film can carry (drogue synth's reality perturbations).
FILM_EFFECTS = ("camera_misalignment", "lens_distortion", "time_offset")

NOISE_DEG, NOISE_CORRELATION = 0.01, 0.9
SPLAY_DEG = 6.0
#: The flights start before the film's first exposure (13:00:26.245, the paper's "drogues in view") by more than
#: a hidden clock offset's reach (0.08 s) and an exposure, so that they cover every frame the film needs
FLIGHT_START_BET = "13:00:26.100"


@dataclass
class Case:
    """One benchmark case: what was hidden, how it was made, and what the diagnosis said."""

    index: int
    hidden: dict[str, list[float]]
    film: bool
    model: str
    selected: list[str] = field(default_factory=list)
    params: dict[str, float] = field(default_factory=dict)
    first: str = "none"
    shrink: float = float("nan")
    seconds: float = float("nan")
    error: str = ""

    def as_dict(self) -> dict:
        return self.__dict__.copy()


def _draw_effect(rng: np.random.Generator, name: str) -> list[float]:
    effect = EFFECTS[name]
    values = []
    for (low, high), start in zip(SIZES[name], effect.start):
        size = rng.uniform(low, high)
        values.append(size if name == "legacy_alignment" else start + size * rng.choice([-1.0, 1.0]))
    return values


def draw_cases(n: int, seed: int, film_cases: int = 0) -> list[Case]:
    """``n`` cases: about 70 % one hidden effect (cycling through the library), 15 % two, 15 % none; the first
    ``film_cases`` single-effect cases of a film-borne effect (and one effect-free case) go through a film."""
    rng = np.random.default_rng(seed)
    names = list(EFFECTS)
    cases = []
    films_left = film_cases
    for k in range(n):
        kind = k % 7
        if kind == 5:
            hidden = {}
        elif kind == 6:
            pair = list(rng.choice([m for m in names if m != "legacy_alignment"], size=2, replace=False))
            hidden = {m: _draw_effect(rng, m) for m in pair}
        else:
            name = names[(k - k // 7 * 2) % len(names)]
            hidden = {name: _draw_effect(rng, name)}
        film = films_left > 0 and (not hidden or (len(hidden) == 1 and next(iter(hidden)) in FILM_EFFECTS))
        films_left -= int(film)
        model = "two_body" if "legacy_alignment" in hidden else "legacy"
        cases.append(Case(index=k, hidden=hidden, film=film, model=model))
    return cases


def _ar1(rng: np.random.Generator, n: int) -> np.ndarray:
    e = np.empty(n)
    e[0] = rng.normal(0, NOISE_DEG)
    scale = NOISE_DEG * math.sqrt(1 - NOISE_CORRELATION**2)
    for i in range(1, n):
        e[i] = NOISE_CORRELATION * e[i - 1] + rng.normal(0, scale)
    return e


def _splayed(series, vehicle):
    """The flight's per-chute angles spread +-SPLAY_DEG in yaw (the chute attached further along +y_B to +yaw)."""
    from drogue.angles import AngleSeries

    side = np.sign([c.attach_point_m[1] for c in vehicle.chutes])[:, None]
    return AngleSeries(series.bet_s, series.pitch_deg, series.yaw_deg + SPLAY_DEG * side, series.chute_names, "nominal flight",
                       kind="simulated")  # fmt: skip


def run_case(case: Case, seed: int, frames: int = 400) -> Case:
    """Make one case's measurement, diagnose it blind, and record the answer (in place; returned)."""
    from drogue.analysis.diagnose import diagnose
    from drogue.angles import AngleSeries
    from drogue.calibration import load_camera
    from drogue.errors import DrogueError
    from drogue.scenario import load_scenario
    from drogue.simulate import simulate
    from drogue.simulate.match import match_start
    from drogue.vehicle import load_vehicle

    rng = np.random.default_rng([seed, case.index])
    camera, vehicle = load_camera(), load_vehicle()
    # a random start; a film's is held near one whose spread canopies stay in the frame (the tracker would lose them)
    pitch, yaw, q, r = ((rng.uniform(39, 41), rng.uniform(3, 5), rng.uniform(13, 17), rng.uniform(90, 100)) if case.film else
                        (rng.uniform(36, 44), rng.uniform(-5, 5), rng.uniform(-20, 20), rng.uniform(60, 110)))  # fmt: skip
    start = [f"initial.bet={FLIGHT_START_BET}", "integration.duration_s=3.7", f"initial.drogue_pitch_deg={pitch}",
             f"initial.drogue_yaw_deg={yaw}", f"initial.body_rates_deg_s=[0, {q}, {r}]"]
    scenario = load_scenario("pa1", start)
    dynamics = {n: np.array(v) for n, v in case.hidden.items() if EFFECTS[n].side == "dynamics"}
    nominal = _splayed(simulate(scenario, case.model).series(), vehicle)
    flown = _splayed(simulate(changed_scenario(scenario, dynamics), case.model).series(), vehicle) if dynamics else nominal
    started = time.perf_counter()
    try:
        if case.film:
            measured = _through_film(case, flown, camera, vehicle, frames, seed)
        else:
            t = flown.bet_s[flown.bet_s <= flown.bet_s[0] + 3.5]
            attach = np.array([c.attach_point_m for c in vehicle.chutes])
            trail = np.array([c.trailing_distance_m for c in vehicle.chutes])
            context = GapContext(t, np.zeros(t.size), np.zeros(t.size), flown, camera, attach, trail)
            measuring = [EFFECTS[n] for n in EFFECTS if n in case.hidden and EFFECTS[n].side != "dynamics"]
            x = np.concatenate([case.hidden[e.name] for e in measuring]) if measuring else np.empty(0)
            pitch, yaw = GapModel(context, measuring).predict(x)
            measured = AngleSeries(t, np.zeros((0, t.size)), np.zeros((0, t.size)), (), f"case {case.index}",
                                   pitch + _ar1(rng, t.size), yaw + _ar1(rng, t.size), "tracked")  # fmt: skip
        started = time.perf_counter()
        if dynamics:
            matched, _ = match_start(scenario, measured, case.model)
            reference = _splayed(simulate(matched, case.model).series(), vehicle)
            diagnosis = diagnose(measured, reference, camera, vehicle, scenario=matched, model=case.model)
        else:
            diagnosis = diagnose(measured, nominal, camera, vehicle)
        case.seconds = time.perf_counter() - started
        case.selected = [s.effects[-1] for s in diagnosis.selected]
        case.first = case.selected[0] if case.selected else "none"
        if diagnosis.selected:
            case.params = diagnosis.selected[-1].params
            before = diagnosis.selected[0].heldout_before_total_deg
            case.shrink = 1 - diagnosis.selected[-1].heldout_total_deg / before if before > 0 else float("nan")
    except DrogueError as exc:
        case.error = str(exc)
        case.seconds = time.perf_counter() - started
    return case


def _through_film(case: Case, flown, camera, vehicle, frames: int, seed: int):
    """Render the flight with the hidden effect as a reality perturbation, track it, return the tracked series."""
    from drogue import synth
    from drogue.sync import parse_offset, resolve
    from drogue.timebase import parse_clock
    from drogue.tracking.pipeline import TrackOptions, track_film

    (name, values), = case.hidden.items() if case.hidden else [("none", [])]
    perturbations = synth.Perturbations(
        mounting_error_deg=tuple(values) if name == "camera_misalignment" else (0.0, 0.0, 0.0),
        lens_error=(values[0], 0.0, 0.0, 0.0, 0.0) if name == "lens_distortion" else (0.0,) * 5,
        clock_offset_s=-values[0] if name == "time_offset" else 0.0,  # a measured clock lagging by lag_s reads true BET - lag_s
    )  # fmt: skip
    film_start = parse_clock("01:39:31.355")
    clock = synth.FilmClock(200.0, film_start, parse_clock("11:20:54.890"))
    spec = synth.SynthSpec(preset="pa1", frames=frames, seed=seed + case.index, clock=clock, perturbations=perturbations)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "case.mov"
        synth.write_film(synth.plan_film(spec, camera, vehicle, flown), path)
        sync = resolve([parse_offset("BET=film+11:20:54.890")], 200.0)
        _, angles = track_film(path, Path(folder) / "case.mcap", camera, vehicle, sync, TrackOptions(film_start_s=film_start, image_every=0),
                               {"command_line": "benchmark"})  # fmt: skip
    return angles.series(f"case {case.index} (film)")


def score(cases: list[Case]) -> dict:
    """The benchmark's figures from diagnosed cases (see the module's docstring)."""
    single = [c for c in cases if len(c.hidden) == 1 and not c.error]
    free = [c for c in cases if not c.hidden and not c.error]
    pairs = [c for c in cases if len(c.hidden) == 2 and not c.error]
    labels = list(EFFECTS) + ["none"]
    confusion = {h: {g: 0 for g in labels} for h in labels}
    for c in single + free:
        hidden = next(iter(c.hidden)) if c.hidden else "none"
        confusion[hidden][c.first if c.first in labels else "none"] += 1
    recovery = []
    for c in single:
        (name, truth), = c.hidden.items()
        if c.first != name:
            continue
        for k, true_value in enumerate(truth):
            start = EFFECTS[name].start[k]
            fitted = c.params.get(EFFECTS[name].params[k])
            if fitted is None:
                continue
            recovery.append({"effect": name, "param": EFFECTS[name].params[k], "true": true_value, "fitted": fitted,
                             "relative_error": abs(fitted - true_value) / max(abs(true_value - start), 1e-12)})  # fmt: skip
    errors = np.array([r["relative_error"] for r in recovery]) if recovery else np.empty(0)
    per_effect = {}
    for name in EFFECTS:
        mine = [c for c in single if name in c.hidden]
        rec = [r["relative_error"] for r in recovery if r["effect"] == name]
        per_effect[name] = {"cases": len(mine), "first_choice_right": sum(c.first == name for c in mine),
                            "params_within_15_percent": (float(np.mean(np.array(rec) <= 0.15)) if rec else None)}  # fmt: skip
    timing = {"without_scenario_s": [c.seconds for c in cases if not any(EFFECTS[n].side == "dynamics" for n in c.hidden)],
              "with_scenario_s": [c.seconds for c in cases if any(EFFECTS[n].side == "dynamics" for n in c.hidden)]}  # fmt: skip
    return {
        "cases": len(cases), "single_effect_cases": len(single), "two_effect_cases": len(pairs), "effect_free_cases": len(free),
        "film_cases": sum(c.film for c in cases), "errors": [{"case": c.index, "error": c.error} for c in cases if c.error],
        "identification_accuracy": float(np.mean([c.first == next(iter(c.hidden)) for c in single])) if single else None,
        "false_selection_rate": float(np.mean([bool(c.selected) for c in free])) if free else None,
        "two_effects_both_found": float(np.mean([set(c.hidden) <= set(c.selected) for c in pairs])) if pairs else None,
        "params_within_15_percent": float(np.mean(errors <= 0.15)) if errors.size else None,
        "param_relative_error_median": float(np.median(errors)) if errors.size else None,
        "param_relative_error_p90": float(np.percentile(errors, 90)) if errors.size else None,
        "shrink_median": float(np.nanmedian([c.shrink for c in single + pairs])) if single + pairs else None,
        "seconds_per_diagnosis": {k: {"median": float(np.median(v)), "max": float(np.max(v))} if v else None for k, v in timing.items()},
        "per_effect": per_effect, "confusion": confusion, "recovery": recovery,
    }  # fmt: skip


def run_benchmark(n: int, seed: int, film_cases: int = 0, jobs: int = 1, progress=None, scheduler: str | None = None) -> tuple[list[Case], dict]:
    """Draw, run and score ``n`` cases, in ``jobs`` local processes or on the Dask cluster at
    ``scheduler``. ``progress(done, total, case, where)`` after each case.

    A case that fails outright (its worker lost more often than the scheduler allows) is
    scored as an error naming it; the others are scored.
    """
    from drogue.campaign.engine import run_tasks

    cases = draw_cases(n, seed, film_cases)
    finished = [0]

    def done(outcome) -> None:
        finished[0] += 1
        if progress is not None and outcome.value is not None:
            progress(finished[0], len(cases), outcome.value, outcome.worker)

    outcomes = run_tasks(run_case, [(case, seed) for case in cases], [f"case {case.index}" for case in cases],
                         scheduler=scheduler, jobs=jobs, on_done=done)  # fmt: skip
    results = []
    for case, outcome in zip(cases, outcomes, strict=True):
        if outcome.error:
            case.error = outcome.error
        results.append(outcome.value if outcome.value is not None else case)
    return results, score(results)

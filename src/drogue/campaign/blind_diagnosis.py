"""The diagnosis proven blind: cases with hidden effects of realistic size, diagnosed without their label.

``drogue diagnose --benchmark`` (:func:`run_benchmark`) draws cases from a seed: a PA-1
legacy flight from a random start (its two canopies spread +-6 deg in yaw, as a
cluster's are), with one hidden effect, two, or none, plus measurement noise like the
tracker's (first-order autoregressive, 0.01 deg, correlation 0.9 from frame to frame,
on each axis). The measurement-side effects are applied by the forward model of
:mod:`drogue.diagnose.effects`, the dynamics effects by flying the changed scenario;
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

import tempfile
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from drogue import pa1, synth
from drogue.angles import AngleSeries
from drogue.calibration import load_camera
from drogue.diagnose import diagnose
from drogue.diagnose.effects import EFFECTS, TRAJECTORY_SIGMA_M_S, GapContext, GapModel, changed_scenario
from drogue.diagnose.selection import canonical
from drogue.engine import run_tasks
from drogue.errors import DrogueError
from drogue.scenario import load_scenario
from drogue.signal import ar1_noise
from drogue.simulate import simulate
from drogue.simulate.match import pinned_to_trajectory
from drogue.sync import parse_offset, resolve
from drogue.synth import splayed
from drogue.tracking.pipeline import TrackOptions, track_film
from drogue.trajectory import Trajectory
from drogue.vehicle import load_vehicle

#: Hidden effects' sizes: per parameter, the magnitude range drawn (a random sign unless the range is absolute).
SIZES = {
    "angle_bias": [(0.2, 1.5), (0.2, 1.5)],
    "time_offset": [(0.01, 0.08)],
    "camera_misalignment": [(0.1, 0.6), (0.1, 0.6), (0.1, 0.6)],
    "lens_distortion": [(0.002, 0.008)],
    "chute_averaging": [(0.1, 0.3)],  # away from 0.5
    "initial_state": [(0.3, 1.0), (0.3, 1.0), (2.0, 8.0), (2.0, 8.0), (0.0, 0.0), (0.0, 0.0)],  # the scenario's start off the flight's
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
    """One benchmark case: what was hidden, how it was made, and what the diagnosis said.

    ``systematic_deg``: an effect-free case's small pitch and yaw offsets within the noise (no effect to find);
    ``trajectory``: the diagnosis is given the flight's best-estimated trajectory."""

    index: int
    hidden: dict[str, list[float]]
    film: bool
    model: str
    systematic_deg: list[float] = field(default_factory=list)
    trajectory: bool = False
    selected: list[str] = field(default_factory=list)
    params: dict[str, float] = field(default_factory=dict)
    sigmas: dict[str, float] = field(default_factory=dict)
    identifiable: dict[str, bool] = field(default_factory=dict)
    first: str = "none"
    alternatives: list[list[str]] = field(default_factory=list)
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


def draw_cases(n: int, seed: int, film_cases: int = 0, two: int = 0, three: int = 0) -> list[Case]:
    """``n`` cases: about 70 % one hidden effect (cycling through the library), 15 % two, 15 % none (every other one
    with a small systematic offset within the noise: still nothing to find); the first ``film_cases`` single-effect
    cases of a film-borne effect (and one effect-free case) go through a film; then ``two`` two-effect (the first, with
    films, a film with a camera mounting error and a clock offset together) and ``three`` three-effect cases (legacy
    flights: every effect but ``legacy_alignment``). Every other case with a wind is given the flight's trajectory."""
    rng = np.random.default_rng(seed)
    names = list(EFFECTS)
    legacy = [m for m in names if m != "legacy_alignment"]
    cases = []
    films_left = film_cases
    winds = 0
    for k in range(n + two + three):
        systematic: list[float] = []
        if k == n and film_cases:  # a film made with a camera mounting error and a clock offset together
            hidden = {m: _draw_effect(rng, m) for m in ("camera_misalignment", "time_offset")}
        elif k >= n:
            hidden = {m: _draw_effect(rng, m) for m in rng.choice(legacy, size=2 if k < n + two else 3, replace=False)}
        elif k % 7 == 5:
            hidden = {}
            if (k // 7) % 2:
                systematic = [float(v) for v in rng.uniform(0.3, 0.6, 2) * NOISE_DEG * rng.choice([-1.0, 1.0], 2)]
        elif k % 7 == 6:
            hidden = {m: _draw_effect(rng, m) for m in rng.choice(legacy, size=2, replace=False)}
        else:
            name = names[(k - k // 7 * 2) % len(names)]
            hidden = {name: _draw_effect(rng, name)}
        film = (k == n and film_cases > 0 and two > 0) or (
            k < n and films_left > 0 and (not hidden or (len(hidden) == 1 and next(iter(hidden)) in FILM_EFFECTS))
        )
        films_left -= int(film)
        model = "two_body" if "legacy_alignment" in hidden else "legacy"
        trajectory = "wind" in hidden and winds % 2 == 1
        winds += int("wind" in hidden)
        cases.append(
            Case(index=k, hidden={str(m): v for m, v in hidden.items()}, film=film, model=model, systematic_deg=systematic, trajectory=trajectory)
        )
    return cases


def _ar1(rng: np.random.Generator, n: int) -> np.ndarray:
    """The blind cases' tracker-like noise."""
    return ar1_noise(rng, n, NOISE_CORRELATION, NOISE_DEG)


def _splayed(series, vehicle):
    """The flight's per-chute angles spread +-SPLAY_DEG in yaw (:func:`drogue.synth.splayed`)."""
    return replace(splayed(series, vehicle, SPLAY_DEG)[0], source="nominal flight", kind="simulated")


#: A case's record, s: the paper's Appendix A span (the benchmark's targets are on it; ``--record-s 7`` shows what a
#: longer film buys). A film case is :data:`FILM_FRAMES` frames at that length, in proportion at another.
RECORD_S = 3.5
FILM_FRAMES = 400


@dataclass
class CaseRecord:
    """What a case is diagnosed from: the measured series (the flight with the hidden effects, measured), the nominal
    flight (the reference, as published), the scenario it was flown from, the true flight and, for a case with one,
    the best-estimated trajectory."""

    measured: AngleSeries
    nominal: AngleSeries
    scenario: object
    truth: object
    trajectory: Trajectory | None


def make_record(case: Case, seed: int, record_s: float = RECORD_S, frames: int | None = None) -> CaseRecord:
    """The case's record, ``record_s`` long (a film case: ``frames`` frames, default :data:`FILM_FRAMES` in proportion).

    Raises
    ------
    DrogueError
        A film case whose film cannot be tracked.
    """
    rng = np.random.default_rng([seed, case.index])
    camera, vehicle = load_camera(), load_vehicle()
    # a random start; a film's is held near one whose spread canopies stay in the frame (the tracker would lose them)
    pitch, yaw, q, r = (
        (rng.uniform(39, 41), rng.uniform(3, 5), rng.uniform(13, 17), rng.uniform(90, 100))
        if case.film
        else (rng.uniform(36, 44), rng.uniform(-5, 5), rng.uniform(-20, 20), rng.uniform(60, 110))
    )
    start = [
        f"initial.bet={FLIGHT_START_BET}",
        f"integration.duration_s={record_s + 0.2:g}",
        f"initial.drogue_pitch_deg={pitch}",
        f"initial.drogue_yaw_deg={yaw}",
        f"initial.body_rates_deg_s=[0, {q}, {r}]",
    ]
    scenario = load_scenario("pa1", start)
    dynamics = {n: np.array(v) for n, v in case.hidden.items() if EFFECTS[n].side == "dynamics"}
    nominal = _splayed(simulate(scenario, case.model).series(), vehicle)
    truth = simulate(changed_scenario(scenario, dynamics), case.model)
    flown = _splayed(truth.series(), vehicle) if dynamics else nominal
    if case.film:
        frames = frames if frames is not None else int(round(FILM_FRAMES * record_s / RECORD_S))
        measured = _through_film(case, flown, camera, vehicle, frames, seed)
    else:
        measured = _measured_directly(case, flown, camera, vehicle, rng, record_s)
    trajectory = _trajectory(truth, rng) if case.trajectory else None
    return CaseRecord(measured, nominal, scenario, truth, trajectory)


def _measured_directly(case: Case, flown: AngleSeries, camera, vehicle, rng: np.random.Generator, record_s: float) -> AngleSeries:
    """The flight's first ``record_s`` as a camera with the hidden measurement effects would measure it, with AR(1)
    noise and the case's systematic offset, deg."""
    t = flown.bet_s[flown.bet_s <= flown.bet_s[0] + record_s]
    attach = np.array([c.attach_point_m for c in vehicle.chutes])
    trail = np.array([c.trailing_distance_m for c in vehicle.chutes])
    context = GapContext(t, np.zeros(t.size), np.zeros(t.size), flown, camera, attach, trail)
    measuring = [EFFECTS[n] for n in EFFECTS if n in case.hidden and EFFECTS[n].side != "dynamics"]
    x = np.concatenate([case.hidden[e.name] for e in measuring]) if measuring else np.empty(0)
    pitch, yaw = GapModel(context, measuring).predict(x)
    offset = case.systematic_deg or [0.0, 0.0]
    zeros = np.zeros((0, t.size))
    return AngleSeries(
        t, zeros, zeros, (), f"case {case.index}", pitch + offset[0] + _ar1(rng, t.size), yaw + offset[1] + _ar1(rng, t.size), "tracked"
    )


def run_case(case: Case, seed: int, frames: int | None = None, candidates: list[str] | None = None, record_s: float = RECORD_S) -> Case:
    """Make one case's record (:func:`make_record`), diagnose it blind, and record the answer (in place; returned);
    ``candidates`` (default: all, as the benchmark does) limits the effects tried."""
    started = time.perf_counter()
    try:
        record = make_record(case, seed, record_s, frames)
        started = time.perf_counter()
        # every case is diagnosed alike, blind to which side its effects are on: the nominal flight as the reference (a
        # simulation of the flight from its start, as published), and the scenario for the dynamics effects (its start
        # from the trajectory, when there is one)
        trajectory = record.trajectory
        given = pinned_to_trajectory(record.scenario, trajectory) if trajectory is not None else record.scenario
        camera, vehicle = load_camera(), load_vehicle()
        diagnosis = diagnose(
            record.measured, record.nominal, camera, vehicle, scenario=given, model=case.model, trajectory=trajectory, candidates=candidates
        )
        case.seconds = time.perf_counter() - started
        case.selected = [s.name for s in diagnosis.selected]
        case.first = case.selected[0] if case.selected else "none"
        case.alternatives = [list(a.effects) for a in diagnosis.alternatives]
        if diagnosis.selected:
            last = diagnosis.selected[-1]
            case.params, case.sigmas, case.identifiable = last.params, last.param_sigmas, last.identifiable
            before = diagnosis.selected[0].heldout_before_total_deg
            case.shrink = 1 - last.heldout_total_deg / before if before > 0 else float("nan")
    except DrogueError as exc:
        case.error = str(exc)
        case.seconds = time.perf_counter() - started
    return case


def _trajectory(flight, rng: np.random.Generator):
    """The flight's best-estimated trajectory: its altitude and ground velocity every 0.05 s, the velocity with the
    noise a BET's has (:data:`~drogue.diagnose.effects.TRAJECTORY_SIGMA_M_S`)."""
    every = max(1, int(round(0.05 / float(np.median(np.diff(flight.bet_s))))))
    t = flight.bet_s[::every]
    velocity = flight.velocity_m_s[:, ::every] + rng.normal(0, TRAJECTORY_SIGMA_M_S, (3, t.size))
    return Trajectory(bet_s=t, altitude_m=flight.position_m[2, ::every], velocity_m_s=velocity, source="benchmark trajectory")


def _through_film(case: Case, flown, camera, vehicle, frames: int, seed: int):
    """Render the flight with the hidden effects (of :data:`FILM_EFFECTS`) as reality perturbations, track it, return the
    tracked series."""
    hidden = case.hidden
    perturbations = synth.Perturbations(
        mounting_error_deg=tuple(hidden.get("camera_misalignment", (0.0, 0.0, 0.0))),
        lens_error=(hidden["lens_distortion"][0], 0.0, 0.0, 0.0, 0.0) if "lens_distortion" in hidden else (0.0,) * 5,
        clock_offset_s=-hidden["time_offset"][0] if "time_offset" in hidden else 0.0,  # a measured clock lagging by lag_s reads BET - lag_s
    )
    film_start = pa1.FILM_START_S
    clock = synth.FilmClock(pa1.FPS, film_start, pa1.BET_MINUS_FILM_S)
    spec = synth.SynthSpec(preset="pa1", frames=frames, seed=seed + case.index, clock=clock, perturbations=perturbations)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "case.mov"
        synth.write_film(synth.plan_film(spec, camera, vehicle, flown), path)
        sync = resolve([parse_offset(pa1.SYNC)], pa1.FPS)
        _, angles = track_film(
            path,
            Path(folder) / "case.mcap",
            camera,
            vehicle,
            sync,
            TrackOptions(film_start_s=film_start, image_every=0),
            {"command_line": "benchmark"},
        )
    return angles.series(f"case {case.index} (film)")


def _recovery(c: Case) -> list[dict]:
    """Each selected hidden effect's parameters against their truth: the error relative to the effect's size, whether
    the diagnosis called the parameter identifiable, and its sigma."""
    out = []
    for name, truth in c.hidden.items():
        if name not in c.selected:
            continue
        for k, true_value in enumerate(truth):
            key, start = EFFECTS[name].params[k], EFFECTS[name].start[k]
            if key not in c.params:
                continue
            out.append(
                {
                    "case": c.index,
                    "effect": name,
                    "param": key,
                    "true": true_value,
                    "fitted": c.params[key],
                    "sigma": c.sigmas.get(key, float("nan")),
                    "identifiable": bool(c.identifiable.get(key, True)),
                    "trajectory": c.trajectory,
                    "effects_hidden": len(c.hidden),
                    "relative_error": abs(c.params[key] - true_value) / max(abs(true_value - start), 1e-12),
                }
            )
    return out


def _listed(c: Case) -> bool:
    """Whether the case's true set is among the sets its diagnosis listed (an effect-free case's: nothing selected)."""
    if not c.hidden:
        return not c.selected
    return any(canonical(a) == canonical(c.hidden) for a in c.alternatives)


def _share(values) -> float | None:
    values = list(values)
    return float(np.mean(values)) if values else None


def score(cases: list[Case]) -> dict:
    """The benchmark's figures from diagnosed cases (see the module's docstring)."""
    ok = [c for c in cases if not c.error]
    single = [c for c in ok if len(c.hidden) == 1]
    free = [c for c in ok if not c.hidden]
    pairs, triples = [c for c in ok if len(c.hidden) == 2], [c for c in ok if len(c.hidden) == 3]
    labels = list(EFFECTS) + ["none"]
    confusion = {h: {g: 0 for g in labels} for h in labels}
    for c in single + free:
        hidden = next(iter(c.hidden)) if c.hidden else "none"
        confusion[hidden][c.first if c.first in labels else "none"] += 1
    recovery = [r for c in ok for r in _recovery(c)]
    scored = [r for r in recovery if r["identifiable"]]
    singles = np.array([r["relative_error"] for r in scored if r["effects_hidden"] == 1])
    several = np.array([r["relative_error"] for r in scored if r["effects_hidden"] > 1])
    per_effect = {}
    for name in EFFECTS:
        mine = [c for c in single if name in c.hidden]
        rec = [r["relative_error"] for r in scored if r["effect"] == name and r["effects_hidden"] == 1]
        per_effect[name] = {
            "cases": len(mine),
            "first_choice_right": sum(c.first == name for c in mine),
            "params_within_15_percent": _share(np.array(rec) <= 0.15) if rec else None,
            "params_not_identifiable": sum(1 for r in recovery if r["effect"] == name and not r["identifiable"]),
        }
    wind_pinned = [r for r in recovery if r["effect"] == "wind" and r["trajectory"]]
    seconds = {"legacy": [c.seconds for c in ok if c.model == "legacy"], "two_body": [c.seconds for c in ok if c.model == "two_body"]}
    return {
        "cases": len(cases),
        "single_effect_cases": len(single),
        "two_effect_cases": len(pairs),
        "three_effect_cases": len(triples),
        "effect_free_cases": len(free),
        "effect_free_with_systematic_cases": sum(bool(c.systematic_deg) for c in free),
        "film_cases": sum(c.film for c in cases),
        "errors": [{"case": c.index, "error": c.error} for c in cases if c.error],
        "identification_accuracy": _share(c.first == next(iter(c.hidden)) for c in single),
        "false_selection_rate": _share(bool(c.selected) for c in free),
        "false_selection_rate_with_systematic": _share(bool(c.selected) for c in free if c.systematic_deg),
        "two_effects_all_found": _share(canonical(c.hidden) <= canonical(c.selected) for c in pairs),
        "three_effects_all_found": _share(canonical(c.hidden) <= canonical(c.selected) for c in triples),
        "no_spurious_effect": _share(canonical(c.selected) <= canonical(c.hidden) for c in single + pairs + triples),
        "no_spurious_effect_several": _share(canonical(c.selected) <= canonical(c.hidden) for c in pairs + triples),
        "true_set_among_alternatives": _share(_listed(c) for c in ok),
        "alternatives_median": float(np.median([len(c.alternatives) for c in ok if c.alternatives])) if any(c.alternatives for c in ok) else None,
        "params_within_15_percent": _share(singles <= 0.15) if singles.size else None,
        "param_relative_error_median": float(np.median(singles)) if singles.size else None,
        "param_relative_error_p90": float(np.percentile(singles, 90)) if singles.size else None,
        "params_within_15_percent_several": _share(several <= 0.15) if several.size else None,
        "params_not_identifiable": [r for r in recovery if not r["identifiable"]],
        "wind_with_trajectory_within_15_percent": _share(r["relative_error"] <= 0.15 for r in wind_pinned) if wind_pinned else None,
        "shrink_median": float(np.nanmedian([c.shrink for c in single + pairs + triples])) if single + pairs + triples else None,
        "seconds_per_diagnosis": {k: {"median": float(np.median(v)), "max": float(np.max(v))} if v else None for k, v in seconds.items()},
        "per_effect": per_effect,
        "confusion": confusion,
        "recovery": recovery,
    }


def run_benchmark(
    n: int,
    seed: int,
    film_cases: int = 0,
    jobs: int = 1,
    progress=None,
    scheduler: str | None = None,
    two: int = 0,
    three: int = 0,
    candidates: list[str] | None = None,
    record_s: float = RECORD_S,
) -> tuple[list[Case], dict]:
    """Draw, run and score ``n`` cases, in ``jobs`` local processes or on the Dask cluster at
    ``scheduler``. ``progress(done, total, case, where)`` after each case; ``candidates``: the effects tried
    (default: every one, as ``drogue diagnose --benchmark`` does); ``record_s``: each case's record, s.

    A case that fails outright (its worker lost more often than the scheduler allows) is
    scored as an error naming it; the others are scored.
    """
    cases = draw_cases(n, seed, film_cases, two, three)
    finished = [0]

    def done(outcome) -> None:
        finished[0] += 1
        if progress is not None and outcome.value is not None:
            progress(finished[0], len(cases), outcome.value, outcome.worker)

    outcomes = run_tasks(
        run_case,
        [(case, seed, None, candidates, record_s) for case in cases],
        [f"case {case.index}" for case in cases],
        scheduler=scheduler,
        jobs=jobs,
        on_done=done,
    )
    results = []
    for case, outcome in zip(cases, outcomes, strict=True):
        if outcome.error:
            case.error = outcome.error
        results.append(outcome.value if outcome.value is not None else case)
    return results, score(results) | {"record_s": record_s}

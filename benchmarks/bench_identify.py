"""Output-error identification on flights whose parameters are known: are they recovered, and do the sigmas cover?

    python benchmarks/bench_identify.py [--cases 20] [--first-case 1] [--models legacy two_body] [--film-cases 0]
                                        [--ten-free-cases 0] [--jobs 2] [--json OUT.json]

Each case draws a flight away from ``pa1.yaml``'s: the pitch and yaw inertias (x 0.8-1.2), the Cm_q
factor (0.6-1.8), both drogues' CdS (x 0.85-1.15) and the start (drogue pitch +-5 deg, body rates
+-8 deg/s), seeded by the case number. The flight is flown with the model, then measured three
ways: a 200 Hz track with tracker-like noise (0.01 deg, correlated 0.9 from sample to sample), the
same track's every 20th sample (a table every 0.1 s), and a table every 0.1 s with 0.05 deg of
independent noise (a published table rounded to 0.1 deg, or read off a plot). ``drogue identify``
then fits the start and the five parameters from ``pa1.yaml``'s values, and each fitted parameter
is scored against the case's truth: the relative error, and whether it lies within 2 of its sigmas
(95 % for an honest Gaussian). ``--film-cases N``: the first N legacy cases are also rendered as
a 690-frame `pa1`-preset film (``drogue synth`` with the flight's angles) and measured by ``track``,
whose effective angles are then identified. ``--ten-free-cases N``: the first N legacy cases' 200 Hz
tracks are also identified with ten free numbers (:data:`TEN_FREE`: the three inertias, four aero
factors, both CdS, the mass), for the speed of a wide fit and the pairs it names. Prints, per model and record, the median and the worst relative
error per parameter, the share within 2 sigma, the seconds per fit, and the share of fits that
warn of a parameter at its bound.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing as mp
import time
from pathlib import Path

import numpy as np

from drogue.angles import AngleSeries
from drogue.identify import identify
from drogue.scenario import load_scenario
from drogue.signal import ar1_noise
from drogue.simulate import simulate

FILM_START = ["initial.bet=13:00:26.245", "integration.duration_s=3.5"]
FREE = ["capsule.inertia_kg_m2.1", "capsule.inertia_kg_m2.2", "aero.cmq_factor", "chutes.0.cds_m2", "chutes.1.cds_m2"]
TEN_FREE = [
    "capsule.inertia_kg_m2.0",
    *FREE[:2],
    "aero.ca_factor",
    "aero.cn_factor",
    "aero.cm_factor",
    "aero.cmq_factor",
    *FREE[3:],
    "capsule.mass_kg",
]
LABELS = {
    "capsule.inertia_kg_m2.1": "Iyy",
    "capsule.inertia_kg_m2.2": "Izz",
    "aero.cmq_factor": "Cmq",
    "chutes.0.cds_m2": "CdS1",
    "chutes.1.cds_m2": "CdS2",
}
NOMINAL = {
    "capsule.inertia_kg_m2.1": 11800.0,
    "capsule.inertia_kg_m2.2": 11800.0,
    "aero.cmq_factor": 1.0,
    "chutes.0.cds_m2": 20.4,
    "chutes.1.cds_m2": 20.4,
}


def draw(case: int) -> dict[str, float]:
    rng = np.random.default_rng([case, 27])
    truth = {
        "capsule.inertia_kg_m2.1": NOMINAL["capsule.inertia_kg_m2.1"] * rng.uniform(0.8, 1.2),
        "capsule.inertia_kg_m2.2": NOMINAL["capsule.inertia_kg_m2.2"] * rng.uniform(0.8, 1.2),
        "aero.cmq_factor": rng.uniform(0.6, 1.8),
        "chutes.0.cds_m2": 20.4 * rng.uniform(0.85, 1.15),
        "chutes.1.cds_m2": 20.4 * rng.uniform(0.85, 1.15),
    }
    start = {"initial.drogue_pitch_deg": 45.0 + rng.uniform(-5, 5), "rates": [float(v) for v in rng.uniform(-8, 8, 3)]}
    return truth | start


def flight(case: int, model: str):
    """The case's drawn parameters and its flight."""
    truth = draw(case)
    rates = truth["rates"]
    overrides = (
        FILM_START
        + [f"{k}={v!r}" for k, v in truth.items() if k in NOMINAL]
        + [f"initial.drogue_pitch_deg={truth['initial.drogue_pitch_deg']!r}", f"initial.body_rates_deg_s=[{rates[0]!r}, {rates[1]!r}, {rates[2]!r}]"]
    )
    return truth, simulate(load_scenario("pa1", overrides), model)


def film_record(case: int, flown) -> AngleSeries:
    """The flight rendered as a 690-frame `pa1`-preset film and measured by `track` (in a temporary folder)."""
    import tempfile

    from drogue import sync as sync_stage
    from drogue import synth
    from drogue.calibration import load_camera
    from drogue.tracking.pipeline import TrackOptions, track_film
    from drogue.vehicle import load_vehicle

    camera, vehicle = load_camera(), load_vehicle()
    # the film starts 10 ms into the flight (its first exposure opens before its frame's time) and ends within it
    clock = synth.FilmClock(film_start_s=float(flown.bet_s[0]) - synth.PA1_BET_MINUS_FILM_S + 0.01)
    # the simulated chutes fly at one angle: spread +-6 deg in yaw (a cluster's) so that their canopies do not cover
    # each other in the image; the effective drogue, the mean direction, barely moves (the spread is symmetric)
    series = flown.series("flight")
    series = AngleSeries(series.bet_s, series.pitch_deg, series.yaw_deg + np.array([[6.0], [-6.0]]), series.chute_names, "flight", kind="simulated")
    film = synth.plan_film(synth.SynthSpec(preset="pa1", frames=690, seed=case, clock=clock), camera, vehicle, series)
    sync = sync_stage.resolve([sync_stage.parse_offset("BET=film+11:20:54.890")], 200.0)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "film.mov"
        synth.write_film(film, path)
        track, angles = track_film(
            path, Path(tmp) / "run.mcap", camera, vehicle, sync, TrackOptions(film_start_s=float(film.truth.film_time_s[0]), image_every=0)
        )
    return angles.series(f"case {case} film")


def records(case: int, model: str, kind: str = "records") -> tuple[dict, dict[str, AngleSeries]]:
    """The case's truth and its records by name: ``kind`` "records" (the track, its every 20th sample, the noisier table),
    "film" (measured by track) or "ten free" (the track alone)."""
    truth, flown = flight(case, model)
    if kind == "film":
        return truth, {"film measured by track": film_record(case, flown)}
    rng = np.random.default_rng([case, 28])
    n = flown.bet_s.size
    track_noise = (ar1_noise(rng, n, 0.9, 0.01), ar1_noise(rng, n, 0.9, 0.01))
    table_noise = (np.zeros(n), np.zeros(n))
    table_noise[0][::20], table_noise[1][::20] = rng.normal(0, 0.05, (2, len(range(0, n, 20))))
    out = {}
    for name, every, (pitch, yaw) in (
        ("200 Hz track", 1, track_noise),
        ("table every 0.1 s", 20, track_noise),
        ("table every 0.1 s, 0.05 deg", 20, table_noise),
    ):
        t = flown.bet_s[::every]
        out[name] = AngleSeries(
            t,
            np.zeros((0, t.size)),
            np.zeros((0, t.size)),
            (),
            f"case {case} {name}",
            flown.effective_pitch_deg[::every] + pitch[::every],
            flown.effective_yaw_deg[::every] + yaw[::every],
            "tracked",
        )
    if kind == "ten free":
        return truth, {"200 Hz track, ten free": out["200 Hz track"]}
    return truth, out


def score_case(job: tuple[int, str, str]) -> list[dict]:
    case, model, kind = job
    truth, recs = records(case, model, kind)
    free = TEN_FREE if kind == "ten free" else FREE
    rows = []
    for name, record in recs.items():
        started = time.perf_counter()
        _, result = identify(load_scenario("pa1", FILM_START), record, free, model)
        seconds = time.perf_counter() - started
        numbers = {n.key: n for n in result.numbers}
        row = {
            "case": case,
            "model": model,
            "record": name,
            "seconds": seconds,
            "at_bound": any(numbers[k].at_bound for k in FREE),
            "rms_deg": math.hypot(result.residual_rms_deg["pitch"], result.residual_rms_deg["yaw"]) / math.sqrt(2),
            "free": len(free),
            "warnings": result.warnings,
        }
        for key in FREE:
            n = numbers[key]
            row[key] = {
                "truth": truth[key],
                "fitted": n.value,
                "sigma": n.sigma,
                "relative_error": (n.value - truth[key]) / truth[key],
                "within_2_sigma": bool(abs(n.value - truth[key]) <= 2 * n.sigma),
            }
        rows.append(row)
        print(
            f"  {model:<9} case {case:>3} {name:<18}: "
            + ", ".join(f"{LABELS[k]} {100 * row[k]['relative_error']:+.1f} %" for k in FREE)
            + f" ({seconds:.0f} s)",
            flush=True,
        )
    return rows


def summarize(rows: list[dict]) -> dict:
    out = {}
    for model in sorted({r["model"] for r in rows}):
        for record in sorted({r["record"] for r in rows}):
            these = [r for r in rows if r["model"] == model and r["record"] == record]
            if not these:  # the film cases are legacy only
                continue
            entry = {
                "fits": len(these),
                "seconds_median": float(np.median([r["seconds"] for r in these])),
                "at_bound_share": float(np.mean([r["at_bound"] for r in these])),
                "free": these[0]["free"],
                "warnings_median": float(np.median([len(r["warnings"]) for r in these])),
            }
            for key in FREE:
                errors = np.abs([r[key]["relative_error"] for r in these])
                entry[key] = {
                    "median_relative_error": float(np.median(errors)),
                    "worst_relative_error": float(errors.max()),
                    "within_2_sigma": float(np.mean([r[key]["within_2_sigma"] for r in these])),
                }
            out[f"{model}, {record}"] = entry
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cases", type=int, default=20)
    parser.add_argument("--first-case", type=int, default=1, help="The first case's number (the draws are seeded by it)")
    parser.add_argument("--models", nargs="+", default=["legacy", "two_body"])
    parser.add_argument("--film-cases", type=int, default=0, help="Cases (legacy) also rendered as a film and measured by track")
    parser.add_argument("--ten-free-cases", type=int, default=0, help="Cases (legacy, 200 Hz) also fitted with ten free numbers")
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    cases = range(args.first_case, args.first_case + args.cases)
    jobs = [(case, model, "records") for model in args.models for case in cases]
    jobs += [(case, "legacy", "film") for case in range(args.first_case, args.first_case + args.film_cases)]
    jobs += [(case, "legacy", "ten free") for case in range(args.first_case, args.first_case + args.ten_free_cases)]
    with mp.get_context("fork").Pool(args.jobs) as pool:
        rows = [row for chunk in pool.imap(score_case, jobs) for row in chunk]
    if args.json:  # every fit first, whatever the summary makes of them
        args.json.write_text(json.dumps({"free": FREE, "cases": args.cases, "fits": rows}, indent=1))
    report = {"free": FREE, "cases": args.cases, "summary": summarize(rows), "fits": rows}
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    print(json.dumps(report["summary"], indent=1))


if __name__ == "__main__":
    main()

"""The diagnosis's speed, and its accuracy on blind cases.

    python benchmarks/bench_diagnose.py [--repeats 3] [--sample out/pa1_sample.mcap] [--cases 0 --seed 1 --film-cases 4
                                         --two-effect-cases 0 --three-effect-cases 0]

Speed: the bundled sample's track diagnosed against ``pa1`` as ``drogue diagnose --measured
out/pa1_sample.mcap --scenario pa1`` does (the start matched, every candidate, the dynamics
ones in 2 processes; the sample is tracked into a temporary folder first when the run file is
missing); one 3.5 s, 200 Hz PA-1 measurement with a hidden camera misalignment diagnosed
against its reference (every measurement-side candidate); and one with a hidden drogue
force change (legacy) and a legacy alignment (two-body) diagnosed with the scenario, each
the median of ``--repeats``. The baselines measured in the same run: one simulator run of
the scenario (what every re-simulating fit repeats) and ``compare`` on the same pair (what
the diagnosis starts from). Accuracy: ``drogue diagnose --benchmark`` with the given cases
(``--cases 0`` skips it). Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import numpy as np  # noqa: E402

from drogue.angles import AngleSeries  # noqa: E402
from drogue.calibration import load_camera  # noqa: E402
from drogue.campaign.blind_diagnosis import _ar1, _splayed, run_benchmark  # noqa: E402
from drogue.compare import compare  # noqa: E402
from drogue.diagnose import diagnose, diagnose_against_scenario  # noqa: E402
from drogue.diagnose.effects import EFFECTS, GapContext, GapModel, changed_scenario  # noqa: E402
from drogue.scenario import load_scenario  # noqa: E402
from drogue.simulate import simulate  # noqa: E402
from drogue.vehicle import load_vehicle  # noqa: E402

START = ["initial.bet=13:00:26.245", "integration.duration_s=3.5"]


def _median_seconds(function, repeats: int) -> tuple[float, object]:
    times, result = [], None
    for _ in range(repeats):
        started = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - started)
    return statistics.median(times), result


def _sample(path: Path, repeats: int, jobs: int) -> dict:
    """``drogue diagnose --measured SAMPLE --scenario pa1``'s work, timed, with one simulator run of the matched scenario."""
    import tempfile

    from drogue.runfile import read_angle_series
    from drogue.simulate.match import match_start

    with tempfile.TemporaryDirectory() as folder:
        if not path.exists():
            from drogue import sync as sync_stage
            from drogue.timebase import parse_clock
            from drogue.tracking.pipeline import TrackOptions, track_film

            path = Path(folder) / "pa1_sample.mcap"
            track_film(
                Path(__file__).resolve().parents[1] / "videos/pa1_sample.mov",
                path,
                load_camera(),
                load_vehicle(),
                sync_stage.resolve([sync_stage.parse_offset("BET=film+11:20:54.890")], 200.0),
                TrackOptions(film_start_s=parse_clock("01:39:31.355"), image_every=0),
            )
        measured = read_angle_series(path)
    camera = load_camera()

    def run():  # what the command does with these files: the start matched, the matched flight the reference
        return match_start(load_scenario("pa1"), measured, "legacy")[0], diagnose_against_scenario(
            measured, load_scenario("pa1"), "legacy", camera, load_vehicle(), jobs=jobs
        )

    seconds, (matched, d) = _median_seconds(run, repeats)
    one_run, _ = _median_seconds(lambda: simulate(matched, "legacy"), 5)
    return {
        "seconds": round(seconds, 1),
        "jobs": jobs,
        "simulator_run_seconds": round(one_run, 3),
        "over_one_run": round(seconds / one_run),
        "selected": [s.name for s in d.selected],
        "verdict": d.verdict,
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--cases", type=int, default=0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--film-cases", type=int, default=4)
    parser.add_argument("--two-effect-cases", type=int, default=0)
    parser.add_argument("--three-effect-cases", type=int, default=0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--sample", type=Path, default=Path("out/pa1_sample.mcap"))
    args = parser.parse_args()
    camera, vehicle = load_camera(), load_vehicle()
    rng = np.random.default_rng(0)
    out: dict = {}

    scenario = load_scenario("pa1", START)
    flight = _splayed(simulate(scenario, "legacy").series(), vehicle)
    t = flight.bet_s
    attach = np.array([c.attach_point_m for c in vehicle.chutes])
    trail = np.array([c.trailing_distance_m for c in vehicle.chutes])
    context = GapContext(t, 0 * t, 0 * t, flight, camera, attach, trail)
    pitch, yaw = GapModel(context, [EFFECTS["camera_misalignment"]]).predict(np.array([0.3, -0.2, 0.4]))
    measured = AngleSeries(t, np.zeros((0, t.size)), np.zeros((0, t.size)), (), "film", pitch + _ar1(rng, t.size), yaw + _ar1(rng, t.size))
    baseline, _ = _median_seconds(lambda: compare(measured, flight), args.repeats)
    seconds, d = _median_seconds(lambda: diagnose(measured, flight, camera, vehicle), args.repeats)
    out["measurement_side"] = {
        "samples": int(t.size),
        "seconds": round(seconds, 2),
        "compare_seconds": round(baseline, 3),
        "over_compare": round(seconds / baseline, 1),
        "selected": [s.name for s in d.selected],
    }

    out["sample"] = _sample(args.sample, args.repeats, args.jobs)
    for model, effect, value in (("legacy", "drogue_force", 0.85), ("two_body", "legacy_alignment", 0.6)):
        one_run, _ = _median_seconds(lambda k=model: simulate(scenario, k), 5)
        reference = simulate(scenario, model).series("sim")
        truth = simulate(changed_scenario(scenario, {effect: np.array([value])}), model).series()
        n = truth.bet_s.size
        measured = AngleSeries(
            truth.bet_s,
            truth.pitch_deg,
            truth.yaw_deg,
            truth.chute_names,
            "film",
            truth.effective_pitch_deg + _ar1(rng, n),
            truth.effective_yaw_deg + _ar1(rng, n),
        )
        baseline, _ = _median_seconds(lambda m=measured, r=reference: compare(m, r), args.repeats)
        seconds, d = _median_seconds(
            lambda m=measured, r=reference, k=model: diagnose(m, r, camera, vehicle, scenario=scenario, model=k, jobs=args.jobs), args.repeats
        )
        out[f"with_scenario_{model}"] = {
            "hidden": {effect: value},
            "jobs": args.jobs,
            "seconds": round(seconds, 1),
            "simulator_run_seconds": round(one_run, 3),
            "over_one_run": round(seconds / one_run),
            "compare_seconds": round(baseline, 3),
            "selected": [s.name for s in d.selected],
            "candidates": len(d.effects),
        }

    if args.cases:
        started = time.perf_counter()
        cases, score = run_benchmark(args.cases, args.seed, args.film_cases, jobs=args.jobs, two=args.two_effect_cases, three=args.three_effect_cases)
        score.pop("recovery")
        out["benchmark"] = score | {
            "seconds": round(time.perf_counter() - started, 1),
            "case_list": [{k: v for k, v in c.as_dict().items() if k != "params"} for c in cases],
        }
    print(json.dumps(out, indent=2, default=float))


if __name__ == "__main__":
    main()

"""Simulator speed: one 4 s pa1 run per drogue model, and 1,000 dispersed runs vectorized.

    python benchmarks/bench_simulate.py [--runs 1000]

Baselines measured in the same run: real time (the 4 s the run covers) and the
scalar path looped over runs (what the vectorized Monte Carlo replaces).
Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from drogue.scenario import Dispersion, disperse, load_scenario  # noqa: E402
from drogue.simulate import MODELS, monte_carlo, simulate  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    scenario = load_scenario("pa1")
    simulate(scenario, "legacy")  # imports and first-call costs out of the way
    report: dict = {"scenario": "pa1", "duration_s": scenario.duration_s, "step_s": scenario.step_s, "single_run": {}, "monte_carlo": {}}
    for model in MODELS:
        times = []
        for _ in range(args.repeats):
            started = time.perf_counter()
            simulate(scenario, model)
            times.append(time.perf_counter() - started)
        median = statistics.median(times)
        report["single_run"][model] = {
            "median_ms": round(1000 * median, 1),
            "min_ms": round(1000 * min(times), 1),
            "faster_than_real_time": round(scenario.duration_s / median, 1),
        }
    dispersions = [
        Dispersion("chutes.0.cds_m2", "normal", 1.0),
        Dispersion("chutes.1.cds_m2", "normal", 1.0),
        Dispersion("capsule.mass_kg", "normal_fraction", 0.02),
        Dispersion("initial.body_rates_deg_s.2", "uniform", -10, 10),
    ]
    started = time.perf_counter()
    runs = disperse(scenario, dispersions, args.runs, 1)
    dispersing = time.perf_counter() - started
    for model in ("legacy", "two_body"):
        started = time.perf_counter()
        mc = monte_carlo(runs, model)
        vectorized = time.perf_counter() - started
        sample = runs[:50]
        started = time.perf_counter()
        for run in sample:
            simulate(run, model)
        looped_per_run = (time.perf_counter() - started) / len(sample)
        report["monte_carlo"][model] = {
            "runs": args.runs,
            "seconds_1_process": round(vectorized, 2),
            "dispersing_s": round(dispersing, 2),
            "ms_per_run": round(1000 * vectorized / args.runs, 2),
            "scalar_loop_ms_per_run": round(1000 * looped_per_run, 1),
            "vectorized_speedup": round(looped_per_run * args.runs / vectorized, 1),
            "diverged": len(mc.diverged),
        }
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()

"""Simulator speed: the compiled kernel against the pure-Python simulator it replaced, in the same run.

    python benchmarks/bench_simulate.py [--runs 10000] [--repeats 200]

Figures (each a median over ``--repeats``, after the first call):

- one 4 s ``pa1`` run per drogue model, through :func:`drogue.simulate.simulate`;
- a batch of 8 runs against one run (``monte_carlo`` of 8 over ``simulate`` of 1: no overhead is 8);
- ``--runs`` dispersed legacy runs through :func:`drogue.simulate.monte_carlo` on every core, keeping
  what a Monte Carlo run file needs (``MONTE_CARLO_FIELDS``, as ``drogue simulate --monte-carlo`` does)
  and every field (dispersing them is timed apart: it validates each scenario);
- the start-up: ``import drogue``, and the first run in a fresh process from numba's cache and with
  an empty cache (the compile), each in its own subprocess.

Baseline in the same run: the simulator before it was compiled (``tests/simulate/oracle.py``: the same
equations on Python floats and numpy arrays, scipy's splines), one run per model and a 1,000-run
lockstep batch. Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))
sys.path.insert(0, str(ROOT / "tests" / "simulate"))

import oracle  # noqa: E402

from drogue.scenario import Dispersion, disperse, load_scenario  # noqa: E402
from drogue.simulate import MODELS, MONTE_CARLO_FIELDS, monte_carlo, simulate  # noqa: E402

DISPERSIONS = [
    Dispersion("chutes.0.cds_m2", "normal", 1.0),
    Dispersion("chutes.1.cds_m2", "normal", 1.0),
    Dispersion("capsule.mass_kg", "normal_fraction", 0.02),
    Dispersion("initial.body_rates_deg_s.2", "uniform", -10, 10),
]


def _median_s(call, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        call()
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def _in_a_fresh_process(code: str, env: dict | None = None) -> float:
    """Seconds the code takes in a new interpreter (its own clock, after the interpreter started)."""
    timed = f"import time\nstarted = time.perf_counter()\n{code}\nprint(time.perf_counter() - started)\n"
    done = subprocess.run([sys.executable, "-c", timed], capture_output=True, text=True, check=True, env={**os.environ, **(env or {})})
    return float(done.stdout.split()[-1])


def start_up() -> dict:
    first_run = "from drogue.scenario import load_scenario\nfrom drogue.simulate import simulate\nsimulate(load_scenario('pa1'))"
    with tempfile.TemporaryDirectory() as empty:
        compiled = _in_a_fresh_process(first_run, {"NUMBA_CACHE_DIR": empty})
        cached = _in_a_fresh_process(first_run, {"NUMBA_CACHE_DIR": empty})
    return {
        "import_drogue_s": round(_in_a_fresh_process("import drogue"), 4),
        "import_drogue_api_s": round(_in_a_fresh_process("import drogue.api"), 3),
        "first_run_empty_cache_s": round(compiled, 2),
        "first_run_from_cache_s": round(cached, 2),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--runs", type=int, default=10000)
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--no-start-up", action="store_true", help="skip the subprocess start-up figures (a compile: ~30 s)")
    args = parser.parse_args()
    scenario = load_scenario("pa1")
    simulate(scenario, "legacy")  # the kernel loaded (or compiled) before any clock
    report: dict = {"scenario": "pa1", "duration_s": scenario.duration_s, "step_s": scenario.step_s, "cores": len(os.sched_getaffinity(0))}
    report["single_run"] = {}
    for model in MODELS:
        compiled = _median_s(lambda model=model: simulate(scenario, model), args.repeats)
        python = _median_s(lambda model=model: oracle.fly([scenario], model), 7)
        report["single_run"][model] = {
            "ms": round(1000 * compiled, 3),
            "pure_python_ms": round(1000 * python, 1),
            "speedup": round(python / compiled, 1),
        }
    runs = disperse(scenario, DISPERSIONS, max(args.runs, 1000), 1)
    one = _median_s(lambda: monte_carlo(runs[:1], "legacy"), args.repeats)
    eight = _median_s(lambda: monte_carlo(runs[:8], "legacy"), max(20, args.repeats // 4))
    report["batch_of_8_over_one_run"] = round(eight / one, 2)
    started = time.perf_counter()
    runs = disperse(scenario, DISPERSIONS, args.runs, 1)
    dispersing = time.perf_counter() - started
    many = _median_s(lambda: monte_carlo(runs, "legacy", fields=MONTE_CARLO_FIELDS), 5)
    every_field = _median_s(lambda: monte_carlo(runs, "legacy"), 3)
    lockstep_ms = 1000 * _median_s(lambda: oracle.fly(runs[:1000], "legacy"), 1) / 1000
    report["monte_carlo"] = {
        "runs": args.runs,
        "seconds": round(many, 2),
        "fields": "MONTE_CARLO_FIELDS (a Monte Carlo run file's)",
        "every_field_seconds": round(every_field, 2),
        "ms_per_run": round(1000 * many / args.runs, 3),
        "dispersing_s": round(dispersing, 2),
        "pure_python_lockstep_ms_per_run": round(lockstep_ms, 2),
        "speedup": round(lockstep_ms / (1000 * many / args.runs), 1),
    }
    two_body = _median_s(lambda: monte_carlo(runs[:1000], "two_body"), 3)
    report["monte_carlo"]["two_body_1000_runs_s"] = round(two_body, 3)
    if not args.no_start_up:
        report["start_up"] = start_up()
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()

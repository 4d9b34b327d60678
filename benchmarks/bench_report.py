"""The film-to-report chain closed on itself, and the report's speed.

    python benchmarks/bench_report.py [--frames 700] [--runs 1000] [--repeats 3] [--work DIR]

1. A "true" flight: the pa1 scenario (legacy model) from a start it does not have.
2. A film of it: ``drogue synth`` renders the flight's per-chute angles (pa1 look,
   700 frames from the paper's "drogues in view"), the canopies spread +-6 deg in yaw as
   a cluster's are (the simulator does not spread them; a symmetric spread in yaw leaves
   the effective drogue exactly as flown).
3. ``track`` measures the film; ``drogue simulate --match`` starts the simulator from
   the tracked run's first 0.5 s (legacy and two_body; a 1000-run Monte Carlo around it).
4. ``compare``: the tracked run against the matched legacy flight, the true flight and
   the matched two_body flight. Against the legacy flight, whose physics made the film,
   the lag and bias must come out near 0 within their uncertainty; against two_body, the
   model the paper says damps too little, the gap shows.
5. ``drogue report`` with the matched simulation and the Monte Carlo, timed (median of
   ``--repeats``), against the time to read its inputs (the same run files) in the same run.

Prints JSON. Figures are ground truth: the true flight's start and angles.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import numpy as np  # noqa: E402

from drogue import api, synth  # noqa: E402
from drogue.scenario import disperse, read_dispersions  # noqa: E402

TRUE_START = ["initial.drogue_pitch_deg=40", "initial.drogue_yaw_deg=4", "initial.body_rates_deg_s=[0, 15, 95]"]
FILM_START = "01:39:31.355"
SYNC = "BET=film+11:20:54.890"
SPLAY_DEG = 6.0


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=700)
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seed", type=int, default=7)
    parser.add_argument("--work", type=Path, default=None, help="keep the films and run files here")
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="bench_report_"))
    work.mkdir(parents=True, exist_ok=True)
    out: dict = {"frames": args.frames, "work": str(work)}

    truth_scenario = api.load_scenario("pa1", TRUE_START)
    truth = api.simulate(truth_scenario, "legacy")
    camera, vehicle = api.load_camera(), api.load_vehicle()
    # the simulator's two legacy drogues pull along almost the same line; a cluster's canopies spread apart. The film
    # spreads them +-SPLAY_DEG in yaw (the chute attached further along +y_B to +yaw), which leaves the effective drogue,
    # the normalized mean direction, exactly as flown
    side = np.sign([c.attach_point_m[1] for c in vehicle.chutes])[:, None]
    series = truth.series()
    flown = api.AngleSeries(series.bet_s, series.pitch_deg, series.yaw_deg + SPLAY_DEG * side, series.chute_names, "true flight")
    truth_csv = work / "truth_flight.csv"
    flown.table().to_csv(truth_csv, index=False, float_format="%.9f")

    film = work / "film.mov"
    started = time.perf_counter()
    spec = synth.SynthSpec(
        preset="pa1", frames=args.frames, seed=args.seed, clock=synth.FilmClock(200.0, api.parse_clock(FILM_START), api.parse_clock("11:20:54.890"))
    )
    planned = synth.plan_film(spec, camera, vehicle, api.read_angle_series(truth_csv))
    synth.write_film(planned, film)
    out["render_s"] = round(time.perf_counter() - started, 1)

    sync = api.resolve_sync([api.parse_offset(SYNC)], 200.0)
    run = work / "film.mcap"
    started = time.perf_counter()
    _, angles = api.track_film(film, run, camera, vehicle, sync, api.TrackOptions(film_start_s=api.parse_clock(FILM_START)))
    out["track_s"] = round(time.perf_counter() - started, 1)
    tracked = angles.series(str(run))
    true_at_frames = planned.truth
    error = tracked.effective_pitch_deg - true_at_frames.pitch_deg.to_numpy()
    out["tracked_effective_pitch_rms_error_deg"] = round(float(np.sqrt(np.nanmean(error**2))), 4)

    flights = {}
    for model in ("legacy", "two_body"):
        scenario, match = api.match_start(api.load_scenario("pa1"), tracked, model)
        flight = api.simulate(scenario, model)
        path = work / f"sim_{model}.mcap"
        api.write_sim_run(path, flight, scenario, api.provenance(), {"match": match.as_dict()})
        flights[model] = (scenario, match, flight, path)
    scenario, match, _, _ = flights["legacy"]
    first = int(np.argmin(np.abs(truth.bet_s - match.bet_start_s)))
    out["match_legacy"] = {
        "true_body_rates_at_film_start_deg_s": [round(float(v), 3) for v in truth.body_rates_deg_s[:, first]],
        "matched": {k: match.matched[k] for k in ("bet_s", "drogue_pitch_deg", "drogue_yaw_deg", "roll_deg", "body_rates_deg_s")},
        "roll_fitted": match.roll_fitted,
        "carried_s": match.carried_s,
        "residual_rms_deg": match.residual_rms_deg,
        "samples": match.samples,
    }
    dispersions = work / "dispersions.yaml"
    dispersions.write_text(
        "format: drogue.dispersions/1\nseed: 1\ndispersions:\n  chutes.0.cds_m2: {normal_fraction: 0.05}\n"
        "  chutes.1.cds_m2: {normal_fraction: 0.05}\n  aero.cmq_factor: {uniform: [-0.5, 0.5]}\n"
    )
    items, seed = read_dispersions(dispersions)
    started = time.perf_counter()
    mc = api.monte_carlo(disperse(scenario, items, args.runs, seed), "legacy")
    mc_path = work / "mc.mcap"
    api.write_monte_carlo_run(mc_path, mc, scenario, api.provenance())
    out["monte_carlo_s"] = round(time.perf_counter() - started, 2)

    def shifts(comparison) -> dict:
        return {
            axis: {
                "lag_s": round(a.lag_s, 5),
                "lag_sigma_s": round(a.lag_sigma_s, 5),
                "bias_deg": round(a.bias_deg, 4),
                "bias_sigma_deg": round(a.bias_sigma_deg, 4),
                "rms_before_deg": round(a.rms_before_deg, 4),
                "rms_after_deg": round(a.rms_after_deg, 4),
                "amplitude_ratio": round(a.amplitude_ratio, 4),
            }
            for axis, a in comparison.axes.items()
        }

    out["compare"] = {
        "tracked_vs_matched_legacy": shifts(api.compare(tracked, flights["legacy"][2].series())),
        "tracked_vs_true_flight": shifts(api.compare(tracked, truth.series())),
        "tracked_vs_matched_two_body": shifts(api.compare(tracked, flights["two_body"][2].series())),
    }
    damping = {}
    for name, series in (
        ("tracked", tracked),
        ("matched legacy", flights["legacy"][2].series()),
        ("matched two_body", flights["two_body"][2].series()),
        ("true flight", truth.series()),
    ):
        inside = (series.bet_s >= tracked.bet_s[0]) & (series.bet_s <= tracked.bet_s[-1])
        fit = api.fit_oscillation(series.bet_s[inside], series.effective_pitch_deg[inside])
        damping[name] = {"period_s": round(fit.period_s, 4), "damping_ratio": round(fit.damping_ratio, 4)}
    out["effective_pitch_oscillation"] = damping

    sims = [str(flights["legacy"][3]), str(mc_path)]
    reading, building, writing = [], [], []
    for k in range(args.repeats):
        started = time.perf_counter()
        for path in [run, *sims]:
            api.read_run(path)
            api.read_angle_series(path)
        reading.append(time.perf_counter() - started)
        started = time.perf_counter()
        report = api.build_report(run, sims=sims)
        building.append(time.perf_counter() - started)
        started = time.perf_counter()
        api.write_report(report, work / f"report_{k}")
        writing.append(time.perf_counter() - started)
    total = [b + w for b, w in zip(building, writing)]
    out["report"] = {
        "inputs": ["tracked run", "matched legacy simulation", f"{args.runs}-run Monte Carlo"],
        "seconds_median": round(statistics.median(total), 2),
        "seconds_range": [round(min(total), 2), round(max(total), 2)],
        "build_s_median": round(statistics.median(building), 2),
        "write_s_median": round(statistics.median(writing), 2),
        "reading_inputs_s_median": round(statistics.median(reading), 2),
        "report_over_reading": round(statistics.median(total) / statistics.median(reading), 1),
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()

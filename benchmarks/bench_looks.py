"""Tracking across film looks: the development and held-out appearance families, scored against their truth.

    python benchmarks/bench_looks.py [--split dev|held-out|all] [--families NAME ...] [--films 3] [--frames 120]
                                     [--preset pa1|harsh] [--first-seed 1] [--jobs 2] [--json OUT.json]

For each family (``drogue.synth.LOOK_FAMILIES``; the split is fixed there) renders ``--films``
films with ``drogue synth --look FAMILY`` at the preset's noise (seeds from ``--first-seed``),
tracks each by itself (no ``--init``; with the vehicle file the film's look writes), and scores
every sample against the truth:

  started    : both drogues found on the first frame by themselves (a film that does not start scores nothing else)
  rms / max  : vent error over the samples reported where the vent is in view and not hidden, px
  measured   : share of the frames where the truth shows the vent (in view, not hidden) that are measured
  hidden     : samples reported as measured where the vent is out of view or hidden (must be 0)
  swaps      : samples nearer the other chute's vent than their own
  coverage   : share of the measured samples whose error is within 2.45 sigma (the 95 % radius of a
               2-D Gaussian of that sigma per axis)
  effective  : effective-angle RMS (pitch and yaw pooled) over the frames where both are measured, deg
  speed      : end-to-end track_film frames/s over decode-only (cv2.VideoCapture.read) frames/s of the same
               file just before, in the same process (with --jobs 2 both run beside another film's job), and
               the tracking thread's CPU per frame

Prints a table per family and split, and writes every film's figures as JSON with ``--json``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from drogue import sync as sync_stage  # noqa: E402
from drogue import synth  # noqa: E402
from drogue.calibration import load_camera  # noqa: E402
from drogue.errors import DrogueError  # noqa: E402
from drogue.tracking.frames.video import decode_only_throughput  # noqa: E402
from drogue.tracking.pipeline import TrackOptions, track_film  # noqa: E402
from drogue.vehicle import load_vehicle  # noqa: E402
from score import score_chute  # noqa: E402

SYNC = "BET=film+11:20:54.890"
COVERAGE_RADIUS = 2.45  # sigma: 95 % of a 2-D Gaussian with that sigma per axis


def film_figures(family: str, seed: int, preset: str, frames: int) -> dict:
    """Render one film of the family, track it by itself, score it against its truth."""
    camera, vehicle = load_camera(), load_vehicle()
    spec = synth.SynthSpec(preset=preset, frames=frames, seed=seed, look=family, allow_out_of_frame=True)
    film = synth.plan_film(spec, camera, vehicle)
    truth = film.truth
    result: dict = {
        "family": family,
        "seed": seed,
        "preset": preset,
        "frames": frames,
        "canopy_px": float(truth.chute1_diameter_px.median()),
        "colour": film.look.colour,
    }
    sync = sync_stage.resolve([sync_stage.parse_offset(SYNC)], 200.0)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "film.mov"
        synth.write_film(film, path)
        # speed against the same-run baseline: decode-only throughput of the same file, just before
        result["decode_only_fps"] = decode_only_throughput(path)
        started, cpu_started = time.perf_counter(), time.thread_time()
        try:
            track, angles = track_film(
                path, Path(tmp) / "run.mcap", camera, film.vehicle, sync, TrackOptions(film_start_s=float(truth.film_time_s[0]), image_every=0)
            )
        except DrogueError as exc:
            return {**result, "started": False, "error": str(exc)}
        result["end_to_end_fps"] = frames / (time.perf_counter() - started)
        result["tracking_cpu_ms_per_frame"] = 1000 * (time.thread_time() - cpu_started) / frames
        result["speed_ratio"] = result["end_to_end_fps"] / result["decode_only_fps"]
    result["started"] = True
    names = list(track.chute_names)
    for c, name in enumerate(names):
        measured = track.measured[c]
        u = np.where(measured, track.u_px[c], np.nan)
        v = np.where(measured, track.v_px[c], np.nan)
        score = score_chute(truth, name, u, v, other=names[1 - c])
        visible = truth[f"{name}_vent_in_frame"].to_numpy() & ~truth[f"{name}_occluded"].to_numpy()
        ok = measured & visible
        error = np.hypot(track.u_px[c] - truth[f"{name}_u_px"] - truth.weave_dx_px, track.v_px[c] - truth[f"{name}_v_px"] - truth.weave_dy_px)
        sigma = track.sigma_px[c]
        score["coverage"] = float(np.mean(error[ok] < COVERAGE_RADIUS * sigma[ok])) if ok.any() else None
        score["measured_share"] = float(ok.sum() / max(1, visible.sum()))
        score["first_frame_px"] = float(error[0]) if measured[0] else None
        result[name] = score
    both = track.measured.all(axis=0)
    errors = [(getattr(angles, f"effective_{axis}_deg") - truth[f"{axis}_deg"].to_numpy())[both] for axis in ("pitch", "yaw")]
    pooled = np.concatenate(errors)
    result["effective_rms_deg"] = float(np.sqrt(np.mean(pooled**2))) if pooled.size else None
    return result


def _worker(job: tuple[str, int, str, int]) -> dict:
    started = time.perf_counter()
    figures = film_figures(*job)
    figures["seconds"] = round(time.perf_counter() - started, 1)
    print(f"  {figures['family']:<13} seed {figures['seed']:>4}: " + _one_line(figures), file=sys.stderr, flush=True)
    return figures


def _one_line(f: dict) -> str:
    if not f["started"]:
        return f"did not start ({f['error'][:80]})"
    chutes = [k for k in f if isinstance(f[k], dict)]
    parts = []
    for name in chutes:
        s = f[name]
        rms = "-" if s["rms_px"] is None else f"{s['rms_px']:.3f}"
        mx = "-" if s["max_px"] is None else f"{s['max_px']:.2f}"
        cov = "-" if s["coverage"] is None else f"{s['coverage']:.2f}"
        parts.append(
            f"{name} {rms}/{mx} px, measured {s['measured_share']:.2f}, cover {cov}, "
            f"swaps {s['identity_swaps']}, hidden {s['reported_while_out_of_view']}"
        )
    eff = "-" if f["effective_rms_deg"] is None else f"{f['effective_rms_deg']:.4f}"
    return "; ".join(parts) + (
        f"; effective {eff} deg ({f['canopy_px']:.0f} px canopies, {'colour' if f['colour'] else 'mono'}); {f['speed_ratio']:.2f} of decode-only"
    )


def summarize(films: list[dict]) -> dict:
    """Per-family aggregates: the share of films started, the worst and median figures over the started ones."""
    started = [f for f in films if f["started"]]
    out: dict = {"films": len(films), "started_share": len(started) / max(1, len(films))}
    chute_scores = [f[k] for f in started for k in f if isinstance(f[k], dict)]
    rms = [s["rms_px"] for s in chute_scores if s["rms_px"] is not None]
    if rms:
        out["rms_px_median"] = float(np.median(rms))
        out["rms_px_worst"] = float(np.max(rms))
        out["max_px_worst"] = float(np.max([s["max_px"] for s in chute_scores if s["max_px"] is not None]))
        out["measured_share_worst"] = float(np.min([s["measured_share"] for s in chute_scores]))
        out["measured_share_mean"] = float(np.mean([s["measured_share"] for s in chute_scores]))
        coverage = [s["coverage"] for s in chute_scores if s["coverage"] is not None]
        out["coverage_min"], out["coverage_median"] = float(np.min(coverage)), float(np.median(coverage))
        out["swaps"] = int(sum(s["identity_swaps"] for s in chute_scores))
        out["hidden"] = int(sum(s["reported_while_out_of_view"] for s in chute_scores))
        effective = [f["effective_rms_deg"] for f in started if f["effective_rms_deg"] is not None]
        out["effective_rms_deg_worst"] = float(np.max(effective)) if effective else None
        out["speed_ratio_worst"] = float(np.min([f["speed_ratio"] for f in started]))
        out["speed_ratio_median"] = float(np.median([f["speed_ratio"] for f in started]))
        out["tracking_cpu_ms_worst"] = float(np.max([f["tracking_cpu_ms_per_frame"] for f in started]))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--split", choices=["dev", "held-out", "all"], default="dev")
    parser.add_argument("--families", nargs="*", default=None, help="Families to run (default: the split's)")
    parser.add_argument("--films", type=int, default=3, help="Films per family")
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--preset", choices=["pa1", "harsh"], default="pa1", help="The noise grade (grain, blur, weave) and motion")
    parser.add_argument("--first-seed", type=int, default=1)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--json", type=Path, default=None)
    args = parser.parse_args()
    families = args.families or [f.name for f in synth.LOOK_FAMILIES.values() if args.split == "all" or f.held_out == (args.split == "held-out")]
    jobs = [(family, args.first_seed + i, args.preset, args.frames) for family in families for i in range(args.films)]
    started = time.perf_counter()
    with mp.get_context("spawn").Pool(args.jobs) as pool:
        films = pool.map(_worker, jobs, chunksize=1)
    report = {"preset": args.preset, "frames": args.frames, "seconds": round(time.perf_counter() - started, 1), "families": {}, "films": films}
    for family in families:
        report["families"][family] = {"held_out": synth.LOOK_FAMILIES[family].held_out, **summarize([f for f in films if f["family"] == family])}
    for split, held in (("dev", False), ("held-out", True)):
        chosen = [f for f in films if synth.LOOK_FAMILIES[f["family"]].held_out == held]
        if chosen:
            report[split] = summarize(chosen)
    if args.json:
        args.json.write_text(json.dumps(report, indent=1))
    print(json.dumps({k: v for k, v in report.items() if k != "films"}, indent=1))


if __name__ == "__main__":
    main()

"""Tracking accuracy, speed and memory on synthetic films, against their truth and same-run baselines.

    python benchmarks/bench_track.py [--frames 700] [--presets pa1 harsh] [--repeats 3] [--peers /tmp/peers/bin/python]
                                     [--load-sweep 0 0.8 1.6 2.4]

For each preset: renders a film with `drogue synth` (in a temporary folder), then
  accuracy : drogue's track (both undistortion modes) scored against the truth
  speed    : end-to-end `track_film` frames/s over decode-only frames/s of the same file, same run
             (median of --repeats runs, each against the decode-only runs either side of it);
             the CPU per frame of the tracking (its thread) and of decoding; and the same ratio for a
             consumer of `FilmReader` that only burns the tracking's CPU per frame (what a tracker
             that occupies its thread that long can reach on this machine; --load-sweep: at given loads)
  memory   : peak RSS of a child process tracking the film (streaming: not holding the film)
  peers    : OpenCV CSRT and KCF in their own environment (if --peers gives its python), scored the same way
Prints one JSON document.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).parent))
from drogue import sync as sync_stage  # noqa: E402
from drogue import synth  # noqa: E402
from drogue.calibration import load_camera  # noqa: E402
from drogue.errors import DrogueError  # noqa: E402
from drogue.tracking.frames.video import FilmReader, decode_only_throughput, probe  # noqa: E402
from drogue.tracking.pipeline import TrackOptions, track_film  # noqa: E402
from drogue.vehicle import load_vehicle  # noqa: E402
from score import score_chute  # noqa: E402

SYNC = "BET=film+11:20:54.890"
#: ``--no-weave``: track without registering the gate weave (the A/B of docs/tracking.md's weave section).
REGISTER_WEAVE = True


def track_and_score(film: Path, truth: pd.DataFrame, out: Path, undistort: str) -> dict:
    camera, vehicle = load_camera(), load_vehicle()
    sync = sync_stage.resolve([sync_stage.parse_offset(SYNC)], 200.0)
    started, cpu_started = time.perf_counter(), time.thread_time()
    options = TrackOptions(film_start_s=float(truth.film_time_s[0]), undistort=undistort, register_weave=REGISTER_WEAVE)
    track, angles = track_film(film, out, camera, vehicle, sync, options)
    fps = track.frame.size / (time.perf_counter() - started)
    # the tracking's own CPU: track_film's thread (the decoder runs in FilmReader's thread)
    tracking_cpu_ms = 1000 * (time.thread_time() - cpu_started) / track.frame.size
    names = list(track.chute_names)
    result: dict = {"undistort": undistort, "end_to_end_fps": fps, "tracking_cpu_ms_per_frame": tracking_cpu_ms}
    for c, name in enumerate(names):
        measured = track.measured[c]
        u = np.where(measured, track.u_px[c], np.nan)
        v = np.where(measured, track.v_px[c], np.nan)
        result[name] = score_chute(truth, name, u, v, other=names[1 - c])
        ok = measured & truth[f"{name}_vent_in_frame"].to_numpy()
        for axis in ("pitch", "yaw"):
            err = (getattr(angles, f"{axis}_deg")[c] - truth[f"{name}_{axis}_deg"].to_numpy())[ok]
            result[name][f"{axis}_rms_deg"] = float(np.sqrt(np.mean(err**2))) if err.size else None
        result[name]["fb_max_px"] = float(np.nanmax(track.fb_error_px[c])) if np.isfinite(track.fb_error_px[c]).any() else None
        result[name]["attach_correction_mean_deg"] = float(np.nanmean(angles.attach_correction_deg[c]))
    both = track.measured.all(axis=0)
    for axis in ("pitch", "yaw"):
        err = (getattr(angles, f"effective_{axis}_deg") - truth[f"{axis}_deg"].to_numpy())[both]
        result[f"effective_{axis}_rms_deg"] = float(np.sqrt(np.mean(err**2)))
    return result


def decode_only(film: Path) -> tuple[float, float]:
    """Decode-only frames/s of the film and its CPU (all threads) per frame, ms."""
    frames = probe(film).frame_count
    cpu_started = time.process_time()
    fps = decode_only_throughput(film)
    return fps, 1000 * (time.process_time() - cpu_started) / frames


def cpu_load_only_fps(film: Path, cpu_ms_per_frame: float) -> float:
    """Frames/s of a consumer of FilmReader that does nothing but burn ``cpu_ms_per_frame`` of its thread's CPU per frame."""
    started = time.perf_counter()
    frames = 0
    for _ in FilmReader(film):
        frames += 1
        until = time.thread_time() + cpu_ms_per_frame / 1000
        while time.thread_time() < until:
            pass
    return frames / (time.perf_counter() - started)


def peak_rss_mb(film: Path, truth: pd.DataFrame, out: Path) -> float:
    code = (
        "import sys; from drogue.calibration import load_camera; from drogue.vehicle import load_vehicle;"
        "from drogue import sync as s; from drogue.tracking.pipeline import TrackOptions, track_film;"
        f"track_film({str(film)!r}, {str(out)!r}, load_camera(), load_vehicle(), s.resolve([s.parse_offset({SYNC!r})], 200.0),"
        f" TrackOptions(film_start_s={float(truth.film_time_s[0])!r}, register_weave={REGISTER_WEAVE!r}));"
        # VmHWM, not ru_maxrss: Linux carries ru_maxrss over exec from the (large) parent
        "print([l.split()[1] for l in open('/proc/self/status') if l.startswith('VmHWM')][0])"
    )
    out_text = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    return int(out_text.strip().splitlines()[-1]) / 1024


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=700)
    parser.add_argument("--presets", nargs="+", default=["pa1", "harsh"])
    parser.add_argument("--seed", type=int, default=7, help="synthetic film seed (grain, texture; the motion is the preset's)")
    parser.add_argument("--repeats", type=int, default=3, help="end-to-end runs per preset (the ratio is their median)")
    parser.add_argument("--no-weave", action="store_true", help="track without registering the gate weave")
    parser.add_argument("--peers", default=None, help="python of an environment with opencv-contrib (see bench_peers.py)")
    parser.add_argument(
        "--load-sweep",
        type=float,
        nargs="*",
        default=[],
        metavar="MS",
        help="also: the ratio a CPU-load-only consumer reaches at each of these CPU ms per frame (the budget a tracker has here)",
    )
    args = parser.parse_args()
    global REGISTER_WEAVE
    REGISTER_WEAVE = not args.no_weave
    camera, vehicle = load_camera(), load_vehicle()
    report = {"frames": args.frames, "presets": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for preset in args.presets:
            film_path = Path(tmp) / f"{preset}.mov"
            film = synth.plan_film(synth.SynthSpec(preset=preset, frames=args.frames, seed=args.seed), camera, vehicle)
            synth.write_film(film, film_path)
            truth = film.truth
            truth_csv = Path(tmp) / f"{preset}.truth.csv"
            truth.to_csv(truth_csv, index=False)
            # the machine's speed drifts by tens of percent within a minute: each end-to-end run is
            # divided by the mean of the decode-only runs just before and after it, and the median
            # of the repetitions is reported with their range
            # (and so is each run of the CPU-load-only consumer, interleaved with them)
            decode = [decode_only(film_path)]
            runs, loads = [], []
            try:
                for _ in range(args.repeats):
                    runs.append(track_and_score(film_path, truth, Path(tmp) / "p.mcap", "points"))
                    decode.append(decode_only(film_path))
                    loads.append(cpu_load_only_fps(film_path, runs[-1]["tracking_cpu_ms_per_frame"]))
                    decode.append(decode_only(film_path))
            except DrogueError as exc:  # a render drogue cannot start on is a result, not a crash
                report["presets"][preset] = {"points": {"undistort": "points", "error": str(exc)}}
                continue
            fps = [d[0] for d in decode]
            ratios = [r["end_to_end_fps"] / np.mean(fps[2 * i : 2 * i + 2]) for i, r in enumerate(runs)]
            load_ratios = [load / np.mean(fps[2 * i + 1 : 2 * i + 3]) for i, load in enumerate(loads)]
            entry: dict = {"decode_only_fps": fps, "points": runs[0], "end_to_end_fps": [r["end_to_end_fps"] for r in runs]}
            entry["end_to_end_over_decode_only"] = float(np.median(ratios))
            entry["end_to_end_over_decode_only_range"] = [float(min(ratios)), float(max(ratios))]
            entry["tracking_cpu_ms_per_frame"] = [r["tracking_cpu_ms_per_frame"] for r in runs]
            entry["decode_only_cpu_ms_per_frame"] = [d[1] for d in decode]
            entry["cpu_load_only_over_decode_only"] = float(np.median(load_ratios))
            entry["cpu_load_only_over_decode_only_range"] = [float(min(load_ratios)), float(max(load_ratios))]
            if args.load_sweep:
                entry["cpu_load_sweep"] = {}
                for load_ms in args.load_sweep:
                    sweep = []
                    for _ in range(args.repeats):
                        before = decode_only(film_path)[0]
                        fps_load = cpu_load_only_fps(film_path, load_ms)
                        sweep.append(fps_load / np.mean([before, decode_only(film_path)[0]]))
                    entry["cpu_load_sweep"][f"{load_ms:g} ms"] = {"median": float(np.median(sweep)), "range": [float(min(sweep)), float(max(sweep))]}
            try:
                entry["frames_mode"] = track_and_score(film_path, truth, Path(tmp) / "f.mcap", "frames")
            except DrogueError as exc:
                entry["frames_mode"] = {"undistort": "frames", "error": str(exc)}
            entry["peak_rss_mb"] = peak_rss_mb(film_path, truth, Path(tmp) / "m.mcap")
            if args.peers:
                lines = subprocess.run(
                    [args.peers, str(Path(__file__).parent / "bench_peers.py"), str(film_path), str(truth_csv)],
                    capture_output=True,
                    text=True,
                    check=True,
                ).stdout.splitlines()
                entry["peers"] = [json.loads(line) for line in lines if line.startswith("{")]
                for peer in entry["peers"]:
                    # drogue's tracking cost alone is not separable from decoding here: compare its median
                    # end-to-end rate (decoding included) with the peer's tracking alone
                    peer["drogue_end_to_end_over_peer_tracking_only"] = float(np.median(entry["end_to_end_fps"])) / peer["tracking_fps"]
            report["presets"][preset] = entry
    print(json.dumps(report, indent=1, default=float))


if __name__ == "__main__":
    main()

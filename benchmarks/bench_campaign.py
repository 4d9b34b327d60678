"""Campaign throughput against the number of workers on this machine, and the cost of a task.

    python benchmarks/bench_campaign.py [--films 6] [--runs 1000] [--tasks 200] [--work DIR]

1. Films: ``--films`` copies of the bundled sample (400 frames, 1920x1080), tracked
   - in this process, one after the other (the serial baseline, same run);
   - in a local pool of 2 processes (what ``track`` does without --scheduler);
   - on a Dask cluster of 1 and 2 worker processes on this machine (a ``LocalCluster``:
     a scheduler and workers as separate processes talking TCP, as on a real cluster),
     each worker under a nanny (``dask worker``'s default) and without one (``--no-nanny``).
   Each as films/s and frames/s, and against decode-only frames/s of the same file in the
   same run (``drogue.tracking.frames.video.decode_only_throughput``): how far decoding bounds it.
2. The cost of one task: ``--tasks`` trivial tasks (``abs``) through the pool and through
   the Dask cluster: milliseconds per task, beyond the work itself.
3. Monte Carlo: ``--runs`` dispersed pa1 runs, vectorized in this process (one batch, the
   baseline), in batches of 250 here, on 2 local processes, and on 2 Dask workers.

Every variant's numbers are checked equal to the baseline's (tracks and angles to the bit).
Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from drogue.calibration import default_camera_path  # noqa: E402
from drogue.campaign.tasks import FilmJob, track_task  # noqa: E402
from drogue.engine import run_tasks  # noqa: E402
from drogue.runfile import read_run  # noqa: E402
from drogue.tracking.frames.video import decode_only_throughput  # noqa: E402
from drogue.tracking.options import TrackOptions  # noqa: E402
from drogue.vehicle import default_vehicle_path  # noqa: E402

SAMPLE = Path(__file__).resolve().parents[1] / "videos" / "pa1_sample.mov"
OPTIONS = TrackOptions(
    init=None,
    undistort="points",
    image_every=10,
    image_scale=0.5,
    film_start_s=1 * 3600 + 39 * 60 + 31.355,
    fps=None,
    forward_backward=True,
    scale_calibration=False,
)
SYNC = ("BET=film+11:20:54.890",)


def _track(films: list[Path], out: Path, jobs: int = 1, scheduler: str | None = None) -> float:
    out.mkdir(parents=True, exist_ok=True)
    args = [(FilmJob(str(f), str(out), str(default_camera_path()), str(default_vehicle_path()), OPTIONS, SYNC, argv=("bench",)),) for f in films]
    started = time.perf_counter()
    outcomes = run_tasks(track_task, args, [str(f) for f in films], jobs=jobs, scheduler=scheduler)
    seconds = time.perf_counter() - started
    bad = [o.error or o.value.error for o in outcomes if o.error or o.value.error]
    if bad:
        raise SystemExit(f"tracking failed: {bad[0]}")
    return seconds


def _same(a: Path, b: Path) -> bool:
    ra, rb = read_run(a), read_run(b)
    return all(ra.frame(t).equals(rb.frame(t)) for t in ra.topics if t.startswith(("/track/", "/drogue/")))


def _overhead(tasks: int, jobs: int = 2, scheduler: str | None = None) -> float:
    inputs = [(-k,) for k in range(tasks)]
    run_tasks(abs, inputs[:4], [str(k) for k in range(4)], jobs=jobs, scheduler=scheduler)  # warm: workers started, imports done
    started = time.perf_counter()
    outcomes = run_tasks(abs, inputs, [str(k) for k in range(tasks)], jobs=jobs, scheduler=scheduler)
    assert [o.value for o in outcomes] == list(range(tasks))
    return (time.perf_counter() - started) / tasks * 1000


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--films", type=int, default=6)
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--tasks", type=int, default=200)
    parser.add_argument("--work", type=Path, default=None)
    a = parser.parse_args()
    from distributed import LocalCluster

    work = a.work or Path(tempfile.mkdtemp(prefix="bench_campaign_"))
    folder = work / "films"
    folder.mkdir(parents=True, exist_ok=True)
    films = []
    for k in range(a.films):
        films.append(folder / f"film{k:02d}.mov")
        shutil.copy(SAMPLE, films[-1])
    frames = 400 * a.films
    result: dict = {"films": a.films, "frames_per_film": 400, "tracking": {}, "task_overhead_ms": {}, "monte_carlo": {}}

    decode = decode_only_throughput(films[0])
    result["decode_only_frames_per_s"] = decode
    serial = _track(films, work / "serial")
    result["tracking"]["this process, serial"] = {"seconds": serial}
    result["tracking"]["process pool, 2"] = {"seconds": _track(films, work / "pool2", jobs=2)}
    from distributed import Worker

    for workers, nanny in ((1, True), (2, True), (1, False), (2, False)):
        name = f"dask, {workers} worker{'s' if workers > 1 else ''}" + ("" if nanny else ", no nanny")
        extra = {} if nanny else {"worker_class": Worker}
        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, dashboard_address=None, **extra) as cluster:
            sub = f"dask{workers}" + ("" if nanny else "n")
            result["tracking"][name] = {"seconds": _track(films, work / sub, scheduler=cluster.scheduler_address), "folder": sub}
            if workers == 2 and nanny:
                result["task_overhead_ms"]["dask, 2 workers"] = _overhead(a.tasks, scheduler=cluster.scheduler_address)
    result["task_overhead_ms"]["process pool, 2"] = _overhead(a.tasks, jobs=2)
    for row in result["tracking"].values():
        row["films_per_s"] = a.films / row["seconds"]
        row["frames_per_s"] = frames / row["seconds"]
        row["over_serial"] = serial / row["seconds"]
        row["over_decode_only"] = row["frames_per_s"] / decode
    folders = ["pool2"] + [row["folder"] for row in result["tracking"].values() if "folder" in row]
    result["identical_to_serial"] = all(_same(work / "serial" / f"{f.stem}.mcap", work / sub / f"{f.stem}.mcap") for sub in folders for f in films)

    from drogue.scenario import disperse, load_scenario, read_dispersions
    from drogue.simulate import monte_carlo, monte_carlo_batches

    dispersions = work / "dispersions.yaml"
    dispersions.write_text(
        "format: drogue.dispersions/1\nseed: 2\ndispersions:\n  chutes.0.cds_m2: {normal_fraction: 0.05}\n"
        "  aero.cmq_factor: {uniform: [-0.5, 0.5]}\n  initial.body_rates_deg_s.1: {normal: 5}\n"
    )
    items, seed = read_dispersions(dispersions)
    runs = disperse(load_scenario("pa1"), items, a.runs, seed)
    started = time.perf_counter()
    whole = monte_carlo(runs)
    baseline = time.perf_counter() - started
    result["monte_carlo"]["this process, one batch"] = {"seconds": baseline}
    variants = {"this process, batches of 250": {"jobs": 1}, "process pool, 2": {"jobs": 2}}
    same = True
    for name, kwargs in variants.items():
        started = time.perf_counter()
        batched = monte_carlo_batches(runs, **kwargs)
        result["monte_carlo"][name] = {"seconds": time.perf_counter() - started}
        same &= all(np.array_equal(whole.fields[k], batched.fields[k], equal_nan=True) for k in whole.fields)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster:
        monte_carlo_batches(runs[:8], batch_runs=4, scheduler=cluster.scheduler_address)  # warm the workers' imports
        started = time.perf_counter()
        batched = monte_carlo_batches(runs, scheduler=cluster.scheduler_address)
        result["monte_carlo"]["dask, 2 workers"] = {"seconds": time.perf_counter() - started}
        same &= all(np.array_equal(whole.fields[k], batched.fields[k], equal_nan=True) for k in whole.fields)
        same &= bool(pd.DataFrame.equals(whole.summary, batched.summary))
    for row in result["monte_carlo"].values():
        row["over_one_batch"] = baseline / row["seconds"]
    result["monte_carlo_identical"] = bool(same)
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()

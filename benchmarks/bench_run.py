"""``drogue run`` from a film to its diagnosed report: the first run stage by stage, and the same command again.

    python benchmarks/bench_run.py [--film videos/pa1_sample.mov] [--reference videos/pa1_sample.truth.csv]
    python benchmarks/bench_run.py --frames 4000      # a long film rendered first, as the sample was (its truth the reference)

Runs ``drogue run FILM --reference REF`` into a fresh temporary folder as a new process (the first run: every stage,
its seconds from the manifest), then the same command again three times (nothing changed: every stage reused; the
median). Baselines measured in the same run: the film decoded only (``decode_only_throughput``, what the tracker
cannot beat) and one simulator run of the scenario; the film's playback at 30 frames/s is the issue's yardstick.
Peak resident memory is measured too: the largest process's (the run or one of its diagnosis's workers, at its own peak),
and every process of the run summed (their proportional set sizes, a shared page counted once, sampled every 0.2 s
from /proc).
Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from drogue.run import read_manifest  # noqa: E402
from drogue.scenario import load_scenario  # noqa: E402
from drogue.simulate import simulate  # noqa: E402
from drogue.tracking.frames.video import decode_only_throughput, probe  # noqa: E402

#: The command as a new process that says, as it exits, its largest process's peak resident memory (itself or a worker).
_MEASURED = (
    "import atexit, resource, sys\n"
    "peak = lambda: max(resource.getrusage(w).ru_maxrss for w in (resource.RUSAGE_SELF, resource.RUSAGE_CHILDREN))\n"
    "atexit.register(lambda: sys.stderr.write(f'peak_kib={peak()}\\n'))\n"
    "from drogue.cli import main\n"
    "main()\n"
)
PEAK_KIB: list[int] = []


TREE_PEAK_MB: list[float] = []


def _tree_pss_mb(root: int) -> float:
    """The proportional set size of a process and every process under it, summed (Linux /proc: each shared page
    counted once over the processes that share it), MB."""
    children: dict[int, list[int]] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                children.setdefault(int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1]), []).append(int(entry.name))
            except (OSError, IndexError, ValueError):
                continue
    total_kib, todo = 0, [root]
    while todo:
        pid = todo.pop()
        try:
            rollup = Path(f"/proc/{pid}/smaps_rollup").read_text()
            total_kib += int(next(line.split()[1] for line in rollup.splitlines() if line.startswith("Pss:")))
        except (OSError, StopIteration, ValueError):
            pass
        todo += children.get(pid, [])
    return total_kib / 1024


def _drogue(*args: str) -> float:
    started = time.perf_counter()
    process = subprocess.Popen([sys.executable, "-c", _MEASURED, *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    peak, sampler_done = [0.0], threading.Event()

    def sample() -> None:
        while not sampler_done.wait(0.2):
            peak[0] = max(peak[0], _tree_pss_mb(process.pid))

    sampler = threading.Thread(target=sample, daemon=True)
    sampler.start()
    _, stderr = process.communicate()
    sampler_done.set()
    sampler.join()
    if process.returncode != 0:
        raise SystemExit(f"drogue {' '.join(args)} failed:\n{stderr}")
    PEAK_KIB.append(int(stderr.rsplit("peak_kib=", 1)[1].split()[0]))
    TREE_PEAK_MB.append(peak[0])
    return time.perf_counter() - started


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--film", type=Path, default=ROOT / "videos" / "pa1_sample.mov")
    parser.add_argument("--reference", type=Path, default=ROOT / "videos" / "pa1_sample.truth.csv")
    parser.add_argument("--frames", type=int, default=0, help="Render a pa1 film of this many frames (as the sample) and run that.")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as films:
        if args.frames:
            args.film = Path(films) / f"pa1_{args.frames}.mov"
            _drogue("synth", str(args.film), "--preset", "pa1", "--frames", str(args.frames), "--codec", "h264", "--crf", "23", "--workers", "2")
            args.reference = args.film.with_suffix(".truth.csv")
        _measure(args)


def _measure(args) -> None:
    frames = probe(args.film).frame_count
    decode_fps = decode_only_throughput(args.film)
    scenario = load_scenario("pa1")
    simulate(scenario)  # the kernel loaded
    started = time.perf_counter()
    simulate(scenario)
    one_run = time.perf_counter() - started
    with tempfile.TemporaryDirectory() as out:
        command = ("run", str(args.film), "--reference", str(args.reference), "--out", out, "--json")
        first = _drogue(*command)
        peak_mb, tree_mb = PEAK_KIB[-1] / 1024, TREE_PEAK_MB[-1]
        stages = {name: r.seconds for name, r in read_manifest(Path(out) / args.film.stem).stages.items()}
        again = statistics.median(_drogue(*command) for _ in range(3))
    playback = frames / 30.0
    print(
        json.dumps(
            {
                "film": str(args.film),
                "frames": frames,
                "playback_at_30_fps_s": round(playback, 1),
                "decode_only_s": round(frames / decode_fps, 2),
                "simulator_run_s": round(one_run, 4),
                "first_run_s": round(first, 1),
                "first_run_over_playback": round(first / playback, 2),
                "stages_s": {k: round(v, 1) for k, v in stages.items()},
                "again_s": round(again, 2),
                "largest_process_peak_mb": round(peak_mb),
                "all_processes_peak_mb": round(tree_mb),  # PSS sampled every 0.2 s, the run and its workers summed
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()

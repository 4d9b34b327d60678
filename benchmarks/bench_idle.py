"""What waiting for frames costs the tracking: its CPU per frame when it idles before each frame.

    python benchmarks/bench_idle.py [--frames 300] [--wait-ms 0 2 4] [--every 1] [--repeats 3]

Renders a `pa1` film, decodes it into memory once, then tracks those frames with
`track_film` (no decoder running) while the tracking thread sleeps --wait-ms before
every --every-th frame: the waits a tracker has end to end, without the decoder.
Reports the tracking thread's CPU per frame for each wait (median of --repeats runs,
interleaved) and its ratio to the shortest wait's in the same run. Prints one JSON document.

End to end the tracking thread waits 1.6-4 ms a frame for the decoder; if the CPU per
frame grows with the wait alone, what the tracking costs there is set by the machine's
idling (on a VM: the virtual CPU halts and its caches go cold), not by the decoder
sharing its cores. Holds the decoded film in memory: 6.2 MB a 1080p frame.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

from drogue import sync as sync_stage  # noqa: E402
from drogue import synth, track  # noqa: E402
from drogue.calibration import load_camera  # noqa: E402
from drogue.tracking.frames.video import DecodeReport, FilmReader, Frame, probe  # noqa: E402
from drogue.vehicle import load_vehicle  # noqa: E402

SYNC = "BET=film+11:20:54.890"


class _Replay:
    """Stands in for FilmReader: the frames decoded beforehand, each after an optional wait."""

    frames: list[Frame] = []
    wait_s = 0.0
    every = 1

    def __init__(self, path, fps: float | None = None):
        self.info = probe(path)
        self.fps = fps or self.info.fps
        self.report = DecodeReport(frames_read=len(self.frames))

    def __iter__(self):
        for frame in self.frames:
            if self.wait_s and frame.index % self.every == 0:
                time.sleep(self.wait_s)
            yield frame

    def close(self) -> None:
        pass


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--wait-ms", type=float, nargs="+", default=[0.0, 2.0, 4.0])
    parser.add_argument("--every", type=int, default=1, help="wait before every N-th frame only (N times as long a wait keeps the mean)")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    camera, vehicle = load_camera(), load_vehicle()
    sync = sync_stage.resolve([sync_stage.parse_offset(SYNC)], 200.0)
    with tempfile.TemporaryDirectory() as tmp:
        film_path = Path(tmp) / "pa1.mov"
        film = synth.plan_film(synth.SynthSpec(preset="pa1", frames=args.frames, seed=7), camera, vehicle)
        synth.write_film(film, film_path)
        _Replay.frames = list(FilmReader(film_path))
        options = track.TrackOptions(film_start_s=float(film.truth.film_time_s[0]))
        track.FilmReader = _Replay  # this process only: track_film reads the frames decoded above
        cpu_ms: dict[float, list[float]] = {w: [] for w in args.wait_ms}
        for _ in range(args.repeats):
            for wait_ms in args.wait_ms:  # interleaved: the machine's speed drifts
                _Replay.wait_s, _Replay.every = wait_ms / 1000, args.every
                started = time.thread_time()
                track.track_film(film_path, Path(tmp) / "r.mcap", camera, vehicle, sync, options)
                cpu_ms[wait_ms].append(1000 * (time.thread_time() - started) / args.frames)
    median = {w: float(statistics.median(v)) for w, v in cpu_ms.items()}
    baseline = median[min(median)]
    report = {
        "frames": args.frames,
        "every": args.every,
        "tracking_cpu_ms_per_frame": {
            f"{w:g} ms": {"median": median[w], "runs": cpu_ms[w], "over_shortest_wait": median[w] / baseline} for w in args.wait_ms
        },
    }
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()

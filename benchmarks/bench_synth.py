"""Rendering speed of `drogue synth` at 1080p, against the video encoder in the same run.

    python benchmarks/bench_synth.py [--frames 200] [--preset pa1]

Measures, in one process and on the same frames:
  encode-only  : cv2.VideoWriter (mp4v) on frames rendered beforehand (the writer's own limit)
  render, 1    : SceneRenderer.render in this process, no encoding
  render, N    : render_frames with one process per core, no encoding
  end to end   : write_film (render in this process, encode in a thread, frame-count check)
and prints a JSON line with frames/s and the ratios to encode-only.
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time

import cv2

from drogue import synth
from drogue.calibration import load_camera
from drogue.vehicle import load_vehicle


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--preset", default="pa1")
    args = parser.parse_args()
    camera, vehicle = load_camera(), load_vehicle()
    film = synth.plan_film(synth.SynthSpec(preset=args.preset, frames=args.frames), camera, vehicle)

    started = time.perf_counter()
    renderer = synth.SceneRenderer(film.camera_true, vehicle, film.look, film.spec.seed)
    setup_s = time.perf_counter() - started

    started = time.perf_counter()
    frames = [renderer.render(film.plan, f) for f in range(args.frames)]
    render_1 = args.frames / (time.perf_counter() - started)

    started = time.perf_counter()
    for _ in synth.render_frames(film, workers=0):
        pass
    render_n = args.frames / (time.perf_counter() - started)

    with tempfile.TemporaryDirectory() as tmp:
        path = os.path.join(tmp, "encode.mov")
        started = time.perf_counter()
        writer = cv2.VideoWriter(path, cv2.VideoWriter_fourcc(*"mp4v"), 200.0, camera.size)
        for frame in frames:
            writer.write(frame)
        writer.release()
        encode = args.frames / (time.perf_counter() - started)

        started = time.perf_counter()
        synth.write_film(film, os.path.join(tmp, "film.mov"))
        end_to_end = args.frames / (time.perf_counter() - started)
        size_mb = os.path.getsize(os.path.join(tmp, "film.mov")) / 1e6

    print(
        json.dumps(
            {
                "preset": args.preset,
                "frames": args.frames,
                "cores": os.cpu_count(),
                "renderer_setup_s": round(setup_s, 2),
                "render_1_worker_fps": round(render_1, 1),
                "render_all_cores_fps": round(render_n, 1),
                "encode_only_fps": round(encode, 1),
                "end_to_end_fps": round(end_to_end, 1),
                "end_to_end_over_encode_only": round(end_to_end / encode, 2),
                "film_mb_per_100_frames": round(size_mb / args.frames * 100, 2),
            }
        )
    )


if __name__ == "__main__":
    main()

"""The canopy's own state measured by `track --canopy`, against the synthetic film's truth, and what it costs.

    python benchmarks/bench_canopy.py [--presets pa1 harsh] [--frames 300] [--seed 21] [--lean 20] [--look NAME] [--json out.json]

Per preset: a film whose canopies lean from their risers (``--lean`` deg, so that the tilt from the line of sight
spans some 0-30 deg), rendered without breathing (a constant inflated diameter: the range's premise) and with a
solid skirt band (``--gap-skirt``: the default films' canopies, whose last ribbon gap runs to the edge), tracked twice
in the same run, without and with ``--canopy``. Scored on the frames where the tracker measured the vent:

* angular diameter: RMS of (measured / true - 1), percent;
* range: the same, percent;
* tilt: RMS of measured - true where the true tilt exceeds 10 deg, degrees;
* axis: RMS angle between the measured axis (the reading taken) and the true one, where the tilt exceeds 10 deg,
  degrees; and how many of those frames took the wrong reading (nearer the other one);
* the share of frames with a measured vent whose canopy was measured (fitted or partial);

and the time: whole track with the canopies against without, in the same run (the tracking's CPU a frame, and
the end-to-end time). ``--stretch M,HZ``: the risers also stretch and spring back; a sinusoid fitted to the measured
range against the same fit to the true range (amplitude and frequency). Prints JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))
from drogue import sync as sync_stage  # noqa: E402
from drogue import synth  # noqa: E402
from drogue.angles import angles_to_direction  # noqa: E402
from drogue.calibration import load_camera  # noqa: E402
from drogue.runfile import provenance, read_run  # noqa: E402
from drogue.tracking.correlate import MEASURED  # noqa: E402
from drogue.tracking.pipeline import TrackOptions, track_film  # noqa: E402
from drogue.vehicle import load_vehicle  # noqa: E402

SYNC = sync_stage.resolve([sync_stage.parse_offset("BET=film+11:20:54.890")], 200.0)


def _angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.sum(a * b, axis=-1), -1, 1)))


def score(run_path: Path, truth, chutes: list[str]) -> dict:
    run = read_run(run_path)
    out = {}
    for c in chutes:
        table = run.frame(f"/canopy/{c}")
        track = run.frame(f"/track/{c}")
        vent = np.isin(track.status.to_numpy(dtype=int), MEASURED)
        measured = vent & np.isin(table.status.to_numpy(dtype=int), (0, 1))
        angular = table.angular_diameter_deg.to_numpy(dtype=float) / truth[f"{c}_angular_diameter_deg"].to_numpy() - 1
        range_ = table.range_m.to_numpy(dtype=float) / truth[f"{c}_range_m"].to_numpy() - 1
        tilt_true = truth[f"{c}_axis_tilt_deg"].to_numpy()
        leaning = measured & (tilt_true > 10)
        tilt = table.tilt_deg.to_numpy(dtype=float) - tilt_true
        true_axis = angles_to_direction(truth[f"{c}_axis_pitch_deg"].to_numpy(), truth[f"{c}_axis_yaw_deg"].to_numpy())
        taken = angles_to_direction(table.axis_pitch_deg.to_numpy(dtype=float), table.axis_yaw_deg.to_numpy(dtype=float))
        other = angles_to_direction(table.axis_other_pitch_deg.to_numpy(dtype=float), table.axis_other_yaw_deg.to_numpy(dtype=float))
        axis_error, other_error = _angle_deg(taken, true_axis), _angle_deg(other, true_axis)
        out[c] = {
            "vent_frames": int(vent.sum()),
            "canopy_measured_share": float(measured.sum() / max(1, vent.sum())),
            "partial_frames": int((measured & (table.status.to_numpy(dtype=int) == 1)).sum()),
            "angular_diameter_rms_pct": float(100 * np.sqrt(np.mean(angular[measured] ** 2))),
            "angular_diameter_median_pct": float(100 * np.median(angular[measured])),
            "range_rms_pct": float(100 * np.sqrt(np.mean(range_[measured] ** 2))),
            "tilt_frames_over_10_deg": int(leaning.sum()),
            "tilt_rms_deg": float(np.sqrt(np.mean(tilt[leaning] ** 2))) if leaning.any() else None,
            "axis_rms_deg": float(np.sqrt(np.mean(axis_error[leaning] ** 2))) if leaning.any() else None,
            "axis_resolved_share": float(table.axis_resolved.to_numpy(dtype=bool)[leaning].mean()) if leaning.any() else None,
            "axis_wrong_way_frames": int((leaning & (other_error < axis_error)).sum()),
            "rim_residual_median_px": float(np.median(table.rim_residual_px.to_numpy(dtype=float)[measured])),
        }
    return out


def sinusoid(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Amplitude and frequency (Hz) of the sinusoid best fitting y(t) (NaN left out): least squares over a
    0.005 Hz grid from 0.2 to 5 Hz, then refined (scipy's curve_fit, where it converges)."""
    from scipy.optimize import curve_fit

    ok = np.isfinite(y)
    t, y = t[ok] - t[ok][0], y[ok] - np.mean(y[ok])
    best = None
    for hz in np.linspace(0.2, 5.0, 961):
        design = np.column_stack([np.sin(2 * np.pi * hz * t), np.cos(2 * np.pi * hz * t), np.ones_like(t)])
        coef = np.linalg.lstsq(design, y, rcond=None)[0]
        cost = float(np.sum((design @ coef - y) ** 2))
        if best is None or cost < best[0]:
            best = (cost, hz, coef)
    _, hz, (a, b, c) = best
    try:
        (amplitude, frequency, _, _), _ = curve_fit(
            lambda x, A, f, p, o: A * np.sin(2 * np.pi * f * x + p) + o, t, y, p0=[np.hypot(a, b), hz, np.arctan2(b, a), c], maxfev=5000
        )
    except RuntimeError:  # no better than the grid's: its best
        amplitude, frequency = np.hypot(a, b), hz
    return abs(float(amplitude)), float(frequency)


def stretch_score(run_path: Path, truth, chutes: list[str]) -> dict:
    """The riser's stretch seen in the measured range: a sinusoid fitted to it, against the same fit to the true range."""
    run = read_run(run_path)
    t = truth.bet_s.to_numpy()
    out = {}
    for c in chutes:
        table = run.frame(f"/canopy/{c}")
        measured = np.where(np.isin(table.status.to_numpy(dtype=int), (0, 1)), table.range_m.to_numpy(dtype=float), np.nan)
        (am, fm), (at, ft) = sinusoid(t, measured), sinusoid(t, truth[f"{c}_range_m"].to_numpy())
        out[c] = {
            "range_amplitude_m": am,
            "true_range_amplitude_m": at,
            "amplitude_error_pct": 100 * (am / at - 1),
            "frequency_hz": fm,
            "true_frequency_hz": ft,
            "frequency_error_pct": 100 * (fm / ft - 1),
        }
    return out


def run_preset(
    preset: str,
    frames: int,
    seed: int,
    lean_deg: float,
    look_name: str | None,
    gap_skirt: bool,
    folder: Path,
    camera,
    vehicle,
    stretch: tuple[float, float] | None = None,
) -> dict:
    look = replace(synth.film_look(preset, look_name, seed), breathing=0.0, solid_skirt=not gap_skirt)
    motion = synth.CanopyMotion(tilt_deg=lean_deg)
    if stretch is not None:
        motion = replace(motion, stretch_m=stretch[0], stretch_hz=stretch[1])
    spec = synth.SynthSpec(preset=preset, frames=frames, seed=seed, canopy=motion)
    film = synth.plan_film(spec, camera, vehicle, look=look)
    film_vehicle = film.vehicle  # the canopies the film shows (a look may scale them): what the tracker is told
    path = folder / f"{preset}.mov"
    synth.write_film(film, path)
    start = float(film.truth.film_time_s[0])
    timings = {}
    for canopy in (False, True):
        out = folder / ("canopy" if canopy else "plain") / f"{preset}.mcap"
        started, cpu = time.perf_counter(), time.thread_time()
        track_film(path, out, camera, film_vehicle, SYNC, TrackOptions(film_start_s=start, canopy=canopy), provenance(inputs=[path]))
        timings[canopy] = (time.perf_counter() - started, 1000 * (time.thread_time() - cpu) / frames)
    chutes = [c.name for c in film_vehicle.chutes]
    extra = {"stretch": stretch_score(folder / "canopy" / f"{preset}.mcap", film.truth, chutes)} if stretch is not None else {}
    return extra | {
        "preset": preset,
        "look": look_name,
        "frames": frames,
        "seed": seed,
        "lean_deg": lean_deg,
        "solid_skirt": not gap_skirt,
        "true_tilt_deg_range": [float(film.truth[f"{c}_axis_tilt_deg"].min()) for c in chutes]
        + [float(film.truth[f"{c}_axis_tilt_deg"].max()) for c in chutes],
        "score": score(folder / "canopy" / f"{preset}.mcap", film.truth, chutes),
        "track_s_without": timings[False][0],
        "track_s_with": timings[True][0],
        "with_over_without": timings[True][0] / timings[False][0],
        "tracking_cpu_ms_per_frame_without": timings[False][1],
        "tracking_cpu_ms_per_frame_with": timings[True][1],
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--presets", nargs="+", default=["pa1", "harsh"])
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--seed", type=int, default=21)
    parser.add_argument("--lean", type=float, default=20.0, help="amplitude of the canopies' lean from their risers, deg")
    parser.add_argument("--look", default=None, help="a look family (synth --look), on top of the preset's noise")
    parser.add_argument("--stretch", default=None, metavar="M,HZ", help="the risers stretch (synth --riser-stretch): scored as range oscillation")
    parser.add_argument("--gap-skirt", action="store_true", help="the canopies' last ribbon gap open to their edge (the default films')")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    camera, vehicle = load_camera(), load_vehicle()
    results = []
    with tempfile.TemporaryDirectory(prefix="bench-canopy-") as folder:
        for preset in args.presets:
            stretch = tuple(float(x) for x in args.stretch.split(",")) if args.stretch else None
            results.append(run_preset(preset, args.frames, args.seed, args.lean, args.look, args.gap_skirt, Path(folder), camera, vehicle, stretch))
    text = json.dumps(results, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text)


if __name__ == "__main__":
    main()

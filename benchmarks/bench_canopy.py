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
range against the same fit to the true range (amplitude and frequency).

``--flight two_body`` (or ``legacy``): the film follows a simulated flight instead (``drogue simulate pa1`` with a
0.1 s, 12 m/s upward gust at 0.6 s; its chutes splayed 4 deg each way, as ``synth --splay``), its risers' lengths and
canopies' axes the flight's (/sim/canopy); ``--breathing F`` the canopies breathe F (0.03: 3 %) at the pa1 look's
1.3 Hz. Scored also on the riser's length the film gives (``read_canopy_series``) against the flight's: its RMS
error, the change over the film, and the same after a moving mean over one breathing period. Prints JSON.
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
from drogue.compare.canopies import change_over_record  # noqa: E402
from drogue.runfile import provenance, read_run  # noqa: E402
from drogue.signal import fit_sinusoid  # noqa: E402
from drogue.tracking.pipeline import TrackOptions, track_film  # noqa: E402
from drogue.tracking.status import MEASURED  # noqa: E402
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


def stretch_score(run_path: Path, truth, chutes: list[str]) -> dict:
    """The riser's stretch seen in the measured range: a sinusoid fitted to it, against the same fit to the true range."""
    run = read_run(run_path)
    t = truth.bet_s.to_numpy()
    out = {}
    for c in chutes:
        table = run.frame(f"/canopy/{c}")
        measured = np.where(np.isin(table.status.to_numpy(dtype=int), (0, 1)), table.range_m.to_numpy(dtype=float), np.nan)
        out[c] = _sinusoids(t, measured, truth[f"{c}_range_m"].to_numpy())
    return out


def _sinusoids(t: np.ndarray, measured: np.ndarray, true: np.ndarray, detrend: int = 0, low_hz: float = 0.2) -> dict:
    """A sinusoid fitted to the measured series against the same fit to the true one (from ``low_hz`` up):
    amplitudes and frequencies."""
    (amplitude, hz) = fit_sinusoid(t, measured, low_hz=low_hz, detrend=detrend)
    (true_amplitude, true_hz) = fit_sinusoid(t, true, low_hz=low_hz, detrend=detrend)
    return {
        "amplitude_m": amplitude,
        "true_amplitude_m": true_amplitude,
        "amplitude_error_pct": 100 * (amplitude / true_amplitude - 1),
        "frequency_hz": hz,
        "true_frequency_hz": true_hz,
        "frequency_error_pct": 100 * (hz / true_hz - 1),
    }


GUST = "wind.gust={start_s: 0.6, duration_s: 0.1, velocity_m_s: [0, 0, 12]}"
SPLAY_DEG = 4.0


def flown(model: str, folder: Path, vehicle, frames: int):
    """The gusted pa1 flight of ``model`` (long enough for ``frames`` at 200 frames/s), splayed: its angle series
    and canopies."""
    from drogue.runfile import read_angle_series, read_canopy_series
    from drogue.scenario import load_scenario
    from drogue.simulate import simulate, write_sim_run

    sc = load_scenario("pa1", [GUST, f"integration.duration_s={max(4.0, frames / 200.0 + 0.5)}"])
    path = folder / f"{model}.sim.mcap"
    write_sim_run(path, simulate(sc, model), sc, provenance(), camera=load_camera())
    return synth.splayed(read_angle_series(path), vehicle, SPLAY_DEG, read_canopy_series(path))


def _moving_mean(x: np.ndarray, window: int) -> np.ndarray:
    """A centred moving mean over ``window`` samples, NaN left out."""
    filled = np.where(np.isfinite(x), x, 0.0)
    counts = np.convolve(np.isfinite(x).astype(float), np.ones(window), "same")
    return np.convolve(filled, np.ones(window), "same") / np.maximum(counts, 1)


def flight_score(run_path: Path, truth, chutes: list[str], breathing_hz: float) -> dict:
    """The riser's length the film gives against the flight's: RMS error, the change from the first to the last tenth
    of the film, and the RMS error after a centred moving mean over one breathing period (both sides alike)."""
    from drogue.runfile import read_canopy_series

    measured = read_canopy_series(run_path)
    window = max(1, int(round(200.0 / breathing_hz)))
    out = {}
    for c, name in enumerate(chutes):
        length = measured.quantities["riser_length_m"][c]
        true = truth[f"{name}_riser_length_m"].to_numpy()
        ok = np.isfinite(length)
        inner = slice(window // 2, length.size - window // 2)
        smoothed_error = (_moving_mean(length, window) - _moving_mean(true, window))[inner][ok[inner]]
        out[name] = {
            "measured_frames": int(ok.sum()),
            "riser_length_rms_m": float(np.sqrt(np.mean((length - true)[ok] ** 2))),
            "riser_length_bias_m": float(np.mean((length - true)[ok])),
            "riser_change_m": change_over_record(length),
            "true_riser_change_m": change_over_record(true),
            "riser_length_rms_m_after_moving_mean": float(np.sqrt(np.mean(smoothed_error**2))),
            # the riser's oscillation about its slow shortening (a sinusoid fitted with a quadratic drift); and the
            # same from 0.3 Hz up (on a longer film a slower wave than the capsule's swing can lead)
            "oscillation": _sinusoids(truth.bet_s.to_numpy(), length, true, detrend=2),
            "oscillation_above_0.3_hz": _sinusoids(truth.bet_s.to_numpy(), length, true, detrend=2, low_hz=0.3),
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
    flight: str | None = None,
    breathing: float = 0.0,
) -> dict:
    look = replace(synth.film_look(preset, look_name, seed), breathing=breathing, solid_skirt=not gap_skirt)
    motion = synth.CanopyMotion(tilt_deg=lean_deg if flight is None else 0.0)
    if stretch is not None:
        motion = replace(motion, stretch_m=stretch[0], stretch_hz=stretch[1])
    series, canopy = flown(flight, folder, vehicle, frames) if flight else (None, None)
    clock = synth.FilmClock(film_start_s=float(series.bet_s[0]) + 0.01 - synth.PA1_BET_MINUS_FILM_S) if flight else synth.FilmClock()
    spec = synth.SynthSpec(preset=preset, frames=frames, seed=seed, canopy=motion, clock=clock, allow_out_of_frame=False if flight else None)
    film = synth.plan_film(spec, camera, vehicle, series, look=look, flown_canopy=canopy)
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
    if flight:
        riser = flight_score(folder / "canopy" / f"{preset}.mcap", film.truth, chutes, look.breathing_hz)
        extra |= {"flight": flight, "breathing": breathing, "riser": riser}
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
    parser.add_argument("--flight", choices=["two_body", "legacy"], default=None, help="the film follows this model's simulated flight")
    parser.add_argument("--breathing", type=float, default=0.0, help="the canopies breathe this fraction (0.03: 3 %%) at 1.3 Hz")
    parser.add_argument("--json", default=None)
    args = parser.parse_args()
    camera, vehicle = load_camera(), load_vehicle()
    results = []
    with tempfile.TemporaryDirectory(prefix="bench-canopy-") as folder:
        for preset in args.presets:
            stretch = tuple(float(x) for x in args.stretch.split(",")) if args.stretch else None
            results.append(
                run_preset(
                    preset,
                    args.frames,
                    args.seed,
                    args.lean,
                    args.look,
                    args.gap_skirt,
                    Path(folder),
                    camera,
                    vehicle,
                    stretch,
                    args.flight,
                    args.breathing,
                )
            )
    text = json.dumps(results, indent=1)
    print(text)
    if args.json:
        Path(args.json).write_text(text)


if __name__ == "__main__":
    main()

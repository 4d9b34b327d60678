"""Calibrate the per-sample vent uncertainty (correlate.UncertaintyModel) against synthetic truth.

    python benchmarks/calibrate_uncertainty.py [--frames 700]

Renders the pa1 and harsh presets with seed 7 (fitted) and harsh with seed 11 (held out),
tracks each with track_film, records every forward-pass sample (its fit residual, how far
the fit moved the peak, frames since the last fit), and fits the model's three factors by
maximum likelihood of the 2-D errors against the truth (Rayleigh: per-axis sigma), leaving
out the samples whose sigma the gores' anchor capped (correlate.CanopyAnchor). Prints
the fitted factors beside the shipped ones, and for each film, fitted and shipped, the
share of samples within 2 sigma (0.86 for an honest 2-D Gaussian) and the median of
error / sigma (1.18). One JSON document.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.optimize import minimize

from drogue import sync as sync_stage
from drogue import synth
from drogue.calibration import load_camera
from drogue.tracking.pipeline import TrackOptions, track_film
from drogue.tracking.vent import correlate
from drogue.vehicle import load_vehicle

FILMS = [("pa1", 7, "fit"), ("harsh", 7, "fit"), ("harsh", 11, "held out")]


def record_samples(path: Path, out: Path, truth: pd.DataFrame, camera, vehicle) -> pd.DataFrame:
    """Track a film; one row per forward-pass measured sample with its error against the truth."""
    log: list[tuple] = []
    step = correlate.VentTracker.step

    def recording_step(self, image, frame, *args, **kwargs):
        sample = step(self, image, frame, *args, **kwargs)
        log.append((self.name, frame, sample))
        return sample

    correlate.VentTracker.step = recording_step
    try:
        sync = sync_stage.resolve([sync_stage.parse_offset("BET=film+11:20:54.890")], 200.0)
        track_film(path, out, camera, vehicle, sync, TrackOptions(film_start_s=float(truth.film_time_s.iloc[0]), image_every=0))
    finally:
        correlate.VentTracker.step = step
    rows, seen = [], set()
    for name, frame, s in log:
        if (name, frame) in seen:  # the backward pass re-tracks frames later: the forward sample came first
            continue
        seen.add((name, frame))
        if s.status not in correlate.MEASURED:
            continue
        error = np.hypot(
            s.u_px - truth[f"{name}_u_px"].iloc[frame] - truth.weave_dx_px.iloc[frame],
            s.v_px - truth[f"{name}_v_px"].iloc[frame] - truth.weave_dy_px.iloc[frame],
        )
        rows.append((name, frame, float(error), s.sigma_px, s.fit_residual_px, s.fit_shift_px, s.frames_since_fit))
    return pd.DataFrame(rows, columns=["chute", "frame", "error_px", "sigma_px", "fit_residual_px", "fit_shift_px", "frames_since_fit"])


def model_sigma(table: pd.DataFrame, factors) -> np.ndarray:
    """The model's sigma for every sample (in film order per chute), the correlation bound left out."""
    model = correlate.UncertaintyModel(*(float(f) for f in np.abs(factors)))
    out = np.empty(len(table))
    last = {}  # per chute, the sigma of its last fitted sample
    for i, row in enumerate(table.itertuples()):
        if np.isfinite(row.fit_residual_px):
            out[i] = last[row.chute] = model.fitted_px(row.fit_residual_px, row.fit_shift_px)
        else:
            out[i] = model.unfitted_px(last.get(row.chute, 0.0), row.frames_since_fit)
    return np.maximum(out, 1e-3)


def coverage(table: pd.DataFrame, sigma: np.ndarray) -> dict:
    ratio = table.error_px.to_numpy() / sigma
    return {
        "samples": int(len(table)),
        "within_2_sigma": round(float(np.mean(ratio < 2)), 3),
        "median_error_over_sigma": round(float(np.median(ratio)), 3),
    }


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=700)
    args = parser.parse_args()
    camera, vehicle = load_camera(), load_vehicle()
    tables = {}
    with tempfile.TemporaryDirectory() as tmp:
        for preset, seed, _ in FILMS:
            film = synth.plan_film(synth.SynthSpec(preset=preset, frames=args.frames, seed=seed), camera, vehicle)
            path = Path(tmp) / f"{preset}{seed}.mov"
            synth.write_film(film, path)
            table = record_samples(path, Path(tmp) / f"{preset}{seed}.mcap", film.truth, camera, vehicle)
            tables[(preset, seed)] = table.sort_values(["chute", "frame"]).reset_index(drop=True)
    shipped = correlate.UncertaintyModel()
    start = [shipped.fit_residual, shipped.fit_shift, shipped.drift_px2_per_frame]
    # samples whose sigma the gores' anchor capped (correlate.CanopyAnchor) follow another model: left
    # out of the fit (they are in the "as tracked" figures)
    fitted = []
    for p, s, use in FILMS:
        if use == "fit":
            table = tables[(p, s)]
            fitted.append(table[table.sigma_px.to_numpy() >= 0.999 * model_sigma(table, start)])

    def negative_log_likelihood(factors) -> float:
        total = 0.0
        for table in fitted:
            sigma = model_sigma(table, factors)
            total += float(np.sum(2 * np.log(sigma) + table.error_px.to_numpy() ** 2 / (2 * sigma**2)))
        return total

    result = minimize(negative_log_likelihood, start, method="Nelder-Mead", options={"xatol": 1e-4, "fatol": 1e-3, "maxiter": 4000})
    factors = np.abs(result.x)
    report = {
        "fitted": dict(zip(("fit_residual", "fit_shift", "drift_px2_per_frame"), (round(float(f), 3) for f in factors))),
        "shipped": asdict(shipped),
        "films": {},
    }
    for preset, seed, use in FILMS:
        table = tables[(preset, seed)]
        report["films"][f"{preset} seed {seed} ({use})"] = {
            "fitted model": coverage(table, model_sigma(table, factors)),
            "shipped model": coverage(table, model_sigma(table, start)),
            "as tracked": coverage(table, table.sigma_px.to_numpy()),
        }
    print(json.dumps(report, indent=1))


if __name__ == "__main__":
    main()

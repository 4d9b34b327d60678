"""The ground truth of a synthetic film, from the geometry and the camera model (never from the image)."""

from __future__ import annotations

import os
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from drogue.angles import AngleSeries, angles_to_direction, direction_to_angles, effective_direction
from drogue.atomic import write_atomic
from drogue.camera import Camera, body_to_camera, normalized_to_pixels, project_camera_points
from drogue.synth.looks import FilmLook
from drogue.synth.world import FrameTiming
from drogue.vehicle import Chute, Vehicle

if TYPE_CHECKING:
    from drogue.synth.film import SynthFilm


def canopy_diameter_m(chute: Chute, index: int, look: FilmLook, bet_s: NDArray[np.float64], bet_zero_s: float) -> NDArray[np.float64]:
    """Inflated diameter with breathing, metres, at the given BETs."""
    t = np.asarray(bet_s) - bet_zero_s
    return chute.inflated_diameter_m * (1 + look.breathing * np.sin(2 * np.pi * look.breathing_hz * t + 2.1 * index))


def compute_truth(camera: Camera, vehicle: Vehicle, series: AngleSeries, timing: FrameTiming,
                  look: FilmLook, weave_px: NDArray[np.float64], bet_zero_s: float) -> pd.DataFrame:  # fmt: skip
    """The ground truth of every frame, from the geometry and the camera model.

    Parameters
    ----------
    camera : Camera
        The rendered world's camera (perturbations applied).
    vehicle : Vehicle
    series : AngleSeries
        Per-chute angles; chute order = vehicle order.
    timing : FrameTiming
    look : FilmLook
    weave_px : ndarray, shape (F, 2)
        Gate weave of each frame, pixels (the image content's displacement).
    bet_zero_s : float
        Motion time origin (breathing phase).

    Returns
    -------
    DataFrame
        One row per frame: ``frame``, ``exposure``, ``film_time_s``, ``bet_s``,
        ``duplicate``, ``dropped_before``, ``weave_dx_px``, ``weave_dy_px``, the
        effective ``pitch_deg``/``yaw_deg``, and per chute ``<chute>_pitch_deg``,
        ``_yaw_deg``, ``_u_px``, ``_v_px`` (distorted, the camera model's
        projection without weave: the image shows the vent at ``u + weave_dx``),
        ``_u_ideal_px``, ``_v_ideal_px`` (undistorted pinhole pixels),
        ``_diameter_px`` (apparent canopy diameter), ``_range_m`` (camera to vent),
        ``_vent_in_frame``, ``_canopy_in_frame`` (fraction of the rim inside),
        ``_occluded`` (the vent is behind the other canopy).
    """
    pitch, yaw = series.at(timing.bet_s)
    mounting = camera.require_mounting()
    table: dict[str, NDArray] = {
        "frame": np.arange(timing.exposure.size), "exposure": timing.exposure, "film_time_s": timing.film_time_s,
        "bet_s": timing.bet_s, "duplicate": timing.duplicate, "dropped_before": timing.dropped_before,
        "weave_dx_px": weave_px[:, 0], "weave_dy_px": weave_px[:, 1],
    }  # fmt: skip
    eff_pitch, eff_yaw = direction_to_angles(effective_direction(*angles_to_direction(pitch, yaw)))
    table["pitch_deg"], table["yaw_deg"] = eff_pitch, eff_yaw
    ideal_centres, radii_px, ranges = [], [], []
    w, h = camera.width_px, camera.height_px
    for c, chute in enumerate(vehicle.chutes):
        name = chute.name
        d_b = angles_to_direction(pitch[c], yaw[c])
        vent_c = body_to_camera(camera, chute.vent_position_body_m(d_b) - mounting.position_m)
        uv = project_camera_points(camera, vent_c)
        ideal = normalized_to_pixels(camera, vent_c[:, :2] / vent_c[:, 2:3])
        rng = np.linalg.norm(vent_c, axis=1)
        diameter = canopy_diameter_m(chute, c, look, timing.bet_s, bet_zero_s)
        diameter_px = camera.fx_px * diameter / rng
        # fraction of the canopy rim inside the frame
        n_c = body_to_camera(camera, d_b)
        e1, e2 = disk_basis(n_c)
        angles = np.linspace(0, 2 * np.pi, 48, endpoint=False)
        circle = np.cos(angles)[None, :, None] * e1[:, None, :] + np.sin(angles)[None, :, None] * e2[:, None, :]
        rim = vent_c[:, None, :] + (diameter[:, None, None] / 2) * circle
        rim_uv = project_camera_points(camera, rim)
        inside = (rim_uv[..., 0] >= 0) & (rim_uv[..., 0] <= w - 1) & (rim_uv[..., 1] >= 0) & (rim_uv[..., 1] <= h - 1)
        table[f"{name}_pitch_deg"], table[f"{name}_yaw_deg"] = pitch[c], yaw[c]
        table[f"{name}_u_px"], table[f"{name}_v_px"] = uv[:, 0], uv[:, 1]
        table[f"{name}_u_ideal_px"], table[f"{name}_v_ideal_px"] = ideal[:, 0], ideal[:, 1]
        table[f"{name}_diameter_px"] = diameter_px
        table[f"{name}_range_m"] = rng
        table[f"{name}_vent_in_frame"] = (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1) & (vent_c[:, 2] > 0)
        table[f"{name}_canopy_in_frame"] = inside.mean(axis=1)
        ideal_centres.append(ideal)
        radii_px.append(diameter_px / 2)
        ranges.append(rng)
    for a, chute in enumerate(vehicle.chutes):
        occluded = np.zeros(timing.exposure.size, dtype=bool)
        for b in range(len(vehicle.chutes)):
            if b != a:
                gap = np.linalg.norm(ideal_centres[a] - ideal_centres[b], axis=1)
                occluded |= (ranges[b] < ranges[a]) & (gap < radii_px[b])
        table[f"{chute.name}_occluded"] = occluded
    return pd.DataFrame(table)


def disk_basis(normal: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors (..., 3) perpendicular to ``normal`` and each other (e1 ~ camera x)."""
    n = normal / np.linalg.norm(normal, axis=-1, keepdims=True)
    helper = np.broadcast_to(np.array([0.0, 1.0, 0.0]), n.shape)
    e1 = np.cross(helper, n)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(n, e1)
    return e1, e2


def truth_angle_table(film: SynthFilm) -> pd.DataFrame:
    """The truth as a drogue angle series (``drogue.DrogueAngles`` fields), one row per frame."""
    names = [c.name for c in film.vehicle.chutes]
    columns = ["bet_s", "pitch_deg", "yaw_deg"] + [f"{n}_{a}" for n in names for a in ("pitch_deg", "yaw_deg")]
    return film.truth[columns]


def write_truth(film: SynthFilm, stem: os.PathLike | str, provenance_record: dict, attachments: dict[str, bytes]) -> tuple[str, str]:
    """Write the truth of a film as ``<stem>.truth.mcap`` and ``<stem>.truth.csv`` (atomically).

    The MCAP holds ``/truth/angles`` (a ``drogue.DrogueAngles`` series on the true
    BET), ``/truth/frames`` (every truth column per frame) and
    ``/camera/calibration`` (the rendered world's camera), with metadata records
    ``synth`` (the spec, the look, the motion), ``perturbations`` and
    ``camera_true``, and the calibration and vehicle files attached.
    """

    from drogue.runfile import ANGLES_SCHEMA, RunWriter, angles_schema, camera_calibration_message

    stem = Path(stem)
    mcap_path = stem.with_name(stem.name + ".truth.mcap")
    csv_path = stem.with_name(stem.name + ".truth.csv")
    truth = film.truth
    frames_schema = {"title": "drogue.SynthTruthFrame", "type": "object",
                     "properties": {c: {"type": "boolean" if truth[c].dtype == bool else "number"} for c in truth.columns}}  # fmt: skip
    with RunWriter(mcap_path, provenance_record) as run:
        run.add_topic("/camera/calibration", "foxglove.CameraCalibration")
        run.add_topic("/truth/angles", ANGLES_SCHEMA, angles_schema(len(film.vehicle.chutes)))
        run.add_topic("/truth/frames", "drogue.SynthTruthFrame", frames_schema)
        run.write("/camera/calibration", float(truth.bet_s.iloc[0]), camera_calibration_message(film.camera_true, float(truth.bet_s.iloc[0])))
        run.write_frame("/truth/angles", truth_angle_table(film))
        run.write_frame("/truth/frames", truth)
        run.add_metadata("synth", {"spec": film.spec.to_dict(), "look": asdict(film.look),
                                   "motion": asdict(film.motion) if film.motion is not None else None,
                                   "look_family": film.look_family, "angles_source": film.series.source,
                                   "bet_zero_s": film.bet_zero_s})  # fmt: skip
        run.add_metadata("perturbations", asdict(film.spec.perturbations))
        cam = film.camera_true
        run.add_metadata("camera_true", {"fx_px": cam.fx_px, "fy_px": cam.fy_px, "cx_px": cam.cx_px, "cy_px": cam.cy_px,
                                         "D": list(cam.D), "R_body_from_camera": cam.require_mounting().R_body_from_camera,
                                         "camera_position_body_m": cam.require_mounting().camera_position_body_m})  # fmt: skip
        for name, data in attachments.items():
            run.attach(name, data, "application/yaml" if name.endswith((".yaml", ".yml")) else "text/csv")
    write_atomic(csv_path, truth.to_csv(index=False, float_format="%.6f"))
    return str(mcap_path), str(csv_path)

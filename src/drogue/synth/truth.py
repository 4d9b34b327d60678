"""The ground truth of a synthetic film, from the geometry and the camera model (never from the image)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from numpy.typing import NDArray

from drogue.angles import AngleSeries, angles_to_direction, direction_to_angles, effective_direction
from drogue.camera import Camera, body_to_camera, camera_to_body, normalized_to_pixels, project_camera_points
from drogue.synth.looks import FilmLook
from drogue.synth.world import CanopyMotion, FlownCanopy, FrameTiming
from drogue.vehicle import Chute, Vehicle


def canopy_diameter_m(chute: Chute, index: int, look: FilmLook, bet_s: NDArray[np.float64], bet_zero_s: float) -> NDArray[np.float64]:
    """Inflated diameter with breathing, metres, at the given BETs."""
    t = np.asarray(bet_s) - bet_zero_s
    return chute.inflated_diameter_m * (1 + look.breathing * np.sin(2 * np.pi * look.breathing_hz * t + 2.1 * index))


@dataclass(frozen=True)
class CanopyPose:
    """One canopy's place at some instants (shape ``S``): what the renderer draws and the truth states.

    Attributes
    ----------
    riser_b : ndarray, shape S + (3,)
        The riser's direction (attach point to vent) in the body frame, unit vectors.
    vent_c : ndarray, shape S + (3,)
        The vent (the canopy disk's centre) in the camera frame, metres.
    axis_c : ndarray, shape S + (3,)
        The canopy's axis (its disk's normal, skirt towards vent) in the camera frame, unit vectors.
    diameter_m : ndarray, shape S
        Its inflated diameter (breathing), metres.
    riser_length_m : ndarray, shape S
        Attach point to vent (the trailing distance plus the riser's stretch), metres.
    """

    riser_b: NDArray[np.float64]
    vent_c: NDArray[np.float64]
    axis_c: NDArray[np.float64]
    diameter_m: NDArray[np.float64]
    riser_length_m: NDArray[np.float64]


def canopy_poses(
    camera: Camera,
    vehicle: Vehicle,
    series: AngleSeries,
    canopy: CanopyMotion | FlownCanopy,
    look: FilmLook,
    instants_s: NDArray[np.float64],
    bet_zero_s: float,
) -> list[CanopyPose]:
    """Every chute's :class:`CanopyPose` at BETs ``instants_s`` (any shape), in the vehicle's chute order."""
    instants = np.asarray(instants_s, dtype=np.float64)
    pitch, yaw = series.at(instants.ravel())
    mounting = camera.require_mounting()
    poses = []
    for c, chute in enumerate(vehicle.chutes):
        riser = angles_to_direction(pitch[c], yaw[c]).reshape(instants.shape + (3,))
        length = canopy.riser_length_m(chute, c, instants, bet_zero_s)
        vent_b = chute.attach_point_m + length[..., None] * riser
        poses.append(
            CanopyPose(
                riser_b=riser,
                vent_c=body_to_camera(camera, (vent_b - mounting.position_m).reshape(-1, 3)).reshape(instants.shape + (3,)),
                axis_c=body_to_camera(camera, canopy.axis_b(riser, chute, c, instants, bet_zero_s).reshape(-1, 3)).reshape(instants.shape + (3,)),
                diameter_m=canopy_diameter_m(chute, c, look, instants, bet_zero_s),
                riser_length_m=length,
            )
        )
    return poses


def compute_truth(
    camera: Camera,
    vehicle: Vehicle,
    series: AngleSeries,
    timing: FrameTiming,
    look: FilmLook,
    weave_px: NDArray[np.float64],
    bet_zero_s: float,
    canopy: CanopyMotion | FlownCanopy | None = None,
) -> pd.DataFrame:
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
    canopy : CanopyMotion or FlownCanopy
        The canopies' own motion on their risers, or as a flight gave it (None: none).

    Returns
    -------
    DataFrame
        One row per frame: ``frame``, ``exposure``, ``film_time_s``, ``bet_s``,
        ``duplicate``, ``dropped_before``, ``weave_dx_px``, ``weave_dy_px``, the
        effective ``pitch_deg``/``yaw_deg``, and per chute ``<chute>_pitch_deg``,
        ``_yaw_deg``, ``_u_px``, ``_v_px`` (distorted, the camera model's
        projection without weave: the image shows the vent at ``u + weave_dx``),
        ``_u_ideal_px``, ``_v_ideal_px`` (undistorted pinhole pixels),
        ``_diameter_px`` (apparent canopy diameter, ``f D / range``), ``_range_m`` (camera to vent),
        ``_diameter_m`` (inflated, breathing), ``_angular_diameter_deg`` (``2 atan(D / 2 range)``),
        ``_riser_length_m`` (attach point to vent), ``_axis_tilt_deg`` (the canopy's axis from the
        line of sight to its vent, 0-90), ``_axis_pitch_deg``, ``_axis_yaw_deg`` (the axis's direction
        in the body frame, the convention of the vent's), ``_vent_in_frame``, ``_canopy_in_frame`` (fraction of the rim inside),
        ``_occluded`` (the vent is behind the other canopy).
    """
    pitch, yaw = series.at(timing.bet_s)
    table: dict[str, NDArray] = {
        "frame": np.arange(timing.exposure.size),
        "exposure": timing.exposure,
        "film_time_s": timing.film_time_s,
        "bet_s": timing.bet_s,
        "duplicate": timing.duplicate,
        "dropped_before": timing.dropped_before,
        "weave_dx_px": weave_px[:, 0],
        "weave_dy_px": weave_px[:, 1],
    }
    eff_pitch, eff_yaw = direction_to_angles(effective_direction(*angles_to_direction(pitch, yaw)))
    table["pitch_deg"], table["yaw_deg"] = eff_pitch, eff_yaw
    poses = canopy_poses(camera, vehicle, series, canopy or CanopyMotion(), look, timing.bet_s, bet_zero_s)
    for c, (chute, pose) in enumerate(zip(vehicle.chutes, poses)):
        table[f"{chute.name}_pitch_deg"], table[f"{chute.name}_yaw_deg"] = pitch[c], yaw[c]
        table |= {f"{chute.name}_{k}": v for k, v in _canopy_columns(camera, pose).items()}
    ideal_centres = [np.column_stack([table[f"{c.name}_u_ideal_px"], table[f"{c.name}_v_ideal_px"]]) for c in vehicle.chutes]
    radii_px = [table[f"{c.name}_diameter_px"] / 2 for c in vehicle.chutes]
    ranges = [table[f"{c.name}_range_m"] for c in vehicle.chutes]
    for a, chute in enumerate(vehicle.chutes):
        occluded = np.zeros(timing.exposure.size, dtype=bool)
        for b in range(len(vehicle.chutes)):
            if b != a:
                gap = np.linalg.norm(ideal_centres[a] - ideal_centres[b], axis=1)
                occluded |= (ranges[b] < ranges[a]) & (gap < radii_px[b])
        table[f"{chute.name}_occluded"] = occluded
    return pd.DataFrame(table)


def _canopy_columns(camera: Camera, pose: CanopyPose) -> dict[str, NDArray]:
    """One chute's truth columns (names without the chute's prefix) from its pose on every frame."""
    vent_c, diameter = pose.vent_c, pose.diameter_m
    w, h = camera.width_px, camera.height_px
    uv = project_camera_points(camera, vent_c)
    ideal = normalized_to_pixels(camera, vent_c[:, :2] / vent_c[:, 2:3])
    rng = np.linalg.norm(vent_c, axis=1)
    # fraction of the canopy rim inside the frame
    e1, e2 = disk_basis(pose.axis_c)
    angles = np.linspace(0, 2 * np.pi, 48, endpoint=False)
    circle = np.cos(angles)[None, :, None] * e1[:, None, :] + np.sin(angles)[None, :, None] * e2[:, None, :]
    rim_uv = project_camera_points(camera, vent_c[:, None, :] + (diameter[:, None, None] / 2) * circle)
    inside = (rim_uv[..., 0] >= 0) & (rim_uv[..., 0] <= w - 1) & (rim_uv[..., 1] >= 0) & (rim_uv[..., 1] <= h - 1)
    sight = vent_c / rng[:, None]
    axis_pitch, axis_yaw = direction_to_angles(camera_to_body(camera, pose.axis_c))
    return {
        "u_px": uv[:, 0],
        "v_px": uv[:, 1],
        "u_ideal_px": ideal[:, 0],
        "v_ideal_px": ideal[:, 1],
        "diameter_px": camera.fx_px * diameter / rng,
        "range_m": rng,
        "diameter_m": diameter,
        "angular_diameter_deg": np.degrees(2 * np.arctan(diameter / 2 / rng)),
        "riser_length_m": pose.riser_length_m,
        "axis_tilt_deg": np.degrees(np.arccos(np.clip(np.abs(np.sum(sight * pose.axis_c, axis=1)), 0, 1))),
        "axis_pitch_deg": axis_pitch,
        "axis_yaw_deg": axis_yaw,
        "vent_in_frame": (uv[:, 0] >= 0) & (uv[:, 0] <= w - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= h - 1) & (vent_c[:, 2] > 0),
        "canopy_in_frame": inside.mean(axis=1),
    }


def disk_basis(normal: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Two unit vectors (..., 3) perpendicular to ``normal`` and each other (e1 ~ camera x)."""
    n = normal / np.linalg.norm(normal, axis=-1, keepdims=True)
    helper = np.broadcast_to(np.array([0.0, 1.0, 0.0]), n.shape)
    e1 = np.cross(helper, n)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    e2 = np.cross(n, e1)
    return e1, e2

"""The angles stage: tracked vents -> attach-point drogue angles on BET, with their uncertainties.

Pixel -> undistorted ray (camera model) -> body frame (mounting) -> the vent on that ray at the
trailing distance from the drogue's attach point -> pitch and yaw (docs/conventions.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drogue.angles import AngleSeries, angle_between_deg, angles_to_direction, direction_to_angles, effective_direction, ray_to_riser_direction
from drogue.camera import Camera, camera_to_body, pixels_to_camera_rays, pixels_to_undistorted_pixels
from drogue.sync import Sync
from drogue.tracking.results import FilmTrack
from drogue.vehicle import Vehicle


@dataclass
class TrackedAngles:
    """The angles stage's result: attach-point angles with uncertainties, NaN where unmeasured."""

    chute_names: tuple[str, ...]
    bet_s: NDArray[np.float64]
    pitch_deg: NDArray[np.float64]  # (C, F)
    yaw_deg: NDArray[np.float64]
    sigma_pitch_deg: NDArray[np.float64]
    sigma_yaw_deg: NDArray[np.float64]
    u_ideal_px: NDArray[np.float64]
    v_ideal_px: NDArray[np.float64]
    effective_pitch_deg: NDArray[np.float64]  # (F,)
    effective_yaw_deg: NDArray[np.float64]
    sigma_effective_pitch_deg: NDArray[np.float64]
    sigma_effective_yaw_deg: NDArray[np.float64]
    attach_correction_deg: NDArray[np.float64]  # (C, F) angle between camera ray and riser direction

    def series(self, source: str = "") -> AngleSeries:
        """The angles as the series type the analysis stages take (NaN where a vent was not measured)."""
        return AngleSeries(
            bet_s=self.bet_s,
            pitch_deg=self.pitch_deg,
            yaw_deg=self.yaw_deg,
            chute_names=self.chute_names,
            source=source,
            effective_pitch_deg=self.effective_pitch_deg,
            effective_yaw_deg=self.effective_yaw_deg,
            kind="tracked",
        )


def riser_angles(camera: Camera, vehicle: Vehicle, c: int, uv: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """Attach-point pitch and yaw (deg) of chute ``c``'s vent seen at distorted pixels ``uv`` (..., 2), and the
    angle between the camera ray and the riser direction (deg): the camera model, through the vehicle geometry."""
    chute = vehicle.chutes[c]
    mounting = camera.require_mounting()
    rays = camera_to_body(camera, pixels_to_camera_rays(camera, uv))
    d = ray_to_riser_direction(mounting.position_m, rays, chute.attach_point_m, chute.trailing_distance_m)
    pitch, yaw = direction_to_angles(d)
    correction = angle_between_deg(d, rays)
    return pitch, yaw, correction


def track_angles(track: FilmTrack, camera: Camera, vehicle: Vehicle, sync: Sync) -> TrackedAngles:
    """Convert a film's tracks into attach-point drogue angles on BET.

    Pixel -> undistorted ray (camera model) -> body frame (mounting) -> the vent on
    that ray at the trailing distance from the attach point -> pitch, yaw. The
    pixel uncertainty is propagated by the local derivatives of the angles.
    """
    if not isinstance(track, FilmTrack):
        raise TypeError(f"track_angles needs a FilmTrack (from track_film), got {type(track).__name__}")
    C, F = track.u_px.shape
    pitch = np.full((C, F), np.nan)
    yaw, s_pitch, s_yaw, correction = (np.full((C, F), np.nan) for _ in range(4))
    ideal = np.full((C, F, 2), np.nan)
    measured = track.measured
    for c in range(C):
        keep = measured[c]
        if not keep.any():
            continue
        uv = np.stack([track.u_px[c, keep], track.v_px[c, keep]], axis=-1)
        p, y, corr = riser_angles(camera, vehicle, c, uv)
        h = 0.5
        pu, yu, _ = riser_angles(camera, vehicle, c, uv + [h, 0])
        pv, yv, _ = riser_angles(camera, vehicle, c, uv + [0, h])
        sigma = track.sigma_px[c, keep]
        pitch[c, keep], yaw[c, keep], correction[c, keep] = p, y, corr
        s_pitch[c, keep] = sigma * np.hypot((pu - p) / h, (pv - p) / h)
        s_yaw[c, keep] = sigma * np.hypot((yu - y) / h, (yv - y) / h)
        ideal[c, keep] = pixels_to_undistorted_pixels(camera, uv)
    eff_pitch, eff_yaw = direction_to_angles(effective_direction(*angles_to_direction(pitch, yaw)))
    # chutes' errors independent; the effective angle is close to their mean
    s_eff_pitch = np.sqrt(np.sum(s_pitch**2, axis=0)) / C
    s_eff_yaw = np.sqrt(np.sum(s_yaw**2, axis=0)) / C
    return TrackedAngles(
        chute_names=track.chute_names,
        bet_s=sync.bet(track.film_time_s),
        pitch_deg=pitch,
        yaw_deg=yaw,
        sigma_pitch_deg=s_pitch,
        sigma_yaw_deg=s_yaw,
        u_ideal_px=ideal[..., 0],
        v_ideal_px=ideal[..., 1],
        effective_pitch_deg=eff_pitch,
        effective_yaw_deg=eff_yaw,
        sigma_effective_pitch_deg=s_eff_pitch,
        sigma_effective_yaw_deg=s_eff_yaw,
        attach_correction_deg=correction,
    )

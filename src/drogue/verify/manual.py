"""Manual clicks turned into drogue angles, by two methods, and their agreement with the tracker.

* **The camera model** (the rigorous way): a clicked vent, in undistorted pixels, is
  distorted back to film pixels and goes through the same chain as a tracked one
  (:func:`drogue.tracking.attach_angles.riser_angles`: ray, mounting, the vent on it at the trailing
  distance from the attach point, the attach-point angles).
* **The paper's manual method** (its equations 13-18): the two vents' image offsets from
  the principal point are averaged (the "effective parachute"), scaled to metres by the
  canopy's known inflated diameter over its clicked diameter in the frame (SF, eq. 16),
  and with R the riser length: ``T = sqrt(Y^2 + Z^2)``, ``theta = asin(T / R)``,
  ``X = R cos(theta)``, ``phi = atan(Z / X)``, ``xi = atan(Y / X)``. Which image axis is Z
  (pitch) and which Y (yaw) comes from the calibration's mounting. The method knows no
  lens distortion and no camera offset; that is what the difference between the two
  methods shows.

No I/O.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from drogue.angles import angles_to_direction, direction_to_angles, effective_direction
from drogue.camera import Camera, undistorted_pixels_to_pixels
from drogue.tracking.attach_angles import riser_angles
from drogue.vehicle import Vehicle

AXES = ("pitch", "yaw")


def rim_diameter_px(points: NDArray[np.float64]) -> float:
    """A canopy's diameter from clicked rim points (pixels): two points are a diameter; three or more a
    least-squares circle (Kasa's algebraic fit). NaN with fewer than two."""
    p = np.asarray(points, float).reshape(-1, 2)
    if len(p) < 2:
        return float("nan")
    if len(p) == 2:
        return float(np.hypot(*(p[1] - p[0])))
    A = np.column_stack([2 * p[:, 0], 2 * p[:, 1], np.ones(len(p))])
    b = (p**2).sum(axis=1)
    (cx, cy, c), *_ = np.linalg.lstsq(A, b, rcond=None)
    return float(2 * math.sqrt(max(c + cx * cx + cy * cy, 0.0)))


def camera_model_angles(camera: Camera, vehicle: Vehicle, chute: int, ideal_px: NDArray[np.float64]) -> tuple[NDArray, NDArray, NDArray]:
    """Attach-point pitch and yaw (deg) of vents clicked at undistorted pixels ``ideal_px`` (..., 2), and
    their film (distorted) pixels (..., 2)."""

    film = undistorted_pixels_to_pixels(camera, np.asarray(ideal_px, float))
    pitch, yaw, _ = riser_angles(camera, vehicle, chute, film)
    return pitch, yaw, film


def paper_method_angles(
    camera: Camera, vehicle: Vehicle, vents_px: NDArray[np.float64], diameters_px: NDArray[np.float64]
) -> tuple[NDArray, NDArray]:
    """The paper's manual method (equations 13-18) for the effective drogue.

    Parameters
    ----------
    vents_px : ndarray (C, N, 2)
        Each chute's vent as clicked, in the pixels the analyst measured on (the paper's
        screenshots were not undistorted: pass film pixels to reproduce it, undistorted
        ones to see what the method gives with the lens removed).
    diameters_px : ndarray (C, N)
        Each canopy's inflated diameter as clicked in the frame, pixels (NaN where not
        clicked); the scale factor of a frame uses the mean of the chutes' (eq. 16).

    Returns
    -------
    pitch_deg, yaw_deg : ndarray (N,)
        NaN where a frame has no diameter, or a vent offset exceeds the riser length.
    """
    vents = np.asarray(vents_px, float)
    full_scale = float(np.mean([c.inflated_diameter_m for c in vehicle.chutes]))
    riser = float(np.mean([c.trailing_distance_m for c in vehicle.chutes]))
    offset = vents.mean(axis=0) - np.array([camera.cx_px, camera.cy_px])  # the effective parachute's image offset
    with warnings.catch_warnings(), np.errstate(invalid="ignore"):
        warnings.simplefilter("ignore", RuntimeWarning)  # a frame with no rim clicked: NaN, said by the caller
        scale = full_scale / np.nanmean(np.asarray(diameters_px, float), axis=0)  # eq. 16, m per pixel
    # which image axis is the pitch plane (Z) and which the yaw plane (Y): where the mounting takes them in the body
    R = camera.require_mounting().rotation
    image_x, image_y = R[:, 0], R[:, 1]
    Z = scale * (offset[:, 0] * image_x[2] + offset[:, 1] * image_y[2])
    Y = scale * (offset[:, 0] * image_x[1] + offset[:, 1] * image_y[1])
    T = np.hypot(Y, Z)  # eq. 13
    with np.errstate(invalid="ignore"):
        theta = np.arcsin(T / riser)  # eq. 14
        X = riser * np.cos(theta)  # eq. 15
        return np.degrees(np.arctan(Z / X)), np.degrees(np.arctan(Y / X))  # eqs. 17, 18


def effective_angles(pitch_deg: NDArray, yaw_deg: NDArray) -> tuple[NDArray, NDArray]:
    """The effective drogue (normalized mean direction) of per-chute angles (C, N)."""
    with np.errstate(invalid="ignore"):
        return direction_to_angles(effective_direction(*angles_to_direction(pitch_deg, yaw_deg)))


@dataclass(frozen=True)
class Agreement:
    """How two series of the same samples agree (manual minus tracker), per axis.

    Attributes
    ----------
    axis : str
    chute : str
        A chute's name, or "effective".
    samples : int
    bias_deg, rms_deg, max_deg : float
        Mean, RMS and largest absolute difference, deg.
    limits_deg : (float, float)
        Bland-Altman limits of agreement: bias -+ 1.96 standard deviations, deg.
    """

    axis: str
    chute: str
    samples: int
    bias_deg: float
    rms_deg: float
    max_deg: float
    limits_deg: tuple[float, float]

    def as_dict(self) -> dict:
        return {
            "axis": self.axis,
            "chute": self.chute,
            "samples": self.samples,
            "bias_deg": self.bias_deg,
            "rms_deg": self.rms_deg,
            "max_deg": self.max_deg,
            "limits_of_agreement_deg": list(self.limits_deg),
        }


def agreement(difference: NDArray, axis: str, chute: str) -> Agreement:
    """Bias, RMS, maximum and Bland-Altman limits of a difference series (NaN left out)."""
    d = np.asarray(difference, float)
    d = d[np.isfinite(d)]
    if d.size == 0:
        return Agreement(axis, chute, 0, math.nan, math.nan, math.nan, (math.nan, math.nan))
    bias = float(d.mean())
    spread = float(d.std(ddof=1)) if d.size > 1 else 0.0
    return Agreement(
        axis, chute, int(d.size), bias, float(np.sqrt(np.mean(d * d))), float(np.max(np.abs(d))), (bias - 1.96 * spread, bias + 1.96 * spread)
    )

"""The drogue-angle convention: body-frame directions <-> pitch and yaw.

DESIGN.md fixes it, after the reference paper's equations 17 and 18:

* ``d`` is the unit vector from a drogue's attach point toward its canopy, in the
  capsule body frame B (x_B along the symmetry axis toward the apex and the
  drogues);
* pitch ``phi = atan2(d_z, d_x)``, yaw ``xi = atan2(d_y, d_x)``, in degrees;
* the *effective* drogue is the normalized mean of the chutes' unit vectors (the
  paper's average tension vector).

Everything here is vectorized over leading dimensions and does no I/O.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray


def direction_to_angles(direction_b: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pitch and yaw of body-frame directions.

    Parameters
    ----------
    direction_b : array_like, shape (..., 3)
        Directions in the body frame B (need not be unit length).

    Returns
    -------
    pitch_deg, yaw_deg : ndarray, shape (...)
        ``atan2(d_z, d_x)`` and ``atan2(d_y, d_x)`` in degrees.
    """
    d = np.asarray(direction_b, dtype=np.float64)
    if d.shape[-1:] != (3,):
        raise ValueError(f"direction_b must have shape (..., 3), got {d.shape}")
    pitch_deg = np.degrees(np.arctan2(d[..., 2], d[..., 0]))
    yaw_deg = np.degrees(np.arctan2(d[..., 1], d[..., 0]))
    return pitch_deg, yaw_deg


def angles_to_direction(pitch_deg: ArrayLike, yaw_deg: ArrayLike) -> NDArray[np.float64]:
    """Unit body-frame direction with the given pitch and yaw.

    The inverse of :func:`direction_to_angles` for ``|pitch|, |yaw| < 90`` deg
    (the direction then has ``d_x > 0``): ``d ~ (1, tan(yaw), tan(pitch))``.

    Parameters
    ----------
    pitch_deg, yaw_deg : array_like, shape (...)
        Pitch and yaw in degrees; they broadcast against each other.

    Returns
    -------
    ndarray, shape (..., 3)
        Unit vectors in the body frame B.
    """
    phi = np.radians(np.asarray(pitch_deg, dtype=np.float64))
    xi = np.radians(np.asarray(yaw_deg, dtype=np.float64))
    phi, xi = np.broadcast_arrays(phi, xi)
    # (cos phi cos xi, cos phi sin xi, sin phi cos xi) has d_z/d_x = tan phi and
    # d_y/d_x = tan xi, and stays finite at +-90 deg where tan does not.
    d = np.stack([np.cos(phi) * np.cos(xi), np.cos(phi) * np.sin(xi), np.sin(phi) * np.cos(xi)], axis=-1)
    return d / np.linalg.norm(d, axis=-1, keepdims=True)


def effective_direction(*directions_b: ArrayLike) -> NDArray[np.float64]:
    """The effective drogue: the normalized mean of the chutes' unit vectors.

    Parameters
    ----------
    *directions_b : array_like, shape (..., 3)
        One body-frame direction array per chute (normalized here first).

    Returns
    -------
    ndarray, shape (..., 3)
        Unit vectors of the average tension direction. NaN where any chute is NaN.
    """
    if not directions_b:
        raise ValueError("effective_direction needs at least one chute direction")
    units = [np.asarray(d, dtype=np.float64) for d in directions_b]
    units = [d / np.linalg.norm(d, axis=-1, keepdims=True) for d in units]
    mean = np.mean(np.stack(units, axis=0), axis=0)
    return mean / np.linalg.norm(mean, axis=-1, keepdims=True)

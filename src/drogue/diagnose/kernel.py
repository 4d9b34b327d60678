"""The measurement side's forward model compiled: riser angles to the effective pitch and yaw a tracker reads.

A diagnosis predicts the measurement some hundred thousand times (every trial of every fit, every column of its
Jacobians); in numpy each prediction is a few dozen array operations on a thousand samples, and their overhead, not
their arithmetic, was its cost. :func:`seen_angles` does the same in one pass per sample: each chute's riser angles to its direction,
through the camera (a rotated mounting, a lens whose k1 differs from the calibration's, the ray back onto the riser's
sphere), the chutes' weighted mean, its pitch and yaw. It is checked against OpenCV's projection and the tracker's own inverse
(``tests/diagnose/test_measurement_kernel.py``).

Compiled at first use and cached on disk as the simulator's kernels are (:mod:`drogue.simulate.kernel`); every number
the compiled code reads is defined in this file.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_JIT = {"cache": True, "nogil": True, "error_model": "numpy"}
DEG = 180.0 / math.pi

#: Newton steps on the nominal lens at most; from the true lens's ideal point a few reach rounding.
LENS_STEPS = 12
#: A point whose reprojection misses by more (in normalized units, about 1e-6 px at f = 841.9 px) did not converge:
#: NaN, as :func:`drogue.camera.undistort_pixels` reports it.
LENS_TOLERANCE = 1.2e-9


@njit(**_JIT)
def _distort(x, y, k1, k2, k3, p1, p2):
    """The Brown/Bouguet distortion of the ideal normalized point (x, y): (xd, yd)."""
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x), y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y


@njit(**_JIT)
def _undistort(xd, yd, x, y, k1, k2, k3, p1, p2):
    """The ideal normalized point whose distortion is (xd, yd), by Newton from (x, y) (the step of
    :func:`drogue.camera.undistort_pixels`, compiled): (x, y), NaN when it does not converge (beyond where the
    distortion folds back)."""
    for _ in range(LENS_STEPS):
        fx, fy = _distort(x, y, k1, k2, k3, p1, p2)
        ex, ey = fx - xd, fy - yd
        if ex * ex + ey * ey < 1e-32:
            return x, y
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        slope = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)  # d(radial)/d(r2)
        a = radial + 2.0 * x * x * slope + 2.0 * p1 * y + 6.0 * p2 * x
        b = 2.0 * x * y * slope + 2.0 * p1 * x + 2.0 * p2 * y  # the Jacobian [[a, b], [b, d]] is symmetric
        d = radial + 2.0 * y * y * slope + 6.0 * p1 * y + 2.0 * p2 * x
        det = a * d - b * b
        x, y = x - (d * ex - b * ey) / det, y - (a * ey - b * ex) / det
    fx, fy = _distort(x, y, k1, k2, k3, p1, p2)
    if not (fx - xd) ** 2 + (fy - yd) ** 2 < LENS_TOLERANCE * LENS_TOLERANCE:
        return math.nan, math.nan
    return x, y


@njit(**_JIT)
def _through_camera(dx, dy, dz, attach, trailing, rotation, position, turn, lens, delta_k1):
    """One riser direction (dx, dy, dz) as the tracker reads it through the nominal calibration (see
    :func:`seen_angles`): its three components, NaN where the vent leaves the camera's view."""
    vx = attach[0] + trailing * dx - position[0]
    vy = attach[1] + trailing * dy - position[1]
    vz = attach[2] + trailing * dz - position[2]
    # R^T (vent - c) in the nominal camera, then turn^T of it in the true one
    rx = rotation[0, 0] * vx + rotation[1, 0] * vy + rotation[2, 0] * vz
    ry = rotation[0, 1] * vx + rotation[1, 1] * vy + rotation[2, 1] * vz
    rz = rotation[0, 2] * vx + rotation[1, 2] * vy + rotation[2, 2] * vz
    sx = turn[0, 0] * rx + turn[1, 0] * ry + turn[2, 0] * rz
    sy = turn[0, 1] * rx + turn[1, 1] * ry + turn[2, 1] * rz
    sz = turn[0, 2] * rx + turn[1, 2] * ry + turn[2, 2] * rz
    if delta_k1 != 0.0:
        if not sz > 0.0:
            return math.nan, math.nan, math.nan
        x, y = sx / sz, sy / sz
        k1, k2, k3, p1, p2 = lens[0], lens[1], lens[2], lens[3], lens[4]
        xd, yd = _distort(x, y, k1 + delta_k1, k2, k3, p1, p2)  # the true lens
        sx, sy = _undistort(xd, yd, x, y, k1, k2, k3, p1, p2)  # read through the nominal one
        sz = 1.0
    norm = math.sqrt(sx * sx + sy * sy + sz * sz)
    # back into B, unit
    bx = (rotation[0, 0] * sx + rotation[0, 1] * sy + rotation[0, 2] * sz) / norm
    by = (rotation[1, 0] * sx + rotation[1, 1] * sy + rotation[1, 2] * sz) / norm
    bz = (rotation[2, 0] * sx + rotation[2, 1] * sy + rotation[2, 2] * sz) / norm
    ox, oy, oz = position[0] - attach[0], position[1] - attach[1], position[2] - attach[2]
    b = bx * ox + by * oy + bz * oz
    disc = b * b - (ox * ox + oy * oy + oz * oz - trailing * trailing)
    s = -b + math.sqrt(disc) if disc >= 0.0 else math.nan
    # the far intersection with the riser's sphere, from the attach point
    return (ox + s * bx) / trailing, (oy + s * by) / trailing, (oz + s * bz) / trailing


@njit(**_JIT)
def seen_angles(pitch_deg, yaw_deg, camera_on, attach, trailing, rotation, position, turn, lens, delta_k1, weights):
    """The effective pitch and yaw a tracker reads from per-chute riser angles.

    Parameters
    ----------
    pitch_deg, yaw_deg : ndarray (C, N)
        True riser pitch and yaw in B, per chute (or one row of the effective drogue), deg.
    camera_on : bool
        Whether the directions go through the camera (a mounting or lens effect is fitted); else they are read as
        they are.
    attach : ndarray (C, 3)
        Each chute's attach point in B, m.
    trailing : ndarray (C,)
        Each chute's trailing distance, m.
    rotation : ndarray (3, 3)
        The nominal mounting, R_body_from_camera.
    position : ndarray (3,)
        The camera's position in B, m.
    turn : ndarray (3, 3)
        The true camera's rotation about its own axes (``R_true = R_nominal @ turn``; the identity for none).
    lens : ndarray (5,)
        The nominal k1, k2, k3, p1, p2.
    delta_k1 : float
        The true lens's k1 less the nominal's (0: the lens is the calibration's).
    weights : ndarray (C,)
        Each chute's weight in the mean direction.

    Returns
    -------
    pitch_deg, yaw_deg : ndarray (N,)
        ``atan2(d_z, d_x)`` and ``atan2(d_y, d_x)`` of the weighted mean of the unit directions read, deg; NaN where
        a vent leaves the view or an angle is NaN.
    """
    chutes, n = pitch_deg.shape[0], pitch_deg.shape[1]
    pitch = np.empty(n)
    yaw = np.empty(n)
    for k in range(n):
        mx = my = mz = 0.0
        for c in range(chutes):
            phi, xi = pitch_deg[c, k] / DEG, yaw_deg[c, k] / DEG  # as drogue.angles.angles_to_direction
            dx, dy, dz = math.cos(phi) * math.cos(xi), math.cos(phi) * math.sin(xi), math.sin(phi) * math.cos(xi)
            size = math.sqrt(dx * dx + dy * dy + dz * dz)
            dx, dy, dz = dx / size, dy / size, dz / size
            if camera_on:
                dx, dy, dz = _through_camera(dx, dy, dz, attach[c], trailing[c], rotation, position, turn, lens, delta_k1)
            mx += weights[c] * dx
            my += weights[c] * dy
            mz += weights[c] * dz
        pitch[k] = math.atan2(mz, mx) * DEG
        yaw[k] = math.atan2(my, mx) * DEG
    return pitch, yaw

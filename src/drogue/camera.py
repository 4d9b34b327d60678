"""The camera stage: the Brown/Bouguet lens model and the camera mounting.

Conventions (docs/conventions.md, fixed):

* OpenCV's pinhole with "plumb_bob" distortion ``D = [k1, k2, p1, p2, k3]``,
  ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``; pixel origin at the centre of the
  top-left pixel; pixels are ``(u, v)`` = (column, row).
* Camera frame C: x right, y down, z along the optical axis.
* Body frame B: origin at the capsule CG, x_B toward the apex and the drogues.
  A camera ray maps to the body as ``r_B = R_body_from_camera @ r_C``; the camera
  sits at ``camera_position_body_m`` in B.

Everything is vectorized over leading dimensions of point arrays, and pure: the
only state is the per-camera cache of remap tables for whole-frame undistortion.
Reading and writing calibration files is :mod:`drogue.calibration`'s job.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, replace

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from drogue.angles import angles_to_direction, direction_to_angles
from drogue.errors import DrogueError

#: Convergence target of :func:`undistort_pixels`, in pixels of reprojection error.
UNDISTORT_TOLERANCE_PX = 1e-6
#: Where :func:`undistort_pixels` starts Newton: OpenCV's fixed-point iteration, this far (a few steps more than
#: its default five, which leave a PA-1 corner a few hundredths of a pixel off).
_OPENCV_START = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 20, 1e-10)


@dataclass(frozen=True)
class Mounting:
    """Where the camera sits on the capsule and how it is turned.

    Attributes
    ----------
    R_body_from_camera : tuple of 3 tuples of 3 floats
        Rotation taking camera-frame vectors to body-frame vectors, row-major.
    camera_position_body_m : tuple of 3 floats
        Camera's perspective centre in the body frame B, metres.
    """

    R_body_from_camera: tuple[tuple[float, float, float], ...]
    camera_position_body_m: tuple[float, float, float]

    @property
    def rotation(self) -> NDArray[np.float64]:
        """``R_body_from_camera`` as a (3, 3) array."""
        return np.array(self.R_body_from_camera, dtype=np.float64)

    @property
    def position_m(self) -> NDArray[np.float64]:
        """``camera_position_body_m`` as a (3,) array, metres."""
        return np.array(self.camera_position_body_m, dtype=np.float64)


@dataclass(frozen=True)
class Camera:
    """A calibrated camera: image size, intrinsics, Brown/Bouguet distortion, mounting.

    Attributes
    ----------
    width_px, height_px : int
        Image size in pixels.
    fx_px, fy_px : float
        Focal lengths in pixels.
    cx_px, cy_px : float
        Principal point in pixels (OpenCV convention: origin at the top-left
        pixel's centre).
    k1, k2, p1, p2, k3 : float
        Brown/Bouguet distortion coefficients of normalized image coordinates
        (dimensionless), in OpenCV's order and meaning.
    mounting : Mounting or None
        Camera pose in the capsule body frame; ``None`` for a camera calibrated
        on the bench whose mounting is not yet known (body-frame operations then
        raise a :class:`~drogue.errors.DrogueError`).
    name : str
        Free-text label (shown in reports and run files).
    source : str
        Where the calibration came from (file path), used in error messages.
    frame_rate_fps : float or None
        How fast the camera ran, frames/s, when its calibration file says (``timing``): what
        film time runs at, whatever rate the digitized movie plays at.
    """

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float
    k1: float = 0.0
    k2: float = 0.0
    p1: float = 0.0
    p2: float = 0.0
    k3: float = 0.0
    mounting: Mounting | None = None
    name: str = ""
    source: str = ""
    frame_rate_fps: float | None = None

    @property
    def K(self) -> NDArray[np.float64]:
        """The (3, 3) camera matrix."""
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    @property
    def D(self) -> NDArray[np.float64]:
        """The (5,) distortion vector ``[k1, k2, p1, p2, k3]``."""
        return np.array([self.k1, self.k2, self.p1, self.p2, self.k3], dtype=np.float64)

    @property
    def size(self) -> tuple[int, int]:
        """``(width_px, height_px)``, OpenCV's ``dsize`` order."""
        return (self.width_px, self.height_px)

    def require_mounting(self) -> Mounting:
        """The mounting, or a clear error naming the calibration if it has none."""
        if self.mounting is None:
            where = f"calibration {self.source}" if self.source else "this calibration"
            raise DrogueError(f"{where}: field 'mounting' is missing: body-frame angles need R_body_from_camera and camera_position_body_m")
        return self.mounting


def scaled_to(camera: Camera, width_px: int, height_px: int) -> Camera:
    """The same camera scanned at another resolution.

    Focal lengths scale with the image; the principal point scales about the pixel
    grid's corner (pixel centres at integers: ``c' = (c + 0.5) s - 0.5``); the
    distortion coefficients act on normalized coordinates and do not change.
    """
    sx, sy = width_px / camera.width_px, height_px / camera.height_px
    return replace(
        camera,
        width_px=int(width_px),
        height_px=int(height_px),
        fx_px=camera.fx_px * sx,
        fy_px=camera.fy_px * sy,
        cx_px=(camera.cx_px + 0.5) * sx - 0.5,
        cy_px=(camera.cy_px + 0.5) * sy - 0.5,
        name=f"{camera.name} (scaled to {width_px}x{height_px})",
    )


# --- normalized coordinates <-> pixels -------------------------------------------------


def _as_points(points: ArrayLike, dim: int, name: str) -> NDArray[np.float64]:
    p = np.asarray(points, dtype=np.float64)
    if p.shape[-1:] != (dim,):
        raise ValueError(f"{name} must have shape (..., {dim}), got {p.shape}")
    return p


def distort_normalized(camera: Camera, xy: ArrayLike) -> NDArray[np.float64]:
    """Apply the Brown/Bouguet distortion to ideal normalized coordinates.

    Parameters
    ----------
    camera : Camera
    xy : array_like, shape (..., 2)
        Ideal (pinhole) normalized image coordinates ``(X/Z, Y/Z)``.

    Returns
    -------
    ndarray, shape (..., 2)
        Distorted normalized coordinates, as OpenCV's ``projectPoints`` computes
        them before applying K.
    """
    xy = _as_points(xy, 2, "xy")
    x, y = xy[..., 0], xy[..., 1]
    r2 = x * x + y * y
    radial = 1.0 + r2 * (camera.k1 + r2 * (camera.k2 + r2 * camera.k3))
    xd = x * radial + 2.0 * camera.p1 * x * y + camera.p2 * (r2 + 2.0 * x * x)
    yd = y * radial + camera.p1 * (r2 + 2.0 * y * y) + 2.0 * camera.p2 * x * y
    return np.stack([xd, yd], axis=-1)


def normalized_to_pixels(camera: Camera, xy: ArrayLike) -> NDArray[np.float64]:
    """Apply K: normalized coordinates (..., 2) -> pixels (..., 2), no distortion."""
    xy = _as_points(xy, 2, "xy")
    return np.stack([camera.fx_px * xy[..., 0] + camera.cx_px, camera.fy_px * xy[..., 1] + camera.cy_px], axis=-1)


def pixels_to_normalized(camera: Camera, uv: ArrayLike) -> NDArray[np.float64]:
    """Remove K: pixels (..., 2) -> normalized coordinates (..., 2), no distortion."""
    uv = _as_points(uv, 2, "uv")
    return np.stack([(uv[..., 0] - camera.cx_px) / camera.fx_px, (uv[..., 1] - camera.cy_px) / camera.fy_px], axis=-1)


def undistort_pixels(camera: Camera, uv: ArrayLike, max_iterations: int = 30) -> NDArray[np.float64]:
    """Ideal normalized coordinates of distorted pixels (the lens model's inverse).

    Newton's method on the full 5-coefficient model, iterated until the reprojection
    error is below :data:`UNDISTORT_TOLERANCE_PX`, checked per point. It starts from
    OpenCV's ``undistortPoints`` run to :data:`_OPENCV_START` (fixed-point steps, which
    report no point that did not converge), so that the first check usually finds every
    point converged: a fifth of the cost of Newton from the distorted position on a few
    dozen points (a rim's, a frame's vents), where numpy's per-call overhead is the cost.
    A point OpenCV gives no estimate of starts from its distorted position.

    Parameters
    ----------
    camera : Camera
    uv : array_like, shape (..., 2)
        Distorted pixel coordinates.
    max_iterations : int
        Newton steps at most.

    Returns
    -------
    ndarray, shape (..., 2)
        Ideal normalized coordinates ``(X/Z, Y/Z)``; NaN where the iteration did
        not converge (a point beyond where the distortion folds back) or the
        input was NaN.
    """
    uv = _as_points(uv, 2, "uv")
    flat = uv.reshape(-1, 2)
    fx_px, fy_px = camera.fx_px, camera.fy_px
    tx, ty = (flat[:, 0] - camera.cx_px) / fx_px, (flat[:, 1] - camera.cy_px) / fy_px
    start = cv2.undistortPoints(flat.reshape(-1, 1, 2), camera.K, camera.D, criteria=_OPENCV_START).reshape(-1, 2)
    x, y = start[:, 0].copy(), start[:, 1].copy()
    no_start = ~(np.isfinite(x) & np.isfinite(y))
    x[no_start], y[no_start] = tx[no_start], ty[no_start]
    k1, k2, k3, p1, p2 = camera.k1, camera.k2, camera.k3, camera.p1, camera.p2
    tolerance2 = UNDISTORT_TOLERANCE_PX**2
    for _ in range(max_iterations):
        r2 = x * x + y * y
        radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
        xy2 = 2.0 * x * y
        ex = x * radial + p1 * xy2 + p2 * (r2 + 2.0 * x * x) - tx
        ey = y * radial + p1 * (r2 + 2.0 * y * y) + p2 * xy2 - ty
        error2_px = (ex * fx_px) ** 2 + (ey * fy_px) ** 2
        converged = error2_px < tolerance2
        if (converged | np.isnan(error2_px)).all():
            break
        dradial = k1 + r2 * (2.0 * k2 + 3.0 * r2 * k3)  # d(radial)/d(r2)
        j11 = radial + 2.0 * x * x * dradial + 2.0 * p1 * y + 6.0 * p2 * x
        j12 = xy2 * dradial + 2.0 * p1 * x + 2.0 * p2 * y
        j22 = radial + 2.0 * y * y * dradial + 6.0 * p1 * y + 2.0 * p2 * x
        det = j11 * j22 - j12 * j12  # the Jacobian is symmetric
        x, y = x - (j22 * ex - j12 * ey) / det, y - (j11 * ey - j12 * ex) / det
    out = np.column_stack([x, y])
    out[~converged] = np.nan
    return out.reshape(uv.shape)


def pixels_to_undistorted_pixels(camera: Camera, uv: ArrayLike) -> NDArray[np.float64]:
    """Distorted pixels (..., 2) -> the pixels an ideal pinhole with the same K would see."""
    return normalized_to_pixels(camera, undistort_pixels(camera, uv))


def undistorted_pixels_to_pixels(camera: Camera, uv_ideal: ArrayLike) -> NDArray[np.float64]:
    """Ideal pinhole pixels (..., 2) -> distorted pixels of the real lens."""
    return normalized_to_pixels(camera, distort_normalized(camera, pixels_to_normalized(camera, uv_ideal)))


# --- 3-D points and rays -------------------------------------------------------------


def project_camera_points(camera: Camera, points_c: ArrayLike) -> NDArray[np.float64]:
    """Project camera-frame points to distorted pixels.

    Parameters
    ----------
    camera : Camera
    points_c : array_like, shape (..., 3)
        Points (or ray directions) in the camera frame C, any length unit.

    Returns
    -------
    ndarray, shape (..., 2)
        Distorted pixel coordinates; NaN for points not in front of the camera
        (``z <= 0``).
    """
    p = _as_points(points_c, 3, "points_c")
    z = p[..., 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        xy = p[..., :2] / np.where(z > 0, z, np.nan)[..., None]
    return normalized_to_pixels(camera, distort_normalized(camera, xy))


def pixels_to_camera_rays(camera: Camera, uv: ArrayLike) -> NDArray[np.float64]:
    """Unit camera-frame rays through distorted pixels.

    Parameters
    ----------
    camera : Camera
    uv : array_like, shape (..., 2)
        Distorted pixel coordinates.

    Returns
    -------
    ndarray, shape (..., 3)
        Unit vectors in the camera frame C.
    """
    xy = undistort_pixels(camera, uv)
    rays = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], axis=-1)
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def camera_to_body(camera: Camera, vectors_c: ArrayLike) -> NDArray[np.float64]:
    """Rotate camera-frame vectors (..., 3) into the body frame: ``r_B = R r_C``."""
    v = _as_points(vectors_c, 3, "vectors_c")
    return v @ camera.require_mounting().rotation.T


def body_to_camera(camera: Camera, vectors_b: ArrayLike) -> NDArray[np.float64]:
    """Rotate body-frame vectors (..., 3) into the camera frame: ``r_C = R^T r_B``."""
    v = _as_points(vectors_b, 3, "vectors_b")
    return v @ camera.require_mounting().rotation


def project_body_points(camera: Camera, points_b_m: ArrayLike) -> NDArray[np.float64]:
    """Project body-frame points to distorted pixels.

    Parameters
    ----------
    camera : Camera
    points_b_m : array_like, shape (..., 3)
        Points in the body frame B, metres (for instance a drogue vent).

    Returns
    -------
    ndarray, shape (..., 2)
        Distorted pixel coordinates; NaN behind the camera.
    """
    p = _as_points(points_b_m, 3, "points_b_m")
    mounting = camera.require_mounting()
    return project_camera_points(camera, body_to_camera(camera, p - mounting.position_m))


def pixels_to_angles(camera: Camera, uv: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Pitch and yaw of the camera ray through distorted pixels.

    pixel -> ideal normalized coordinates -> camera ray -> body frame ->
    ``(atan2(d_z, d_x), atan2(d_y, d_x))``. These are the angles *seen from the
    camera*; the angles at a drogue's attach point need the vehicle geometry
    (the paper's limitation 3), which the angles stage applies on top.

    Parameters
    ----------
    camera : Camera
    uv : array_like, shape (..., 2)
        Distorted pixel coordinates.

    Returns
    -------
    pitch_deg, yaw_deg : ndarray, shape (...)
        Degrees.
    """
    return direction_to_angles(camera_to_body(camera, pixels_to_camera_rays(camera, uv)))


def angles_to_pixels(camera: Camera, pitch_deg: ArrayLike, yaw_deg: ArrayLike) -> NDArray[np.float64]:
    """Distorted pixels of the camera ray with the given body-frame pitch and yaw.

    The inverse of :func:`pixels_to_angles` (used by the synthetic film generator
    and the manual-click mode).

    Parameters
    ----------
    camera : Camera
    pitch_deg, yaw_deg : array_like, shape (...)
        Degrees, ``|angle| < 90``.

    Returns
    -------
    ndarray, shape (..., 2)
        Distorted pixel coordinates; NaN for rays behind the camera.
    """
    return project_camera_points(camera, body_to_camera(camera, angles_to_direction(pitch_deg, yaw_deg)))


# --- whole frames ----------------------------------------------------------------------


@functools.lru_cache(maxsize=8)
def undistort_maps(camera: Camera) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Remap tables for undistorting whole frames, built once per camera and cached.

    The undistorted frame is the ideal pinhole view with the same K and size.

    Returns
    -------
    map_x, map_y : ndarray, shape (height_px, width_px), float32
        For each output pixel, the distorted source pixel (``cv2.remap`` input).
    """
    map_x, map_y = cv2.initUndistortRectifyMap(camera.K, camera.D, None, camera.K, camera.size, cv2.CV_32FC1)
    map_x.setflags(write=False)
    map_y.setflags(write=False)
    return map_x, map_y


def undistort_frame(camera: Camera, image: NDArray, interpolation: int = cv2.INTER_LINEAR) -> NDArray:
    """Undistort a whole frame into the ideal pinhole view with the same K.

    Parameters
    ----------
    camera : Camera
    image : ndarray, shape (height_px, width_px) or (height_px, width_px, channels)
    interpolation : int
        An OpenCV interpolation flag.

    Returns
    -------
    ndarray
        Same shape and dtype; pixels with no source are black.
    """
    if image.shape[:2] != (camera.height_px, camera.width_px):
        raise DrogueError(
            f"frame is {image.shape[1]}x{image.shape[0]} but calibration {camera.source or camera.name} is {camera.width_px}x{camera.height_px}"
        )
    map_x, map_y = undistort_maps(camera)
    return cv2.remap(image, map_x, map_y, interpolation, borderMode=cv2.BORDER_CONSTANT)


# --- properties of a lens --------------------------------------------------------------


def border_pixels(camera: Camera, step_px: float = 1.0) -> NDArray[np.float64]:
    """Pixel centres along the four edges of the frame, shape (N, 2)."""
    w, h = camera.width_px - 1.0, camera.height_px - 1.0
    us = np.append(np.arange(0.0, w, step_px), w)
    vs = np.append(np.arange(0.0, h, step_px), h)
    edges = [
        np.stack([us, np.zeros_like(us)], -1),
        np.stack([us, np.full_like(us, h)], -1),
        np.stack([np.zeros_like(vs), vs], -1),
        np.stack([np.full_like(vs, w), vs], -1),
    ]
    return np.concatenate(edges)


def max_border_distortion_px(camera: Camera) -> float:
    """Largest displacement between distorted and undistorted position on the frame border.

    Returns
    -------
    float
        Pixels: ``max |uv - K undistort(uv)|`` over every border pixel.
    """
    uv = border_pixels(camera)
    return float(np.nanmax(np.linalg.norm(pixels_to_undistorted_pixels(camera, uv) - uv, axis=-1)))


def radial_fold_radius(camera: Camera, r_max: float = 3.0, samples: int = 6001) -> float | None:
    """Ideal normalized radius where the radial distortion folds back, if it does.

    The radial mapping ``r_d = r (1 + k1 r^2 + k2 r^4 + k3 r^6)`` must grow with
    ``r``; where its derivative first reaches zero, distinct rays land on the same
    pixel and the model cannot be inverted beyond.

    Returns
    -------
    float or None
        The normalized radius of the first fold within ``[0, r_max]``, or None.
    """
    r = np.linspace(0.0, r_max, samples)
    r2 = r * r
    derivative = 1.0 + 3.0 * camera.k1 * r2 + 5.0 * camera.k2 * r2**2 + 7.0 * camera.k3 * r2**3
    bad = np.nonzero(derivative <= 0.0)[0]
    return float(r[bad[0]]) if bad.size else None


def corner_ideal_radius(camera: Camera) -> float:
    """Ideal normalized radius needed to reach the frame's farthest corner.

    Returns the radius of the farthest corner's ray (NaN if the lens model cannot
    reach it, i.e. the distortion folds back before the corner).
    """
    corners = np.array([[0.0, 0.0], [camera.width_px - 1.0, 0.0], [0.0, camera.height_px - 1.0], [camera.width_px - 1.0, camera.height_px - 1.0]])
    xy = undistort_pixels(camera, corners)
    return float(np.max(np.linalg.norm(xy, axis=-1)))

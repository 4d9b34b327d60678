"""Calibration files: reading, validating and writing cameras, and making them.

A calibration file is YAML (see ``calibration/pa1_camera.yaml``)::

    format: drogue.camera/1
    name: ...
    image: {width_px: 1920, height_px: 1080}
    intrinsics: {fx_px: 841.9, fy_px: 841.9, cx_px: 830.0, cy_px: 540.0, lens_focal_length_mm: 5.9}
    distortion: {model: plumb_bob, k1: ..., k2: ..., p1: 0.0, p2: 0.0, k3: ..., source: ...}
    mounting: {R_body_from_camera: [[...], [...], [...]], camera_position_body_m: [x, y, z], source: ...}
    timing: {frame_rate_fps: 200.0, source: ...}     # how fast the camera ran (optional)

Two ways to make one: :func:`fit_radial_curve` fits k1, k2, k3 to a lens maker's
radial distortion curve (what the PA-1 analysis did), and
:func:`calibrate_checkerboard` runs OpenCV's calibration on checkerboard shots.

Every problem with a file is a :class:`~drogue.errors.DrogueError` whose one-line
message names the file and the field.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import cv2
import numpy as np
import pandas as pd
import yaml
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from drogue.atomic import write_atomic
from drogue.camera import Camera, Mounting, corner_ideal_radius, max_border_distortion_px, radial_fold_radius
from drogue.errors import DrogueError, read_yaml_mapping, validation_message

FORMAT = "drogue.camera/1"
PA1_CAMERA_FILE = "pa1_camera.yaml"

# --- where the shipped calibration lives ------------------------------------------------


def shipped_dir(folder: str) -> Path:
    """A folder of files shipped with drogue (``calibration``, ``scenarios``).

    Installed wheels carry it as ``drogue/data/<folder>``; an editable install or a
    source checkout uses the repository's top-level ``<folder>/``.
    """
    packaged = resources.files("drogue") / "data" / folder
    if packaged.is_dir():
        return Path(str(packaged))
    checkout = Path(__file__).resolve().parents[2] / folder
    if checkout.is_dir():
        return checkout
    raise DrogueError(f"the shipped {folder} folder is missing from this installation of drogue")


def calibration_dir() -> Path:
    """The folder of shipped calibration files (see :func:`shipped_dir`)."""
    return shipped_dir("calibration")


def default_camera_path() -> Path:
    """Path of the shipped PA-1 camera calibration."""
    return calibration_dir() / PA1_CAMERA_FILE


# --- the file schema --------------------------------------------------------------------

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


class _Image(_Strict):
    width_px: Annotated[int, Field(gt=0)]
    height_px: Annotated[int, Field(gt=0)]


class _Intrinsics(_Strict):
    fx_px: Positive
    fy_px: Positive
    cx_px: Finite
    cy_px: Finite
    lens_focal_length_mm: Positive | None = None


class _Distortion(_Strict):
    model: Literal["plumb_bob"] = "plumb_bob"
    k1: Finite
    k2: Finite
    p1: Finite
    p2: Finite
    k3: Finite
    source: str = ""
    fit: dict[str, Any] | None = None


class _Mounting(_Strict):
    R_body_from_camera: list[list[Finite]]
    camera_position_body_m: list[Finite]
    source: str = ""

    @field_validator("R_body_from_camera")
    @classmethod
    def _rotation(cls, value: list[list[float]]) -> list[list[float]]:
        R = np.asarray(value, dtype=float)
        if R.shape != (3, 3):
            raise ValueError(f"must be 3 rows of 3 numbers, got shape {R.shape}")
        error = float(np.max(np.abs(R @ R.T - np.eye(3))))
        if error > 1e-6 or np.linalg.det(R) < 0:
            raise ValueError(f"is not a rotation matrix (|R R^T - I| = {error:.2g}, det = {np.linalg.det(R):.4f})")
        return value

    @field_validator("camera_position_body_m")
    @classmethod
    def _position(cls, value: list[float]) -> list[float]:
        if len(value) != 3:
            raise ValueError(f"must be 3 numbers (x, y, z in metres), got {len(value)}")
        return value


class _Timing(_Strict):
    frame_rate_fps: Positive
    source: str = ""


class _CameraFile(_Strict):
    format: Literal["drogue.camera/1"]
    name: str = ""
    image: _Image
    intrinsics: _Intrinsics
    distortion: _Distortion
    mounting: _Mounting | None = None
    timing: _Timing | None = None
    notes: str = ""


# --- reading and writing ------------------------------------------------------------------


@dataclass(frozen=True)
class CameraFile:
    """A calibration file as read: the camera plus what the file says about it.

    Attributes
    ----------
    camera : Camera
    path : Path
    lens_focal_length_mm : float or None
        The lens's nominal focal length, needed to read a radial curve in mm.
    distortion_source, mounting_source : str
        Free-text provenance of the distortion and the mounting.
    distortion_fit : dict or None
        Residuals of the fit that produced the distortion, if one did.
    frame_rate_fps : float or None
        How fast the camera ran, frames/s (what film time runs at), if the file says.
    frame_rate_source : str
        Where that rate comes from.
    notes : str
    """

    camera: Camera
    path: Path
    lens_focal_length_mm: float | None = None
    distortion_source: str = ""
    mounting_source: str = ""
    distortion_fit: dict[str, Any] | None = None
    frame_rate_fps: float | None = None
    frame_rate_source: str = ""
    notes: str = ""


def read_camera_file(path: str | os.PathLike) -> CameraFile:
    """Read and validate a calibration file.

    Raises
    ------
    DrogueError
        One line naming the file and the field: missing, NaN, non-physical
        (focal length <= 0, principal point outside the image, a rotation that is
        not one) or a distortion that folds back inside the frame.
    """
    path = Path(path)
    raw = read_yaml_mapping(path, "calibration file", f"a YAML mapping with 'format: {FORMAT}'")
    try:
        model = _CameraFile.model_validate(raw)
    except ValidationError as exc:
        raise DrogueError(validation_message(path, exc)) from None

    intr, img = model.intrinsics, model.image
    if not 0 <= intr.cx_px <= img.width_px - 1:
        raise DrogueError(f"{path}: field 'intrinsics.cx_px': {intr.cx_px} is outside the image (0..{img.width_px - 1})")
    if not 0 <= intr.cy_px <= img.height_px - 1:
        raise DrogueError(f"{path}: field 'intrinsics.cy_px': {intr.cy_px} is outside the image (0..{img.height_px - 1})")
    mounting = None
    if model.mounting is not None:
        mounting = Mounting(
            R_body_from_camera=tuple(tuple(float(v) for v in row) for row in model.mounting.R_body_from_camera),
            camera_position_body_m=tuple(float(v) for v in model.mounting.camera_position_body_m),
        )
    d = model.distortion
    camera = Camera(
        width_px=img.width_px,
        height_px=img.height_px,
        fx_px=intr.fx_px,
        fy_px=intr.fy_px,
        cx_px=intr.cx_px,
        cy_px=intr.cy_px,
        k1=d.k1,
        k2=d.k2,
        p1=d.p1,
        p2=d.p2,
        k3=d.k3,
        mounting=mounting,
        name=model.name,
        source=str(path),
        frame_rate_fps=model.timing.frame_rate_fps if model.timing else None,
    )
    check_distortion_invertible(camera, f"{path}: field 'distortion'")
    return CameraFile(
        camera=camera,
        path=path,
        lens_focal_length_mm=intr.lens_focal_length_mm,
        distortion_source=d.source,
        mounting_source=model.mounting.source if model.mounting else "",
        distortion_fit=d.fit,
        frame_rate_fps=camera.frame_rate_fps,
        frame_rate_source=model.timing.source if model.timing else "",
        notes=model.notes,
    )


def load_camera(path: str | os.PathLike | None = None) -> Camera:
    """The camera of a calibration file (default: the shipped PA-1 camera)."""
    return read_camera_file(default_camera_path() if path is None else path).camera


def check_distortion_invertible(camera: Camera, where: str) -> None:
    """Raise if the radial distortion folds back before the frame's farthest corner."""
    fold = radial_fold_radius(camera)
    reach = corner_ideal_radius(camera)
    if fold is not None and (not math.isfinite(reach) or fold <= reach):
        raise DrogueError(
            f"{where}: the distortion folds back at normalized radius {fold:.3f}, inside the frame "
            f"(k1={camera.k1:.6g}, k2={camera.k2:.6g}, k3={camera.k3:.6g})"
        )
    if not math.isfinite(reach):
        raise DrogueError(f"{where}: the lens model cannot be inverted at the frame's corners")


def camera_file_dict(
    camera: Camera,
    *,
    lens_focal_length_mm: float | None = None,
    distortion_source: str = "",
    distortion_fit: dict[str, Any] | None = None,
    mounting_source: str = "",
    frame_rate_fps: float | None = None,
    frame_rate_source: str = "",
    notes: str = "",
) -> dict[str, Any]:
    """The YAML mapping of a calibration file for ``camera``."""
    intrinsics: dict[str, Any] = {
        "fx_px": float(camera.fx_px),
        "fy_px": float(camera.fy_px),
        "cx_px": float(camera.cx_px),
        "cy_px": float(camera.cy_px),
    }
    if lens_focal_length_mm is not None:
        intrinsics["lens_focal_length_mm"] = float(lens_focal_length_mm)
    distortion: dict[str, Any] = {"model": "plumb_bob"}
    distortion.update({k: float(getattr(camera, k)) for k in ("k1", "k2", "p1", "p2", "k3")})
    distortion["source"] = distortion_source
    if distortion_fit is not None:
        distortion["fit"] = distortion_fit
    out: dict[str, Any] = {
        "format": FORMAT,
        "name": camera.name,
        "image": {"width_px": int(camera.width_px), "height_px": int(camera.height_px)},
        "intrinsics": intrinsics,
        "distortion": distortion,
    }
    if camera.mounting is not None:
        out["mounting"] = {
            "R_body_from_camera": [list(row) for row in camera.mounting.R_body_from_camera],
            "camera_position_body_m": list(camera.mounting.camera_position_body_m),
            "source": mounting_source,
        }
    rate = frame_rate_fps if frame_rate_fps is not None else camera.frame_rate_fps
    if rate is not None:
        out["timing"] = {"frame_rate_fps": float(rate), "source": frame_rate_source}
    if notes:
        out["notes"] = notes
    return out


def write_yaml_atomic(path: str | os.PathLike, data: dict[str, Any], header: str = "") -> Path:
    """Write a YAML file under a temporary name, then rename it into place."""

    text = "".join(f"# {line}\n" if line else "#\n" for line in header.splitlines())
    text += yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=100)
    return write_atomic(path, text)


def camera_summary(camera_file: CameraFile) -> dict[str, Any]:
    """The numbers ``drogue calib info`` prints (flat, JSON-ready)."""
    cam = camera_file.camera
    summary: dict[str, Any] = {
        "file": str(camera_file.path),
        "name": cam.name,
        "width": cam.width_px,
        "height": cam.height_px,
        "fx": cam.fx_px,
        "fy": cam.fy_px,
        "cx": cam.cx_px,
        "cy": cam.cy_px,
        "k1": cam.k1,
        "k2": cam.k2,
        "p1": cam.p1,
        "p2": cam.p2,
        "k3": cam.k3,
        "lens_focal_length_mm": camera_file.lens_focal_length_mm,
        "max_border_distortion_px": round(max_border_distortion_px(cam), 3),
        "mounting": None,
        "distortion_source": camera_file.distortion_source,
        "frame_rate_fps": camera_file.frame_rate_fps,
        "frame_rate_source": camera_file.frame_rate_source,
    }
    if cam.mounting is not None:
        summary["mounting"] = {
            "R_body_from_camera": [list(r) for r in cam.mounting.R_body_from_camera],
            "camera_position_body_m": list(cam.mounting.camera_position_body_m),
            "source": camera_file.mounting_source,
        }
    if camera_file.distortion_fit:
        summary["distortion_fit"] = camera_file.distortion_fit
    return summary


# --- fitting a radial distortion curve ----------------------------------------------------


@dataclass(frozen=True)
class RadialCurve:
    """A lens maker's radial distortion curve.

    Attributes
    ----------
    radius_mm : ndarray, shape (N,)
        Ideal (paraxial) image height on the film, mm, increasing.
    displacement_mm : ndarray, shape (N,)
        Real minus ideal image height, mm (negative: barrel distortion).
    path : Path
    """

    radius_mm: NDArray[np.float64]
    displacement_mm: NDArray[np.float64]
    path: Path


def read_radial_curve(path: str | os.PathLike) -> RadialCurve:
    """Read a radial distortion curve CSV with columns ``radius_mm,displacement_mm``.

    ``#`` lines are comments. Raises a one-line :class:`DrogueError` for a missing
    file or column, a non-number or NaN, radii that do not increase, or a curve
    that folds back (the real image height decreasing as the ideal one grows).
    """
    path = Path(path)
    try:
        table = pd.read_csv(path, comment="#", skipinitialspace=True)
    except FileNotFoundError:
        raise DrogueError(f"{path}: radial curve file not found") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise DrogueError(f"{path}: not a readable CSV ({str(exc).splitlines()[0]})") from None
    for column in ("radius_mm", "displacement_mm"):
        if column not in table.columns:
            raise DrogueError(f"{path}: column '{column}' is missing (have: {', '.join(map(str, table.columns))})")
        values = pd.to_numeric(table[column], errors="coerce")
        bad = np.nonzero(~np.isfinite(values.to_numpy(dtype=float)))[0]
        if bad.size:
            raise DrogueError(f"{path}: column '{column}', row {bad[0] + 1}: not a finite number ({table[column].iloc[bad[0]]!r})")
        table[column] = values
    radius = table["radius_mm"].to_numpy(dtype=float)
    displacement = table["displacement_mm"].to_numpy(dtype=float)
    if radius.size < 4:
        raise DrogueError(f"{path}: a radial curve needs at least 4 rows to fit k1, k2, k3, got {radius.size}")
    if np.any(radius < 0) or np.any(np.diff(radius) <= 0):
        raise DrogueError(f"{path}: column 'radius_mm' must be non-negative and strictly increasing")
    real = radius + displacement
    folds = np.nonzero(np.diff(real) <= 0)[0]
    if folds.size:
        raise DrogueError(f"{path}: the curve folds back at radius_mm={radius[folds[0] + 1]:g}: the real image height stops growing")
    return RadialCurve(radius_mm=radius, displacement_mm=displacement, path=path)


@dataclass(frozen=True)
class RadialFit:
    """Result of fitting k1, k2, k3 to a radial curve.

    Attributes
    ----------
    k1, k2, k3 : float
        Radial Brown/Bouguet coefficients (tangential p1 = p2 = 0: a radial curve
        says nothing about decentring).
    rms_residual_px, max_residual_px : float
        Residual of the fitted model against the curve, in image pixels.
    points : int
        Curve points used.
    """

    k1: float
    k2: float
    k3: float
    rms_residual_px: float
    max_residual_px: float
    points: int


def fit_radial_curve(curve: RadialCurve, lens_focal_length_mm: float, fx_px: float) -> RadialFit:
    """Fit Brown/Bouguet k1, k2, k3 to a radial distortion curve.

    The curve's ideal radius ``r_mm`` becomes the normalized radius
    ``r = r_mm / f_mm``; the model's real radius is ``r (1 + k1 r^2 + k2 r^4 + k3 r^6)``,
    linear in k, so an ordinary least-squares solve in pixel units
    (``fx_px * displacement / f_mm``) gives the fit that minimizes the pixel residual.

    Parameters
    ----------
    curve : RadialCurve
    lens_focal_length_mm : float
        Lens focal length, mm (the curve's radii are on the film).
    fx_px : float
        Focal length in image pixels (sets the pixels per mm of the scan).
    """
    r = curve.radius_mm / lens_focal_length_mm
    px_per_normalized = fx_px
    target_px = curve.displacement_mm / lens_focal_length_mm * px_per_normalized
    design = px_per_normalized * np.stack([r**3, r**5, r**7], axis=1)
    coefficients, *_ = np.linalg.lstsq(design, target_px, rcond=None)
    residual = design @ coefficients - target_px
    k1, k2, k3 = (float(c) for c in coefficients)
    return RadialFit(
        k1=k1,
        k2=k2,
        k3=k3,
        rms_residual_px=float(np.sqrt(np.mean(residual**2))),
        max_residual_px=float(np.max(np.abs(residual))),
        points=int(r.size),
    )


# --- checkerboard calibration ---------------------------------------------------------------


@dataclass(frozen=True)
class CheckerboardResult:
    """Result of :func:`calibrate_checkerboard`.

    Attributes
    ----------
    camera : Camera
        Without mounting (a bench calibration cannot know it).
    rms_reprojection_px : float
        OpenCV's RMS reprojection error over all corners, pixels.
    used_images, skipped_images : list of str
        Images whose pattern was found, and those where it was not.
    """

    camera: Camera
    rms_reprojection_px: float
    used_images: list[str]
    skipped_images: list[str]


def parse_pattern(text: str) -> tuple[int, int]:
    """``"9x6"`` -> (9, 6): inner corners per row and per column."""
    try:
        cols, rows = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise DrogueError(f"--pattern {text!r}: expected inner corners as COLSxROWS, e.g. 9x6") from None
    if cols < 2 or rows < 2:
        raise DrogueError(f"--pattern {text!r}: needs at least 2x2 inner corners")
    return cols, rows


def calibrate_checkerboard(images: Sequence[str | os.PathLike], pattern: tuple[int, int], square_mm: float, name: str = "") -> CheckerboardResult:
    """Calibrate intrinsics and Brown/Bouguet distortion from checkerboard shots.

    Corners are found with ``cv2.findChessboardCornersSB`` (sub-pixel by design)
    and the camera solved by ``cv2.calibrateCamera`` with all five coefficients.

    Parameters
    ----------
    images : sequence of paths
        Calibration shots, all of one size.
    pattern : (int, int)
        Inner corners per row and per column.
    square_mm : float
        Side of one square, mm (sets the board poses' scale only).
    """
    if square_mm <= 0 or not math.isfinite(square_mm):
        raise DrogueError(f"--square-mm {square_mm}: must be a positive length in mm")
    cols, rows = pattern
    board = np.zeros((rows * cols, 3), np.float32)
    board[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_mm
    object_points, image_points, used, skipped = [], [], [], []
    size: tuple[int, int] | None = None
    for image_path in images:
        image = cv2.imread(str(image_path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise DrogueError(f"{image_path}: cannot read image")
        this_size = (image.shape[1], image.shape[0])
        if size is None:
            size = this_size
        elif this_size != size:
            raise DrogueError(f"{image_path}: image is {this_size[0]}x{this_size[1]}, the others are {size[0]}x{size[1]}")
        found, corners = cv2.findChessboardCornersSB(image, (cols, rows), flags=cv2.CALIB_CB_ACCURACY)
        if not found:
            skipped.append(str(image_path))
            continue
        object_points.append(board)
        image_points.append(corners.reshape(-1, 1, 2).astype(np.float32))
        used.append(str(image_path))
    if len(used) < 3:
        raise DrogueError(f"checkerboard {cols}x{rows} found in {len(used)} of {len(used) + len(skipped)} images; at least 3 are needed")
    assert size is not None
    rms, K, D, _, _ = cv2.calibrateCamera(object_points, image_points, size, None, None)
    D = np.ravel(D)
    camera = Camera(
        width_px=size[0],
        height_px=size[1],
        fx_px=float(K[0, 0]),
        fy_px=float(K[1, 1]),
        cx_px=float(K[0, 2]),
        cy_px=float(K[1, 2]),
        k1=float(D[0]),
        k2=float(D[1]),
        p1=float(D[2]),
        p2=float(D[3]),
        k3=float(D[4]),
        name=name,
    )
    return CheckerboardResult(camera=camera, rms_reprojection_px=float(rms), used_images=used, skipped_images=skipped)

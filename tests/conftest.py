"""Shared fixtures: the shipped PA-1 camera and small synthetic cameras."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pytest

from drogue import camera as cam
from drogue.calibration import default_camera_path, load_camera
from drogue.camera import Camera, Mounting

#: The DESIGN.md mounting: optical axis along +x_B, image x in the pitch plane, image y down = -y_B.
DESIGN_MOUNTING = Mounting(R_body_from_camera=((0.0, 0.0, 1.0), (0.0, -1.0, 0.0), (1.0, 0.0, 0.0)),
                           camera_position_body_m=(1.85, 0.40, 0.30))  # fmt: skip


@pytest.fixture(scope="session")
def pa1_camera() -> Camera:
    return load_camera(default_camera_path())


@pytest.fixture(scope="session")
def camera(pa1_camera: Camera) -> Camera:
    """The shipped PA-1 camera (the name the pipeline tests use)."""
    return pa1_camera


@pytest.fixture(scope="session")
def vehicle():
    """The shipped PA-1 vehicle geometry."""
    from drogue.vehicle import load_vehicle

    return load_vehicle()


@pytest.fixture(scope="session")
def pinhole_camera(pa1_camera: Camera) -> Camera:
    """The PA-1 intrinsics and mounting without distortion (for hand-computed angles)."""
    return replace(pa1_camera, k1=0.0, k2=0.0, p1=0.0, p2=0.0, k3=0.0)


@pytest.fixture(scope="session")
def tangential_camera(pa1_camera: Camera) -> Camera:
    """PA-1 radial distortion plus decentring terms, to exercise all five coefficients."""
    return replace(pa1_camera, p1=4e-4, p2=-3e-4)


# --- checkerboard shots rendered through a known lens model --------------------------------

CHECKERBOARD_TRUTH = cam.Camera(width_px=960, height_px=540, fx_px=421.0, fy_px=421.0, cx_px=415.0, cy_px=270.0,
                   k1=-0.03, k2=0.008, p1=3e-4, p2=-2e-4, k3=-0.001)  # fmt: skip
SQUARES = (10, 7)  # 9x6 inner corners
CHECKERBOARD_SQUARE_MM = 30.0


def _render_board(camera: cam.Camera, rvec, tvec_mm, supersample: int = 3) -> np.ndarray:
    """Ray-cast each distorted pixel onto a checkerboard plane (with a white margin)."""
    R, _ = cv2.Rodrigues(np.asarray(rvec, float))
    t = np.asarray(tvec_mm, float)
    offsets = (np.arange(supersample) + 0.5) / supersample - 0.5
    v, u = np.mgrid[0 : camera.height_px, 0 : camera.width_px].astype(float)
    acc = np.zeros_like(u)
    for du in offsets:
        for dv in offsets:
            xy = cam.undistort_pixels(camera, np.stack([u + du, v + dv], -1))
            ray = np.concatenate([xy, np.ones(xy.shape[:-1] + (1,))], -1)
            n = R[:, 2]
            s = (n @ t) / (ray @ n)
            p = ray * s[..., None] - t
            X, Y = p @ R[:, 0], p @ R[:, 1]
            cell = np.floor(X / CHECKERBOARD_SQUARE_MM).astype(int) + np.floor(Y / CHECKERBOARD_SQUARE_MM).astype(int)
            on_board = (X >= 0) & (X < SQUARES[0] * CHECKERBOARD_SQUARE_MM) & (Y >= 0) & (Y < SQUARES[1] * CHECKERBOARD_SQUARE_MM)
            margin = ((X >= -CHECKERBOARD_SQUARE_MM) & (X < (SQUARES[0] + 1) * CHECKERBOARD_SQUARE_MM)
                      & (Y >= -CHECKERBOARD_SQUARE_MM) & (Y < (SQUARES[1] + 1) * CHECKERBOARD_SQUARE_MM))
            value = np.where(margin, 235.0, 120.0)
            value = np.where(on_board & (cell % 2 == 0), 20.0, value)
            acc += np.where(s > 0, value, 120.0)
    return np.clip(acc / supersample**2, 0, 255).astype(np.uint8)


@pytest.fixture(scope="session")
def checkerboard_images(tmp_path_factory) -> list[Path]:
    """15 shots: board centres on a 5x3 grid over the field, tilted at random, 450-550 mm away."""
    folder = tmp_path_factory.mktemp("boards")
    rng = np.random.default_rng(7)
    board_centre = np.array([SQUARES[0] * CHECKERBOARD_SQUARE_MM / 2, SQUARES[1] * CHECKERBOARD_SQUARE_MM / 2, 0.0])
    paths = []
    for i, (x, y) in enumerate((x, y) for x in (-0.6, -0.3, 0, 0.3, 0.6) for y in (-0.3, 0, 0.3)):
        rvec = rng.normal(0, 0.45, 3)
        rvec[2] = rng.normal(0, 0.3)
        R, _ = cv2.Rodrigues(rvec)
        z = rng.uniform(450, 550)
        tvec = np.array([x * z, y * z, z]) - R @ board_centre
        path = folder / f"board_{i:02d}.png"
        cv2.imwrite(str(path), _render_board(CHECKERBOARD_TRUTH, rvec, tvec, supersample=2))
        paths.append(path)
    return paths

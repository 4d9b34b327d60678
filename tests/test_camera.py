"""The lens model against OpenCV's reference implementation, round trips, and angle conventions."""

from dataclasses import replace

import cv2
import numpy as np
import pytest

from drogue import camera as cam
from drogue.errors import DrogueError


def _random_camera_points(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    xy = rng.uniform([-1.3, -0.64], [1.3, 0.64], size=(n, 2))  # covers the 1920x1080 frame and beyond
    z = rng.uniform(2.0, 50.0, size=n)
    return np.column_stack([xy * z[:, None], z])


@pytest.mark.parametrize("which", ["pa1_camera", "tangential_camera"])
def test_projection_matches_opencv_projectPoints(which, request):
    camera = request.getfixturevalue(which)
    points = _random_camera_points(2000)
    ours = cam.project_camera_points(camera, points)
    theirs, _ = cv2.projectPoints(points.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K, camera.D)
    np.testing.assert_allclose(ours, theirs.reshape(-1, 2), atol=1e-9)


def test_body_projection_matches_opencv_with_the_mounting_pose(pa1_camera):
    rng = np.random.default_rng(1)
    m = pa1_camera.require_mounting()
    # points 25-40 m behind the capsule along +x_B, within the field of view
    points_b = np.column_stack([rng.uniform(25, 40, 500), rng.uniform(-15, 15, 500), rng.uniform(-5, 30, 500)])
    ours = cam.project_body_points(pa1_camera, points_b)
    R_cam_from_body = m.rotation.T
    rvec, _ = cv2.Rodrigues(R_cam_from_body)
    tvec = -R_cam_from_body @ m.position_m
    theirs, _ = cv2.projectPoints(points_b.reshape(-1, 1, 3), rvec, tvec, pa1_camera.K, pa1_camera.D)
    np.testing.assert_allclose(ours, theirs.reshape(-1, 2), atol=1e-8)


@pytest.mark.parametrize("which", ["pa1_camera", "tangential_camera"])
def test_undistortion_converges_everywhere_in_the_frame(which, request):
    camera = request.getfixturevalue(which)
    u, v = np.meshgrid(np.arange(0, camera.width_px, 3.0), np.arange(0, camera.height_px, 3.0))
    uv = np.concatenate([np.column_stack([u.ravel(), v.ravel()]), cam.border_pixels(camera)])
    xy = cam.undistort_pixels(camera, uv)
    assert np.all(np.isfinite(xy))
    reprojected = cam.normalized_to_pixels(camera, cam.distort_normalized(camera, xy))
    assert np.max(np.linalg.norm(reprojected - uv, axis=-1)) < 1e-3  # the 0.001 px, corners included


def test_undistortion_agrees_with_opencv_iterated_to_convergence(tangential_camera):
    camera = tangential_camera
    uv = np.concatenate([cam.border_pixels(camera, step_px=7.0), np.random.default_rng(2).uniform([0, 0], [1919, 1079], (3000, 2))])
    ours = cam.undistort_pixels(camera, uv)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 200, 1e-12)
    theirs = cv2.undistortPoints(uv.reshape(-1, 1, 2), camera.K, camera.D, None, None, None, criteria).reshape(-1, 2)
    assert np.max(np.abs(ours - theirs)) * camera.fx_px < 1e-3


def test_pixel_ray_round_trip_through_the_camera(pa1_camera):
    points = _random_camera_points(1000, seed=3)
    uv = cam.project_camera_points(pa1_camera, points)
    rays = cam.pixels_to_camera_rays(pa1_camera, uv)
    expected = points / np.linalg.norm(points, axis=-1, keepdims=True)
    np.testing.assert_allclose(rays, expected, atol=1e-9)


def test_points_behind_the_camera_project_to_nan(pa1_camera):
    uv = cam.project_camera_points(pa1_camera, [[0.1, 0.2, -3.0], [0.0, 0.0, 0.0]])
    assert np.all(np.isnan(uv))


def test_hand_computed_angles_on_a_pinhole(pinhole_camera):
    f, cx, cy = 841.9, 830.0, 540.0
    uv = np.array(
        [
            [cx, cy],  # optical axis = body x: pitch 0, yaw 0
            [cx + f * np.tan(np.radians(30)), cy],  # right of centre: +30 deg pitch
            [cx, cy - f * np.tan(np.radians(20))],  # above centre: camera -y = +y_B: +20 deg yaw
            [cx + f, cy - f],  # camera ray (1, -1, 1) -> body (1, 1, 1): 45, 45
            [cx - f * np.tan(np.radians(5)), cy + f * np.tan(np.radians(10))],
        ]
    )
    pitch, yaw = cam.pixels_to_angles(pinhole_camera, uv)
    np.testing.assert_allclose(pitch, [0, 30, 0, 45, -5], atol=1e-9)
    np.testing.assert_allclose(yaw, [0, 0, 20, 45, -10], atol=1e-9)


def test_paper_range_fits_the_frame_along_its_long_axis(pa1_camera):
    # docs/conventions.md (Body frame and mounting): pitch 5..45 deg, yaw -31..+25 deg land inside the 1920x1080 frame
    pitch, yaw = np.meshgrid([5.0, 24.0, 45.0], [-31.0, 0.0, 25.0])
    uv = cam.angles_to_pixels(pa1_camera, pitch, yaw)
    assert np.all((uv[..., 0] >= 0) & (uv[..., 0] <= 1919) & (uv[..., 1] >= 0) & (uv[..., 1] <= 1079))


def test_angles_pixels_round_trip_with_distortion(tangential_camera):
    pitch, yaw = np.meshgrid(np.linspace(-40, 50, 19), np.linspace(-30, 30, 13))
    uv = cam.angles_to_pixels(tangential_camera, pitch, yaw)
    back_pitch, back_yaw = cam.pixels_to_angles(tangential_camera, uv)
    np.testing.assert_allclose(back_pitch, pitch, atol=1e-7)
    np.testing.assert_allclose(back_yaw, yaw, atol=1e-7)


def test_distortion_moves_edge_points_inward(pa1_camera):
    ideal = np.array([[1900.0, 1040.0], [20.0, 30.0]])
    distorted = cam.undistorted_pixels_to_pixels(pa1_camera, ideal)
    centre = np.array([pa1_camera.cx_px, pa1_camera.cy_px])
    assert np.all(np.linalg.norm(distorted - centre, axis=1) < np.linalg.norm(ideal - centre, axis=1))
    np.testing.assert_allclose(cam.pixels_to_undistorted_pixels(pa1_camera, distorted), ideal, atol=1e-6)


def test_whole_frame_undistortion_matches_opencv_and_reuses_maps(pa1_camera):
    rng = np.random.default_rng(4)
    image = cv2.GaussianBlur(rng.integers(0, 255, (1080, 1920), dtype=np.uint8), (0, 0), 3)
    ours = cam.undistort_frame(pa1_camera, image)
    theirs = cv2.undistort(image, pa1_camera.K, pa1_camera.D)
    inner = (slice(60, -60), slice(60, -60))
    assert np.mean(np.abs(ours[inner].astype(int) - theirs[inner].astype(int))) < 0.6
    assert cam.undistort_maps(pa1_camera)[0] is cam.undistort_maps(pa1_camera)[0]


def test_whole_frame_undistortion_puts_features_at_their_ideal_pixels(pa1_camera):
    ideal = np.array([1650.0, 930.0])  # a dot near the lower-right corner of the ideal view
    dot = cam.undistorted_pixels_to_pixels(pa1_camera, ideal)
    yy, xx = np.mgrid[0:1080, 0:1920]
    image = (255 * np.exp(-((xx - dot[0]) ** 2 + (yy - dot[1]) ** 2) / (2 * 2.0**2))).astype(np.float32)
    out = cam.undistort_frame(pa1_camera, image)
    ys, xs = np.nonzero(out > 1)
    w = out[ys, xs]
    centroid = np.array([np.sum(xs * w), np.sum(ys * w)]) / np.sum(w)
    assert np.linalg.norm(centroid - ideal) < 0.1


def test_wrong_frame_size_is_refused(pa1_camera):
    with pytest.raises(DrogueError, match="1280x720"):
        cam.undistort_frame(pa1_camera, np.zeros((720, 1280), np.uint8))


def test_shipped_camera_border_distortion_is_the_papers(pa1_camera):
    assert 35.0 <= cam.max_border_distortion_px(pa1_camera) <= 41.0


def test_missing_mounting_names_the_calibration(pa1_camera):
    bare = replace(pa1_camera, mounting=None, source="bench.yaml")
    with pytest.raises(DrogueError, match="bench.yaml.*mounting"):
        cam.pixels_to_angles(bare, [[900.0, 500.0]])


def test_fold_detection():
    folding = cam.Camera(1920, 1080, 841.9, 841.9, 830, 540, k1=-0.3)
    assert cam.radial_fold_radius(folding) == pytest.approx(np.sqrt(1 / 0.9), abs=1e-3)
    assert cam.radial_fold_radius(cam.Camera(1920, 1080, 841.9, 841.9, 830, 540, k1=-0.02)) is None


def test_scaled_camera_sees_the_same_rays(pa1_camera):
    half = cam.scaled_to(pa1_camera, 960, 540)
    assert (half.width_px, half.height_px, half.fx_px) == (960, 540, pytest.approx(420.95))
    rays = cam.pixels_to_camera_rays(pa1_camera, np.array([[100.0, 80.0], [1500.0, 900.0], [829.5, 539.5]]))
    full = cam.project_camera_points(pa1_camera, rays)
    small = cam.project_camera_points(half, rays)
    np.testing.assert_allclose(small, (full + 0.5) / 2 - 0.5, atol=1e-9)  # same rays, the grid halved

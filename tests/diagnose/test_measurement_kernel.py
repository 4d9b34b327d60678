"""The compiled measurement-side model against OpenCV's projection and the tracker's own inverse."""

from dataclasses import replace

import cv2
import numpy as np

from drogue.angles import angles_to_direction, direction_to_angles, ray_to_riser_direction
from drogue.calibration import load_camera
from drogue.camera import pixels_to_camera_rays
from drogue.diagnose.kernel import seen_angles
from drogue.vehicle import load_vehicle


def _setup():
    camera, vehicle = load_camera(), load_vehicle()
    attach = np.array([ch.attach_point_body_m for ch in vehicle.chutes], float)
    trailing = np.array([ch.trailing_distance_m for ch in vehicle.chutes], float)
    rng = np.random.default_rng(3)
    pitch = rng.uniform(-25, 25, (attach.shape[0], 400))
    yaw = rng.uniform(-25, 25, (attach.shape[0], 400))
    return camera, attach, trailing, pitch, yaw


def _opencv_reading(camera, attach, trailing, pitch, yaw, rotation_deg, delta_k1, weights):
    """What the tracker reads: each vent projected by OpenCV through the true camera (turned, its lens's k1 moved),
    read back through the nominal calibration (the tracker's undistortion, the riser's sphere), the chutes averaged."""
    mounting = camera.require_mounting()
    R, c = np.asarray(mounting.rotation, float), np.asarray(mounting.position_m, float)
    turn = cv2.Rodrigues(np.radians(rotation_deg))[0]
    true_rotation = R @ turn  # R_body_from_true_camera
    true_lens = replace(camera, k1=camera.k1 + delta_k1)
    directions, read = angles_to_direction(pitch, yaw), []
    for k in range(attach.shape[0]):
        vents = attach[k] + trailing[k] * directions[k]
        rvec = cv2.Rodrigues(true_rotation.T)[0]
        pixels, _ = cv2.projectPoints(vents.reshape(-1, 1, 3), rvec, -true_rotation.T @ c, true_lens.K, true_lens.D)
        rays_b = pixels_to_camera_rays(camera, pixels.reshape(-1, 2)) @ R.T
        read.append(ray_to_riser_direction(c, rays_b, attach[k], trailing[k]))
    mean = np.tensordot(weights, np.array(read), axes=1)
    return direction_to_angles(mean / np.linalg.norm(mean, axis=-1, keepdims=True))


def _kernel(camera, attach, trailing, pitch, yaw, rotation_deg, delta_k1, weights):
    mounting = camera.require_mounting()
    lens = np.array([camera.k1, camera.k2, camera.k3, camera.p1, camera.p2])
    turn = cv2.Rodrigues(np.radians(rotation_deg))[0]
    return seen_angles(
        pitch,
        yaw,
        True,
        attach,
        trailing,
        np.asarray(mounting.rotation, float),
        np.asarray(mounting.position_m, float),
        turn,
        lens,
        delta_k1,
        weights,
    )


def test_the_compiled_reading_is_opencvs_through_a_turned_camera_and_another_lens():
    camera, attach, trailing, pitch, yaw = _setup()
    for rotation, delta_k1, first in (
        ([0.0, 0.0, 0.0], 0.0, 0.5),
        ([0.4, -0.3, 0.8], 0.0, 0.5),
        ([0.4, -0.3, 0.8], -0.03, 0.7),
        ([0.0, 0.0, 0.0], 0.02, 0.5),
    ):
        weights = np.array([first, 1.0 - first])
        expected = _opencv_reading(camera, attach, trailing, pitch, yaw, np.array(rotation), delta_k1, weights)
        got = _kernel(camera, attach, trailing, pitch, yaw, np.array(rotation), delta_k1, weights)
        for e, g in zip(expected, got):
            assert np.isfinite(g).all() and np.max(np.abs(e - g)) < 1e-10  # deg: OpenCV's projection and the tracker's inverse to 5e-12


def test_without_the_camera_the_reading_is_the_chutes_mean_direction():
    camera, attach, trailing, pitch, yaw = _setup()
    weights = np.array([0.5, 0.5])
    read = seen_angles(pitch, yaw, False, attach, trailing, np.eye(3), np.zeros(3), np.eye(3), np.zeros(5), 0.0, weights)
    mean = angles_to_direction(pitch, yaw).mean(axis=0)
    expected = direction_to_angles(mean / np.linalg.norm(mean, axis=-1, keepdims=True))
    assert np.max(np.abs(read[0] - expected[0])) < 1e-12 and np.max(np.abs(read[1] - expected[1])) < 1e-12
    # a NaN angle (a base with a gap) stays NaN, the other samples do not move
    pitch[0, 7] = np.nan
    read, _ = seen_angles(pitch, yaw, False, attach, trailing, np.eye(3), np.zeros(3), np.eye(3), np.zeros(5), 0.0, weights)
    assert np.isnan(read[7]) and np.isfinite(np.delete(read, 7)).all()


def test_a_vent_behind_the_camera_is_not_read():
    camera, attach, trailing, pitch, yaw = _setup()
    pitch[1, 3], yaw[1, 3] = 180.0 - pitch[1, 3], 0.0  # the riser turned forward, through the capsule: behind the camera
    read = _kernel(camera, attach, trailing, pitch, yaw, np.zeros(3), 0.01, np.array([0.5, 0.5]))
    assert np.isnan(read[0][3]) and np.isnan(read[1][3]) and np.isfinite(np.delete(read[0], 3)).all()

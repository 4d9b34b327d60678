"""Calibration files: the shipped PA-1 camera, validation errors, curve fitting, checkerboards."""

from __future__ import annotations

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml

from conftest import CHECKERBOARD_SQUARE_MM as SQUARE_MM
from conftest import CHECKERBOARD_TRUTH as TRUTH
from drogue import camera as cam
from drogue.calibration import (
    calibrate_checkerboard,
    camera_file_dict,
    default_camera_path,
    fit_radial_curve,
    read_camera_file,
    read_radial_curve,
    write_yaml_atomic,
)
from drogue.errors import DrogueError

SHIPPED = default_camera_path()


def test_shipped_file_has_the_papers_numbers():
    f = read_camera_file(SHIPPED)
    c = f.camera
    assert (c.width_px, c.height_px, c.fx_px, c.fy_px, c.cx_px, c.cy_px) == (1920, 1080, 841.9, 841.9, 830.0, 540.0)
    assert f.lens_focal_length_mm == 5.9
    assert c.mounting is not None
    assert 35 <= cam.max_border_distortion_px(c) <= 41
    assert c.k1 < 0  # barrel


def test_the_shipped_coefficients_reproduce_the_shipped_lens_curve():
    # against the curve's own points (the Brown radial model evaluated here), not against the fitter's output
    f = read_camera_file(SHIPPED)
    c = f.camera
    curve = read_radial_curve(SHIPPED.with_name("pa1_lens_curve.csv"))
    r = curve.radius_mm / f.lens_focal_length_mm  # normalized ideal radius
    modelled_mm = f.lens_focal_length_mm * r * (c.k1 * r**2 + c.k2 * r**4 + c.k3 * r**6)
    error_px = (modelled_mm - curve.displacement_mm) * c.fx_px / f.lens_focal_length_mm
    assert np.sqrt(np.mean(error_px**2)) == pytest.approx(f.distortion_fit["rms_residual_px"], abs=1e-3)
    assert np.max(np.abs(error_px)) < 0.5


def test_fit_recovers_known_coefficients_from_an_exact_curve(tmp_path):
    k1, k2, k3, f_mm, fx = -0.031, 0.0062, -0.0004, 5.9, 841.9
    r_mm = np.linspace(0, 9.5, 40)
    r = r_mm / f_mm
    displacement = f_mm * r * (k1 * r**2 + k2 * r**4 + k3 * r**6)
    path = tmp_path / "curve.csv"
    path.write_text("# exact Brown curve\nradius_mm,displacement_mm\n" + "".join(f"{a:.17g},{b:.17g}\n" for a, b in zip(r_mm, displacement)))
    fit = fit_radial_curve(read_radial_curve(path), f_mm, fx)
    assert (fit.k1, fit.k2, fit.k3) == pytest.approx((k1, k2, k3), rel=1e-8)
    assert fit.max_residual_px < 1e-9


def _write_variant(tmp_path: Path, edit) -> Path:
    data = yaml.safe_load(SHIPPED.read_text())
    edit(data)
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def _del(keys):
    def edit(d):
        for k in keys[:-1]:
            d = d[k]
        del d[keys[-1]]

    return edit


def _set(keys, value):
    def edit(d):
        for k in keys[:-1]:
            d = d[k]
        d[keys[-1]] = value

    return edit


@pytest.mark.parametrize(
    "edit, field, words",
    [
        (_del(["intrinsics", "fx_px"]), "intrinsics.fx_px", "required"),
        (_set(["intrinsics", "fy_px"], float("nan")), "intrinsics.fy_px", "finite"),
        (_set(["intrinsics", "fx_px"], -841.9), "intrinsics.fx_px", "greater than 0"),
        (_set(["intrinsics", "cx_px"], 2500.0), "intrinsics.cx_px", "outside the image"),
        (_set(["intrinsics", "cy_px"], -3.0), "intrinsics.cy_px", "outside the image"),
        (_set(["distortion", "k1"], "abc"), "distortion.k1", "number"),
        (_set(["distortion", "k1"], -0.35), "distortion", "folds back"),
        (_set(["mounting", "R_body_from_camera"], [[1, 0, 0], [0, 1, 0], [0, 0, -1]]), "mounting.R_body_from_camera", "not a rotation"),
        (_set(["mounting", "camera_position_body_m"], [1.0, 2.0]), "mounting.camera_position_body_m", "3 numbers"),
        (_set(["image", "width_px"], 0), "image.width_px", "greater than 0"),
        (_set(["distortion", "k9"], 0.1), "distortion.k9", "not permitted"),
    ],
)
def test_bad_calibration_gets_one_line_naming_file_and_field(tmp_path, edit, field, words):
    path = _write_variant(tmp_path, edit)
    with pytest.raises(DrogueError) as info:
        read_camera_file(path)
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith(str(path))
    assert f"'{field}'" in message
    assert re.search(words, message, re.I), message


def test_nan_written_as_yaml_nan_is_refused(tmp_path):
    path = tmp_path / "nan.yaml"
    path.write_text(SHIPPED.read_text().replace("fx_px: 841.9", "fx_px: .nan"))
    with pytest.raises(DrogueError, match="intrinsics.fx_px"):
        read_camera_file(path)


def test_unreadable_files(tmp_path):
    with pytest.raises(DrogueError, match="not found"):
        read_camera_file(tmp_path / "missing.yaml")
    (tmp_path / "broken.yaml").write_text("image: [1, 2\n")
    with pytest.raises(DrogueError, match="not valid YAML"):
        read_camera_file(tmp_path / "broken.yaml")
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    with pytest.raises(DrogueError, match="mapping"):
        read_camera_file(tmp_path / "list.yaml")


def test_mounting_is_optional_but_required_for_angles(tmp_path):
    path = _write_variant(tmp_path, _del(["mounting"]))
    camera = read_camera_file(path).camera
    assert camera.mounting is None
    with pytest.raises(DrogueError, match=re.escape(str(path))):
        cam.pixels_to_angles(camera, [[1000.0, 500.0]])


@pytest.mark.parametrize(
    "body, words",
    [
        ("radius_mm,displacement_mm\n0,0\n1,-0.01\n2,-0.05\n3,-1.5\n4,-2.9\n", "folds back at radius_mm=3"),
        ("radius_mm,displacement_mm\n0,0\n1,-0.01\n2,nan\n3,-0.1\n", "displacement_mm', row 3"),
        ("radius_mm,shift\n0,0\n1,0\n2,0\n3,0\n", "column 'displacement_mm' is missing"),
        ("radius_mm,displacement_mm\n0,0\n2,-0.01\n1,-0.02\n3,-0.1\n", "strictly increasing"),
        ("radius_mm,displacement_mm\n0,0\n1,-0.01\n", "at least 4 rows"),
    ],
)
def test_bad_radial_curves(tmp_path, body, words):
    path = tmp_path / "curve.csv"
    path.write_text(body)
    with pytest.raises(DrogueError, match=re.escape(words)):
        read_radial_curve(path)


def test_written_file_reads_back_identically(tmp_path, tangential_camera):
    path = write_yaml_atomic(tmp_path / "out.yaml", camera_file_dict(tangential_camera, lens_focal_length_mm=5.9), header="test")
    back = read_camera_file(path).camera
    for name in ("fx_px", "fy_px", "cx_px", "cy_px", "k1", "k2", "p1", "p2", "k3", "mounting"):
        assert getattr(back, name) == getattr(tangential_camera, name)
    assert not list(tmp_path.glob("*.partial"))


# --- checkerboard calibration on images rendered through a known model (conftest.py) ----------


def test_checkerboard_calibration_recovers_the_model(checkerboard_images):
    result = calibrate_checkerboard(checkerboard_images, (9, 6), SQUARE_MM)
    c = result.camera
    assert len(result.used_images) >= 12  # boards cut by the frame edge are skipped, and reported
    assert len(result.used_images) + len(result.skipped_images) == len(checkerboard_images)
    assert result.rms_reprojection_px < 0.15
    assert c.fx_px == pytest.approx(TRUTH.fx_px, rel=0.003)
    assert c.fy_px == pytest.approx(TRUTH.fy_px, rel=0.003)
    assert c.cx_px == pytest.approx(TRUTH.cx_px, abs=1.5)
    assert c.cy_px == pytest.approx(TRUTH.cy_px, abs=1.5)
    assert c.k1 == pytest.approx(TRUTH.k1, abs=0.003)
    # the whole model where the boards were: rays of the true lens reprojected through the recovered one
    corners = []
    for path in result.used_images:
        found, detected = cv2.findChessboardCornersSB(cv2.imread(path, cv2.IMREAD_GRAYSCALE), (9, 6), flags=cv2.CALIB_CB_ACCURACY)
        corners.append(detected.reshape(-1, 2))
    corners = np.concatenate(corners)
    uv = np.random.default_rng(0).uniform([0, 0], [959, 539], (4000, 2))
    covered = np.min(np.linalg.norm(uv[:, None, :] - corners[None, :, :], axis=-1), axis=1) < 25
    error = np.linalg.norm(cam.project_camera_points(c, cam.pixels_to_camera_rays(TRUTH, uv[covered])) - uv[covered], axis=-1)
    assert covered.mean() > 0.4
    assert np.percentile(error, 95) < 1.2
    assert error.max() < 2.0


def test_checkerboard_errors(tmp_path, checkerboard_images):
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((540, 960), 128, np.uint8))
    with pytest.raises(DrogueError, match="found in 0 of 3 images"):
        calibrate_checkerboard([blank, blank, blank], (9, 6), SQUARE_MM)
    with pytest.raises(DrogueError, match="cannot read image"):
        calibrate_checkerboard([tmp_path / "nothing.png"], (9, 6), SQUARE_MM)
    small = tmp_path / "small.png"
    cv2.imwrite(str(small), np.full((100, 100), 128, np.uint8))
    with pytest.raises(DrogueError, match="100x100"):
        calibrate_checkerboard([checkerboard_images[0], small], (9, 6), SQUARE_MM)

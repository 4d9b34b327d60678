"""The command line: the numbers it prints, the files it writes, its one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import pandas as pd
import pytest
import yaml
from click.testing import CliRunner

from drogue.calibration import default_camera_path, read_camera_file
from drogue.cli import cli
from test_runfile import _write_sample_run

SHIPPED = default_camera_path()


def run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "drogue.cli", *args], capture_output=True, text=True, timeout=120)


def test_calib_info_json_prints_the_papers_camera():
    result = CliRunner().invoke(cli, ["calib", "info", str(SHIPPED), "--json"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.output)
    assert {k: info[k] for k in ("fx", "fy", "cx", "cy", "width", "height")} == {
        "fx": 841.9, "fy": 841.9, "cx": 830.0, "cy": 540.0, "width": 1920, "height": 1080,
    }  # fmt: skip
    assert all(k in info for k in ("k1", "k2", "p1", "p2", "k3"))
    assert 35 <= info["max_border_distortion_px"] <= 41
    assert len(info["mounting"]["R_body_from_camera"]) == 3 and len(info["mounting"]["camera_position_body_m"]) == 3


def test_calib_info_human_table():
    result = CliRunner().invoke(cli, ["calib", "info", str(SHIPPED)])
    assert result.exit_code == 0 and "max_border_distortion_px" in result.output and "841.9" in result.output


def test_fit_curve_reproduces_the_shipped_calibration(tmp_path):
    out = tmp_path / "fitted.yaml"
    result = CliRunner().invoke(cli, ["calib", "fit-curve", str(SHIPPED.with_name("pa1_lens_curve.csv")), "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["rms_residual_px"] < 0.5 and 35 <= report["max_border_distortion_px"] <= 41
    ours, shipped = read_camera_file(out).camera, read_camera_file(SHIPPED).camera
    assert (ours.k1, ours.k2, ours.k3) == pytest.approx((shipped.k1, shipped.k2, shipped.k3), rel=1e-9)
    assert ours.mounting == shipped.mounting
    assert yaml.safe_load(out.read_text())["distortion"]["fit"]["points"] == report["points"]


def test_checkerboard_command_writes_a_usable_calibration(tmp_path, checkerboard_images):
    out = tmp_path / "bench.yaml"
    args = ["calib", "checkerboard", *map(str, checkerboard_images), "--pattern", "9x6", "--square-mm", "30",
            "--out", str(out), "--mounting-from", str(SHIPPED), "--json"]  # fmt: skip
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    assert report["used_images"] >= 12 and report["rms_reprojection_px"] < 0.15
    camera = read_camera_file(out).camera
    assert camera.fx_px == pytest.approx(421.0, rel=0.003)
    assert camera.mounting == read_camera_file(SHIPPED).camera.mounting


@pytest.mark.parametrize(
    "args, words",
    [
        (["calib", "info", "no/such/file.yaml"], "no/such/file.yaml: calibration file not found"),
        (["calib", "checkerboard", "x.png", "--pattern", "9by6", "--square-mm", "30", "--out", "o.yaml"], "--pattern '9by6'"),
        (["info", "no/such/run.mcap"], "no/such/run.mcap: run file not found"),
    ],
)
def test_errors_are_one_line_without_traceback(args, words):
    result = run_cli(*args)
    assert result.returncode == 1
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and words in lines[0] and "Traceback" not in result.stderr


def test_bad_calibration_field_through_the_cli(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text(SHIPPED.read_text().replace("cx_px: 830.0", "cx_px: -5.0"))
    result = run_cli("calib", "info", str(bad))
    assert result.returncode == 1
    assert result.stderr.strip() == f"Error: {bad}: field 'intrinsics.cx_px': -5.0 is outside the image (0..1919)"


def test_info_and_export(tmp_path, pa1_camera):
    run = tmp_path / "run.mcap"
    _write_sample_run(run, pa1_camera)
    result = CliRunner().invoke(cli, ["info", str(run), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["status"] == "complete"
    assert {t["topic"]: t["messages"] for t in summary["topics"]}["/drogue/angles"] == 50
    human = CliRunner().invoke(cli, ["info", str(run)])
    assert "13:00:26.493" in human.output and "/camera/image" in human.output
    result = CliRunner().invoke(cli, ["export", str(run), "--csv", str(tmp_path / "csv")])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(tmp_path / "csv" / "drogue_angles.csv")
    assert len(table) == 50 and list(table.columns[:3]) == ["time_s", "pitch_deg", "yaw_deg"]


def test_version_and_help():
    assert CliRunner().invoke(cli, ["--version"]).output.startswith("drogue, version")
    help_text = CliRunner().invoke(cli, ["--help"]).output
    for command in ("calib", "info", "export"):
        assert command in help_text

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
        "fx": 841.9,
        "fy": 841.9,
        "cx": 830.0,
        "cy": 540.0,
        "width": 1920,
        "height": 1080,
    }
    assert all(k in info for k in ("k1", "k2", "p1", "p2", "k3"))
    assert 35 <= info["max_border_distortion_px"] <= 41
    assert len(info["mounting"]["R_body_from_camera"]) == 3 and len(info["mounting"]["camera_position_body_m"]) == 3


def test_calib_info_human_table():
    result = CliRunner().invoke(cli, ["calib", "info", str(SHIPPED)])
    assert result.exit_code == 0 and "max_border_distortion_px" in result.output and "841.9" in result.output


def test_fit_curve_gives_the_papers_camera_and_reproduces_the_shipped_calibration(tmp_path):
    out = tmp_path / "fitted.yaml"
    result = CliRunner().invoke(cli, ["calib", "fit-curve", str(SHIPPED.with_name("pa1_lens_curve.csv")), "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    report = json.loads(result.output)
    # the paper's camera: f = 841.9 px, the principal point at (830, 540), about 38 px of barrel distortion at the edges
    assert report["rms_residual_px"] < 0.5 and 35 <= report["max_border_distortion_px"] <= 41
    ours, shipped = read_camera_file(out).camera, read_camera_file(SHIPPED).camera
    assert (ours.fx_px, ours.fy_px, ours.cx_px, ours.cy_px) == (841.9, 841.9, 830.0, 540.0) and ours.k1 < 0
    # and the command writes what is shipped (the shipped file is its output)
    assert (ours.k1, ours.k2, ours.k3) == pytest.approx((shipped.k1, shipped.k2, shipped.k3), rel=1e-9)
    assert ours.mounting == shipped.mounting
    assert yaml.safe_load(out.read_text())["distortion"]["fit"]["points"] == report["points"]


def test_checkerboard_command_writes_a_usable_calibration(tmp_path, checkerboard_images):
    out = tmp_path / "bench.yaml"
    args = [
        "calib",
        "checkerboard",
        *map(str, checkerboard_images),
        "--pattern",
        "9x6",
        "--square-mm",
        "30",
        "--out",
        str(out),
        "--mounting-from",
        str(SHIPPED),
        "--json",
    ]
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


# --- a user's first hour: nothing lost, the messages they meet ---------------------------------------


def test_a_retrack_with_a_bad_init_leaves_the_complete_run_file_as_it_was(tmp_path, sample_runs):
    from conftest import SAMPLE

    out = tmp_path / "runs"
    out.mkdir()
    target = out / "pa1_sample.mcap"
    target.write_bytes(sample_runs["run"].read_bytes())
    before = target.read_bytes()
    result = run_cli("track", str(SAMPLE), "--out", str(out), "--init", "99999,5", "--init", "100,100")
    assert result.returncode == 1 and "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines()[-1] == "Error: --init 99999,5: outside the 1920x1080 frame (chute1)"
    assert target.read_bytes() == before and sorted(p.name for p in out.iterdir()) == ["pa1_sample.mcap"]


def test_track_h_the_help_and_bad_films(tmp_path):
    short = subprocess.run(
        [sys.executable, "-c", "from drogue.cli import track_main; track_main()", "-h"], capture_output=True, text=True, timeout=60
    )
    assert short.returncode == 0 and short.stdout.startswith("Usage: track [OPTIONS] FILMS...")
    help_text = " ".join(CliRunner().invoke(cli, ["--help"]).output.split())
    assert "calibrate, store, inspect" not in help_text and "track both vents on every frame (track)" in help_text
    empty = tmp_path / "empty.mov"
    empty.touch()
    result = run_cli("track", str(empty), "--out", str(tmp_path / "o"))
    assert result.returncode == 1 and result.stderr.strip().splitlines()[-1] == f"Error: {empty}: the file is empty (0 bytes)"
    from conftest import SAMPLE

    cut = tmp_path / "cut.mov"
    cut.write_bytes(SAMPLE.read_bytes()[:100_000])  # cut before its index (the moov atom)
    result = run_cli("track", str(cut), "--out", str(tmp_path / "o"))
    assert result.returncode == 1 and "moov atom" not in result.stderr and "Traceback" not in result.stderr
    assert result.stderr.strip().splitlines()[-1].startswith(f"Error: {cut}: not a readable video (FFmpeg cannot open it")


def test_every_command_prints_its_help():
    names = sorted(cli.commands)
    assert set(names) == {
        "run",
        "track",
        "simulate",
        "compare",
        "report",
        "diagnose",
        "identify",
        "verify",
        "info",
        "export",
        "recover",
        "synth",
        "calib",
        "campaign",
    }
    for name in names:
        result = CliRunner().invoke(cli, [name, "-h"])
        assert result.exit_code == 0 and (result.output.startswith(f"Usage: cli {name}") or f"Usage: drogue {name}" in result.output), name
        group = cli.commands[name]
        for sub in getattr(group, "commands", {}):
            assert CliRunner().invoke(cli, [name, sub, "-h"]).exit_code == 0, (name, sub)


def test_info_on_a_damaged_file_offers_recover_only_when_something_is_recoverable(tmp_path, sample_runs):
    nothing = tmp_path / "nothing.mcap"
    nothing.write_bytes(sample_runs["run"].read_bytes()[:40])  # the magic and part of the header: not one message
    result = run_cli("info", str(nothing))
    assert result.returncode == 1 and "drogue recover" not in result.stderr and "nothing can be recovered" in result.stderr
    cut = tmp_path / "cut.mcap"
    whole = sample_runs["run"].read_bytes()
    cut.write_bytes(whole[: len(whole) // 2])
    result = run_cli("info", str(cut))
    assert result.returncode == 1 and f"`drogue recover {cut}`" in result.stderr


def test_compare_json_times_are_rounded_to_the_microsecond(sample_runs):
    result = CliRunner().invoke(cli, ["compare", "--measured", str(sample_runs["run"]), "--reference", str(sample_runs["sim"]), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    for value in (data["measured"]["t_start_s"], data["measured"]["t_end_s"], data["overlap"]["t_start_s"], data["axes"]["pitch"]["lag_s"]):
        assert value == round(value, 6) and len(repr(value).split(".")[1]) <= 6
    assert '"t_start_s": 46826.245,' in result.output


def test_simulate_monte_carlo_takes_the_scenarios_dispersions_and_touches_nothing_on_bad_input(tmp_path):
    out = tmp_path / "mc.mcap"
    result = CliRunner().invoke(cli, ["simulate", "pa1", "--monte-carlo", "40", "--out", str(out), "--json"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["runs"] == 40 and summary["diverged"] == 0
    from drogue.runfile import read_run

    assert "pa1_dispersions.yaml" in read_run(out).metadata["provenance"]["input_sha256"]
    before = out.read_bytes()
    bad = tmp_path / "bad.yaml"
    bad.write_text("format: drogue.dispersions/1\ndispersions:\n  capsule.mass_kg: {normal: -1}\n")
    for args in (["--disperse", str(bad)], ["--match", str(tmp_path / "absent.mcap")], ["--set", "nonsense=1"]):
        failed = CliRunner().invoke(cli, ["simulate", "pa1", "--monte-carlo", "40", "--out", str(out), *args])
        assert failed.exit_code == 1 and failed.output.count("\n") == 1, failed.output
    assert "Error: --set nonsense=1: scenario pa1.yaml has no key 'nonsense'" in failed.output
    assert out.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["bad.yaml", "mc.mcap"]


def test_a_report_that_fails_touches_no_file_of_the_earlier_one(tmp_path, sample_runs, monkeypatch):
    out = tmp_path / "report"
    assert CliRunner().invoke(cli, ["report", str(sample_runs["run"]), "--sim", str(sample_runs["sim"]), "-o", str(out)]).exit_code == 0
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    from drogue.report import pdf as report_pdf

    def broken(report):
        raise RuntimeError("the PDF could not be drawn")

    monkeypatch.setattr("drogue.report.document.report_pdf", broken)
    with pytest.raises(RuntimeError):
        CliRunner().invoke(cli, ["report", str(sample_runs["run"]), "--sim", str(sample_runs["mc"]), "-o", str(out)], catch_exceptions=False)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before  # the HTML and the figures too
    assert report_pdf.report_pdf is not broken


def test_recover_and_a_rewrite_replace_their_target_only_when_whole(tmp_path, sample_runs, monkeypatch):
    from drogue.runfile import read_run, rewrite_run

    cut = tmp_path / "cut.mcap"
    whole = sample_runs["run"].read_bytes()
    cut.write_bytes(whole[: len(whole) // 2])
    target = tmp_path / "recovered.mcap"
    target.write_bytes(b"an earlier recovery")
    from drogue.runfile import RunWriter

    original = RunWriter.write_raw

    def failing(self, *args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(RunWriter, "write_raw", failing)
    failed = CliRunner().invoke(cli, ["recover", str(cut), "-o", str(target)])
    assert failed.exit_code != 0 and target.read_bytes() == b"an earlier recovery"
    monkeypatch.setattr(RunWriter, "write_raw", original)
    assert CliRunner().invoke(cli, ["recover", str(cut), "-o", str(target)]).exit_code == 0
    assert read_run(target).status == "partial" and not (tmp_path / "recovered.partial.mcap").exists()  # whole: it replaced the target
    # verify's rewrite of a run file: a fault while adding keeps the original byte for byte
    run = tmp_path / "run.mcap"
    run.write_bytes(sample_runs["run"].read_bytes())
    before = run.read_bytes()

    def add(writer):
        raise OSError("disk full")

    with pytest.raises(OSError):
        rewrite_run(run, add)
    assert run.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["cut.mcap", "recovered.mcap", "run.mcap"]


def test_the_command_line_starts_without_loading_any_stage():
    """`drogue --help` and every command's start load the command modules only: each command imports its stage when it
    runs (a package's face would otherwise pull its whole stage, matplotlib with the report's, into every start)."""
    code = (
        "import sys, drogue.cli\n"
        "heavy = [m for m in ('matplotlib', 'scipy', 'cv2', 'numba') if m in sys.modules]\n"
        "stages = sorted({m.split('.')[1] for m in sys.modules if m.startswith('drogue.')} - {'cli', 'errors', 'pa1', 'timebase'})\n"
        "print(heavy, stages)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    assert done.stdout.strip() == "[] []", done.stdout

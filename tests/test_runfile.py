"""Run files: atomic writing, partial marking, DataFrames per topic, CSV export, a second reader."""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from drogue import runfile as rf
from drogue import timebase as tb
from drogue.errors import DrogueError


def _write_sample_run(path: Path, camera, n: int = 50, with_image: bool = True) -> dict:
    """A run with an angle series, a calibration message and a few annotated images."""
    bet0 = 13 * 3600 + 26.493
    bets = bet0 + np.arange(n) * 0.005
    pitch = 24 + 20 * np.sin(2 * np.pi * (bets - bet0) / 2.1)
    with rf.RunWriter(path, rf.provenance(inputs=[camera.source], argv=["drogue", "test"])) as run:
        run.add_topic("/camera/calibration", "foxglove.CameraCalibration")
        run.add_topic("/drogue/angles", rf.ANGLES_SCHEMA, rf.angles_schema(2))
        run.write("/camera/calibration", bets[0], rf.camera_calibration_message(camera, bets[0]))
        for i, b in enumerate(bets):
            run.write(
                "/drogue/angles",
                b,
                {
                    "bet_s": b,
                    "pitch_deg": pitch[i],
                    "yaw_deg": -3.0,
                    "chute1_pitch_deg": pitch[i] + 1,
                    "chute1_yaw_deg": 10.0,
                    "chute2_pitch_deg": pitch[i] - 1,
                    "chute2_yaw_deg": np.nan,
                },
            )
        if with_image:
            run.add_topic("/camera/image", "foxglove.CompressedImage")
            run.add_topic("/camera/annotations", "foxglove.ImageAnnotations")
            frame = np.full((108, 192, 3), 90, np.uint8)
            frame[40:60, 100:120] = 250
            for b in bets[::10]:
                run.write("/camera/image", b, rf.compressed_image_message(frame, b))
                run.write(
                    "/camera/annotations",
                    b,
                    {
                        "circles": [{"timestamp": tb.foxglove_time(b), "position": {"x": 110.5, "y": 50.5}, "diameter": 20, "thickness": 2}],
                        "points": [],
                        "texts": [],
                    },
                )
        run.attach_file(camera.source, name="calibration.yaml")
        run.add_metadata("settings", {"template_px": 31, "note": "test"})
    return {"bets": bets, "pitch": pitch}


def test_round_trip_topics_dataframes_metadata_attachments(tmp_path, pa1_camera):
    path = tmp_path / "run.mcap"
    truth = _write_sample_run(path, pa1_camera)
    run = rf.read_run(path)
    assert run.status == "complete"
    assert {t: i.message_count for t, i in run.topics.items()} == {
        "/camera/calibration": 1,
        "/drogue/angles": 50,
        "/camera/image": 5,
        "/camera/annotations": 5,
    }
    assert run.topics["/drogue/angles"].schema_name == "drogue.DrogueAngles"
    assert run.topics["/camera/image"].schema_name == "foxglove.CompressedImage"
    angles = run.frame("/drogue/angles")
    np.testing.assert_allclose(angles["pitch_deg"], truth["pitch"])
    np.testing.assert_allclose(angles["bet_s"], truth["bets"])
    assert angles["chute2_yaw_deg"].isna().all()  # NaN stored as null, read back as missing
    # log time is BET on the test date
    expected_ns = int(dt.datetime(2010, 5, 6, 13, 0, 26, 493000, tzinfo=dt.UTC).timestamp() * 1e9)
    assert abs(int(angles["log_time_ns"].iloc[0]) - expected_ns) < 1000
    assert run.topics["/drogue/angles"].start_bet_s == pytest.approx(truth["bets"][0], abs=1e-6)
    assert tb.format_clock(run.topics["/drogue/angles"].start_bet_s) == "13:00:26.493"
    calib = run.messages("/camera/calibration")[0]
    assert calib["distortion_model"] == "plumb_bob" and calib["K"][0] == 841.9 and len(calib["P"]) == 12
    image = rf.decode_compressed_image(run.messages("/camera/image")[0])
    assert image.shape == (108, 192, 3) and image[50, 110, 0] > 200
    assert run.attachments["calibration.yaml"] == Path(pa1_camera.source).read_bytes()
    prov = run.metadata["provenance"]
    assert prov["command_line"] == "drogue test"
    assert json.loads(prov["input_sha256"]) == {pa1_camera.source: rf.sha256_file(pa1_camera.source)}
    assert prov["drogue_version"]
    assert json.loads(run.metadata["settings"]["template_px"]) == 31


def test_a_runs_attached_calibration_and_vehicle_are_loaded_or_none(tmp_path, pa1_camera):
    path = tmp_path / "run.mcap"
    _write_sample_run(path, pa1_camera, with_image=False)  # a calibration attached, no vehicle
    run = rf.read_run(path)
    camera = rf.attached_camera(run)
    np.testing.assert_array_equal(camera.K, pa1_camera.K)
    np.testing.assert_array_equal(camera.D, pa1_camera.D)
    assert rf.attached_vehicle(run) is None


def test_exception_leaves_a_valid_file_marked_partial_with_the_work_done(tmp_path):
    path = tmp_path / "crash.mcap"
    with pytest.raises(RuntimeError):
        with rf.RunWriter(path, {"command_line": "x"}) as run:
            run.add_topic("/drogue/angles", rf.ANGLES_SCHEMA, rf.angles_schema(2))
            for i in range(7):
                run.write("/drogue/angles", 100.0 + i, {"bet_s": 100.0 + i, "pitch_deg": 1.0, "yaw_deg": 2.0})
            raise RuntimeError("decoder died at frame 7")
    run = rf.read_run(path)
    assert run.status == "partial"
    assert "frame 7" in run.metadata["run_status"]["reason"]
    assert run.topics["/drogue/angles"].message_count == 7
    assert not list(tmp_path.glob(".*partial"))


def test_final_name_appears_only_when_finished(tmp_path):
    path = tmp_path / "run.mcap"
    run = rf.RunWriter(path, {"command_line": "x"})
    run.add_topic("/drogue/angles", rf.ANGLES_SCHEMA, rf.angles_schema(1))
    run.write("/drogue/angles", 5.0, {"bet_s": 5.0, "pitch_deg": 1.0, "yaw_deg": 2.0})
    assert not path.exists()
    assert len(list(tmp_path.glob(".run.mcap.*.partial"))) == 1
    run.close()
    assert path.exists() and not list(tmp_path.glob("*.partial"))
    assert run.close() == path  # idempotent


def test_truncated_and_foreign_files_are_refused_in_one_line(tmp_path, pa1_camera):
    path = tmp_path / "run.mcap"
    _write_sample_run(path, pa1_camera, with_image=False)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    for bad in (cut, Path(pa1_camera.source), tmp_path / "absent.mcap"):
        with pytest.raises(DrogueError) as info:
            rf.read_run(bad)
        assert str(bad) in str(info.value) and "\n" not in str(info.value)


def test_export_writes_interchange_csv(tmp_path, pa1_camera):
    path = tmp_path / "run.mcap"
    truth = _write_sample_run(path, pa1_camera, with_image=False)
    written = rf.export_csv(rf.read_run(path), tmp_path / "csv")
    assert [p.name for p in written] == ["drogue_angles.csv"]
    table = pd.read_csv(written[0])
    assert list(table.columns[:3]) == ["time_s", "pitch_deg", "yaw_deg"]
    assert {"chute1_pitch_deg", "chute1_yaw_deg", "chute2_pitch_deg", "chute2_yaw_deg"} <= set(table.columns)
    np.testing.assert_allclose(table["time_s"], truth["bets"], atol=1e-6)
    np.testing.assert_allclose(table["pitch_deg"], truth["pitch"], atol=1e-6)


def test_export_without_angles_says_so(tmp_path):
    path = tmp_path / "empty.mcap"
    with rf.RunWriter(path, {"command_line": "x"}):
        pass
    with pytest.raises(DrogueError, match="no angle series"):
        rf.export_csv(rf.read_run(path), tmp_path / "csv")


def test_independent_typescript_reader_sees_the_same_file(tmp_path, pa1_camera):
    from conftest import assert_independent_reader_agrees

    path = tmp_path / "run.mcap"
    _write_sample_run(path, pa1_camera)
    ours = rf.read_run(path)
    theirs = assert_independent_reader_agrees(path)  # decoded values too: a sample of every topic
    assert theirs["attachments"] == ["calibration.yaml"]
    assert theirs["samples"]["/drogue/angles"][1]["value"]["chute2_yaw_deg"] is None  # NaN is written as null, read as null
    starts = [i.start_bet_s for i in ours.topics.values()]
    assert float(tb.log_time_ns_to_bet(int(theirs["start_ns"]))) == pytest.approx(min(starts), abs=1e-9)


def test_a_files_hash_is_remembered_only_while_the_file_is_the_same(tmp_path):
    import hashlib
    import os

    path = tmp_path / "film.bin"
    path.write_bytes(b"a" * 1000)
    first = rf.sha256_file(path)
    assert first == hashlib.sha256(b"a" * 1000).hexdigest() and rf.sha256_file(path) == first
    path.write_bytes(b"b" * 1000)  # the same size, written again: its modification time tells
    stat = os.stat(path)
    os.utime(path, ns=(stat.st_atime_ns, stat.st_mtime_ns + 1_000_000))
    assert rf.sha256_file(path) == hashlib.sha256(b"b" * 1000).hexdigest()

"""The canopy's own state: its angular diameter, range, tilt and axis from its rim, checked on canopies drawn from
exact geometry and on rendered films against their truth (the rim's helpers: test_rim.py)."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pandas as pd
import pytest

from drogue.angles import angles_to_direction
from drogue.camera import camera_to_body, pixels_to_camera_rays, project_camera_points
from drogue.tracking.canopy.rim import RIM_RAYS, RimSearch, RimStatus, fit_rim, vent_basis
from drogue.tracking.canopy.state import CanopyMeasurer, canopy_state

SKY, FABRIC = (200.0, 185.0, 160.0), (70.0, 110.0, 215.0)


def _disk_image(camera, vent_px, range_m, radius_m, tilt_deg, lean_towards_deg, size=(1080, 1920), on=None, fabric=FABRIC):
    """A flat disk (the canopy) centred on the vent seen at ``vent_px``, leaning ``tilt_deg`` from the line of sight
    towards ``lean_towards_deg`` (in the vent frame's x-y plane), drawn from its exact projection (16x supersampled)
    on the sky, or in front of the image ``on``: the image and the disk's axis in the camera frame."""
    ray = pixels_to_camera_rays(camera, np.array(vent_px, float))
    basis = vent_basis(ray)
    t, a = math.radians(tilt_deg), math.radians(lean_towards_deg)
    axis = basis.T @ np.array([math.sin(t) * math.cos(a), math.sin(t) * math.sin(a), math.cos(t)])
    e1 = np.cross(axis, basis[1])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    s = np.linspace(0, 2 * np.pi, 4000, endpoint=False)
    rim = range_m * ray + radius_m * (np.cos(s)[:, None] * e1 + np.sin(s)[:, None] * e2)
    uv = project_camera_points(camera, rim)
    scale = 16
    x0, y0 = (np.floor(uv.min(axis=0)) - 8).astype(int)
    x1, y1 = (np.ceil(uv.max(axis=0)) + 8).astype(int)
    mask = np.zeros(((y1 - y0) * scale, (x1 - x0) * scale), np.uint8)
    # film pixel x (its centre) is at supersampled (x - x0) * scale + (scale - 1) / 2, given to 1/16 of those
    corners = np.round(((uv - [x0, y0]) * scale + (scale - 1) / 2) * 16).astype(np.int32)
    cv2.fillPoly(mask, [corners], 255, cv2.LINE_8, shift=4)
    cover = cv2.resize(mask.astype(np.float32) / 255, (x1 - x0, y1 - y0), interpolation=cv2.INTER_AREA)
    image = np.empty(size + (3,), np.float32)
    image[:] = SKY if on is None else on
    cx0, cy0, cx1, cy1 = max(x0, 0), max(y0, 0), min(x1, size[1]), min(y1, size[0])  # the part in the frame
    cover = cover[cy0 - y0 : cy1 - y0, cx0 - x0 : cx1 - x0, None]
    image[cy0:cy1, cx0:cx1] = image[cy0:cy1, cx0:cx1] * (1 - cover) + np.array(fabric, np.float32) * cover
    return np.clip(np.round(image), 0, 255).astype(np.uint8), axis


def _angle_deg(a, b) -> float:
    return math.degrees(math.acos(np.clip(np.dot(a / np.linalg.norm(a), b / np.linalg.norm(b)), -1, 1)))


@pytest.mark.parametrize(
    ("vent_px", "tilt_deg", "towards_deg"),
    [((830.0, 540.0), 0.0, 0.0), ((1500.0, 300.0), 25.0, 40.0), ((400.0, 850.0), 40.0, 200.0)],
)
def test_a_disk_drawn_from_exact_geometry_gives_back_its_angular_diameter_range_tilt_and_axis(camera, vehicle, vent_px, tilt_deg, towards_deg):
    chute = vehicle.chutes[0]
    radius_m, range_m = chute.inflated_diameter_m / 2, 31.5
    image, axis_c = _disk_image(camera, vent_px, range_m, radius_m, tilt_deg, towards_deg)
    # searched from a prediction 6 % off (the tracker's geometry puts the vent at the trailing distance)
    rim = fit_rim(image, RimSearch.at(camera, *vent_px, 1.06 * radius_m / range_m))
    assert rim is not None and rim.status == RimStatus.FITTED and rim.points >= RIM_RAYS - 2
    state = canopy_state(rim, camera, chute.inflated_diameter_m)
    true_angular = math.degrees(2 * math.atan(radius_m / range_m))
    assert state.angular_diameter_deg / true_angular - 1 == pytest.approx(0, abs=3e-4)  # 0.004-0.018 % reached
    assert state.range_m / range_m - 1 == pytest.approx(0, abs=3e-4)
    # face-on, any ellipticity reads as a tilt of sqrt(2 (1 - b/a)): 0.9 deg is 0.007 px between the semi-axes
    assert state.tilt_deg == pytest.approx(tilt_deg, abs=1.3 if tilt_deg == 0 else 0.035)  # 0.89 face-on, 0.015-0.021 deg reached
    assert state.rim_residual_px < 0.1
    if tilt_deg >= 20:
        # the near side looks larger: the perspective tells which way the disk leans
        assert state.axis_resolved
        truth = camera_to_body(camera, axis_c)
        assert _angle_deg(angles_to_direction(state.axis_pitch_deg, state.axis_yaw_deg), truth) < 0.3
        assert _angle_deg(angles_to_direction(state.axis_other_pitch_deg, state.axis_other_yaw_deg), truth) > 2 * tilt_deg - 1


def test_a_rim_locked_on_an_inner_ring_is_moved_out_to_the_canopys_edge_by_a_probe(camera, vehicle):
    """A canopy with an inner ring (a ribbon's edge) at 0.82 of its radius, 11 px inside its edge: a search next to a
    fit on that ring stays on it (its window reaches 7 px); probing to 14 px finds the further ring all round and moves
    the fit out to the edge in one frame (as the measurer does for the frames after a first fit)."""
    radius_m, range_m = vehicle.chutes[0].inflated_diameter_m / 2, 31.5
    vent = (1200.0, 400.0)
    inner_only, _ = _disk_image(camera, vent, range_m, 0.82 * radius_m, 10.0, 30.0)
    locked = fit_rim(inner_only, RimSearch.at(camera, *vent, radius_m / range_m))
    image, _ = _disk_image(camera, vent, range_m, radius_m, 10.0, 30.0, fabric=(120.0, 150.0, 90.0))
    image, _ = _disk_image(camera, vent, range_m, 0.82 * radius_m, 10.0, 30.0, on=image)
    true_angular = math.degrees(2 * math.atan(radius_m / range_m))
    stays = canopy_state(fit_rim(image, RimSearch.at(camera, *vent, radius_m / range_m, previous=locked)), camera, 2 * radius_m)
    assert stays.angular_diameter_deg / true_angular - 1 == pytest.approx(-0.18, abs=0.005)
    moved = canopy_state(fit_rim(image, RimSearch.at(camera, *vent, radius_m / range_m, previous=locked), probe=True), camera, 2 * radius_m)
    assert moved.angular_diameter_deg / true_angular - 1 == pytest.approx(0, abs=5e-4)  # 0.03 % reached
    assert moved.tilt_deg == pytest.approx(10.0, abs=0.05)  # 0.03 deg reached


def test_rays_out_of_the_frame_are_not_searched_and_a_rim_mostly_out_is_partial(camera, vehicle):
    chute = vehicle.chutes[0]
    radius_m, range_m = chute.inflated_diameter_m / 2, 31.5
    vent = (1850.0, 500.0)  # 70 px from the right edge: part of the rim is out of the frame
    image, _ = _disk_image(camera, vent, range_m, radius_m, 0.0, 0.0)
    measurer = CanopyMeasurer(camera, vehicle)
    (row, none) = measurer.measure(0, image, [vent, None])
    assert none.status == RimStatus.NONE and math.isnan(none.range_m)
    assert row.status == RimStatus.PARTIAL and 0.4 < row.rim_seen < 0.75
    assert row.range_m / range_m - 1 == pytest.approx(0, abs=3e-3)  # fitted on what is seen


def test_a_canopy_whose_vent_is_lost_still_covers_the_others_rim_where_it_was_last_fitted(camera, vehicle, monkeypatch):
    """Chute 2's canopy in front of chute 1's: while its vent is measured, chute 1's rays over it are not searched;
    on frames where the tracker loses it, it still covers them (where its rim was last fitted, grown a pixel a frame),
    so chute 1's rim is not fitted on its edge."""
    from drogue.tracking.canopy import state as canopy_stage

    radius_m, range_m = vehicle.chutes[0].inflated_diameter_m / 2, 31.5
    behind, front = (880.0, 540.0), (960.0, 540.0)  # 80 px apart: the front one covers a third of the other's rim
    image, _ = _disk_image(camera, behind, range_m, radius_m, 0.0, 0.0)
    image, _ = _disk_image(camera, front, range_m, radius_m, 0.0, 0.0, on=image, fabric=(40.0, 60.0, 120.0))
    true_angular = math.degrees(2 * math.atan(radius_m / range_m))

    def measured(cover_frames: int):
        monkeypatch.setattr(canopy_stage, "COVER_FRAMES", cover_frames)
        measurer = CanopyMeasurer(camera, vehicle)
        both = measurer.measure(0, image, [behind, front])[0]
        lost = measurer.measure(1, image, [behind, None])[0]
        return both, lost

    both, lost = measured(canopy_stage.COVER_FRAMES)
    assert 0.6 < both.rim_seen < 0.7 and lost.rim_seen == both.rim_seen
    for row in (both, lost):
        assert row.status == RimStatus.PARTIAL
        assert row.angular_diameter_deg / true_angular - 1 == pytest.approx(0, abs=5e-4)  # 0.02-0.03 % reached
    # without the cover the rays over it are searched (drawn disks this clean leave its edge to the outlier
    # rejection; on harsh film it took chute 1's angular diameter from 0.6 to 2.3 % RMS)
    _, uncovered = measured(0)
    assert uncovered.rim_seen == 1.0


def test_a_rendered_leaning_canopy_is_measured_against_its_truth(camera, vehicle, tmp_path):
    """A pa1 film (its look with a solid skirt band, without breathing) whose canopies lean 25 deg from their risers, measured next to the
    truth's vents: what the tracker's canopy stage reaches on a clean film."""
    from dataclasses import replace

    from drogue import synth

    look = replace(synth.film_look("pa1", None, 3), breathing=0.0, solid_skirt=True)
    spec = synth.SynthSpec(preset="pa1", frames=24, seed=3, canopy=synth.CanopyMotion(tilt_deg=25.0))
    film = synth.plan_film(spec, camera, vehicle, look=look)
    truth = film.truth
    measurer = CanopyMeasurer(camera, vehicle)
    errors: dict[str, list] = {"angular": [], "range": [], "tilt": [], "axis": []}
    for f, image in enumerate(synth.render_frames(film)):
        vents = [(truth[f"{c.name}_u_px"][f] + truth.weave_dx_px[f], truth[f"{c.name}_v_px"][f] + truth.weave_dy_px[f]) for c in vehicle.chutes]
        for c, row in enumerate(measurer.measure(f, image, vents)):
            name = vehicle.chutes[c].name
            assert row.status == RimStatus.FITTED
            errors["angular"].append(row.angular_diameter_deg / truth[f"{name}_angular_diameter_deg"][f] - 1)
            errors["range"].append(row.range_m / truth[f"{name}_range_m"][f] - 1)
            errors["tilt"].append(row.tilt_deg - truth[f"{name}_axis_tilt_deg"][f])
            true_axis = angles_to_direction(truth[f"{name}_axis_pitch_deg"][f], truth[f"{name}_axis_yaw_deg"][f])
            errors["axis"].append(_angle_deg(angles_to_direction(row.axis_pitch_deg, row.axis_yaw_deg), true_axis))
    rms = {k: float(np.sqrt(np.mean(np.square(v)))) for k, v in errors.items()}
    # reached: angular diameter and range 0.033 %, tilt 0.089 deg, axis 0.12 deg RMS (0.40 deg at most)
    assert rms["angular"] < 5e-4 and rms["range"] < 5e-4, rms
    assert rms["tilt"] < 0.13 and rms["axis"] < 0.19, rms
    assert pd.Series(errors["axis"]).max() < 0.5  # no axis read the wrong way


def test_track_canopy_stores_each_frames_canopy_exports_it_and_a_hand_correction_keeps_it(camera, vehicle, tmp_path):
    from dataclasses import replace

    from click.testing import CliRunner

    from drogue import synth
    from drogue.cli import cli
    from drogue.runfile import read_run
    from drogue.runfile.reader import vent_track
    from drogue.tracking.correction.marks import Mark, write_marks

    look = replace(synth.film_look("pa1", None, 8), solid_skirt=True)
    film = synth.plan_film(synth.SynthSpec(preset="pa1", frames=30, seed=8, canopy=synth.CanopyMotion(tilt_deg=20.0)), camera, vehicle, look=look)
    path = tmp_path / "lean.mov"
    synth.write_film(film, path)
    truth = film.truth
    runner = CliRunner()
    result = runner.invoke(cli, ["track", str(path), "--out", str(tmp_path / "out"), "--canopy", "--json"])
    assert result.exit_code == 0, result.output
    run = read_run(tmp_path / "out" / "lean.mcap")
    assert run.metadata_json("tracking", "options")["canopy"] is True
    for chute in ("chute1", "chute2"):
        table = run.frame(f"/canopy/{chute}")
        assert run.topics[f"/canopy/{chute}"].schema_name == "drogue.CanopyState"
        assert list(table.frame) == list(range(30)) and (table.status == RimStatus.FITTED).all()
        error = table.angular_diameter_deg.astype(float) / truth[f"{chute}_angular_diameter_deg"] - 1
        assert np.sqrt(np.mean(error**2)) < 0.05  # with breathing (3 %), the angular diameter is what the film shows
        assert np.sqrt(np.mean((table.tilt_deg.astype(float) - truth[f"{chute}_axis_tilt_deg"]) ** 2)) < 1.5
    result = runner.invoke(cli, ["export", str(tmp_path / "out" / "lean.mcap"), "--csv", str(tmp_path / "csv")])
    assert result.exit_code == 0, result.output
    exported = pd.read_csv(tmp_path / "csv" / "canopy_chute1.csv")
    assert len(exported) == 30 and {"range_m", "tilt_deg", "axis_pitch_deg", "axis_resolved"} <= set(exported.columns)
    result = runner.invoke(cli, ["info", str(tmp_path / "out" / "lean.mcap")])
    assert result.exit_code == 0 and "canopy chute1: measured on 30 of 30 frames; range" in result.output, result.output
    result = runner.invoke(cli, ["report", str(tmp_path / "out" / "lean.mcap"), "-o", str(tmp_path / "report")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "report" / "figures" / "canopy_state.png").is_file()  # the report draws the canopies
    truth.to_csv(tmp_path / "lean.truth.csv", index=False)
    result = runner.invoke(
        cli, ["compare", "--measured", str(tmp_path / "out" / "lean.mcap"), "--reference", str(tmp_path / "lean.truth.csv"), "--json"]
    )
    assert result.exit_code == 0, result.output
    riser = json.loads(result.output)["canopy"]["chute1"]["riser_length_m"]
    assert riser["samples"] == 30 and riser["rms_difference"] < 1.5  # the breathing (3 %) reads as range: some 0.7 m
    assert abs(riser["mean_difference"]) < riser["rms_difference"] + 1e-12

    # a mark where the tracker already was: the canopy rows of the frames whose vent did not move stay as they were
    before = run.frame("/canopy/chute1")
    vents_before = {c: vent_track(run, c) for c in ("chute1", "chute2")}
    marks = tmp_path / "marks.csv"
    u, v = truth.chute1_u_px[15] + truth.weave_dx_px[15] + 3.0, truth.chute1_v_px[15] + truth.weave_dy_px[15]
    write_marks(marks, [Mark(15, "chute1", u, v)])
    result = runner.invoke(cli, ["track", str(path), "--out", str(tmp_path / "out"), "--canopy", "--marks", str(marks), "--json"])
    assert result.exit_code == 0, result.output
    corrected = read_run(tmp_path / "out" / "lean.mcap")
    after = corrected.frame("/canopy/chute1")
    assert (after.status == RimStatus.FITTED).all() and list(after.frame) == list(range(30))  # measured again where the vent moved
    moved = {
        c: np.hypot(*(vent_track(corrected, c)[k].astype(float) - vents_before[c][k].astype(float) for k in ("u_px", "v_px"))).to_numpy()
        for c in ("chute1", "chute2")
    }
    assert moved["chute1"][15] == pytest.approx(3.0, abs=0.5)
    stayed = (moved["chute1"] <= 1.0) & (moved["chute2"] <= 1.0)
    assert 0 < stayed.sum() < 30
    pd.testing.assert_frame_equal(after[stayed].drop(columns="log_time_ns"), before[stayed].drop(columns="log_time_ns"))
    assert not np.allclose(after.range_m[~stayed].astype(float), before.range_m[~stayed].astype(float), rtol=0, atol=0)  # measured again


def test_a_block_written_before_its_last_canopies_were_measured_says_they_were_not(camera, vehicle, tmp_path):
    """An interrupt between a frame's track and its canopies' measurement: the run's canopy rows stay one per frame,
    those frames' not measured (never another frame's)."""
    from conftest import PA1_SYNC
    from drogue.runfile import RunWriter, read_run
    from drogue.tracking.canopy.state import CanopyRow
    from drogue.tracking.frames.video import DecodeReport
    from drogue.tracking.options import TrackOptions
    from drogue.tracking.results import VentRow
    from drogue.tracking.status import Status
    from drogue.tracking.writer import ResultStream

    sync = PA1_SYNC
    row = VentRow(900.0, 500.0, 0.1, 0.9, 6.0, int(Status.TRACKED))
    measured = CanopyRow(8.5, 0.01, 31.5, 0.02, 12.0, 0.3, 30.0, 1.0, 40.0, 5.0, True, 62.0, 61.0, 0.1, 1.0, 0)
    with RunWriter(tmp_path / "run.mcap", {}) as run:
        results = ResultStream(run, ("chute1", "chute2"), camera, vehicle, sync, TrackOptions(canopy=True), 200.0)
        results.block([[row, row]] * 5, DecodeReport(), [[measured, measured]] * 3, flush=True)
    table = read_run(tmp_path / "run.mcap").frame("/canopy/chute1")
    assert list(table.frame) == [0, 1, 2, 3, 4] and list(table.status) == [0, 0, 0, 2, 2]

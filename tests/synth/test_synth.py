"""The synthetic film generator: its truth against independent geometry, its pixels against its truth."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
import yaml
from click.testing import CliRunner

from drogue import synth
from drogue.angles import AngleSeries, angles_to_direction
from drogue.calibration import default_camera_path
from drogue.cli import cli
from drogue.errors import DrogueError
from drogue.runfile import read_run
from drogue.vehicle import default_vehicle_path

CALIB = yaml.safe_load(default_camera_path().read_text())
VEHICLE = yaml.safe_load(default_vehicle_path().read_text())


def independent_pixels(pitch_deg, yaw_deg, chute: dict, R_body_from_camera, D=None):
    """Vent pixels from the files' raw numbers with OpenCV: no drogue code involved."""
    p, y = np.radians(pitch_deg), np.radians(yaw_deg)
    d = np.stack([np.ones_like(p), np.tan(y), np.tan(p)], axis=-1)  # atan2(dz, dx) = pitch, atan2(dy, dx) = yaw
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    vent = np.asarray(chute["attach_point_body_m"]) + chute["trailing_distance_m"] * d
    R = np.asarray(R_body_from_camera, float)
    t_cam = np.asarray(CALIB["mounting"]["camera_position_body_m"], float)
    rvec, _ = cv2.Rodrigues(R.T)
    i = CALIB["intrinsics"]
    K = np.array([[i["fx_px"], 0, i["cx_px"]], [0, i["fy_px"], i["cy_px"]], [0, 0, 1]])
    dist = CALIB["distortion"]
    D = np.array([dist[k] for k in ("k1", "k2", "p1", "p2", "k3")]) if D is None else D
    uv, _ = cv2.projectPoints(vent.reshape(-1, 1, 3), rvec, -R.T @ t_cam, K, D)
    return uv.reshape(-1, 2)


def test_truth_pixels_are_the_camera_models_projection_of_the_truth_angles(camera, vehicle):
    film = synth.plan_film(synth.SynthSpec(preset="pa1", frames=700), camera, vehicle)
    truth = film.truth
    for chute in VEHICLE["chutes"]:
        name = chute["name"]
        uv = independent_pixels(truth[f"{name}_pitch_deg"], truth[f"{name}_yaw_deg"], chute, CALIB["mounting"]["R_body_from_camera"])
        np.testing.assert_allclose(truth[[f"{name}_u_px", f"{name}_v_px"]].to_numpy(), uv, atol=1e-6)
        assert truth[f"{name}_vent_in_frame"].all()
    # the film covers the paper's character: pitch about 5..45 deg, yaw within +-30, a 2.1 s oscillation
    assert 3 < truth.pitch_deg.min() < 12 and 38 < truth.pitch_deg.max() < 47
    assert truth.yaw_deg.abs().max() < 30
    assert len(truth) == 700 and np.allclose(np.diff(truth.bet_s), 0.005)


def test_truth_follows_a_mounting_error_the_calibration_does_not_know(camera, vehicle):
    error = (0.4, -0.3, 0.2)
    spec = synth.SynthSpec(preset="pa1", frames=50, perturbations=synth.Perturbations(mounting_error_deg=error))
    truth = synth.plan_film(spec, camera, vehicle).truth
    rotation, _ = cv2.Rodrigues(np.radians(error))
    R_true = np.asarray(CALIB["mounting"]["R_body_from_camera"], float) @ rotation
    chute = VEHICLE["chutes"][0]
    uv_true = independent_pixels(truth.chute1_pitch_deg, truth.chute1_yaw_deg, chute, R_true)
    uv_nominal = independent_pixels(truth.chute1_pitch_deg, truth.chute1_yaw_deg, chute, CALIB["mounting"]["R_body_from_camera"])
    got = truth[["chute1_u_px", "chute1_v_px"]].to_numpy()
    np.testing.assert_allclose(got, uv_true, atol=1e-6)
    assert np.min(np.linalg.norm(got - uv_nominal, axis=1)) > 2.0  # about 0.5 deg: several pixels


def test_lens_error_moves_the_truth_pixels(camera, vehicle):
    delta = (0.004, -0.002, 0.0, 0.0, 0.0)
    spec = synth.SynthSpec(preset="pa1", frames=20, perturbations=synth.Perturbations(lens_error=delta))
    truth = synth.plan_film(spec, camera, vehicle).truth
    D = np.array([CALIB["distortion"][k] for k in ("k1", "k2", "p1", "p2", "k3")]) + delta
    uv = independent_pixels(truth.chute2_pitch_deg, truth.chute2_yaw_deg, VEHICLE["chutes"][1], CALIB["mounting"]["R_body_from_camera"], D=D)
    np.testing.assert_allclose(truth[["chute2_u_px", "chute2_v_px"]].to_numpy(), uv, atol=1e-6)


def test_clock_and_frame_sequence_perturbations():
    clock = synth.FilmClock(fps=200.0, film_start_s=5971.355, bet_minus_film_s=40854.89)
    p = synth.Perturbations(clock_offset_s=0.012, clock_drift_ppm=2000.0, dropped_exposures=(5, 6), duplicated_exposures=(9,))
    timing = synth.plan_timing(12, clock, p)
    assert timing.exposure.tolist() == [0, 1, 2, 3, 4, 7, 8, 9, 9, 10, 11, 12]
    assert timing.duplicate.tolist() == [False] * 8 + [True] + [False] * 3
    assert timing.dropped_before.tolist() == [0] * 5 + [2] + [0] * 6
    np.testing.assert_allclose(timing.film_time_s, 5971.355 + timing.exposure / 200)
    elapsed = timing.exposure / 200
    np.testing.assert_allclose(timing.bet_s, 5971.355 + 40854.89 + 0.012 + elapsed * (1 + 2000e-6))


def _vent_centroid(gray: np.ndarray, u: float, v: float, radius_px: float) -> np.ndarray:
    """A simple centroid of the vent: the bright hole (sky) inside the dark vent band.

    The blob is the connected region brighter than halfway between the band and
    the sky at the vent, grown by a pixel; pixels weigh by their brightness above
    the band's (antialiased edges count in part).
    """
    r = int(np.ceil(radius_px * 3))
    x0, y0 = int(round(u)) - r, int(round(v)) - r
    window = gray[y0 : y0 + 2 * r + 1, x0 : x0 + 2 * r + 1].astype(float)
    sky, band = window[r, r], np.percentile(window, 2)
    _, labels = cv2.connectedComponents((window > (sky + band) / 2).astype(np.uint8), connectivity=4)
    blob = cv2.dilate((labels == labels[r, r]).astype(np.uint8), np.ones((3, 3), np.uint8)).astype(bool)
    weight = np.clip((window - band) / (sky - band), 0, 1) * blob
    yy, xx = np.mgrid[y0 : y0 + 2 * r + 1, x0 : x0 + 2 * r + 1]
    return np.array([(weight * xx).sum(), (weight * yy).sum()]) / weight.sum()


def _projected_vent_centroid(camera, vent_c: np.ndarray, normal_c: np.ndarray, radius_m: float) -> np.ndarray:
    """Area centroid of the vent circle's projected outline (independent of the renderer's texture)."""
    n = normal_c / np.linalg.norm(normal_c)
    e1 = np.cross([0.0, 1.0, 0.0], n)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(n, e1)
    t = np.linspace(0, 2 * np.pi, 720, endpoint=False)
    rim = vent_c + radius_m * (np.cos(t)[:, None] * e1 + np.sin(t)[:, None] * e2)
    uv, _ = cv2.projectPoints(rim.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K, camera.D)
    x, y = uv.reshape(-1, 2).T
    cross = x * np.roll(y, -1) - np.roll(x, -1) * y
    area = cross.sum() / 2
    return np.array([((x + np.roll(x, -1)) * cross).sum(), ((y + np.roll(y, -1)) * cross).sum()]) / (6 * area)


def test_clean_render_puts_the_vent_where_the_truth_says(camera, vehicle):
    """Across the frame and into its corners, by a simple centroid."""
    # chutes swept from near the centre into the frame's right-hand corners, where the distortion is largest
    bet = 46826.0 + np.arange(0, 1.2, 0.005)
    s = 0.1 + 0.9 * (bet - bet[0]) / 1.1
    series = AngleSeries(
        bet_s=bet, pitch_deg=np.stack([2 + 48 * s, 5 + 45 * s]), yaw_deg=np.stack([28 * s, -27 * s]), chute_names=("chute1", "chute2"), source="sweep"
    )
    look = replace(synth.PRESETS["clean"].look, suspension_lines=False)
    clock = synth.FilmClock(film_start_s=bet[0] - 40854.89 + 0.01)
    film = synth.plan_film(synth.SynthSpec(preset="clean", frames=220, clock=clock), camera, vehicle, series, look=look)
    renderer = synth.SceneRenderer(film.camera_true, vehicle, film.look, seed=1)
    to_truth, to_outline, pitch = [], [], []
    for f in range(0, 220, 12):
        gray = renderer.render(film.plan, f).mean(axis=2)
        row = film.truth.iloc[f]
        for c, chute in enumerate(vehicle.chutes):
            assert not row[f"{chute.name}_occluded"]
            truth_uv = np.array([row[f"{chute.name}_u_px"], row[f"{chute.name}_v_px"]])
            radius = row[f"{chute.name}_diameter_px"] * chute.vent_diameter_m / chute.inflated_diameter_m / 2
            found = _vent_centroid(gray, *truth_uv, radius)
            outline = _projected_vent_centroid(camera, film.plan.vent_c[f, 0, c], film.plan.normal_c[f, 0, c], chute.vent_diameter_m / 2)
            to_truth.append(np.linalg.norm(found - truth_uv))
            to_outline.append(np.linalg.norm(found - outline))
            pitch.append(row[f"{chute.name}_pitch_deg"])
    to_truth, to_outline, pitch = map(np.array, (to_truth, to_outline, pitch))
    assert film.truth.chute1_u_px.max() > 1750 and film.truth.chute1_v_px.min() < 140  # reached the corner
    # the rendered vent is the projected vent, everywhere (the lens remap is the camera model)
    assert to_outline.max() < 0.1, to_outline
    # and within 0.2 px of the truth centre over the film's range (pitch <= 45 deg). Beyond, in the
    # corners, perspective moves a disk's image centroid off its centre's image (about 0.2 px at 50 deg)
    assert to_truth[pitch <= 45].max() < 0.2, to_truth
    assert np.sqrt(np.mean(to_truth**2)) < 0.12


def test_same_seed_same_film_bit_for_bit_whatever_the_workers(camera, vehicle):
    spec = synth.SynthSpec(preset="pa1", frames=6, seed=11)
    one = list(synth.render_frames(synth.plan_film(spec, camera, vehicle), workers=1))
    two = list(synth.render_frames(synth.plan_film(spec, camera, vehicle), workers=2))
    assert all(np.array_equal(a, b) for a, b in zip(one, two)) and len(one) == 6
    other = list(synth.render_frames(synth.plan_film(replace(spec, seed=12), camera, vehicle), workers=1))
    assert not np.array_equal(one[3], other[3])


def test_film_and_truth_files(tmp_path, camera, vehicle):
    out = tmp_path / "film.mov"
    result = CliRunner().invoke(cli, ["synth", str(out), "--frames", "12", "--seed", "3", "--json", "--workers", "2"])
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    capture = cv2.VideoCapture(str(out))
    frames = []
    while True:
        ok, frame = capture.read()
        if not ok:
            break
        frames.append(frame)
    assert len(frames) == 12 and frames[0].shape == (1080, 1920, 3)
    truth_csv = pd.read_csv(summary["truth_csv"])
    run = read_run(summary["truth_mcap"])
    assert run.status == "complete"
    assert run.topics["/truth/angles"].message_count == 12 and run.topics["/truth/frames"].message_count == 12
    np.testing.assert_allclose(run.frame("/truth/angles")["chute1_pitch_deg"], truth_csv.chute1_pitch_deg, atol=1e-6)
    assert {"pa1_camera.yaml", "pa1_vehicle.yaml"} <= set(run.attachments)
    assert json.loads(run.metadata["synth"]["spec"])["seed"] == 3
    # the same command again: the same film and truth
    again = tmp_path / "again.mov"
    assert CliRunner().invoke(cli, ["synth", str(again), "--frames", "12", "--seed", "3", "--workers", "1"]).exit_code == 0
    capture = cv2.VideoCapture(str(again))
    for frame in frames:
        ok, other = capture.read()
        assert ok and np.array_equal(frame, other)
    assert (tmp_path / "again.truth.csv").read_bytes() == Path(summary["truth_csv"]).read_bytes()
    assert not list(tmp_path.glob(".*partial*"))


def test_harsh_preset_leaves_the_frame_in_a_corner_and_overlaps(camera, vehicle):
    truth = synth.plan_film(synth.SynthSpec(preset="harsh", frames=700), camera, vehicle).truth
    out = ~truth.chute2_vent_in_frame
    assert 10 < out.sum() < 200 and not out.iloc[0]  # leaves mid-film, comes back
    assert truth.loc[out, "chute2_u_px"].min() > 1900 and truth.loc[out, "chute2_v_px"].max() < 400  # top-right corner
    assert (truth.chute2_canopy_in_frame < 1).sum() > out.sum()  # partly out before and after
    assert truth.chute1_occluded.any() and truth.chute2_occluded.any()


def _angles_csv(path: Path, bet: np.ndarray, pitch: np.ndarray, yaw: np.ndarray) -> Path:
    table = pd.DataFrame({"time_s": bet, "chute1_pitch_deg": pitch, "chute1_yaw_deg": yaw, "chute2_pitch_deg": pitch - 3, "chute2_yaw_deg": -yaw})
    table.to_csv(path, index=False)
    return path


@pytest.mark.parametrize(
    "edit, words",
    [
        (lambda b, p, y: (b, np.where(np.arange(b.size) == 40, np.nan, p), y), "chute1_pitch_deg is missing or NaN at sample 40"),
        (lambda b, p, y: (np.where(np.arange(b.size) > 50, b + 0.2, b), p, y), "gap of 0.2"),
        (lambda b, p, y: (b, p + 60, y), "leaves the frame at frame"),
        (lambda b, p, y: (b[:30], p[:30], y[:30]), "covers BET"),
    ],
)
def test_bad_angle_series_get_a_clear_message(tmp_path, edit, words):
    bet = 46826.3 + np.arange(0, 0.5, 0.005)
    bet, pitch, yaw = edit(bet, 20 + 10 * np.sin(bet * 3), 5 * np.cos(bet * 3))
    path = _angles_csv(tmp_path / "angles.csv", bet, pitch, yaw)
    result = CliRunner().invoke(cli, ["synth", str(tmp_path / "f.mov"), "--angles", str(path), "--frames", "60"])
    assert result.exit_code == 1
    assert words in result.output and str(path) in result.output
    assert not (tmp_path / "f.mov").exists()


def test_angles_from_file_drive_the_film(tmp_path, camera, vehicle):
    bet = 46826.3 + np.arange(0, 0.5, 0.005)
    path = _angles_csv(tmp_path / "angles.csv", bet, 20 + 10 * np.sin(bet * 3), 5 * np.cos(bet * 3))
    from drogue.runfile import read_angle_series

    series = read_angle_series(path)
    clock = synth.FilmClock(film_start_s=bet[0] - synth.PA1_BET_MINUS_FILM_S + 0.01)
    truth = synth.plan_film(synth.SynthSpec(preset="pa1", frames=40, clock=clock), camera, vehicle, series).truth
    expected = np.interp(truth.bet_s, bet, 20 + 10 * np.sin(bet * 3))
    np.testing.assert_allclose(truth.chute1_pitch_deg, expected, atol=1e-4)
    # a run file's angle series drives a film just as well (here: a first film's truth file drives a second film,
    # whose truth follows it)
    run_path = tmp_path / "first.mov"
    assert CliRunner().invoke(cli, ["synth", str(run_path), "--frames", "30", "--preset", "clean"]).exit_code == 0
    from_run = read_angle_series(tmp_path / "first.truth.mcap")
    assert from_run.chute_names == ("chute1", "chute2") and from_run.bet_s.size == 30
    later = synth.FilmClock(film_start_s=synth.PA1_FILM_START_S + 0.01)  # inside the first film's span, exposures and all
    second = synth.plan_film(synth.SynthSpec(preset="clean", frames=20, clock=later), camera, vehicle, from_run).truth
    np.testing.assert_allclose(second.chute1_pitch_deg, np.interp(second.bet_s, from_run.bet_s, from_run.pitch_deg[0]), atol=1e-4)
    np.testing.assert_allclose(second.chute2_yaw_deg, np.interp(second.bet_s, from_run.bet_s, from_run.yaw_deg[1]), atol=1e-4)
    with pytest.raises(DrogueError, match="no angles for chute"):
        synth.plan_film(synth.SynthSpec(frames=10, clock=clock), camera, vehicle, replace(series, chute_names=("left", "right")))


def test_a_canopy_that_moves_on_its_riser_is_in_the_truth_from_the_geometry(camera, vehicle):
    """The riser's stretch and the canopy's lean (synth.CanopyMotion), checked against the motion's own formulas and the
    vent's geometry; with no canopy motion the axis is the riser's direction."""
    motion = synth.CanopyMotion(stretch_m=0.4, stretch_hz=1.2, tilt_deg=20.0, tilt_hz=0.4)
    film = synth.plan_film(synth.SynthSpec(preset="clean", frames=40, seed=2, canopy=motion), camera, vehicle)
    truth = film.truth
    t = truth.bet_s.to_numpy() - film.bet_zero_s
    for c, chute in enumerate(vehicle.chutes):
        name = chute.name
        expected = chute.trailing_distance_m + 0.4 * np.sin(2 * np.pi * 1.2 * t + 1.7 * c)
        np.testing.assert_allclose(truth[f"{name}_riser_length_m"], expected, atol=1e-9)
        riser = angles_to_direction(truth[f"{name}_pitch_deg"].to_numpy(), truth[f"{name}_yaw_deg"].to_numpy())
        axis = angles_to_direction(truth[f"{name}_axis_pitch_deg"].to_numpy(), truth[f"{name}_axis_yaw_deg"].to_numpy())
        lean = np.degrees(np.arccos(np.clip(np.sum(riser * axis, axis=1), -1, 1)))
        np.testing.assert_allclose(lean, np.abs(20.0 * np.sin(2 * np.pi * 0.4 * t + 0.4 + 1.1 * c)), atol=1e-6)
        angular = 2 * np.degrees(np.arctan(truth[f"{name}_diameter_m"] / 2 / truth[f"{name}_range_m"]))
        np.testing.assert_allclose(truth[f"{name}_angular_diameter_deg"], angular, rtol=1e-12)
        assert truth[f"{name}_axis_tilt_deg"].between(0, 90).all() and truth[f"{name}_axis_tilt_deg"].max() > 15
    still = synth.plan_film(synth.SynthSpec(preset="clean", frames=5, seed=2), camera, vehicle).truth
    np.testing.assert_allclose(still.chute1_axis_pitch_deg, still.chute1_pitch_deg, atol=1e-9)
    np.testing.assert_allclose(still.chute1_riser_length_m, vehicle.chutes[0].trailing_distance_m, atol=1e-12)


def test_a_film_from_a_two_body_flight_shows_its_risers_and_canopies(tmp_path, camera, vehicle):
    """``synth --angles`` of a simulated run flies its canopies (/sim/canopy): the truth's riser lengths and axes are
    the flight's; ``--splay`` spreads the chutes and turns their axes with them."""
    sim = tmp_path / "two_body.mcap"
    assert CliRunner().invoke(cli, ["simulate", "pa1", "--model", "two_body", "--out", str(sim)]).exit_code == 0
    from drogue.runfile import read_angle_series, read_canopy_series

    series, flown = read_angle_series(sim), read_canopy_series(sim)
    clock = synth.FilmClock(film_start_s=series.bet_s[0] + 1.0 - synth.PA1_BET_MINUS_FILM_S)
    spec = synth.SynthSpec(preset="clean", frames=200, clock=clock)
    film = synth.plan_film(spec, camera, vehicle, series, flown_canopy=flown)
    truth = film.truth
    for c, chute in enumerate(vehicle.chutes):
        flight_length = np.interp(truth.bet_s, flown.bet_s, flown.quantities["riser_length_m"][c])
        np.testing.assert_allclose(truth[f"{chute.name}_riser_length_m"], flight_length, atol=2e-4)
        assert truth[f"{chute.name}_riser_length_m"].max() < chute.trailing_distance_m - 0.3  # the drag has fallen
        np.testing.assert_allclose(
            truth[f"{chute.name}_axis_yaw_deg"], np.interp(truth.bet_s, flown.bet_s, flown.quantities["axis_yaw_deg"][c]), atol=2e-4
        )
        flight_range = np.interp(truth.bet_s, flown.bet_s, flown.quantities["range_m"][c])
        np.testing.assert_allclose(truth[f"{chute.name}_range_m"], flight_range, atol=2e-4)  # the same camera, the same place
    spread, turned = synth.splayed(series, vehicle, 4.0, flown)
    side = np.sign([c.attach_point_m[1] for c in vehicle.chutes])
    np.testing.assert_allclose(spread.yaw_deg - series.yaw_deg, 4.0 * side[:, None] * np.ones_like(series.yaw_deg))
    np.testing.assert_allclose(turned.quantities["axis_yaw_deg"] - flown.quantities["axis_yaw_deg"], spread.yaw_deg - series.yaw_deg)
    with pytest.raises(DrogueError, match="its canopies are flown"):
        synth.plan_film(replace(spec, canopy=synth.CanopyMotion(stretch_m=0.2)), camera, vehicle, series, flown_canopy=flown)
    result = CliRunner().invoke(cli, ["synth", str(tmp_path / "f.mov"), "--frames", "2", "--splay", "4"])
    assert result.exit_code == 1 and "--splay 4: spreads the chutes of --angles" in result.output


def test_a_solid_skirt_fills_the_canopys_outer_band_and_nothing_else(camera, vehicle):
    film = synth.plan_film(synth.SynthSpec(preset="clean", frames=1, seed=4), camera, vehicle)
    gapped = synth.SceneRenderer(film.camera_true, film.vehicle, film.look, 4).render(film.plan, 0).astype(int)
    solid_look = replace(film.look, solid_skirt=True)
    solid = synth.SceneRenderer(film.camera_true, film.vehicle, solid_look, 4).render(film.plan, 0).astype(int)
    changed = np.any(solid != gapped, axis=2)
    from drogue.camera import project_camera_points
    from drogue.synth.truth import disk_basis

    def outline(c: int, radius_m: float) -> np.ndarray:
        plan = film.plan
        centre, axis = plan.vent_c[0, 0, c], plan.normal_c[0, 0, c]
        e1, e2 = disk_basis(axis)
        s = np.linspace(0, 2 * np.pi, 720, endpoint=False)
        return project_camera_points(camera, centre + radius_m * (np.cos(s)[:, None] * e1 + np.sin(s)[:, None] * e2)).astype(np.float32)

    inside = np.zeros(changed.shape, np.uint8)
    for c, chute in enumerate(film.vehicle.chutes):
        outer, inner = outline(c, chute.inflated_diameter_m / 2 + 0.04), outline(c, chute.inflated_diameter_m / 2 - 0.14 - 0.04)
        band = np.zeros(changed.shape, np.uint8)
        cv2.fillPoly(band, [np.round(outer).astype(np.int32)], 1)
        cv2.fillPoly(band, [np.round(inner).astype(np.int32)], 0)
        inside |= band
    assert changed.sum() > 100  # the last ribbon gap, filled
    assert not (changed & (inside == 0)).any()  # and nothing outside the skirt band's ring


@pytest.mark.parametrize(
    ("option", "message"),
    [
        (["--riser-stretch", "0.4"], "--riser-stretch '0.4': expected 2 comma-separated numbers"),
        (["--riser-stretch", "0.4,0"], "--riser-stretch 0.4,0: the amplitude must be >= 0 and the frequency > 0 Hz"),
        (["--canopy-lean", "-3,0.4"], "--canopy-lean -3,0.4: the amplitude must be >= 0"),
        (["--canopy-lean", "85,0.4"], "--canopy-lean 85,0.4: a canopy leaning 80 deg or more from its riser is edge-on"),
    ],
)
def test_bad_canopy_motions_get_one_line_and_write_nothing(tmp_path, option, message):
    result = CliRunner().invoke(cli, ["synth", str(tmp_path / "f.mov"), "--frames", "2", *option])
    assert result.exit_code != 0 and message in result.output, result.output
    assert not any(tmp_path.iterdir())


def _edge_at(profile: np.ndarray, first: int) -> float:
    """Where a dark-to-bright profile crosses halfway, px (from ``first``)."""
    low, high = profile[:5].mean(), profile[-5:].mean()
    k = int(np.argmax(profile > (low + high) / 2))
    return first + k - 1 + ((low + high) / 2 - profile[k - 1]) / (profile[k] - profile[k - 1])


def test_the_gate_edge_on_request_is_dark_beyond_it_and_weaves_with_the_image(camera, vehicle, tmp_path):
    film = synth.plan_film(synth.SynthSpec(preset="pa1", frames=40, seed=3), camera, vehicle)
    assert film.look.gate_edge_px == 0  # off unless asked for: a film renders as before
    plain = replace(film, look=replace(film.look, grain_sigma=0.0))
    gated = replace(film, look=replace(film.look, grain_sigma=0.0, gate_edge_px=24.0))
    shown, before = list(synth.render_frames(gated)), next(synth.render_frames(plain))
    grey = shown[0].astype(float).mean(axis=2)
    assert grey[5, 500] < 10 and grey[540, 5] < 10  # beyond the edge: never exposed
    assert np.array_equal(shown[0][200:880, 200:1700], before[200:880, 200:1700])  # well inside: the image as it was
    # the edge's place, left and top, frame by frame: the weave of the truth, to a few hundredths of a pixel
    left = np.array([_edge_at(im.astype(float).mean(axis=2)[400:700, 10:45].mean(axis=0), 10) for im in shown])
    top = np.array([_edge_at(im.astype(float).mean(axis=2)[10:45, 800:1100].mean(axis=1), 10) for im in shown])
    weave = gated.truth[["weave_dx_px", "weave_dy_px"]].to_numpy()
    assert weave.std(axis=0).min() > 0.1
    assert np.std(left - weave[:, 0]) < 0.04 and np.std(top - weave[:, 1]) < 0.04
    bad = CliRunner().invoke(cli, ["synth", str(tmp_path / "g.mov"), "--frames", "2", "--gate-edge", "500"])
    assert bad.exit_code == 1 and "--gate-edge 500: the gate's edge lies 0-200 px inside the frame" in bad.output
    assert not (tmp_path / "g.mov").exists()

"""Tracking, measured against the synthetic films' truth (never against the tracker itself)."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from conftest import PA1_SYNC
from drogue import synth
from drogue.angles import AngleSeries
from drogue.cli import cli
from drogue.errors import DrogueError
from drogue.runfile import read_angle_series, read_run
from drogue.tracking.pipeline import TrackOptions, track_film
from drogue.tracking.status import Status
from drogue.tracking.vent.correlate import TrackerSettings


def _render(folder: Path, name: str, spec: synth.SynthSpec, camera, vehicle, series=None, look=None) -> tuple[Path, pd.DataFrame]:
    film = synth.plan_film(spec, camera, vehicle, series, look=look)
    path = folder / f"{name}.mov"
    synth.write_film(film, path)
    return path, film.truth


def _errors(track, truth: pd.DataFrame, c: int, name: str) -> np.ndarray:
    du = track.u_px[c] - truth[f"{name}_u_px"] - truth.weave_dx_px
    dv = track.v_px[c] - truth[f"{name}_v_px"] - truth.weave_dy_px
    return np.hypot(du, dv).to_numpy()


def test_pa1_film_is_tracked_on_every_frame_close_to_the_truth(tmp_path, pa1_film, camera, vehicle):
    path, truth = pa1_film
    start = truth.film_time_s.iloc[0]
    threads = cv2.getNumThreads()
    track, angles = track_film(path, tmp_path / "run.mcap", camera, vehicle, PA1_SYNC, TrackOptions(film_start_s=start))
    assert cv2.getNumThreads() == threads  # tracking runs OpenCV single-threaded, and gives the setting back
    for c, chute in enumerate(vehicle.chutes):
        assert track.measured[c].all()
        error = _errors(track, truth, c, chute.name)
        # measured: RMS 0.118 / 0.074 px, worst 0.29 / 0.17 px, pitch 0.008 / 0.007 deg RMS (BENCHMARKS.md has the long films)
        assert np.sqrt(np.mean(error**2)) < 0.15 and error.max() < 0.45
        pitch_error = angles.pitch_deg[c] - truth[f"{chute.name}_pitch_deg"]
        assert np.sqrt(np.mean(pitch_error**2)) < 0.012
        # the attach-point correction the paper left out (limitation 3): tenths of a degree to degrees here,
        # ten to a hundred times the angle accuracy
        assert 0.1 < np.nanmean(angles.attach_correction_deg[c]) < 3.0
        fb = track.fb_error_px[c]  # the backward pass steps every few frames (TrackOptions.backward_stride)
        assert np.isfinite(fb).sum() >= fb.size // TrackOptions().backward_stride - 1 and np.nanmax(fb) < 0.15  # measured 0.10
    np.testing.assert_allclose(angles.bet_s, truth.bet_s, atol=1e-9)  # the synthetic film's truth uses the same sync
    effective = angles.effective_pitch_deg - truth.pitch_deg
    assert np.sqrt(np.mean(effective**2)) < 0.015
    # the uncertainty is honest: the errors are spread as a 2-D Gaussian of that sigma per axis would be
    # (86 % within 2 sigma, median error 1.18 sigma; the Cramer-Rao bound alone gave 52-67 % and ~1.8)
    assert np.isfinite(track.sigma_px).all()  # every sample has one, the first frame's too (its start's fit)
    ratio = np.concatenate([_errors(track, truth, c, chute.name) / track.sigma_px[c] for c, chute in enumerate(vehicle.chutes)])
    assert np.mean(ratio < 2) > 0.8 and 0.5 < np.median(ratio) < 1.6


def test_run_file_holds_tracks_angles_images_and_metadata(tmp_path, pa1_film, camera, vehicle):
    path, truth = pa1_film
    out = tmp_path / "run.mcap"
    track_film(path, out, camera, vehicle, PA1_SYNC, TrackOptions(film_start_s=truth.film_time_s.iloc[0], image_every=10))
    run = read_run(out)
    assert run.status == "complete"
    counts = {t: i.message_count for t, i in run.topics.items()}
    assert counts == {
        "/camera/calibration": 1,
        "/camera/image": 8,
        "/camera/annotations": 8,
        "/drogue/angles": 80,
        "/track/chute1": 80,
        "/track/chute2": 80,
        "/track/forward_backward": 80,
        "/track/weave": 80,  # the capsule's structure in view: the weave registered against it
    }
    assert json.loads(run.metadata["tracking"]["weave"])["registered"]
    angles = run.frame("/drogue/angles")
    assert {"pitch_deg", "yaw_deg", "chute1_pitch_deg", "chute2_sigma_yaw_deg", "chute1_status"} <= set(angles.columns)
    chute1 = run.frame("/track/chute1")
    np.testing.assert_allclose(chute1.bet_s, truth.bet_s, atol=1e-6)
    annotation = run.messages("/camera/annotations")[0]
    assert len(annotation["circles"]) == 2 and "tracked" in annotation["texts"][0]["text"]
    # the stored frame is half the film's size (the default --image-scale) and the circles are drawn on it
    from drogue.runfile import decode_compressed_image

    image = decode_compressed_image(run.messages("/camera/image")[0])
    assert image.shape[:2] == (camera.height_px // 2, camera.width_px // 2)
    circle = annotation["circles"][0]["position"]
    assert abs(circle["x"] - (chute1.u_px.iloc[0] + 0.5) / 2) < 1e-6 and abs(circle["y"] - (chute1.v_px.iloc[0] + 0.5) / 2) < 1e-6
    tracking = json.loads(run.metadata["tracking"]["chutes"])
    assert tracking["chute1"]["tracked"] == 80 and tracking["chute1"]["lost"] == 0
    # the tracks are written as they come, the forward-backward drift once the backward passes end
    from drogue.runfile import vent_track

    assert chute1.fb_error_px.isna().all()
    drift = vent_track(run, "chute1").fb_error_px
    assert np.isfinite(drift).sum() >= 10 and np.nanmax(drift) == pytest.approx(tracking["chute1"]["fb_max_px"], abs=1e-12)
    assert json.loads(run.metadata["sync"]["checks"]) == []
    assert {"calibration.yaml", "vehicle.yaml"} <= set(run.attachments)


def test_a_vent_leaving_the_frame_is_flagged_lost_and_reacquired(tmp_path, camera, vehicle):
    # chute 2 swings out through the right-hand edge and back; chute 1 stays in view
    bet = 46826.2 + np.arange(0, 0.8, 0.005)
    t = (bet - bet[0]) / 0.75
    excursion = 34 + 24 * np.sin(np.pi * np.clip(t, 0, 1))
    series = AngleSeries(
        bet_s=bet,
        pitch_deg=np.stack([20 + 0 * t, excursion]),
        yaw_deg=np.stack([12 + 0 * t, -8 + 0 * t]),
        chute_names=("chute1", "chute2"),
        source="swing",
    )
    clock = synth.FilmClock(film_start_s=bet[0] - synth.PA1_BET_MINUS_FILM_S + 0.01)
    spec = synth.SynthSpec(preset="pa1", frames=140, clock=clock, allow_out_of_frame=True)
    path, truth = _render(tmp_path, "swing", spec, camera, vehicle, series)
    out_of_view = ~truth.chute2_vent_in_frame.to_numpy()
    assert 10 < out_of_view.sum() < 100
    track, angles = track_film(path, tmp_path / "swing.mcap", camera, vehicle, PA1_SYNC, TrackOptions(film_start_s=truth.film_time_s.iloc[0]))
    measured = track.measured[1]
    assert not measured[out_of_view].any()  # never reported as measured while out of view
    assert np.isnan(angles.pitch_deg[1][out_of_view]).all()
    assert (track.status[1] == Status.LOST).any() and (track.status[1] == Status.REACQUIRED).any()
    last_out = np.nonzero(out_of_view)[0][-1]
    assert (track.status[1][last_out:] == Status.REACQUIRED).any()  # found again when it came back
    whole = truth.chute2_canopy_in_frame.to_numpy() == 1
    assert track.measured[1][whole].mean() > 0.95  # measured whenever its whole canopy is in view
    error = _errors(track, truth, 1, "chute2")[measured]
    assert error.max() < 2.0  # re-acquired on its own vent
    assert track.measured[0].all()


def test_a_vent_long_lost_comes_back_on_monochrome_film(tmp_path, camera, vehicle):
    # the swing above on a film with no colour at all: grey and white gores, no dark vent band
    bet = 46826.2 + np.arange(0, 0.8, 0.005)
    t = (bet - bet[0]) / 0.75
    series = AngleSeries(
        bet_s=bet,
        pitch_deg=np.stack([20 + 0 * t, 34 + 24 * np.sin(np.pi * np.clip(t, 0, 1))]),
        yaw_deg=np.stack([12 + 0 * t, -8 + 0 * t]),
        chute_names=("chute1", "chute2"),
        source="swing",
    )
    clock = synth.FilmClock(film_start_s=bet[0] - synth.PA1_BET_MINUS_FILM_S + 0.01)
    look = replace(synth.film_look("pa1", "grey-white", 3), canopy_scale=1.0)
    assert not look.colour
    spec = synth.SynthSpec(preset="pa1", frames=140, clock=clock, allow_out_of_frame=True)
    path, truth = _render(tmp_path, "grey", spec, camera, vehicle, series, look=look)
    out_of_view = ~truth.chute2_vent_in_frame.to_numpy()
    back = np.nonzero(out_of_view)[0][-1]
    assert out_of_view.sum() > 30  # lost for longer than its keyframe could bring it back
    track, _ = track_film(path, tmp_path / "grey.mcap", camera, vehicle, PA1_SYNC, TrackOptions(film_start_s=truth.film_time_s.iloc[0]))
    measured = track.measured[1]
    assert not measured[out_of_view].any()
    assert (track.status[1][back:] == Status.REACQUIRED).any()
    whole = truth.chute2_canopy_in_frame.to_numpy() == 1
    assert measured[whole].mean() > 0.95

    assert _errors(track, truth, 1, "chute2")[measured].max() < 2.0
    assert track.measured[0].all()


def test_a_drogue_out_of_view_at_the_start_is_taken_up_when_both_are_in_view(tmp_path, camera, vehicle):
    # chute 2 starts beyond the frame's right-hand edge and swings in
    bet = 46826.2 + np.arange(0, 0.8, 0.005)
    t = np.clip((bet - bet[0]) / 0.6, 0, 1)
    series = AngleSeries(
        bet_s=bet,
        pitch_deg=np.stack([20 + 0 * t, 34 + 24 * np.cos(np.pi / 2 * t)]),
        yaw_deg=np.stack([12 + 0 * t, -8 + 0 * t]),
        chute_names=("chute1", "chute2"),
        source="swing in",
    )
    clock = synth.FilmClock(film_start_s=bet[0] - synth.PA1_BET_MINUS_FILM_S + 0.01)
    spec = synth.SynthSpec(preset="pa1", frames=150, clock=clock, allow_out_of_frame=True)
    path, truth = _render(tmp_path, "swing_in", spec, camera, vehicle, series)
    whole = truth.chute2_canopy_in_frame.to_numpy() == 1
    assert not whole[0] and whole[-1]
    track, _ = track_film(path, tmp_path / "swing_in.mcap", camera, vehicle, PA1_SYNC, TrackOptions(film_start_s=truth.film_time_s.iloc[0]))
    start = int(np.argmax(track.measured.all(axis=0)))
    vent_in = int(np.argmax(truth.chute2_vent_in_frame.to_numpy()))
    assert vent_in <= start <= int(np.argmax(whole)) + 10  # found by the first 20th of a second with both wholly in view
    assert (track.status[:, :start] == Status.LOST).all()  # nothing before: no vent reported, none extrapolated
    assert track.measured[:, start:].mean() > 0.97
    for c, name in enumerate(("chute1", "chute2")):
        assert _errors(track, truth, c, name)[start:][track.measured[c, start:]].max() < 0.5


def test_a_vent_coming_back_elsewhere_is_searched_for_where_the_swing_took_it(tmp_path, camera, vehicle):
    # chute 2 swings out through the right-hand edge and back while the capsule's swing moves both
    # drogues down the image: it comes back ~120 px from where it left, beyond the lost-vent search
    bet = 46826.2 + np.arange(0, 0.8, 0.005)
    t = (bet - bet[0]) / 0.75
    swing = -25.0 * (bet - bet[0])  # deg of yaw, common to both chutes
    series = AngleSeries(
        bet_s=bet,
        pitch_deg=np.stack([20 + 0 * t, 34 + 24 * np.sin(np.pi * np.clip(t, 0, 1))]),
        yaw_deg=np.stack([12 + swing, -8 + swing]),
        chute_names=("chute1", "chute2"),
        source="swing",
    )
    clock = synth.FilmClock(film_start_s=bet[0] - synth.PA1_BET_MINUS_FILM_S + 0.01)
    spec = synth.SynthSpec(preset="pa1", frames=150, clock=clock, allow_out_of_frame=True)
    path, truth = _render(tmp_path, "swing", spec, camera, vehicle, series)
    out_of_view = ~truth.chute2_vent_in_frame.to_numpy()
    left, back = np.nonzero(out_of_view)[0][[0, -1]]
    moved = np.hypot(truth.chute2_u_px[back + 1] - truth.chute2_u_px[left - 1], truth.chute2_v_px[back + 1] - truth.chute2_v_px[left - 1])
    assert moved > TrackerSettings().reacquire_radius_px + 20  # comes back out of reach of a search where it left
    track, _ = track_film(path, tmp_path / "swing.mcap", camera, vehicle, PA1_SYNC, TrackOptions(film_start_s=truth.film_time_s.iloc[0]))
    measured = track.measured[1]
    assert not measured[out_of_view].any()
    assert measured[back + 1 : back + 11].any() and measured[back + 11 :].mean() > 0.9  # found again within 10 frames of its return
    assert _errors(track, truth, 1, "chute2")[measured].max() < 2.0  # on its own vent
    assert track.measured[0].all()


def test_only_a_nearer_canopy_that_is_tracked_covers_a_vent():
    from drogue.tracking.vent.geometry import VentGeometry, covering_matrix

    near, far = (VentGeometry(shape=(1.0, 0.0), confluence_px=(0.0, 0.0), range_m=r, canopy_radius_px=60.0) for r in (31.0, 32.0))
    positions = [(500.0, 500.0), (530.0, 520.0)]
    assert covering_matrix([False, False], positions, [near, far]) == [[False, True], [False, False]]
    assert covering_matrix([True, False], positions, [near, far]) == [[False, False], [False, False]]  # lost: where is it?
    assert covering_matrix([False, False], [(500.0, 500.0), (600.0, 520.0)], [near, far]) == [[False, False], [False, False]]


def test_crossing_canopies_keep_their_identities(tmp_path, camera, vehicle):
    # chute 2's vent passes 17 px behind chute 1's (canopy radius ~62 px): hidden behind chute 1's canopy
    # for 27 frames, then found again as itself, though its riser crosses dark gores that look like chute 1's
    bet = 46826.2 + np.arange(0, 0.6, 0.005)
    s = (bet - bet[0]) / 0.55
    series = AngleSeries(
        bet_s=bet,
        pitch_deg=np.stack([18 + 14 * s, 32 - 14 * s]),
        yaw_deg=np.full((2, s.size), -3.0),
        chute_names=("chute1", "chute2"),
        source="crossing",
    )
    clock = synth.FilmClock(film_start_s=bet[0] - synth.PA1_BET_MINUS_FILM_S + 0.01)
    path, truth = _render(tmp_path, "cross", synth.SynthSpec(preset="pa1", frames=100, clock=clock, allow_out_of_frame=True), camera, vehicle, series)
    hidden = truth.chute2_occluded.to_numpy()
    assert hidden.sum() > 20 and not truth.chute1_occluded.any()
    track, _ = track_film(path, tmp_path / "cross.mcap", camera, vehicle, PA1_SYNC, TrackOptions(film_start_s=truth.film_time_s.iloc[0]))
    # the nearer vent, held throughout (2.03 px at worst, while the other canopy behind it hides its vent's edge)
    assert track.measured[0].all() and _errors(track, truth, 0, "chute1").max() < 3.0
    assert not track.measured[1][hidden].any()  # never reported while hidden
    back = np.nonzero(hidden)[0][-1] + 1
    assert (track.status[1][back : back + 8] == Status.REACQUIRED).any() and track.measured[1][back + 8 :].all()
    error = _errors(track, truth, 1, "chute2")[track.measured[1]]
    assert error.max() < 0.8  # on its own vent before and after (the other is 60-200 px away)


def test_undistort_frames_mode_tracks_too(tmp_path, pa1_film, camera, vehicle):
    path, truth = pa1_film
    track, _ = track_film(
        path, tmp_path / "f.mcap", camera, vehicle, PA1_SYNC, TrackOptions(film_start_s=truth.film_time_s.iloc[0], undistort="frames", image_every=0)
    )
    for c, chute in enumerate(vehicle.chutes):
        assert track.measured[c].all()
        error = _errors(track, truth, c, chute.name)
        assert np.sqrt(np.mean(error**2)) < 0.16 and error.max() < 0.36  # reaches 0.105 / 0.072 px RMS, max 0.24


def test_init_by_hand_and_its_errors(tmp_path, pa1_film, camera, vehicle):
    path, truth = pa1_film
    init = [(truth.chute1_u_px[0] + 1.5, truth.chute1_v_px[0] - 1.0), (truth.chute2_u_px[0], truth.chute2_v_px[0] + 1.0)]
    track, _ = track_film(
        path,
        tmp_path / "i.mcap",
        camera,
        vehicle,
        PA1_SYNC,
        TrackOptions(init=init, film_start_s=truth.film_time_s.iloc[0], image_every=0, forward_backward=False),
    )
    for c, chute in enumerate(vehicle.chutes):  # each start snapped onto its vent (from 1.8 and 1.0 px off)
        error = _errors(track, truth, c, chute.name)
        assert error[0] < 0.08 and error.max() < 0.45 and np.sqrt(np.mean(error**2)) < 0.18  # reaches 0.03, 0.29, 0.12 px
    with pytest.raises(DrogueError, match="1 vents given, the vehicle has 2"):
        track_film(path, tmp_path / "j.mcap", camera, vehicle, PA1_SYNC, TrackOptions(init=init[:1]))
    with pytest.raises(DrogueError, match="outside the 1920x1080 frame"):
        track_film(path, tmp_path / "k.mcap", camera, vehicle, PA1_SYNC, TrackOptions(init=[(5000.0, 1.0), init[1]]))


def test_bad_films_get_clear_errors(tmp_path, camera, vehicle):
    small = tmp_path / "small.mov"
    writer = cv2.VideoWriter(str(small), cv2.VideoWriter_fourcc(*"mp4v"), 200, (640, 360))
    for _ in range(5):
        writer.write(np.full((360, 640, 3), 128, np.uint8))
    writer.release()
    with pytest.raises(DrogueError, match=r"small.mov: the film is 640x360 but calibration .* is 1920x1080"):
        track_film(small, tmp_path / "s.mcap", camera, vehicle, PA1_SYNC)
    text = tmp_path / "notes.mov"
    text.write_text("not a film")
    with pytest.raises(DrogueError, match="notes.mov: not a readable video"):
        track_film(text, tmp_path / "t.mcap", camera, vehicle, PA1_SYNC)
    with pytest.raises(DrogueError, match="video file not found"):
        track_film(tmp_path / "absent.mov", tmp_path / "a.mcap", camera, vehicle, PA1_SYNC)
    assert not (tmp_path / "s.mcap").exists() and not (tmp_path / "t.mcap").exists()


def test_interruption_keeps_a_valid_partial_run_file(tmp_path, pa1_film, camera, vehicle, monkeypatch):
    path, truth = pa1_film
    from conftest import interrupted_at
    from drogue.tracking.frames import video

    monkeypatch.setattr(video.FilmReader, "__iter__", interrupted_at(30))
    with pytest.raises(KeyboardInterrupt):
        track_film(path, tmp_path / "cut.mcap", camera, vehicle, PA1_SYNC, TrackOptions(film_start_s=truth.film_time_s.iloc[0]))
    run = read_run(tmp_path / "cut.mcap")
    assert run.status == "partial" and "interrupted" in run.metadata["run_status"]["reason"]
    assert run.topics["/track/chute1"].message_count == 30


def test_an_interrupted_retrack_keeps_the_earlier_complete_run_file(tmp_path, pa1_film, camera, vehicle, monkeypatch):
    """Ctrl-C during a re-track: the complete file stays byte for byte, the new partial is kept beside it and named."""
    path, truth = pa1_film
    from conftest import interrupted_at
    from drogue.errors import RunInterrupted
    from drogue.tracking.frames import video

    target = tmp_path / "run.mcap"
    target.write_bytes(b"an earlier complete run file")
    monkeypatch.setattr(video.FilmReader, "__iter__", interrupted_at(30))
    with pytest.raises(RunInterrupted, match=r"interrupted by the user at frame 30 \(partial run file kept: .*run\.partial\.mcap\)"):
        track_film(path, target, camera, vehicle, PA1_SYNC, TrackOptions(film_start_s=truth.film_time_s.iloc[0]))
    assert target.read_bytes() == b"an earlier complete run file"
    kept = read_run(tmp_path / "run.partial.mcap")
    assert kept.status == "partial" and kept.topics["/track/chute1"].message_count == 30
    assert not list(tmp_path.glob(".*.partial"))  # nothing hidden left over


def test_a_bad_init_touches_no_output(tmp_path, pa1_film, camera, vehicle):
    """--init outside the frame is refused before the run file is opened: the earlier one stays, no partial appears."""
    path, truth = pa1_film
    target = tmp_path / "run.mcap"
    target.write_bytes(b"earlier")
    with pytest.raises(DrogueError, match=r"--init 99999,5: outside the 1920x1080 frame \(chute1\)"):
        track_film(path, target, camera, vehicle, PA1_SYNC, TrackOptions(init=[(99999, 5), (100, 100)]))
    with pytest.raises(DrogueError, match="--init: 1 vents given, the vehicle has 2 chutes"):
        track_film(path, target, camera, vehicle, PA1_SYNC, TrackOptions(init=[(100, 100)]))
    assert target.read_bytes() == b"earlier" and sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_decode_fault_keeps_what_was_tracked(tmp_path, pa1_film, camera, vehicle, monkeypatch):
    path, truth = pa1_film
    from drogue.tracking.frames import video

    original = video.FilmReader._decode

    def failing(self):
        self.info = replace(self.info, frame_count=self.info.frame_count + 25)  # the container promised more
        original(self)

    monkeypatch.setattr(video.FilmReader, "_decode", failing)
    with pytest.raises(DrogueError, match="decoding failed at frame 80 of the 105.*partial run file kept: .*trunc.mcap"):
        track_film(path, tmp_path / "trunc.mcap", camera, vehicle, PA1_SYNC, TrackOptions(film_start_s=truth.film_time_s.iloc[0]))
    run = read_run(tmp_path / "trunc.mcap")
    assert run.status == "partial" and run.topics["/drogue/angles"].message_count == 80


def test_duplicated_and_dropped_frames_are_reported(tmp_path, camera, vehicle):
    spec = synth.SynthSpec(preset="pa1", frames=60, seed=2, perturbations=synth.Perturbations(duplicated_exposures=(20,), dropped_exposures=(40,)))
    path, truth = _render(tmp_path, "faults", spec, camera, vehicle)
    result = CliRunner().invoke(
        cli, ["track", str(path), "--out", str(tmp_path / "out"), "--json", "--image-every", "0", "--film-start", str(truth.film_time_s.iloc[0])]
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)[0]
    assert summary["duplicated_frames"] == np.nonzero(truth.duplicate.to_numpy())[0].tolist() == [21]
    assert summary["dropped_before_frames"] == np.nonzero(truth.dropped_before.to_numpy())[0].tolist() == [41]


def test_batch_one_bad_film_fails_alone(tmp_path, pa1_film):
    path, truth = pa1_film
    bad = tmp_path / "bad.mov"
    bad.write_text("nope")
    result = CliRunner().invoke(
        cli,
        [
            "track",
            str(path),
            str(bad),
            "--out",
            str(tmp_path / "out"),
            "--json",
            "--jobs",
            "2",
            "--image-every",
            "0",
            "--film-start",
            str(truth.film_time_s.iloc[0]),
        ],
    )
    assert result.exit_code == 1
    summaries = {Path(s["film"]).name: s for s in json.loads(result.output.split("\nError:")[0])}
    assert summaries["pa1.mov"]["error"] == "" and (tmp_path / "out" / "pa1.mcap").exists()
    assert "not a readable video" in summaries["bad.mov"]["error"]


def test_a_single_film_shows_its_progress_while_it_is_tracked(tmp_path, pa1_film, monkeypatch):
    from drogue.campaign.progress import CampaignBar

    path, truth = pa1_film
    shown = []
    original = CampaignBar.report
    monkeypatch.setattr(CampaignBar, "report", lambda self, report: (shown.append(report), original(self, report)))
    result = CliRunner().invoke(
        cli, ["track", str(path), "--out", str(tmp_path / "out"), "--image-every", "0", "--film-start", str(truth.film_time_s.iloc[0])]
    )
    assert result.exit_code == 0, result.output
    done = [report[1] for report in shown]
    assert len(done) >= 8 and done == sorted(done) and done[-1] == len(truth)  # every 10 frames, as they are tracked
    assert all(report[3] > 0 for report in shown)  # with the film's frames/s


def test_a_film_at_another_resolution_needs_the_calibration_scaled(tmp_path, camera, vehicle):
    from drogue.calibration import camera_file_dict, read_camera_file, write_yaml_atomic
    from drogue.camera import scaled_to

    half = scaled_to(camera, 960, 540)
    calib = write_yaml_atomic(tmp_path / "half.yaml", camera_file_dict(half, lens_focal_length_mm=5.9))
    path, truth = _render(tmp_path, "half", synth.SynthSpec(preset="pa1", frames=40), read_camera_file(calib).camera, vehicle)
    with pytest.raises(DrogueError, match="960x540 but calibration .* is 1920x1080.*--scale-calibration"):
        track_film(path, tmp_path / "h.mcap", camera, vehicle, PA1_SYNC)
    track, angles = track_film(
        path,
        tmp_path / "h.mcap",
        camera,
        vehicle,
        PA1_SYNC,
        TrackOptions(film_start_s=truth.film_time_s.iloc[0], scale_calibration=True, image_every=0),
    )
    for c, chute in enumerate(vehicle.chutes):
        assert track.measured[c].all()
        error = _errors(track, truth, c, chute.name)
        assert np.sqrt(np.mean(error**2)) < 0.19 and error.max() < 0.4  # reaches 0.125 / 0.113 px RMS, max 0.26
        pitch_error = angles.pitch_deg[c] - truth[f"{chute.name}_pitch_deg"]
        assert np.sqrt(np.mean(pitch_error**2)) < 0.023  # reaches 0.0095 / 0.0152 deg


def test_backward_pass_exposes_a_forward_track_that_went_astray(pa1_film, camera, vehicle):
    """The forward-backward check against a forward track shifted by 2 px on frames 30-49."""
    from drogue.tracking.finding.detect import expected_sizes_px
    from drogue.tracking.following.backward import CropStore, backward_pass
    from drogue.tracking.frames.video import FilmReader
    from drogue.tracking.vent.geometry import vent_geometry

    path, truth = pa1_film
    C, F = len(vehicle.chutes), len(truth)
    u = np.array([truth[f"{c.name}_u_px"] + truth.weave_dx_px for c in vehicle.chutes])
    v = np.array([truth[f"{c.name}_v_px"] + truth.weave_dy_px for c in vehicle.chutes])
    u[:, 30:50] += 2.0
    store = CropStore(42, camera.size)
    for frame in FilmReader(path):
        store.add(frame.image, [(u[c, frame.index], v[c, frame.index]) for c in range(C)])
    settings = TrackOptions().settings
    settings = replace(settings, vent_diameter_px=expected_sizes_px(camera, vehicle)[1])
    geometries = [vent_geometry(camera, vehicle, c) for c in range(C)]
    stride = TrackOptions().backward_stride
    error = backward_pass(u, v, np.ones((C, F), bool), store.crops, camera.size, settings, geometries, stride=stride)
    for c in range(C):
        astray, fine = error[c, 30:50], np.r_[error[c, :28], error[c, 52:]]
        measured = astray[np.isfinite(astray)]
        assert measured.size == 20 // stride and np.all((measured > 1.5) & (measured < 2.5))
        assert np.isfinite(error[c]).sum() >= F // stride  # kept lock all the way back
        assert np.nanmax(fine) < 0.3


def test_a_vent_in_front_of_the_other_canopy_is_matched_without_its_hole():
    """Seen through the vent hole, a canopy passing behind darkens it: with ``covers_other`` the hole is left out of the match."""
    from drogue.tracking.vent.correlate import TrackerSettings, VentTracker

    diameter = 10.0
    rng = np.random.default_rng(3)
    fabric = np.clip(rng.normal(120, 25, (200, 200)), 0, 255)  # textured fabric around the vent
    rho = np.hypot(*(np.mgrid[0:41, 0:41] - 20.0))
    hole, band = rho < diameter / 2, (rho >= diameter / 2) & (rho < 0.825 * diameter)

    def frame(u: int, v: int, hole_level: float) -> np.ndarray:
        image = fabric.copy()
        patch = image[80:121, 80:121]
        patch[band] = 30.0  # the dark vent band
        patch[hole] = hole_level
        # the canopy (vent and fabric) moved to (u, v)
        return np.roll(np.clip(image, 0, 255).astype(np.uint8), (v - 100, u - 100), axis=(0, 1))

    settings = TrackerSettings(vent_diameter_px=diameter)
    outcomes = {}
    for covers in (False, True):
        tracker = VentTracker("chute1", settings)
        tracker.start(frame(100, 100, 250.0), 0, 100.0, 100.0)
        tracker.step(frame(101, 100, 250.0), 1, covers_other=covers)
        sample = tracker.step(frame(102, 100, 40.0), 2, covers_other=covers)  # another canopy now behind the hole
        outcomes[covers] = sample
    assert outcomes[True].status == Status.TRACKED and abs(outcomes[True].u_px - 102) < 0.3 and abs(outcomes[True].v_px - 100) < 0.3
    assert outcomes[True].score > 0.9
    assert outcomes[False].score < outcomes[True].score - 0.2 or outcomes[False].status != Status.TRACKED


def test_lost_vents_are_found_again_as_centres_of_symmetry_each_as_its_own_chute(camera, vehicle):
    # both trackers lost far from the vents (as after a long occlusion) on harsh frames, whose grain
    # buries the vent hole: their canopies' centres of symmetry find both again, and each riser tells its own chute
    from drogue.tracking.finding.detect import expected_sizes_px
    from drogue.tracking.finding.reacquire import Reacquisition
    from drogue.tracking.vent.correlate import VentTracker
    from drogue.tracking.vent.geometry import vent_geometry

    film = synth.plan_film(synth.SynthSpec(preset="harsh", frames=24, seed=7), camera, vehicle)
    renderer = synth.SceneRenderer(film.camera_true, vehicle, film.look, 7)
    _, vent_px = expected_sizes_px(camera, vehicle)
    settings = replace(TrackerSettings(), vent_diameter_px=vent_px)
    trackers = [VentTracker(c.name, settings, geometry=vent_geometry(camera, vehicle, i)) for i, c in enumerate(vehicle.chutes)]
    blank = np.full((camera.height_px, camera.width_px, 3), 128, np.uint8)
    # both lost between the two vents, each as near the other chute's vent as its own (~170 px)
    for tracker, (u, v) in zip(trackers, [(1000.0, 480.0), (980.0, 450.0)]):
        tracker.start(blank, 0, u, v)
        for f in range(1, 7):
            tracker.step(blank, f)
        assert tracker.lost
    reacquisition = Reacquisition(camera, vehicle, trackers, vent_px)
    taken: dict[int, tuple[int, float, float]] = {}
    for f in range(7, 24):
        image = renderer.render(film.plan, f)
        samples = [t.step(image, f) for t in trackers]
        for c, s in enumerate(reacquisition.search(image, f, samples)):
            if s.status == Status.REACQUIRED and c not in taken:
                taken[c] = (f, s.u_px, s.v_px)
    assert sorted(taken) == [0, 1]
    for c, (f, u, v) in taken.items():
        name = vehicle.chutes[c].name
        truth = film.truth.loc[f]
        assert np.hypot(u - truth[f"{name}_u_px"] - truth.weave_dx_px, v - truth[f"{name}_v_px"] - truth.weave_dy_px) < 4.0
        assert f >= 7 + Reacquisition.confirm_frames - 1  # confirmed on consecutive frames first


# --- the camera's frame rate, whatever the container plays at ------------------------------------------


def _decoded(source, frames: int | None = None) -> list:
    """The film's frames as OpenCV decodes them (the first ``frames``)."""
    reader = cv2.VideoCapture(str(source))
    images = []
    while frames is None or len(images) < frames:
        ok, image = reader.read()
        if not ok:
            break
        images.append(image)
    return images


def _reencode(source, target, fps: float, pattern: str = "plain", frames: int | None = None) -> None:
    """The film in another container: at ``fps``, as it is (plain), or transferred with a 2:3 pulldown, by frame
    repeats (progressive) or by fields (top field first). ``source``: a film, or its frames already decoded."""
    images = (source if isinstance(source, list) else _decoded(source))[:frames]
    writer = cv2.VideoWriter(str(target), cv2.VideoWriter_fourcc(*"mp4v"), fps, images[0].shape[1::-1])

    def mix(top, bottom):
        out = top.copy()
        out[1::2] = bottom[1::2]
        return out

    if pattern == "plain":
        video = images
    else:
        video = []
        for g in range(0, len(images) - 3, 4):
            a, b, c, d = images[g : g + 4]
            video += [a, b, b, c, d] if pattern == "progressive" else [a, b, mix(b, c), mix(c, d), d]
    for image in video:
        writer.write(image)
    writer.release()


@pytest.fixture(scope="module")
def video_rate_films(tmp_path_factory):
    from conftest import SAMPLE

    folder = tmp_path_factory.mktemp("video_rates")
    images = _decoded(SAMPLE)  # decoded once for every transfer
    _reencode(images, folder / "s2997.mov", 30000 / 1001)
    _reencode(images, folder / "s25.mov", 25.0)
    _reencode(images, folder / "field.mov", 30000 / 1001, "field", frames=200)
    _reencode(images, folder / "progressive.mov", 30000 / 1001, "progressive", frames=200)
    _reencode(images, folder / "field_short.mov", 30000 / 1001, "field", frames=60)
    return folder


def test_a_film_at_a_video_rate_gives_the_same_bet_series_as_the_original(video_rate_films, sample_runs, camera, vehicle):
    from conftest import SAMPLE_FILM_START_S

    original = read_angle_series(sample_runs["run"])
    for name in ("s2997.mov", "s25.mov"):
        out = video_rate_films / f"{name}.mcap"
        options = TrackOptions(film_start_s=SAMPLE_FILM_START_S, image_every=0, forward_backward=False)
        track_film(video_rate_films / name, out, camera, vehicle, PA1_SYNC, options)
        series = read_angle_series(out)
        assert series.bet_s.size == 400  # the sample's first 400 frames, none taken for a repeat
        np.testing.assert_array_equal(np.round(series.bet_s, 6), np.round(original.bet_s[:400], 6))  # to the microsecond
        assert np.nanmax(np.abs(series.effective_pitch_deg - original.effective_pitch_deg[:400])) < 0.05  # the re-encoding's own noise
        rate = read_run(out).metadata
        container = float(rate["frame_rate"]["container_fps"])
        assert rate["frame_rate"]["fps"] == "200.0" and (container == pytest.approx(29.97, rel=1e-3) or container == 25.0)
        assert rate["frame_rate"]["source"].startswith("camera file ")


def test_track_says_which_rate_it_used_and_refuses_a_video_rate_it_cannot_place(video_rate_films, tmp_path):
    from drogue.calibration import default_camera_path

    film = video_rate_films / "s2997.mov"
    result = CliRunner().invoke(
        cli, ["track", str(film), "--out", str(tmp_path / "a"), "--image-every", "0", "--no-forward-backward", "--film-start", "01:39:31.355"]
    )
    assert result.exit_code == 0, result.output
    assert "note: s2997.mov: container 29.97 frames/s, camera 200: using the camera's" in result.output
    info = CliRunner().invoke(cli, ["info", str(tmp_path / "a" / "s2997.mcap")])
    assert "frame rate: 200 frames/s, from the camera file " in info.output and "the container's 29.97" in info.output
    # two sync pairs, 200 frames and one BET second apart, against the container's rate: the rate that fits them
    plain = tmp_path / "no_rate.yaml"
    import yaml

    data = yaml.safe_load(default_camera_path().read_text())
    del data["timing"]  # a camera file that does not say how fast the camera ran
    plain.write_text(yaml.safe_dump(data))
    result = CliRunner().invoke(cli, ["track", str(film), "--calib", str(plain), "--out", str(tmp_path / "b")])
    assert result.exit_code == 1 and "the container plays at 29.97 frames/s, a video rate, and the camera file does not say" in result.output
    result = CliRunner().invoke(
        cli,
        [
            "track",
            str(film),
            "--calib",
            str(plain),
            "--fps",
            "29.97",
            "--out",
            str(tmp_path / "c"),
            "--sync-pair",
            "frame:100=13:00:26.745",
            "--sync-pair",
            "frame:300=13:00:27.745",
        ],
    )
    assert result.exit_code == 1 and "the 2 pairs imply 200 frames/s, not the 29.97 in use (--fps)" in result.output
    assert "pass --fps 200" in result.output and not (tmp_path / "c").exists()


def test_a_pulldown_film_loses_no_film_frame_and_repeats_none(video_rate_films, sample_runs, camera, vehicle):
    from conftest import SAMPLE, SAMPLE_FILM_START_S

    truth = pd.read_csv(SAMPLE.with_suffix(".truth.csv")).iloc[:200].reset_index(drop=True)
    original = read_angle_series(sample_runs["run"])
    for name, deinterlace in (("progressive.mov", False), ("field.mov", True)):
        out = video_rate_films / f"{name}.mcap"
        options = TrackOptions(film_start_s=SAMPLE_FILM_START_S, image_every=0, deinterlace=deinterlace, forward_backward=False)
        track, _ = track_film(video_rate_films / name, out, camera, vehicle, PA1_SYNC, options)
        series = read_angle_series(out)
        np.testing.assert_array_equal(np.round(series.bet_s, 6), np.round(original.bet_s[:200], 6))  # every film frame, once
        for c, name_c in enumerate(track.chute_names):  # each film frame's own picture: the vents where the truth has them
            assert np.sqrt(np.mean(_errors(track, truth, c, name_c) ** 2)) < 0.25, (name, name_c)
        rate = read_run(out).metadata_json("frame_rate", "repeated_frames")
        assert rate == list(range(2, 250, 5))  # the repeated video frames, listed
    result = CliRunner().invoke(
        cli,
        ["track", str(video_rate_films / "field_short.mov"), "--out", str(video_rate_films / "left"), "--image-every", "0", "--no-forward-backward"],
    )
    assert result.exit_code == 0 and "warning: " in result.output and "30 of 75 frames are interlaced (combed: a field pulldown" in result.output
    assert "--deinterlace tracks each frame's top field" in result.output

"""Hand marks: the marks file read and checked, and the track corrected from them (``track --marks``)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from conftest import PA1_SYNC
from drogue.errors import DrogueError
from drogue.runfile import read_run, sha256_file
from drogue.runfile.reader import vent_track
from drogue.tracking.correction.correct import JOIN_FRAMES, joined_retracks
from drogue.tracking.correction.marks import MARK_SIGMA_PX, Mark, read_marks, write_marks
from drogue.tracking.correction.retrack import track_with_marks
from drogue.tracking.pipeline import TrackOptions
from drogue.tracking.results import VentRow
from drogue.tracking.status import Status

CHUTES = ("chute1", "chute2")


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "marks.csv"
    path.write_text(text)
    return path


def test_a_marks_file_is_read_with_chute_names_or_numbers_and_a_default_sigma(tmp_path):
    path = _write(tmp_path, "# by hand\nframe,chute,u_px,v_px,sigma_px\n12,chute2,100.5,200.25,\n3,1,10,20,0.3\n")
    marks = read_marks(path, CHUTES, frame_count=100, size=(1920, 1080))
    assert marks == [Mark(3, "chute1", 10.0, 20.0, 0.3), Mark(12, "chute2", 100.5, 200.25, MARK_SIGMA_PX)]
    write_marks(tmp_path / "again.csv", marks)
    assert read_marks(tmp_path / "again.csv", CHUTES) == marks


@pytest.mark.parametrize(
    "text, message",
    [
        ("frame,chute,u_px\n1,chute1,3\n", "column 'v_px' is missing"),
        ("frame,chute,u_px,v_px\n1,chute3,3,4\n", "row 2: unknown chute 'chute3'"),
        ("frame,chute,u_px,v_px\n1.5,chute1,3,4\n", "row 2: frame 1.5 is not a frame number"),
        ("frame,chute,u_px,v_px\n1,chute1,x,4\n", "row 2: u_px 'x' is not a number"),
        ("frame,chute,u_px,v_px\n1,chute1,3,\n", "row 2: v_px is empty"),
        ("frame,chute,u_px,v_px\n1,chute1,3,4\n1,1,5,6\n", "row 3: chute1 on frame 1 is marked twice (rows 2 and 3)"),
        ("frame,chute,u_px,v_px\n100,chute1,3,4\n", "row 2: frame 100 is past the film's last (99)"),
        ("frame,chute,u_px,v_px\n1,chute1,1920,4\n", "row 2: (1920.0, 4.0) is outside the 1920x1080 film"),
        ("frame,chute,u_px,v_px,sigma_px\n1,chute1,3,4,0\n", "row 2: sigma_px 0.0 must be positive"),
    ],
)
def test_a_bad_marks_file_gets_one_line_naming_the_row_and_field(tmp_path, text, message):
    path = _write(tmp_path, text)
    with pytest.raises(DrogueError, match=message.replace("(", r"\(").replace(")", r"\)")) as info:
        read_marks(path, CHUTES, frame_count=100, size=(1920, 1080))
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_two_retracks_that_agree_are_averaged_and_where_they_disagree_the_one_that_held_the_vent_wins():
    a = VentRow(10.0, 10.0, 0.2, 0.9, 5.0, int(Status.TRACKED))
    b = VentRow(10.2, 10.0, 0.2, 0.9, 5.0, int(Status.TRACKED))
    row, held, gap = joined_retracks((5, a, True), (30, b, False))
    assert row.u_px == pytest.approx(10.1) and held and gap == pytest.approx(0.2) and row.sigma_px == pytest.approx(0.2 / np.sqrt(2))
    far = VentRow(30.0, 10.0, 0.2, 0.9, 5.0, int(Status.TRACKED))
    assert joined_retracks((5, a, True), (30, far, True))[0] is a and joined_retracks((35, a, True), (30, far, True))[0] is far  # the nearer start
    assert joined_retracks((5, a, False), (30, far, True))[:2] == (far, True)  # the one that held the vent since its mark
    coasting = VentRow(31.0, 10.0, np.nan, np.nan, np.nan, int(Status.COASTED))
    assert joined_retracks((5, coasting, True), (30, far, False))[:2] == (far, False)  # the one that measures it
    assert joined_retracks(None, (30, far, True))[:2] == (far, True)


def test_the_tracks_own_vent_stays_where_a_retrack_only_coasts_beside_it_or_found_it_again_unasked():
    from drogue.tracking.correction.correct import COAST_AGREE_PX, TrackRows, kept_row
    from drogue.tracking.frames.video import DecodeReport
    from drogue.tracking.results import assemble

    measured = VentRow(100.0, 50.0, 0.3, 0.9, 6.0, int(Status.TRACKED))
    track = TrackRows(assemble(CHUTES, [[measured, VentRow.lost()]], 200.0, TrackOptions(), DecodeReport(), [0, 0], ""))
    beside = VentRow(100.0 + COAST_AGREE_PX - 0.1, 50.0, np.nan, np.nan, np.nan, int(Status.COASTED))
    assert kept_row(beside, True, True, track, 0, 0) == measured
    away = beside._replace(u_px=100.0 + COAST_AGREE_PX + 0.1)
    assert kept_row(away, True, True, track, 0, 0) is away  # too far: the re-track's own (it does not vouch for the track there)
    other = VentRow(7.0, 7.0, 0.3, 0.9, 6.0, int(Status.TRACKED))
    assert kept_row(other, True, False, track, 0, 0) is other and kept_row(beside, True, True, track, 1, 0) is beside  # held; nothing to keep
    # lost since its mark and found again: the track's stands (a gap of it too), unless the mark found the track on something else
    assert kept_row(other, False, False, track, 0, 0) == measured and kept_row(other, False, True, track, 0, 0) is other
    assert kept_row(other, False, False, track, 1, 0).status == Status.LOST


def test_a_retrack_counts_a_vent_as_lost_where_a_canopy_it_lost_may_stand_in_front(camera, vehicle):
    from drogue.tracking.correction.correct import LOST_CANOPY_PX_PER_FRAME, TrackRows, may_be_covered
    from drogue.tracking.following.trackers import FilmTracking
    from drogue.tracking.frames.video import DecodeReport
    from drogue.tracking.results import assemble

    tracking = FilmTracking(camera, vehicle, TrackOptions(forward_backward=False), 200.0)
    a, b = (900.0, 500.0), (1100.0, 500.0)
    ranges = [tracking.trackers[0].geometry(*p).range_m for p in (a, b)]
    near_spot = b if ranges[0] > ranges[1] else a  # chute 1's vent where chute 2's canopy is the nearer
    radius = tracking.trackers[1].geometry(*near_spot).canopy_radius_px
    vent = VentRow(near_spot[0] + radius - 5, near_spot[1], 0.3, 0.9, 6.0, int(Status.TRACKED))
    other = VentRow(*near_spot, 0.3, 0.9, 6.0, int(Status.TRACKED))
    frames = 61
    rows = [[vent, other if f == 0 else VentRow.lost()] for f in range(frames)]  # the track measured chute 2 on frame 0 only
    track = TrackRows(assemble(CHUTES, rows, 200.0, TrackOptions(), DecodeReport(), [0, 0], ""))
    tracking.rows = [[vent, VentRow.lost()]]  # the re-track has lost chute 2
    assert may_be_covered(track, tracking, 0, 0, vent)
    beyond = vent._replace(u_px=near_spot[0] + radius + 25)  # 25 px outside the canopy where the track last saw it
    assert not may_be_covered(track, tracking, 0, 0, beyond)
    assert may_be_covered(track, tracking, 0, int(25 / LOST_CANOPY_PX_PER_FRAME) + 1, beyond)  # where it may have got to since
    tracking.rows = [[vent, other]]  # measured by the re-track: the trackers' own covering test decides
    assert not may_be_covered(track, tracking, 0, 0, vent)
    # chute 2's canopy, lost, where it is the farther (low in the frame, chute 2 hangs farther): it covers nothing
    spot = (800.0, 900.0)
    vent = VentRow(spot[0] + 5, spot[1], 0.3, 0.9, 6.0, int(Status.TRACKED))
    assert tracking.trackers[1].geometry(*spot).range_m > tracking.trackers[0].geometry(vent.u_px, vent.v_px).range_m
    track = TrackRows(
        assemble(CHUTES, [[vent, VentRow(*spot, 0.3, 0.9, 6.0, int(Status.TRACKED))]], 200.0, TrackOptions(), DecodeReport(), [0, 0], "")
    )
    tracking.rows = [[vent, VentRow.lost()]]
    assert not may_be_covered(track, tracking, 0, 0, vent)


def _truth_px(truth: pd.DataFrame, chute: str, frame: int) -> tuple[float, float]:
    return float(truth[f"{chute}_u_px"][frame] + truth.weave_dx_px[frame]), float(truth[f"{chute}_v_px"][frame] + truth.weave_dy_px[frame])


def _error_px(run_path: Path, truth: pd.DataFrame, chute: str) -> np.ndarray:
    t = vent_track(read_run(run_path), chute)
    return np.hypot(
        t.u_px.astype(float) - truth[f"{chute}_u_px"] - truth.weave_dx_px, t.v_px.astype(float) - truth[f"{chute}_v_px"] - truth.weave_dy_px
    )


def test_one_mark_brings_a_wrong_start_back_and_a_second_retracks_only_next_to_it(wrong_start, tmp_path, camera, vehicle):
    film, truth, earlier, options = wrong_start
    out = tmp_path / "pa1.mcap"
    out.write_bytes(earlier.read_bytes())
    before = _error_px(out, truth, "chute1")
    assert np.median(before) > 30  # the tracker alone stays on the wrong thing
    chute2_before = vent_track(read_run(out), "chute2")
    provenance = {"input_sha256": json.dumps({str(film): sha256_file(film)})}
    marks = tmp_path / "marks.csv"
    write_marks(marks, [Mark(0, "chute1", *_truth_px(truth, "chute1", 0))])
    done = track_with_marks(film, out, marks, camera, vehicle, PA1_SYNC, options, 200.0, provenance)
    correction, note = done.correction, done.note
    assert "1 new mark" in note and "copied from the earlier run" in note  # the earlier run file was corrected in place
    after = _error_px(out, truth, "chute1")
    assert np.sqrt(np.mean(after**2)) < 0.18 and after.max() < 0.45  # 0.12 / 0.29 px reached
    (report,) = correction.reports
    assert report.far and report.distance_px == pytest.approx(40, abs=5) and report.changed_frames == (0, 79)
    assert correction.retracked.all()  # it found the track on something else: re-tracked to the film's end, nothing handed back
    run = read_run(out)
    t1 = vent_track(run, "chute1")
    assert int(t1.status[0]) == Status.MARKED and (t1.u_px[0], t1.v_px[0]) == pytest.approx(_truth_px(truth, "chute1", 0), abs=1e-3)
    pd.testing.assert_frame_equal(vent_track(run, "chute2").drop(columns="fb_error_px"), chute2_before.drop(columns="fb_error_px"))
    assert json.loads(run.metadata["provenance"]["marks"])[0]["frame"] == 0
    assert run.metadata_json("tracking", "corrected_by_hand") is True
    assert run.topics["/camera/image"].message_count == read_run(earlier).topics["/camera/image"].message_count
    assert run.topics["/camera/annotations"].message_count == run.topics["/camera/image"].message_count  # drawn again
    assert "chute1 marked" in [t["text"] for t in run.message_at("/camera/annotations", 0)["texts"]]  # frame 0's, the mark
    # the earlier run's gate weave kept, and taken out of the corrected angles as it was out of the earlier ones
    earlier_run = read_run(earlier)
    pd.testing.assert_frame_equal(run.frame("/track/weave"), earlier_run.frame("/track/weave"))
    weave = run.metadata_json("tracking", "weave")
    assert weave == earlier_run.metadata_json("tracking", "weave") and weave["registered"]
    chute2 = run.frame("/drogue/angles").chute2_pitch_deg.to_numpy()
    np.testing.assert_allclose(chute2, earlier_run.frame("/drogue/angles").chute2_pitch_deg.to_numpy(), atol=1e-9)  # chute 2 untouched

    # a second mark, where the tracker already agrees: re-tracked next to it only, the rest copied as it was
    first = vent_track(run, "chute1")
    write_marks(marks, [Mark(0, "chute1", *_truth_px(truth, "chute1", 0)), Mark(40, "chute1", *_truth_px(truth, "chute1", 40))])
    done = track_with_marks(film, out, marks, camera, vehicle, PA1_SYNC, options, 200.0, provenance)
    correction, note = done.correction, done.note
    retracked = np.nonzero(correction.retracked)[0]
    assert retracked.min() >= 40 - JOIN_FRAMES - 1 and retracked.max() <= 40 + JOIN_FRAMES + 1, retracked
    assert not correction.reports[0].far
    second = vent_track(read_run(out), "chute1")
    outside = [f for f in range(80) if f not in set(retracked)]
    pd.testing.assert_frame_equal(second.iloc[outside].drop(columns="fb_error_px"), first.iloc[outside].drop(columns="fb_error_px"))

    # the second mark moved by half a pixel (dragged on the verify page): re-tracked next to it only, not the whole film
    u, v = _truth_px(truth, "chute1", 40)
    write_marks(marks, [Mark(0, "chute1", *_truth_px(truth, "chute1", 0)), Mark(40, "chute1", u + 0.5, v)])
    done = track_with_marks(film, out, marks, camera, vehicle, PA1_SYNC, options, 200.0, provenance)
    correction, note = done.correction, done.note
    assert "1 new mark" in note and "copied from the earlier run" in note, note
    moved = np.nonzero(correction.retracked)[0]
    assert moved.min() >= 40 - JOIN_FRAMES - 1 and moved.max() <= 40 + JOIN_FRAMES + 1, moved
    assert vent_track(read_run(out), "chute1").u_px[40] == pytest.approx(u + 0.5, abs=1e-3)


def test_a_fresh_track_with_marks_and_its_bad_inputs(wrong_start, tmp_path, camera, vehicle):
    film, truth, _, options = wrong_start
    out = tmp_path / "fresh" / "pa1.mcap"
    marks = tmp_path / "marks.csv"
    write_marks(marks, [Mark(0, "chute1", *_truth_px(truth, "chute1", 0))])
    note = track_with_marks(film, out, marks, camera, vehicle, PA1_SYNC, options, 200.0, {}).note
    assert note.startswith("tracked whole (no earlier run file)")
    assert sorted(p.name for p in out.parent.iterdir()) == ["pa1.mcap"]  # the hidden whole track is gone
    assert np.sqrt(np.mean(_error_px(out, truth, "chute1") ** 2)) < 0.18
    before = out.read_bytes()
    marks.write_text("frame,chute,u_px,v_px\n80,chute1,3,4\n")  # past the film's end: refused, the run file untouched
    with pytest.raises(DrogueError, match=r"marks.csv: row 2: frame 80 is past the film's last \(79\)"):
        track_with_marks(film, out, marks, camera, vehicle, PA1_SYNC, options, 200.0, {})
    assert out.read_bytes() == before


def test_track_marks_on_the_command_line_and_what_info_the_report_and_the_campaign_say(wrong_start, tmp_path):
    from click.testing import CliRunner

    from drogue.campaign.summary import summarize_campaign
    from drogue.cli import cli
    from drogue.report.document import tracking_tables

    film, truth, _, options = wrong_start
    marks = tmp_path / "marks.csv"
    write_marks(marks, [Mark(0, "chute1", *_truth_px(truth, "chute1", 0))])
    u, v = truth.chute1_u_px[0] + 40.0, truth.chute1_v_px[0]
    init = ["--init", f"{u},{v}", "--init", f"{truth.chute2_u_px[0]},{truth.chute2_v_px[0]}"]
    out = tmp_path / "runs"
    result = CliRunner().invoke(cli, ["track", str(film), "--out", str(out), "--marks", str(marks), *init])
    assert result.exit_code == 0, result.output
    assert "corrected by hand: tracked whole (no earlier run file)" in result.output
    assert "mark chute1 frame 0" in result.output and "from the tracker's vent; frames 0..79 changed (80)" in result.output
    info = CliRunner().invoke(cli, ["info", str(out / "pa1.mcap")])
    assert "corrected by hand: 1 mark (chute1 frame 0); 80 frames re-tracked from them" in info.output, info.output
    run = read_run(out / "pa1.mcap")
    assert str(marks.resolve()) in run.input_sha256()  # the marks file is an input of the run
    (table,) = [t for t in tracking_tables(run) if t.name == "hand_marks"]
    assert table.frame.frame.tolist() == [0] and bool(table.frame.far[0]) and "corrected by hand from 1 mark (track --marks)" in table.caption
    assert summarize_campaign(out).table.hand_marks.tolist() == [1]
    again = CliRunner().invoke(cli, ["track", str(film), "--out", str(out), "--marks", str(marks), *init])
    assert "0 new marks: re-tracked 0 frames, the other 80 copied from the earlier run" in again.output, again.output
    bad = CliRunner().invoke(cli, ["track", str(film), str(film), "--out", str(out), "--marks", str(marks)])
    assert bad.exit_code == 1 and "marks are one film's; give one film (2 given)" in bad.output


def test_an_interrupted_correction_leaves_the_earlier_run_file_as_it_was(wrong_start, tmp_path, camera, vehicle, monkeypatch):
    import drogue.tracking.correction.correct as correct

    film, truth, earlier, options = wrong_start
    out = tmp_path / "pa1.mcap"
    out.write_bytes(earlier.read_bytes())
    marks = tmp_path / "marks.csv"
    write_marks(marks, [Mark(0, "chute1", *_truth_px(truth, "chute1", 0))])
    provenance = {"input_sha256": json.dumps({str(film): sha256_file(film)})}

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(correct, "_retrack", interrupted)
    with pytest.raises(KeyboardInterrupt):
        track_with_marks(film, out, marks, camera, vehicle, PA1_SYNC, options, 200.0, provenance)
    assert out.read_bytes() == earlier.read_bytes() and sorted(p.name for p in tmp_path.iterdir()) == ["marks.csv", "pa1.mcap"]

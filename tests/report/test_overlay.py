"""The film to show (`drogue export --video`): every frame, the marks where the run says, a lost vent drawn as lost."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from click.testing import CliRunner

from drogue.cli import cli
from drogue.report.overlay import CHUTE_BGR, RETICLE_PX, VentMark, draw_frame
from drogue.runfile import read_run, vent_track
from drogue.tracking.status import Status


def test_a_tracked_vent_gets_its_reticle_and_a_lost_one_nothing():
    image = np.zeros((300, 400, 3), np.uint8)
    tracked = draw_frame(image, [VentMark("chute1", 200.0, 150.0, 0.2, int(Status.TRACKED), 10.0, 2.0)], 46826.245, 7, 10.0, 2.0)
    # the right tick, from RETICLE_PX to twice it, in the chute's colour, the vent itself untouched
    assert tuple(tracked[150, 200 + 3 * RETICLE_PX // 2]) == CHUTE_BGR[0]
    assert tuple(tracked[150 - 3 * RETICLE_PX // 2, 200]) == CHUTE_BGR[0]
    assert not tracked[150, 200 + 3 : 200 + RETICLE_PX - 2].any()  # the ticks stay clear of the vent...
    assert tracked[149:152, 199:202].any()  # ...where its 2.45-sigma circle is drawn to scale (0.5 px: at least a pixel)
    lost = draw_frame(image, [VentMark("chute1", 200.0, 150.0, np.nan, int(Status.LOST), np.nan, np.nan)], 46826.245, 7, np.nan, np.nan)
    assert not lost[100:200, 150:260].any()  # nothing where the vent was: a lost vent is not placed
    assert lost[:60, :200].any()  # the panel says so
    panel_tracked, panel_lost = tracked[:90, :400], lost[:90, :400]
    assert (panel_tracked != panel_lost).any()  # "LOST", not "tracked"
    coasted = draw_frame(image, [VentMark("chute1", 200.0, 150.0, 0.2, int(Status.COASTED), 10.0, 2.0)], 46826.245, 7, 10.0, 2.0)
    assert not coasted[150, 200 + RETICLE_PX + 1 : 200 + 2 * RETICLE_PX - 2].any()  # a dashed ring, no tick: a prediction


def test_export_video_draws_every_frame_at_the_films_rate_with_the_marks_at_the_tracked_pixels(tmp_path, sample_runs):
    from conftest import SAMPLE

    out = tmp_path / "briefing.mp4"
    result = CliRunner().invoke(cli, ["export", str(sample_runs["run"]), "--video", str(out), "--film", str(SAMPLE), "--scale", "0.5", "--json"])
    assert result.exit_code == 0, result.output
    assert json.loads(result.output) == [str(out)]
    capture = cv2.VideoCapture(str(out))
    frames = []
    while True:
        ok, image = capture.read()
        if not ok:
            break
        frames.append(image)
    run = read_run(sample_runs["run"])
    count = vent_track(run, "chute1").frame.size
    assert len(frames) == count and capture.get(cv2.CAP_PROP_FPS) == pytest.approx(200.0)
    assert frames[0].shape == (540, 960, 3)
    for k, chute in enumerate(("chute1", "chute2")):
        track = vent_track(run, chute)
        for frame in (50, 250, 399):
            u, v = track.u_px[frame], track.v_px[frame]
            x, y = int(round((u + 0.5) * 0.5 - 0.5)), int(round((v + 0.5) * 0.5 - 0.5))
            tick = frames[frame][y - 1 : y + 2, x + RETICLE_PX + 3 : x + 2 * RETICLE_PX - 2].reshape(-1, 3).astype(int)
            # H.264 is lossy: the tick's pixels are the chute's colour within the encoder's error
            assert np.median(np.abs(tick - np.array(CHUTE_BGR[k])).max(axis=1)) < 45, (chute, frame)
    # a film that is not the run's is refused, and the video written earlier stays as it was
    before = out.read_bytes()
    short = tmp_path / "short.mov"
    reader = cv2.VideoCapture(str(SAMPLE))
    writer = cv2.VideoWriter(str(short), cv2.VideoWriter_fourcc(*"mp4v"), 200, (1920, 1080))
    for _ in range(20):
        writer.write(reader.read()[1])
    writer.release()
    failed = CliRunner().invoke(cli, ["export", str(sample_runs["run"]), "--video", str(out), "--film", str(short)])
    assert failed.exit_code == 1 and f"holds 20 frames, the run tracked frames up to {count - 1}: not the film this run tracked" in failed.output
    assert out.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["briefing.mp4", "short.mov"]


def test_export_video_writes_the_container_its_extension_names_at_the_playback_rate_it_is_given(tmp_path, sample_runs):
    """An AVI is an AVI (not an MP4 under that name), played at 30 frames/s with the record's 200 said in the file;
    an extension drogue does not write is refused in one line before anything is read."""
    import av

    from conftest import SAMPLE

    out = tmp_path / "briefing.avi"
    args = ["export", str(sample_runs["run"]), "--video", str(out), "--film", str(SAMPLE), "--scale", "0.25", "--playback-fps", "30"]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 0, result.output
    assert "recorded at 200 frames/s, playing at 30" in result.output
    with av.open(str(out)) as container:
        stream = container.streams.video[0]
        assert container.format.name == "avi" and stream.codec_context.name == "h264" and float(stream.average_rate) == pytest.approx(30.0)
        assert "recorded at 200 frames/s, plays at 30 (6.67 times slower than life)" in container.metadata["comment"]
    for bad, message in (("briefing.webm", "not '.webm'"), ("briefing", "not 'no extension'")):
        refused = CliRunner().invoke(cli, ["export", str(sample_runs["run"]), "--video", str(tmp_path / bad), "--film", str(SAMPLE)])
        assert refused.exit_code == 1 and message in refused.output and len(refused.output.strip().splitlines()) == 1
    refused = CliRunner().invoke(cli, ["export", str(sample_runs["run"]), "--csv", str(tmp_path / "csv"), "--playback-fps", "30"])
    assert refused.exit_code == 1 and "--playback-fps is the rate of the --video" in refused.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["briefing.avi"]

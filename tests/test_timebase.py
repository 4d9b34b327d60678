import datetime as dt

import pytest

from drogue import timebase as tb


@pytest.mark.parametrize(
    "text, seconds",
    [
        ("13:00:24.763", 46824.763),
        ("39:29.865", 2369.865),
        ("11:20:54.890", 40854.89),
        ("46824.763", 46824.763),
        ("01:39:31.355", 5971.355),
        ("-0:00.250", -0.25),
        (" 5 ", 5.0),
    ],
)
def test_parse_clock(text, seconds):
    assert tb.parse_clock(text) == pytest.approx(seconds, abs=1e-9)


@pytest.mark.parametrize("text", ["13:60:00", "12:30:75.0", "abc", "1:2:3:4", ""])
def test_parse_clock_refuses(text):
    with pytest.raises(ValueError):
        tb.parse_clock(text)


def test_papers_two_sync_forms_differ_by_8_ms_when_the_film_hour_is_1():
    # docs/conventions.md (Time): BET = film + 11:20:54.890 vs the pair film 39:29.865 <-> BET 13:00:24.763
    by_offset = tb.parse_clock("01:39:29.865") + tb.parse_clock("11:20:54.890")
    assert by_offset - tb.parse_clock("13:00:24.763") == pytest.approx(-0.008, abs=1e-9)


def test_format_and_log_time():
    assert tb.format_clock(46824.763) == "13:00:24.763"
    assert tb.format_clock(-0.25) == "-00:00:00.250"
    ns = tb.bet_to_log_time_ns(46826.493)
    assert tb.log_time_ns_to_bet(ns) == pytest.approx(46826.493, abs=1e-9)
    assert tb.foxglove_time(0.25, dt.date(1970, 1, 1)) == {"sec": 0, "nsec": 250_000_000}
    with pytest.raises(ValueError):
        tb.bet_to_log_time_ns(float("nan"))


def test_the_frame_rate_is_the_cameras_not_the_containers():
    from drogue.errors import DrogueError

    camera = tb.resolve_frame_rate("f.mov", 29.97, camera_fps=200.0, camera_source="pa1_camera.yaml")
    assert (camera.fps, camera.source) == (200.0, "camera file pa1_camera.yaml")
    assert camera.note == "container 29.97 frames/s, camera 200: using the camera's"
    same = tb.resolve_frame_rate("f.mov", 200.0, camera_fps=200.0, camera_source="c.yaml")
    assert same.fps == 200.0 and same.note == ""
    given = tb.resolve_frame_rate("f.mov", 29.97, given_fps=400.0, camera_fps=200.0)
    assert (given.fps, given.source, given.note) == (400.0, "--fps", "container 29.97 frames/s, --fps 400: using --fps")
    container = tb.resolve_frame_rate("f.mov", 200.0)
    assert (container.fps, container.source, container.note) == (200.0, "container", "")
    for rate in (23.976, 24.0, 25.0, 29.97, 30.0, 59.94):
        with pytest.raises(DrogueError, match=rf"^f\.mov: the container plays at {rate:g} frames/s, a video rate, .*: pass --fps"):
            tb.resolve_frame_rate("f.mov", rate)
    with pytest.raises(DrogueError, match="the container gives no frame rate and the camera file none: pass --fps"):
        tb.resolve_frame_rate("f.mov", 0.0)
    with pytest.raises(DrogueError, match=r"--fps -5: must be > 0"):
        tb.resolve_frame_rate("f.mov", 200.0, given_fps=-5.0)
    assert tb.is_video_rate(30000 / 1001) and not tb.is_video_rate(200.0) and not tb.is_video_rate(32.0)

import pytest

from drogue import sync
from drogue.errors import DrogueError
from drogue.timebase import parse_clock


def test_offset_and_pairs_are_cross_checked_in_seconds_and_frames():
    entries = [
        sync.parse_offset("BET=film+11:20:54.890"),
        sync.parse_pair("01:39:29.865=13:00:24.763"),  # drogue release
        sync.parse_pair("01:39:31.355=13:00:26.493"),
    ]  # drogues in view
    s = sync.resolve(entries, fps=200.0)
    assert s.used == "BET=film+11:20:54.890"
    assert s.bet(parse_clock("01:39:29.865")) == pytest.approx(parse_clock("13:00:24.755"), abs=1e-9)
    release, in_view = s.checks
    assert release.disagreement_s == pytest.approx(0.008, abs=1e-9) and release.disagreement_frames == pytest.approx(1.6)
    assert in_view.disagreement_s == pytest.approx(0.248, abs=1e-9)
    warnings = s.warnings()
    assert len(warnings) == 2 and "+8.0 ms (+1.6 frames)" in warnings[0] and "+248.0 ms" in warnings[1]


def test_pairs_only_uses_the_first_and_flags_an_hour_mismatch():
    s = sync.resolve([sync.parse_pair("39:29.865=13:00:24.763"), sync.parse_pair("01:39:31.355=13:00:26.493")], fps=200.0)
    assert s.used.startswith("film 39:29.865")
    assert "film clock's hour" in s.checks[0].note


def test_a_single_offset_has_nothing_to_disagree_with():
    s = sync.resolve([sync.parse_offset("BET=film-00:00:01.5")], fps=200.0)
    assert s.bet_minus_film_s == -1.5 and s.checks == [] and s.warnings() == []


@pytest.mark.parametrize("text", ["film+3", "BET=film*2", "BET=film+xx"])
def test_bad_offsets(text):
    with pytest.raises(DrogueError, match="--sync"):
        sync.parse_offset(text)


def test_bad_pairs_and_nothing_given():
    with pytest.raises(DrogueError, match="--sync-pair"):
        sync.parse_pair("13:00:24.763")
    with pytest.raises(DrogueError, match="no film-to-BET sync"):
        sync.resolve([], fps=200.0)


def test_pairs_by_frame_number_take_their_film_time_from_the_rate():
    s = sync.resolve([sync.parse_pair("frame:100=13:00:26.745")], fps=200.0, film_start_s=parse_clock("01:39:31.355"))
    assert s.used == "frame 100 = BET 13:00:26.745"
    assert s.bet(parse_clock("01:39:31.355")) == pytest.approx(parse_clock("13:00:26.245"), abs=1e-9)  # frame 0
    with pytest.raises(DrogueError, match=r"--sync-pair 'frame:x=13:00:26.745'"):
        sync.parse_pair("frame:x=13:00:26.745")


def test_two_pairs_that_imply_another_rate_are_an_error_giving_the_rate_that_fits():
    """A film digitized at 29.97 and tracked at that rate: two events 200 frames apart, 1 s apart on BET."""
    pairs = [sync.parse_pair("frame:100=13:00:26.745"), sync.parse_pair("frame:300=13:00:27.745")]
    assert sync.implied_frame_rate(pairs[:1], 200.0) is None  # one pair implies no rate
    with pytest.raises(
        DrogueError,
        match=r"--sync-pair: the 2 pairs imply 200 frames/s, not the 29\.97 in use \(container\): "
        r"\+7233\.5 frames over the record's 1275; pass --fps 200, or check the pairs",
    ):
        sync.resolve(pairs, fps=29.97, record_frames=1275, rate_source="container")
    good = sync.resolve(pairs, fps=200.0, record_frames=400)  # the camera's rate: they agree
    assert good.checks[0].disagreement_frames == pytest.approx(0.0, abs=1e-9)
    # film-time pairs read off the track made at the container's rate imply the same
    film = [sync.parse_pair(f"{100 / 29.97:.6f}=13:00:26.745"), sync.parse_pair(f"{300 / 29.97:.6f}=13:00:27.745")]
    with pytest.raises(DrogueError, match=r"imply 200 frames/s"):
        sync.resolve(film, fps=29.97, record_frames=1275)
    # the paper's own two pairs on a 400-frame record: 0.24 s apart, as a rate 172 frames/s
    with pytest.raises(DrogueError, match=r"imply 172\.2\d* frames/s"):
        sync.resolve([sync.parse_pair("01:39:29.865=13:00:24.763"), sync.parse_pair("01:39:31.355=13:00:26.493")], fps=200.0, record_frames=400)

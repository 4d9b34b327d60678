import pytest

from drogue import sync
from drogue.errors import DrogueError
from drogue.timebase import parse_clock


def test_offset_and_pairs_are_cross_checked_in_seconds_and_frames():
    entries = [sync.parse_offset("BET=film+11:20:54.890"),
               sync.parse_pair("01:39:29.865=13:00:24.763"),   # drogue release
               sync.parse_pair("01:39:31.355=13:00:26.493")]   # drogues in view  # fmt: skip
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

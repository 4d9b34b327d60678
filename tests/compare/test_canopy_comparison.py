"""The canopies' own state compared (drogue.compare.canopies), on series of known content."""

from __future__ import annotations

import numpy as np
import pytest

from drogue.angles import CanopySeries
from drogue.compare.canopies import compare_canopies, riser_findings
from drogue.errors import DrogueError


def _series(bet, length, kind, names=("chute1",)):
    return CanopySeries(bet_s=bet, quantities={"riser_length_m": np.array([length] * len(names))}, chute_names=names, source=kind, kind=kind)


def test_a_riser_that_rings_where_the_reference_does_not_is_reported_seen():
    rng = np.random.default_rng(3)
    bet = 46826.0 + np.arange(0, 3.5, 0.005)
    reference = 32.0 - 0.35 * (bet - bet[0])  # the drag falls, the riser shortens: no ringing
    ringing = reference + 0.3 * np.sin(2 * np.pi * 1.3 * (bet - bet[0])) + rng.normal(0, 0.02, bet.size)
    ringing[100:140] = np.nan  # frames not measured are left out
    comparison = compare_canopies(_series(bet, ringing, "tracked"), _series(bet, reference, "simulated"))
    q = comparison["chute1"]["riser_length_m"]
    assert q.samples == bet.size - 40
    assert q.measured_oscillation[0] == pytest.approx(0.3, rel=0.05) and q.measured_oscillation[1] == pytest.approx(1.3, rel=0.01)
    assert q.reference_change == pytest.approx(-0.35 * 0.9 * 3.5, rel=0.05)
    assert q.measured_noise == pytest.approx(0.02, rel=0.25)
    (line,) = riser_findings(comparison)
    assert "oscillates at 1.30 Hz with 0.30 m amplitude" in line and "confounds them" in line
    quiet = compare_canopies(_series(bet, reference + rng.normal(0, 0.02, bet.size), "tracked"), _series(bet, reference, "simulated"))
    assert "no oscillation stands above" in riser_findings(quiet)[0]


def test_canopies_that_share_no_chute_or_time_are_refused():
    bet = 46826.0 + np.arange(0, 1, 0.005)
    with pytest.raises(DrogueError, match="no canopy in common"):
        compare_canopies(_series(bet, np.full(bet.size, 32.0), "a"), _series(bet, np.full(bet.size, 32.0), "b", ("left",)))
    with pytest.raises(DrogueError, match="overlap in fewer than 8 samples"):
        compare_canopies(_series(bet, np.full(bet.size, 32.0), "a"), _series(bet + 5, np.full(bet.size, 32.0), "b"))


def test_diagnose_says_which_riser_the_record_shows():
    """A record whose risers shorten as a two-body flight's do, diagnosed against a legacy flight (its risers held)
    and against the two-body flight itself."""
    from drogue.calibration import load_camera
    from drogue.diagnose import diagnose
    from drogue.scenario import load_scenario
    from drogue.simulate import canopy_series, simulate

    sc, camera = load_scenario("pa1"), load_camera()
    two_body, legacy = simulate(sc, "two_body"), simulate(sc, "legacy")
    rng = np.random.default_rng(5)
    measured = two_body.series("a record")
    record = canopy_series(two_body, sc, camera)
    order = ("riser_length_m", "range_m", "axis_pitch_deg", "axis_yaw_deg", "axis_from_riser_deg")  # the draws, in a fixed order
    noisy = {k: record.quantities[k] + rng.normal(0, 0.02, record.quantities[k].shape) for k in order}
    record = CanopySeries(record.bet_s, noisy, record.chute_names, source="a record", kind="tracked")
    against_legacy = diagnose(
        measured, legacy.series(), candidates=["angle_bias"], measured_canopy=record, reference_canopy=canopy_series(legacy, sc, camera)
    )
    findings = against_legacy.as_dict()["canopy_findings"]
    assert len(findings) == 2 and all("where the reference holds it: an elastic riser" in line for line in findings)
    assert against_legacy.as_dict()["canopy"]["chute1"]["riser_length_m"]["reference_change"] == pytest.approx(0.0, abs=1e-9)
    against_itself = diagnose(
        measured, two_body.series(), candidates=["angle_bias"], measured_canopy=record, reference_canopy=canopy_series(two_body, sc)
    )
    lines = against_itself.as_dict()["canopy_findings"]
    # the capsule's swing moves the riser's length by some 0.07 m at 0.4 Hz, in the record as in the flight
    assert all("changes as the reference's does" in line and "it oscillates as the reference's does" in line for line in lines)
    assert diagnose(measured, legacy.series(), candidates=["angle_bias"]).as_dict()["canopy_findings"] == []

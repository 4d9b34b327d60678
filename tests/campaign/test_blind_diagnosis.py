"""The diagnosis's blind benchmark: cases drawn from a seed, run and scored."""

from __future__ import annotations

from drogue.diagnose import EFFECTS


def test_the_benchmark_scores_blind_cases():
    from drogue.campaign.blind_diagnosis import Case, run_case, score

    # the scoring on four cases, the measurement-side candidates only (every candidate's blind figures: BENCHMARKS.md)
    measuring = [name for name, effect in EFFECTS.items() if effect.side != "dynamics"]
    cases = [
        run_case(Case(index=k, hidden=hidden, film=False, model="legacy"), seed=5, candidates=measuring)
        for k, hidden in enumerate([{"time_offset": [0.04]}, {"lens_distortion": [-0.005]}, {}, {"angle_bias": [0.5, -0.9]}])
    ]
    result = score(cases)
    assert result["identification_accuracy"] == 1.0 and result["false_selection_rate"] == 0.0
    assert result["params_within_15_percent"] == 1.0 and result["confusion"]["lens_distortion"]["lens_distortion"] == 1


def test_every_seeds_flights_cover_their_films():
    # a film case's clock offset makes its frames ask for the flight before the film's first exposure
    # (13:00:26.245): every drawn lag, and a frame's exposure, stay inside the flight (seed 9's case 1 once did not)
    from drogue.campaign.blind_diagnosis import FLIGHT_START_BET, draw_cases
    from drogue.timebase import parse_clock

    lags = [abs(c.hidden["time_offset"][0]) for seed in range(40) for c in draw_cases(28, seed, 4, 20, 8) if c.film and "time_offset" in c.hidden]
    assert lags and max(lags) + 1 / 200 < parse_clock("13:00:26.245") - parse_clock(FLIGHT_START_BET)


def test_a_case_records_as_long_as_asked_with_its_hidden_dynamics_flown():
    """A case's record is the span asked (3.5 s, the benchmark's; 7 s, what a longer film buys), the same draws giving
    the same start, and a hidden dynamics effect flown into the measurement and not into the reference."""
    import numpy as np

    from drogue.campaign.blind_diagnosis import RECORD_S, Case, make_record

    case = Case(index=2, hidden={"drogue_force": [0.85]}, film=False, model="legacy")
    short, long = make_record(case, seed=3), make_record(case, seed=3, record_s=7.0)
    for record, span in ((short, RECORD_S), (long, 7.0)):
        t = record.measured.bet_s
        assert abs((t[-1] - t[0]) - span) <= 0.005 and t.size == int(round(span * 200)) + 1
        assert record.nominal.bet_s[-1] >= t[-1]  # the reference covers the record
    # the same start, flight and noise: the first 3.5 s of the long record are the short one (to the resampling's
    # spline over a longer span: 2e-12 deg)
    n = short.measured.bet_s.size
    np.testing.assert_array_equal(long.measured.bet_s[:n], short.measured.bet_s)
    assert np.abs(long.measured.effective_pitch_deg[:n] - short.measured.effective_pitch_deg).max() < 1e-9
    gap = np.abs(short.measured.effective_pitch_deg - np.interp(short.measured.bet_s, short.nominal.bet_s, short.nominal.effective_pitch_deg))
    assert gap.max() > 0.5  # the drogue force's change is in the measurement, not in the reference

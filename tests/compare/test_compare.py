"""The compare stage, against series whose shifts are known exactly."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from drogue.angles import AngleSeries
from drogue.cli import cli
from drogue.compare import compare
from drogue.errors import DrogueError, StageOrderError
from drogue.runfile import read_angle_series, read_run
from drogue.signal import ar1_noise

T0 = 46826.0  # BET 13:00:26.000
PERIOD_S, DECAY_PER_S = 2.1, 0.1  # the PA-1 character: zeta = 0.1 / (2 pi / 2.1) = 0.0334


def _pitch(t):
    return 25 + 15 * np.exp(-DECAY_PER_S * (t - T0)) * np.cos(2 * np.pi / PERIOD_S * (t - T0))


def _yaw(t):
    return 2 + 14 * np.exp(-DECAY_PER_S * (t - T0)) * np.sin(2 * np.pi / PERIOD_S * (t - T0))


def _series(t, pitch, yaw, source="series", chutes=None, kind="table") -> AngleSeries:
    if chutes is None:
        return AngleSeries(t, np.zeros((0, t.size)), np.zeros((0, t.size)), (), source, pitch, yaw, kind)
    # the chutes either side of the effective drogue, whose angles are given as they are (as the tracker's are)
    return AngleSeries(t, np.stack([pitch + d for d in chutes]), np.stack([yaw - d for d in chutes]), ("chute1", "chute2"), source, pitch, yaw, kind)


SIM_T = T0 + np.arange(801) / 200  # a 4 s simulation at 200 Hz
FILM_T = T0 + 0.245 + np.arange(700) / 200  # the film's 700 frames, starting 0.245 s later


@pytest.fixture()
def reference() -> AngleSeries:
    return _series(SIM_T, _pitch(SIM_T), _yaw(SIM_T), "sim", chutes=(1.5, -1.5), kind="simulated")


def _papers_shifts(t, chutes=(1.5, -1.5), noise=None):
    """The paper's alignment: +7 deg and 0.05 s in pitch, -1 deg and 0.12 s in yaw (measured lags the reference)."""
    pitch, yaw = _pitch(t - 0.05) + 7, _yaw(t - 0.12) - 1
    if noise is not None:
        pitch, yaw = pitch + noise[0], yaw + noise[1]
    return _series(t, pitch, yaw, "measured", chutes=chutes, kind="tracked")


@pytest.mark.parametrize("step", [1, 20], ids=["200 Hz track", "table every 0.1 s"])
def test_the_papers_bias_and_lag_are_recovered_exactly(reference, step):
    c = compare(_papers_shifts(FILM_T[::step]), reference)
    assert set(c.chutes) == {"chute1", "chute2"}
    for axes in [c.axes] + list(c.chutes.values()):
        assert axes["pitch"].lag_s == pytest.approx(0.05, abs=1e-6) and axes["pitch"].bias_deg == pytest.approx(7.0, abs=1e-5)
        assert axes["yaw"].lag_s == pytest.approx(0.12, abs=1e-6) and axes["yaw"].bias_deg == pytest.approx(-1.0, abs=1e-5)
        assert axes["pitch"].rms_after_deg < 1e-5 < 1 < axes["pitch"].rms_before_deg
        assert axes["pitch"].amplitude_ratio == pytest.approx(1.0, abs=1e-5)
    assert c.axes["pitch"].samples == FILM_T[::step].size  # the film lies inside the simulation at both lags
    assert c.overlap_s == (FILM_T[0], FILM_T[::step][-1])


def test_a_sparse_reference_aligns_a_dense_measurement():
    table = SIM_T[::20]  # a published simulation table, a sample every 0.1 s
    c = compare(_papers_shifts(FILM_T, chutes=None), _series(table, _pitch(table), _yaw(table)))
    assert c.axes["pitch"].lag_s == pytest.approx(0.05, abs=2e-5) and c.axes["yaw"].bias_deg == pytest.approx(-1.0, abs=2e-4)
    assert c.chutes == {}  # the table has no per-chute columns


def test_the_uncertainties_match_the_scatter_of_the_estimates_under_coloured_noise(reference):
    # residuals of a track against a simulation are smooth: AR(1) noise with 0.9 correlation from frame to frame;
    # the textbook formula would report sigmas sqrt((1 + 0.9) / (1 - 0.9)) = 4.4x too small
    rng = np.random.default_rng(11)

    def ar1(n):
        return ar1_noise(rng, n, 0.9, 0.3)

    lags, biases, lag_sigmas, bias_sigmas = [], [], [], []
    for _ in range(60):
        a = compare(_papers_shifts(FILM_T, chutes=None, noise=(ar1(700), ar1(700))), reference).axes["pitch"]
        lags.append(a.lag_s)
        biases.append(a.bias_deg)
        lag_sigmas.append(a.lag_sigma_s)
        bias_sigmas.append(a.bias_sigma_deg)
    assert abs(np.mean(lags) - 0.05) < 3 * np.std(lags) / math.sqrt(60)  # unbiased
    assert 0.75 < np.median(lag_sigmas) / np.std(lags) < 1.35  # measured: 0.97
    assert 0.75 < np.median(bias_sigmas) / np.std(biases) < 1.35  # measured: 1.08


def test_lost_samples_and_reference_gaps_are_left_out_and_counted_never_bridged(reference):
    measured = _papers_shifts(FILM_T, chutes=None)
    pitch = measured.effective_pitch_deg.copy()
    pitch[100:140] = np.nan  # the tracker lost a vent for 40 frames
    measured = AngleSeries(FILM_T, measured.pitch_deg, measured.yaw_deg, measured.chute_names, "m", pitch, measured.effective_yaw_deg)
    yaw = reference.effective_yaw_deg.copy()
    yaw[300:320] = np.nan  # the reference misses 0.1 s of yaw
    gappy = AngleSeries(SIM_T, np.zeros((0, SIM_T.size)), np.zeros((0, SIM_T.size)), (), "r", reference.effective_pitch_deg, yaw)
    c = compare(measured, gappy)
    assert c.axes["pitch"].left_out == {"not_measured": 40, "outside_reference": 0, "reference_gap": 0}
    assert c.axes["pitch"].samples == 660 and c.axes["pitch"].lag_s == pytest.approx(0.05, abs=1e-6)
    yaw_fit = c.axes["yaw"]
    # the gap, 21 samples with the spline's stretch ends, seen 0.12 s later in the measured series
    assert 19 <= yaw_fit.left_out["reference_gap"] <= 23 and yaw_fit.samples + yaw_fit.left_out["reference_gap"] == 700
    assert yaw_fit.bias_deg == pytest.approx(-1.0, abs=1e-5)
    table = c.aligned_table()
    in_gap = (table.bet_s - 0.12 > SIM_T[300]) & (table.bet_s - 0.12 < SIM_T[319])
    assert in_gap.sum() >= 18 and table.loc[in_gap, "yaw_aligned_reference_deg"].isna().all()  # not interpolated across


def test_series_that_do_not_overlap_are_refused_with_both_ranges(reference):
    later = FILM_T + 10
    with pytest.raises(
        DrogueError,
        match=r"do not overlap in time: measured m covers BET 13:00:36.245..13:00:39.740, "
        r"reference sim covers 13:00:26.000..13:00:30.000",
    ):
        compare(_series(later, _pitch(later), _yaw(later), "m"), reference)


def test_a_stage_result_that_is_not_a_series_says_what_to_call(reference):
    from drogue.scenario import load_scenario
    from drogue.simulate import simulate

    result = simulate(load_scenario("pa1", ["integration.duration_s=0.5"]))
    with pytest.raises(StageOrderError, match=r"\.series\(\) of a tracked or simulated result"):
        compare(result, reference)
    assert compare(result.series(), reference).axes["pitch"].samples > 0


def test_period_and_damping_of_both_series_are_reported_and_cross_checked(reference):
    c = compare(_papers_shifts(FILM_T[::20]), reference)  # the measured side sparse
    zeta = DECAY_PER_S / math.hypot(DECAY_PER_S, 2 * math.pi / PERIOD_S)
    for side in ("measured", "reference"):
        for axis in ("pitch", "yaw"):
            o = c.oscillations[side][axis]
            assert o.period_s == pytest.approx(PERIOD_S, rel=1e-3) and o.damping_ratio == pytest.approx(zeta, rel=0.02)
            # the logarithmic decrement on the 3-4 extrema of 1.7 cycles: within a few percent in period
            assert o.log_decrement_period_s == pytest.approx(PERIOD_S, rel=0.05) and o.extrema >= 3


def test_compare_command_json_keys_and_the_mcap_it_stores(tmp_path, reference):
    measured_csv = tmp_path / "measured.csv"
    _papers_shifts(FILM_T[::20]).table().to_csv(measured_csv, index=False)
    reference_csv = tmp_path / "reference.csv"
    reference.table().to_csv(reference_csv, index=False)
    out = tmp_path / "cmp.mcap"
    result = CliRunner().invoke(cli, ["compare", "--measured", str(measured_csv), "--reference", str(reference_csv), "--json", "--out", str(out)])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    for axis in ("pitch", "yaw"):
        assert set(data["axes"][axis]) >= {"bias_deg", "bias_sigma_deg", "lag_s", "lag_sigma_s", "amplitude_ratio", "rms_before_deg", "rms_after_deg"}
        assert {"period_s", "damping_ratio"} <= set(data["series"]["measured"][axis]) and data["chutes"]["chute2"]["axes"][axis]
    assert data["chutes"]["chute1"]["axes"]["yaw"]["lag_s"] == pytest.approx(0.12, abs=1e-6)
    assert set(data["overlap"]) == {"t_start_s", "t_end_s", "samples"} and data["overlap"]["samples"] == 35
    run = read_run(out)
    assert run.status == "complete" and run.topics["/compare/aligned"].message_count == 35
    assert json.loads(run.attachments["comparison.json"]) == data
    assert json.loads(run.metadata["comparison"]["axes"]) == data["axes"]
    aligned = read_angle_series(out, topic="/compare/reference_aligned")
    np.testing.assert_allclose(aligned.pitch_deg, _papers_shifts(FILM_T[::20]).pitch_deg, atol=1e-5)
    table = pd.DataFrame(run.frame("/compare/aligned"))
    assert np.abs(table.chute1_pitch_residual_after_deg).max() < 1e-5 and np.abs(table.chute1_pitch_residual_before_deg).max() > 5


def test_compare_command_table_and_bad_input(tmp_path, reference):
    measured_csv = tmp_path / "m.csv"
    _papers_shifts(FILM_T).table().to_csv(measured_csv, index=False)
    reference_csv = tmp_path / "r.csv"
    reference.table().to_csv(reference_csv, index=False)
    result = CliRunner().invoke(cli, ["compare", "--measured", str(measured_csv), "--reference", str(reference_csv)])
    assert result.exit_code == 0 and "effective pitch" in result.output and "+7.000" in result.output
    bad = tmp_path / "bad.csv"
    bad.write_text("time_s,pitch_deg,yaw_deg\n1,2,3\n0.5,2,3\n")
    result = CliRunner().invoke(cli, ["compare", "--measured", str(bad), "--reference", str(reference_csv)])
    assert result.exit_code == 1 and f"{bad}: row 2: time_s 0.500000 does not increase" in result.output
    bad.write_text("time_s,pitch_deg\n1,2\n")
    result = CliRunner().invoke(cli, ["compare", "--measured", str(bad), "--reference", str(reference_csv)])
    assert result.exit_code == 1 and "column 'yaw_deg' is missing" in result.output


def test_two_clicked_frames_give_a_bias_at_their_frames_and_no_lag(sample_runs):
    """Sparse clicks are paired with the track at their own frames (as verify pairs them); an interpolated
    comparison of two samples fits no lag either, and says why."""
    from drogue.angles import AngleSeries

    tracked = read_angle_series(sample_runs["run"])
    frames = np.array([40, 250])
    offset = np.array([0.4, -0.1])  # the clicks' own differences from the track, deg
    clicks = AngleSeries(
        bet_s=tracked.bet_s[frames],
        pitch_deg=tracked.pitch_deg[:, frames] - offset,
        yaw_deg=tracked.yaw_deg[:, frames] + offset,
        chute_names=tracked.chute_names,
        source="clicks",
        kind="manual",
        effective_pitch_deg=tracked.effective_pitch_deg[frames] - offset,
        effective_yaw_deg=tracked.effective_yaw_deg[frames] + offset,
    )
    paired = compare(tracked, clicks, paired=True)
    pitch, yaw = paired.axes["pitch"], paired.axes["yaw"]
    # tracked - clicks, the mean over the two frames (verify's manual - tracker is its negative)
    assert pitch.bias_deg == pytest.approx(0.15, abs=1e-9) and yaw.bias_deg == pytest.approx(-0.15, abs=1e-9)
    assert pitch.samples == 2 and not pitch.lag_fitted and pitch.lag_s == 0.0 and math.isnan(pitch.lag_sigma_s)
    assert pitch.rms_before_deg == pytest.approx(math.sqrt((0.4**2 + 0.1**2) / 2), rel=1e-9)
    assert pitch.rms_after_deg == pytest.approx(0.25, rel=1e-9)
    interpolated = compare(tracked, clicks)
    assert not interpolated.axes["pitch"].lag_fitted
    assert interpolated.axes["pitch"].lag_note == "bias only: 2 samples of the reference in the overlap (a lag needs 10)"
    assert interpolated.as_dict()["axes"]["pitch"]["lag_fitted"] is False


def test_a_stretch_without_an_extremum_carries_no_lag():
    """A monotonic quarter cycle: the lag would trade with the bias, so the bias alone is fitted."""
    from drogue.angles import AngleSeries

    t = 46826.0 + np.arange(0, 0.45, 0.005)
    truth = 20 * np.sin(2 * np.pi * (t - t[0]) / 2.1)  # rising through 0.45 s of a 2.1 s period: no extremum

    def series(values, name):
        return AngleSeries(
            bet_s=t,
            pitch_deg=values[None],
            yaw_deg=values[None],
            chute_names=("chute1",),
            source=name,
            effective_pitch_deg=values,
            effective_yaw_deg=values,
        )

    result = compare(series(truth + 1.0, "measured"), series(truth, "reference"))
    a = result.axes["pitch"]
    assert not a.lag_fitted and "no extremum" in a.lag_note and a.bias_deg == pytest.approx(1.0, abs=1e-9)

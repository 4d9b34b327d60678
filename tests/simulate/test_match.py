"""The simulator started from the film: a known start recovered from the angles it produces."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from drogue.angles import AngleSeries
from drogue.cli import cli
from drogue.errors import DrogueError
from drogue.runfile import read_angle_series, read_run
from drogue.scenario import load_scenario
from drogue.simulate import simulate
from drogue.simulate.match import match_start

#: A start the shipped scenario does not have (another swing), at the film's first frame
FILM_START = ["initial.bet=13:00:26.245", "integration.duration_s=3.5"]
TRUE_START = FILM_START + ["initial.drogue_pitch_deg=38", "initial.drogue_yaw_deg=6", "initial.body_rates_deg_s=[0, 20, 90]"]


def _measured(model: str, every: int = 1, lost: slice | None = None) -> AngleSeries:
    """The effective angles of the true start's flight, as a film would give them (per chute too)."""
    series = simulate(load_scenario("pa1", TRUE_START), model).series("film")
    keep = slice(None, None, every)
    pitch, yaw = series.effective_pitch_deg[keep].copy(), series.effective_yaw_deg[keep].copy()
    if lost is not None:
        pitch[lost] = np.nan
        yaw[lost] = np.nan
    return AngleSeries(series.bet_s[keep], series.pitch_deg[:, keep], series.yaw_deg[:, keep], series.chute_names, "film.mcap", pitch, yaw, "tracked")


@pytest.mark.parametrize("model", ["legacy", "two_body"])
def test_a_known_start_is_recovered_from_the_first_half_second(model):
    matched, match = match_start(load_scenario("pa1", FILM_START), _measured(model), model)
    assert match.bet_start_s == pytest.approx(13 * 3600 + 26.245)
    after = match.matched
    assert after["drogue_pitch_deg"] == pytest.approx(38.0, abs=1e-4) and after["drogue_yaw_deg"] == pytest.approx(6.0, abs=1e-4)
    assert after["body_rates_deg_s"] == pytest.approx([0.0, 20.0, 90.0], abs=1e-3) and abs(after["roll_deg"]) < 1e-3
    assert match.scenario["drogue_pitch_deg"] == 45.0 and match.samples == 101 and match.carried_s == 0  # 0.5 s at 200 Hz
    assert max(match.residual_rms_deg.values()) < 1e-5
    # the whole flight from the matched start is the true one, and it covers the film
    flight, truth = simulate(matched, model), _measured(model)
    n = truth.bet_s.size
    assert flight.bet_s[0] == truth.bet_s[0] and flight.bet_s[-1] >= truth.bet_s[-1]
    assert np.max(np.abs(flight.effective_pitch_deg[:n] - truth.effective_pitch_deg)) < 1e-4
    assert matched.chutes[0].cds_m2 == load_scenario("pa1").chutes[0].cds_m2  # the scenario's other numbers stay


def test_a_scenario_whose_roll_has_wandered_past_a_turn_matches_as_the_same_attitude():
    # an identified scenario can carry a roll of -373 deg (-13 deg, a turn on): the same start is found
    wound, _ = match_start(load_scenario("pa1", [*FILM_START, "initial.roll_deg=-373"]), _measured("legacy"), "legacy")
    plain, _ = match_start(load_scenario("pa1", [*FILM_START, "initial.roll_deg=-13"]), _measured("legacy"), "legacy")
    assert wound.drogue_pitch_deg == pytest.approx(plain.drogue_pitch_deg, abs=1e-6) and wound.roll_deg == pytest.approx(plain.roll_deg, abs=1e-6)


def test_a_film_starting_after_the_scenario_carries_its_velocity_and_fits_roll_too():
    # the true flight is the scenario flown from its own 13:00:26.000 with another start; the film begins 0.245 s later,
    # when the capsule has turned 14 deg in roll and rolls at 7 deg/s: the match flies the scenario to the film's start
    truth = simulate(
        load_scenario("pa1", ["initial.drogue_pitch_deg=40", "initial.drogue_yaw_deg=4", "initial.body_rates_deg_s=[0, 15, 95]"]), "legacy"
    ).series("film")
    on_film = truth.bet_s >= 13 * 3600 + 26.245 - 1e-9
    film = AngleSeries(
        truth.bet_s[on_film],
        truth.pitch_deg[:, on_film],
        truth.yaw_deg[:, on_film],
        truth.chute_names,
        "film",
        truth.effective_pitch_deg[on_film],
        truth.effective_yaw_deg[on_film],
    )
    matched, match = match_start(load_scenario("pa1"), film, "legacy")
    assert match.carried_s == pytest.approx(0.245) and matched.velocity_m_s[2] != load_scenario("pa1").velocity_m_s[2]
    assert match.roll_fitted and 3 < match.matched["roll_deg"] < 20 and 3 < match.matched["body_rates_deg_s"][0] < 15  # true: 14, 7.1
    flight = simulate(matched, "legacy")
    n = film.bet_s.size
    for axis in ("pitch", "yaw"):
        error = getattr(flight, f"effective_{axis}_deg")[:n] - film.axis(axis)
        assert np.sqrt(np.mean(error**2)) < 0.3  # measured: 0.14, 0.18 deg over 3.5 s (pitch, roll and rates alone: 1.2, 1.3)
    assert flight.bet_s[-1] == pytest.approx(13 * 3600 + 30.0)  # the scenario's end stays


def test_a_sparse_noisy_series_matches_and_a_lost_start_moves_the_start():
    # a sample every 0.05 s (every 10th frame, as the paper's manual clicks) with 0.05 deg of noise
    measured = _measured("legacy", every=10)
    rng = np.random.default_rng(4)
    noisy = AngleSeries(
        measured.bet_s,
        measured.pitch_deg,
        measured.yaw_deg,
        measured.chute_names,
        measured.source,
        measured.effective_pitch_deg + rng.normal(0, 0.05, measured.bet_s.size),
        measured.effective_yaw_deg + rng.normal(0, 0.05, measured.bet_s.size),
    )
    matched, match = match_start(load_scenario("pa1", FILM_START), noisy, "legacy")
    assert match.samples == 11 and 0.02 < match.residual_rms_deg["pitch"] < 0.08
    assert not match.roll_fitted  # the scenario's roll is right here: fitting it would only fit the noise
    assert match.matched["body_rates_deg_s"][1:] == pytest.approx([20.0, 90.0], abs=3.0)  # measured: 0.0, 1.3 deg/s off
    truth = simulate(load_scenario("pa1", TRUE_START), "legacy")
    flight = simulate(matched, "legacy")
    n = truth.bet_s.size
    assert np.sqrt(np.mean((flight.effective_pitch_deg[:n] - truth.effective_pitch_deg) ** 2)) < 0.03  # measured: 0.008-0.014 deg
    # the first frames lost: the start is the first measured sample, not the first row
    _, late = match_start(load_scenario("pa1", FILM_START), _measured("legacy", lost=slice(0, 3)), "legacy")
    assert late.bet_start_s == pytest.approx(measured.bet_s[0] + 0.015, abs=1e-9) and late.samples == 101  # 0.5 s from there


def test_too_few_measured_samples_say_so():
    sparse = _measured("legacy", every=60)  # a sample every 0.3 s: 2 in the first 0.5 s
    with pytest.raises(
        DrogueError,
        match=r"film.mcap: only 2 measured sample\(s\) in the first 0.5 s from BET 13:00:26.245; "
        r"matching the start needs at least 5",
    ):
        match_start(load_scenario("pa1"), sparse)
    lost = _measured("legacy", lost=slice(None))
    with pytest.raises(DrogueError, match="no measured sample"):
        match_start(load_scenario("pa1"), lost)


def test_simulate_command_matches_a_run_and_a_monte_carlo_disperses_around_it(tmp_path):
    film = tmp_path / "film.csv"
    _measured("legacy").table().to_csv(film, index=False)
    out = tmp_path / "sim.mcap"
    result = CliRunner().invoke(
        cli, ["simulate", "pa1", *[a for kv in FILM_START for a in ("--set", kv)], "--match", str(film), "--out", str(out), "--json"]
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    assert summary["match"]["matched"]["drogue_pitch_deg"] == pytest.approx(38.0, abs=1e-3)
    assert summary["bet_start"] == pytest.approx(13 * 3600 + 26.245)
    run = read_run(out)
    assert json.loads(run.metadata["match"]["matched"])["body_rates_deg_s"][2] == pytest.approx(90.0, abs=1e-2)
    import yaml

    attached = yaml.safe_load(run.attachments["scenario.yaml"])  # the matched scenario is what is attached
    assert attached["initial"]["drogue_pitch_deg"] == pytest.approx(38.0, abs=1e-3)
    text = CliRunner().invoke(cli, ["simulate", "pa1", "--set", FILM_START[0], "--match", str(film), "--out", str(out)])
    assert "start matched to" in text.output and "drogue pitch 45.00 -> 38.00 deg" in text.output
    dispersions = tmp_path / "d.yaml"
    dispersions.write_text("format: drogue.dispersions/1\nseed: 3\ndispersions:\n  initial.drogue_pitch_deg: {normal: 1.0}\n")
    mc = tmp_path / "mc.mcap"
    result = CliRunner().invoke(
        cli,
        ["simulate", "pa1", "--set", FILM_START[0], "--match", str(film), "--monte-carlo", "20", "--disperse", str(dispersions), "--out", str(mc)],
    )
    assert result.exit_code == 0, result.output
    median = read_angle_series(mc)
    assert median.kind == "monte_carlo" and median.bet_s[0] == pytest.approx(13 * 3600 + 26.245)
    assert abs(median.effective_pitch_deg[0] - _measured("legacy").effective_pitch_deg[0]) < 1.0  # dispersed around the matched start

"""The diagnosis, on measurements whose hidden effect is known (and held from it)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from click.testing import CliRunner

from drogue.angles import AngleSeries
from drogue.cli import cli
from drogue.diagnose import diagnose
from drogue.diagnose.effects import EFFECTS, GapContext, GapModel, changed_scenario
from drogue.errors import DrogueError
from drogue.runfile import read_run
from drogue.scenario import load_scenario
from drogue.simulate import simulate

FILM_START = ["initial.bet=13:00:26.245", "integration.duration_s=3.5"]


@pytest.fixture(scope="module")
def flight():
    """The nominal PA-1 flight from the film's first frame, its canopies spread +-6 deg in yaw (a cluster's)."""
    series = simulate(load_scenario("pa1", FILM_START), "legacy").series("nominal flight")
    return AngleSeries(series.bet_s, series.pitch_deg, series.yaw_deg + np.array([[6.0], [-6.0]]), series.chute_names, "sim.mcap", kind="simulated")


def _noise(rng, n, rho=0.9, sigma=0.01):
    e = np.empty(n)
    e[0] = rng.normal(0, sigma)
    for i in range(1, n):
        e[i] = rho * e[i - 1] + rng.normal(0, sigma * math.sqrt(1 - rho * rho))
    return e


def _context(flight, camera, vehicle, t) -> GapContext:
    """The effects' forward model's context at the BETs ``t``: the flight, the camera, the vehicle's attach points."""
    attach = np.array([c.attach_point_m for c in vehicle.chutes])
    return GapContext(t, 0 * t, 0 * t, flight, camera, attach, np.array([c.trailing_distance_m for c in vehicle.chutes]))


def _measured(flight, camera, vehicle, effect: str | None, params, seed: int = 0, every: int = 1) -> AngleSeries:
    """The flight as a tracker with the hidden effect would measure it: the effect's forward model, then tracker-like noise."""
    t = flight.bet_s[::every]
    context = _context(flight, camera, vehicle, t)
    active = [EFFECTS[effect]] if effect else []
    pitch, yaw = GapModel(context, active).predict(np.asarray(params if effect else [], float))
    rng = np.random.default_rng(seed)
    return AngleSeries(
        t, np.zeros((0, t.size)), np.zeros((0, t.size)), (), "film.mcap", pitch + _noise(rng, t.size), yaw + _noise(rng, t.size), "tracked"
    )


def test_a_measurement_without_an_effect_selects_nothing(flight, camera, vehicle):
    for seed in range(3):
        d = diagnose(_measured(flight, camera, vehicle, None, [], seed), flight, camera, vehicle)
        assert d.selected == [] and d.side == "none" and d.verdict.startswith("No gap beyond the measurement's noise")


@pytest.mark.parametrize(
    "effect, params, within, withheld_left",
    [
        # within: the parameters' largest error relative to the effect's size (measured: 0.34 %, 0.09 %, 2.3 %, 1.1 %, 0.06 %);
        # withheld_left: the withheld gap the effect leaves (measured: 0.020, 0.0051, 0.050, 0.23, 0.0066 of it)
        ("angle_bias", [0.7, -0.4], 0.005, 0.03),
        ("time_offset", [0.05], 0.0015, 0.008),
        ("camera_misalignment", [0.3, -0.2, 0.4], 0.035, 0.075),
        ("lens_distortion", [0.004], 0.017, 0.34),
        ("chute_averaging", [0.7], 0.001, 0.01),
    ],
)
def test_a_hidden_measurement_effect_is_named_first_and_its_size_recovered(flight, camera, vehicle, effect, params, within, withheld_left):
    d = diagnose(_measured(flight, camera, vehicle, effect, params), flight, camera, vehicle)
    assert d.selected and d.selected[0].name == effect and d.side == "measurement"
    fitted = [d.selected[0].params[k] for k in EFFECTS[effect].params]
    moved = np.abs(np.asarray(params) - np.asarray(EFFECTS[effect].start))
    assert np.all(np.abs(np.asarray(fitted) - params) <= within * moved)
    best = d.effects[0]
    assert best.name == effect and best.heldout_total_deg < withheld_left * best.heldout_before_total_deg
    assert f"on the measurement side: {effect} removes" in d.verdict and f"{effect} ({EFFECTS[effect].params[0]} " in d.verdict


def test_a_sparse_table_is_diagnosed_as_well(flight, camera, vehicle):
    # a sample every 0.1 s, 35 of them: a published table; the search's progress told as it goes, to its end
    seen = []
    d = diagnose(_measured(flight, camera, vehicle, "angle_bias", [0.8, 0.5], every=20), flight, camera, vehicle, progress=lambda *p: seen.append(p))
    assert seen[0][0] == 0 and seen[-1][0] == seen[-1][1] == d.sets_fitted and set(np.diff([p[0] for p in seen])) <= {0, 1}
    assert d.samples < 40 and [s.name for s in d.selected] == ["angle_bias"]
    assert d.selected[0].params["bias_pitch_deg"] == pytest.approx(0.8, abs=0.007)  # measured: 0.7956


def test_a_hidden_drogue_force_change_is_found_by_re_simulating(vehicle):
    # the drogues pull 15 % less than the scenario says: the measurement is that flight; the diagnosis is given
    # the scenario (started where the measurement starts, its start its own) and finds the drogue force, the start
    # standing (integrated at twice the default step: the same finding, for less)
    scenario = load_scenario("pa1", FILM_START + ["integration.step_s=0.04"])
    truth = simulate(changed_scenario(scenario, {"drogue_force": np.array([0.85])}), "legacy").series()
    rng = np.random.default_rng(3)
    n = truth.bet_s.size
    measured = AngleSeries(
        truth.bet_s,
        truth.pitch_deg,
        truth.yaw_deg,
        truth.chute_names,
        "film",
        truth.effective_pitch_deg + _noise(rng, n),
        truth.effective_yaw_deg + _noise(rng, n),
        "tracked",
    )
    reference = simulate(scenario, "legacy").series("sim")
    d = diagnose(measured, reference, vehicle=vehicle, scenario=scenario, candidates=["angle_bias", "time_offset", "drogue_force", "wind"], jobs=2)
    first = d.selected[0]
    assert first.effects == ("drogue_force",) and first.params["drogue_force_factor"] == pytest.approx(0.85, abs=0.01)
    assert d.side == "dynamics" and len(d.selected) == 1 and first.identifiable["drogue_force_factor"]
    # the verdict says what to set: both chutes' CdS scaled (20.4 m^2 x 0.85 = 17.3)
    assert "--set chutes.0.cds_m2=17.3" in d.verdict and "--set chutes.1.cds_m2=17.3" in d.verdict and "nan" not in d.verdict


def test_diagnosing_against_a_scenario_matches_its_start_flies_it_and_finds_the_hidden_force(vehicle):
    # the drogues pull 15 % less than the scenario says, and the film starts 0.245 s into its flight
    from drogue import api

    flown = simulate(changed_scenario(load_scenario("pa1", ["integration.duration_s=3.3"]), {"drogue_force": np.array([0.85])}), "legacy")
    on_film = slice(49, None)
    truth = flown.series()
    rng = np.random.default_rng(5)
    n = truth.bet_s[on_film].size
    noisy = (truth.effective_pitch_deg[on_film] + _noise(rng, n), truth.effective_yaw_deg[on_film] + _noise(rng, n))
    chutes = (truth.pitch_deg[:, on_film], truth.yaw_deg[:, on_film])
    measured = AngleSeries(truth.bet_s[on_film], *chutes, truth.chute_names, "film", *noisy, "tracked")
    d = api.diagnose_against_scenario(measured, load_scenario("pa1"), "legacy", vehicle=vehicle, candidates=["angle_bias", "drogue_force"], jobs=2)
    assert d.comparison.reference.source == "pa1 legacy (matched)" and d.context.scenario.bet_start_s == pytest.approx(measured.bet_s[0])
    # measured: 0.859 (the film's velocity carried there under the scenario's own drag, not the weaker one that flew it)
    assert [s.name for s in d.selected] == ["drogue_force"] and d.selected[0].params["drogue_force_factor"] == pytest.approx(0.85, abs=0.015)
    # the start matched on the film itself moves with a clock offset: said to be unseen, with what would show it
    assert [u["name"] for u in d.unseen] == ["time_offset"] and "A clock offset is unseen here" in d.verdict and "--trajectory" in d.verdict
    assert d.as_dict()["unseen"] == d.unseen and d.as_dict()["start_measurement"]["samples"] == 40


def test_a_gap_that_lives_in_half_a_second_is_reported_as_that_half_second(flight, camera, vehicle):
    measured = _measured(flight, camera, vehicle, None, [])
    t = measured.bet_s
    bump = np.where((t >= 46827.2) & (t <= 46827.7), 0.4 * np.sin(np.pi * (t - 46827.2) / 0.5) ** 2, 0.0)
    measured = AngleSeries(
        t, measured.pitch_deg, measured.yaw_deg, (), "film", measured.effective_pitch_deg + bump, measured.effective_yaw_deg, "tracked"
    )
    d = diagnose(measured, flight, camera, vehicle)
    pitch = [w for w in d.windows if w.axis == "pitch"]
    assert pitch and abs(pitch[0].t_start_s - 46827.2) < 0.15 and abs(pitch[0].t_end_s - 46827.7) < 0.15
    assert pitch[0].excess_deg > 0.1


def test_a_lens_error_shows_toward_the_frame_edges(flight, camera, vehicle):
    d = diagnose(_measured(flight, camera, vehicle, "lens_distortion", [0.006]), flight, camera, vehicle)
    radius = [c for c in d.covariates if c.name == "image_radius_px"]
    assert len(radius) == 2 and max(c.spearman for c in radius) > 0.4
    assert any("toward the frame's edges" in line for line in d.evidence)


def test_what_cannot_be_tried_says_why_and_bad_input_is_one_line(flight, camera, vehicle):
    d = diagnose(_measured(flight, camera, vehicle, "angle_bias", [0.5, 0.5]), flight)  # no calibration, no scenario
    reasons = {item["name"]: item["reason"] for item in d.not_tried}
    assert "calibration" in reasons["camera_misalignment"] and "scenario" in reasons["wind"] and "scenario" in reasons["legacy_alignment"]
    later = AngleSeries(flight.bet_s + 100, flight.pitch_deg, flight.yaw_deg, flight.chute_names, "later.csv")
    with pytest.raises(DrogueError, match="do not overlap in time"):
        diagnose(later, flight)
    with pytest.raises(DrogueError, match="unknown effect 'gremlins'"):
        diagnose(_measured(flight, camera, vehicle, None, []), flight, candidates=["gremlins"])


def test_diagnose_command_json_and_mcap(tmp_path, flight, camera, vehicle):
    measured_csv, reference_csv = tmp_path / "film.csv", tmp_path / "sim.csv"
    _measured(flight, camera, vehicle, "camera_misalignment", [0.2, 0.3, -0.4]).table().to_csv(measured_csv, index=False)
    flight.table().to_csv(reference_csv, index=False)
    calib = "calibration/pa1_camera.yaml"
    out = tmp_path / "diag.mcap"
    result = CliRunner().invoke(
        cli, ["diagnose", "--measured", str(measured_csv), "--reference", str(reference_csv), "--calib", calib, "--json", "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert set(data["axes"]["pitch"]) >= {"rms_deg", "bias_deg", "lag_s", "amplitude_ratio"}
    effect = data["effects"][0]
    assert effect["name"] == "camera_misalignment"
    assert set(effect) >= {
        "params",
        "param_sigmas",
        "rms_before_deg",
        "rms_after_deg",
        "heldout_rms_before_deg",
        "heldout_rms_after_deg",
        "aic_delta",
        "bic_delta",
    }
    assert set(effect["rms_after_deg"]) == {"pitch", "yaw"}
    assert [s["name"] for s in data["selected"]] == ["camera_misalignment"] and "mounting" in data["verdict"]
    assert isinstance(data["windows"], list) and data["covariates"]
    run = read_run(out)
    assert json.loads(run.attachments["diagnosis.json"])["verdict"] == data["verdict"]
    table = run.frame("/diagnose/residuals")
    assert np.nanmax(np.abs(table.pitch_residual_corrected_deg)) < 0.06 < np.nanmax(np.abs(table.pitch_residual_deg))
    assert "/diagnose/corrected_reference" in run.topics and "/diagnose/correction/1_camera_misalignment" in run.topics
    assert set(data["selected"][0]["heldout_removed_fraction"]) == {"pitch", "yaw"} and data["selected"][0]["heldout_removed_fraction"]["pitch"] > 0.5
    text = CliRunner().invoke(cli, ["diagnose", "--measured", str(measured_csv), "--reference", str(reference_csv), "--calib", calib])
    assert text.exit_code == 0 and "camera_misalignment" in text.output and "measurement side" in text.output
    missing = CliRunner().invoke(cli, ["diagnose", "--measured", str(measured_csv)])
    assert missing.exit_code == 1 and "--reference FILE, or --scenario S" in missing.output
    bet = tmp_path / "bet.csv"
    bet.write_text("time_s,altitude_m,velocity_east_m_s\n0,2700,1\n")
    alone = CliRunner().invoke(cli, ["diagnose", "--measured", str(measured_csv), "--reference", str(reference_csv), "--trajectory", str(bet)])
    assert alone.exit_code == 1 and "--trajectory goes with --scenario" in alone.output
    broken = CliRunner().invoke(cli, ["diagnose", "--measured", str(measured_csv), "--scenario", "pa1", "--trajectory", str(bet)])
    assert broken.exit_code == 1 and "bet.csv" in broken.output and len(broken.output.strip().splitlines()) == 1


def test_two_effects_at_once_are_both_found_by_joint_refits(flight, camera, vehicle):
    # a camera mounting error and a clock lag together: the rotation chosen first gives back what it had absorbed of the
    # lag once both are refitted together
    t = flight.bet_s
    context = _context(flight, camera, vehicle, t)
    truth = {"camera_misalignment": [0.3, -0.2, 0.4], "time_offset": [0.04]}
    pitch, yaw = GapModel(context, [EFFECTS[n] for n in truth]).predict(np.concatenate(list(truth.values())))
    rng = np.random.default_rng(7)
    measured = AngleSeries(
        t, np.zeros((0, t.size)), np.zeros((0, t.size)), (), "film", pitch + _noise(rng, t.size), yaw + _noise(rng, t.size), "tracked"
    )
    d = diagnose(measured, flight, camera, vehicle)
    assert sorted(s.name for s in d.selected) == sorted(truth)
    last = d.selected[-1]
    assert last.params["lag_s"] == pytest.approx(0.04, abs=0.002)  # measured: 0.0400
    assert [last.params[k] for k in EFFECTS["camera_misalignment"].params] == pytest.approx([0.3, -0.2, 0.4], abs=0.03)
    # every selected parameter has a finite sigma, and the verdict names both with what to do
    assert all(np.isfinite(last.param_sigmas[k]) for k in last.params) and "nan" not in d.verdict
    assert "mounting" in d.verdict and "sync" in d.verdict
    assert {a["effect"] for a in d.actions()} == set(truth)


def test_a_pair_that_a_greedy_path_missed_is_found_by_fitting_every_small_set():
    # a camera rotation and a chute weighting (0.73: about 2.8 deg of yaw) on a benchmark flight: a yaw bias alone
    # predicts the withheld data best, so forward selection took it first and the rotation beside it; every pair
    # fitted jointly, the weighting and the rotation predict to the noise and beat each of their subsets
    from drogue.campaign.blind_diagnosis import Case, run_case

    measuring = [name for name, effect in EFFECTS.items() if effect.side != "dynamics"]
    hidden = {"camera_misalignment": [0.1198, 0.3643, -0.1312], "chute_averaging": [0.7283]}
    case = run_case(Case(index=13, hidden=hidden, film=False, model="legacy"), seed=1, candidates=measuring)
    assert sorted(case.selected) == sorted(hidden) and sorted(case.alternatives[0]) == sorted(hidden)
    assert case.params["first_chute_weight"] == pytest.approx(0.7283, abs=0.003)  # measured: 0.7273
    assert [case.params[k] for k in EFFECTS["camera_misalignment"].params] == pytest.approx(hidden["camera_misalignment"], abs=0.02)


def test_a_systematic_within_the_noise_is_no_gap(flight, camera, vehicle):
    # an effect-free measurement carrying a 0.005 / -0.004 deg offset (half its noise): real for the tracker,
    # meaningless to a test engineer; nothing is selected
    measured = _measured(flight, camera, vehicle, "angle_bias", [0.005, -0.004], seed=4)
    d = diagnose(measured, flight, camera, vehicle)
    assert d.selected == [] and d.verdict.startswith("No gap beyond the measurement's noise")
    assert "within 1.5 times" in d.evidence[0]
    # the same offset at 20 times the noise is found
    d = diagnose(_measured(flight, camera, vehicle, "angle_bias", [0.2, -0.15], seed=4), flight, camera, vehicle)
    assert [s.name for s in d.selected] == ["angle_bias"]


@pytest.fixture(scope="module")
def windy():
    """A flight through a 3 m/s tailwind and a 4 m/s crosswind (toward the track's left) the scenario lacks, measured
    with tracker-like noise, and its best-estimated trajectory (ground velocity every 0.05 s, 0.1 m/s noise)."""
    from drogue.trajectory import Trajectory

    scenario = load_scenario("pa1", FILM_START + ["integration.step_s=0.04"])  # twice the default step: the same findings, for less
    truth = simulate(changed_scenario(scenario, {"wind": np.array([3.0, -4.0])}), "legacy")
    rng = np.random.default_rng(11)
    n = truth.bet_s.size
    measured = AngleSeries(
        truth.bet_s,
        np.zeros((0, n)),
        np.zeros((0, n)),
        (),
        "film",
        truth.effective_pitch_deg + _noise(rng, n),
        truth.effective_yaw_deg + _noise(rng, n),
        "tracked",
    )
    trajectory = Trajectory(
        truth.bet_s[::10], truth.position_m[2, ::10], truth.velocity_m_s[:, ::10] + rng.normal(0, 0.1, (3, n // 10 + 1)), "bet.csv"
    )
    return scenario, measured, trajectory, simulate(scenario, "legacy").series("sim")


def test_a_trajectory_makes_the_wind_identifiable(windy):
    from drogue.simulate.match import pinned_to_trajectory

    scenario, measured, trajectory, reference = windy
    d = diagnose(measured, reference, scenario=pinned_to_trajectory(scenario, trajectory), candidates=["wind"], trajectory=trajectory)
    wind = d.selected[-1]
    assert [s.name for s in d.selected] == ["wind"] and not any(k.startswith("wind") for k in wind.unidentified)
    assert wind.params["wind_along_track_m_s"] == pytest.approx(3.0, rel=0.02)  # measured: 0.6 %
    assert wind.params["wind_cross_track_m_s"] == pytest.approx(-4.0, rel=0.10)  # measured: 6 %
    assert "--set wind.velocity_m_s=" in d.verdict
    # without it, the crosswind is seen only through its square (its sign too): no value to apply, and what would pin it
    d = diagnose(measured, reference, scenario=scenario, candidates=["wind"])
    assert [s.name for s in d.selected] == ["wind"]
    assert {"wind_along_track_m_s", "wind_cross_track_m_s"} <= set(d.selected[-1].unidentified)
    assert "no value is given to apply" in d.verdict and "--trajectory" in d.verdict


def test_the_start_held_to_the_film_cannot_absorb_a_gap(sample_runs, camera, vehicle):
    # the bundled film moves as drogue synth's preset does, not as the pa1 scenario flies (4.5 deg apart). With the
    # start free, a drogue force with the start refitted matched the record in-sample (0.4 deg) and predicted its
    # halves only to 1.6 deg of 2.7; held to what the film's first frames show (within its sigmas), the start cannot
    # trade for the gap, the best set takes part of it (measured: 63 %), and what remains is said to be unexplained
    from conftest import first_seconds
    from drogue.runfile import read_angle_series
    from drogue.simulate.match import match_start

    measured = first_seconds(read_angle_series(sample_runs["run"]), 2.0)  # its first 2 s: less than one oscillation
    matched, _ = match_start(load_scenario("pa1", ["integration.step_s=0.04"]), measured, "legacy")  # twice the default step: for less
    d = diagnose(measured, simulate(matched, "legacy").series("pa1"), camera, vehicle, scenario=matched, candidates=["drogue_force"])
    start = d.context.start_measurement
    assert start.samples == 40 and start.sigmas[0] < 0.02 and start.sigmas[2] < 0.2  # deg, deg/s
    fit = d.selected[-1]
    held = d.model.start_rows(np.asarray(fit.x)) / start.weight_deg  # predicted minus measured, in sigmas
    assert np.all(np.abs(held) < 1.5)
    assert 1 - fit.heldout_total_deg / fit.heldout_before_total_deg < 0.8
    assert "no candidate explains: the reference does not move like the measurement" in d.verdict


def test_what_no_fit_uses_is_said_with_where_and_why():
    from types import SimpleNamespace

    from drogue.diagnose.diagnosis import left_out_text

    t = 46826.245 + np.arange(400) / 200
    usable = (t >= t[0] + 0.2) & (t <= t[-1] - 0.2)
    usable[200:203] = False
    lines = left_out_text(t, usable, SimpleNamespace(bet_start_s=t[0]))
    assert lines[0].startswith("the first 40 of 400 samples (BET 13:00:26.245..13:00:26.440) are in no fit: within 0.2 s of the simulation's start")
    assert lines[1].startswith("the last 40 of 400 samples") and "the reference does not reach 0.2 s beyond them" in lines[1]
    assert lines[2].startswith("3 samples inside the record")
    assert left_out_text(t, np.ones(400, bool), None) == []


def test_a_dependence_on_a_covariate_is_evidence_only_past_its_own_test(flight, camera, vehicle):
    """An angle bias leaves a residual of one size everywhere: no covariate passes its test and none is given as
    evidence, whatever rank correlation the noise on a smooth record shows (the bundled film's exact lens once read
    'grows toward the frame's edges (the lens)' at +0.65 on 3.6 effective samples)."""
    d = diagnose(_measured(flight, camera, vehicle, "angle_bias", [0.3, -0.2]), flight, camera, vehicle)
    assert d.covariates and not any(c.significant for c in d.covariates)
    assert all(c.effective_samples < d.samples for c in d.covariates)
    assert not any("residual grows" in line for line in d.evidence)

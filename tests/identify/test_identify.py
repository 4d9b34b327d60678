"""Output-error identification, on records whose scenario parameters are known (and held from the fit)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from drogue.angles import AngleSeries
from drogue.cli import cli
from drogue.errors import DrogueError
from drogue.identify.output_error import identify, parameter_bounds
from drogue.scenario import load_scenario
from drogue.simulate import simulate

# integrated at twice the default step (the records are flown with it too): the same fits, for half the time
FILM_START = ["initial.bet=13:00:26.245", "integration.duration_s=3.5", "integration.step_s=0.04"]
TRUTH = ["capsule.inertia_kg_m2.1=10030.0", "aero.cmq_factor=1.6", "initial.body_rates_deg_s=[2.0, 5.0, -3.0]"]
FREE = ["capsule.inertia_kg_m2.1", "aero.cmq_factor"]


def _table(overrides: list[str], every: int = 20, noise_deg: float = 0.05, seed: int = 1, start: list[str] = FILM_START) -> AngleSeries:
    """A flight with known parameters as a sparse table (every 0.1 s) with measurement noise."""
    flown = simulate(load_scenario("pa1", start + overrides), "legacy")
    rng = np.random.default_rng(seed)
    t = flown.bet_s[::every]
    return AngleSeries(
        t,
        np.zeros((0, t.size)),
        np.zeros((0, t.size)),
        (),
        "table.csv",
        flown.effective_pitch_deg[::every] + rng.normal(0, noise_deg, t.size),
        flown.effective_yaw_deg[::every] + rng.normal(0, noise_deg, t.size),
        "tracked",
    )


@pytest.fixture(scope="module")
def identified():
    return identify(load_scenario("pa1", FILM_START), _table(TRUTH), FREE)


def test_the_inertia_and_the_damping_factor_are_recovered_within_their_sigmas(identified):
    fitted, result = identified
    numbers = {n.key: n for n in result.numbers}
    # measured: 0.03 % and 5.5 %, 0.8 and 1.4 sigma
    for key, truth, within in (("capsule.inertia_kg_m2.1", 10030.0, 0.0005), ("aero.cmq_factor", 1.6, 0.08)):
        n = numbers[key]
        assert abs(n.value - truth) / truth < within and abs(n.value - truth) < 3 * n.sigma, (key, n)
    assert numbers["initial.body_rates_deg_s.1"].value == pytest.approx(5.0, abs=0.5)
    # from 5.3 deg before the fit to the measurement's noise (0.05 deg) after
    assert result.residual_rms_deg["before"]["pitch"] > 3 and result.residual_rms_deg["pitch"] < 0.07 and result.residual_rms_deg["yaw"] < 0.07
    assert max(f["rms_deg"] for f in result.fits) < 0.07  # both paths reach it here
    # the fitted scenario flies the fitted numbers, and says where they came from
    assert fitted.inertia_kg_m2[1] == pytest.approx(numbers["capsule.inertia_kg_m2.1"].value)
    assert "identified by output error" in fitted.raw["sources"]["aero.cmq_factor"]


def test_withheld_halves_show_the_fit_predicts(identified):
    _, result = identified
    w = result.withheld_rms_deg
    # fitted on one half, the other is predicted to within a few times the noise (0.06 and 0.11 deg here)
    assert w["second_half"] < 0.1 and w["first_half"] < 0.17
    assert w["second_half"] >= 0.8 * w["second_half_in_sample"] and w["first_half"] >= 0.8 * w["first_half_in_sample"]


def test_a_pair_the_record_cannot_separate_is_named(identified):
    _, result = identified
    # over 3.5 s the yaw rate and the roll move the drogues alike
    assert any("initial.roll_deg" in w and "cannot tell them apart" in w for w in result.warnings)
    assert np.allclose(result.correlation, result.correlation.T) and np.allclose(np.diag(result.correlation), 1.0)


def test_bounds_are_what_a_parameter_may_physically_be():
    assert parameter_bounds("aero.cmq_factor", 1.0) == (0.0, 5.0)
    assert parameter_bounds("chutes.0.cds_m2", 20.4) == pytest.approx((4.08, 102.0))
    assert parameter_bounds("capsule.inertia_kg_m2.1", 11800.0) == pytest.approx((2360.0, 59000.0))
    low, high = parameter_bounds("aero.moment_reference_point_body_m.2", 0.15)
    assert low == -np.inf and high == np.inf


def test_bad_free_keys_are_one_line_errors():
    scenario, record = load_scenario("pa1", FILM_START), _table([])
    with pytest.raises(DrogueError, match="--free initial.roll_deg: the start is always fitted"):
        identify(scenario, record, ["initial.roll_deg"])
    with pytest.raises(DrogueError, match="--free capsule.inertia_kg_m2.7: no such key in .*pa1.yaml"):
        identify(scenario, record, ["capsule.inertia_kg_m2.7"])
    with pytest.raises(DrogueError, match="--free aero.cm: not a number"):
        identify(scenario, record, ["aero.cm"])
    with pytest.raises(DrogueError, match="given twice"):
        identify(scenario, record, ["aero.cmq_factor", "aero.cmq_factor"])


def test_a_fit_that_needs_an_implausible_value_says_so():
    # the record's pitch inertia is 15 % below the scenario's, but only Cm_q is free: the best fit drives the
    # damping factor to its bound (0) to make up the period, a finding about the model, not a calibration
    short = [
        "initial.bet=13:00:26.245",
        "integration.duration_s=2.5",
        "integration.step_s=0.04",
    ]  # a shorter, coarser record: the same finding, for less
    _, result = identify(load_scenario("pa1", short), _table(TRUTH, start=short), ["aero.cmq_factor"])
    cmq = result.numbers[-1]
    assert cmq.at_bound and cmq.value == pytest.approx(0.0, abs=1e-3)
    assert any(w.startswith("aero.cmq_factor") and "at its bound" in w and "not a calibration" in w for w in result.warnings)


def test_identify_command_writes_a_scenario_that_flies_the_fit(tmp_path):
    table = _table(["aero.cmq_factor=1.6", "initial.body_rates_deg_s=[2.0, 5.0, -3.0]"])
    csv = tmp_path / "table.csv"
    table.table().to_csv(csv, index=False)
    out = tmp_path / "fitted.yaml"
    result = CliRunner().invoke(
        cli,
        [
            "identify",
            "--measured",
            str(csv),
            "--scenario",
            "pa1",
            "--set",
            "initial.bet=13:00:26.245",
            "--set",
            "integration.duration_s=3.5",
            "--set",
            "integration.step_s=0.04",
            "--free",
            "aero.cmq_factor",
            "--out",
            str(out),
            "--json",
        ],
    )
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output)
    fitted = {n["key"]: n for n in summary["numbers"]}
    assert fitted["aero.cmq_factor"]["value"] == pytest.approx(1.6, rel=0.15)
    again = load_scenario(out)  # reads back from wherever it is written
    assert again.aero_factors[3] == pytest.approx(fitted["aero.cmq_factor"]["value"])
    flown = simulate(again, "legacy")
    pitch = np.interp(table.bet_s, flown.bet_s, flown.effective_pitch_deg)
    assert np.sqrt(np.mean((pitch - table.effective_pitch_deg) ** 2)) == pytest.approx(summary["residual_rms_deg"]["pitch"], abs=0.02)
    bad = CliRunner().invoke(cli, ["identify", "--measured", str(csv), "--free", "capsule.nothing"])
    assert bad.exit_code != 0 and "--free capsule.nothing: no such key" in bad.output and "Traceback" not in bad.output


def test_the_reports_identification_section_shows_the_numbers_and_the_three_flights(identified, sample_runs, tmp_path):
    from drogue.report import build_report

    _, result = identified  # a record over the sample's BET (the section draws what the identification holds)
    report = build_report(sample_runs["run"], identification=result)
    assert "identification_overlay" in [f.name for f in report.figures]
    table = next(t for t in report.tables if t.name == "identified")
    assert list(table.frame.number)[-2:] == FREE and len(table.frame) == 8
    said = "After identification (2 numbers, capsule.inertia_kg_m2.1, aero.cmq_factor, fitted with the start"
    assert any(line.startswith(said) for line in report.headline)
    assert any(w.startswith("identification: initial.") for w in report.warnings)  # its warnings in words, not counted
    assert any(note.startswith("initial.") and "cannot tell them apart" in note for note in report.identification)
    # the flights drawn are the record's, the scenario's and the fitted one's, on the record's samples
    c = result.curves
    assert c["bet_s"].size == result.samples and np.sqrt(np.mean((c["fitted_pitch_deg"] - c["measured_pitch_deg"]) ** 2)) == pytest.approx(
        result.residual_rms_deg["pitch"]
    )
    # stored and read back (a run's reused stage): the same identification, the same section
    from drogue.identify import read_identification, write_identification

    write_identification(tmp_path / "identification.json", result)
    back = read_identification(tmp_path / "identification.json")
    assert back.as_dict() == result.as_dict() and all(np.array_equal(back.curves[k], v, equal_nan=True) for k, v in c.items())
    again = build_report(sample_runs["run"], identification=back)
    assert again.identification == report.identification and [t.name for t in again.tables] == [t.name for t in report.tables]
    (tmp_path / "bad.json").write_text('{"numbers": []}')
    with pytest.raises(DrogueError, match=r"bad.json: not a stored identification \(KeyError"):
        read_identification(tmp_path / "bad.json")
    # --report is of a tracked run: a table is refused before anything is fitted
    csv = tmp_path / "table.csv"
    _table([]).table().to_csv(csv, index=False)
    bad = CliRunner().invoke(cli, ["identify", "--measured", str(csv), "--free", "aero.cmq_factor", "--report", str(tmp_path / "r")])
    assert bad.exit_code != 0 and "not a tracked run" in bad.output and not (tmp_path / "r").exists()


def test_withheld_halves_far_worse_than_the_fit_there_say_to_diagnose():
    from drogue.identify.output_error import withheld_warning

    # the bundled 2 s film fitted with the drogue force free: 0.59 / 0.55 deg in-sample, 1.57 / 2.76 withheld
    poor = {"first_half": 1.57, "first_half_in_sample": 0.59, "second_half": 2.76, "second_half_in_sample": 0.55}
    (line,) = withheld_warning(poor, "out/pa1_sample.mcap")
    assert "does not predict its withheld halves: 1.570 / 2.760 deg against 0.590 / 0.550" in line
    assert "drogue diagnose --measured out/pa1_sample.mcap --scenario FITTED.yaml" in line
    # within the noise, or no worse than twice the fit there: nothing to say
    assert withheld_warning({"first_half": 0.06, "first_half_in_sample": 0.02, "second_half": 0.05, "second_half_in_sample": 0.02}, "x") == []
    assert withheld_warning({"first_half": 0.3, "first_half_in_sample": 0.2, "second_half": 0.35, "second_half_in_sample": 0.2}, "x") == []

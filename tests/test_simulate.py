"""The simulator against analytic cases, the paper's equations and claims, and bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from drogue.cli import cli
from drogue.errors import DrogueError
from drogue.runfile import ANGLES_SCHEMA, read_run
from drogue.scenario import Dispersion, disperse, load_scenario, read_scenario_dict, resolve_scenario_path, scenario_from_dict
from drogue.simulate import monte_carlo, oscillation_period_and_damping, quaternion_to_matrix, simulate, standard_density

FLAT = [0.0, 10.0, 20.0, 30.0, 40.0, 60.0, 90.0, 120.0, 150.0, 180.0]


def _raw(**sections) -> dict:
    raw = read_scenario_dict(resolve_scenario_path("pa1"))
    for key, value in sections.items():
        raw[key] = value if not isinstance(value, dict) else {**raw.get(key, {}), **value}
    return raw


def _aero(ca: float = 0.0) -> dict:
    zeros = [0.0] * len(FLAT)
    return {"moment_reference_point_body_m": [0.0, 0.0, 0.0], "total_aoa_deg": FLAT, "ca": [ca] * len(FLAT), "cn": zeros, "cm": zeros, "cmq": zeros}


def _axis_vehicle(tmp_path, arm_m: float = 1.6) -> str:
    """Two drogues attached on the symmetry axis (the paper's figures 1 and 2)."""
    chute = {
        "attach_point_body_m": [arm_m, 0.0, 0.0],
        "trailing_distance_m": 32.0,
        "inflated_diameter_m": 4.7,
        "vent_diameter_m": 0.55,
        "suspension_line_length_m": 7.0,
        "gores": 24,
    }
    path = tmp_path / "axis_vehicle.yaml"
    path.write_text(yaml.safe_dump({"format": "drogue.vehicle/1", "chutes": [{"name": "chute1", **chute}, {"name": "chute2", **chute}]}))
    return str(path)


@pytest.mark.parametrize("v0", [20.0, 120.0])
def test_vertical_fall_under_drag_follows_the_analytic_solution(v0):
    """Below the terminal velocity v_t = sqrt(2 m g / (rho S CA)): v = v_t tanh(g t / v_t + atanh(v0 / v_t));
    above it: v = v_t coth(g t / v_t + acoth(v0 / v_t))."""
    rho, g, m, S, ca = 1.1, 9.80665, 8500.0, 19.87, 1.2
    raw = _raw(
        aero=_aero(ca),
        environment={"density_kg_m3": rho, "gravity_m_s2": g},
        wind={"velocity_m_s": [0.0, 0.0, 0.0]},
        initial={"velocity_m_s": [0.0, 0.0, -v0], "drogue_pitch_deg": 0.0, "drogue_yaw_deg": 0.0, "body_rates_deg_s": [0, 0, 0]},
        integration={"step_s": 0.01, "duration_s": 6.0},
    )
    for chute in raw["chutes"]:
        chute["cds_m2"] = 1e-9  # drag alone: the capsule's
    result = simulate(scenario_from_dict(raw, "fall"), "legacy")
    v_t = math.sqrt(2 * m * g / (rho * S * ca))
    x = g * result.time_s / v_t
    expected = v_t * np.tanh(x + math.atanh(v0 / v_t)) if v0 < v_t else v_t / np.tanh(x + math.atanh(v_t / v0))
    np.testing.assert_allclose(-result.velocity_m_s[2], expected, rtol=1e-7)
    np.testing.assert_allclose(result.velocity_m_s[:2], 0.0, atol=1e-6)


def test_torque_free_rotation_conserves_angular_momentum_and_energy():
    raw = _raw(
        capsule={"inertia_kg_m2": [9000.0, 12000.0, 15000.0]},
        environment={"density_kg_m3": 0.0, "gravity_m_s2": 0.0},
        initial={"velocity_m_s": [0.0, 0.0, -10.0], "body_rates_deg_s": [20.0, 8.0, 30.0]},
        integration={"step_s": 0.002, "duration_s": 4.0, "output_rate_hz": 500.0},
    )
    result = simulate(scenario_from_dict(raw, "spin"), "legacy")
    inertia = np.array([9000.0, 12000.0, 15000.0])
    w = np.radians(result.body_rates_deg_s)  # (3, T)
    R = quaternion_to_matrix(result.quaternion.T)  # (T, 3, 3)
    momentum = np.einsum("tij,tj->ti", R, (inertia[:, None] * w).T)
    energy = 0.5 * np.sum(inertia[:, None] * w * w, axis=0)
    assert np.max(np.abs(momentum - momentum[0])) / np.linalg.norm(momentum[0]) < 1e-9
    assert np.max(np.abs(energy - energy[0])) / energy[0] < 1e-9
    assert np.ptp(w[1]) > 0.01  # it really tumbles (the intermediate axis), not a trivial spin


def _small_amplitude(tmp_path, model: str, cds: float = 20.0, speed: float = 60.0, rho: float = 1.0, arm: float = 1.6):
    """The linearized setting of equations 4 and 12: the CG's path held (a huge mass, no gravity)."""
    raw = _raw(
        vehicle_file=_axis_vehicle(tmp_path, arm),
        capsule={"mass_kg": 1e9},
        aero=_aero(),
        environment={"density_kg_m3": rho, "gravity_m_s2": 0.0},
        wind={"velocity_m_s": [0.0, 0.0, 0.0]},
        initial={"velocity_m_s": [0.0, 0.0, -speed], "drogue_pitch_deg": 2.0, "drogue_yaw_deg": 0.0, "body_rates_deg_s": [0, 0, 0]},
        integration={"step_s": 0.01, "duration_s": 8.0},
    )
    for chute in raw["chutes"]:
        chute["cds_m2"] = cds
    sc = scenario_from_dict(raw, "linear")
    return sc, simulate(sc, model)


@pytest.mark.parametrize("model", ["legacy", "equivalent", "two_body"])
def test_small_amplitude_frequency_and_damping_match_equations_4_and_12(tmp_path, model):
    sc, result = _small_amplitude(tmp_path, model)
    q = 0.5 * 1.0 * 60.0**2
    S, l, I, R = sc.reference_area_m2, sc.reference_length_m, sc.inertia_kg_m2[1], 1.6
    cm_alpha = 2 * (-20.0 * R / (S * l))  # equation 4, two chutes
    cm_q = 2 * (-2 * 20.0 * R**2 / (S * l**2))  # equation 12
    w_n = math.sqrt(-cm_alpha * q * S * l / I)
    zeta = -cm_q * q * S * l * l / (2 * 60.0) / (2 * I * w_n)
    period, damping = oscillation_period_and_damping(result.time_s, result.total_aoa_deg * np.sign(result.pitch_deg[0]))
    expected = 2 * math.pi / (w_n * math.sqrt(1 - zeta * zeta))
    if model == "two_body":
        # the paper's claim: the elastic two-body model damps less than the legacy premise (measured: 0.34 of it),
        # about the same static stiffness (the period measured 2.3 % shorter: the risers' stretch)
        assert damping < 0.5 * zeta
        assert period == pytest.approx(expected, rel=0.035)
        return
    assert period == pytest.approx(expected, rel=2e-4)  # measured: 7e-5
    assert damping == pytest.approx(zeta, rel=2e-3)  # measured: 1.3e-3


def test_cg_aligned_drag_adds_no_rate_damping(tmp_path):
    _, legacy = _small_amplitude(tmp_path, "legacy")
    _, aligned = _small_amplitude(tmp_path, "cg_aligned")
    period_l, zeta_l = oscillation_period_and_damping(legacy.time_s, legacy.pitch_deg[0])
    period_a, zeta_a = oscillation_period_and_damping(aligned.time_s, aligned.pitch_deg[0])
    assert abs(zeta_a) < 0.05 * zeta_l  # no measurable damping: the capsule here has none of its own
    assert period_a == pytest.approx(period_l, rel=0.03)  # the same static stiffness


def test_pa1_legacy_and_equivalent_agree_and_two_body_damps_less():
    sc = load_scenario("pa1")
    legacy, equivalent, two_body = simulate(sc, "legacy"), simulate(sc, "equivalent"), simulate(sc, "two_body")
    for c in range(len(sc.chutes)):
        for field in ("pitch_deg", "yaw_deg"):
            difference = getattr(legacy, field)[c] - getattr(equivalent, field)[c]
            assert np.sqrt(np.mean(difference**2)) < 0.5
    _, zeta_legacy = oscillation_period_and_damping(legacy.time_s, legacy.effective_pitch_deg)
    _, zeta_two_body = oscillation_period_and_damping(two_body.time_s, two_body.effective_pitch_deg)
    assert zeta_two_body < 0.7 * zeta_legacy
    # the flight's character: a 2.1 s period, almost two cycles in four seconds, coning within +-30 deg of yaw
    period, _ = oscillation_period_and_damping(legacy.time_s, legacy.effective_pitch_deg)
    assert 1.95 < period < 2.25
    assert 15 < np.ptp(legacy.effective_yaw_deg) / 2 < 32 and 15 < np.ptp(legacy.effective_pitch_deg) / 2 < 32
    assert legacy.bet_s[0] == pytest.approx(13 * 3600 + 26.0) and legacy.bet_s.size == 801  # 200 Hz, as the film


def test_drogue_angles_follow_the_tracker_convention():
    """Legacy: the drogue direction is -(v_attach - wind) in B, the force direction."""
    sc = load_scenario("pa1")
    result = simulate(sc, "legacy")
    force = result.chute_force_n[:, :, 100]  # (C, 3) in B
    for c in range(len(sc.chutes)):
        d = force[c] / np.linalg.norm(force[c])
        assert math.degrees(math.atan2(d[2], d[0])) == pytest.approx(result.pitch_deg[c, 100], abs=1e-9)
        assert math.degrees(math.atan2(d[1], d[0])) == pytest.approx(result.yaw_deg[c, 100], abs=1e-9)
    # at the start the airflow is where the scenario says the drogues point
    assert result.effective_pitch_deg[0] == pytest.approx(sc.drogue_pitch_deg, abs=0.5)


def test_halving_the_step_changes_nothing_that_matters():
    coarse = simulate(load_scenario("pa1"), "two_body")
    fine = simulate(load_scenario("pa1", ["integration.step_s=0.01"]), "two_body")
    assert np.max(np.abs(coarse.pitch_deg - fine.pitch_deg)) < 1e-4  # measured 6.3e-5 deg
    assert np.max(np.abs(coarse.yaw_deg - fine.yaw_deg)) < 1e-4  # measured 5.4e-5 deg


def test_standard_atmosphere():
    assert standard_density(0.0) == pytest.approx(1.225)
    assert standard_density(2000.0) == pytest.approx(1.00649, rel=1e-4)  # US Standard Atmosphere 1976 tables
    assert standard_density(np.array([5000.0]))[0] == pytest.approx(0.736116, rel=1e-4)


def test_inflation_schedule_and_gust_change_the_flight():
    base = simulate(load_scenario("pa1"), "legacy")
    reefed = simulate(
        load_scenario(
            "pa1",
            ["chutes.0.cds_fraction_schedule=[[0, 0.3], [1, 0.3], [1.5, 1.0]]", "chutes.1.cds_fraction_schedule=[[0, 0.3], [1, 0.3], [1.5, 1.0]]"],
        ),
        "legacy",
    )
    force = np.linalg.norm(reefed.chute_force_n, axis=1) / np.linalg.norm(base.chute_force_n, axis=1)
    assert 0.25 < force[0, 100] < 0.35 and force[0, -1] > 0.9  # 30 % until 1 s, then opening fully
    gust = simulate(load_scenario("pa1", ["wind.gust={start_s: 1.0, duration_s: 1.0, velocity_m_s: [0, 15, 0]}"]), "legacy")
    before = gust.time_s < 1.0
    # identical before the gust (to the output splines' reach across the gust's start)
    np.testing.assert_allclose(gust.effective_pitch_deg[before], base.effective_pitch_deg[before], atol=0.01)
    assert np.max(np.abs(gust.effective_yaw_deg - base.effective_yaw_deg)) > 1.0


def test_a_diverging_run_stops_at_its_step_and_writes_nothing(tmp_path):
    bad = ["aero.cmq=[4000, 4000, 4000, 4000, 4000, 4000, 4000, 4000, 4000, 4000]"]
    with pytest.raises(DrogueError, match=r"the legacy run diverged at step \d+ \(t = [\d.]+ s\): .*nothing was written"):
        simulate(load_scenario("pa1", bad), "legacy")
    out = tmp_path / "sim.mcap"
    result = CliRunner().invoke(cli, ["simulate", "pa1", "--out", str(out), "--set", bad[0]])
    assert result.exit_code != 0 and "diverged at step" in result.output and not out.exists()


def test_monte_carlo_is_the_single_run_vectorized_and_flags_diverged_runs():
    sc = load_scenario("pa1")
    runs = disperse(sc, [Dispersion("chutes.0.cds_m2", "normal", 2.0), Dispersion("initial.body_rates_deg_s.1", "uniform", -20, 20)], 4, 1)
    for model in ("legacy", "two_body"):
        mc = monte_carlo(runs, model)
        for k in (0, 3):
            one = simulate(runs[k], model)
            np.testing.assert_allclose(mc.fields["pitch_deg"][k], one.pitch_deg, atol=1e-9)
            np.testing.assert_allclose(mc.fields["effective_yaw_deg"][k], one.effective_yaw_deg, atol=1e-9)
    assert mc.fields["pitch_deg"].shape == (4, 2, 801) and mc.percentiles("effective_pitch_deg").shape == (3, 801)
    assert {"period_s", "damping_ratio", "pitch_min_deg", "yaw_max_deg", "total_aoa_max_deg"} <= set(mc.summary.columns)
    # a run whose capsule is violently unstable diverges; the others are kept
    mc = monte_carlo([sc, load_scenario("pa1", ["aero.cmq_factor=20000"]), load_scenario("pa1", ["chutes.1.cds_m2=18"])], "legacy")
    assert list(mc.diverged) == [1] and "diverged at step" in mc.diverged[1]
    assert np.all(np.isnan(mc.fields["effective_pitch_deg"][1, -10:]))
    assert np.all(np.isfinite(mc.fields["effective_pitch_deg"][[0, 2]]))
    np.testing.assert_allclose(mc.fields["pitch_deg"][0], simulate(sc, "legacy").pitch_deg, atol=1e-9)
    assert bool(mc.summary.diverged[1]) and np.isfinite(mc.summary.period_s[0])
    with pytest.raises(DrogueError, match=r"Monte Carlo: all 2 legacy runs diverged \(run 0: diverged at step \d+"):
        monte_carlo([load_scenario("pa1", ["aero.cmq_factor=20000"])] * 2, "legacy")


def test_runs_with_their_own_aero_tables_fly_together_as_alone():
    # the diagnosis's Cm_q candidate changes the table itself: each run of a batch reads its own
    sc = load_scenario("pa1")
    runs = [
        sc,
        load_scenario("pa1", ["aero.cmq=[0.1, 0.0, -0.1, -0.15, -0.2, -0.25, -0.25, -0.2, -0.1, 0.0]"]),
        load_scenario("pa1", ["aero.cm=[0.0, -0.03, -0.05, -0.07, -0.09, -0.12, -0.1, -0.06, -0.02, 0.0]"]),
    ]
    mc = monte_carlo(runs, "legacy")
    for k, run in enumerate(runs):
        np.testing.assert_allclose(mc.fields["effective_pitch_deg"][k], simulate(run, "legacy").effective_pitch_deg, atol=1e-9)
    assert np.ptp(mc.fields["effective_pitch_deg"][:, -1]) > 0.1  # and the tables do differ in flight
    with pytest.raises(DrogueError, match="share the aero tables' angles of attack"):
        monte_carlo([sc, load_scenario("pa1", ["aero.total_aoa_deg=[0, 10, 20, 30, 45, 60, 90, 120, 150, 180]"])], "legacy")


def test_simulate_command_writes_a_run_file_the_tracker_tools_read(tmp_path):
    out = tmp_path / "sim.mcap"
    result = CliRunner().invoke(cli, ["simulate", "pa1", "--model", "equivalent", "--out", str(out), "--csv", "--json"])
    assert result.exit_code == 0, result.output
    run = read_run(out)
    assert run.status == "complete" and run.topics_with_schema(ANGLES_SCHEMA) == ["/drogue/angles"]
    angles = run.frame("/drogue/angles")
    assert len(angles) == 801 and {"pitch_deg", "yaw_deg", "chute1_pitch_deg", "chute2_yaw_deg"} <= set(angles.columns)
    state = run.frame("/sim/state")
    assert {"total_aoa_deg", "body_rate_q_deg_s", "dynamic_pressure_pa", "chute1_force_x_n", "position_up_m"} <= set(state.columns)
    assert {"scenario.yaml", "vehicle.yaml"} <= set(run.attachments)
    assert (tmp_path / "sim_angles.csv").read_text().startswith("time_s,pitch_deg,yaw_deg")
    disp = tmp_path / "d.yaml"
    disp.write_text(yaml.safe_dump({"format": "drogue.dispersions/1", "seed": 1, "dispersions": {"chutes.0.cds_m2": {"normal": 1.0}}}))
    mc_out = tmp_path / "mc.mcap"
    result = CliRunner().invoke(cli, ["simulate", "pa1", "--monte-carlo", "20", "--disperse", str(disp), "--out", str(mc_out), "--csv"])
    assert result.exit_code == 0, result.output
    bands = read_run(mc_out).frame("/monte_carlo/bands")
    assert len(bands) == 801 and np.all(bands.pitch_deg_p5 <= bands.pitch_deg_p95)
    assert (tmp_path / "mc_summary.csv").exists()
    result = CliRunner().invoke(cli, ["simulate", "pa1", "--disperse", str(disp), "--out", str(mc_out)])
    assert result.exit_code == 1 and "--monte-carlo N: the number of runs, N > 0" in result.output
    from drogue.scenario import scenario_dir

    plain = tmp_path / "plain.yaml"  # a scenario that names no default dispersions
    plain.write_text("".join(line for line in (scenario_dir() / "pa1.yaml").read_text().splitlines(True) if not line.startswith("dispersions_file:")))
    result = CliRunner().invoke(cli, ["simulate", str(plain), "--monte-carlo", "5", "--out", str(tmp_path / "x.mcap")])
    assert result.exit_code == 1 and f"{plain}: names no dispersions_file: give --disperse FILE with --monte-carlo" in result.output


def test_period_and_damping_of_a_known_decaying_oscillation():
    t = np.arange(0, 6, 0.005)
    w_n, zeta = 2.0, 0.1
    y = 3 + 0.4 * t + 10 * np.exp(-zeta * w_n * t) * np.cos(w_n * math.sqrt(1 - zeta**2) * t + 0.3)
    period = 2 * math.pi / (w_n * math.sqrt(1 - zeta**2))
    fitted = oscillation_period_and_damping(t, y)
    assert fitted[0] == pytest.approx(period, rel=1e-6) and fitted[1] == pytest.approx(zeta, rel=1e-4)
    quick = oscillation_period_and_damping(t, y, refine=False)  # the Monte Carlo summaries' estimate
    assert quick[0] == pytest.approx(period, rel=0.01) and quick[1] == pytest.approx(zeta, rel=0.2)
    assert all(math.isnan(v) for v in oscillation_period_and_damping(t, 0.5 * t))


def test_a_simulated_run_reads_the_same_in_the_independent_typescript_reader(tmp_path):
    from conftest import assert_independent_reader_agrees
    from drogue.runfile import provenance
    from drogue.simulate import write_sim_run

    sc = load_scenario("pa1")
    path = tmp_path / "sim.mcap"
    write_sim_run(path, simulate(sc, "two_body"), sc, provenance())
    theirs = assert_independent_reader_agrees(path)  # counts, schemas, metadata and decoded values alike
    ours = read_run(path)
    counts = {t: i.message_count for t, i in ours.topics.items()}
    assert {t: v["count"] for t, v in theirs["topics"].items()} == counts == {"/drogue/angles": 801, "/sim/state": 801, "/sim/canopy": 801}
    assert theirs["json_errors"] == 0 and sorted(theirs["attachments"]) == ["scenario.yaml", "vehicle.yaml"]
    assert "simulation" in theirs["metadata"]


def test_the_two_body_canopy_hangs_on_its_riser_and_the_legacy_ones_at_the_trailing_distance():
    from drogue.angles import angles_to_direction
    from drogue.calibration import load_camera
    from drogue.simulate import canopy_table

    sc, camera = load_scenario("pa1"), load_camera()
    two_body = simulate(sc, "two_body")
    table = canopy_table(two_body, sc, camera)
    for c, chute in enumerate(sc.chutes):
        length = table[f"{chute.name}_riser_length_m"].to_numpy()
        # the initial state stretches each riser to the trailing distance; the drag falls with the speed, the riser shortens
        assert length[0] == pytest.approx(chute.trailing_distance_m, abs=1e-9) and length[-1] < length[0] - 0.5
        # Hooke's law on the output: tension = k (length - rest) + c d(length)/dt, the rest length from the first sample
        tension = two_body.riser_tension_n[c]
        rest = length[0] - tension[0] / chute.riser_stiffness_n_per_m
        rate = np.gradient(length, two_body.time_s)
        hooke = chute.riser_stiffness_n_per_m * (length - rest) + chute.riser_damping_n_s_per_m * rate
        assert np.abs(hooke - tension)[5:-5].max() < 0.01 * tension.max()
        assert table[f"{chute.name}_pull_from_riser_deg"].max() < 1e-3  # the pull lies along the riser (to the resampling)
        lean = table[f"{chute.name}_axis_from_riser_deg"].to_numpy()
        assert lean[0] < 1e-3 and 0.5 < lean.max() < 3  # the canopy's own airflow turns it off the riser as it swings
        # the camera's range from the vent's place: attach point + length along the riser
        vent = chute.attach_point_m + length[:, None] * angles_to_direction(two_body.pitch_deg[c], two_body.yaw_deg[c])
        expected = np.linalg.norm(vent - camera.require_mounting().position_m, axis=1)
        assert np.allclose(table[f"{chute.name}_range_m"], expected, atol=1e-9)
    legacy = canopy_table(simulate(sc, "legacy"), sc)
    assert "chute1_range_m" not in legacy.columns  # no camera, no range
    for chute in sc.chutes:
        assert np.all(legacy[f"{chute.name}_riser_length_m"] == chute.trailing_distance_m)
        assert legacy[f"{chute.name}_axis_from_riser_deg"].max() < 1e-3 and legacy[f"{chute.name}_pull_from_riser_deg"].max() < 1e-3


def test_a_riser_aligned_to_the_legacy_direction_pulls_off_its_own_line():
    from drogue.simulate import canopy_table

    sc = load_scenario("pa1", ["chutes.0.legacy_alignment=1.0"])
    table = canopy_table(simulate(sc, "two_body"), sc)
    assert table["chute1_pull_from_riser_deg"].max() > 0.5  # the Apollo premise: the pull along the attach point's airflow
    assert table["chute2_pull_from_riser_deg"].max() < 1e-3


def test_simulate_writes_the_canopies_as_a_table_and_a_topic(tmp_path):
    out = tmp_path / "sim.mcap"
    result = CliRunner().invoke(cli, ["simulate", "pa1", "--model", "two_body", "--out", str(out), "--csv"])
    assert result.exit_code == 0, result.output
    import pandas as pd

    table = pd.read_csv(tmp_path / "sim_canopy.csv")
    assert {"chute1_range_m", "chute2_riser_length_m", "chute1_axis_pitch_deg", "chute2_pull_from_riser_deg"} <= set(table.columns)
    from drogue.runfile import read_canopy_series

    series = read_canopy_series(out)
    assert series.kind == "simulated" and series.chute_names == ("chute1", "chute2")
    assert np.allclose(series.quantities["range_m"][0], table["chute1_range_m"], atol=1e-5)
    bad = CliRunner().invoke(cli, ["simulate", "pa1", "--out", str(tmp_path / "x.mcap"), "--calib", str(tmp_path / "none.yaml")])
    assert bad.exit_code == 1 and "none.yaml" in bad.output and not (tmp_path / "x.mcap").exists()

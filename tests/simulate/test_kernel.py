"""The compiled kernel against the pure-Python oracle (the simulator before it was compiled), its layout, and
where it compiles."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from drogue.scenario import Dispersion, disperse, load_scenario
from drogue.simulate import monte_carlo, simulate

sys.path.insert(0, str(Path(__file__).parent))
import oracle  # noqa: E402

from drogue.simulate import batch, kernel  # noqa: E402

#: Scenario changes that reach every branch of the equations: the wind profile, a gust, an inflation schedule, a
#: constant density, the two-body legacy alignment; a step whose samples fall between steps (0.03 s at 200 Hz),
#: a step at the output rate (no resampling), runs of 3 and 4 steps (the spline's parabola and its smallest system).
VARIANTS = {
    "pa1": [],
    "wind profile, gust, inflation": [
        "wind.profile=[[0, 2, 1], [2000, 6, -3], [4000, 9, -5]]",
        "wind.gust={start_s: 1.0, duration_s: 1.0, velocity_m_s: [0, 15, 3]}",
        "chutes.0.cds_fraction_schedule=[[0, 0.3], [1, 0.3], [1.5, 1.0]]",
    ],
    "constant density, legacy alignment": ["environment.density_kg_m3=1.1", "chutes.0.legacy_alignment=0.5", "chutes.1.legacy_alignment=1.0"],
    "samples between steps": ["integration.step_s=0.03"],
    "samples at the steps": ["integration.step_s=0.005"],
    "three steps": ["integration.duration_s=0.06"],
    "two steps": ["integration.duration_s=0.04"],
}


def _worst(ours: dict, reference: dict, model: str) -> dict[str, float]:
    """Per field: the largest difference, in degrees for angles, relative to the field's largest value else."""
    worst = {}
    for name, expected in reference.items():
        if name == "riser_tension_n" and model != "two_body":
            assert np.isnan(ours[name]).all()
            continue
        scale = 1.0 if name.endswith("_deg") else float(np.max(np.abs(expected)))
        worst[name] = float(np.max(np.abs(ours[name] - expected))) / scale
    return worst


@pytest.mark.parametrize("variant", list(VARIANTS))
def test_every_model_flies_as_the_oracle_to_1e9(variant):
    sc = load_scenario("pa1", VARIANTS[variant])
    for model in oracle.MODELS:  # a model added since has no oracle: its own tests hold it
        expected, failures = oracle.fly([sc], model)
        assert not failures
        flown = batch.fly_scenarios([sc], model)
        worst = _worst(flown.fields, expected, model)
        assert max(worst.values()) < 1e-9, (model, {k: v for k, v in worst.items() if v >= 1e-9})  # measured: 3e-12


def test_a_batch_is_its_runs_alone_and_the_oracles_lockstep():
    sc = load_scenario("pa1")
    spread = [
        Dispersion("chutes.0.cds_m2", "normal", 2.0),
        Dispersion("wind.velocity_m_s.0", "normal", 3.0),
        Dispersion("aero.cmq_factor", "uniform", -0.5, 0.5),
    ]
    runs = disperse(sc, spread, 24, 3)
    for model in ("legacy", "two_body"):
        expected, _ = oracle.fly(runs, model)
        together = batch.fly_scenarios(runs, model, threads=2)  # 24 runs over 2 threads
        assert max(_worst(together.fields, expected, model).values()) < 1e-9
        alone = batch.fly_scenarios(runs[5:6], model, threads=1)
        for name, values in alone.fields.items():
            np.testing.assert_array_equal(values[0], together.fields[name][5])  # to the bit: a run's numbers are its own


def test_a_diverged_run_keeps_its_flown_steps_and_is_nan_after():
    runs = [load_scenario("pa1"), load_scenario("pa1", ["aero.cmq_factor=2000"])]
    flown = batch.fly_scenarios(runs, "legacy")
    expected, failures = oracle.fly(runs, "legacy")
    assert flown.diverged == failures == {1: "diverged at step 7 (t = 0.140 s): the attitude quaternion's norm reached 1.17"}
    pitch = flown.fields["effective_pitch_deg"][1]
    kept = np.isfinite(pitch)
    assert kept[:25].all() and not kept[25:].any()  # the samples up to step 6 (t = 0.12 s), none after
    # at the steps both are the flown values (between them the oracle's spline bends toward its zero-filled NaNs)
    np.testing.assert_allclose(pitch[:25:4], expected["effective_pitch_deg"][1, :25:4], rtol=0, atol=1e-9)
    np.testing.assert_array_equal(flown.fields["pitch_deg"][0], simulate(runs[0], "legacy").pitch_deg)


def test_each_scenario_number_sits_in_its_kernel_column():
    sc = load_scenario("pa1", ["wind.gust={start_s: 1.0, duration_s: 2.0, velocity_m_s: [1, 2, 3]}", "environment.density_kg_m3=1.05"])
    row = batch.pack([sc]).parameters[0]
    assert row.size == kernel.CHUTES + kernel.CHUTE_COLUMNS * len(sc.chutes)
    expect = {
        kernel.MASS: sc.mass_kg,
        kernel.INERTIA + 2: sc.inertia_kg_m2[2],
        kernel.AREA: sc.reference_area_m2,
        kernel.LENGTH: sc.reference_length_m,
        kernel.MRP + 1: sc.aero.moment_reference_point_m[1],
        kernel.FACTORS + 3: sc.aero_factors[3],
        kernel.GRAVITY: sc.gravity_m_s2,
        kernel.DENSITY: 1.05,
        kernel.WIND + 1: sc.wind_m_s[1],
        kernel.GUST + 1: 2.0,
        kernel.GUST + 4: 3.0,
        kernel.ALTITUDE: sc.altitude_m,
        kernel.VELOCITY + 2: sc.velocity_m_s[2],
        kernel.ATTITUDE + 1: sc.drogue_yaw_deg,
        kernel.RATES + 1: sc.body_rates_rad_s[1],
    }
    second = kernel.CHUTES + kernel.CHUTE_COLUMNS
    chute = sc.chutes[1]
    expect |= {
        second + kernel.ATTACH + 2: chute.attach_point_m[2],
        second + kernel.CDS: chute.cds_m2,
        second + kernel.STIFFNESS: chute.riser_stiffness_n_per_m,
        second + kernel.TRAIL: chute.trailing_distance_m,
        second + kernel.ALIGN: chute.legacy_alignment,
    }
    for column, value in expect.items():
        assert row[column] == value, column
    assert np.isnan(batch.pack([load_scenario("pa1")]).parameters[0, kernel.GUST])  # no gust
    fields = batch.output_fields(2)
    assert [f.name for f in fields][:3] == ["pitch_deg", "yaw_deg", "effective_pitch_deg"] and sum(f.size for f in fields) == 38


def test_runs_whose_tables_differ_in_shape_are_refused():
    sc = load_scenario("pa1")
    with pytest.raises(Exception, match="share the wind profile's and the inflation schedules' rows"):
        monte_carlo([sc, load_scenario("pa1", ["wind.profile=[[0, 2, 1], [4000, 9, -5]]"])], "legacy")


def test_the_spline_is_scipys_not_a_knot_cubic():
    from scipy.interpolate import CubicSpline

    rng = np.random.default_rng(4)
    h = 0.02
    for n in (2, 3, 4, 5, 30):
        y = rng.normal(size=(n, 3))
        grid = batch.output_grid(h, (n - 1) * h, 200.0)
        out = np.empty((3, grid.time_s.size))
        kernel.resample(y.copy(), n, h, grid.interval, grid.basis, grid.time_s, np.empty((2, n)), np.empty((n, 3)), out)
        t = np.arange(n) * h
        expected = CubicSpline(t, y, axis=0)(grid.time_s).T if n > 2 else np.array([np.interp(grid.time_s, t, col) for col in y.T])
        np.testing.assert_allclose(out, expected, atol=1e-12)


def test_importing_drogue_compiles_nothing_and_a_second_process_loads_the_kernel_from_its_cache():
    simulate(load_scenario("pa1"))  # compiled (or loaded) here
    code = (
        "import sys, drogue.api, drogue.cli\n"
        "assert 'numba' not in sys.modules, 'numba imported with drogue'\n"
        "from drogue.scenario import load_scenario\n"
        "from drogue.simulate import simulate, kernel\n"
        "simulate(load_scenario('pa1'))\n"
        "print(sum(kernel.fly_runs.stats.cache_hits.values()), sum(kernel.fly_runs.stats.cache_misses.values()))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    hits, misses = done.stdout.split()[-2:]
    assert (hits, misses) == ("1", "0"), done.stdout  # loaded, not compiled


def test_a_batch_keeps_only_the_fields_asked_for_with_the_same_numbers():
    from drogue.errors import DrogueError
    from drogue.simulate import MONTE_CARLO_FIELDS

    runs = disperse(load_scenario("pa1"), [Dispersion("chutes.0.cds_m2", "normal", 2.0)], 3, 1)
    whole = monte_carlo(runs, "two_body")
    some = monte_carlo(runs, "two_body", fields=("quaternion", "effective_yaw_deg", "canopy_axis_b"))
    assert set(some.fields) == {"quaternion", "effective_yaw_deg", "canopy_axis_b"}
    for name, values in some.fields.items():
        np.testing.assert_array_equal(values, whole.fields[name])  # unit vectors normalized alike
    with pytest.raises(DrogueError, match="summary: the runs were flown without effective_pitch_deg"):
        some.summary  # noqa: B018
    assert monte_carlo(runs, "legacy", fields=MONTE_CARLO_FIELDS).summary.shape[0] == 3
    with pytest.raises(DrogueError, match="fields pitch: not simulated outputs"):
        monte_carlo(runs, "legacy", fields=("pitch",))

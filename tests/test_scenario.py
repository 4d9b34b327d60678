"""Scenario files: the shipped PA-1 scenario, validation messages, --set overrides, dispersions."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from drogue.errors import DrogueError
from drogue.scenario import apply_overrides, disperse, load_scenario, read_dispersions, read_scenario_dict, resolve_scenario_path


def test_shipped_pa1_scenario_takes_its_geometry_from_the_vehicle_file(vehicle):
    sc = load_scenario("pa1")
    assert [c.name for c in sc.chutes] == [c.name for c in vehicle.chutes]
    for chute, geometry in zip(sc.chutes, vehicle.chutes):
        np.testing.assert_allclose(chute.attach_point_m, geometry.attach_point_m)
        assert chute.attach_arm_m == pytest.approx(np.linalg.norm(geometry.attach_point_m))  # equations 1-12's R
        assert chute.trailing_distance_m == geometry.trailing_distance_m  # equations 13-18's R
    assert 8000 < sc.mass_kg < 9000 and sc.reference_length_m == pytest.approx(5.03)
    assert sc.reference_area_m2 == pytest.approx(np.pi * 5.03**2 / 4, rel=1e-3)
    assert sc.bet_start_s == pytest.approx(13 * 3600 + 26.0)
    # every section of the shipped file says where its numbers come from
    raw = read_scenario_dict(resolve_scenario_path("pa1"))
    for key in ("capsule.mass_kg", "capsule.inertia_kg_m2", "aero", "chutes.cds_m2", "initial", "wind"):
        assert key in raw["sources"]


def _write(tmp_path, raw: dict, name: str = "s.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize(
    ("change", "message"),
    [
        (lambda r: r["capsule"].update(mass_kg=-1), r"s\.yaml: field 'capsule\.mass_kg': .*greater than 0"),
        (lambda r: r["capsule"].update(inertia_kg_m2=[1.0, 2.0]), r"field 'capsule\.inertia_kg_m2': must be 3 numbers"),
        (lambda r: r["aero"].update(cm=[0.0, 1.0]), r"field 'aero': .*cm has 2 values, total_aoa_deg has 10"),
        (lambda r: r["aero"].update(total_aoa_deg=[0.0, 10.0, 5.0] + [20.0] * 7), r"field 'aero': .*increasing"),
        (lambda r: r["chutes"][0].update(name="chute9"), r"field 'chutes\.0\.name': 'chute9' is not a chute of .*pa1_vehicle\.yaml"),
        (lambda r: r["chutes"][1].update(cds_fraction_schedule=[[0.0, 0.5]]), r"field 'chutes\.1\.cds_fraction_schedule': must be at least 2 rows"),
        (lambda r: r["initial"].update(bet="noon"), r"field 'initial\.bet': .*not a clock time"),
        (lambda r: r["initial"].update(velocity_m_s=[0.0, 0.0, 0.0]), r"field 'initial\.velocity_m_s': must not be zero"),
        (lambda r: r["integration"].update(step_s=0.5), r"field 'integration\.step_s'"),
        (lambda r: r.update(colour="red"), r"field 'colour': Extra inputs are not permitted"),
        (lambda r: r.update(vehicle_file="nowhere.yaml"), r"field 'vehicle_file': .*nowhere\.yaml: vehicle file not found"),
    ],
)
def test_a_bad_scenario_is_one_line_naming_the_file_and_the_key(tmp_path, change, message):
    raw = read_scenario_dict(resolve_scenario_path("pa1"))
    change(raw)
    with pytest.raises(DrogueError, match=message) as info:
        load_scenario(_write(tmp_path, raw))
    assert "\n" not in str(info.value)


def test_set_overrides_any_key_and_refuses_unknown_ones(tmp_path):
    sc = load_scenario(
        "pa1", ["chutes.0.cds_m2=18.5", "initial.body_rates_deg_s=[1, 2, 3]", "wind.gust={start_s: 1, duration_s: 0.5, velocity_m_s: [5, 0, 0]}"]
    )
    assert sc.chutes[0].cds_m2 == 18.5 and sc.chutes[1].cds_m2 == 20.4
    np.testing.assert_allclose(np.degrees(sc.body_rates_rad_s), [1, 2, 3])
    assert sc.gust[0] == 1.0
    with pytest.raises(DrogueError, match=r"--set chutes\.5\.cds_m2: 'chutes\.5' is not an index of a 2-element list"):
        load_scenario("pa1", ["chutes.5.cds_m2=1"])
    with pytest.raises(DrogueError, match=r"--set engine\.thrust: no section 'engine'"):
        load_scenario("pa1", ["engine.thrust=1"])
    with pytest.raises(DrogueError, match=r"--set 'mass': expected key=value"):
        apply_overrides({}, ["mass"])
    with pytest.raises(DrogueError, match=r"^--set chutes\.0\.cdss=3: scenario pa1\.yaml has no key 'chutes\.0\.cdss'$"):
        load_scenario("pa1", ["chutes.0.cdss=3"])
    with pytest.raises(DrogueError, match=r"^--set nonsense=1: scenario pa1\.yaml has no key 'nonsense'$"):
        load_scenario("pa1", ["nonsense=1"])
    with pytest.raises(DrogueError, match=r"^--set capsule\.mass_kg=-5: Input should be greater than 0$"):
        load_scenario("pa1", ["capsule.mass_kg=-5"])
    with pytest.raises(DrogueError, match=r"nope: scenario file not found \(shipped: pa1\)"):
        load_scenario("nope")


def test_dispersions_draw_what_the_file_says(tmp_path):
    path = tmp_path / "d.yaml"
    path.write_text(
        yaml.safe_dump(
            {
                "format": "drogue.dispersions/1",
                "seed": 4,
                "dispersions": {
                    "chutes.0.cds_m2": {"normal": 1.0},
                    "capsule.mass_kg": {"normal_fraction": 0.02},
                    "initial.body_rates_deg_s.2": {"uniform": [-10, 10]},
                },
            }
        )
    )
    dispersions, seed = read_dispersions(path)
    runs = disperse(load_scenario("pa1"), dispersions, 400, seed)
    cds = np.array([r.chutes[0].cds_m2 for r in runs])
    mass = np.array([r.mass_kg for r in runs])
    yaw_rate = np.degrees([r.body_rates_rad_s[2] for r in runs])
    assert abs(cds.mean() - 20.4) < 0.2 and 0.85 < cds.std() < 1.15
    assert abs(mass.mean() / 8500 - 1) < 0.005 and 0.016 < mass.std() / 8500 < 0.024
    assert 95 <= yaw_rate.min() < 97 and 113 < yaw_rate.max() <= 115
    assert all(r.chutes[1].cds_m2 == 20.4 for r in runs)  # what is not dispersed stays
    # the same seed draws the same runs
    again = disperse(load_scenario("pa1"), dispersions, 400, seed)
    assert [r.mass_kg for r in again] == list(mass)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ({"format": "x"}, r"field 'format': must be drogue\.dispersions/1"),
        ({"format": "drogue.dispersions/1", "dispersions": {"capsule.mass_kg": {"gamma": 1}}}, r"unknown distribution 'gamma'"),
        ({"format": "drogue.dispersions/1", "dispersions": {"capsule.mass_kg": {"uniform": [3, 1]}}}, r"low <= high"),
    ],
)
def test_bad_dispersion_files_are_named(tmp_path, content, message):
    path = tmp_path / "d.yaml"
    path.write_text(yaml.safe_dump(content))
    with pytest.raises(DrogueError, match=message):
        read_dispersions(path)


def test_dispersing_a_table_or_a_missing_key_is_refused(tmp_path):
    sc = load_scenario("pa1")
    from drogue.scenario import Dispersion

    with pytest.raises(DrogueError, match=r"dispersion of aero\.cm: it is not a number in the scenario \(tables: disperse aero\.cm_factor"):
        disperse(sc, [Dispersion("aero.cm", "normal", 0.1)], 3, 0)
    with pytest.raises(DrogueError, match=r"dispersion of capsule\.mass: no such key"):
        disperse(sc, [Dispersion("capsule.mass", "normal", 0.1)], 3, 0)
    with pytest.raises(DrogueError, match=r"Monte Carlo run \d+: .*field 'capsule\.mass_kg'"):
        disperse(sc, [Dispersion("capsule.mass_kg", "uniform", -9000, -8600)], 3, 0)


def test_the_shipped_dispersions_are_pa1s_default_and_say_where_each_sigma_comes_from():
    import yaml

    from drogue.scenario import default_dispersions_path

    sc = load_scenario("pa1")
    path = default_dispersions_path(sc)
    assert path is not None and path.name == "pa1_dispersions.yaml"
    dispersions, seed = read_dispersions(path)
    sources = yaml.safe_load(path.read_text())["sources"]
    for d in dispersions:  # every key has its source (list elements under their list's key)
        assert ".".join(p for p in d.key.split(".") if not p.isdigit()) in sources, d.key
    runs = disperse(sc, dispersions, 200, seed)
    masses = np.array([r.mass_kg for r in runs])
    assert abs(masses.std() / sc.mass_kg - 0.02) < 0.004  # the file's 2 % drawn
    cmq = np.array([r.aero_factors[3] for r in runs])
    assert 0.5 <= cmq.min() and cmq.max() <= 1.5 and cmq.max() - cmq.min() > 0.9
    with pytest.raises(DrogueError, match=r"nope: scenario file not found \(shipped: pa1\)$"):
        load_scenario("nope")  # a dispersion file is not offered as a scenario


def test_with_numbers_changes_only_its_keys_and_validates_them():
    import copy

    from drogue.scenario import with_numbers

    base = load_scenario("pa1")
    before = copy.deepcopy(base.raw)
    changed = with_numbers(base, {"capsule.inertia_kg_m2.1": 9000.0, "chutes.0.cds_m2": 17.5, "initial.body_rates_deg_s": [1.0, 2.0, 3.0]})
    assert changed.inertia_kg_m2[1] == 9000.0 and changed.chutes[0].cds_m2 == 17.5 and changed.chutes[1].cds_m2 == base.chutes[1].cds_m2
    np.testing.assert_allclose(np.degrees(changed.body_rates_rad_s), [1.0, 2.0, 3.0])
    assert base.raw == before  # the base's content is shared, never changed
    assert changed.raw["aero"] is base.raw["aero"] and changed.raw["capsule"] is not base.raw["capsule"]
    with pytest.raises(DrogueError, match="capsule.mass_kg"):
        with_numbers(base, {"capsule.mass_kg": -1.0})

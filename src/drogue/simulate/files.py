"""The simulate stage's output edge: its results as tables and as MCAP run files."""

from __future__ import annotations

import numpy as np
import pandas as pd

from drogue.angles import CanopySeries, angle_between_deg, angles_to_direction, direction_to_angles
from drogue.camera import Camera
from drogue.runfile import ANGLES_SCHEMA, SIM_CANOPY_SCHEMA, RunWriter, angles_schema, canopy_series_from_table
from drogue.scenario import Scenario
from drogue.simulate.flight import MonteCarloResult, SimResult


def angles_table(result: SimResult) -> pd.DataFrame:
    """The drogue angles as the tracker stores them: ``bet_s``, effective ``pitch_deg``/``yaw_deg``,
    per chute ``<chute>_pitch_deg``/``<chute>_yaw_deg``."""
    return result.series().table().rename(columns={"time_s": "bet_s"})


def state_table(result: SimResult) -> pd.DataFrame:
    """Per sample: position, velocity (E), attitude quaternion, body rates, total angle of attack,
    airspeed, dynamic pressure, and per chute its force in B and riser tension."""
    table = {"bet_s": result.bet_s}
    for i, axis in enumerate(("east", "north", "up")):
        table[f"position_{axis}_m"] = result.position_m[i]
    for i, axis in enumerate(("east", "north", "up")):
        table[f"velocity_{axis}_m_s"] = result.velocity_m_s[i]
    for i, part in enumerate("wxyz"):
        table[f"quaternion_{part}"] = result.quaternion[i]
    for i, axis in enumerate("pqr"):
        table[f"body_rate_{axis}_deg_s"] = result.body_rates_deg_s[i]
    table["total_aoa_deg"] = result.total_aoa_deg
    table["airspeed_m_s"] = result.airspeed_m_s
    table["dynamic_pressure_pa"] = result.dynamic_pressure_pa
    for c, name in enumerate(result.chute_names):
        for i, axis in enumerate("xyz"):
            table[f"{name}_force_{axis}_n"] = result.chute_force_n[c, i]
        table[f"{name}_riser_tension_n"] = result.riser_tension_n[c]
    return pd.DataFrame(table)


def canopy_table(result: SimResult, scenario: Scenario, camera: Camera | None = None) -> pd.DataFrame:
    """Each canopy as the model places it, the quantities ``track --canopy`` measures on film.

    Per chute: ``<chute>_riser_length_m`` (attach point to vent, m), ``_range_m`` (the camera to the vent,
    m; only with a ``camera`` whose mounting places it), ``_axis_pitch_deg``/``_axis_yaw_deg`` (the canopy's
    axis in B, the vent's angle convention), ``_axis_from_riser_deg`` (the axis's angle from the riser line)
    and ``_pull_from_riser_deg`` (the angle between the drogue's pull on the capsule and the riser line, deg).
    The two-body model's pull lies along its riser (``legacy_alignment`` 0) and its canopy's axis along the
    canopy's own airflow; the models without a riser put the canopy at the trailing distance along the drogue
    direction they report, with pull and axis along it.
    """
    table = {"bet_s": result.bet_s}
    for c, name in enumerate(result.chute_names):
        riser = angles_to_direction(result.pitch_deg[c], result.yaw_deg[c])  # (T, 3)
        axis = result.canopy_axis_b[c].T
        pull = result.chute_force_n[c].T
        pull = pull / np.maximum(np.linalg.norm(pull, axis=1, keepdims=True), 1e-12)
        length = result.riser_length_m[c]
        table[f"{name}_riser_length_m"] = length
        if camera is not None:
            vent_b = scenario.chutes[c].attach_point_m + length[:, None] * riser
            table[f"{name}_range_m"] = np.linalg.norm(vent_b - camera.require_mounting().position_m, axis=1)
        table[f"{name}_axis_pitch_deg"], table[f"{name}_axis_yaw_deg"] = direction_to_angles(axis)
        table[f"{name}_axis_from_riser_deg"] = angle_between_deg(axis, riser)
        table[f"{name}_pull_from_riser_deg"] = angle_between_deg(pull, riser)
    return pd.DataFrame(table)


def canopy_series(result: SimResult, scenario: Scenario, camera: Camera | None = None) -> CanopySeries:
    """:func:`canopy_table` as the :class:`~drogue.angles.CanopySeries` the analysis stages take."""
    return canopy_series_from_table(canopy_table(result, scenario, camera), f"{result.scenario} {result.model}", "simulated")


def write_sim_run(
    path, result: SimResult, scenario: Scenario, provenance_record: dict, extra_metadata: dict | None = None, camera: Camera | None = None
) -> None:
    """Write a simulated run as MCAP (atomically): ``/drogue/angles`` (the tracker's schema, so the
    same tools plot both), ``/sim/state``, ``/sim/canopy`` (:func:`canopy_table`, its ranges from
    ``camera``'s mounting), metadata ``simulation`` (and any ``extra_metadata`` records, such as the
    start's ``match``) and the scenario and vehicle files."""
    angles, state, canopy = angles_table(result), state_table(result), canopy_table(result, scenario, camera)
    with RunWriter(path, provenance_record) as run:
        run.add_topic("/drogue/angles", ANGLES_SCHEMA, angles_schema(len(result.chute_names)))
        run.write_frame("/drogue/angles", angles)
        for topic, schema, table in (("/sim/state", "drogue.SimState", state), ("/sim/canopy", SIM_CANOPY_SCHEMA, canopy)):
            run.add_topic(topic, schema, {"title": schema, "type": "object", "properties": {k: {"type": "number"} for k in table.columns}})
            run.write_frame(topic, table)
        run.add_metadata(
            "simulation",
            {
                "model": result.model,
                "scenario": scenario.name,
                "step_s": scenario.step_s,
                "duration_s": scenario.duration_s,
                "output_rate_hz": scenario.output_rate_hz,
            },
        )
        _attach_inputs(run, scenario, extra_metadata)


def write_monte_carlo_run(
    path,
    mc: MonteCarloResult,
    scenario: Scenario,
    provenance_record: dict,
    q: tuple[float, ...] = (5.0, 50.0, 95.0),
    extra_metadata: dict | None = None,
) -> pd.DataFrame:
    """Write a Monte Carlo as MCAP: ``/monte_carlo/bands`` (percentiles of the effective and per-chute
    angles and the total angle of attack over the runs, per sample) and the per-run ``summary`` as
    metadata. Returns the bands table."""
    bands = {"bet_s": mc.bet_s}
    names = {"pitch_deg": "effective_pitch_deg", "yaw_deg": "effective_yaw_deg", "total_aoa_deg": "total_aoa_deg"}
    for label, name in names.items():
        for p, values in zip(q, mc.percentiles(name, q)):
            bands[f"{label}_p{p:g}"] = values
    for field in ("pitch_deg", "yaw_deg"):
        per_chute = mc.percentiles(field, q)  # (len(q), C, T)
        for c, chute in enumerate(mc.chute_names):
            for p, values in zip(q, per_chute[:, c]):
                bands[f"{chute}_{field}_p{p:g}"] = values
    bands = pd.DataFrame(bands)
    with RunWriter(path, provenance_record) as run:
        run.add_topic(
            "/monte_carlo/bands",
            "drogue.MonteCarloBands",
            {"title": "drogue.MonteCarloBands", "type": "object", "properties": {k: {"type": "number"} for k in bands.columns}},
        )
        run.write_frame("/monte_carlo/bands", bands)
        run.add_metadata(
            "simulation",
            {"model": mc.model, "scenario": scenario.name, "runs": int(mc.summary.shape[0]), "diverged": {str(k): v for k, v in mc.diverged.items()}},
        )
        run.add_metadata("monte_carlo_summary", {"table": mc.summary.to_dict(orient="list")})
        _attach_inputs(run, scenario, extra_metadata)
    return bands


def _attach_inputs(run, scenario: Scenario, extra_metadata: dict | None) -> None:
    import yaml  # PyYAML at first use: not in every command's start

    for name, record in (extra_metadata or {}).items():
        run.add_metadata(name, record)
    run.attach("scenario.yaml", yaml.safe_dump(scenario.raw, sort_keys=False).encode(), "application/yaml")
    if scenario.vehicle.source:
        run.attach_file(scenario.vehicle.source, name="vehicle.yaml")

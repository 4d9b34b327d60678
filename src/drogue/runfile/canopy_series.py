"""Canopy series in run files and tables: a tracked run's ``/canopy/<chute>`` topics, a simulated run's
``/sim/canopy``, a synthetic film's truth CSV, each as a :class:`~drogue.angles.CanopySeries`."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pandas as pd

from drogue.angles import CanopySeries, angle_between_deg, angles_to_direction, range_to_riser_length
from drogue.camera import Camera
from drogue.errors import DrogueError
from drogue.runfile.reader import Run, attached_camera, attached_vehicle, read_run
from drogue.runfile.series import CANOPY_SCHEMA, run_angle_series
from drogue.vehicle import Vehicle

#: The schema of a simulated run's canopies, ``/sim/canopy`` (``drogue simulate``).
SIM_CANOPY_SCHEMA = "drogue.SimCanopy"

_PER_CHUTE = ("range_m", "riser_length_m", "axis_pitch_deg", "axis_yaw_deg", "axis_from_riser_deg")


def read_canopy_series(path: str | os.PathLike, camera: Camera | None = None, vehicle: Vehicle | None = None) -> CanopySeries | None:
    """The canopies' own state a file holds, or None if it holds none.

    A tracked run (``track --canopy``): ranges and axes as measured, frames not measured NaN; its riser lengths
    from the ranges along the vents' rays (:func:`~drogue.angles.range_to_riser_length`), which needs the camera's
    mounting and the vehicle (``camera``/``vehicle``, by default the run's attached calibration and vehicle files).
    A simulated run: its ``/sim/canopy``. A CSV (a synthetic film's truth): the columns ``<chute>_range_m``,
    ``_riser_length_m``, ``_axis_pitch_deg``, ``_axis_yaw_deg`` it has.

    Raises
    ------
    DrogueError
        A file not found, or a tracked run whose riser lengths need a camera or vehicle it does not carry.
    """
    path = Path(path)
    if not path.is_file():
        raise DrogueError(f"{path}: canopy series file not found")
    if path.suffix.lower() != ".mcap":
        table = pd.read_csv(path, comment="#")
        return canopy_series_from_table(
            table.rename(columns={"time_s": "bet_s"}), str(path), "truth" if path.name.endswith(".truth.csv") else "table"
        )
    run = read_run(path)
    if "/sim/canopy" in run.topics:
        return canopy_series_from_table(run.frame("/sim/canopy"), str(path), "simulated")
    if run.topics_with_schema(CANOPY_SCHEMA):
        return tracked_canopy_series(run, camera, vehicle)
    return None


def canopy_series_if_readable(path: str | os.PathLike, warnings: list[str]) -> CanopySeries | None:
    """:func:`read_canopy_series`, or None where the file's canopies cannot be read (a track without its calibration
    attached), with why in ``warnings``: for a comparison that compares the canopies beside the angles."""
    try:
        return read_canopy_series(path)
    except DrogueError as exc:
        warnings.append(f"the canopies are not compared: {exc}")
        return None


def tracked_canopy_series(run: Run, camera: Camera | None = None, vehicle: Vehicle | None = None) -> CanopySeries:
    """:func:`read_canopy_series` of a tracked run already open."""
    angles = run_angle_series(run)
    camera = camera if camera is not None and camera.mounting is not None else _attached(run, "calibration.yaml")
    vehicle = vehicle or _attached(run, "vehicle.yaml")
    position = camera.require_mounting().position_m
    names = tuple(c.name for c in vehicle.chutes if f"/canopy/{c.name}" in run.topics)
    quantities: dict[str, list] = {k: [] for k in _PER_CHUTE}
    for name in names:
        rows = run.frame(f"/canopy/{name}")
        chute = next(c for c in vehicle.chutes if c.name == name)
        c = angles.chute_names.index(name)
        if rows.shape[0] != angles.bet_s.size:
            raise DrogueError(f"{run.path}: /canopy/{name} has {rows.shape[0]} rows for {angles.bet_s.size} tracked frames")
        riser = angles.directions_b[c]
        range_m = rows["range_m"].to_numpy(float)
        axis = angles_to_direction(rows["axis_pitch_deg"].to_numpy(float), rows["axis_yaw_deg"].to_numpy(float))
        quantities["range_m"].append(range_m)
        quantities["riser_length_m"].append(range_to_riser_length(position, riser, chute.attach_point_m, chute.trailing_distance_m, range_m))
        quantities["axis_pitch_deg"].append(rows["axis_pitch_deg"].to_numpy(float))
        quantities["axis_yaw_deg"].append(rows["axis_yaw_deg"].to_numpy(float))
        quantities["axis_from_riser_deg"].append(angle_between_deg(axis, riser))
    return CanopySeries(
        bet_s=angles.bet_s,
        quantities={k: np.array(v).reshape(len(names), angles.bet_s.size) for k, v in quantities.items()},
        chute_names=names,
        source=str(run.path),
        kind="tracked",
    )


def canopy_series_from_table(table: pd.DataFrame, source: str, kind: str) -> CanopySeries | None:
    """A table's per-chute canopy columns (``bet_s``; ``<chute>_riser_length_m`` names the chutes, ``_range_m``,
    ``_axis_pitch_deg``, ``_axis_yaw_deg``, ``_axis_from_riser_deg`` where every chute has them) as a
    :class:`~drogue.angles.CanopySeries`; None without any chute."""
    if "bet_s" not in table.columns:
        raise DrogueError(f"{source}: column 'bet_s' (or 'time_s', BET seconds of day) is missing")
    names = tuple(c[: -len("_riser_length_m")] for c in table.columns if c.endswith("_riser_length_m"))
    if not names:
        return None
    quantities = {}
    for quantity in _PER_CHUTE:
        if all(f"{n}_{quantity}" in table.columns for n in names):
            quantities[quantity] = np.array([table[f"{n}_{quantity}"].to_numpy(float) for n in names])
    if "axis_from_riser_deg" not in quantities and {"axis_pitch_deg", "axis_yaw_deg"} <= set(quantities):
        if all(f"{n}_pitch_deg" in table.columns for n in names):
            axis = angles_to_direction(quantities["axis_pitch_deg"], quantities["axis_yaw_deg"])
            riser = angles_to_direction(np.array([table[f"{n}_pitch_deg"] for n in names]), np.array([table[f"{n}_yaw_deg"] for n in names]))
            quantities["axis_from_riser_deg"] = angle_between_deg(axis, riser)
    return CanopySeries(bet_s=table["bet_s"].to_numpy(float), quantities=quantities, chute_names=names, source=source, kind=kind)


def _attached(run: Run, name: str):
    """The calibration or vehicle file attached to a run, loaded; a one-line error if it carries none."""
    loaded = attached_camera(run) if name == "calibration.yaml" else attached_vehicle(run)
    if loaded is None:
        raise DrogueError(f"{run.path}: no attached {name}: give the {'calibration' if name.startswith('cal') else 'vehicle'} file")
    return loaded

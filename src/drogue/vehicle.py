"""The vehicle description: where the drogues attach and how far behind they fly.

One YAML file (``calibration/pa1_vehicle.yaml``) that the tracker, the synthetic
film generator and the simulator all read, so they cannot disagree by accident::

    format: drogue.vehicle/1
    chutes:
      - {name: chute1, attach_point_body_m: [x, y, z], trailing_distance_m: 32.0,
         inflated_diameter_m: 4.7, vent_diameter_m: 0.55, suspension_line_length_m: 7.0, gores: 24}

A vent sits at ``attach_point + trailing_distance * d`` with ``d`` the unit riser
direction (the drogue angles' vector). The camera is elsewhere on the capsule
(its position is in the calibration), so a camera ray and ``d`` differ: the
paper's limitation 3, which this geometry lets every stage correct.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from numpy.typing import NDArray

from drogue.errors import DrogueError, read_yaml_mapping, validation_message

PA1_VEHICLE_FILE = "pa1_vehicle.yaml"


@dataclass(frozen=True)
class Chute:
    """One drogue's geometry.

    Attributes
    ----------
    name : str
    attach_point_body_m : tuple of 3 floats
        Riser attach point in the body frame B, metres.
    trailing_distance_m : float
        Attach point to vent along the riser, metres.
    inflated_diameter_m : float
        Canopy's inflated (projected) diameter, metres.
    vent_diameter_m : float
        Vent (the hole at the canopy's apex, the tracked point) diameter, metres.
    suspension_line_length_m : float
        Confluence point to skirt, metres.
    gores : int
        Number of gores (and suspension lines).
    """

    name: str
    attach_point_body_m: tuple[float, float, float]
    trailing_distance_m: float
    inflated_diameter_m: float
    vent_diameter_m: float
    suspension_line_length_m: float
    gores: int

    @property
    def attach_point_m(self) -> NDArray[np.float64]:
        """The attach point as a (3,) array, metres."""
        return np.array(self.attach_point_body_m, dtype=np.float64)


@dataclass(frozen=True)
class Vehicle:
    """The capsule's drogue geometry, as read from a vehicle file."""

    name: str
    chutes: tuple[Chute, ...]
    source: str = ""


@functools.cache
def _vehicle_model():
    """The vehicle file's schema (pydantic is imported only to read a file: workers that
    receive a :class:`Vehicle` stay light)."""
    from pydantic import BaseModel, ConfigDict, Field, field_validator  # pydantic at first use: reading run files never needs it

    class _ChuteModel(BaseModel):
        model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
        name: str
        attach_point_body_m: list[float]
        trailing_distance_m: Annotated[float, Field(gt=0)]
        inflated_diameter_m: Annotated[float, Field(gt=0)]
        vent_diameter_m: Annotated[float, Field(gt=0)]
        suspension_line_length_m: Annotated[float, Field(gt=0)]
        gores: Annotated[int, Field(ge=4)]

        @field_validator("attach_point_body_m")
        @classmethod
        def _three(cls, value: list[float]) -> list[float]:
            if len(value) != 3:
                raise ValueError(f"must be 3 numbers (x, y, z in metres), got {len(value)}")
            return value

    class _VehicleModel(BaseModel):
        model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
        format: Literal["drogue.vehicle/1"]
        name: str = ""
        chutes: Annotated[list[_ChuteModel], Field(min_length=1)]
        sources: dict[str, str] = {}

    return _VehicleModel


def default_vehicle_path() -> Path:
    """Path of the shipped PA-1 vehicle description."""
    from drogue.calibration import calibration_dir  # pydantic's import, which the commands that read run files never need

    return calibration_dir() / PA1_VEHICLE_FILE


def load_vehicle(path: str | os.PathLike | None = None) -> Vehicle:
    """Read and validate a vehicle file (default: the shipped PA-1 vehicle).

    Raises
    ------
    DrogueError
        One line naming the file and the field.
    """
    from pydantic import ValidationError  # pydantic at first use: reading run files never needs it

    path = Path(default_vehicle_path() if path is None else path)
    raw = read_yaml_mapping(path, "vehicle file", "a YAML mapping with 'format: drogue.vehicle/1'")
    try:
        model = _vehicle_model().model_validate(raw)
    except ValidationError as exc:
        raise DrogueError(validation_message(path, exc)) from None
    for i, chute in enumerate(model.chutes):
        if chute.vent_diameter_m >= chute.inflated_diameter_m:
            raise DrogueError(f"{path}: field 'chutes.{i}.vent_diameter_m': must be smaller than inflated_diameter_m")
        if chute.suspension_line_length_m >= chute.trailing_distance_m:
            raise DrogueError(f"{path}: field 'chutes.{i}.suspension_line_length_m': must be shorter than trailing_distance_m")
    names = [c.name for c in model.chutes]
    if len(set(names)) != len(names):
        raise DrogueError(f"{path}: field 'chutes': chute names must be unique, got {names}")
    chutes = tuple(
        Chute(
            name=c.name,
            attach_point_body_m=tuple(float(v) for v in c.attach_point_body_m),
            trailing_distance_m=c.trailing_distance_m,
            inflated_diameter_m=c.inflated_diameter_m,
            vent_diameter_m=c.vent_diameter_m,
            suspension_line_length_m=c.suspension_line_length_m,
            gores=c.gores,
        )
        for c in model.chutes
    )
    return Vehicle(name=model.name, chutes=chutes, source=str(path))


def vehicle_file_dict(vehicle: Vehicle, sources: dict[str, str] | None = None) -> dict:
    """A vehicle as the mapping a vehicle file holds (``format: drogue.vehicle/1``), for writing
    with :func:`drogue.calibration.write_yaml_atomic`."""
    chutes = [
        {
            "name": c.name,
            "attach_point_body_m": [float(v) for v in c.attach_point_body_m],
            "trailing_distance_m": float(c.trailing_distance_m),
            "inflated_diameter_m": float(c.inflated_diameter_m),
            "vent_diameter_m": float(c.vent_diameter_m),
            "suspension_line_length_m": float(c.suspension_line_length_m),
            "gores": int(c.gores),
        }
        for c in vehicle.chutes
    ]
    return {"format": "drogue.vehicle/1", "name": vehicle.name, "chutes": chutes, **({"sources": sources} if sources else {})}

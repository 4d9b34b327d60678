"""The scenario stage: what the simulator flies, read from YAML and validated.

A scenario file (``scenarios/pa1.yaml``) gives the capsule's mass properties and
aerodynamic tables, each drogue's aerodynamic and riser properties, the initial
conditions, the wind, the environment and the integration settings. The drogues'
geometry (attach points, trailing distance, canopy size) is not repeated: it comes
from the vehicle file that the tracker and the film generator read too
(``vehicle_file``), so the three cannot disagree.

Every problem is one line naming the file and the key. ``--set key=value``
(:func:`apply_overrides`) changes any key before validation, with the same
messages; Monte Carlo dispersions (:func:`read_dispersions`) address the same keys.

The paper's R means two things; here they have two names: ``attach_arm_m`` (the
CG-to-attach-point distance of equations 1-12, computed from the vehicle file) and
``trailing_distance_m`` (attach point to canopy, the riser-and-lines length of
equations 13-18).
"""

from __future__ import annotations

import copy
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from numpy.typing import NDArray
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from drogue.atomic import write_atomic
from drogue.calibration import calibration_dir, shipped_dir
from drogue.errors import DrogueError, read_yaml_mapping, validation_message
from drogue.timebase import parse_clock
from drogue.vehicle import Vehicle, load_vehicle

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)


def _three(value: list[float]) -> list[float]:
    if len(value) != 3:
        raise ValueError(f"must be 3 numbers, got {len(value)}")
    return value


Vector3 = Annotated[list[Finite], AfterValidator(_three)]


def _rows(*columns: str):
    """A table of rows [columns...]: at least 2 rows, the first column increasing."""

    def check(value: list[list[float]]) -> list[list[float]]:
        if len(value) < 2 or any(len(row) != len(columns) for row in value):
            raise ValueError(f"must be at least 2 rows of [{', '.join(columns)}]")
        if any(b[0] <= a[0] for a, b in zip(value, value[1:])):
            raise ValueError(f"{columns[0]} must increase")
        return value

    return Annotated[list[list[Finite]], AfterValidator(check)]


class _Capsule(_Strict):
    mass_kg: Positive
    inertia_kg_m2: Annotated[list[Positive], AfterValidator(_three)]
    reference_area_m2: Positive
    reference_length_m: Positive


class _Aero(_Strict):
    moment_reference_point_body_m: Vector3
    total_aoa_deg: list[Finite]
    ca: list[Finite]
    cn: list[Finite]
    cm: list[Finite]
    cmq: list[Finite]
    ca_factor: Finite = 1.0
    cn_factor: Finite = 1.0
    cm_factor: Finite = 1.0
    cmq_factor: Finite = 1.0

    @model_validator(mode="after")
    def _tables(self) -> _Aero:
        n = len(self.total_aoa_deg)
        if n < 2 or any(b <= a for a, b in zip(self.total_aoa_deg, self.total_aoa_deg[1:])):
            raise ValueError("total_aoa_deg must be at least 2 increasing angles")
        if self.total_aoa_deg[0] > 0 or self.total_aoa_deg[-1] < 180:
            raise ValueError("total_aoa_deg must cover 0 to 180 deg (the tables are not extrapolated)")
        for name in ("ca", "cn", "cm", "cmq"):
            if len(getattr(self, name)) != n:
                raise ValueError(f"{name} has {len(getattr(self, name))} values, total_aoa_deg has {n}")
        return self


class _Chute(_Strict):
    name: str
    cds_m2: Positive
    wake_q_ratio: Annotated[float, Field(gt=0, le=2, allow_inf_nan=False)] = 1.0
    cds_fraction_schedule: _rows("time_s", "fraction of cds_m2") | None = None
    mass_kg: Positive = 25.0
    enclosed_air_volume_m3: NonNegative | None = None
    added_mass_coefficient: NonNegative = 1.0
    riser_stiffness_n_per_m: Positive = 12000.0
    riser_damping_n_s_per_m: NonNegative = 600.0
    legacy_alignment: Annotated[float, Field(ge=0, le=1, allow_inf_nan=False)] = 0.0

    @field_validator("cds_fraction_schedule")
    @classmethod
    def _fractions(cls, value: list[list[float]] | None) -> list[list[float]] | None:
        if value is not None and any(row[1] < 0 for row in value):
            raise ValueError("fractions must not be negative")
        return value


class _Gust(_Strict):
    start_s: NonNegative
    duration_s: Positive
    velocity_m_s: Vector3


class _Wind(_Strict):
    velocity_m_s: Vector3 = [0.0, 0.0, 0.0]
    profile: _rows("altitude_m", "east_m_s", "north_m_s") | None = None
    gust: _Gust | None = None


class _Initial(_Strict):
    bet: str | float
    altitude_m: Annotated[float, Field(ge=-400, le=11000, allow_inf_nan=False)]  # the standard atmosphere's troposphere
    velocity_m_s: Vector3
    drogue_pitch_deg: Annotated[float, Field(gt=-90, lt=90, allow_inf_nan=False)] = 0.0
    drogue_yaw_deg: Annotated[float, Field(gt=-90, lt=90, allow_inf_nan=False)] = 0.0
    roll_deg: Finite = 0.0
    body_rates_deg_s: Vector3 = [0.0, 0.0, 0.0]

    @field_validator("bet")
    @classmethod
    def _bet(cls, value: str | float) -> str | float:
        parse_clock(str(value))  # raises ValueError with the text
        return value


class _Environment(_Strict):
    gravity_m_s2: NonNegative = 9.80665
    density_kg_m3: NonNegative | None = None


class _Integration(_Strict):
    method: Literal["rk4"] = "rk4"
    step_s: Annotated[float, Field(gt=0, le=0.1, allow_inf_nan=False)] = 0.02
    duration_s: Positive = 4.0
    output_rate_hz: Positive = 200.0


class _ScenarioFile(_Strict):
    format: Literal["drogue.scenario/1"]
    name: str = ""
    vehicle_file: str = ""
    dispersions_file: str = ""
    capsule: _Capsule
    aero: _Aero
    chutes: Annotated[list[_Chute], Field(min_length=1)]
    initial: _Initial
    wind: _Wind = _Wind()
    environment: _Environment = _Environment()
    integration: _Integration = _Integration()
    sources: dict[str, str] = {}


# --- the typed records the simulator uses -----------------------------------------------


@dataclass(frozen=True)
class AeroTables:
    """Capsule aerodynamics against total angle of attack (axisymmetric).

    Attributes
    ----------
    total_aoa_deg : ndarray (n,)
        Angle between -x_B and the airspeed, deg (0 = heat shield first).
    ca, cn : ndarray (n,)
        Axial (along +x_B) and normal (against the crossflow) force coefficients.
    cm : ndarray (n,)
        Moment about the moment reference point in the angle-of-attack plane;
        negative turns the capsule back toward 0 deg.
    cmq : ndarray (n,)
        Damping derivative per rad of (rate * l / 2V), about axes normal to x_B;
        positive is dynamically unstable.
    moment_reference_point_m : ndarray (3,)
        In B (origin at the CG), m.
    """

    total_aoa_deg: NDArray[np.float64]
    ca: NDArray[np.float64]
    cn: NDArray[np.float64]
    cm: NDArray[np.float64]
    cmq: NDArray[np.float64]
    moment_reference_point_m: NDArray[np.float64]


@dataclass(frozen=True)
class ChuteProperties:
    """One drogue as the simulator needs it: vehicle geometry plus scenario properties.

    Attributes
    ----------
    name : str
    attach_point_m : ndarray (3,)
        In B, m.
    attach_arm_m : float
        |attach point| from the CG (the paper's R of equations 1-12), m.
    trailing_distance_m : float
        Attach point to canopy (the paper's R of equations 13-18), m.
    cds_m2 : float
        Drag area, m^2.
    wake_q_ratio : float
        Dynamic pressure at the drogue over the capsule's.
    cds_fraction_schedule : ndarray (k, 2) or None
        (time since the start s, fraction of ``cds_m2``): inflation, reefing; held at
        its end values outside.
    mass_kg, enclosed_air_m3, added_mass_coefficient : float
        The two-body drogue's canopy mass, enclosed air volume and added-mass
        coefficient (the air it carries: rho * volume * (1 + coefficient)).
    riser_stiffness_n_per_m, riser_damping_n_s_per_m : float
        The two-body riser (slack when compressed).
    legacy_alignment : float
        Two-body only: the fraction (0-1) of the way the riser's pull on the capsule is
        turned toward -(attach-point airspeed), the Apollo legacy premise (the paper's
        remedy for the two-body model's missing damping); 0 is the plain riser.
    """

    name: str
    attach_point_m: NDArray[np.float64]
    attach_arm_m: float
    trailing_distance_m: float
    cds_m2: float
    wake_q_ratio: float
    cds_fraction_schedule: NDArray[np.float64] | None
    mass_kg: float
    enclosed_air_m3: float
    added_mass_coefficient: float
    riser_stiffness_n_per_m: float
    riser_damping_n_s_per_m: float
    legacy_alignment: float = 0.0


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (SI units; angles in degrees where the name says so).

    ``raw`` keeps the validated file content (for provenance and dispersions);
    ``source`` the file it came from.
    """

    name: str
    mass_kg: float
    inertia_kg_m2: NDArray[np.float64]
    reference_area_m2: float
    reference_length_m: float
    aero: AeroTables
    aero_factors: tuple[float, float, float, float]  # ca, cn, cm, cmq
    chutes: tuple[ChuteProperties, ...]
    bet_start_s: float
    altitude_m: float
    velocity_m_s: NDArray[np.float64]  # east, north, up
    drogue_pitch_deg: float
    drogue_yaw_deg: float
    roll_deg: float
    body_rates_rad_s: NDArray[np.float64]
    wind_m_s: NDArray[np.float64]
    wind_profile: NDArray[np.float64] | None  # (k, 3): altitude, east, north
    gust: tuple[float, float, NDArray[np.float64]] | None  # start, duration, velocity
    gravity_m_s2: float
    density_kg_m3: float | None
    step_s: float
    duration_s: float
    output_rate_hz: float
    vehicle: Vehicle
    raw: dict
    source: str = ""


def scenario_dir() -> Path:
    """The folder of shipped scenarios (``drogue/data/scenarios`` in a wheel, ``scenarios/`` in a checkout)."""
    return shipped_dir("scenarios")


def resolve_scenario_path(name_or_path: str | os.PathLike) -> Path:
    """A file path, or the name of a shipped scenario (``pa1`` or ``pa1.yaml``)."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    shipped = scenario_dir() / (path.name if path.suffix else f"{path.name}.yaml")
    if shipped.is_file() and len(path.parts) == 1:
        return shipped
    shipped_names = sorted(p.stem for p in scenario_dir().glob("*.yaml") if not p.stem.endswith("_dispersions"))
    raise DrogueError(f"{name_or_path}: scenario file not found (shipped: {', '.join(shipped_names)})")


def read_scenario_dict(path: str | os.PathLike) -> dict:
    """The scenario file's raw content (a mapping), or a one-line error naming the file."""
    return read_yaml_mapping(path, "scenario file", "a YAML mapping with 'format: drogue.scenario/1'")


def write_scenario(path: str | os.PathLike, scenario: Scenario, header: str = "") -> None:
    """Write a scenario as a scenario file (atomically) that reads back as the same scenario from wherever it is:
    its vehicle file and its dispersions file named by absolute path. ``header`` becomes its opening comment."""
    raw = copy.deepcopy(scenario.raw)
    if scenario.vehicle is not None and scenario.vehicle.source:
        raw["vehicle_file"] = str(Path(scenario.vehicle.source).resolve())
    dispersions = default_dispersions_path(scenario)
    if dispersions is not None:
        raw["dispersions_file"] = str(Path(dispersions).resolve())
    comment = "".join(f"# {line}\n" for line in header.splitlines())
    write_atomic(path, comment + yaml.safe_dump(raw, sort_keys=False, width=110))


def apply_overrides(raw: dict, overrides: list[str], source: str | os.PathLike = "") -> dict:
    """Set ``key=value`` pairs (dotted keys, list indices as numbers; values in YAML) on a copy.

    Raises
    ------
    DrogueError
        A malformed pair, or a key the scenario does not have (naming it and the file).
    """
    out = copy.deepcopy(raw)
    for item in overrides:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise DrogueError(f"--set {item!r}: expected key=value (e.g. chutes.0.cds_m2=18.5)")
        try:
            value = yaml.safe_load(text)
        except yaml.YAMLError:
            raise DrogueError(f"--set {key}: {text!r} is not a value") from None
        set_key(out, key.strip(), value, source, what="--set")
    return out


def set_key(raw: Any, key: str, value: Any, source: str | os.PathLike = "", what: str = "key") -> None:
    """Set ``raw[a][b]...`` for the dotted ``key`` (the key must exist, except optional mapping keys)."""
    parts = key.split(".")
    node = raw
    at = f"--set {key}" if what == "--set" else f"{source}: {what} {key}"  # a --set pair is the user's, not the file's
    for depth, part in enumerate(parts):
        last = depth == len(parts) - 1
        where = ".".join(parts[: depth + 1])
        if isinstance(node, list):
            if not part.lstrip("-").isdigit() or not -len(node) <= int(part) < len(node):
                raise DrogueError(f"{at}: '{where}' is not an index of a {len(node)}-element list")
            if last:
                node[int(part)] = value
            else:
                node = node[int(part)]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            elif part not in node or not isinstance(node[part], (dict, list)):
                if part not in node and depth == 0:
                    raise DrogueError(f"{at}: no section '{part}' (sections: {', '.join(node)})")
                node[part] = node.get(part) if isinstance(node.get(part), (dict, list)) else {}
                node = node[part]
            else:
                node = node[part]
        else:
            raise DrogueError(f"{at}: '{'.'.join(parts[:depth])}' is a value, not a section")


def with_numbers(scenario: Scenario, numbers: dict[str, Any]) -> Scenario:
    """The scenario with the dotted keys' values replaced, validated as a file would be: what a fit does at every
    step, so it copies only the sections it changes (an override's YAML parsing and a deep copy of the whole
    content cost several times the compiled run itself).

    Raises
    ------
    DrogueError
        A key the scenario does not have, or a value it rejects (naming the key).
    """
    raw = dict(scenario.raw)
    copied = {id(raw)}
    for key in numbers:
        node = raw
        for part in key.split(".")[:-1]:
            child = node[int(part)] if isinstance(node, list) and part.lstrip("-").isdigit() else node.get(part) if isinstance(node, dict) else None
            if not isinstance(child, (dict, list)):
                break
            if id(child) not in copied:
                child = dict(child) if isinstance(child, dict) else list(child)
                copied.add(id(child))
                if isinstance(node, list):
                    node[int(part)] = child
                else:
                    node[part] = child
            node = child
    for key, value in numbers.items():
        set_key(raw, key, value, scenario.source)
    return scenario_from_dict(raw, scenario.source, scenario.vehicle, _owned=True)


def load_scenario(path: str | os.PathLike, overrides: list[str] = ()) -> Scenario:
    """Read, override and validate a scenario (a path or a shipped scenario's name).

    Raises
    ------
    DrogueError
        One line naming the file and the key.
    """
    path = resolve_scenario_path(path)
    raw = apply_overrides(read_scenario_dict(path), list(overrides), path)
    return scenario_from_dict(raw, path, overrides=list(overrides))


def scenario_from_dict(
    raw: dict, source: str | os.PathLike = "", vehicle: Vehicle | None = None, overrides: list[str] = (), _owned: bool = False
) -> Scenario:
    """Validate a scenario's content; the vehicle file is resolved next to ``source`` (unless given).
    A field that one of ``overrides`` (``--set`` pairs) set is blamed on that pair, not on the file. The scenario
    keeps a copy of ``raw`` (``_owned``: ``raw`` itself, made for it and changed by no one after)."""
    try:
        model = _ScenarioFile.model_validate(raw)
    except ValidationError as exc:
        raise DrogueError(_override_at_fault(exc, overrides, source) or validation_message(source, exc)) from None
    vehicle = vehicle or _scenario_vehicle(model.vehicle_file, source)
    by_name = {c.name: c for c in vehicle.chutes}
    chutes = []
    for i, chute in enumerate(model.chutes):
        geometry = by_name.get(chute.name)
        if geometry is None:
            raise DrogueError(f"{source}: field 'chutes.{i}.name': {chute.name!r} is not a chute of {vehicle.source} ({', '.join(by_name)})")
        attach = geometry.attach_point_m
        diameter = geometry.inflated_diameter_m
        chutes.append(
            ChuteProperties(
                name=chute.name,
                attach_point_m=attach,
                attach_arm_m=float(np.linalg.norm(attach)),
                trailing_distance_m=geometry.trailing_distance_m,
                cds_m2=chute.cds_m2,
                wake_q_ratio=chute.wake_q_ratio,
                cds_fraction_schedule=None if chute.cds_fraction_schedule is None else np.asarray(chute.cds_fraction_schedule, dtype=float),
                mass_kg=chute.mass_kg,
                enclosed_air_m3=chute.enclosed_air_volume_m3 if chute.enclosed_air_volume_m3 is not None else math.pi * diameter**3 / 12,
                added_mass_coefficient=chute.added_mass_coefficient,
                riser_stiffness_n_per_m=chute.riser_stiffness_n_per_m,
                riser_damping_n_s_per_m=chute.riser_damping_n_s_per_m,
                legacy_alignment=chute.legacy_alignment,
            )
        )
    a = model.aero
    aero = AeroTables(
        total_aoa_deg=np.asarray(a.total_aoa_deg),
        ca=np.asarray(a.ca),
        cn=np.asarray(a.cn),
        cm=np.asarray(a.cm),
        cmq=np.asarray(a.cmq),
        moment_reference_point_m=np.asarray(a.moment_reference_point_body_m),
    )
    init, wind = model.initial, model.wind
    if np.linalg.norm(init.velocity_m_s) <= 0 and model.environment.density_kg_m3 != 0:
        raise DrogueError(f"{source}: field 'initial.velocity_m_s': must not be zero (the airflow sets the initial attitude)")
    return Scenario(
        name=model.name or Path(str(source)).stem,
        mass_kg=model.capsule.mass_kg,
        inertia_kg_m2=np.asarray(model.capsule.inertia_kg_m2),
        reference_area_m2=model.capsule.reference_area_m2,
        reference_length_m=model.capsule.reference_length_m,
        aero=aero,
        aero_factors=(a.ca_factor, a.cn_factor, a.cm_factor, a.cmq_factor),
        chutes=tuple(chutes),
        bet_start_s=parse_clock(str(init.bet)),
        altitude_m=init.altitude_m,
        velocity_m_s=np.asarray(init.velocity_m_s),
        drogue_pitch_deg=init.drogue_pitch_deg,
        drogue_yaw_deg=init.drogue_yaw_deg,
        roll_deg=init.roll_deg,
        body_rates_rad_s=np.radians(init.body_rates_deg_s),
        wind_m_s=np.asarray(wind.velocity_m_s),
        wind_profile=None if wind.profile is None else np.asarray(wind.profile, dtype=float),
        gust=None if wind.gust is None else (wind.gust.start_s, wind.gust.duration_s, np.asarray(wind.gust.velocity_m_s)),
        gravity_m_s2=model.environment.gravity_m_s2,
        density_kg_m3=model.environment.density_kg_m3,
        step_s=model.integration.step_s,
        duration_s=model.integration.duration_s,
        output_rate_hz=model.integration.output_rate_hz,
        vehicle=vehicle,
        raw=raw if _owned else copy.deepcopy(raw),
        source=str(source),
    )


def _override_at_fault(error: ValidationError, overrides: list[str], source: str | os.PathLike) -> str:
    """The one line for a validation error in a field a ``--set`` pair set ("" if none did)."""
    first = error.errors()[0]
    field = ".".join(str(part) for part in first["loc"])
    for item in overrides:
        key = item.partition("=")[0].strip()
        if field == key or field.startswith(key + ".") or key.startswith(field + "."):
            unknown = first["type"] == "extra_forbidden"
            what = f"scenario {Path(str(source)).name} has no key '{field}'" if unknown else first["msg"].removeprefix("Value error, ")
            return f"--set {item}: {what}"
    return ""


def default_dispersions_path(scenario: Scenario) -> Path | None:
    """The dispersion file the scenario names as its default (``dispersions_file``, beside the scenario
    or among the shipped ones), or None if it names none."""
    name = scenario.raw.get("dispersions_file") or ""
    if not name:
        return None
    path = Path(name)
    if not path.is_absolute() and scenario.source:
        path = Path(scenario.source).parent / path
    if not path.is_file() and (scenario_dir() / Path(name).name).is_file():
        path = scenario_dir() / Path(name).name
    if not path.is_file():
        raise DrogueError(f"{scenario.source}: field 'dispersions_file': {name} not found")
    return path


def _scenario_vehicle(vehicle_file: str, source: str | os.PathLike) -> Vehicle:
    if not vehicle_file:
        return load_vehicle()
    path = Path(vehicle_file)
    if not path.is_absolute() and source:
        beside = Path(str(source)).parent / path
        if beside.is_file():
            path = beside
    if not path.is_file():
        shipped = calibration_dir() / path.name
        if shipped.is_file():
            path = shipped
    try:
        return load_vehicle(path)
    except DrogueError as exc:
        raise DrogueError(f"{source}: field 'vehicle_file': {exc}") from None


# --- Monte Carlo dispersions --------------------------------------------------------------


@dataclass(frozen=True)
class Dispersion:
    """One dispersed key: ``kind`` normal (``a`` = sigma), normal_fraction (``a`` = sigma / value)
    or uniform (``a``, ``b`` = offsets added to the value)."""

    key: str
    kind: Literal["normal", "normal_fraction", "uniform"]
    a: float
    b: float = 0.0


def read_dispersions(path: str | os.PathLike) -> tuple[list[Dispersion], int]:
    """Read a dispersion file: ``format: drogue.dispersions/1``, ``seed``, and ``dispersions``
    mapping scenario keys to ``{normal: sigma}``, ``{normal_fraction: f}`` or ``{uniform: [low, high]}``.

    Returns (dispersions, seed).
    """
    path = Path(path)
    raw = read_yaml_mapping(path, "dispersion file", "a YAML mapping with 'format: drogue.dispersions/1'")
    if raw.get("format") != "drogue.dispersions/1":
        raise DrogueError(f"{path}: field 'format': must be drogue.dispersions/1")
    items = raw.get("dispersions")
    if not isinstance(items, dict) or not items:
        raise DrogueError(f"{path}: field 'dispersions': a mapping of scenario keys to distributions")
    out = []
    for key, spec in items.items():
        if not isinstance(spec, dict) or len(spec) != 1:
            raise DrogueError(f"{path}: field 'dispersions.{key}': one of {{normal: sigma}}, {{normal_fraction: f}}, {{uniform: [low, high]}}")
        ((kind, value),) = spec.items()
        try:
            if kind in ("normal", "normal_fraction"):
                if float(value) < 0:
                    raise ValueError
                out.append(Dispersion(str(key), kind, float(value)))
            elif kind == "uniform":
                low, high = (float(v) for v in value)
                if high < low:
                    raise ValueError
                out.append(Dispersion(str(key), "uniform", low, high))
            else:
                raise DrogueError(f"{path}: field 'dispersions.{key}': unknown distribution {kind!r} (normal, normal_fraction, uniform)")
        except (TypeError, ValueError):
            raise DrogueError(f"{path}: field 'dispersions.{key}.{kind}': a non-negative sigma, or [low, high] with low <= high") from None
    seed = raw.get("seed", 0)
    if not isinstance(seed, int):
        raise DrogueError(f"{path}: field 'seed': must be an integer")
    return out, seed


def get_key(raw: Any, key: str, source: str | os.PathLike = "", what: str = "dispersion of") -> Any:
    """``raw[a][b]...`` for a dotted key, or a one-line error naming it (and ``what`` asked for it: a dispersion's
    key in the scenario file's name; a command-line option's, such as ``--free``, in its own)."""
    node = raw
    for part in key.split("."):
        if isinstance(node, list) and part.lstrip("-").isdigit() and -len(node) <= int(part) < len(node):
            node = node[int(part)]
        elif isinstance(node, dict) and part in node:
            node = node[part]
        else:
            if what.startswith("--"):
                raise DrogueError(f"{what} {key}: no such key in {source or 'the scenario'}")
            raise DrogueError(f"{source}: {what} {key}: no such key in the scenario")
    return node


def scenario_values(scenario: Scenario) -> dict:
    """The scenario's content with every default filled in (``aero.cm_factor`` and the like), as plain values."""
    return _ScenarioFile.model_validate(scenario.raw).model_dump()


def disperse(scenario: Scenario, dispersions: list[Dispersion], runs: int, seed: int) -> list[Scenario]:
    """``runs`` scenarios with the dispersed keys drawn (run 0 is not special: all are drawn).

    Raises
    ------
    DrogueError
        A key that is not a number in the scenario, or a draw the scenario rejects
        (naming the run and the key).
    """
    rng = np.random.default_rng(seed)
    draws = {}
    full = scenario_values(scenario)  # with the defaults (aero.cm_factor...)
    for d in dispersions:
        value = get_key(full, d.key, scenario.source)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise DrogueError(f"{scenario.source}: dispersion of {d.key}: it is not a number in the scenario (tables: disperse aero.cm_factor etc.)")
        if d.kind == "normal":
            draws[d.key] = value + rng.normal(0.0, d.a, runs)
        elif d.kind == "normal_fraction":
            draws[d.key] = value * (1 + rng.normal(0.0, d.a, runs))
        else:
            draws[d.key] = value + rng.uniform(d.a, d.b, runs)
    out = []
    for k in range(runs):
        try:
            out.append(with_numbers(scenario, {key: float(values[k]) for key, values in draws.items()}))
        except DrogueError as exc:
            raise DrogueError(f"Monte Carlo run {k}: {exc}") from None
    return out

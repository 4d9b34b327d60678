"""The identify stage's file edge (``drogue identify``): the scenario (with its ``--set`` changes), the record and a
best-estimated trajectory read and checked before any output is touched, then identified."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from drogue.atomic import write_atomic
from drogue.errors import DrogueError
from drogue.identify.output_error import FittedNumber, Identification, identify
from drogue.runfile import read_angle_series
from drogue.scenario import Scenario, load_scenario, resolve_scenario_path
from drogue.trajectory import read_trajectory


@dataclass(frozen=True)
class IdentifyRequest:
    """An identification from files.

    Attributes
    ----------
    measured : Path
        The record (a run file or an angle table).
    scenario : str
        A scenario file, or a shipped scenario's name.
    free : tuple of str
        The scenario keys fitted with the start (each may list several, comma-separated).
    model : str
    overrides : tuple of str
        ``--set key=value`` changes made before fitting.
    trajectory : Path, optional
        A best-estimated trajectory: the start's altitude and velocity are taken from it.
    for_report : bool
        The identification goes into the record's report, which must then be a tracked run.
    """

    measured: Path
    scenario: str = "pa1"
    free: tuple[str, ...] = ()
    model: str = "legacy"
    overrides: tuple[str, ...] = ()
    trajectory: Path | None = None
    for_report: bool = False


@dataclass(frozen=True)
class IdentifiedFiles:
    """The scenario as read, the fitted one, and the identification."""

    scenario: Scenario
    fitted: Scenario
    identification: Identification


def identify_files(request: IdentifyRequest) -> IdentifiedFiles:
    """Read the request's files and identify (:func:`~drogue.identify.output_error.identify`).

    Raises
    ------
    DrogueError
        An input that cannot be read, a report asked of a record that is not a tracked run, or what the
        identification refuses.
    """
    keys = [k.strip() for item in request.free for k in item.split(",") if k.strip()]
    scenario = load_scenario(resolve_scenario_path(request.scenario), list(request.overrides))
    measured = read_angle_series(request.measured)
    trajectory = read_trajectory(request.trajectory) if request.trajectory is not None else None
    if request.for_report and measured.kind != "tracked":
        raise DrogueError(f"--report: {request.measured} is not a tracked run (the report is of `track`'s run file)")
    fitted, identification = identify(scenario, measured, keys, request.model, trajectory)
    return IdentifiedFiles(scenario, fitted, identification)


def write_identification(path: str | os.PathLike, identification: Identification) -> None:
    """Store an identification as JSON (atomically): ``drogue identify --json``'s record and its curves, which
    :func:`read_identification` reads back whole (the report's section is made from it)."""
    data = identification.as_dict() | {"curves": {k: np.asarray(v, float).tolist() for k, v in identification.curves.items()}}
    write_atomic(path, json.dumps(data, allow_nan=True) + "\n")


def read_identification(path: str | os.PathLike) -> Identification:
    """An identification stored by :func:`write_identification`.

    Raises
    ------
    DrogueError
        A file that is not one, naming it and the field.
    """
    try:
        data = json.loads(Path(path).read_text())
        numbers = [FittedNumber(**{k: v for k, v in n.items() if k != "at_bound"}) for n in data["numbers"]]
        return Identification(
            numbers=numbers,
            correlation=np.asarray(data["correlation"], float),
            residual_rms_deg=data["residual_rms_deg"],
            withheld_rms_deg=data["withheld_rms_deg"],
            fits=data["fits"],
            warnings=list(data["warnings"]),
            samples=int(data["samples"]),
            model=data["model"],
            source=data["source"],
            free=tuple(data["free"]),
            curves={k: np.asarray(v, float) for k, v in data["curves"].items()},
        )
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DrogueError(f"{path}: not a stored identification ({type(exc).__name__}: {exc})") from None

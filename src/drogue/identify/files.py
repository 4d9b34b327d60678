"""The identify stage's file edge (``drogue identify``): the scenario (with its ``--set`` changes), the record and a
best-estimated trajectory read and checked before any output is touched, then identified."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from drogue.errors import DrogueError
from drogue.identify.output_error import Identification, identify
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

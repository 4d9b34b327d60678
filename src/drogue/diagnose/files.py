"""The diagnose stage's file edge (``drogue diagnose``): a measurement and its reference read from run files or
interchange CSV, with their canopies where they hold them, the camera and vehicle they were made with (given, else
attached to the measured run, else the shipped vehicle), and diagnosed against the reference or against a scenario
flown from the measured start."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from drogue.calibration import load_camera
from drogue.diagnose.alternatives import Alternative
from drogue.diagnose.diagnosis import Diagnosis, diagnose, diagnose_against_scenario
from drogue.diagnose.gap import Window
from drogue.diagnose.selection import EffectFit
from drogue.errors import DrogueError
from drogue.runfile import Attachments, canopy_series_if_readable, read_angle_series, run_attachments
from drogue.scenario import load_scenario, resolve_scenario_path
from drogue.trajectory import read_trajectory
from drogue.vehicle import load_vehicle


@dataclass(frozen=True)
class DiagnoseRequest:
    """A diagnosis from files.

    Attributes
    ----------
    measured : Path
        The measured angle series (a tracked run, a table).
    reference : Path, optional
        What it is diagnosed against (a simulated run, a published table); with ``scenario`` too, its canopies.
    scenario : str, optional
        A scenario (file or shipped name) flown from the measured start and re-simulated for the dynamics effects.
    model : str
        The drogue model the scenario flies.
    calib, vehicle : Path, optional
        The calibration and vehicle files (default: those attached to the measured run; the vehicle else PA-1's).
    trajectory : Path, optional
        A best-estimated trajectory (with ``scenario``: it pins the start and is fitted beside the angles).
    candidates : tuple of str, optional
        Only these candidate effects (default: every one the inputs allow).
    jobs : int
        Processes for the dynamics candidates.
    keep_start : bool
        With ``scenario``: fly it from its own start (one already fitted to this record, as identification's),
        not from a start matched on the record's first half second.
    """

    measured: Path
    reference: Path | None = None
    scenario: str | None = None
    model: str = "legacy"
    calib: Path | None = None
    vehicle: Path | None = None
    trajectory: Path | None = None
    candidates: tuple[str, ...] | None = None
    jobs: int = 1
    keep_start: bool = False


@dataclass(frozen=True)
class DiagnosedFiles:
    """A diagnosis from files, the files it read (for the provenance) and what could not be read beside it."""

    diagnosis: Diagnosis
    inputs: list[Path]
    warnings: list[str]


def diagnose_files(request: DiagnoseRequest, progress=None) -> DiagnosedFiles:
    """Read the request's files and diagnose (:func:`~drogue.diagnose.diagnosis.diagnose`, or
    :func:`~drogue.diagnose.diagnosis.diagnose_against_scenario` with a scenario); ``progress(sets fitted, sets to
    fit)`` as the search goes.

    Raises
    ------
    DrogueError
        No reference and no scenario, a trajectory without a scenario, an input that cannot be read, or what the
        diagnosis itself refuses.
    """
    if request.reference is None and request.scenario is None:
        raise DrogueError("give the reference to diagnose against: --reference FILE, or --scenario S to fly it from the measured start")
    if request.trajectory is not None and request.scenario is None:
        raise DrogueError("--trajectory goes with --scenario (it pins the re-simulated start and is fitted beside the angles)")
    measured = read_angle_series(request.measured)
    trajectory = read_trajectory(request.trajectory) if request.trajectory is not None else None
    inputs = [request.measured] + [p for p in (request.reference, request.trajectory) if p is not None]
    camera, vehicle = _camera_and_vehicle(request)
    candidates = list(request.candidates) if request.candidates else None
    unread: list[str] = []
    measured_canopy = canopy_series_if_readable(request.measured, unread)
    reference = reference_canopy = None
    if request.reference is not None:
        reference, reference_canopy = read_angle_series(request.reference), canopy_series_if_readable(request.reference, unread)
    if request.scenario is None:
        diagnosis = diagnose(
            measured,
            reference,
            camera=camera,
            vehicle=vehicle,
            candidates=candidates,
            jobs=request.jobs,
            measured_canopy=measured_canopy,
            reference_canopy=reference_canopy,
            progress=progress,
        )
    else:
        inputs.append(resolve_scenario_path(request.scenario))
        scenario = load_scenario(request.scenario)
        diagnosis = diagnose_against_scenario(
            measured,
            scenario,
            request.model,
            camera,
            vehicle,
            trajectory,
            candidates,
            request.jobs,
            measured_canopy,
            reference,
            reference_canopy,
            progress,
            keep_start=request.keep_start,
        )
    return DiagnosedFiles(diagnosis, inputs, unread)


def _camera_and_vehicle(request: DiagnoseRequest):
    """The calibration and vehicle given, else the measured run's attached ones; the vehicle else PA-1's."""
    attached = run_attachments(request.measured) if request.calib is None or request.vehicle is None else Attachments(None, None)
    camera = load_camera(request.calib) if request.calib else attached.camera
    vehicle = load_vehicle(request.vehicle) if request.vehicle else attached.vehicle or load_vehicle()
    return camera, vehicle


@dataclass
class StoredDiagnosis:
    """A diagnosis read back from its run file (:func:`~drogue.diagnose.diagnosis.write_diagnosis`): what its report
    section shows (the verdict, the evidence, the windows, the fits, the sets the record cannot tell apart, the
    actions, the residuals), without the models it was fitted with.

    Attributes
    ----------
    verdict : str
    evidence : list of str
    windows : list of Window
    effects, selected : list of EffectFit
        The candidates each fitted alone; the selected set's chain, one effect at a time.
    alternatives : list of Alternative
    stored_actions : list of dict
        :meth:`Diagnosis.actions` as it was.
    table : DataFrame
        :meth:`Diagnosis.residuals` as it was.
    """

    verdict: str
    evidence: list[str]
    windows: list[Window]
    effects: list[EffectFit]
    selected: list[EffectFit]
    alternatives: list[Alternative]
    stored_actions: list[dict]
    table: pd.DataFrame

    def residuals(self) -> pd.DataFrame:
        return self.table

    def actions(self) -> list[dict]:
        return self.stored_actions


def read_diagnosis(path: str | os.PathLike) -> StoredDiagnosis:
    """A diagnosis stored by ``drogue diagnose --out`` (or ``drogue run``), for its report section.

    Raises
    ------
    DrogueError
        A file that is not a diagnosis, naming it and what is missing.
    """
    from drogue.runfile import read_run

    run = read_run(path)
    if "diagnosis.json" not in run.attachments or "/diagnose/residuals" not in run.topics:
        raise DrogueError(f"{path}: not a diagnosis (no diagnosis.json attachment or /diagnose/residuals topic): `drogue diagnose --out` writes one")
    try:
        data = json.loads(run.attachments["diagnosis.json"])
        return StoredDiagnosis(
            verdict=data["verdict"],
            evidence=list(data["evidence"]),
            windows=[Window(**w) for w in data["windows"]],
            effects=[EffectFit.from_dict(e) for e in data["effects"]],
            selected=[EffectFit.from_dict(e) for e in data["selected"]],
            alternatives=[Alternative.from_dict(a) for a in data["alternatives"]],
            stored_actions=list(data["actions"]),
            table=run.frame("/diagnose/residuals"),
        )
    except (ValueError, KeyError, TypeError) as exc:
        raise DrogueError(f"{path}: diagnosis.json: {type(exc).__name__}: {exc} (written by another drogue? diagnose again)") from None

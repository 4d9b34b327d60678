"""The run stage: a film to its diagnosed report in one command (``drogue run``), each stage reused while what it was
made from is unchanged (:mod:`~drogue.run.chain`, :mod:`~drogue.run.steps`, :mod:`~drogue.run.manifest`)."""

from drogue.run.chain import DEFAULT_FREE, STAGES, FilmRun, RunRequest, check_request, run_film, run_films
from drogue.run.manifest import MANIFEST_NAME, Manifest, StageRecord, read_manifest

__all__ = [
    "DEFAULT_FREE",
    "MANIFEST_NAME",
    "STAGES",
    "FilmRun",
    "Manifest",
    "RunRequest",
    "StageRecord",
    "check_request",
    "read_manifest",
    "run_film",
    "run_films",
]

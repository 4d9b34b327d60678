"""The run folder's manifest (``run.json``): what each stage was given, what it wrote, how long it took.

A stage is *current* when the manifest holds it with the same key (the hash of its inputs: the files' contents,
the options, the drogue version) and every output it names is on disk with the content it had. ``drogue run``
re-runs only the stages that are not, in order, so that a changed input re-runs what depends on it and
nothing else. Before a stage re-runs, it and every stage after it are taken out of the manifest (written at
once), so the manifest never says a stage is done whose output is being replaced; the stage's record goes
back in when its outputs are whole.

A file's content is hashed once: its size and modification time are kept beside the hash, and a file whose
size and time have not moved keeps the hash it had (as git's index does), so a run that changes nothing
reads no film again.
"""

from __future__ import annotations

import datetime
import hashlib
import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

from drogue import __version__
from drogue.atomic import write_atomic
from drogue.errors import DrogueError

MANIFEST_NAME = "run.json"
#: Bytes read at a time while hashing a file.
CHUNK_BYTES = 1 << 20


@dataclass(frozen=True)
class FileStamp:
    """A file's content hash with the size and modification time it was taken at.

    Attributes
    ----------
    path : str
        As given (an input) or relative to the run folder (an output).
    sha256 : str
    size : int
        Bytes.
    mtime_ns : int
        Modification time, ns since the epoch.
    """

    path: str
    sha256: str
    size: int
    mtime_ns: int


@dataclass
class StageRecord:
    """One stage's entry in the manifest.

    Attributes
    ----------
    name : str
    key : str
        The hash of ``inputs``: what decides whether the stage is current.
    inputs : dict
        The files it read (their content hashes) and its options, as JSON values.
    outputs : dict of str to FileStamp
        What it wrote, by role (``run``, ``scenario``, ``report`` ...), paths relative to the folder.
    seconds : float
        Wall time it took.
    finished_utc : str
        ISO 8601.
    version : str
        The drogue that ran it.
    note : str
        What it found, in a sentence, where it says one (the diagnosis's verdict's first): the run's headline.
    """

    name: str
    key: str
    inputs: dict
    outputs: dict[str, FileStamp]
    seconds: float
    finished_utc: str = ""
    version: str = __version__
    note: str = ""


@dataclass
class Manifest:
    """The run folder's record of its stages (:data:`MANIFEST_NAME` in ``folder``)."""

    folder: Path
    stages: dict[str, StageRecord] = field(default_factory=dict)
    film: str = ""  # the film's absolute path
    files: dict[str, FileStamp] = field(default_factory=dict)  # every input's last stamp, by its absolute path

    @property
    def path(self) -> Path:
        return self.folder / MANIFEST_NAME

    def current(self, name: str, key: str) -> StageRecord | None:
        """The stage's record if it ran with ``key`` and every output is on disk as it wrote it, else None."""
        record = self.stages.get(name)
        if record is None or record.key != key:
            return None
        for stamp in record.outputs.values():
            path = self.folder / stamp.path
            if not path.is_file() or stamp_file(path, stamp).sha256 != stamp.sha256:
                return None
        return record

    def digest(self, path: str | os.PathLike) -> str:
        """An input file's content hash (read again only where its size or time moved since the last run)."""
        where = str(Path(path).resolve())
        stamp = self.files[where] = stamp_file(where, self.files.get(where))
        return stamp.sha256

    def forget(self, name: str) -> None:
        """Take the stage out and write the manifest at once (it is about to be replaced)."""
        if self.stages.pop(name, None) is not None:
            self.write()

    def record(self, record: StageRecord) -> None:
        """Put a finished stage in (its outputs whole) and write the manifest."""
        record.finished_utc = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
        self.stages[record.name] = record
        self.write()

    def write(self) -> None:
        data = {
            "drogue_version": __version__,
            "film": self.film,
            "stages": {name: asdict(r) for name, r in self.stages.items()},
            "files": {name: asdict(stamp) for name, stamp in self.files.items()},
        }
        write_atomic(self.path, json.dumps(data, indent=2) + "\n")


def read_manifest(folder: str | os.PathLike) -> Manifest:
    """The folder's manifest; an empty one where there is none.

    Raises
    ------
    DrogueError
        A manifest that cannot be read (naming it and the field): the folder is not touched.
    """
    folder = Path(folder)
    path = folder / MANIFEST_NAME
    if not path.exists():
        return Manifest(folder)
    try:
        data = json.loads(path.read_text())
        stages = {}
        for name, r in data["stages"].items():
            outputs = {role: FileStamp(**stamp) for role, stamp in r["outputs"].items()}
            stages[name] = StageRecord(**{**r, "outputs": outputs})
        files = {name: FileStamp(**stamp) for name, stamp in data.get("files", {}).items()}
        return Manifest(folder, stages, str(data.get("film", "")), files)
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise DrogueError(f"{path}: not a drogue run manifest ({type(exc).__name__}: {exc}); move it away to start the folder afresh") from None


def stamp_file(path: str | os.PathLike, known: FileStamp | None = None, name: str | None = None) -> FileStamp:
    """The file's :class:`FileStamp`, its hash taken from ``known`` where its size and time match it."""
    path = Path(path)
    status = path.stat()
    if known is not None and known.size == status.st_size and known.mtime_ns == status.st_mtime_ns:
        return FileStamp(name or known.path, known.sha256, status.st_size, status.st_mtime_ns)
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        while chunk := handle.read(CHUNK_BYTES):
            digest.update(chunk)
    return FileStamp(name or str(path), digest.hexdigest(), status.st_size, status.st_mtime_ns)


def stage_key(inputs: dict) -> str:
    """The hash of a stage's inputs (JSON values, the drogue version added): equal inputs, equal key."""
    text = json.dumps({"inputs": inputs, "version": __version__}, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()

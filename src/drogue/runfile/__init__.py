"""The storage stage: every stage writes and reads its run file through this package.

A run file is MCAP with JSON-encoded channels whose schemas are JSON Schema, so
Foxglove and any MCAP reader can open it:

* Foxglove's well-known schema names where one fits (``foxglove.CameraCalibration``,
  ``foxglove.CompressedImage``, ``foxglove.ImageAnnotations``), drogue's own
  (``drogue.*``) elsewhere;
* ``log_time`` is the sample's BET as nanoseconds since the Unix epoch on the test
  date, so Foxglove's timeline shows the test's real clock;
* a ``provenance`` metadata record (drogue version, command line, input file
  hashes, git commit when there is one), a ``time_base`` record (the test date),
  and a ``run_status`` record (``complete`` or ``partial`` with the reason);
* configs and calibration files as attachments.

Files are written under a temporary name and renamed into place when finished, so
a crash never leaves a truncated file under the final name; an exception inside
the writer still finishes the file, marked ``partial``, so work already done is
kept.

Modules: this one (writing, reading, series and CSV), :mod:`~drogue.runfile.foxglove`
(Foxglove's schemas and message builders), :mod:`~drogue.runfile.integrity` (damaged
and cut-off files: the scan, the check, recovery).
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import shlex
import struct
import subprocess
import sys
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

if TYPE_CHECKING:
    from drogue.angles import AngleSeries
    from drogue.camera import Camera
from drogue.atomic import write_atomic
from drogue.errors import DrogueError
from drogue.runfile.foxglove import FOXGLOVE_SCHEMAS as FOXGLOVE_SCHEMAS
from drogue.runfile.foxglove import camera_calibration_message as camera_calibration_message
from drogue.runfile.foxglove import camera_from_calibration_message as camera_from_calibration_message
from drogue.runfile.foxglove import compressed_image_message as compressed_image_message
from drogue.runfile.foxglove import decode_compressed_image as decode_compressed_image
from drogue.timebase import PA1_TEST_DATE, bet_to_log_time_ns, log_time_ns_to_bet

ANGLES_SCHEMA = "drogue.DrogueAngles"

def angles_schema(chutes: int) -> dict[str, Any]:
    """JSON Schema of a drogue angle series sample (``drogue.DrogueAngles``).

    Flat, so Foxglove's Plot panel plots every field: ``bet_s``, the effective
    ``pitch_deg``/``yaw_deg`` and per chute ``chuteN_pitch_deg``/``chuteN_yaw_deg``;
    other numeric fields (uncertainties, status codes) may follow.
    """
    props: dict[str, Any] = {
        "bet_s": {"type": "number", "description": "BET, seconds of day"},
        "pitch_deg": {"type": "number", "description": "effective drogue pitch atan2(d_z, d_x), deg"},
        "yaw_deg": {"type": "number", "description": "effective drogue yaw atan2(d_y, d_x), deg"},
    }
    for n in range(1, chutes + 1):
        props[f"chute{n}_pitch_deg"] = {"type": "number", "description": f"chute {n} pitch, deg"}
        props[f"chute{n}_yaw_deg"] = {"type": "number", "description": f"chute {n} yaw, deg"}
    return {"title": ANGLES_SCHEMA, "type": "object", "properties": props, "required": ["bet_s", "pitch_deg", "yaw_deg"]}


# --- provenance -----------------------------------------------------------------------------


def sha256_file(path: str | os.PathLike, chunk_bytes: int = 1 << 20) -> str:
    """SHA-256 of a file, hex."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        while block := f.read(chunk_bytes):
            digest.update(block)
    return digest.hexdigest()


def git_commit() -> str:
    """The git commit of drogue's own source tree, or "" outside a checkout."""
    try:
        out = subprocess.run(
            ["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "HEAD"],
            capture_output=True, text=True, timeout=5, check=False,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return ""
    return out.stdout.strip() if out.returncode == 0 else ""


def provenance(inputs: Iterable[str | os.PathLike] = (), argv: list[str] | None = None) -> dict[str, str]:
    """The provenance metadata record: version, command line, input hashes, git commit."""
    from drogue import __version__

    hashes = {str(p): sha256_file(p) for p in inputs}
    return {
        "drogue_version": __version__,
        "python": sys.version.split()[0],
        "command_line": shlex.join(sys.argv if argv is None else argv),
        "input_sha256": json.dumps(hashes, sort_keys=True),
        "git_commit": git_commit(),
        "created_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
    }


# --- writing --------------------------------------------------------------------------------


MAGIC = b"\x89MCAP0\r\n"
CHUNK_BYTES = 32 * 1024
"""MCAP chunk size: small enough that damage costs little and a killed run leaves all but its
last few frames in whole chunks; large enough to compress well."""


def kept_partial_path(target: Path) -> Path:
    """Where a failed or interrupted run's file goes when an earlier file holds the target's name:
    ``<stem>.partial<suffix>`` beside it (the earlier file is never replaced by a partial one)."""
    return target.with_name(f"{target.stem}.partial{target.suffix}")


def partial_path(target: Path) -> Path:
    """Where a run file is written before it is renamed into place: ``.<name>.<host>-<pid>.partial``
    beside it (the host too, for workers of a cluster writing to one shared folder)."""
    import socket

    return target.with_name(f".{target.name}.{socket.gethostname()}-{os.getpid()}.partial")


class RunWriter:
    """Write a run file atomically.

    Use as a context manager::

        with RunWriter("run.mcap", provenance(inputs=[video])) as run:
            run.add_topic("/drogue/angles", ANGLES_SCHEMA, angles_schema(2))
            run.write("/drogue/angles", bet_s, {"bet_s": bet_s, "pitch_deg": ...})

    On a clean exit the file is marked ``complete`` and renamed over ``path``; if the
    block raises (or is interrupted), what was written is still finished into a valid
    file marked ``partial`` with the reason, and the exception propagates. A partial
    file never replaces an earlier file at ``path``: it is then kept beside it as
    ``<stem>.partial<suffix>`` (:func:`kept_partial_path`); :attr:`written` says where.

    Parameters
    ----------
    path : path
        Final file name.
    provenance_record : dict of str to str
        From :func:`provenance`.
    test_date : date
        The day BET seconds are counted on.
    """

    def __init__(self, path: str | os.PathLike, provenance_record: Mapping[str, str], test_date: dt.date = PA1_TEST_DATE):
        self.path = Path(path)
        self.test_date = test_date
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = partial_path(self.path)
        self._stream = open(self._tmp, "wb")
        self._writer = Writer(self._stream, compression=CompressionType.ZSTD, chunk_size=CHUNK_BYTES, enable_data_crcs=True)
        self._writer.start(profile="", library="drogue")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._finished = False
        self.written: Path | None = None
        """Where the finished file is (``path``, or the kept partial beside it), once closed."""
        self._writer.add_metadata("provenance", dict(provenance_record))
        self._writer.add_metadata("time_base", {"test_date": test_date.isoformat(), "log_time": "BET as ns since the Unix epoch on test_date (UTC)"})

    def __enter__(self) -> RunWriter:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None) -> None:
        if exc_type is None:
            self.close()
        else:
            reason = "interrupted by the user" if exc_type is KeyboardInterrupt else f"{exc_type.__name__}: {exc}"
            self.close(partial_reason=reason)

    def add_topic(self, topic: str, schema_name: str, schema: Mapping[str, Any] | None = None, metadata: Mapping[str, str] | None = None) -> None:
        """Register a JSON channel. ``schema`` may be omitted for Foxglove's well-known names."""
        if topic in self._channels:
            raise ValueError(f"topic {topic} is already registered")
        if schema is None:
            if schema_name not in FOXGLOVE_SCHEMAS:
                raise ValueError(f"schema {schema_name} is not a known Foxglove schema: pass its JSON Schema")
            schema = FOXGLOVE_SCHEMAS[schema_name]
        if schema_name not in self._schemas:
            self._schemas[schema_name] = self._writer.register_schema(
                name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode()
            )
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding="json", schema_id=self._schemas[schema_name], metadata=dict(metadata or {})
        )

    def _channel(self, topic: str) -> int:
        try:
            return self._channels[topic]
        except KeyError:
            raise ValueError(f"topic {topic} is not registered: call add_topic first") from None

    def write(self, topic: str, bet_s: float, message: Mapping[str, Any]) -> None:
        """Write one JSON message at the given BET (NaN numbers become null)."""
        channel = self._channel(topic)
        log_time = bet_to_log_time_ns(bet_s, self.test_date)
        data = json.dumps(jsonable(message), allow_nan=False).encode()
        self._writer.add_message(channel_id=channel, log_time=log_time, data=data, publish_time=log_time)

    def write_raw(self, topic: str, log_time_ns: int, data: bytes, publish_time_ns: int | None = None) -> None:
        """Write an already-encoded message (copying a run file's messages unchanged)."""
        self._writer.add_message(channel_id=self._channel(topic), log_time=int(log_time_ns), data=data,
                                 publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns))  # fmt: skip

    def flush(self) -> None:
        """Hand what was written so far to the operating system: the chunks already finished
        survive the process being killed (the chunk being filled does not)."""
        self._stream.flush()

    def write_frame(self, topic: str, frame: pd.DataFrame, bet_column: str = "bet_s") -> None:
        """Write each row of a table as one message on ``topic``, logged at its BET (NaN becomes null).

        Numbers are written with 15 decimals (pandas' JSON encoder, 4x faster than
        encoding row by row: a run file holds a few messages per frame).
        """
        self.write_frames({topic: frame}, bet_column)

    def write_frames(self, tables: Mapping[str, pd.DataFrame], bet_column: str = "bet_s") -> None:
        """Write tables of equal length row by row across the topics (row 0 of every topic, then
        row 1, ...), so that a file cut anywhere holds the same rows of each, to one."""
        streams = []
        for topic, frame in tables.items():
            channel = self._channel(topic)
            log_times = [bet_to_log_time_ns(b, self.test_date) for b in frame[bet_column].to_numpy(dtype=np.float64).tolist()]
            lines = frame.to_json(orient="records", lines=True, double_precision=15).splitlines() if len(frame) else []
            streams.append((channel, log_times, lines))
        for row in range(max((len(lines) for _, _, lines in streams), default=0)):
            for channel, log_times, lines in streams:
                if row < len(lines):
                    self._writer.add_message(channel_id=channel, log_time=log_times[row], data=lines[row].encode(), publish_time=log_times[row])

    def attach(self, name: str, data: bytes, media_type: str = "application/octet-stream") -> None:
        """Attach a file's bytes (a config, a calibration) under ``name``."""
        now = dt.datetime.now(dt.UTC)
        stamp = int(now.timestamp() * 1e9)
        self._writer.add_attachment(create_time=stamp, log_time=stamp, name=name, media_type=media_type, data=data)

    def attach_file(self, path: str | os.PathLike, name: str | None = None, media_type: str | None = None) -> None:
        """Attach a file from disk; the media type is guessed from its suffix."""
        path = Path(path)
        guessed = {".yaml": "application/yaml", ".yml": "application/yaml", ".csv": "text/csv", ".json": "application/json"}
        self.attach(name or path.name, path.read_bytes(), media_type or guessed.get(path.suffix.lower(), "application/octet-stream"))

    def add_metadata(self, name: str, record: Mapping[str, Any]) -> None:
        """A metadata record; non-string values are stored as JSON text."""
        self._writer.add_metadata(name, {str(k): v if isinstance(v, str) else json.dumps(jsonable(v)) for k, v in record.items()})

    def close(self, partial_reason: str | None = None, whole: bool = False) -> Path:
        """Finish the file and rename it into place (a partial one beside an earlier file, never
        over it, unless ``whole``: a file that is all it can be, though its content is partial, as a
        recovery or a rewrite of a partial run). Idempotent. The path written."""
        if self._finished:
            return self.written or self.path
        status = {"status": "complete"} if partial_reason is None else {"status": "partial", "reason": partial_reason}
        self._writer.add_metadata("run_status", status)
        self._writer.finish()
        self._stream.close()
        replace = partial_reason is None or whole or not self.path.exists()
        target = self.path if replace else kept_partial_path(self.path)
        os.replace(self._tmp, target)
        self._finished, self.written = True, target
        return target

    def discard(self) -> None:
        """Drop what was written (a run that failed before it computed anything): no file is left
        and the earlier one at ``path`` stays as it was. Idempotent."""
        if self._finished:
            return
        self._stream.close()
        self._tmp.unlink(missing_ok=True)
        self._finished = True


def jsonable(value: Any) -> Any:
    """``value`` with numpy types made plain and NaN or infinite numbers made None (JSON null)."""
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return jsonable(value.tolist())
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    return value


# --- reading --------------------------------------------------------------------------------


@dataclass(frozen=True)
class TopicInfo:
    """One channel of a run file."""

    topic: str
    schema_name: str
    message_count: int
    start_bet_s: float | None
    end_bet_s: float | None


@dataclass
class Run:
    """A run file as read: topics, metadata, attachments; messages as DataFrames on demand.

    Attributes
    ----------
    path : Path
    topics : dict of str to TopicInfo
    metadata : dict of str to dict of str to str
    attachments : dict of str to bytes
    test_date : date
    """

    path: Path
    topics: dict[str, TopicInfo]
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    test_date: dt.date
    _cache: dict[str, pd.DataFrame] = field(default_factory=dict, repr=False)

    def camera(self) -> Camera | None:
        """The film's camera model from the run's ``/camera/calibration`` message (None if it has none)."""
        if "/camera/calibration" not in self.topics:
            return None
        return camera_from_calibration_message(self.messages("/camera/calibration")[0])

    def input_sha256(self) -> dict[str, str]:
        """The inputs the run was made from, as its provenance records them: path -> SHA-256."""
        return json.loads(self.metadata.get("provenance", {}).get("input_sha256", "{}") or "{}")

    def metadata_json(self, record: str, key: str, default: Any = None) -> Any:
        """A metadata value decoded from the JSON text it is stored as (a plain string as it is)."""
        value = self.metadata.get(record, {}).get(key)
        if value is None:
            return default
        try:
            return json.loads(value)
        except (TypeError, ValueError):
            return value

    @property
    def status(self) -> str:
        """``complete`` or ``partial``."""
        return self.metadata.get("run_status", {}).get("status", "unknown")

    def topics_with_schema(self, schema_name: str) -> list[str]:
        """Topics whose schema is ``schema_name``, in file order."""
        return [t.topic for t in self.topics.values() if t.schema_name == schema_name]

    def _decoded(self, topic: str) -> Iterator[tuple[int, dict[str, Any]]]:
        """(log time, decoded JSON) of a topic's messages in log-time order, chunk CRCs checked;
        damage found on the way is the one-line error of :func:`read_run`."""
        if topic not in self.topics:
            raise DrogueError(f"{self.path}: no topic {topic} (have: {', '.join(self.topics) or 'none'})")
        try:
            with open(self.path, "rb") as f:
                for _, _, message in make_reader(f, validate_crcs=True).iter_messages(topics=[topic], log_time_order=True):
                    yield message.log_time, json.loads(message.data)
        except _DAMAGE as exc:
            from drogue.runfile.integrity import damage_error

            raise damage_error(self.path, exc) from None

    def messages(self, topic: str) -> list[dict[str, Any]]:
        """The decoded JSON messages of a topic, in log-time order."""
        return [value for _, value in self._decoded(topic)]

    def message_at(self, topic: str, index: int) -> dict[str, Any]:
        """The ``index``-th decoded message of a topic (log-time order), without keeping the others."""
        for i, (_, value) in enumerate(self._decoded(topic)):
            if i == index:
                return value
        raise DrogueError(f"{self.path}: {topic} has {self.topics[topic].message_count} messages, no message {index}")

    def frame(self, topic: str) -> pd.DataFrame:
        """A topic's messages as a DataFrame (nested fields flattened with dots).

        Columns ``log_time_ns`` and ``bet_s`` come first (BET from the log time
        unless the messages carry their own ``bet_s``).
        """
        if topic in self._cache:
            return self._cache[topic]
        decoded = list(self._decoded(topic))
        times = [t for t, _ in decoded]
        rows = [value for _, value in decoded]
        table = pd.json_normalize(rows) if rows else pd.DataFrame()
        times_ns = np.asarray(times, dtype=np.int64)
        if "bet_s" not in table.columns:
            table.insert(0, "bet_s", log_time_ns_to_bet(times_ns, self.test_date))
        table.insert(0, "log_time_ns", times_ns)
        table = table.astype({c: float for c in table.columns if table[c].dtype == object and _all_number_or_none(table[c])})
        self._cache[topic] = table
        return table


def vent_track(run: Run, chute: str) -> pd.DataFrame:
    """A chute's ``/track/<chute>`` table with its forward-backward drift filled in from
    ``/track/forward_backward`` (where ``track`` writes it once the backward passes end; the
    tracks themselves are written as the film is tracked)."""
    table = run.frame(f"/track/{chute}")
    column = f"{chute}_fb_error_px"
    if "/track/forward_backward" in run.topics:
        drift = run.frame("/track/forward_backward")
        if column in drift.columns and "frame" in drift.columns:
            table = table.copy()
            table["fb_error_px"] = table["frame"].map(dict(zip(drift["frame"], drift[column].astype(float), strict=True))).astype(float)
    return table


def _all_number_or_none(column: pd.Series) -> bool:
    values = [v for v in column if v is not None]
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


def rewrite_run(path: str | os.PathLike, add, drop_topics: tuple[str, ...] = (), drop_metadata: tuple[str, ...] = ()) -> Path:
    """Rewrite a run file with more in it, atomically: every schema, channel, message, attachment and metadata record
    copied as it is (but the topics starting with a ``drop_topics`` prefix and the ``drop_metadata`` records, which
    ``add`` replaces), then ``add(writer)`` called with the :class:`RunWriter`. The provenance, the time base and the
    run status stay the original's.
    """
    path = Path(path)
    run = read_run(path)
    keep = [t for t in run.topics if not t.startswith(drop_topics)]
    reason = run.metadata.get("run_status", {}).get("reason", "") if run.status == "partial" else None
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {c.topic: summary.schemas.get(c.schema_id) for c in summary.channels.values()}
        channels = {c.topic: c for c in summary.channels.values()}
    writer = RunWriter(path, run.metadata.get("provenance", {}), run.test_date)
    try:
        for topic in keep:
            schema = schemas[topic]
            writer.add_topic(topic, schema.name, json.loads(schema.data), metadata=channels[topic].metadata)
        with open(path, "rb") as f:
            for _, channel, message in make_reader(f).iter_messages(topics=keep, log_time_order=False):
                writer.write_raw(channel.topic, message.log_time, message.data, message.publish_time)
            for name, data in run.attachments.items():
                writer.attach(name, data)
        for name, record in run.metadata.items():
            if name not in ("provenance", "time_base", "run_status") and name not in drop_metadata:
                writer._writer.add_metadata(name, dict(record))
        add(writer)
    except BaseException:
        writer.discard()  # the original stays as it was
        raise
    return writer.close(partial_reason=reason, whole=True)


#: What the mcap and zstandard libraries raise on bytes that are not what they should be
_DAMAGE = (McapError, ValueError, EOFError, OSError, KeyError, IndexError, struct.error, UnicodeDecodeError, MemoryError,
           OverflowError, AssertionError, TypeError, AttributeError, zstandard.ZstdError)  # fmt: skip


def read_run(path: str | os.PathLike) -> Run:
    """Open a run file and read its summary, metadata and attachments.

    The file's CRCs are checked (the data section's, the summary's, every chunk's as its
    messages are read), so a damaged file is found here, not later.

    Raises
    ------
    DrogueError
        The file is missing, is not MCAP, is cut off or damaged: one line naming what is
        damaged (the record, its offset, the topics in it) and pointing at ``drogue recover``.
    """
    from drogue.runfile.integrity import damage_error

    path = Path(path)
    if not path.is_file():
        raise DrogueError(f"{path}: run file not found")
    if path.name.startswith(".") and path.name.endswith(".partial"):
        raise DrogueError(f"{path}: a leftover of an interrupted run (killed, or its machine lost), not a run file: "
                          f"`drogue recover {path}` writes what it holds into one")  # fmt: skip
    try:
        _check_crcs(path)
        with open(path, "rb") as f:
            reader = make_reader(f, validate_crcs=True)
            summary = reader.get_summary()
            if summary is None:
                raise DrogueError(f"{path}: MCAP file has no summary section (truncated, or not written by a finished run)")
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            attachments = {a.name: bytes(a.data) for a in reader.iter_attachments()}
        bounds = _channel_time_bounds(path)
    except DrogueError as exc:
        raise damage_error(path, exc) from None
    except _DAMAGE as exc:
        raise damage_error(path, exc) from None
    time_base = metadata.get("time_base", {})
    try:
        test_date = dt.date.fromisoformat(time_base["test_date"]) if "test_date" in time_base else PA1_TEST_DATE
    except ValueError:
        raise DrogueError(f"{path}: metadata 'time_base' field 'test_date': {time_base['test_date']!r} is not a date") from None
    counts = summary.statistics.channel_message_counts if summary.statistics else {}
    topics: dict[str, TopicInfo] = {}
    for channel_id, channel in sorted(summary.channels.items()):
        schema = summary.schemas.get(channel.schema_id)
        lo, hi = bounds.get(channel_id, (None, None))
        topics[channel.topic] = TopicInfo(
            topic=channel.topic,
            schema_name=schema.name if schema else "",
            message_count=int(counts.get(channel_id, 0)),
            start_bet_s=None if lo is None else float(log_time_ns_to_bet(lo, test_date)),
            end_bet_s=None if hi is None else float(log_time_ns_to_bet(hi, test_date)),
        )
    return Run(path=path, topics=topics, metadata=metadata, attachments=attachments, test_date=test_date)


def _check_crcs(path: Path) -> None:
    """The data section's and the summary's CRCs against their bytes (files that carry them);
    raises ValueError on a mismatch, a missing footer or magic."""
    size = path.stat().st_size
    with open(path, "rb") as f:
        if size < 8 + 8 + 29 or f.read(8) != MAGIC:
            raise ValueError("no MCAP magic at the start")
        f.seek(size - 8 - 29)
        footer = f.read(29 + 8)
        if footer[-8:] != MAGIC or footer[0] != 0x02:
            raise ValueError("no footer at the end")
        summary_start, _, summary_crc = struct.unpack_from("<QQI", footer, 9)
        if summary_start == 0 or summary_start > size - 37:
            return
        f.seek(summary_start - 13)
        data_end = f.read(13)
        if data_end[0] != 0x0F:
            raise ValueError("no data end record before the summary")
        (data_crc,) = struct.unpack_from("<I", data_end, 9)
        if data_crc and _crc32(f, 0, summary_start - 13) != data_crc:
            raise ValueError("the data section's CRC does not match")
        if summary_crc and _crc32(f, summary_start, size - 8 - 4 - summary_start) != summary_crc:
            raise ValueError("the summary's CRC does not match")


def _crc32(f, start: int, length: int, block: int = 1 << 22) -> int:
    import zlib

    f.seek(start)
    crc = 0
    while length > 0:
        data = f.read(min(block, length))
        if not data:
            raise EOFError("the file is shorter than its footer says")
        crc = zlib.crc32(data, crc)
        length -= len(data)
    return crc


def _channel_time_bounds(path: Path) -> dict[int, tuple[int, int]]:
    """Earliest and latest log time per channel (one pass over the messages)."""
    bounds: dict[int, tuple[int, int]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f, validate_crcs=True).iter_messages():
            lo, hi = bounds.get(channel.id, (message.log_time, message.log_time))
            bounds[channel.id] = (min(lo, message.log_time), max(hi, message.log_time))
    return bounds


# --- interchange CSV ----------------------------------------------------------------------------


def angles_interchange_table(run: Run, topic: str) -> pd.DataFrame:
    """An angle-series topic in the interchange form of docs/conventions.md.

    Columns: ``time_s`` (BET seconds of day), ``pitch_deg``, ``yaw_deg``, then the
    per-chute and any other numeric columns of the messages.
    """
    table = run.frame(topic).drop(columns=["log_time_ns"])
    table = table.rename(columns={"bet_s": "time_s"})
    first = ["time_s", "pitch_deg", "yaw_deg"]
    rest = [c for c in table.columns if c not in first and pd.api.types.is_numeric_dtype(table[c])]
    return table[first + rest]


def topic_file_stem(topic: str) -> str:
    """A file name for a topic: ``/drogue/angles`` -> ``drogue_angles``."""
    stem = "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in topic.strip("/"))
    return stem or "topic"


def export_csv(run: Run, out_dir: str | os.PathLike) -> list[Path]:
    """Write every angle-series topic of a run as an interchange CSV in ``out_dir``.

    Returns the files written. Raises a :class:`DrogueError` if the run has no
    angle series.
    """
    topics = run.topics_with_schema(ANGLES_SCHEMA)
    if not topics:
        raise DrogueError(f"{run.path}: no angle series ({ANGLES_SCHEMA}) topic to export")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for topic in topics:
        target = out_dir / f"{topic_file_stem(topic)}.csv"
        written.append(write_atomic(target, angles_interchange_table(run, topic).to_csv(index=False, float_format="%.6f")))
    return written


def read_angle_series(path: str | os.PathLike, topic: str | None = None, kind: str | None = None) -> AngleSeries:
    """Read drogue angles from an interchange CSV or a run file, as an :class:`~drogue.angles.AngleSeries`.

    CSV: a ``time_s`` column (BET seconds of day; ``bet_s`` as a synthetic film's truth names it), and the effective drogue's
    ``pitch_deg``, ``yaw_deg`` or per chute ``<chute>_pitch_deg``, ``<chute>_yaw_deg``
    (``chute1_pitch_deg``, ...) or both; blank cells are samples not measured (NaN).
    Run file: the ``drogue.DrogueAngles`` topic ``topic`` (default the first), or a
    Monte Carlo's ``/monte_carlo/bands``, whose median (``*_p50``) is the series.

    Samples not measured stay NaN (a lost vent, a gap): every consumer counts what it
    leaves out. :meth:`AngleSeries.check` refuses them where every sample is needed.

    Parameters
    ----------
    kind : str, optional
        What the series is (:data:`~drogue.angles.SERIES_KINDS`); by default from the
        run file (its ``tracking`` or ``simulation`` metadata, a truth or a Monte Carlo
        topic), ``table`` for a CSV.

    Raises
    ------
    DrogueError
        Naming the file and the missing column or topic, a time that is not a number,
        not increasing, or a cell that is not a number.
    """
    path = Path(path)
    if not path.is_file():
        raise DrogueError(f"{path}: angle series file not found")
    if path.suffix.lower() == ".mcap":
        return run_angle_series(read_run(path), topic, kind)
    try:
        table = pd.read_csv(path, comment="#", skipinitialspace=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise DrogueError(f"{path}: not a readable CSV ({str(exc).splitlines()[0]})") from None
    if "time_s" not in table.columns and "bet_s" in table.columns:  # a synthetic film's truth CSV names its time bet_s
        table = table.rename(columns={"bet_s": "time_s"})
    truth = path.name.endswith(".truth.csv")
    return _series_from_table(table, str(path), str(path), kind or ("truth" if truth else "table"), "")


def run_angle_series(run: Run, topic: str | None = None, kind: str | None = None) -> AngleSeries:
    """:func:`read_angle_series` of a run file already open."""
    table, found_kind, where = _run_angle_table(run, topic)
    partial = run.metadata.get("run_status", {}).get("reason", "") or "partial" if run.status == "partial" else ""
    return _series_from_table(table, where, str(run.path), kind or found_kind, partial)


def _series_from_table(table: pd.DataFrame, where: str, source: str, kind: str, partial: str) -> AngleSeries:
    """An angle table (a CSV's columns) as an AngleSeries; ``where`` names it in messages."""
    from drogue.angles import AngleSeries

    if "time_s" not in table.columns:
        raise DrogueError(f"{where}: column 'time_s' (BET seconds of day) is missing")
    # per-chute angle columns; a run's uncertainties (sigma_pitch_deg, chute1_sigma_pitch_deg) are not chutes
    chutes = [c[: -len("_pitch_deg")] for c in table.columns if c.endswith("_pitch_deg") and c != "pitch_deg"
              and not (c.startswith("sigma_") or c.endswith("_sigma_pitch_deg"))]  # fmt: skip
    for chute in chutes:
        if f"{chute}_yaw_deg" not in table.columns:
            raise DrogueError(f"{where}: column '{chute}_yaw_deg' is missing")
    has_effective = "pitch_deg" in table.columns or "yaw_deg" in table.columns
    if has_effective and not {"pitch_deg", "yaw_deg"} <= set(table.columns):
        raise DrogueError(f"{where}: column '{'yaw_deg' if 'pitch_deg' in table.columns else 'pitch_deg'}' is missing")
    if not chutes and not has_effective:
        raise DrogueError(f"{where}: no angle columns: pitch_deg and yaw_deg (the effective drogue), or per chute "
                          "<chute>_pitch_deg and <chute>_yaw_deg (e.g. chute1_pitch_deg)")  # fmt: skip
    columns = ["time_s", *(["pitch_deg", "yaw_deg"] if has_effective else []), *[f"{k}_{a}" for k in chutes for a in ("pitch_deg", "yaw_deg")]]
    numeric = {c: _numeric_column(table[c], where, c) for c in columns}
    time = numeric["time_s"]
    if time.size == 0:
        raise DrogueError(f"{where}: no samples")
    if not np.isfinite(time).all():
        raise DrogueError(f"{where}: row {int(np.nonzero(~np.isfinite(time))[0][0]) + 1}: time_s is missing")
    steps = np.diff(time)
    if np.any(steps <= 0):
        i = int(np.nonzero(steps <= 0)[0][0]) + 1
        raise DrogueError(f"{where}: row {i + 1}: time_s {time[i]:.6f} does not increase (the row before has {time[i - 1]:.6f})")
    return AngleSeries(
        bet_s=time,
        pitch_deg=np.array([numeric[f"{k}_pitch_deg"] for k in chutes]).reshape(len(chutes), time.size),
        yaw_deg=np.array([numeric[f"{k}_yaw_deg"] for k in chutes]).reshape(len(chutes), time.size),
        chute_names=tuple(chutes), source=source,
        effective_pitch_deg=numeric["pitch_deg"] if has_effective else None,
        effective_yaw_deg=numeric["yaw_deg"] if has_effective else None,
        kind=kind, partial_reason=partial,
    )  # fmt: skip


def _numeric_column(column: pd.Series, where: str, name: str) -> np.ndarray:
    """A column's numbers, blank cells NaN; a cell that is text is an error naming its row."""
    values = pd.to_numeric(column, errors="coerce")
    bad = values.isna() & column.notna() & (column.astype(str).str.strip() != "")
    if bad.any():
        i = int(np.nonzero(bad.to_numpy())[0][0])
        raise DrogueError(f"{where}: row {i + 1}: {name} is {column.iloc[i]!r}, not a number")
    return values.to_numpy(dtype=float)


def _run_angle_table(run: Run, topic: str | None) -> tuple[pd.DataFrame, str, str]:
    """The angle table of a run file (columns as a CSV's), its kind, and a name for messages."""
    if topic is None and "/monte_carlo/bands" in run.topics:
        bands = run.frame("/monte_carlo/bands")
        median = {c[: -len("_p50")]: bands[c] for c in bands.columns if c.endswith("_p50")}
        return pd.DataFrame({"time_s": bands["bet_s"], **median}), "monte_carlo", f"{run.path}: /monte_carlo/bands"
    topics = [topic] if topic else run.topics_with_schema(ANGLES_SCHEMA)
    if not topics:
        raise DrogueError(f"{run.path}: no angle series ({ANGLES_SCHEMA}) topic")
    table = run.frame(topics[0]).rename(columns={"bet_s": "time_s"})
    if "tracking" in run.metadata:
        kind = "tracked"
    elif "simulation" in run.metadata:
        kind = "simulated"
    elif topics[0].startswith("/truth/"):
        kind = "truth"
    else:
        kind = "table"
    return table, kind, f"{run.path}: {topics[0]}"

"""Reading run files: :func:`read_run` (checked, damage a one-line error), :class:`Run` (topics as
DataFrames, metadata, attachments), and :func:`rewrite_run` (a run file read and written back with changes)."""

from __future__ import annotations

import datetime as dt
import json
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import pandas as pd
import zstandard
from mcap.exceptions import McapError
from mcap.reader import make_reader

if TYPE_CHECKING:
    from drogue.camera import Camera
    from drogue.vehicle import Vehicle
import tempfile
import zlib

from drogue.errors import DrogueError
from drogue.runfile.foxglove import camera_from_calibration_message
from drogue.runfile.integrity import MAGIC, damage_error
from drogue.runfile.writer import RunWriter
from drogue.timebase import PA1_TEST_DATE, log_time_ns_to_bet
from drogue.vehicle import load_vehicle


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
    def hand_marks(self) -> list[dict]:
        """The hand marks a tracked run was corrected with (``track --marks``: frame, chute, u_px, v_px, sigma_px);
        empty for a track the tracker made alone."""
        return list(self.metadata_json("tracking", "marks", []) or [])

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


def run_summary(run: Run, path: str | os.PathLike) -> dict:
    """What ``drogue info`` says of a run file: its status, test date, BET range (s of day), topics with their message
    counts and BET ranges, metadata records, attachments, provenance, frame rate and hand marks."""
    topics = [
        {"topic": t.topic, "schema": t.schema_name, "messages": t.message_count, "start_bet_s": t.start_bet_s, "end_bet_s": t.end_bet_s}
        for t in run.topics.values()
    ]
    starts = [t.start_bet_s for t in run.topics.values() if t.start_bet_s is not None]
    ends = [t.end_bet_s for t in run.topics.values() if t.end_bet_s is not None]
    return {
        "file": str(path),
        "status": run.status,
        "status_reason": run.metadata.get("run_status", {}).get("reason", ""),
        "test_date": run.test_date.isoformat(),
        "start_bet_s": min(starts) if starts else None,
        "end_bet_s": max(ends) if ends else None,
        "topics": topics,
        "metadata": sorted(run.metadata),
        "attachments": sorted(run.attachments),
        "provenance": run.metadata.get("provenance", {}),
        "frame_rate": {k: run.metadata_json("frame_rate", k) for k in run.metadata.get("frame_rate", {})} or None,
        "hand_marks": run.hand_marks,
    }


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


def attached_camera(run: Run) -> Camera | None:
    """The calibration file attached to a run (``calibration.yaml``), loaded; None if it carries none."""
    from drogue.calibration import load_camera  # pydantic, which reading a run file otherwise never needs

    return _load_attached(run, "calibration.yaml", load_camera)


def attached_vehicle(run: Run) -> Vehicle | None:
    """The vehicle file attached to a run (``vehicle.yaml``), loaded; None if it carries none."""
    return _load_attached(run, "vehicle.yaml", load_vehicle)


class Attachments(NamedTuple):
    """A run file's attached calibration and vehicle files, loaded (None where it carries none)."""

    camera: Camera | None
    vehicle: Vehicle | None


def run_attachments(path: str | os.PathLike) -> Attachments:
    """The calibration and vehicle files attached to the run file at ``path``, loaded; none for a file that is not a
    run file (an interchange CSV)."""
    if Path(path).suffix.lower() != ".mcap":
        return Attachments(None, None)
    run = read_run(path)
    return Attachments(attached_camera(run), attached_vehicle(run))


def _load_attached(run: Run, name: str, load):
    """An attachment written to a temporary file and loaded from it (the loaders read files), or None."""
    data = run.attachments.get(name)
    if data is None:
        return None
    with tempfile.TemporaryDirectory() as folder:
        target = Path(folder) / name
        target.write_bytes(data)
        return load(target)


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
_DAMAGE = (
    McapError,
    ValueError,
    EOFError,
    OSError,
    KeyError,
    IndexError,
    struct.error,
    UnicodeDecodeError,
    MemoryError,
    OverflowError,
    AssertionError,
    TypeError,
    AttributeError,
    zstandard.ZstdError,
)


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
    path = Path(path)
    if not path.is_file():
        raise DrogueError(f"{path}: run file not found")
    if path.name.startswith(".") and path.name.endswith(".partial"):
        raise DrogueError(
            f"{path}: a leftover of an interrupted run (killed, or its machine lost), not a run file: "
            f"`drogue recover {path}` writes what it holds into one"
        )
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

"""Writing run files: :class:`RunWriter` (atomic, a failed run kept as a partial beside the output), and the
JSON form of values."""

from __future__ import annotations

import datetime as dt
import json
import os
import socket
from collections.abc import Mapping
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import pandas as pd
from mcap.writer import CompressionType, Writer

from drogue.runfile.foxglove import FOXGLOVE_SCHEMAS
from drogue.timebase import PA1_TEST_DATE, bet_to_log_time_ns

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
            self._schemas[schema_name] = self._writer.register_schema(name=schema_name, encoding="jsonschema", data=json.dumps(schema).encode())
        self._channels[topic] = self._writer.register_channel(
            topic=topic, message_encoding="json", schema_id=self._schemas[schema_name], metadata=dict(metadata or {})
        )

    def has_topic(self, topic: str) -> bool:
        """Whether ``topic`` is registered."""
        return topic in self._channels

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
        self._writer.add_message(
            channel_id=self._channel(topic),
            log_time=int(log_time_ns),
            data=data,
            publish_time=int(log_time_ns if publish_time_ns is None else publish_time_ns),
        )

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

"""Damaged and cut-off run files: a record-by-record scan that says what is sound and what
is not, the check behind ``drogue info --check``, and ``drogue recover``.

The scan reads the MCAP file as its records (opcode, length, content), not through the
summary, so it works on a file without one (cut off, or left by a killed run) and on one
whose summary is damaged. A record that does not parse, a chunk whose compressed data or
CRC is wrong, an attachment whose CRC is wrong, a summary that disagrees with the content:
each is a :class:`Damage` naming the record, its byte offset and, for a chunk, the topics
in it (from the message indexes that follow it). After a damaged record whose length
cannot be trusted, the scan finds the next record that parses (a chunk, a metadata record,
an attachment, the data end) and goes on from there.

:func:`recover_run` writes everything sound into a new run file, marked ``partial`` with
the reason and the count of what was kept and lost (like the mcap CLI's ``recover``).
"""

from __future__ import annotations

import datetime as dt
import io
import json
import mmap
import os
import struct
import zlib
from collections import Counter
from collections.abc import Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.records import Attachment, Channel, Chunk, DataEnd, Footer, Message, MessageIndex, Metadata, Schema, Statistics
from mcap.stream_reader import breakup_chunk

from drogue.errors import DrogueError
from drogue.runfile.writer import RunWriter
from drogue.timebase import PA1_TEST_DATE

MAGIC = b"\x89MCAP0\r\n"
_HEADER, _FOOTER, _SCHEMA, _CHANNEL, _MESSAGE, _CHUNK, _MESSAGE_INDEX = 0x01, 0x02, 0x03, 0x04, 0x05, 0x06, 0x07
_ATTACHMENT, _STATISTICS, _METADATA, _DATA_END = 0x09, 0x0B, 0x0C, 0x0F
_KNOWN = set(range(0x01, 0x10))
_RESYNC = (_CHUNK, _METADATA, _ATTACHMENT, _DATA_END)  # records the scan can pick up again after damage
_NAMES = {
    _HEADER: "header",
    _FOOTER: "footer",
    _SCHEMA: "schema",
    _CHANNEL: "channel",
    _MESSAGE: "message",
    _CHUNK: "chunk",
    _MESSAGE_INDEX: "message index",
    0x08: "chunk index",
    _ATTACHMENT: "attachment",
    0x0A: "attachment index",
    _STATISTICS: "statistics",
    _METADATA: "metadata",
    0x0D: "metadata index",
    0x0E: "summary offset",
    _DATA_END: "data end",
}


@dataclass(frozen=True)
class Damage:
    """One damaged place in a run file.

    Attributes
    ----------
    offset : int
        Byte offset of the damaged record (or of where the file is cut).
    record : str
        What is there: ``chunk``, ``metadata``, ``attachment``, ``summary``, ``header``,
        ``end of file``, ``record`` (one the scan cannot even name).
    detail : str
    topics : tuple of str
        A damaged chunk's topics.
    lost_messages : int
        Messages known to be lost with it (from a chunk's message indexes).
    """

    offset: int
    record: str
    detail: str
    topics: tuple[str, ...] = ()
    lost_messages: int = 0
    channel_ids: tuple[int, ...] = ()

    def describe(self) -> str:
        """One line: ``chunk at byte 1234 (/track/chute1, /drogue/angles; 300 messages): CRC mismatch``."""
        where = f"{self.record} at byte {self.offset}"
        extra = [", ".join(self.topics)] if self.topics else []
        extra += [f"{self.lost_messages} messages"] if self.lost_messages else []
        return where + (f" ({'; '.join(extra)})" if extra else "") + f": {self.detail}"


@dataclass
class Scan:
    """What a record-by-record scan found.

    Attributes
    ----------
    path : Path
    size_bytes : int
    schemas, channels : dict
        By id: from the data section, completed from the summary where it is sound.
    messages : list of Message
        Every sound message, in file order (only if the scan kept them).
    message_counts : Counter
        Sound messages per channel id.
    metadata : list of Metadata
    attachments : list of Attachment
    damage : list of Damage
    chunks, chunks_damaged : int
    finished : bool
        The data end, the summary, the footer and the closing magic were found.
    """

    path: Path
    size_bytes: int
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    messages: list[Message] = field(default_factory=list)
    message_counts: Counter = field(default_factory=Counter)
    metadata: list[Metadata] = field(default_factory=list)
    attachments: list[Attachment] = field(default_factory=list)
    damage: list[Damage] = field(default_factory=list)
    chunks: int = 0
    chunks_damaged: int = 0
    finished: bool = False

    @property
    def sound(self) -> bool:
        """Nothing damaged, nothing missing."""
        return not self.damage and self.finished

    def topic(self, channel_id: int) -> str:
        channel = self.channels.get(channel_id)
        return channel.topic if channel else f"channel {channel_id}"

    def verdict(self) -> str:
        """One line: sound, or what is wrong (the first damage, and how many more)."""
        if self.sound:
            return f"sound: {sum(self.message_counts.values())} messages in {self.chunks} chunks, every CRC right, summary agrees"
        if not self.damage:
            return "cut off: no summary (an interrupted run or copy)"
        more = f", and {len(self.damage) - 1} more damaged places" if len(self.damage) > 1 else ""
        return self.damage[0].describe() + more


def _string(stream: ReadDataStream) -> str:
    return str(stream.read(stream.read4()), "utf-8")


_READERS = {
    _CHUNK: Chunk,
    _METADATA: Metadata,
    _ATTACHMENT: Attachment,
    _SCHEMA: Schema,
    _CHANNEL: Channel,
    _MESSAGE_INDEX: MessageIndex,
    _STATISTICS: Statistics,
    _DATA_END: DataEnd,
    _FOOTER: Footer,
}


def _parse(opcode: int, content: bytes):
    """A record's content parsed by the mcap library's own readers (raises on nonsense); None for
    the records the scan has no use for."""
    stream = ReadDataStream(io.BytesIO(content))
    if opcode == _MESSAGE:
        return Message.read(stream, len(content))
    if opcode not in _READERS:
        return None
    record = _READERS[opcode].read(stream)
    if stream.count != len(content):
        raise ValueError(f"{len(content) - stream.count} bytes left over after the record's fields")
    return record


def _attachment_crc_ok(content: bytes) -> bool:
    """The attachment record's own CRC (its last 4 bytes, over the fields before them; 0: none)."""
    crc = struct.unpack_from("<I", content, len(content) - 4)[0]
    return crc == 0 or zlib.crc32(content[:-4]) == crc


def _plausible_record(data, offset: int) -> bool:
    """Whether a record that parses starts at ``offset`` (a place to pick the scan up again)."""
    if offset + 9 > len(data) or data[offset] not in _RESYNC:
        return False
    length = struct.unpack_from("<Q", data, offset + 1)[0]
    if length > len(data) - offset - 9 or (data[offset] == _DATA_END and length != 4):
        return False
    try:
        record = _parse(data[offset], bytes(data[offset + 9 : offset + 9 + length]))
    except Exception:  # anything that does not parse is not a record
        return False
    if isinstance(record, Chunk):
        return record.compression in ("", "zstd", "lz4") and record.uncompressed_size < 1 << 32
    if isinstance(record, Metadata):
        return record.name.isprintable() and bool(record.name)
    return True


def _resync(data, start: int) -> int | None:
    """The next offset at or after ``start`` where a record the scan can use begins."""
    candidates = []
    for opcode in _RESYNC:
        at = data.find(bytes([opcode]), start)
        while at != -1:
            if _plausible_record(data, at):
                candidates.append(at)
                break
            at = data.find(bytes([opcode]), at + 1)
    return min(candidates) if candidates else None


def scan_run(path: str | os.PathLike, keep_messages: bool = False) -> Scan:
    """Scan a run file record by record.

    Parameters
    ----------
    path : path
    keep_messages : bool
        Keep every sound message (for :func:`recover_run`); else only count them.

    Raises
    ------
    DrogueError
        The file is missing, or is not MCAP at all (no record of one in it).
    """
    path = Path(path)
    if not path.is_file():
        raise DrogueError(f"{path}: run file not found")
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size == 0:
            raise DrogueError(f"{path}: empty file, not a run file")
        data = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        try:
            return _scan(path, data, keep_messages)
        finally:
            data.close()


@dataclass
class _Walk:
    """Where the scan stands in the file, and what the summary section has said so far."""

    position: int = 8
    last_chunk: Damage | None = None
    last_chunk_index: int = -1
    data_end_at: int | None = None
    summary_start: int | None = None
    summary_channels: dict = field(default_factory=dict)
    summary_schemas: dict = field(default_factory=dict)
    statistics: Statistics | None = None

    def damaged_chunk(self, scan: Scan) -> None:
        """The record just noted is a damaged chunk: the message indexes that follow it name what it lost."""
        self.last_chunk, self.last_chunk_index = scan.damage[-1], len(scan.damage) - 1


def _scan(path: Path, data, keep_messages: bool) -> Scan:
    """Walk the file record by record (:func:`scan_run`): damage noted and skipped, sound records taken."""
    scan = Scan(path=path, size_bytes=len(data))
    walk = _Walk()
    if data[:8] != MAGIC:
        start = _resync(data, 0)
        if start is None:
            raise DrogueError(f"{path}: not an MCAP run file (no MCAP record in it)")
        scan.damage.append(Damage(0, "header", f"the MCAP magic is wrong; the scan picks up at byte {start}"))
        walk.position = start
    while walk.position < len(data):
        position = walk.position
        if data[position : position + 8] == MAGIC and position + 8 == len(data):
            scan.finished = walk.data_end_at is not None and walk.summary_start is not None and scan.finished
            break
        if len(data) - position < 9:
            scan.damage.append(Damage(position, "end of file", f"the file ends {len(data) - position} bytes into a record"))
            scan.finished = False
            break
        opcode = data[position]
        length = struct.unpack_from("<Q", data, position + 1)[0]
        end = position + 9 + length
        if opcode not in _KNOWN or end > len(data):
            following = _bad_record(scan, data, position, opcode, length, keep_messages)
            if following is None:
                break
            walk.position = following
            continue
        content = bytes(data[position + 9 : end])
        try:
            record = _parse(opcode, content)
        except Exception as exc:  # a record that does not parse is damage, whatever the parser says
            name = _NAMES.get(opcode, "record")
            scan.damage.append(Damage(position, "summary" if walk.data_end_at is not None else name, f"the {name} record does not parse ({exc})"))
            if opcode == _CHUNK:
                scan.chunks += 1
                scan.chunks_damaged += 1
                walk.damaged_chunk(scan)
        else:
            _take_record(scan, walk, data, record, content, end, keep_messages)
        walk.position = end
    else:
        scan.finished = False
    _close(scan, walk, data)
    return scan


def _bad_record(scan: Scan, data, position: int, opcode: int, length: int, keep_messages: bool) -> int | None:
    """A record that is not one (an unknown opcode) or runs past the end: the damage noted; where the scan goes on
    (the next record's start), or None when nothing sound follows (a cut file: a cut chunk's whole messages kept)."""
    end = position + 9 + length
    if end > len(data) and opcode in _KNOWN and _resync(data, position + 1) is None:
        salvaged = _cut_chunk(scan, data, position, keep_messages) if opcode == _CHUNK else 0
        scan.damage.append(
            Damage(
                position,
                "end of file",
                f"the file is cut {len(data) - position - 9} bytes into a "
                f"{_NAMES[opcode]} record of {length} bytes" + (f"; its first {salvaged} messages are whole and kept" if salvaged else ""),
            )
        )
        return None
    following = _resync(data, position + 1)
    what = f"opcode {opcode:#04x} is not an MCAP record" if opcode not in _KNOWN else f"its length {length} runs past the end"
    if following is None:
        scan.damage.append(Damage(position, "record", f"{what}; nothing sound follows"))
        return None
    scan.damage.append(Damage(position, "record", f"{what}; {following - position} bytes skipped to the next record"))
    return following


def _take_record(scan: Scan, walk: _Walk, data, record, content: bytes, end: int, keep_messages: bool) -> None:
    """A record that parsed, at ``walk.position``: taken into the scan as what it is (a chunk's messages, the
    summary's definitions, the CRCs checked)."""
    position, in_summary = walk.position, walk.data_end_at is not None
    if isinstance(record, Chunk):
        _take_chunk(scan, walk, record, keep_messages)
    elif isinstance(record, MessageIndex):
        if walk.last_chunk is not None:  # the damaged chunk's channels and message count, from its index
            walk.last_chunk = replace(
                walk.last_chunk,
                lost_messages=walk.last_chunk.lost_messages + len(record.records),
                channel_ids=(*walk.last_chunk.channel_ids, record.channel_id),
            )
            scan.damage[walk.last_chunk_index] = walk.last_chunk
    elif isinstance(record, Metadata):
        if not in_summary:
            scan.metadata.append(record)
    elif isinstance(record, Attachment):
        if not _attachment_crc_ok(content):
            scan.damage.append(Damage(position, "attachment", f"{record.name}: its CRC does not match its data"))
        else:
            scan.attachments.append(record)
    elif isinstance(record, DataEnd):
        walk.data_end_at, walk.summary_start = position, end
        if record.data_section_crc and zlib.crc32(data[:position]) != record.data_section_crc and not scan.damage:
            # damage nothing else shows (a metadata record's bytes): say the data section
            scan.damage.append(Damage(0, "data section", "its CRC does not match: bytes were changed outside the chunks' own CRCs"))
    elif in_summary and isinstance(record, Schema):
        walk.summary_schemas[record.id] = record
    elif in_summary and isinstance(record, Channel):
        walk.summary_channels[record.id] = record
    elif isinstance(record, Statistics):
        walk.statistics = record
    elif isinstance(record, Footer):
        _take_footer(scan, walk, data, record)
    elif isinstance(record, (Schema, Channel, Message)):  # outside chunks, in the data section
        _take(scan, record, keep_messages)


def _take_chunk(scan: Scan, walk: _Walk, record: Chunk, keep_messages: bool) -> None:
    """A chunk's messages, schemas and channels taken, its CRC checked; a damaged chunk noted."""
    scan.chunks += 1
    walk.last_chunk, walk.last_chunk_index = None, -1
    try:
        inner = breakup_chunk(record, validate_crc=True)
    except Exception as exc:  # zstd's corruption error, a CRC mismatch, a record cut inside
        scan.chunks_damaged += 1
        scan.damage.append(Damage(walk.position, "chunk", _chunk_error(exc)))
        walk.damaged_chunk(scan)
    else:
        for item in inner:
            _take(scan, item, keep_messages)


def _take_footer(scan: Scan, walk: _Walk, data, record: Footer) -> None:
    """The footer: the summary's CRC checked, and the file finished if its data section was closed."""
    position = walk.position
    checked = data[walk.summary_start if record.summary_start else position : position + 1 + 8 + 8 + 8]
    if record.summary_crc and zlib.crc32(checked) != record.summary_crc:
        scan.damage.append(Damage(position, "summary", "the footer's summary CRC does not match the summary"))
    scan.finished = walk.data_end_at is not None


def _close(scan: Scan, walk: _Walk, data) -> None:
    """After the walk: the summary's definitions where the data section's were lost, each damage's topics named,
    messages whose channel is lost set aside, the summary's statistics checked against what the file holds."""
    if scan.finished is True and data[-8:] != MAGIC:
        scan.finished = False
    for k, schema in walk.summary_schemas.items():
        scan.schemas.setdefault(k, schema)
    for k, channel in walk.summary_channels.items():
        scan.channels.setdefault(k, channel)
    scan.damage = [replace(d, topics=tuple(scan.topic(k) for k in d.channel_ids)) if d.channel_ids else d for d in scan.damage]
    orphans = {k: n for k, n in scan.message_counts.items() if k not in scan.channels}
    if orphans:  # their channel's definition was in a damaged part, and there is no sound summary to repeat it
        scan.damage.append(
            Damage(
                0,
                "channel",
                f"{sum(orphans.values())} sound messages of channels {sorted(orphans)} cannot be used: their channel definitions were lost",
                lost_messages=sum(orphans.values()),
            )
        )
        for k in orphans:
            del scan.message_counts[k]
        scan.messages = [m for m in scan.messages if m.channel_id in scan.channels]
    statistics = walk.statistics
    if statistics is not None and not scan.damage:
        counted = sum(scan.message_counts.values())
        if statistics.message_count != counted or statistics.chunk_count != scan.chunks:
            scan.damage.append(
                Damage(
                    walk.summary_start or 0,
                    "summary",
                    f"its statistics say {statistics.message_count} messages in "
                    f"{statistics.chunk_count} chunks; the file holds {counted} in {scan.chunks}",
                )
            )


def _cut_chunk(scan: Scan, data, position: int, keep_messages: bool) -> int:
    """The whole records at the start of a chunk the end of the file cuts: the compressed
    stream decoded as far as it goes (a cut changes no byte, so what comes out is exact)."""
    head = position + 9
    try:
        stream = ReadDataStream(io.BytesIO(bytes(data[head : head + 8 * 3 + 4 + 4 + 16])))
        stream.read8(), stream.read8(), stream.read8(), stream.read4()
        compression = _string(stream)
        start = head + stream.count + 8
        raw = bytes(data[start:])
        if compression == "zstd":
            import zstandard  # zstandard at first use: only a recovery rewrites chunks

            records = zstandard.ZstdDecompressor().decompressobj().decompress(raw)
        elif compression == "":
            records = raw
        else:
            return 0
    except Exception:  # the chunk's own header is what was cut
        return 0
    taken, at = 0, 0
    while at + 9 <= len(records):
        opcode = records[at]
        length = struct.unpack_from("<Q", records, at + 1)[0]
        if at + 9 + length > len(records):
            break
        try:
            item = _parse(opcode, records[at + 9 : at + 9 + length])
        except Exception:
            break
        _take(scan, item, keep_messages)
        taken += isinstance(item, Message)
        at += 9 + length
    return taken


def _chunk_error(exc: Exception) -> str:
    text = str(exc) or type(exc).__name__
    if "crc" in text.lower():
        return "its CRC does not match its data"
    if "corrupt" in text.lower() or "zstd" in type(exc).__module__.lower() or "decompress" in text.lower():
        return f"its compressed data is damaged ({text})"
    return f"its records do not parse ({text})"


def _take(scan: Scan, item, keep_messages: bool) -> None:
    if isinstance(item, Schema):
        scan.schemas[item.id] = item
    elif isinstance(item, Channel):
        scan.channels[item.id] = item
    elif isinstance(item, Message):
        scan.message_counts[item.channel_id] += 1
        if keep_messages:
            scan.messages.append(item)


def damage_error(path: str | os.PathLike, cause: BaseException | None = None) -> DrogueError:
    """The one-line error for a run file that could not be read: what the scan finds damaged,
    and what to do. Used by every reader of run files."""
    path = Path(path)
    try:
        scan = scan_run(path)
    except DrogueError as exc:
        return exc
    if scan.sound:  # the scan finds nothing: say what the reader met
        return DrogueError(f"{path}: not a readable MCAP run file ({cause})")
    kept = sum(scan.message_counts.values())
    if not scan.damage:
        what = (
            f"it holds {kept} complete messages: `drogue recover {path}` writes them into a run file"
            if kept
            else "it holds no complete message, so nothing can be recovered"
        )
        return DrogueError(f"{path}: cut off: the file has no summary (an interrupted run or copy); {what}")
    what = f"`drogue recover {path}` writes what is sound into a new run file" if kept else "no message in it is sound, so nothing can be recovered"
    return DrogueError(f"{path}: damaged: {scan.verdict()}; {what}")


@dataclass(frozen=True)
class Recovery:
    """What :func:`recover_run` kept and lost."""

    source: Path
    out: Path
    messages_kept: int
    messages_lost: int | None
    topics_kept: dict[str, int]
    metadata_kept: list[str]
    attachments_kept: list[str]
    damage: list[str]
    reason: str

    def as_dict(self) -> dict:
        return {
            "source": str(self.source),
            "out": str(self.out),
            "messages_kept": self.messages_kept,
            "messages_lost": self.messages_lost,
            "topics_kept": self.topics_kept,
            "metadata_kept": self.metadata_kept,
            "attachments_kept": self.attachments_kept,
            "damage": self.damage,
            "reason": self.reason,
        }


def default_recovered_path(path: Path) -> Path:
    """``RUN.recovered.mcap`` beside ``RUN.mcap``; a leftover ``.NAME.mcap.HOST-PID.partial`` gives ``NAME.recovered.mcap``."""
    name = path.name
    if name.startswith(".") and name.endswith(".partial"):
        name = name[1:].split(".mcap.")[0] + ".mcap"
    return path.with_name(Path(name).stem + ".recovered.mcap")


def recover_run(path: str | os.PathLike, out: str | os.PathLike | None = None) -> Recovery:
    """Write every sound message, schema, metadata record and attachment of ``path`` into a new
    run file, marked ``partial`` with the reason and the counts.

    Raises
    ------
    DrogueError
        The file is not MCAP, nothing in it is sound, or the output is the input.
    """
    path = Path(path)
    target = Path(out) if out is not None else default_recovered_path(path)
    if target.resolve() == path.resolve():
        raise DrogueError(f"{target}: the recovered file cannot replace the damaged one; give another -o")
    scan = scan_run(path, keep_messages=True)
    if not scan.messages and not scan.metadata and not scan.attachments:
        raise DrogueError(f"{path}: nothing sound to recover ({scan.verdict()})")
    records = {m.name: dict(m.metadata) for m in scan.metadata}
    provenance = records.get("provenance", {"command_line": "", "note": "the damaged file's provenance was lost"})
    test_date = PA1_TEST_DATE
    if "test_date" in records.get("time_base", {}):
        try:
            test_date = dt.date.fromisoformat(records["time_base"]["test_date"])
        except ValueError:
            pass
    lost = sum(d.lost_messages for d in scan.damage)
    cut = any(d.record in ("end of file", "record") for d in scan.damage) or not scan.finished
    damage = [d.describe() for d in scan.damage] + (
        []
        if scan.finished or any(d.record == "end of file" for d in scan.damage)
        else [f"cut off at byte {scan.size_bytes}: no summary (an interrupted run or copy)"]
    )
    kept = len(scan.messages)
    status = records.get("run_status", {})
    was = f"; it had been marked {status.get('status')}" + (f" ({status['reason']})" if status.get("reason") else "") if status else ""
    chunks = sum(d.record == "chunk" for d in scan.damage)
    parts = [f"{kept} messages kept"]
    parts += [f"{lost} lost in {chunks} damaged chunk{'s' if chunks != 1 else ''}"] if lost else []
    parts += [f"the file ends at byte {scan.size_bytes}, cut: what followed is unknown"] if cut else []
    reason = f"recovered from {path.name}: " + ", ".join(parts) + was
    topics_kept: Counter = Counter()
    writer = RunWriter(target, provenance, test_date=test_date)
    try:
        for channel in sorted({scan.channels[m.channel_id].id: scan.channels[m.channel_id] for m in scan.messages}.values(), key=lambda c: c.id):
            schema = scan.schemas.get(channel.schema_id)
            schema_json = _schema_json(schema)
            writer.add_topic(channel.topic, schema.name if schema else "", schema_json, metadata=dict(channel.metadata))
        for message in scan.messages:
            topic = scan.channels[message.channel_id].topic
            writer.write_raw(topic, message.log_time, message.data, message.publish_time)
            topics_kept[topic] += 1
        for attachment in scan.attachments:
            writer.attach(attachment.name, attachment.data, attachment.media_type)
        for name, record in records.items():
            if name not in ("provenance", "time_base", "run_status"):
                writer._writer.add_metadata(name, record)
        writer.add_metadata(
            "recovery", {"source": str(path), "messages_kept": kept, "messages_lost_at_least": lost, "cut_off": cut, "damage": damage}
        )
    except BaseException:
        writer.discard()  # an earlier file at the target stays as it was
        raise
    writer.close(partial_reason=reason, whole=True)
    return Recovery(
        path,
        target,
        kept,
        lost if not cut else None,
        dict(topics_kept),
        sorted(n for n in records if n != "run_status"),
        [a.name for a in scan.attachments],
        damage,
        reason,
    )


def _schema_json(schema: Schema | None) -> dict:
    if schema is None or not schema.data:
        return {"type": "object"}
    try:
        value = json.loads(schema.data)
    except ValueError:
        return {"type": "object"}
    return value if isinstance(value, dict) else {"type": "object"}


def leftover_partials(folder: str | os.PathLike) -> Iterator[Path]:
    """The ``.<name>.mcap.<host>-<pid>.partial`` files an interrupted run left in ``folder``."""
    yield from sorted(Path(folder).glob(".*.mcap.*.partial"))

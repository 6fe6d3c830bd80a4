"""Reading flight logs: whole, cut short by a crash, or written by an older version.

The one reader of flight logs (``flightstack plot``, ``replay``, ``recover``, the benches). It
reads the MCAP file record by record from the start instead of through its index, so a log
whose writer was killed (no summary, no footer, a record cut in half) reads back up to its
last whole chunk (the recorder finishes one at least every ``FLUSH_PERIOD_S``). A log that ends
early, or holds a corrupt record, is read up to that point and says so in ``LogContents.note``
(one line: the commands print it as a warning, or within their error when the part read is not
enough); a file that is not a flight log at all is an ``InvalidInput``, never a traceback.

Messages decode by their channel's encoding: ``json`` (our own channels, and every channel of
logs older than the foxglove-sdk messages) and ``protobuf`` (the standard channels, decoded
with the schema the log carries, field names as in the schema, zero values kept).
"""

from __future__ import annotations

import json
import logging
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import zstandard
from google.protobuf import descriptor_pb2, descriptor_pool, json_format, message_factory
from google.protobuf.message import DecodeError, Message
from mcap.exceptions import McapError
from mcap.records import Channel, Footer, Header, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from flightstack.core.errors import ConfigError, InvalidInput

logger = logging.getLogger(__name__)

_BROKEN = (McapError, zstandard.ZstdError, struct.error, ValueError, EOFError, KeyError,
           IndexError, OverflowError, MemoryError, TypeError)  # fmt: skip
"""What a cut or corrupt MCAP raises while it is read record by record."""
_UNDECODABLE = (DecodeError, json_format.Error, ValueError, TypeError, KeyError, IndexError,
                RecursionError)  # fmt: skip


@dataclass(frozen=True)
class LogMessage:
    """One decoded message.

    Attributes:
        topic: Channel topic.
        log_time_ns: Log time, ns (vehicle time).
        publish_time_ns: Publish time, ns (host wall time since the epoch in logs that have
            it; the log time in older ones).
        data: The message as a dict (protobuf messages with their schema's field names).
    """

    topic: str
    log_time_ns: int
    publish_time_ns: int
    data: dict[str, Any]


@dataclass
class LogContents:
    """What a log holds.

    Attributes:
        path: The log.
        messages: The decoded messages of the topics asked for, in log-time order.
        complete: True when the file ends with its footer (it was closed).
        problem: Why it ends early ("" for a whole log), one line.
        end_time_ns: Latest log time of any whole message (every topic), ns.
        end_publish_ns: Latest publish time of any whole message (every topic), ns: host
            wall time in logs that carry it, so a crash test can say how much was lost.
        skipped: Messages of the asked topics that did not decode.
    """

    path: Path
    messages: list[LogMessage] = field(default_factory=list)
    complete: bool = False
    problem: str = ""
    end_time_ns: int | None = None
    end_publish_ns: int | None = None
    skipped: int = 0

    def topic(self, name: str) -> list[dict[str, Any]]:
        """Every message of one topic, in order."""
        return [m.data for m in self.messages if m.topic == name]

    def note(self) -> str:
        """One line on a log that is not whole ("" for a whole one)."""
        if self.complete and not self.skipped:
            return ""
        end = (
            "no message read"
            if self.end_time_ns is None
            else (f"read up to t={self.end_time_ns / 1e9:.1f} s")
        )
        parts = [f"{self.path}: incomplete log ({self.problem}); {end}"]
        if self.skipped:
            parts.append(f"{self.skipped} undecodable messages skipped")
        return "; ".join(parts)


class _Decoder:
    """Decodes messages by channel; protobuf classes are built once per schema."""

    def __init__(self) -> None:
        self._classes: dict[int, type[Message]] = {}

    def decode(self, schema: Schema | None, channel: Channel, data: bytes) -> dict[str, Any]:
        if channel.message_encoding == "json":
            value = json.loads(data)
            if not isinstance(value, dict):
                raise ValueError("a JSON message that is not an object")
            return value
        if channel.message_encoding == "protobuf" and schema is not None:
            cls = self._classes.get(schema.id) or self._build(schema)
            msg = cls.FromString(data)
            out: dict[str, Any] = json_format.MessageToDict(
                msg, preserving_proto_field_name=True, always_print_fields_with_no_presence=True
            )
            return out
        raise ValueError(f"unknown message encoding {channel.message_encoding!r}")

    def _build(self, schema: Schema) -> type[Message]:
        files = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
        pool = descriptor_pool.DescriptorPool()
        for f in files.file:
            pool.Add(f)
        cls: type[Message] = message_factory.GetMessageClass(
            pool.FindMessageTypeByName(schema.name)
        )
        self._classes[schema.id] = cls
        return cls


@dataclass
class _Records:
    """What the record scan keeps of the file's structure (for ``recover``)."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    raw: list[McapMessage] = field(default_factory=list)


def read_log(path: Path, topics: list[str] | None = None, keep_raw: bool = False) -> LogContents:
    """Read a flight log (see the module docstring).

    Args:
        path: The ``.mcap`` file.
        topics: Topics to decode (all when None).
        keep_raw: Keep every whole message undecoded too (``recover`` rewrites them).

    Raises:
        ConfigError: The file cannot be opened.
        InvalidInput: It is not an MCAP file (no MCAP header).
    """
    contents, _ = _scan(path, topics, keep_raw)
    return contents


def warn_if_incomplete(contents: LogContents) -> None:
    """Say in one warning line that a log was read only in part (nothing for a whole one)."""
    if contents.note():
        logger.warning("%s", contents.note())


def lacking(contents: LogContents, what: str) -> InvalidInput:
    """The one-line error of a log that lacks ``what``; a cut log says so in the same line."""
    note = contents.note()
    if note:
        return InvalidInput(f"{note}; it holds {what}")
    return InvalidInput(f"{contents.path} holds {what}")


def _scan(path: Path, topics: list[str] | None, keep_raw: bool) -> tuple[LogContents, _Records]:
    contents = LogContents(path)
    records = _Records()
    decoder = _Decoder()
    wanted = set(topics) if topics is not None else None
    try:
        f = path.open("rb")
    except OSError as e:
        raise ConfigError(f"cannot read the flight log {path}: {e.strerror or e}") from e
    with f:
        size = path.stat().st_size
        reader = StreamReader(f, record_size_limit=max(size, 1))
        it = iter(reader.records)
        try:
            first = next(it)
        except (*_BROKEN, StopIteration) as e:
            raise InvalidInput(f"{path} is not a flight log (not an MCAP file: "
                               f"{_why(e)})") from e  # fmt: skip
        if not isinstance(first, Header):
            raise InvalidInput(f"{path} is not a flight log (no MCAP header)")
        try:
            for record in it:
                _take(record, contents, records, decoder, wanted, keep_raw)
        except _BROKEN as e:
            at = f.tell()
            if at >= size:  # cut at or inside the last record: a writer stopped mid-file
                contents.problem = f"cut short at byte {size}, no footer: its writer was stopped"
            else:
                contents.problem = f"corrupt record at byte {at} of {size}: {_why(e)}"
        else:
            contents.complete = reader._footer is not None
            if not contents.complete:
                contents.problem = "no footer: the writer did not close it"
    contents.messages.sort(key=lambda m: m.log_time_ns)
    return contents, records


def _take(
    record: object,
    contents: LogContents,
    records: _Records,
    decoder: _Decoder,
    wanted: set[str] | None,
    keep_raw: bool,
) -> None:
    if isinstance(record, Schema):
        records.schemas[record.id] = record
    elif isinstance(record, Channel):
        records.channels[record.id] = record
    elif isinstance(record, McapMessage):
        channel = records.channels.get(record.channel_id)
        if channel is None:
            raise McapError(f"message on unknown channel {record.channel_id}")
        end, pub = contents.end_time_ns, contents.end_publish_ns
        contents.end_time_ns = record.log_time if end is None else max(end, record.log_time)
        contents.end_publish_ns = (
            record.publish_time if pub is None else max(pub, record.publish_time)
        )
        if keep_raw:
            records.raw.append(record)
        if wanted is not None and channel.topic not in wanted:
            return
        try:
            data = decoder.decode(records.schemas.get(channel.schema_id), channel, record.data)
        except _UNDECODABLE:
            contents.skipped += 1
            return
        contents.messages.append(
            LogMessage(channel.topic, record.log_time, record.publish_time, data)
        )
    elif isinstance(record, Footer):
        contents.complete = True


def _why(e: BaseException) -> str:
    text = str(e).strip().splitlines()[0] if str(e).strip() else ""
    name = type(e).__name__
    if isinstance(e, StopIteration):
        return "empty file"
    return f"{name}: {text[:120]}" if text else name


def recover(path: Path, out: Path | None = None) -> tuple[LogContents, Path | None]:
    """Rewrite what a cut log holds as a whole MCAP file (summary, index, footer).

    Every whole message is copied (same channels, schemas, times) into ``out`` (default
    ``LOG.recovered.mcap`` next to it), which any MCAP reader opens. A whole log is left alone.

    Returns:
        What was read, and the file written (None for a whole log).

    Raises:
        ConfigError: Unreadable file, or ``out`` cannot be written.
        InvalidInput: Not an MCAP file.
    """
    contents, records = _scan(path, [], keep_raw=True)
    if contents.complete:
        return contents, None
    target = out if out is not None else path.with_name(path.stem + ".recovered.mcap")
    try:
        with target.open("wb") as f:
            writer = Writer(f, compression=CompressionType.ZSTD)
            writer.start(profile="", library="flightstack recover")
            schema_ids = {sid: writer.register_schema(s.name, s.encoding, s.data)
                          for sid, s in records.schemas.items()}  # fmt: skip
            channel_ids = {cid: writer.register_channel(c.topic, c.message_encoding,
                                                        schema_ids.get(c.schema_id, 0),
                                                        dict(c.metadata))
                           for cid, c in records.channels.items()}  # fmt: skip
            for m in records.raw:
                writer.add_message(channel_ids[m.channel_id], m.log_time, m.data,
                                   m.publish_time, m.sequence)  # fmt: skip
            writer.finish()  # type: ignore[no-untyped-call]
    except OSError as e:
        raise ConfigError(f"cannot write {target}: {e.strerror or e}") from e
    return contents, target


def recover_line(contents: LogContents, written: Path | None) -> str:
    """The one-line answer of ``flightstack recover``."""
    if written is None:
        return f"{contents.path}: a whole log (closed by its writer); nothing to recover"
    if contents.end_time_ns is None:
        return f"{contents.path}: {contents.problem}; no whole message in it; wrote {written}"
    end = f"t={contents.end_time_ns / 1e9:.1f} s"
    return (f"{contents.path}: {contents.problem}; recovered every whole message up to {end} "
            f"into {written}")  # fmt: skip


__all__ = [
    "LogContents",
    "LogMessage",
    "lacking",
    "read_log",
    "recover",
    "recover_line",
    "warn_if_incomplete",
]

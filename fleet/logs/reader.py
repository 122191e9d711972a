"""Reading recorded runs (docs/design.md, "Recording").

Logs are read with the mcap stream reader, front to back, so a log whose world was killed — no
summary, maybe half a chunk at the end — still yields every complete message; it is then reported
``truncated`` with the log time of its last complete message. Chunks are taken apart here (zstd,
lz4 or uncompressed), so the compression each chunk was written with is known. Nothing here prints.
"""

from __future__ import annotations

import functools
import os
import struct
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Iterator

import zstandard
from mcap.exceptions import EndOfFile, McapError, UnsupportedCompressionError
from mcap.records import Channel, Chunk, Footer, McapRecord, Message as McapMessage, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader, breakup_chunk

from fleet.protocol import (COMPRESSIONS, SCENARIO_METADATA, KeyInfo, Message, ProtocolError, decode,
                            is_rejected_topic, parse_key)
from fleet.scenario import Scenario, ScenarioError, parse_scenario

_MAGIC = bytes((137, 77, 67, 65, 80, 48, 13, 10))


class LogError(ValueError):
    """A file that cannot be read as a log; the message is one line naming the cause."""


@dataclass(frozen=True)
class RecordedMessage:
    """One message record, with its channel's topic, encoding and schema name."""

    topic: str
    message_encoding: str
    schema_name: str  # "" for a schema-less channel
    log_time_ns: int
    publish_time_ns: int
    sequence: int
    data: bytes

    @property
    def log_time_s(self) -> float:
        return self.log_time_ns / 1e9


@dataclass(frozen=True)
class ChannelInfo:
    topic: str
    message_encoding: str
    schema_name: str
    count: int


@dataclass(frozen=True)
class LogContents:
    """Everything readable from a log, in file order."""

    path: Path
    metadata: dict[str, dict[str, str]]
    channels: list[ChannelInfo]
    schemas: dict[str, tuple[str, bytes]]  # name → (encoding, data)
    messages: list[RecordedMessage]
    truncated: bool  # the file ends before its footer (a killed world) or is damaged there
    damage: str | None  # what stopped the reading, when truncated
    last_complete_ns: int | None  # log time of the last complete message
    # chunk compression as the chunk records say ("zstd", "lz4", "none") → number of chunks read
    chunk_compression: dict[str, int] = field(default_factory=dict)
    trailing_bytes: int = 0  # bytes after the footer's closing magic: not written by any writer

    @property
    def scenario_metadata(self) -> dict[str, str] | None:
        return self.metadata.get(SCENARIO_METADATA)

    def scenario(self) -> Scenario | None:
        """The recorded scenario, or None if absent or no longer valid."""
        meta = self.scenario_metadata
        if meta is None or "toml" not in meta:
            return None
        try:
            return parse_scenario(meta["toml"], "recorded scenario")
        except ScenarioError:
            return None

    @functools.cached_property
    def wire(self) -> list[RecordedMessage]:
        """What the world published or accepted, on the keys it came on: the msgpack channels but
        those of what it rejected (``/rejected/<key>``), in file order. Every reader of a run reads these."""
        return [m for m in self.messages if m.message_encoding == "msgpack" and not is_rejected_topic(m.topic)]

    def decoded(self, msg_type: type[Message]) -> Iterator[tuple[RecordedMessage, KeyInfo, Message]]:
        """Messages of one type on the key-space channels the world accepted, strictly decoded;
        invalid payloads are skipped."""
        for rec in self.wire:
            info = parse_key(rec.topic)
            if info is None or info.msg_type is not msg_type:
                continue
            try:
                yield rec, info, decode(rec.data, msg_type)
            except ProtocolError:
                continue


class _ExactReads:
    """File wrapper whose short read raises EndOfFile, so truncation surfaces as one error type."""

    def __init__(self, raw: Any) -> None:
        self._raw = raw

    def read(self, n: int) -> bytes:
        data = self._raw.read(n)
        if len(data) < n:
            raise EndOfFile()
        return data


def _open_checked(path: Path) -> Any:
    if not path.exists():
        raise LogError(f"{path}: no such file")
    if not path.is_file():
        raise LogError(f"{path}: not a file")
    try:
        f = open(path, "rb")
    except OSError as exc:
        raise LogError(f"{path}: cannot open: {exc.strerror}") from None
    head = f.read(MAGIC_SIZE)
    if not head or head != _MAGIC[: len(head)]:  # a part of the magic: a log cut short, read as truncated
        f.close()
        raise LogError(f"{path}: not an MCAP file ({'it is empty' if not head else 'bad magic'})")
    f.seek(0)
    return f


def _unchunked(records: Iterable[McapRecord], chunk_compression: Counter[str]) -> Iterator[McapRecord]:
    """The records, with each chunk's taken out of it; counts the chunks by compression."""
    for record in records:
        if not isinstance(record, Chunk):
            yield record
            continue
        compression = record.compression or "none"
        if compression not in COMPRESSIONS:
            raise UnsupportedCompressionError(record.compression)
        chunk_compression[compression] += 1
        try:
            inner = breakup_chunk(record, validate_crc=True)
        except (zstandard.ZstdError, RuntimeError) as exc:  # lz4.frame raises RuntimeError
            raise McapError(f"cannot decompress a chunk ({compression}): {exc}") from None
        yield from inner


@dataclass
class _Collected:
    """The records read so far, as :func:`read_log` gathers them."""

    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    messages: list[RecordedMessage] = field(default_factory=list)
    counts: Counter[int] = field(default_factory=Counter)
    finished: bool = False  # the footer was read

    def add(self, record: object) -> str | None:
        """Keep one record; what is wrong with the log if it cannot be kept."""
        if isinstance(record, McapMessage):
            ch = self.channels.get(record.channel_id)
            if ch is None:
                return f"a message on channel {record.channel_id}, which was never declared"
            schema = self.schemas.get(ch.schema_id)
            self.messages.append(RecordedMessage(ch.topic, ch.message_encoding, schema.name if schema else "",
                                                 record.log_time, record.publish_time, record.sequence, record.data))
            self.counts[ch.id] += 1
        elif isinstance(record, Channel):
            self.channels[record.id] = record
        elif isinstance(record, Schema):
            self.schemas[record.id] = record
        elif isinstance(record, Metadata):
            self.metadata[record.name] = dict(record.metadata)
        elif isinstance(record, Footer):
            self.finished = True
        return None


def read_log(path: Path | str) -> LogContents:
    """Read every complete record of a log, tolerating a truncated end.

    Raises
    ------
    LogError
        The file is missing, unreadable or not an MCAP file.
    """
    path = Path(path)
    got = _Collected()
    chunk_compression: Counter[str] = Counter()
    damage: str | None = None
    with _open_checked(path) as f:
        reader = StreamReader(_ExactReads(f), emit_chunks=True, validate_crcs=True, record_size_limit=2**31)
        try:
            for record in _unchunked(reader.records, chunk_compression):
                if (damage := got.add(record)) is not None:
                    break
        except EndOfFile:
            damage = "the file ends in the middle of a record (the writer did not finish)"
        except (McapError, ValueError, struct.error) as exc:
            if not got.messages and not got.channels and not got.metadata:
                raise LogError(f"{path}: not a readable MCAP file ({type(exc).__name__}: {exc})") from None
            damage = f"damaged data after the last complete record ({type(exc).__name__}: {exc})"
        # what follows the footer's closing magic is no part of the log (the writer never puts any)
        trailing = os.fstat(f.fileno()).st_size - f.tell() if got.finished else 0
    if damage is None and not got.finished:
        damage = "the file ends without a footer"
    schemas = got.schemas
    channel_infos = [
        ChannelInfo(c.topic, c.message_encoding, schemas[c.schema_id].name if c.schema_id in schemas else "",
                    got.counts[c.id])
        for c in sorted(got.channels.values(), key=lambda c: c.id)
    ]
    return LogContents(
        path=path,
        metadata=got.metadata,
        channels=channel_infos,
        schemas={s.name: (s.encoding, s.data) for s in schemas.values()},
        messages=got.messages,
        truncated=damage is not None,
        damage=damage,
        last_complete_ns=max((m.log_time_ns for m in got.messages), default=None),
        chunk_compression=dict(chunk_compression),
        trailing_bytes=trailing,
    )

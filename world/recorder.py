"""The world's MCAP recorder (docs/design.md, "Recording").

Every message of the run goes to one MCAP file: one channel per key, message encoding ``msgpack``, a
``jsonschema`` schema per message type (``fleet.Truth``, …), log time = publish time = simulation time
in integer ns. Keys outside the key space still get a (schema-less) channel, so nothing is lost.
Alongside, Foxglove visualisation channels in ``json`` (:mod:`world.foxglove`) are derived from what
is recorded: hulls and body frames from ``truth``, reference and prediction from ``status``, each
vessel's scans from its observation (``obs``, recorded like every message unless excluded), the
moving obstacles from the ``clock``, a log line per event, and the fixed dock and the obstacles at
rest once at t = 0. The hulls, frames, plans, scans and moving obstacles are drawn at a rate of their
own (``viz_hz``, :data:`VIZ_HZ` by default: a vessel's truth, status or observation, or the clock, is
drawn when ``1 / viz_hz`` of log time has passed since the last one drawn), while every message
itself is recorded; the events are all drawn. A log is never overwritten: the file is created
exclusively. A write that fails (a full disk) ends recording with :class:`RecorderError`; what was
flushed before stays a readable, truncated log.

What is recorded can be narrowed: the channels whose topic matches an ``exclude`` pattern
(:func:`fleet.bus.topic_matcher`: key expressions for the wire keys, ``/viz/...`` for the
visualisation channels) are not written, and a message whose every visualisation channel is excluded
is not drawn at all. The ``recording`` metadata record says how the log was written (its chunk
compression and the exclude patterns), so that a reader can tell what is missing by choice.

The writer is foxglove-sdk's compiled MCAP writer, on a context of the log's own (1.3 µs a message,
where the pure-Python ``mcap`` writer took 4.5). It numbers each channel's messages from 1
and writes its own name in the header's ``library`` field (``foxglove-sdk-python/<version>
mcap-rust/<version>``).

Crash safety: the writer writes the chunk in progress as it grows and finishes it at a flush.
Whenever the log time has advanced by ``flush_every_s`` since the last flush, :meth:`Recorder.record`
flushes: the chunk is finished with its message indexes and the file flushed to the OS. A killed
process therefore loses only the messages logged after the last flush — less than ``flush_every_s``
of simulated time; what is on disk is a valid MCAP prefix that :func:`fleet.logs.read_log` reads
(no fsync: an OS crash or power loss may lose more). A clean :meth:`Recorder.close` writes the
summary and indexes. A write that fails is seen at the message or flush that made it
(:class:`RecorderError`, naming the file's error); nothing is recorded after it.
"""

from __future__ import annotations

import json
import logging
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Callable, Mapping, Sequence

import foxglove as foxglove_sdk
import orjson
from foxglove.mcap import MCAPCompression, MCAPWriteOptions
from mcap.well_known import MessageEncoding, SchemaEncoding

from fleet.bus import topic_matcher
from fleet.protocol import (BRAINS_METADATA, COMPRESSIONS, RECORDING_METADATA, SCENARIO_METADATA, TASK_METADATA, VIZ_HZ,
                            Clock, Message, Obs,
                            ProtocolError, Status, Truth, decode, json_schema, parse_key, schema_name)
from fleet.scenario import Scenario, parse_scenario
from world import foxglove

_COMPRESSION_TYPES = {"zstd": MCAPCompression.Zstd, "lz4": MCAPCompression.Lz4, "none": None}


class RecorderError(RuntimeError):
    """The log cannot be written any further; the message is one line."""


class _WriteErrorWarnings(logging.Filter):
    """Drops the SDK's warning about a failed write of an MCAP file: the recorder reports it
    (:class:`RecorderError`, one line naming the cause) and records nothing more."""

    def filter(self, record: logging.LogRecord) -> bool:
        return "McapError(Io(" not in record.getMessage()


logging.getLogger("foxglove.log_sink_set").addFilter(_WriteErrorWarnings())


class _File:
    """The log file as the writer sees it (write, seek, flush): it keeps the error of a failed
    write, which the writer itself reports only as "an I/O error". A seek or a flush writes too
    (the file's buffer)."""

    def __init__(self, file: BinaryIO) -> None:
        self.file, self.error = file, None

    def _kept(self, call: Callable[..., Any], *args: Any) -> Any:
        try:
            return call(*args)
        except OSError as exc:
            self.error = exc
            raise

    def write(self, data: bytes) -> int:
        return self._kept(self.file.write, data)

    def seek(self, offset: int, whence: int = 0) -> int:
        return self._kept(self.file.seek, offset, whence)

    def flush(self) -> None:
        self._kept(self.file.flush)


@dataclass(slots=True)
class _Channel:
    out: Any  # the writer's channel (foxglove-sdk's); None: excluded, never written
    msg_type: type[Message] | None  # None: outside the key space
    vessel: str | None
    drawn: bool = False  # its messages are drawn onto a recorded visualisation channel
    draw_every_ns: int = 0  # ns of log time between two of its messages drawn (0: each one)
    next_draw_ns: int = 0  # log time from which its next message is drawn


class Recorder:
    """Record a run's messages to an MCAP file; use as a context manager.

    Parameters
    ----------
    path
        The MCAP file to create; it must not exist.
    run
        Run id (``fleet/<run>/...``).
    scenario_toml
        The scenario's TOML text, stored verbatim in the ``scenario`` metadata record; its ``[model]``
        gives the drawn hull size, its ``[docking].port`` the drawn dock, its ``[[obstacle]]`` tables
        the drawn obstacles and its ``range_scan`` sensors the drawn scans.
    dt_control
        Control period T (s): a ``status`` of tick n is drawn at t = n T.
    flush_every_s
        Simulated seconds between flushes; bounds what a killed process loses.
    exclude
        Patterns of the channels not to record (:func:`fleet.bus.topic_matcher`); a ValueError names
        the first that is not a key expression.
    compression
        Chunk compression, one of :data:`fleet.protocol.COMPRESSIONS`.
    brains
        What to record of each vessel's brain (:data:`fleet.protocol.BRAINS_METADATA`), if known.
    task
        What to record of the run's task (:data:`fleet.protocol.TASK_METADATA`), if known.
    viz_hz
        Hz of log time at which a vessel's hull, frame, plan and scans, and the moving obstacles, are
        drawn; None: every message.

    Thread-safe: calls from several threads (e.g. Zenoh callbacks) are serialised by a lock.
    """

    def __init__(self, path: Path, run: str, scenario_toml: str, dt_control: float,
                 flush_every_s: float = 1.0, exclude: Sequence[str] = (), compression: str = "zstd",
                 brains: Mapping[str, dict] | None = None, viz_hz: float | None = VIZ_HZ,
                 task: Mapping[str, Any] | None = None) -> None:
        if not flush_every_s > 0:
            raise ValueError(f"flush_every_s must be > 0, got {flush_every_s}")
        if compression not in COMPRESSIONS:
            raise ValueError(f"compression {compression!r}: expected one of {', '.join(COMPRESSIONS)}")
        if viz_hz is not None and not viz_hz > 0:
            raise ValueError(f"viz_hz must be > 0 (or None: every message), got {viz_hz}")
        if isinstance(exclude, str):
            raise TypeError("exclude is a sequence of patterns, not one string")
        exclude = list(exclude)
        self._excluded = topic_matcher(exclude)
        scenario: Scenario = parse_scenario(scenario_toml, "recorded scenario")
        self._scene = foxglove.SceneSpec.of(scenario)
        self._flush_every_ns = foxglove.seconds_to_ns(flush_every_s)
        self._viz_period_ns = 0 if viz_hz is None else foxglove.seconds_to_ns(1.0 / viz_hz)
        self._last_flush_ns = 0
        self._lock = threading.Lock()
        self._channels: dict[str, _Channel] = {}
        self._schemas: dict[str, foxglove_sdk.Schema] = {}
        self._closed = False

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self._path = path
        self._failed = False
        self._file = open(path, "xb")
        self._sink = _File(self._file)
        # The log's own context: its channels reach this writer only. A chunk has no size limit: it
        # ends at a flush or at the close. Compressed in this thread, as it is written.
        self._context = foxglove_sdk.Context()
        try:
            self._writer = foxglove_sdk.open_mcap(self._sink, context=self._context, writer_options=MCAPWriteOptions(
                compression=_COMPRESSION_TYPES[compression], profile="", chunk_size=None, compression_threads=0))
            self._writer.write_metadata(SCENARIO_METADATA, {"run": run, "name": scenario.name, "toml": scenario_toml})
            self._writer.write_metadata(RECORDING_METADATA, {
                "compression": compression, "exclude": json.dumps(exclude),
                "viz_hz": "every message" if viz_hz is None else f"{viz_hz:g}"})
            if brains is not None:
                self._writer.write_metadata(BRAINS_METADATA, {v: json.dumps(b) for v, b in brains.items()})
            if task is not None:
                self._writer.write_metadata(TASK_METADATA, {"record": json.dumps(task)})
            for fixed in self._scene.fixed:
                self._write_viz(fixed, 0)
            self._flush(0)  # header, metadata, dock and obstacles are on disk from the start
        except BaseException:
            self._file.close()
            raise

    # -- recording -------------------------------------------------------------------------

    def record(self, key: str, payload: bytes, log_time_ns: int, msg: Message | None = None) -> None:
        """Record one message as received on ``key``, at simulation time ``log_time_ns`` (ns).

        ``msg`` is the payload already decoded, when the caller has it (it is then not decoded again
        for the visualisation channels)."""
        with self._lock:
            if self._closed or self._failed:
                raise RecorderError(f"{self._path}: the recorder is closed")
            try:
                channel = self._channels.get(key)
                if channel is None:
                    channel = self._open_channel(key)
                if channel.out is not None:
                    self._log(channel.out, payload, log_time_ns)
                if channel.drawn and log_time_ns >= channel.next_draw_ns:
                    self._visualise(channel, payload, log_time_ns, msg)
                if log_time_ns - self._last_flush_ns >= self._flush_every_ns:
                    self._flush(log_time_ns)
            except OSError as exc:
                self._failed = True
                raise RecorderError(f"cannot write the log {self._path}: {exc.strerror or exc}; "
                                    f"it is readable up to t = {self._last_flush_ns / 1e9:.1f} s") from None

    def flush(self) -> None:
        """Write everything recorded so far to the file now (finishes the chunk in progress)."""
        with self._lock:
            if not self._closed and not self._failed:
                self._flush(self._last_flush_ns)

    def close(self) -> None:
        """Write the summary and indexes and close the file; later calls do nothing."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._writer.close()
            except RuntimeError:
                pass  # a write failed, now or before: the flushed prefix stays readable
            finally:
                try:
                    self._file.close()
                except OSError:
                    pass

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- internals -------------------------------------------------------------------------

    def _log(self, out: Any, data: bytes, log_time_ns: int) -> None:
        """Log one message on a writer's channel; the file's error if a write failed (the writer
        itself only warns, and the message is lost)."""
        out.log(data, log_time_ns)
        if self._sink.error is not None:
            raise self._sink.error

    def _flush(self, log_time_ns: int) -> None:
        try:
            self._writer.flush()
        except RuntimeError as exc:  # the writer's error names no cause: the file's error does
            raise self._sink.error or OSError(str(exc)) from None
        self._last_flush_ns = log_time_ns

    def _schema(self, name: str, schema: Callable[[], dict[str, Any]]) -> foxglove_sdk.Schema:
        """Schema ``name``, made the first time (``schema()`` is built only then: a message type's
        JSON Schema takes pydantic milliseconds, once per type, not once per channel); the writer
        records it once, with the first message of a channel that has it."""
        made = self._schemas.get(name)
        if made is None:
            made = self._schemas[name] = foxglove_sdk.Schema(name=name, encoding=SchemaEncoding.JSONSchema,
                                                             data=_json(schema()))
        return made

    def _channel(self, topic: str, encoding: str, schema: foxglove_sdk.Schema | None) -> Any:
        """A channel of this log's writer; ``schema`` None: a channel without a schema (the
        context's own constructor: the SDK's ``Channel`` takes none only for JSON)."""
        return self._context._create_channel(topic, message_encoding=encoding, schema=schema, metadata=None)

    def _open_channel(self, key: str) -> _Channel:
        info = parse_key(key)
        msg_type, vessel = (info.msg_type, info.vessel) if info is not None else (None, None)
        out = None
        if not self._excluded(key):
            schema = None if msg_type is None else self._schema(schema_name(msg_type), lambda: json_schema(msg_type))
            out = self._channel(key, MessageEncoding.MessagePack, schema)
        drawn = msg_type is not None and any(
            not self._excluded(topic) for topic in foxglove.derived_topics(self._scene, msg_type, vessel))
        every_ns = self._viz_period_ns if msg_type in (Truth, Status, Obs, Clock) else 0  # the events: each one
        channel = self._channels[key] = _Channel(out, msg_type, vessel, drawn, draw_every_ns=every_ns)
        return channel

    def _write_viz(self, viz: foxglove.VizMessage, log_time_ns: int) -> None:
        channel = self._channels.get(viz.topic)
        if channel is None:
            out = None
            if not self._excluded(viz.topic):
                out = self._channel(viz.topic, MessageEncoding.JSON,
                                    self._schema(viz.schema, lambda: foxglove.SCHEMAS[viz.schema]))
            channel = self._channels[viz.topic] = _Channel(out, None, None)
        if channel.out is None:
            return  # excluded: drawn only because another channel of the same message is recorded
        self._log(channel.out, _json(viz.message), log_time_ns)

    def _visualise(self, channel: _Channel, payload: bytes, log_time_ns: int, msg: Message | None) -> None:
        assert channel.msg_type is not None
        if not isinstance(msg, channel.msg_type):
            try:
                msg = decode(payload, channel.msg_type)
            except ProtocolError:
                return  # recorded as it came; the world counts it as bad_message
        channel.next_draw_ns = log_time_ns + channel.draw_every_ns
        for viz in foxglove.derive(self._scene, channel.vessel, msg):
            self._write_viz(viz, log_time_ns)


def _json(value: Any) -> bytes:
    """Compact JSON: orjson (the same bytes as ``json.dumps`` with compact separators for what the
    channels hold, 15 times faster); the standard library for anything orjson refuses."""
    try:
        return orjson.dumps(value)
    except TypeError:  # orjson.JSONEncodeError: a str with lone surrogates, a key not a str, ...
        return json.dumps(value, separators=(",", ":")).encode()

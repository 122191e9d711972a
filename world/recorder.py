"""The world's MCAP recorder (docs/design.md, "Recording").

Every message of the run goes to one MCAP file: one channel per key, message encoding ``msgpack``, a
``jsonschema`` schema per message type (``fleet.Truth``, …), log time = publish time = simulation time
in integer ns. Keys outside the key space still get a (schema-less) channel, so nothing is lost.
Alongside, Foxglove visualisation channels in ``json`` (:mod:`fleet.foxglove`) are derived from what
is recorded: hulls and body frames from ``truth``, reference and prediction from ``status``, a log
line per event, and the fixed dock once at t = 0. A log is never overwritten: the file is created
exclusively. A write that fails (a full disk) ends recording with :class:`RecorderError`; what was
flushed before stays a readable, truncated log.

Crash safety: the mcap ``Writer`` keeps the chunk in progress in memory. Whenever the log time has
advanced by ``flush_every_s`` since the last flush, :meth:`Recorder.record` calls ``Writer.flush()``
(mcap >= 1.5), which finishes the chunk, writes it with its message indexes and flushes the
file object to the OS. A killed process therefore loses only the messages logged after the last
flush — less than ``flush_every_s`` of simulated time; what is on disk is a valid MCAP prefix that
:func:`fleet.logs.read_log` reads (no fsync: an OS crash or power loss may lose more). A clean
:meth:`Recorder.close` writes the summary and indexes.
"""

from __future__ import annotations

import json
import threading
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer

from fleet.model import body_to_world
from fleet.protocol import (SCENARIO_METADATA, Event, Message, ProtocolError, Status, Truth, decode, json_schema,
                            parse_key, schema_name)
from fleet.scenario import Scenario, parse_scenario
from world import foxglove

LIBRARY = "usv-fleet world recorder"


class RecorderError(RuntimeError):
    """The log cannot be written any further; the message is one line."""


@dataclass(slots=True)
class _Channel:
    id: int
    msg_type: type[Message] | None  # None: outside the key space
    vessel: str | None
    sequence: int = 0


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
        gives the drawn hull size and its ``[docking].port`` the drawn dock.
    dt_control
        Control period T (s): a ``status`` of tick n is drawn at t = n T.
    flush_every_s
        Simulated seconds between flushes; bounds what a killed process loses.

    Thread-safe: calls from several threads (e.g. Zenoh callbacks) are serialised by a lock.
    """

    def __init__(self, path: Path, run: str, scenario_toml: str, dt_control: float,
                 flush_every_s: float = 1.0) -> None:
        if not hasattr(Writer, "flush"):
            raise RuntimeError("the recorder needs mcap >= 1.5 (Writer.flush)")
        if not flush_every_s > 0:
            raise ValueError(f"flush_every_s must be > 0, got {flush_every_s}")
        scenario: Scenario = parse_scenario(scenario_toml, "recorded scenario")
        self._dt_control_s = dt_control
        self._hull_length_m = scenario.model.b  # longitudinal thruster spacing
        self._hull_width_m = scenario.model.a  # transverse thruster spacing
        self._flush_every_ns = foxglove.seconds_to_ns(flush_every_s)
        self._last_flush_ns = 0
        self._lock = threading.Lock()
        self._channels: dict[str, _Channel] = {}
        self._schema_ids: dict[str, int] = {}
        self._closed = False

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        self._path = path
        self._failed = False
        self._file = open(path, "xb")
        try:
            self._writer = Writer(self._file, compression=CompressionType.ZSTD)
            self._writer.start(profile="", library=LIBRARY)
            self._writer.add_metadata(SCENARIO_METADATA, {"run": run, "name": scenario.name, "toml": scenario_toml})
            docking = scenario.docking
            if docking is not None and docking.port is not None:
                x, y, psi = docking.port
                dx_W, dy_W = body_to_world(docking.approach[0], docking.approach[1], psi)
                dock = foxglove.dock_scene(docking.port, (x + dx_W, y + dy_W), self._hull_length_m,
                                           self._hull_width_m, 0)
                self._write_viz(foxglove.DOCK_TOPIC, foxglove.SCENE_UPDATE, dock, 0)
            self._writer.flush()  # header, metadata and dock are on disk from the start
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
                channel.sequence += 1
                self._writer.add_message(channel.id, log_time_ns, payload, log_time_ns, channel.sequence)
                if channel.msg_type in (Truth, Status, Event):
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
                if not self._failed:
                    self._writer.finish()
            except OSError:
                pass  # the disk filled while finishing: the flushed prefix stays readable
            finally:
                try:
                    self._file.close()
                except OSError:
                    pass

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # -- internals -------------------------------------------------------------------------

    def _flush(self, log_time_ns: int) -> None:
        self._writer.flush()
        self._last_flush_ns = log_time_ns

    def _schema_id(self, name: str, data: dict[str, Any]) -> int:
        schema_id = self._schema_ids.get(name)
        if schema_id is None:
            encoded = json.dumps(data, separators=(",", ":")).encode()
            schema_id = self._writer.register_schema(name, SchemaEncoding.JSONSchema, encoded)
            self._schema_ids[name] = schema_id
        return schema_id

    def _open_channel(self, key: str) -> _Channel:
        info = parse_key(key)
        if info is None:
            channel_id = self._writer.register_channel(key, MessageEncoding.MessagePack, 0)
            channel = _Channel(channel_id, None, None)
        else:
            schema_id = self._schema_id(schema_name(info.msg_type), json_schema(info.msg_type))
            channel_id = self._writer.register_channel(key, MessageEncoding.MessagePack, schema_id)
            channel = _Channel(channel_id, info.msg_type, info.vessel)
        self._channels[key] = channel
        return channel

    def _write_viz(self, topic: str, schema: str, message: dict[str, Any], log_time_ns: int) -> None:
        channel = self._channels.get(topic)
        if channel is None:
            schema_id = self._schema_id(schema, foxglove.SCHEMAS[schema])
            channel = _Channel(self._writer.register_channel(topic, MessageEncoding.JSON, schema_id), None, None)
            self._channels[topic] = channel
        channel.sequence += 1
        data = json.dumps(message, separators=(",", ":")).encode()
        self._writer.add_message(channel.id, log_time_ns, data, log_time_ns, channel.sequence)

    def _visualise(self, channel: _Channel, payload: bytes, log_time_ns: int, msg: Message | None) -> None:
        assert channel.msg_type is not None
        if not isinstance(msg, channel.msg_type):
            try:
                msg = decode(payload, channel.msg_type)
            except ProtocolError:
                return  # recorded as it came; the world counts it as bad_message
        vessel = channel.vessel
        if isinstance(msg, Truth) and vessel is not None:
            t_ns = foxglove.seconds_to_ns(msg.t)
            hull = foxglove.hull_scene(vessel, msg, self._hull_length_m, self._hull_width_m, t_ns)
            self._write_viz(foxglove.hull_topic(vessel), foxglove.SCENE_UPDATE, hull, log_time_ns)
            frame = foxglove.vessel_transform(vessel, msg, t_ns)
            self._write_viz(foxglove.FRAMES_TOPIC, foxglove.FRAME_TRANSFORMS, frame, log_time_ns)
        elif isinstance(msg, Status) and vessel is not None:
            t_ns = foxglove.seconds_to_ns(msg.tick * self._dt_control_s)
            plan = foxglove.plan_scene(vessel, msg, t_ns)
            self._write_viz(foxglove.plan_topic(vessel), foxglove.SCENE_UPDATE, plan, log_time_ns)
        elif isinstance(msg, Event):
            log = foxglove.event_log(msg, foxglove.seconds_to_ns(msg.t))
            self._write_viz(foxglove.EVENTS_TOPIC, foxglove.LOG, log, log_time_ns)

"""Reading recorded runs: contents, summary, CSV export and replay (``fleet bag``).

Logs are read with the mcap stream reader, front to back, so a log whose world was killed — no
summary, maybe half a chunk at the end — still yields every complete message; it is then reported
``truncated`` with the log time of its last complete message. Nothing here prints.

Event ``detail`` conventions read by :func:`log_info`: ``latched`` — ``detail["to"]`` the host and
``detail["attempt"]`` the attempt number; ``collision`` / ``near_miss`` — ``detail["other"]`` the
second vessel. A missing entry is reported as unknown (the attempt is then the number of
``attempt_started`` events so far).
"""

from __future__ import annotations

import csv
import json
import struct
import time
from collections import Counter, defaultdict
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import zenoh
import zstandard
from mcap.exceptions import EndOfFile, McapError
from mcap.records import Channel, Footer, Message as McapMessage, Metadata, Schema
from mcap.stream_reader import MAGIC_SIZE, StreamReader

from fleet.protocol import MESSAGE_TYPES, Event, KeyInfo, Message, ProtocolError, decode, parse_key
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

    @property
    def scenario_metadata(self) -> dict[str, str] | None:
        return self.metadata.get("scenario")

    def scenario(self) -> Scenario | None:
        """The recorded scenario, or None if absent or no longer valid."""
        meta = self.scenario_metadata
        if meta is None or "toml" not in meta:
            return None
        try:
            return parse_scenario(meta["toml"], "recorded scenario")
        except ScenarioError:
            return None

    def decoded(self, msg_type: type[Message]) -> Iterator[tuple[RecordedMessage, KeyInfo, Message]]:
        """Messages of one type on key-space channels, strictly decoded; invalid payloads are skipped."""
        for rec in self.messages:
            if rec.message_encoding != "msgpack":
                continue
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
    if head != _MAGIC[: len(head)]:
        f.close()
        raise LogError(f"{path}: not an MCAP file (bad magic)")
    f.seek(0)
    return f


def read_log(path: Path | str) -> LogContents:
    """Read every complete record of a log, tolerating a truncated end.

    Raises
    ------
    LogError
        The file is missing, unreadable or not an MCAP file.
    """
    path = Path(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    metadata: dict[str, dict[str, str]] = {}
    messages: list[RecordedMessage] = []
    counts: Counter[int] = Counter()
    damage: str | None = None
    finished = False
    with _open_checked(path) as f:
        reader = StreamReader(_ExactReads(f), validate_crcs=True, record_size_limit=2**31)
        try:
            for record in reader.records:
                if isinstance(record, McapMessage):
                    ch = channels.get(record.channel_id)
                    if ch is None:
                        damage = f"a message on channel {record.channel_id}, which was never declared"
                        break
                    schema = schemas.get(ch.schema_id)
                    messages.append(RecordedMessage(
                        ch.topic, ch.message_encoding, schema.name if schema else "", record.log_time,
                        record.publish_time, record.sequence, record.data))
                    counts[ch.id] += 1
                elif isinstance(record, Channel):
                    channels[record.id] = record
                elif isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Footer):
                    finished = True
        except EndOfFile:
            damage = "the file ends in the middle of a record (the writer did not finish)"
        except (McapError, ValueError, struct.error, zstandard.ZstdError) as exc:
            if not messages and not channels and not metadata:
                raise LogError(f"{path}: not a readable MCAP file ({type(exc).__name__}: {exc})") from None
            damage = f"damaged data after the last complete record ({type(exc).__name__}: {exc})"
    if damage is None and not finished:
        damage = "the file ends without a footer"
    by_id = sorted(channels.values(), key=lambda c: c.id)
    channel_infos = [
        ChannelInfo(c.topic, c.message_encoding, schemas[c.schema_id].name if c.schema_id in schemas else "",
                    counts[c.id])
        for c in by_id
    ]
    return LogContents(
        path=path,
        metadata=metadata,
        channels=channel_infos,
        schemas={s.name: (s.encoding, s.data) for s in schemas.values()},
        messages=messages,
        truncated=damage is not None,
        damage=damage,
        last_complete_ns=max((m.log_time_ns for m in messages), default=None),
    )


# -- summary ---------------------------------------------------------------------------------


@dataclass
class VesselOutcome:
    """What happened to one vessel, from the recorded events."""

    vessel: str
    attempts_started: int = 0
    attempts_failed: int = 0
    latched_to: str | None = None  # of the first latch
    latched_attempt: int | None = None
    latched_t: float | None = None  # s
    latches: int = 0  # more than one when a fixed dock releases the vessel after each capture
    docking_abandoned: bool = False
    collisions: int = 0
    near_misses: int = 0
    lost: bool = False


@dataclass(frozen=True)
class LogInfo:
    """Summary of a log (``fleet bag info``)."""

    path: Path
    run: str | None
    scenario_name: str | None
    start_s: float | None
    end_s: float | None
    message_count: int
    channels: list[ChannelInfo]
    vessels: list[VesselOutcome]
    event_counts: dict[str, int]
    mission_complete: bool
    truncated: bool
    truncation_note: str | None  # what truncation means for this log

    @property
    def duration_s(self) -> float:
        if self.start_s is None or self.end_s is None:
            return 0.0
        return round(self.end_s - self.start_s, 9)  # ns resolution

    def to_dict(self) -> dict[str, Any]:
        return {
            "path": str(self.path), "run": self.run, "scenario": self.scenario_name,
            "start_s": self.start_s, "end_s": self.end_s, "duration_s": self.duration_s,
            "messages": self.message_count,
            "channels": [asdict(c) for c in self.channels],
            "vessels": [asdict(v) for v in self.vessels],
            "events": self.event_counts, "mission_complete": self.mission_complete,
            "truncated": self.truncated, "truncation_note": self.truncation_note,
        }


def _detail_str(event: Event, name: str) -> str | None:
    value = event.detail.get(name)
    return value if isinstance(value, str) else None


def _outcomes(contents: LogContents, scenario: Scenario | None) -> tuple[list[VesselOutcome], Counter[str], bool]:
    ids: list[str] = list(scenario.ids) if scenario else []
    for rec in contents.messages:
        info = parse_key(rec.topic)
        if info is not None and info.vessel is not None and info.vessel not in ids:
            ids.append(info.vessel)
    outcome = {v: VesselOutcome(v) for v in ids}

    def of(vessel: str | None) -> VesselOutcome | None:
        if vessel is None:
            return None
        if vessel not in outcome:
            outcome[vessel] = VesselOutcome(vessel)
        return outcome[vessel]

    kinds: Counter[str] = Counter()
    mission_complete = False
    for _, _, ev in contents.decoded(Event):
        assert isinstance(ev, Event)
        kinds[ev.kind] += 1
        o = of(ev.vessel)
        if ev.kind == "mission_complete":
            mission_complete = True
        elif o is None:
            continue
        elif ev.kind == "attempt_started":
            o.attempts_started += 1
        elif ev.kind == "attempt_failed":
            o.attempts_failed += 1
        elif ev.kind == "latched":
            o.latches += 1
            if o.latched_t is not None:
                continue
            attempt = ev.detail.get("attempt")
            o.latched_to = _detail_str(ev, "to")
            o.latched_attempt = attempt if isinstance(attempt, int) else o.attempts_started or None
            o.latched_t = ev.t
        elif ev.kind == "docking_abandoned":
            o.docking_abandoned = True
        elif ev.kind == "vessel_lost":
            o.lost = True
        elif ev.kind in ("collision", "near_miss"):
            other = of(_detail_str(ev, "other"))
            for who in (o,) if other is None or other is o else (o, other):
                if ev.kind == "collision":
                    who.collisions += 1
                else:
                    who.near_misses += 1
    return list(outcome.values()), kinds, mission_complete


def log_info(path: Path | str) -> LogInfo:
    """Summarise a log: run, scenario, time span, channels, per-vessel outcome, truncation."""
    contents = read_log(path)
    meta = contents.scenario_metadata or {}
    scenario = contents.scenario()
    times = [m.log_time_ns for m in contents.messages]
    vessels, kinds, mission_complete = _outcomes(contents, scenario)
    note = None
    if contents.truncated:
        if contents.last_complete_ns is None:
            note = f"no complete message; {contents.damage}"
        else:
            note = (f"last complete message at t = {contents.last_complete_ns / 1e9:.3f} s; anything after it "
                    f"was lost ({contents.damage})")
    return LogInfo(
        path=contents.path,
        run=meta.get("run"),
        scenario_name=meta.get("name"),
        start_s=min(times) / 1e9 if times else None,
        end_s=max(times) / 1e9 if times else None,
        message_count=len(contents.messages),
        channels=contents.channels,
        vessels=vessels,
        event_counts=dict(kinds),
        mission_complete=mission_complete,
        truncated=contents.truncated,
        truncation_note=note,
    )


# -- CSV export ------------------------------------------------------------------------------

# Column suffixes of the fixed-length vectors of the messages.
VECTOR_NAMES: dict[str, tuple[str, ...]] = {
    "state": ("x", "y", "psi", "u", "v", "r"),
    "nav": ("x", "y", "psi", "u", "v", "r"),
    "thrust": ("f1", "f2", "f3", "f4"),
    "tau_d": ("X", "Y", "N"),
    "ref": ("x", "y", "psi"),
}


def flatten(msg: Message) -> dict[str, Any]:
    """A message as flat CSV columns: ``state_x, …``; variable-length lists and maps as JSON."""
    row: dict[str, Any] = {}
    for name, value in msg.model_dump().items():
        if name in VECTOR_NAMES and isinstance(value, list) and len(value) == len(VECTOR_NAMES[name]):
            row.update({f"{name}_{suffix}": x for suffix, x in zip(VECTOR_NAMES[name], value)})
        elif isinstance(value, (list, dict)):
            row[name] = json.dumps(value, separators=(",", ":"))
        else:
            row[name] = "" if value is None else value
    return row


def export_csv(path: Path | str, outdir: Path | str) -> list[Path]:
    """Write one CSV per message type per vessel (``truth_A.csv``, …), plus ``events.csv`` and
    ``clock.csv``; the first column is the log time in s. Returns the files written."""
    contents = read_log(path)
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    rows: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for msg_type in MESSAGE_TYPES.values():
        for rec, info, msg in contents.decoded(msg_type):
            name = "events" if msg_type is Event else msg_type.msg_name
            stem = f"{name}_{info.vessel}" if info.vessel is not None else name
            rows[stem].append({"log_time_s": rec.log_time_s, **flatten(msg)})
    written = []
    for stem in sorted(rows):
        columns: dict[str, None] = {}
        for row in rows[stem]:
            columns.update(dict.fromkeys(row))
        out = outdir / f"{stem}.csv"
        with open(out, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(columns), restval="")
            writer.writeheader()
            writer.writerows(rows[stem])
        written.append(out)
    return written


# -- replay ----------------------------------------------------------------------------------


@dataclass
class _TopicFilter:
    expressions: list[zenoh.KeyExpr]
    cache: dict[str, bool] = field(default_factory=dict)

    def __call__(self, topic: str) -> bool:
        hit = self.cache.get(topic)
        if hit is None:
            try:
                key = zenoh.KeyExpr(topic)
            except zenoh.ZError:
                hit = False
            else:
                hit = any(e.intersects(key) for e in self.expressions)
            self.cache[topic] = hit
        return hit


def topic_filter(topics: list[str] | None) -> Callable[[str], bool]:
    """A predicate matching recorded keys against Zenoh key expressions (None: everything).

    Raises
    ------
    LogError
        An expression is not a valid key expression.
    """
    if not topics:
        return lambda topic: True
    expressions = []
    for t in topics:
        try:
            expressions.append(zenoh.KeyExpr(t))
        except zenoh.ZError:
            raise LogError(f"not a valid key expression: {t!r}") from None
    return _TopicFilter(expressions)


def replayable(contents: LogContents, start_s: float = 0.0, topics: list[str] | None = None) -> list[RecordedMessage]:
    """The recorded wire messages (msgpack channels, not the viz json) to replay, in log-time order,
    from ``start_s`` seconds after the first message on."""
    wanted = topic_filter(topics)
    wire = [m for m in contents.messages if m.message_encoding == "msgpack" and wanted(m.topic)]
    wire.sort(key=lambda m: m.log_time_ns)  # stable: same-time messages keep their recorded order
    if not wire or start_s <= 0:
        return wire
    first_ns = min(m.log_time_ns for m in contents.messages)
    start_ns = first_ns + round(start_s * 1e9)
    return [m for m in wire if m.log_time_ns >= start_ns]


def play(
    path: Path | str | LogContents,
    session_put: Callable[[str, bytes], None],
    rate: float = 1.0,
    loop: bool = False,
    start: float = 0.0,
    topics: list[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    sleep: Callable[[float], None] = time.sleep,
    clock: Callable[[], float] = time.monotonic,
) -> int:
    """Republish a log's recorded payloads on their keys with the recorded timing.

    Parameters
    ----------
    path
        The log, or its contents as read by :func:`read_log`.
    session_put
        ``put(key, payload)``, e.g. ``zenoh.Session.put``.
    rate
        Playback speed (2 = twice as fast); 0 or inf: as fast as possible.
    loop
        Start again at the end, until interrupted (returns at once if nothing matches).
    start
        Seconds after the log's first message to start at.
    topics
        Zenoh key expressions; only matching keys are replayed (None: all).
    progress
        Called after each message with (messages done in this pass, messages per pass).
    sleep, clock
        Wall-clock waiting and reading (s), replaceable in tests.

    Returns
    -------
    int
        Number of messages published.
    """
    if not rate >= 0:
        raise ValueError(f"rate must be >= 0, got {rate}")
    contents = path if isinstance(path, LogContents) else read_log(path)
    wire = replayable(contents, start, topics)
    paced = 0 < rate < float("inf")
    published = 0
    while wire:
        t0_ns = wire[0].log_time_ns
        wall0 = clock()
        for i, msg in enumerate(wire, 1):
            if paced:
                delay = (msg.log_time_ns - t0_ns) / 1e9 / rate - (clock() - wall0)
                if delay > 0:
                    sleep(delay)
            session_put(msg.topic, msg.data)
            published += 1
            if progress is not None:
                progress(i, len(wire))
        if not loop:
            break
    return published

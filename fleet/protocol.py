"""The wire contract: Zenoh key space, msgpack messages, run ids (docs/design.md, "Key space").

This is the only module that builds key strings or touches msgpack. Every payload is a msgpack map
with a schema version ``v``; decoding is strict (unknown or missing field, wrong type, non-finite
number, out-of-range value → :class:`ProtocolError`), so a process can count and drop it. It also
holds the names the recording contract shares between the recorder and the log readers.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from datetime import datetime, timezone
from enum import StrEnum
from functools import cached_property
from typing import Annotated, Any, ClassVar, Final, Literal

import math
import re
import secrets

import msgpack
import msgspec
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, WithJsonSchema, model_validator

SCHEMA_VERSION = 1
ROOT = "fleet"
# A vessel id or run id is one key chunk: no key-expression characters (``*``, ``$``, ``?``, ``#``)
# and no ``/``, so that neither can widen or change the key space it is put into.
ID_PATTERN = r"^[A-Za-z0-9_\-]+$"
RUN_ID = re.compile(r"^[A-Za-z0-9_\-.]{1,96}$")
MAX_ID_LENGTH = 32


class FixedDock(StrEnum):
    """What a vessel moored to a fixed dock is latched to (``latched_to``, a ``latched`` event's
    ``to``): not a vessel, so a type of its own beside the vessel ids (plain ``str``).

    A ``StrEnum``, so the wire carries it as the string ``"dock"`` and a decoded ``"dock"`` equals
    it: messages stay readable and need no translation. The scenario reserves the name, so no
    vessel id equals it.
    """

    DOCK = "dock"


FIXED_DOCK: Final = FixedDock.DOCK

# The recording contract: the MCAP metadata record holding the scenario, and the schema names.
SCENARIO_METADATA = "scenario"  # {run, name, toml}
# How the world recorded: {compression: one of COMPRESSIONS, exclude: a JSON list of the patterns
# whose channels it did not record (fleet.bus.topic_matcher)}.
RECORDING_METADATA = "recording"
COMPRESSIONS = ("zstd", "lz4", "none")  # chunk compression of a log; "none": uncompressed chunks
# Hz of log time at which a log draws each vessel's hull, body frame and plan by default (fleet run
# --viz-hz). Drawing every control period (5 Hz) was most of the world's own work at large fleets;
# 1 Hz still shows the manoeuvres (a vessel moves about half a metre), and the wire keeps every tick.
VIZ_HZ = 1.0
# Each vessel's brain: {<vessel id>: JSON {name, source, package, version, params}} (fleet.brains).
BRAINS_METADATA = "brains"
TASK_METADATA = "task"  # {"record": the JSON of the task's name, source, package, version and parameters}
# What the world rejected is recorded as it came, apart: on the channel ``/rejected/<key>``, a topic
# that no key of the key space begins with, so that no reader of the wire channels takes it for one.
REJECTED_PREFIX = "/rejected/"

Phase = Literal[
    "forming",  # PDE + APF guidance towards the line
    "formed",  # in its slot, holding station, waiting for its turn
    "approach",  # going to the origin of its docking line
    "docking",  # tracking the docking line (an attempt)
    "returning",  # attempt failed: back to the line's origin
    "docked",  # latched to its host
    "abandoned",  # max_attempts exhausted
]
EventKind = Literal[
    "run_started",
    "attempt_started",
    "attempt_failed",
    "latched",
    "docking_abandoned",
    "formation_reached",
    "collision",
    "near_miss",
    "late_cmd",
    "vessel_lost",
    "vessel_rejoined",
    "bad_message",
    "disturbance",
    "mission_complete",
    "run_finished",
    "brain_error",
    "task_error",
    "disturbance_error",
    "sensor_error",
    "task_result",
    "goal_reached",
    "waypoint_reached",
    "waypoint_missed",
]

# Who may report what (:data:`EVENT_KINDS`).
AGENT_EVENTS = frozenset({"attempt_started", "attempt_failed", "docking_abandoned", "bad_message", "brain_error"})
WORLD_EVENTS = frozenset(EventKind.__args__) - {"attempt_started", "attempt_failed", "docking_abandoned",
                                                "brain_error"}

Tick = Annotated[int, Field(ge=0)]
Time = Annotated[float, Field(ge=0.0)]
VesselId = Annotated[str, Field(min_length=1, max_length=MAX_ID_LENGTH, pattern=ID_PATTERN)]
Vec2 = Annotated[list[float], Field(min_length=2, max_length=2)]
Vec3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Vec4 = Annotated[list[float], Field(min_length=4, max_length=4)]
Vec6 = Annotated[list[float], Field(min_length=6, max_length=6)]
DetailValue = str | bool | int | float | list[float] | list[str] | None

# A brain's own announcement over the radio, beside the standard label (phase, attempt, docked-to):
# a small bounded map, so that no vessel can flood another's inbox. Its rule is written once, here.
ANNOUNCE_ENTRIES = 8  # at most this many keys
ANNOUNCE_KEY = r"^[a-z][a-z0-9_]{0,31}$"  # snake_case, ≤ 32 characters
ANNOUNCE_TEXT = 64  # characters in a text value
ANNOUNCE_LIST = 16  # numbers in a list value
INT64 = (-2**63, 2**63 - 1)  # what msgpack carries as an integer
_ANNOUNCE_KEY = re.compile(ANNOUNCE_KEY.removeprefix("^").removesuffix("$"))


def _announce_value_ok(x: Any) -> bool:
    t = type(x)
    if t is bool or x is None:
        return True
    if t is int:
        return INT64[0] <= x <= INT64[1]
    if t is float:
        return math.isfinite(x)
    if t is str:
        return len(x) <= ANNOUNCE_TEXT
    return (t is list and len(x) <= ANNOUNCE_LIST
            and all((type(f) is float and math.isfinite(f)) or (type(f) is int and INT64[0] <= f <= INT64[1])
                    for f in x))


def announcement_problem(a: Any) -> str | None:
    """Why ``a`` is not an announcement (None: it is one): a map of at most ANNOUNCE_ENTRIES
    snake_case keys, each to a bool, an int64, a finite number, a text of at most ANNOUNCE_TEXT
    characters, a list of at most ANNOUNCE_LIST finite numbers, or None."""
    if type(a) is not dict:
        return f"expected a map, got {type(a).__name__}"
    if len(a) > ANNOUNCE_ENTRIES:
        return f"{len(a)} entries, at most {ANNOUNCE_ENTRIES}"
    for k, x in a.items():
        if type(k) is not str or not _ANNOUNCE_KEY.fullmatch(k):
            return f"key {k!r} is not snake_case of at most 32 characters"
        if not _announce_value_ok(x):
            return (f"{k} is not a bool, an int64, a finite number, a text of at most {ANNOUNCE_TEXT} characters, "
                    f"a list of at most {ANNOUNCE_LIST} finite numbers or null")
    return None


def _checked_announcement(a: dict[str, Any]) -> dict[str, Any]:
    problem = announcement_problem(a)
    if problem is not None:
        raise ValueError(problem)
    return a


_NUMBER = {"type": "number"}
Announcement = Annotated[dict[str, Any], AfterValidator(_checked_announcement), WithJsonSchema({
    "type": "object", "maxProperties": ANNOUNCE_ENTRIES, "propertyNames": {"pattern": ANNOUNCE_KEY},
    "additionalProperties": {"anyOf": [
        {"type": "boolean"}, {"type": "integer", "minimum": INT64[0], "maximum": INT64[1]}, _NUMBER,
        {"type": "string", "maxLength": ANNOUNCE_TEXT}, {"type": "array", "items": _NUMBER, "maxItems": ANNOUNCE_LIST},
        {"type": "null"}]},
    "description": "the brain's own announcement: a small bounded map, carried by the radio as it is"})]
# An empty announcement is left out of a message's encoding: a brain that announces nothing of its
# own sends what it sent before there were announcements, and the world builds radio entries so.
_NO_ANNOUNCEMENT = Field(default_factory=dict, exclude_if=lambda a: not a)


class ProtocolError(ValueError):
    """A payload that is not a valid message of the expected type."""


def check_run_id(run: str) -> str:
    """The run id if it is one key chunk of letters, digits, ``-``, ``_`` and ``.``; else ValueError."""
    if not isinstance(run, str) or not RUN_ID.match(run) or run in (".", ".."):
        raise ValueError(f"run id {run!r}: use 1 to 96 letters, digits, '-', '_' and '.' "
                         "(no key-expression characters)")
    return run


# The fixed run ids: what `fleet world` and `fleet agent` started by hand share when not given
# --run (the same on every host, so they meet), and the in-process runner's (its keys are hashed
# with the truths, tools/truth_hashes.py).
MANUAL_RUN = "manual"
LOCAL_RUN = "local"
RUN_NAME_CUT = 60  # characters of a run's name kept in a minted id: room left for the tag


def mint_run_id(name: str, tag: str | None = None) -> str:
    """The id of a new run of ``name`` (a scenario's or a sweep's): ``<name>-<tag>``, checked.

    Without a tag, the UTC time to the millisecond and 8 random hex digits
    (``<name>-YYYYmmdd-HHMMSS-mmm-xxxxxxxx``): unique within the same millisecond, so two runs
    started together never share a log or a key space. With one (a sweep's content key), the same
    run gets the same id again. The name is cut to :data:`RUN_NAME_CUT` characters, so that a long
    scenario name still makes a valid id.
    """
    if tag is None:
        now = datetime.now(timezone.utc)
        tag = f"{now.strftime('%Y%m%d-%H%M%S')}-{now.microsecond // 1000:03d}-{secrets.token_hex(4)}"
    return check_run_id(f"{name[:RUN_NAME_CUT]}-{tag}")


class Message(BaseModel):
    """Base of every wire message: strict, immutable, finite numbers only."""

    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, allow_inf_nan=False)
    msg_name: ClassVar[str]
    v: Literal[1] = SCHEMA_VERSION


class Clock(Message):
    msg_name: ClassVar[str] = "clock"
    tick: Tick
    t: Time
    mode: Literal["lockstep", "realtime"]


class Neighbour(BaseModel):
    """Relative pose of another vessel, expressed in the receiving vessel's body frame B."""

    model_config = Message.model_config
    id: VesselId
    dx: float  # m, forward in B
    dy: float  # m, to port (left) in B
    dpsi: float  # rad, its heading minus ours, wrapped


class InboxEntry(BaseModel):
    """What a neighbour announced over the emulated radio (as of ``tick``)."""

    model_config = Message.model_config
    id: VesselId
    tick: Tick
    phase: Phase
    attempt: Annotated[int, Field(ge=0)]
    docked_to: VesselId | None
    announce: Announcement = _NO_ANNOUNCEMENT  # the brain's own (left out when empty, as the world builds it)


SensorName = Annotated[str, Field(pattern=ID_PATTERN, max_length=MAX_ID_LENGTH)]
MAX_READINGS_BYTES = 65_536  # the wire's cap on the sensors' readings of one observation, encoded
_NO_READINGS = Field(default_factory=dict, exclude_if=lambda r: not r)


class Obs(Message):
    msg_name: ClassVar[str] = "obs"
    tick: Tick
    t: Time
    nav: Vec6  # [x, y, ψ] in W (m, rad), [u, v, r] in B (m/s, rad/s), as sensed
    neighbours: list[Neighbour]  # what the sensor ``neighbours`` sees (fleet.sensors)
    inbox: list[InboxEntry]
    latched_to: VesselId | None  # the latch's contact sensor: what this vessel is latched to
    # every other sensor's reading, by its name: a map of its Reading's fields (fleet.sensor); left
    # out when the scenario has none, as the paper's have none
    sensors: dict[SensorName, dict[str, Any]] = _NO_READINGS


class Cmd(Message):
    """A vessel's command of one tick: its actuators (``thrust``, ``latch``) and its announcement.

    Only the actuators act on the world. ``phase``, ``attempt`` and ``docked_to`` are what it
    announces over the radio, the standard label every vessel gives: labels in the log, the view
    and ``fleet ps``, never a verdict (an announced ``abandoned`` is the vessel giving up, which
    fails the run). ``announce`` is the brain's own, a bounded map the radio carries as it is.
    """

    msg_name: ClassVar[str] = "cmd"
    tick: Tick
    thrust: Vec4  # actuator: N, [f1, f2, f3, f4]
    phase: Phase
    attempt: Annotated[int, Field(ge=0)]
    docked_to: VesselId | None
    latch: bool = False  # actuator: the latch armed (it latches inside the capture envelope; disarmed, it lets go)
    announce: Announcement = _NO_ANNOUNCEMENT  # radio content of the brain's own: never read by the world


class Status(Message):
    msg_name: ClassVar[str] = "status"
    tick: Tick
    phase: Phase
    attempt: Annotated[int, Field(ge=0)]
    solve_ms: Annotated[float, Field(ge=0.0)]
    solver_ok: bool
    cost: float
    ref: Vec3  # [x, y, ψ] in W, the reference at this tick
    pred: list[Vec2]  # predicted positions in W over the horizon
    # m, distance to its slot relative to its neighbours; 0 when not forming, None when a neighbour
    # it needs is out of sensing range
    formation_error: Annotated[float, Field(ge=0.0)] | None
    saturated: Annotated[int, Field(ge=0, le=4)] = 0  # thrusts the brain asked beyond ±thrust_max, clipped


class Truth(Message):
    msg_name: ClassVar[str] = "truth"
    tick: Tick
    t: Time
    state: Vec6  # true X
    thrust: Vec4  # N, as applied
    tau_d: Vec3  # disturbance [X, Y, N] in B
    latched_to: VesselId | None


ComponentName = Annotated[str, Field(min_length=1, max_length=MAX_ID_LENGTH, pattern=ID_PATTERN)]
Quantity = Annotated[str, Field(max_length=2 * MAX_ID_LENGTH + 1, pattern=r"^[A-Za-z0-9_\-]+\.[a-z][a-z0-9_]*$")]


class SeaState(Message):
    """The sea over [nT, (n+1)T], one message a period: each component's share of every vessel's τ_d
    (the truth's ``tau_d`` is their sum) and what components report of it, vessel by vessel."""

    msg_name: ClassVar[str] = "sea"
    tick: Tick
    t: Time
    vessels: list[VesselId]  # the order of every list below: the scenario's
    force: dict[ComponentName, list[Vec3]]  # [X, Y, N] in each body frame; zeros where it does not act
    values: dict[Quantity, list[float]] = {}  # "<component>.<quantity>", e.g. "waves.elevation" (m)


class Event(Message):
    msg_name: ClassVar[str] = "event"
    tick: Tick
    t: Time
    kind: EventKind
    vessel: VesselId | None
    detail: dict[str, DetailValue]


ProcessName = Annotated[str, Field(pattern=r"^(world|usv/[A-Za-z0-9_\-]{1,32})$")]  # "world" | "usv/<id>"
RunId = Annotated[str, Field(min_length=1, max_length=96, pattern=RUN_ID.pattern)]
ZenohId = Annotated[str, Field(pattern=r"^[0-9a-f]{1,32}$")]  # a Zenoh session id, in hex


class ProcessInfo(Message):
    """A process's answer on ``fleet/<run>/ps/world`` or ``fleet/<run>/ps/usv/<id>`` (``fleet ps``).

    The common part says which process it is and where it runs; the world fills in the run's
    figures and leaves the vessel's empty, an agent the other way round.
    """

    msg_name: ClassVar[str] = "process_info"
    process: ProcessName
    run: RunId
    pid: Annotated[int, Field(ge=0)]
    host: Annotated[str, Field(max_length=255)]
    zid: ZenohId  # the Zenoh id of its session: the source of what it publishes
    state: Literal["waiting", "running", "finished"]  # waiting: for its agents / its world
    uptime_s: Annotated[float, Field(ge=0.0)]  # s of wall time since the shell started
    tick: Tick  # world: the tick being computed; agent: its last observation's
    t: Time
    bad_messages: Annotated[int, Field(ge=0)]  # counted by this process
    # the world's (None for an agent)
    scenario: str | None
    mode: Literal["lockstep", "realtime"] | None
    t_max: Time | None
    vessels: Annotated[int, Field(ge=0)] | None  # in the scenario
    alive: Annotated[int, Field(ge=0)] | None  # of them, with a liveliness token
    lost: list[VesselId] | None
    # at start-up: the agents not alive yet; in lockstep: those whose command of this tick has not come
    waiting_for: list[VesselId] | None
    late_cmds: Annotated[int, Field(ge=0)] | None
    log: str | None  # the MCAP file it records to
    # a vessel agent's (None for the world)
    phase: Phase | None
    attempt: Annotated[int, Field(ge=0)] | None
    solve_ms: Annotated[float, Field(ge=0.0)] | None  # its last solve
    solver_ok: bool | None
    brain: Annotated[str, Field(max_length=200)] | None = None  # the brain deciding for the vessel

    @model_validator(mode="after")
    def _fields_of_its_kind(self) -> "ProcessInfo":
        world = ("scenario", "mode", "t_max", "vessels", "alive", "lost", "waiting_for", "late_cmds")
        agent = ("phase", "attempt", "solve_ms", "solver_ok", "brain")
        required, absent = (world, agent) if self.process == "world" else ((), world + ("log",))
        missing = [f for f in required if getattr(self, f) is None]
        extra = [f for f in absent if getattr(self, f) is not None]
        if missing:
            raise ValueError(f"the world's answer lacks {', '.join(missing)}")
        if extra:
            raise ValueError(f"an answer of {self.process} cannot carry {', '.join(extra)}")
        return self


class ScenarioInfo(Message):
    """The world's answer on ``fleet/<run>/scenario``: the scenario as run (as in the log's metadata)."""

    msg_name: ClassVar[str] = "scenario_info"
    run: RunId
    name: str
    toml: str


MESSAGE_TYPES: dict[str, type[Message]] = {
    m.msg_name: m for m in (Clock, Obs, Cmd, Status, Truth, SeaState, Event, ProcessInfo, ScenarioInfo)
}


def encode(msg: Message) -> bytes:
    """Message → msgpack bytes (a map with ``v``)."""
    return msgpack.packb(msg.model_dump(), use_bin_type=True)


def encode_obs(tick: int, t: float, nav: list[float], neighbours: Iterable[tuple[str, float, float, float]],
               inbox: list[dict[str, Any]], latched_to: str | None,
               sensors: dict[str, dict[str, Any]] | None = None) -> bytes:
    """The bytes of ``encode(Obs(...))`` from plain values, for the world's hot path.

    ``neighbours`` are ``(id, dx, dy, dpsi)``, ``inbox`` entries as ``InboxEntry.model_dump()``,
    ``sensors`` the other sensors' readings by name (none: left out). The world builds tens of
    thousands of neighbour records per second at large fleets; building them as pydantic objects
    cost more than everything else it does. ``tests/test_protocol.py`` holds the two encodings byte
    for byte equal.
    """
    obs = {"v": SCHEMA_VERSION, "tick": tick, "t": t, "nav": nav,
           "neighbours": [{"id": i, "dx": dx, "dy": dy, "dpsi": dpsi} for i, dx, dy, dpsi in neighbours],
           "inbox": inbox, "latched_to": latched_to}
    if sensors:
        obs["sensors"] = sensors
    return msgpack.packb(obs, use_bin_type=True)


def decode(payload: bytes, msg_type: type[Message]) -> Message:
    """Strictly decode msgpack bytes into ``msg_type``; raise :class:`ProtocolError` otherwise."""
    try:
        data = msgpack.unpackb(payload, raw=False, strict_map_key=True)
    except Exception as exc:  # msgpack raises several unrelated types
        raise ProtocolError(f"not msgpack: {exc or type(exc).__name__}") from None
    if not isinstance(data, dict):
        raise ProtocolError(f"expected a map, got {type(data).__name__}")
    if type(data.get("v")) is not int or data["v"] != SCHEMA_VERSION:
        raise ProtocolError(f"schema version {data.get('v')!r}, expected {SCHEMA_VERSION}")
    try:
        return msg_type.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "payload"
        raise ProtocolError(f"{msg_type.msg_name}.{where}: {first['msg']}") from None


# -- the agent's observation, decoded without building pydantic objects ------------------------------
# An agent decodes one observation per control period, with a record per sensed neighbour; pydantic
# builds an object per record, which cost more than all the checks. msgspec decodes the same map into
# frozen structs with the same attributes (``obs.nav``, ``obs.neighbours[i].dx``, ...), and what
# msgspec cannot say (finite numbers, ranges, id patterns, phases) is checked below. The rules stay
# the pydantic models': this path accepts a subset of what :func:`decode` accepts (the tests hold
# it so on the hostile payloads and the fuzzer's), and whatever it refuses is decoded by
# :func:`decode`, which gives the error, or the message if the fast path was only stricter.


class NeighbourRecord(msgspec.Struct, frozen=True, forbid_unknown_fields=True, gc=False):
    """:class:`Neighbour` as :func:`decode_obs` gives it."""

    id: str
    dx: float
    dy: float
    dpsi: float


class InboxRecord(msgspec.Struct, frozen=True, forbid_unknown_fields=True, gc=False):
    """:class:`InboxEntry` as :func:`decode_obs` gives it."""

    id: str
    tick: int
    phase: str
    attempt: int
    docked_to: str | None
    announce: dict[str, Any] = msgspec.field(default_factory=dict)


class ObsRecord(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """:class:`Obs` as :func:`decode_obs` gives it: the same attributes, frozen (``msg_name`` too)."""

    v: int
    tick: int
    t: float
    nav: list[float]
    neighbours: list[NeighbourRecord]
    inbox: list[InboxRecord]
    latched_to: str | None
    sensors: dict[str, Any] = {}  # a scenario with sensors decodes them into their Readings (obs_decoder)
    msg_name: ClassVar[str] = "obs"


_OBS_DECODER = msgspec.msgpack.Decoder(ObsRecord)
_ID = re.compile(ID_PATTERN.removeprefix("^").removesuffix("$"))  # for fullmatch: no "$" before a newline
_PHASES = frozenset(Phase.__args__)
_GOOD_IDS: set[str] = set()  # ids already matched: the same few come every period
_GOOD_IDS_MAX = 4096


def _is_id(s: str | None) -> bool:
    if s in _GOOD_IDS:
        return True
    if s is None or len(s) > MAX_ID_LENGTH or not _ID.fullmatch(s):
        return False
    if len(_GOOD_IDS) >= _GOOD_IDS_MAX:
        _GOOD_IDS.clear()
    _GOOD_IDS.add(s)
    return True


def _obs_rules_hold(o: ObsRecord) -> bool:
    """What :class:`Obs` requires beyond the types msgspec checks (``latched_to``/``docked_to`` may be None)."""
    isfinite = math.isfinite
    return (o.v == SCHEMA_VERSION and o.tick >= 0 and o.t >= 0.0 and isfinite(o.t)
            and len(o.nav) == 6 and all(map(isfinite, o.nav)) and (o.latched_to is None or _is_id(o.latched_to))
            and all(_is_id(n.id) and isfinite(n.dx) and isfinite(n.dy) and isfinite(n.dpsi) for n in o.neighbours)
            and all(_is_id(e.id) and e.tick >= 0 and e.phase in _PHASES and e.attempt >= 0
                    and (e.docked_to is None or _is_id(e.docked_to)) and (not e.announce or announcement_problem(e.announce) is None)
                    for e in o.inbox))


def decode_obs(payload: bytes) -> ObsRecord:
    """An observation, strictly decoded as :func:`decode` would (:class:`ProtocolError` otherwise),
    without pydantic objects: the agent's hot path."""
    return _decoded(payload, _OBS_DECODER, ObsRecord)


def _decoded(payload: bytes, decoder: msgspec.msgpack.Decoder, record: type[ObsRecord]) -> ObsRecord:
    try:
        obs = decoder.decode(payload)
        if _obs_rules_hold(obs) and (not obs.sensors or _finite(obs.sensors)):
            return obs
    except Exception:  # msgspec raises several types (a bad UTF-8 string: UnicodeDecodeError)
        pass
    valid = decode(payload, Obs)  # the error, or the message the fast path refused as only stricter
    try:
        obs = msgspec.convert(valid.model_dump(), record)
    except msgspec.ValidationError as exc:  # a reading that is not its sensor's
        raise ProtocolError(f"obs.sensors: {exc}") from None
    if not _finite(obs.sensors):
        raise ProtocolError("obs.sensors: a reading holds a number that is not finite")
    return obs


def _finite(x: Any) -> bool:
    """Whether every number in a reading (structs, lists, maps of them) is finite."""
    if isinstance(x, float):
        return math.isfinite(x)
    if isinstance(x, msgspec.Struct):
        return all(_finite(getattr(x, f)) for f in x.__struct_fields__)
    if isinstance(x, (list, tuple)):
        return all(map(math.isfinite, x)) if x and isinstance(x[0], float) else all(map(_finite, x))
    if isinstance(x, dict):
        return all(map(_finite, x.values()))
    return True


def reading_attribute(name: str) -> str:
    """The attribute of ``obs.sensors`` that holds sensor ``name``'s reading: a ``-`` in it a ``_``."""
    return re.sub(r"\W", "_", name)


def obs_decoder(readings: Mapping[str, type[msgspec.Struct]]) -> Callable[[bytes], ObsRecord]:
    """:func:`decode_obs` for a scenario whose sensors give ``readings`` (name → its ``Reading``): the
    record's ``sensors`` holds each as its struct (``obs.sensors.<name>``, a ``-`` in it a ``_``);
    none: :func:`decode_obs`."""
    if not readings:
        return decode_obs
    opts = {"frozen": True, "forbid_unknown_fields": True}
    fields = {reading_attribute(name): reading for name, reading in readings.items()}
    sensors = msgspec.defstruct("Sensors", list(fields.items()), rename=dict(zip(fields, readings)), **opts)
    record = msgspec.defstruct("ObsRecord", [("sensors", sensors)], bases=(ObsRecord,), **opts)
    decoder = msgspec.msgpack.Decoder(record)
    return lambda payload: _decoded(payload, decoder, record)


def unpack_any(payload: bytes) -> Any:
    """Plain msgpack → Python (for tools that show payloads as they are)."""
    return msgpack.unpackb(payload, raw=False, strict_map_key=False)


def payload_tick(payload: bytes) -> int | None:
    """The ``tick`` of a payload, without validating the rest (None if it has none)."""
    try:
        data = unpack_any(payload)
    except Exception:  # msgpack raises several unrelated types
        return None
    tick = data.get("tick") if isinstance(data, dict) else None
    return tick if isinstance(tick, int) and tick >= 0 else None


def json_schema(msg_type: type[Message]) -> dict[str, Any]:
    """JSON Schema of a message type, as recorded in MCAP."""
    return msg_type.model_json_schema()


def schema_name(msg_type: type[Message]) -> str:
    """MCAP schema name of a message type: ``clock`` → ``fleet.Clock``."""
    return f"fleet.{msg_type.__name__}"


Speaker = Literal["world", "agent"]  # "agent": a vessel's agent, on the keys of its own id only
Reader = Literal["world", "agent", "view", "launcher", "tools"]


@dataclass(frozen=True)
class Channel:
    """One kind of key of a run's key space: the key table's row (docs/design.md, "Key space").

    Every rule about who may say what is derived from these rows: what the world accepts, which
    events a speaker may report, the router's access control, the live view's subscriptions, the
    publishers that ``fleet topic list`` infers, and the design's own table (checked by a test).
    """

    path: str  # below ``fleet/<run>/``; ``<id>`` stands for a vessel id
    what: Literal["message", "queryable", "token"]  # put; answered when asked; a liveliness token
    msg_type: type[Message] | None  # None for a token
    speaker: Speaker  # who publishes, answers or holds it; nobody else may
    readers: tuple[Reader, ...]  # who subscribes, asks or watches (the world's recorder records every message)
    reliability: Literal["reliable"] = "reliable"  # every message is reliable and blocking: none is dropped
    # express: sent at once; batched: sent with the next express message of its link (within Zenoh's
    # batching time limit, 1 ms by default): an agent's status rides with the command it puts next
    delivery: Literal["express", "batched"] = "express"

    @cached_property
    def per_vessel(self) -> bool:
        return "<id>" in self.path

    @cached_property
    def chunks(self) -> tuple[str | None, ...]:
        """The path's chunks, None where a vessel id goes."""
        return tuple(None if c == "<id>" else c for c in self.path.split("/"))


CLOCK = Channel("clock", "message", Clock, "world", ("view", "launcher", "tools"))
OBS = Channel("usv/<id>/obs", "message", Obs, "world", ("agent",))
CMD = Channel("usv/<id>/cmd", "message", Cmd, "agent", ("world",))
STATUS = Channel("usv/<id>/status", "message", Status, "agent", ("world", "view", "tools"), delivery="batched")
VESSEL_EVENTS = Channel("usv/<id>/events", "message", Event, "agent", ("world", "view", "tools"))
TRUTH = Channel("usv/<id>/truth", "message", Truth, "world", ("view", "tools"))
SEA = Channel("sea", "message", SeaState, "world", ("view", "tools"))
EVENTS = Channel("events", "message", Event, "world", ("agent", "view", "launcher", "tools"))
ALIVE_WORLD = Channel("alive/world", "token", None, "world", ("agent", "tools"))
ALIVE_USV = Channel("alive/usv/<id>", "token", None, "agent", ("world", "tools"))
PS_WORLD = Channel("ps/world", "queryable", ProcessInfo, "world", ("tools",))
PS_USV = Channel("ps/usv/<id>", "queryable", ProcessInfo, "agent", ("tools",))
SCENARIO = Channel("scenario", "queryable", ScenarioInfo, "world", ("view",))
KEY_TABLE: tuple[Channel, ...] = (CLOCK, OBS, CMD, STATUS, VESSEL_EVENTS, TRUTH, SEA, EVENTS, ALIVE_WORLD,
                                  ALIVE_USV, PS_WORLD, PS_USV, SCENARIO)
# The kinds of event each speaker may report: an agent only of its own docking and of what it
# received; every other kind is decided by the world. See :func:`trusted_event`.
EVENT_KINDS: dict[Speaker, frozenset[str]] = {"agent": AGENT_EVENTS, "world": WORLD_EVENTS}


@dataclass(frozen=True)
class Keys:
    """Key expressions of one run: ``fleet/<run>/...``."""

    run: str

    def __post_init__(self) -> None:
        check_run_id(self.run)

    @classmethod
    def every_run(cls) -> "Keys":
        """Key expressions matching every run (``fleet/*/...``), for tools that watch them all."""
        keys = object.__new__(cls)
        object.__setattr__(keys, "run", "*")
        return keys

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.run}"

    @property
    def all(self) -> str:
        return f"{self.prefix}/**"

    def of(self, channel: Channel, vessel: str | None = None) -> str:
        """The key of ``channel`` (of ``vessel``'s, or of every vessel's with ``"*"``)."""
        if channel.per_vessel != (vessel is not None):
            raise ValueError(f"{channel.path} {'needs' if channel.per_vessel else 'takes no'} vessel id")
        return f"{self.prefix}/{channel.path.replace('<id>', vessel) if vessel is not None else channel.path}"

    @property
    def clock(self) -> str:
        return self.of(CLOCK)

    @property
    def events(self) -> str:
        """The world's events; only the world publishes here."""
        return self.of(EVENTS)

    def vessel_events(self, vessel: str) -> str:
        """A vessel agent's own events (attempts, bad observations)."""
        return self.of(VESSEL_EVENTS, vessel)

    def obs(self, vessel: str) -> str:
        return self.of(OBS, vessel)

    def cmd(self, vessel: str) -> str:
        return self.of(CMD, vessel)

    def status(self, vessel: str) -> str:
        return self.of(STATUS, vessel)

    def truth(self, vessel: str) -> str:
        return self.of(TRUTH, vessel)

    @property
    def sea(self) -> str:
        """The world's sea state: each disturbance's share of every vessel's τ_d."""
        return self.of(SEA)

    @property
    def alive_world(self) -> str:
        return self.of(ALIVE_WORLD)

    def alive_usv(self, vessel: str, session: str | None = None) -> str:
        """Vessel ``vessel``'s liveliness token; naming its ``session`` (Zenoh id) binds the vessel's
        keys to that session (docs/design.md, "The wire")."""
        key = self.of(ALIVE_USV, vessel)
        return key if session is None else f"{key}/{session}"

    @property
    def alive_all(self) -> str:
        return f"{self.prefix}/alive/**"

    @property
    def ps_world(self) -> str:
        """The world's queryable: its :class:`ProcessInfo`."""
        return self.of(PS_WORLD)

    def ps_usv(self, vessel: str) -> str:
        """Agent ``vessel``'s queryable: its :class:`ProcessInfo`."""
        return self.of(PS_USV, vessel)

    @property
    def ps_all(self) -> str:
        """What ``fleet ps`` asks: every process's queryable."""
        return f"{self.prefix}/ps/**"

    @property
    def scenario(self) -> str:
        """The world's queryable: the :class:`ScenarioInfo` of the run."""
        return self.of(SCENARIO)

    def moved(self, key: str) -> str | None:
        """A key of any run as this run's (``fleet/<other>/usv/A/truth`` → ``fleet/<run>/usv/A/truth``);
        None for a key outside ``fleet/<run>/``."""
        parts = key.split("/", 2)
        if len(parts) < 3 or parts[0] != ROOT:
            return None
        return f"{self.prefix}/{parts[2]}"


@dataclass(frozen=True)
class KeyInfo:
    """What a concrete key names: its run, its row of the key table and vessel (if any)."""

    run: str
    channel: Channel
    vessel: str | None
    session: str | None = None  # a vessel's token: the Zenoh id of the session it names, if any

    @property
    def msg_type(self) -> type[Message]:
        assert self.channel.msg_type is not None, "a token carries no message"
        return self.channel.msg_type

    @property
    def process(self) -> str:
        """The process the key belongs to, as ``fleet ps`` names it: ``world`` or ``usv/<id>``."""
        return "world" if self.vessel is None else f"usv/{self.vessel}"


def _classify(key: str, what: frozenset[str]) -> KeyInfo | None:
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != ROOT:
        return None
    rest = parts[2:]
    for channel in _BY_LENGTH.get(len(rest), ()):
        if channel.what in what and all(c is None or c == r for c, r in zip(channel.chunks, rest)):
            vessel = rest[channel.chunks.index(None)] if channel.per_vessel else None
            return KeyInfo(parts[1], channel, vessel)
    return None


_BY_LENGTH: dict[int, tuple[Channel, ...]] = {
    n: tuple(c for c in KEY_TABLE if len(c.chunks) == n) for n in {len(c.chunks) for c in KEY_TABLE}}
_ADDRESSED = frozenset({"message", "queryable"})


_PARSED: dict[str, KeyInfo | None] = {}  # the keys classified so far (a run has a few per vessel)
PARSED_KEYS_MAX = 4096  # then the memory starts again: a flood of made-up keys cannot grow it
PARSED_KEY_CHARS_MAX = 256  # longer keys are classified every time, not kept
_UNSEEN = object()


def parse_key(key: str) -> KeyInfo | None:
    """Classify a data or queryable key of the key space; None for keys outside it (or liveliness keys).

    Every message is classified by its key, and a run has few keys: the answers are remembered."""
    info = _PARSED.get(key, _UNSEEN)
    if info is _UNSEEN:
        info = _classify(key, _ADDRESSED)
        if len(key) <= PARSED_KEY_CHARS_MAX:
            if len(_PARSED) >= PARSED_KEYS_MAX:
                _PARSED.clear()
            _PARSED[key] = info
    return info  # type: ignore[return-value]


def parse_alive_key(key: str) -> KeyInfo | None:
    """Classify a liveliness key: ``fleet/<run>/alive/world``, ``.../alive/usv/<id>`` or
    ``.../alive/usv/<id>/<session>`` (the token names its session's Zenoh id); else None."""
    info = _classify(key, _TOKEN)
    if info is None:
        head, _, session = key.rpartition("/")
        info = _classify(head, _TOKEN)
        if info is None or info.vessel is None or not session:
            return None
        info = KeyInfo(info.run, info.channel, info.vessel, session)
    return info


_TOKEN = frozenset({"token"})


def run_of(key_expr: str) -> str | None:
    """The run a key expression names (``fleet/<run>/…`` with a concrete run), or None."""
    parts = key_expr.split("/")
    if len(parts) > 1 and parts[0] == ROOT and not any(c in parts[1] for c in "*$?#"):
        return parts[1]
    return None


def rejected_topic(key: str) -> str:
    """The log channel of the messages the world rejected on ``key``: ``/rejected/<key>``."""
    return REJECTED_PREFIX + key


def is_rejected_topic(topic: str) -> bool:
    return topic.startswith(REJECTED_PREFIX)


def trusted_event(info: KeyInfo, event: Event) -> bool:
    """Whether an event came from the process entitled to it: the world on ``fleet/<run>/events``,
    a vessel's agent on its own ``usv/<id>/events`` about itself."""
    speaker = info.channel.speaker
    return event.kind in EVENT_KINDS[speaker] and (speaker == "world" or event.vessel == info.vessel)


class FirstOfTick:
    """What a vessel's agent says counts once per tick (docs/design.md, "The wire"): its command, its
    status and each kind of its events, for the tick being computed, the first of its kind.

    The world keeps one for the run, and a live view one for what it draws. Not thread-safe: the
    caller serialises :meth:`take`.
    """

    def __init__(self) -> None:
        self._taken: dict[tuple[str, str], int] = {}  # (vessel, what) → tick of the last one taken

    def take(self, vessel: str, msg: Cmd | Status | Event, tick: int, late: bool = False) -> str | None:
        """None if ``msg`` counts (it is then taken), else why not. ``tick`` is the tick being
        computed; ``late``: ``msg``'s tick is one the world reported the vessel late for, whose
        answer may still come."""
        what = msg.kind if isinstance(msg, Event) else msg.msg_name
        if msg.tick != tick and not late:
            return f"{what} for tick {msg.tick} at tick {tick}"
        last = self._taken.get((vessel, what), -1)
        if msg.tick <= last:  # ticks only move on: a late answer counts only before the next tick's
            return f"a second {what} for tick {msg.tick}" if msg.tick == last else \
                f"{what} for tick {msg.tick} after one for tick {last}"
        self._taken[(vessel, what)] = msg.tick
        return None

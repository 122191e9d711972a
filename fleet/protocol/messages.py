"""The wire's messages: typed, strict, msgpack maps with a schema version (docs/design.md, "Key space")."""

from __future__ import annotations

from enum import StrEnum
import math
import re
from typing import Annotated, Any, ClassVar, Final, Literal

import msgpack
from pydantic import AfterValidator, BaseModel, ConfigDict, Field, ValidationError, WithJsonSchema, model_validator

from fleet.params import error_of
from fleet.protocol.base import ID_PATTERN, MAX_ID_LENGTH, ProtocolError, RUN_ID, SCHEMA_VERSION

class FixedDock(StrEnum):
    """What a vessel moored to a fixed dock is latched to (``latched_to``, a ``latched`` event's
    ``to``): not a vessel, so a type of its own beside the vessel ids (plain ``str``).

    A ``StrEnum``, so the wire carries it as the string ``"dock"`` and a decoded ``"dock"`` equals
    it: messages stay readable and need no translation. The scenario reserves the name, so no
    vessel id equals it.
    """

    DOCK = "dock"


FIXED_DOCK: Final = FixedDock.DOCK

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
        where, msg, _ = error_of(exc)
        raise ProtocolError(f"{msg_type.msg_name}.{where or 'payload'}: {msg}") from None


def json_schema(msg_type: type[Message]) -> dict[str, Any]:
    """JSON Schema of a message type, as recorded in MCAP."""
    return msg_type.model_json_schema()


def schema_name(msg_type: type[Message]) -> str:
    """MCAP schema name of a message type: ``clock`` → ``fleet.Clock``."""
    return f"fleet.{msg_type.__name__}"

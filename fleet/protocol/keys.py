"""The key space of a run: the key table, its rows, and the classification of a key (docs/design.md, "Key space")."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Literal

from fleet.protocol.base import ROOT
from fleet.protocol.messages import (AGENT_EVENTS, Clock, Cmd, Event, Message, Obs, ProcessInfo, ScenarioInfo, SeaState,
                                     Status, Truth, WORLD_EVENTS)
from fleet.protocol.runs import check_run_id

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


def trusted_event(info: KeyInfo, event: Event) -> bool:
    """Whether an event came from the process entitled to it: the world on ``fleet/<run>/events``,
    a vessel's agent on its own ``usv/<id>/events`` about itself."""
    speaker = info.channel.speaker
    return event.kind in EVENT_KINDS[speaker] and (speaker == "world" or event.vessel == info.vessel)

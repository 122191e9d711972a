"""The agent's observation on the hot path: encoded from plain values by the world, decoded without pydantic objects by the agent, its sensors' readings typed (docs/design.md, "Sensors")."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
import math
import re
from types import UnionType
from typing import Annotated, Any, Literal, Union, get_args, get_origin

import msgpack
import msgspec
from pydantic import BaseModel

from fleet.protocol.base import ID_PATTERN, MAX_ID_LENGTH, ProtocolError, SCHEMA_VERSION
from fleet.protocol.messages import InboxEntry, Neighbour, Obs, Phase, announcement_problem, decode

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


# -- the agent's observation, decoded without building pydantic objects ------------------------------
# An agent decodes one observation per control period, with a record per sensed neighbour; pydantic
# builds an object per record, which cost more than all the checks. msgspec decodes the same map into
# frozen structs with the same attributes (``obs.nav``, ``obs.neighbours[i].dx``, ...), and what
# msgspec cannot say (finite numbers, ranges, id patterns, phases) is checked below. The rules stay
# the pydantic models': this path accepts a subset of what :func:`decode` accepts (the tests hold
# it so on the hostile payloads and the fuzzer's), and whatever it refuses is decoded by
# :func:`decode`, which gives the error, or the message if the fast path was only stricter.


def _carried(annotation: Any) -> Any:
    """The type msgspec decodes a field of a message's model as: what the field carries (its
    constraints are the rules below), a nested model as its record."""
    origin, args = get_origin(annotation), get_args(annotation)
    if origin is Annotated:
        return _carried(args[0])
    if origin is Literal:
        return type(args[0])
    if origin is list:
        return list[_carried(args[0])]
    if origin is dict:
        return dict[str, Any]
    if origin in (Union, UnionType):
        return Union[tuple(_carried(a) for a in args)]
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return _RECORDS[annotation]
    return annotation


def record_of(model: type[BaseModel], name: str, gc: bool = False) -> type[msgspec.Struct]:
    """The frozen struct :func:`decode_obs` gives for ``model``: its fields, in its order, of the types
    they carry, with its defaults (``v`` without one: a payload must say its version)."""
    fields: list[tuple] = []
    for field_name, info in model.model_fields.items():
        carried = _carried(info.annotation)
        if info.is_required() or field_name == "v":
            fields.append((field_name, carried))
        elif info.default_factory is not None:
            fields.append((field_name, carried, msgspec.field(default_factory=info.default_factory)))
        else:
            fields.append((field_name, carried, info.default))
    record = msgspec.defstruct(name, fields, frozen=True, forbid_unknown_fields=True, gc=gc,
                               module=__name__)
    record.__doc__ = f":class:`{model.__name__}` as :func:`decode_obs` gives it: the same attributes, frozen."
    _RECORDS[model] = record
    return record


_RECORDS: dict[type[BaseModel], type[msgspec.Struct]] = {}
NeighbourRecord = record_of(Neighbour, "NeighbourRecord")
InboxRecord = record_of(InboxEntry, "InboxRecord")
ObsRecord = record_of(Obs, "ObsRecord", gc=True)
ObsRecord.msg_name = "obs"  # as the message's
# a scenario with sensors decodes their readings into their structs (obs_decoder), this one into maps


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

"""The agent's observation on the hot path: encoded from plain values by the world, decoded without pydantic objects by the agent, its sensors' readings typed (docs/design.md, "Sensors")."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
import dataclasses
import functools
import math
import re
from types import SimpleNamespace, UnionType
from typing import Annotated, Any, Union, get_args, get_origin

import annotated_types
import msgpack
import msgspec
from pydantic import AfterValidator, BaseModel, WithJsonSchema
from pydantic.fields import FieldInfo

from fleet.protocol.base import ProtocolError, SCHEMA_VERSION
from fleet.protocol.messages import InboxEntry, Neighbour, Obs, decode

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
# frozen structs with the same attributes (``obs.nav``, ``obs.neighbours[i].dx``, ...). Both the
# structs and their rules derive from the pydantic models, the one definition: each field's type
# and constraints (ranges, lengths, patterns, literals) become msgspec's, and what msgspec cannot say
# (finite numbers, a field's own validator) becomes one generated check per model. This path accepts
# a subset of what :func:`decode` accepts (the tests hold it so on the hostile payloads and the
# fuzzer's), and whatever it refuses is decoded by :func:`decode`, which gives the error, or the
# message if the fast path was only stricter. A constraint it cannot carry fails at import.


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


def _flat(constraints: Iterable[Any]) -> list[Any]:
    """A field's constraints, those of a nested ``Field(...)`` among them."""
    return [f for c in constraints for f in (_flat(c.metadata) if isinstance(c, FieldInfo) else (c,))]


def _meta(constraints: Iterable[Any]) -> dict[str, Any]:
    """msgspec's ``Meta`` arguments for a field's pydantic constraints (patterns and validators are
    :func:`_check`'s: msgspec's search of a pattern cost more than the rest of the decoding)."""
    meta: dict[str, Any] = {}
    for c in _flat(constraints):
        if isinstance(c, (annotated_types.Ge, annotated_types.Gt, annotated_types.Le, annotated_types.Lt,
                            annotated_types.MinLen, annotated_types.MaxLen)):
            meta |= {f.name: getattr(c, f.name) for f in dataclasses.fields(c)}
        elif not (isinstance(c, (AfterValidator, WithJsonSchema)) or getattr(c, "pattern", None) is not None):
            raise TypeError(f"the fast decoder cannot carry the constraint {c!r}")
    return meta


def _carried(annotation: Any, constraints: Iterable[Any] = ()) -> Any:
    """The type msgspec decodes a field of a message's model as, with its constraints; a nested model
    as its record."""
    origin, args = get_origin(annotation), get_args(annotation)
    if origin is Annotated:
        return _carried(args[0], [*constraints, *args[1:]])
    if origin is list:
        carried = list[_carried(args[0])]
    elif origin is dict:
        carried = dict[_carried(args[0]), _carried(args[1])]
    elif origin in (Union, UnionType):
        carried = Union[tuple(_carried(a) for a in args)]
    elif isinstance(annotation, type) and issubclass(annotation, BaseModel):
        carried = _RECORDS[annotation]
    else:
        carried = annotation
    meta = _meta(constraints)
    return Annotated[carried, msgspec.Meta(**meta)] if meta else carried


def _check(annotation: Any, constraints: Iterable[Any], var: str, finite: bool, names: dict[str, Any]) -> str | None:
    """A Python expression true when ``var``, decoded as :func:`_carried` says, also holds what msgspec
    does not check: its numbers finite (``finite``: the model allows no others) and its validators
    (None: nothing more). ``names`` gathers what the expression refers to."""
    origin, args = get_origin(annotation), get_args(annotation)
    checks = []
    for c in _flat(constraints):
        if isinstance(c, AfterValidator):
            names[f"_v{len(names)}"] = c.func
            checks.append(f"_valid(_v{len(names) - 1}, {var})")
        elif getattr(c, "pattern", None) is not None:
            names[f"_p{len(names)}"] = _matcher(c.pattern)
            checks.append(f"_p{len(names) - 1}({var})")
    if origin is Annotated:
        inner = _check(args[0], args[1:], var, finite, names)
    elif origin is list:
        item = _check(args[0], (), "x", finite, names)
        call = re.fullmatch(r"(\w+)\(x\)", item or "")
        inner = (None if item is None else f"all(map({call[1]}, {var}))" if call
                 else f"all({item} for x in {var})")
    elif origin is dict:
        key = _check(args[0], (), "x", finite, names)
        if key is not None:
            names[f"_k{len(names)}"] = eval(f"lambda x: {key}", names)  # noqa: S307 -- built from the model
            checks.append(f"_keys(_k{len(names) - 1}, {var})")
        inner = f"_finite({var})" if finite and args[1] is not str else None
    elif origin in (Union, UnionType):
        present = [a for a in args if a is not type(None)]
        if len(present) != 1:
            raise TypeError(f"the fast decoder cannot check the union {annotation!r}")
        item = _check(present[0], (), var, finite, names)
        inner = None if item is None else f"({var} is None or {item})"
    elif isinstance(annotation, type) and issubclass(annotation, BaseModel):
        names[f"_r{len(names)}"] = _RULES[annotation]
        inner = f"_r{len(names) - 1}({var})"
    else:
        inner = f"isfinite({var})" if finite and annotation is float else None
    checks.append(inner)
    present = [c for c in checks if c is not None]
    return " and ".join(present) if present else None


@functools.cache
def _matcher(pattern: str) -> Callable[[str], bool]:
    """Whether a string matches ``pattern`` as pydantic matches it (``$``: the end of the text, not
    before a newline); the strings already matched kept, as the same few ids come every period."""
    compiled, good = re.compile(re.sub(r"(?<!\\)\$$", r"\\Z", pattern)), set()

    def matches(s: str) -> bool:
        if s in good:
            return True
        if compiled.search(s) is None:
            return False
        if len(good) >= 4096:
            good.clear()
        good.add(s)
        return True
    return matches


def _rule_of(model: type[BaseModel]) -> Callable[[Any], bool]:
    """The check of one record of ``model`` beyond msgspec's, generated once from its fields (a field
    at its default, which holds the rules, is not checked again)."""
    finite = model.model_config.get("allow_inf_nan") is False
    names: dict[str, Any] = {"isfinite": math.isfinite, "_finite": _finite, "_keys": _keys, "_valid": _valid}
    checks = []
    for name, info in model.model_fields.items():
        check = _check(info.annotation, info.metadata, f"o.{name}", finite, names)
        if check is not None and not info.is_required():
            default = info.get_default(call_default_factory=True)
            if not eval(f"lambda o: {check}", names)(SimpleNamespace(**{name: default})):
                raise TypeError(f"{model.__name__}.{name}: its default breaks its own rules")
            names[f"_d{len(names)}"] = default
            check = f"(o.{name} == _d{len(names) - 1} or {check})"
        checks.append(check)
    body = " and ".join(c for c in checks if c is not None) or "True"
    rule = eval(f"lambda o: {body}", names)  # noqa: S307 -- an expression built above from the model's fields
    rule.__doc__ = f"Whether a record of {model.__name__} holds its rules: {body}"
    return rule


def _keys(holds: Callable[[str], bool], m: Any) -> bool:
    """Whether every key of map ``m`` holds; a struct's keys are its fields, which its type names."""
    return not isinstance(m, dict) or all(map(holds, m))


def _valid(validator: Callable[[Any], Any], value: Any) -> bool:
    try:
        validator(value)
    except ValueError:
        return False
    return True


def record_of(model: type[BaseModel], name: str, gc: bool = False) -> type[msgspec.Struct]:
    """The frozen struct :func:`decode_obs` gives for ``model``: its fields, in its order, of the types
    they carry with their constraints, with its defaults (``v`` without one: a payload must say its
    version); its other rules, :data:`_RULES`."""
    fields: list[tuple] = []
    for field_name, info in model.model_fields.items():
        carried = _carried(info.annotation, info.metadata)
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
    _RULES[model] = _rule_of(model)
    return record


_RECORDS: dict[type[BaseModel], type[msgspec.Struct]] = {}
_RULES: dict[type[BaseModel], Callable[[Any], bool]] = {}
NeighbourRecord = record_of(Neighbour, "NeighbourRecord")
InboxRecord = record_of(InboxEntry, "InboxRecord")
ObsRecord = record_of(Obs, "ObsRecord", gc=True)
ObsRecord.msg_name = "obs"  # as the message's
# a scenario with sensors decodes their readings into their structs (obs_decoder), this one into maps
_OBS_DECODER = msgspec.msgpack.Decoder(ObsRecord)
_obs_rules_hold = _RULES[Obs]


def decode_obs(payload: bytes) -> ObsRecord:
    """An observation, strictly decoded as :func:`decode` would (:class:`ProtocolError` otherwise),
    without pydantic objects: the agent's hot path."""
    return _decoded(payload, _OBS_DECODER, ObsRecord)


def _decoded(payload: bytes, decoder: msgspec.msgpack.Decoder, record: type[ObsRecord]) -> ObsRecord:
    try:
        obs = decoder.decode(payload)
        if _obs_rules_hold(obs):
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

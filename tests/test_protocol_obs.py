"""The agent's decoder of observations (fleet.protocol.decode_obs) against the pydantic one.

``decode_obs`` must accept exactly what ``decode(payload, Obs)`` accepts, give the same values with
the same attributes, and refuse the rest with the same error: on the hostile payloads of
tests/test_protocol.py and on payloads Hypothesis derives from valid observations (a field replaced
by anything msgpack can hold, dropped, added, or the bytes cut and flipped).
"""

from __future__ import annotations

import math
from typing import Annotated, ClassVar

import msgpack
import msgspec
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from pydantic import AfterValidator, Field, ValidationError

from fleet.protocol import Message, Obs, ObsRecord, ProtocolError, decode, decode_obs, encode
from fleet.protocol.observation import _RULES, record_of
from tests.payloads import REJECTIONS, SAMPLES, anything


def _verdict(fn, payload: bytes) -> tuple[str, object]:
    try:
        msg = fn(payload)
    except ProtocolError as exc:
        return "refused", str(exc)
    return "accepted", msg


def _same(payload: bytes) -> None:
    """decode_obs and decode agree on ``payload``: the same error, or the same observation."""
    fast, slow = _verdict(decode_obs, payload), _verdict(lambda p: decode(p, Obs), payload)
    assert fast[0] == slow[0], (payload, fast, slow)
    if fast[0] == "refused":
        assert fast[1] == slow[1]
        return
    record, model = fast[1], slow[1]
    assert isinstance(record, ObsRecord)
    lists = {"neighbours": None, "inbox": None, "sensors": None}  # compared apart (the dump leaves out no readings)
    assert msgspec.structs.asdict(record) | lists == model.model_dump() | lists and record.sensors == model.sensors
    assert [msgspec.structs.asdict(n) for n in record.neighbours] == [n.model_dump() for n in model.neighbours]
    assert [msgspec.structs.asdict(e) for e in record.inbox] == [dict(e) for e in model.inbox]  # announce: {} if none


def test_a_sample_observation_decodes_to_the_same_attributes():
    obs = SAMPLES["obs"]
    back = decode_obs(encode(obs))
    assert (back.tick, back.t, back.nav, back.latched_to, back.msg_name) == (obs.tick, obs.t, obs.nav, obs.latched_to,
                                                                            "obs")
    assert [(n.id, n.dx, n.dy, n.dpsi) for n in back.neighbours] == [(n.id, n.dx, n.dy, n.dpsi) for n in obs.neighbours]
    assert [(e.id, e.tick, e.phase, e.attempt, e.docked_to) for e in back.inbox] == \
        [(e.id, e.tick, e.phase, e.attempt, e.docked_to) for e in obs.inbox]
    assert isinstance(back.nav, list) and isinstance(back.neighbours, list)  # as the pydantic Obs has them
    with pytest.raises(AttributeError):
        back.tick = 8  # type: ignore[misc]


@pytest.mark.parametrize("payload", [r[1] for r in REJECTIONS], ids=[r[0] for r in REJECTIONS])
def test_every_hostile_payload_gets_the_same_answer(payload):
    _same(payload)


def _raw_obs() -> dict:
    return msgpack.unpackb(encode(SAMPLES["obs"]), raw=False)


EDGES = [  # what the two decoders could tell apart
    {"v": True}, {"v": 1.0}, {"tick": 2**64 - 1}, {"tick": 2**63}, {"t": 1}, {"t": -0.0}, {"nav": [1, 2, 3, 4, 5, 6]},
    {"latched_to": "A\n"}, {"latched_to": "x" * 32}, {"latched_to": "x" * 33}, {"latched_to": "é"},
    {"latched_to": b"A"}, {"nav": (1.0,) * 6}, {"neighbours": []}, {"inbox": None},
    *({"inbox": [{"id": "B", "tick": 6, "phase": "docking", "attempt": 2, "docked_to": None, "announce": a}]}
      for a in ({}, {"k": 2**63 - 1}, {"k": 2**63}, {"k": -2**63}, {"k": [2**63]}, {"k": [True]}, {"k": True},
                {"k": "é" * 64}, {"k": "é" * 65}, {"k\n": 1}, {"k" * 33: 1}, {"k" * 32: 1}, {"_k": 1}, {1: 1},
                {"k": -0.0}, {"k": [1, 2.5]}, {"k": b"x"}, None, [])),
    {"sensors": {"scan": {"ranges": [1.0, 2.0]}}}, {"sensors": {"scan\n": {}}}, {"sensors": {"a b": {}}},
    {"sensors": {"x" * 33: {}}}, {"sensors": {"scan": 1.0}},
    {"sensors": {}},
]


@pytest.mark.parametrize("change", EDGES, ids=[repr(c)[:40] for c in EDGES])
def test_edge_cases_get_the_same_answer(change):
    _same(msgpack.packb({**_raw_obs(), **change}, use_bin_type=True))


PATHS = ["v", "tick", "t", "nav", "nav.0", "neighbours", "neighbours.0", "neighbours.0.id", "neighbours.1.dx",
         "neighbours.0.dpsi", "inbox", "inbox.0", "inbox.0.id", "inbox.1.tick", "inbox.0.phase", "inbox.1.attempt",
         "inbox.1.docked_to", "inbox.1.announce", "inbox.1.announce.estimate",
         "inbox.1.announce.estimate.0", "inbox.1.announce.mode", "latched_to"]


def _mutated(path: str, how: str, value: object) -> bytes:
    data = _raw_obs()
    *parents, leaf = path.split(".")
    node = data
    for p in parents:
        node = node[int(p)] if isinstance(node, list) else node[p]
    key = int(leaf) if isinstance(node, list) else leaf
    if how == "replace":
        node[key] = value
    elif how == "drop":
        del node[key]
    elif isinstance(node, dict):
        node[str(value)[:8]] = value
    else:
        node.append(value)
    return msgpack.packb(data, use_bin_type=True)


@pytest.mark.slow  # 1500 mutations
@settings(max_examples=1500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(PATHS), st.sampled_from(["replace", "drop", "add"]),
       st.one_of(anything, st.floats(), st.integers(-2**63, 2**64 - 1), st.text(max_size=40)))
def test_mutated_observations_get_the_same_answer(path, how, value):
    _same(_mutated(path, how, value))


@settings(max_examples=500, deadline=None)
@given(st.integers(0, 200), st.integers(0, 255), st.integers(1, 200))
def test_flipped_and_cut_observations_get_the_same_answer(at, byte, cut):
    payload = bytearray(encode(SAMPLES["obs"]))
    payload[at % len(payload)] = byte
    _same(bytes(payload))
    _same(bytes(payload[:cut]))


def test_finite_rules_hold_on_every_float():
    for path in ("t", "nav.5", "neighbours.1.dy", "neighbours.0.dx"):
        for bad in (math.nan, math.inf, -math.inf):
            with pytest.raises(ProtocolError, match="finite"):
                decode_obs(_mutated(path, "replace", bad))
    # a reading is a map to the wire's model, which takes any value; its numbers are finite all the same
    unbounded = msgpack.packb({**_raw_obs(), "sensors": {"scan": {"ranges": [1.0, math.inf]}}}, use_bin_type=True)
    assert decode(unbounded, Obs).sensors["scan"]["ranges"][1] == math.inf
    with pytest.raises(ProtocolError, match="not finite"):
        decode_obs(unbounded)


def _even(n: int) -> int:
    if n % 2:
        raise ValueError("odd")
    return n


class _Made(Message):
    """A message of rules the observation does not use, to show the fast decoder derives each."""

    msg_name: ClassVar[str] = "made"
    small: Annotated[int, Field(gt=-1, le=5)]
    name: Annotated[str, Field(pattern=r"^ab+$", max_length=4)]
    gains: Annotated[list[float], Field(min_length=1)]
    even: Annotated[int, AfterValidator(_even)] = 0
    tags: list[Annotated[str, Field(pattern=r"^t\d$")]] = []


@pytest.mark.parametrize("change", [
    {}, {"small": 5}, {"small": 6}, {"small": -1}, {"name": "abbb"}, {"name": "abbbb"}, {"name": "ab\n"},
    {"name": "ba"}, {"gains": []}, {"gains": [math.nan]}, {"gains": [1, 2.0]}, {"even": 3}, {"even": 4},
    {"tags": ["t1", "t2"]}, {"tags": ["t1", "tt"]}, {"tags": ["t1\n"]}])
def test_the_fast_rules_derive_from_any_model(change):
    """A record and its rules made from a model decide as the model does: its ranges, lengths,
    patterns, finite numbers, validators and defaults."""
    record = record_of(_Made, "MadeRecord")
    payload = msgpack.packb({"v": 1, "small": 0, "name": "ab", "gains": [1.0]} | change, use_bin_type=True)
    try:
        _Made.model_validate(msgpack.unpackb(payload))
        expected = True
    except ValidationError:
        expected = False
    try:
        fast = _RULES[_Made](msgspec.msgpack.decode(payload, type=record))
    except msgspec.ValidationError:
        fast = False
    assert fast == expected, change


def test_a_rule_the_fast_decoder_cannot_carry_fails_at_its_making():
    class Odd(Message):
        msg_name: ClassVar[str] = "odd"
        step: Annotated[float, Field(multiple_of=0.5)]

    with pytest.raises(TypeError, match="cannot carry the constraint"):
        record_of(Odd, "OddRecord")

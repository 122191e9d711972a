"""Unit tests of the wire contract (fleet.protocol): round trips, strict decoding, the key space."""

from __future__ import annotations

from pathlib import Path

import msgpack
import pytest

import fleet.protocol as P
import fleet.protocol.keys as key_space

from fleet.protocol import (
    MESSAGE_TYPES,
    Clock,
    InboxEntry,
    KeyInfo,
    Keys,
    Obs,
    ProcessInfo,
    ProtocolError,
    decode,
    encode,
    parse_alive_key,
    run_of,
    parse_key,
)
from tests.payloads import AGENT_INFO, REJECTIONS, SAMPLES, packed, raw
from tools.key_table import key_table



@pytest.mark.parametrize("name", sorted(SAMPLES))
def test_round_trip_gives_the_whole_message_back(name):
    msg = SAMPLES[name]
    back = decode(encode(msg), type(msg))
    assert type(back) is type(msg)
    assert back == msg
    assert back.model_dump() == msg.model_dump()


def test_every_message_type_has_a_sample():
    assert set(SAMPLES) == set(MESSAGE_TYPES)
    for name, cls in MESSAGE_TYPES.items():
        assert cls.msg_name == name


def test_encoded_payload_is_a_msgpack_map_with_the_schema_version():
    data = msgpack.unpackb(encode(SAMPLES["clock"]), raw=False)
    assert data == {"v": 1, "tick": 12, "t": 2.4, "mode": "lockstep"}


def test_an_agents_process_info_round_trips():
    assert decode(encode(AGENT_INFO), ProcessInfo) == AGENT_INFO


def test_round_trip_keeps_nested_neighbours_and_inbox():
    back = decode(encode(SAMPLES["obs"]), Obs)
    assert [n.id for n in back.neighbours] == ["B", "C_2"]
    assert back.inbox[1] == InboxEntry(id="C_2", tick=5, phase="docked", attempt=1, docked_to="D", announce={
        "estimate": [1.5, -2.0], "mode": "hold", "k": 3, "ok": True, "gain": 0.5, "x": None})
    assert back.inbox[0].announce == {} and "announce" not in msgpack.unpackb(encode(back.inbox[0]))  # none: left out


# --- strict decoding ------------------------------------------------------------------------------



@pytest.mark.parametrize("payload, msg_type, match", [r[1:] for r in REJECTIONS], ids=[r[0] for r in REJECTIONS])
def test_decode_rejects_with_a_message_naming_the_field(payload, msg_type, match):
    with pytest.raises(ProtocolError, match=match) as info:
        decode(payload, msg_type)
    assert "\n" not in str(info.value)


def test_protocol_error_is_a_value_error():
    with pytest.raises(ValueError):
        decode(b"\xc1", Clock)


@pytest.mark.parametrize("v", [True, 1.0], ids=["bool", "float"])
def test_decode_rejects_a_schema_version_of_the_wrong_type(v):
    with pytest.raises(ProtocolError, match="schema version"):
        decode(packed({**raw("clock"), "v": v}), Clock)


def test_messages_are_immutable():
    with pytest.raises(Exception, match="frozen"):
        SAMPLES["clock"].tick = 13  # type: ignore[misc]


# --- key space --------------------------------------------------------------------------------------

K = Keys("run-1")


@pytest.mark.parametrize(
    "key, expected",
    [
        (K.clock, "fleet/run-1/clock"),
        (K.events, "fleet/run-1/events"),
        (K.obs("A"), "fleet/run-1/usv/A/obs"),
        (K.cmd("A"), "fleet/run-1/usv/A/cmd"),
        (K.status("B"), "fleet/run-1/usv/B/status"),
        (K.truth("C"), "fleet/run-1/usv/C/truth"),
        (K.all, "fleet/run-1/**"),
        (K.alive_world, "fleet/run-1/alive/world"),
        (K.alive_usv("D"), "fleet/run-1/alive/usv/D"),
        (K.alive_all, "fleet/run-1/alive/**"),
        (K.ps_world, "fleet/run-1/ps/world"),
        (K.ps_usv("A"), "fleet/run-1/ps/usv/A"),
        (K.ps_all, "fleet/run-1/ps/**"),
        (K.scenario, "fleet/run-1/scenario"),
        (Keys.every_run().ps_all, "fleet/*/ps/**"),
        (Keys.every_run().scenario, "fleet/*/scenario"),
    ],
)
def test_keys_table(key, expected):
    assert key == expected


@pytest.mark.parametrize(
    "key, expected",
    [
        (K.clock, KeyInfo("run-1", P.CLOCK, None)),
        (K.events, KeyInfo("run-1", P.EVENTS, None)),
        (K.vessel_events("A"), KeyInfo("run-1", P.VESSEL_EVENTS, "A")),
        (K.obs("A"), KeyInfo("run-1", P.OBS, "A")),
        (K.cmd("A"), KeyInfo("run-1", P.CMD, "A")),
        (K.status("B"), KeyInfo("run-1", P.STATUS, "B")),
        (K.truth("C"), KeyInfo("run-1", P.TRUTH, "C")),
        (Keys("other").truth("X_1"), KeyInfo("other", P.TRUTH, "X_1")),
        (K.ps_world, KeyInfo("run-1", P.PS_WORLD, None)),
        (K.ps_usv("B"), KeyInfo("run-1", P.PS_USV, "B")),
        (K.scenario, KeyInfo("run-1", P.SCENARIO, None)),
        # outside the key space
        ("fleet/run-1", None),
        ("fleet", None),
        ("", None),
        ("flee/run-1/clock", None),
        ("other/run-1/clock", None),
        ("fleet/run-1/clock/extra", None),
        ("fleet/run-1/event", None),
        ("fleet/run-1/usv/A", None),
        ("fleet/run-1/usv/A/pose", None),
        ("fleet/run-1/usv/A/obs/extra", None),
        ("fleet/run-1/vessel/A/obs", None),
        ("fleet/run-1/ps", None),
        ("fleet/run-1/ps/usv", None),
        ("fleet/run-1/ps/agent/A", None),
        ("fleet/run-1/ps/usv/A/extra", None),
        ("fleet/run-1/scenario/toml", None),
        (K.alive_world, None),  # liveliness keys are not data keys
        (K.alive_usv("A"), None),
    ],
)
def test_parse_key_table(key, expected):
    assert parse_key(key) == expected


def test_a_key_classified_again_is_classified_the_same_and_made_up_keys_do_not_grow_the_memory():
    flood = [f"fleet/run-1/usv/V{i}/cmd" for i in range(P.PARSED_KEYS_MAX + 50)]
    for key in flood:
        assert parse_key(key) == KeyInfo("run-1", P.CMD, key.split("/")[3])
        assert len(key_space._PARSED) <= P.PARSED_KEYS_MAX
    assert parse_key(flood[-1]) == parse_key(flood[-1]) == KeyInfo("run-1", P.CMD, f"V{P.PARSED_KEYS_MAX + 49}")
    assert parse_key("fleet/run-1/usv/A/cmd/extra") is None and parse_key("fleet/run-1/usv/A/cmd/extra") is None
    long_key = f"fleet/{'r' * P.PARSED_KEY_CHARS_MAX}/clock"
    assert parse_key(long_key) == KeyInfo("r" * P.PARSED_KEY_CHARS_MAX, P.CLOCK, None)
    assert long_key not in key_space._PARSED


@pytest.mark.parametrize(
    "key, expected",
    [
        (K.alive_world, KeyInfo("run-1", P.ALIVE_WORLD, None)),
        (K.alive_usv("A"), KeyInfo("run-1", P.ALIVE_USV, "A")),
        (Keys("r2").alive_usv("B_7"), KeyInfo("r2", P.ALIVE_USV, "B_7")),
        ("fleet/run-1/alive", None),
        ("fleet/run-1/alive/usv", None),
        ("fleet/run-1/alive/world/extra", None),
        (K.alive_usv("A", "3f1a9c"), KeyInfo("run-1", P.ALIVE_USV, "A", "3f1a9c")),  # it names its session
        ("fleet/run-1/alive/usv/A/3f1a9c/extra", None),
        ("fleet/run-1/alive/agent/A", None),
        ("other/run-1/alive/world", None),
        (K.clock, None),
        (K.obs("A"), None),
    ],
)
def test_parse_alive_key_table(key, expected):
    assert parse_alive_key(key) == expected


def test_the_design_holds_the_key_table_as_the_protocol_declares_it():
    design = (Path(__file__).resolve().parents[1] / "docs" / "design.md").read_text()
    assert key_table() in design


@pytest.mark.parametrize("channel", P.KEY_TABLE, ids=lambda c: c.path)
def test_every_row_of_the_key_table_is_what_its_key_parses_to(channel):
    key = Keys("r").of(channel, "A" if channel.per_vessel else None)
    parsed = parse_alive_key(key) if channel.what == "token" else parse_key(key)
    assert parsed == KeyInfo("r", channel, "A" if channel.per_vessel else None)


@pytest.mark.parametrize("channel, vessel", [(P.CLOCK, "A"), (P.OBS, None)])
def test_a_key_is_made_with_a_vessel_id_exactly_where_its_row_has_one(channel, vessel):
    with pytest.raises(ValueError, match="vessel id"):
        Keys("r").of(channel, vessel)


@pytest.mark.parametrize("key_expr, run", [
    ("fleet/r-1/usv/A/status", "r-1"), ("fleet/r-1/**", "r-1"), ("fleet/*/clock", None), ("fleet/r$*/clock", None),
    ("fleet", None), ("other/r-1/clock", None)])
def test_the_run_a_key_expression_names(key_expr, run):
    assert run_of(key_expr) == run

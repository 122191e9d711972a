"""Unit tests of the wire contract (fleet.protocol): round trips, strict decoding, the key space."""

from __future__ import annotations

from pathlib import Path

import msgpack
import pytest

import fleet.protocol as P

from fleet.protocol import (
    MESSAGE_TYPES,
    Clock,
    Cmd,
    Event,
    InboxEntry,
    KeyInfo,
    Keys,
    Message,
    Neighbour,
    Obs,
    ProcessInfo,
    ProtocolError,
    ScenarioInfo,
    Status,
    Truth,
    decode,
    encode,
    parse_alive_key,
    run_of,
    parse_key,
)
from tools.key_table import key_table

# one valid instance of every message type, with every optional part filled in
SAMPLES: dict[str, Message] = {
    "clock": Clock(tick=12, t=2.4, mode="lockstep"),
    "obs": Obs(
        tick=7, t=1.4, nav=[1.0, 2.0, -0.5, 0.3, -0.01, 0.02],
        neighbours=[Neighbour(id="B", dx=1.5, dy=-0.25, dpsi=0.1), Neighbour(id="C_2", dx=-3.0, dy=4.0, dpsi=-3.1)],
        inbox=[InboxEntry(id="B", tick=6, phase="docking", attempt=2, docked_to=None),
               InboxEntry(id="C_2", tick=5, phase="docked", attempt=1, docked_to="D")],
        latched_to="dock",
    ),
    "cmd": Cmd(tick=3, thrust=[6.0, -6.0, 0.5, -0.25], phase="returning", attempt=1, docked_to=None),
    "status": Status(tick=4, phase="docking", attempt=3, solve_ms=12.5, solver_ok=False, cost=-0.5,
                     ref=[0.1, 0.9, 0.0], pred=[[0.1, 0.9], [0.2, 0.85], [0.3, 0.8]], formation_error=0.0),
    "truth": Truth(tick=9, t=1.8, state=[0.0, 1.0, 0.2, 0.5, 0.0, -0.1], thrust=[1.0, 2.0, 3.0, 4.0],
                   tau_d=[0.0, -4.1, -0.0375], latched_to="D"),
    "event": Event(tick=20, t=4.0, kind="latched", vessel="A",
                   detail={"to": "dock", "attempt": 2, "position_error": 0.01, "ok": True,
                           "value": [0.0, 0.1, 0.0], "ids": ["A", "B"], "none": None}),
    "process_info": ProcessInfo(
        process="world", run="run-1.a", pid=4242, host="world-host", zid="3f1a9c2b0d", state="running",
        uptime_s=12.5, tick=30, t=6.0, bad_messages=1, scenario="paper-mission", mode="lockstep", t_max=600.0,
        vessels=4, alive=3, lost=["D"], waiting_for=["B", "C"], late_cmds=2, log="runs/run-1.a.mcap",
        phase=None, attempt=None, solve_ms=None, solver_ok=None),
    "scenario_info": ScenarioInfo(run="run-1.a", name="paper-mission", toml='name = "paper-mission"\n'),
}
AGENT_INFO = ProcessInfo(
    process="usv/B_2", run="r", pid=7, host="", zid="0", state="waiting", uptime_s=0.0, tick=0, t=0.0,
    bad_messages=0, scenario=None, mode=None, t_max=None, vessels=None, alive=None, lost=None, waiting_for=None,
    late_cmds=None, log=None, phase="docking", attempt=1, solve_ms=3.5, solver_ok=True)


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
    assert back.inbox[1] == InboxEntry(id="C_2", tick=5, phase="docked", attempt=1, docked_to="D")


# --- strict decoding ------------------------------------------------------------------------------

def raw(name: str) -> dict:
    return msgpack.unpackb(encode(SAMPLES[name]), raw=False)


def without(d: dict, key: str) -> dict:
    return {k: v for k, v in d.items() if k != key}


def packed(d) -> bytes:
    return msgpack.packb(d, use_bin_type=True)


def obs_with_first_neighbour(**changes) -> dict:
    d = raw("obs")
    d["neighbours"][0].update(changes)
    return d


def obs_with_first_inbox(**changes) -> dict:
    d = raw("obs")
    d["inbox"][0].update(changes)
    return d


REJECTIONS = [
    # (id, payload, message type, regex the error must match)
    ("not-msgpack", b"\xc1", Clock, r"^not msgpack"),
    ("empty", b"", Clock, r"^not msgpack"),
    ("trailing-bytes", packed(raw("clock")) + b"\x00", Clock, r"^not msgpack"),
    ("list-not-map", packed([1, 12, 2.4, "lockstep"]), Clock, r"expected a map, got list"),
    ("string-not-map", packed("clock"), Clock, r"expected a map, got str"),
    ("missing-v", packed(without(raw("clock"), "v")), Clock, r"schema version None, expected 1"),
    ("wrong-v", packed({**raw("clock"), "v": 2}), Clock, r"schema version 2, expected 1"),
    ("missing-field", packed(without(raw("clock"), "tick")), Clock, r"^clock\.tick: Field required"),
    ("missing-nested-list", packed(without(raw("obs"), "inbox")), Obs, r"^obs\.inbox: Field required"),
    ("extra-field", packed({**raw("clock"), "speed": 1.0}), Clock, r"^clock\.speed: Extra inputs"),
    ("extra-nested-field", packed(obs_with_first_neighbour(dz=0.0)), Obs, r"^obs\.neighbours\.0\.dz: Extra"),
    ("string-for-float", packed({**raw("clock"), "t": "2.4"}), Clock, r"^clock\.t: Input should be a valid number"),
    ("float-for-int-tick", packed({**raw("clock"), "tick": 12.0}), Clock, r"^clock\.tick: .*valid integer"),
    ("bool-for-int-tick", packed({**raw("cmd"), "tick": True}), Cmd, r"^cmd\.tick: .*valid integer"),
    ("string-for-bool", packed({**raw("status"), "solver_ok": "yes"}), Status, r"^status\.solver_ok: .*boolean"),
    ("nan", packed({**raw("clock"), "t": float("nan")}), Clock, r"^clock\.t: .*finite"),
    ("inf", packed({**raw("truth"), "state": [0.0, 0.0, float("inf"), 0.0, 0.0, 0.0]}), Truth,
     r"^truth\.state\.2: .*finite"),
    ("nan-nested", packed(obs_with_first_neighbour(dx=float("nan"))), Obs, r"^obs\.neighbours\.0\.dx: .*finite"),
    ("negative-tick", packed({**raw("clock"), "tick": -1}), Clock, r"^clock\.tick: .*greater than or equal to 0"),
    ("negative-time", packed({**raw("truth"), "t": -0.2}), Truth, r"^truth\.t: .*greater than or equal to 0"),
    ("negative-attempt", packed({**raw("cmd"), "attempt": -1}), Cmd, r"^cmd\.attempt: .*greater than or equal"),
    ("unknown-phase", packed({**raw("cmd"), "phase": "sleeping"}), Cmd, r"^cmd\.phase: Input should be 'forming'"),
    ("unknown-phase-in-inbox", packed(obs_with_first_inbox(phase="parked")), Obs, r"^obs\.inbox\.0\.phase: "),
    ("unknown-event-kind", packed({**raw("event"), "kind": "exploded"}), Event, r"^event\.kind: Input should be"),
    ("unknown-mode", packed({**raw("clock"), "mode": "fast"}), Clock, r"^clock\.mode: "),
    ("short-thrust", packed({**raw("cmd"), "thrust": [1.0, 2.0, 3.0]}), Cmd, r"^cmd\.thrust: .*at least 4 items"),
    ("long-state", packed({**raw("truth"), "state": [0.0] * 7}), Truth, r"^truth\.state: .*at most 6 items"),
    ("short-nav", packed({**raw("obs"), "nav": [0.0] * 3}), Obs, r"^obs\.nav: .*at least 6 items"),
    ("long-pred-point", packed({**raw("status"), "pred": [[0.0, 1.0, 2.0]]}), Status, r"^status\.pred\.0: .*at most 2"),
    ("bad-vessel-id", packed({**raw("truth"), "latched_to": "a b"}), Truth, r"^truth\.latched_to: .*pattern"),
    ("empty-vessel-id", packed({**raw("event"), "vessel": ""}), Event, r"^event\.vessel: .*at least 1 character"),
    ("nested-detail", packed({**raw("event"), "detail": {"x": {"y": 1}}}), Event, r"^event\.detail\.x"),
    ("other-message-type", encode(SAMPLES["status"]), Cmd, r"^cmd\.thrust: Field required"),
    ("ps-unknown-process", packed({**raw("process_info"), "process": "launcher"}), ProcessInfo,
     r"^process_info\.process: .*pattern"),
    ("ps-wide-process", packed({**raw("process_info"), "process": "usv/*"}), ProcessInfo,
     r"^process_info\.process: .*pattern"),
    ("ps-run-with-slash", packed({**raw("process_info"), "run": "a/b"}), ProcessInfo, r"^process_info\.run: "),
    ("ps-zid-not-hex", packed({**raw("process_info"), "zid": "zz"}), ProcessInfo, r"^process_info\.zid: "),
    ("ps-unknown-state", packed({**raw("process_info"), "state": "sleeping"}), ProcessInfo,
     r"^process_info\.state: "),
    ("ps-missing-optional", packed(without(raw("process_info"), "phase")), ProcessInfo,
     r"^process_info\.phase: Field required"),
    ("ps-world-without-scenario", packed({**raw("process_info"), "scenario": None}), ProcessInfo,
     r"the world's answer lacks scenario"),
    ("ps-world-with-a-phase", packed({**raw("process_info"), "phase": "docking"}), ProcessInfo,
     r"an answer of world cannot carry phase"),
    ("ps-agent-with-a-log", packed({**msgpack.unpackb(encode(AGENT_INFO)), "log": "x.mcap"}), ProcessInfo,
     r"an answer of usv/B_2 cannot carry log"),
    ("ps-negative-pid", packed({**raw("process_info"), "pid": -1}), ProcessInfo, r"^process_info\.pid: "),
    ("scenario-toml-not-text", packed({**raw("scenario_info"), "toml": b"x"}), ScenarioInfo,
     r"^scenario_info\.toml: "),
]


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


@pytest.mark.parametrize(
    "key, expected",
    [
        (K.alive_world, KeyInfo("run-1", P.ALIVE_WORLD, None)),
        (K.alive_usv("A"), KeyInfo("run-1", P.ALIVE_USV, "A")),
        (Keys("r2").alive_usv("B_7"), KeyInfo("r2", P.ALIVE_USV, "B_7")),
        ("fleet/run-1/alive", None),
        ("fleet/run-1/alive/usv", None),
        ("fleet/run-1/alive/world/extra", None),
        ("fleet/run-1/alive/usv/A/extra", None),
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

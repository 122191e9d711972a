"""Payloads the wire tests share: one valid message of every type, the hostile payloads the decoder
must refuse (with the field they name), and a Hypothesis strategy for anything msgpack can hold."""

from __future__ import annotations

import msgpack
from hypothesis import strategies as st

from fleet.protocol import (Clock, Cmd, Event, InboxEntry, Message, Neighbour, Obs, ProcessInfo, ScenarioInfo,
                            SeaState, Status, Truth, encode)

# one valid instance of every message type, with every optional part filled in
SAMPLES: dict[str, Message] = {
    "clock": Clock(tick=12, t=2.4, mode="lockstep"),
    "obs": Obs(
        tick=7, t=1.4, nav=[1.0, 2.0, -0.5, 0.3, -0.01, 0.02],
        neighbours=[Neighbour(id="B", dx=1.5, dy=-0.25, dpsi=0.1), Neighbour(id="C_2", dx=-3.0, dy=4.0, dpsi=-3.1)],
        inbox=[InboxEntry(id="B", tick=6, phase="docking", attempt=2, docked_to=None),
               InboxEntry(id="C_2", tick=5, phase="docked", attempt=1, docked_to="D",
                          announce={"estimate": [1.5, -2.0], "mode": "hold", "k": 3, "ok": True, "gain": 0.5, "x": None})],
        latched_to="dock",
    ),
    "cmd": Cmd(tick=3, thrust=[6.0, -6.0, 0.5, -0.25], phase="returning", attempt=1, docked_to=None,
               announce={"estimate": [1.5, -2.0], "mode": "hold"}),
    "status": Status(tick=4, phase="docking", attempt=3, solve_ms=12.5, solver_ok=False, cost=-0.5,
                     ref=[0.1, 0.9, 0.0], pred=[[0.1, 0.9], [0.2, 0.85], [0.3, 0.8]], formation_error=0.0),
    "truth": Truth(tick=9, t=1.8, state=[0.0, 1.0, 0.2, 0.5, 0.0, -0.1], thrust=[1.0, 2.0, 3.0, 4.0],
                   tau_d=[0.0, -4.1, -0.0375], latched_to="D"),
    "sea": SeaState(tick=9, t=1.8, vessels=["A", "B"], force={"waves": [[0.5, -0.25, 0.01], [0.0, 0.0, 0.0]],
                                                              "force-2": [[0.0, -4.1, -0.0375]] * 2},
                    values={"waves.elevation": [0.01, -0.02]}),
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
    ("sea-bad-component", packed({**raw("sea"), "force": {"a/b": [[0.0, 0.0, 0.0]]}}), SeaState, r"^sea\.force\.a/b\.\[key\]: "),
    ("sea-short-force", packed({**raw("sea"), "force": {"waves": [[0.0, 0.0]]}}), SeaState, r"^sea\.force\.waves\.0: "),
    ("sea-bad-quantity", packed({**raw("sea"), "values": {"elevation": [0.0]}}), SeaState, r"^sea\.values\.elevation\.\[key\]: "),
    ("announcement-too-long", packed({**raw("cmd"), "announce": {f"k{i}": i for i in range(9)}}), Cmd,
     r"^cmd\.announce: 9 entries, at most 8$"),
    ("announcement-key", packed({**raw("cmd"), "announce": {"Mode": 1}}), Cmd, r"^cmd\.announce: .*key 'Mode' is not snake"),
    ("announcement-nested", packed(obs_with_first_inbox(announce={"a": {"b": 1}})), Obs,
     r"^obs\.inbox\.0\.announce: a is not a bool, an int64, a finite number"),
    ("announcement-long-text", packed(obs_with_first_inbox(announce={"a": "x" * 65})), Obs, r"^obs\.inbox\.0\.announce: "),
    ("announcement-long-list", packed({**raw("cmd"), "announce": {"a": [0.0] * 17}}), Cmd, r"^cmd\.announce: "),
    ("announcement-nan", packed({**raw("cmd"), "announce": {"a": float("nan")}}), Cmd, r"^cmd\.announce: "),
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


# anything msgpack can hold, nested
leaves = st.one_of(st.none(), st.booleans(), st.integers(min_value=-2**63, max_value=2**64 - 1),
                   st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=20), st.binary(max_size=20))
anything = st.recursive(leaves, lambda inner: st.lists(inner, max_size=5) | st.dictionaries(
    st.text(max_size=8), inner, max_size=5), max_leaves=20)

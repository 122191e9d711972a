"""Unit tests of the in-memory bus and its key-expression matching (fleet.bus)."""

from __future__ import annotations

import pytest

from fleet.bus import MemoryBus, key_matches
from fleet.protocol import Keys


@pytest.mark.parametrize(
    "expr, key, matches",
    [
        # exact
        ("fleet/r/clock", "fleet/r/clock", True),
        ("fleet/r/clock", "fleet/r/events", False),
        ("fleet/r/clock", "fleet/r/clock/x", False),
        ("fleet/r/clock", "fleet/r", False),
        ("fleet/r/clock", "fleet/q/clock", False),
        # * is exactly one chunk
        ("fleet/r/usv/*/obs", "fleet/r/usv/A/obs", True),
        ("fleet/r/usv/*/obs", "fleet/r/usv/B_2/obs", True),
        ("fleet/r/usv/*/obs", "fleet/r/usv/A/cmd", False),
        ("fleet/r/usv/*/obs", "fleet/r/usv/obs", False),
        ("fleet/r/usv/*/obs", "fleet/r/usv/A/x/obs", False),
        ("fleet/*/clock", "fleet/run-7/clock", True),
        ("*", "fleet", True),
        ("*", "fleet/r", False),
        # ** is any number of chunks, none included
        ("fleet/r/**", "fleet/r/clock", True),
        ("fleet/r/**", "fleet/r/usv/A/obs", True),
        ("fleet/r/**", "fleet/r", True),
        ("fleet/r/**", "fleet/q/clock", False),
        ("fleet/**/obs", "fleet/r/usv/A/obs", True),
        ("fleet/**/obs", "fleet/obs", True),
        ("fleet/**/obs", "fleet/r/usv/A/cmd", False),
        ("**", "fleet/r/usv/A/obs", True),
        ("**/truth", "fleet/r/usv/A/truth", True),
        ("**/truth", "fleet/r/usv/A/truth/x", False),
        ("fleet/r/alive/**", "fleet/r/alive/usv/A", True),
        ("fleet/r/alive/**", "fleet/r/usv/A/obs", False),
        # mixed
        ("fleet/*/usv/**", "fleet/r/usv/A/obs", True),
        ("fleet/*/usv/**", "fleet/r/alive/usv/A", False),
    ],
)
def test_key_matches_table(expr, key, matches):
    assert key_matches(expr, key) is matches


def test_key_matches_the_protocols_expressions():
    k = Keys("r")
    assert key_matches(k.all, k.truth("A"))
    assert key_matches(k.alive_all, k.alive_usv("A"))
    assert key_matches(k.alive_all, k.alive_world)
    assert not key_matches(k.alive_all, k.clock)
    assert not key_matches(Keys("other").all, k.clock)


def test_memory_bus_delivers_synchronously_to_matching_subscribers_only():
    bus = MemoryBus()
    got: dict[str, list[tuple[str, bytes]]] = {"all": [], "obs_A": [], "any_obs": [], "clock": []}
    bus.subscribe("fleet/r/**", lambda k, p, _s: got["all"].append((k, p)))
    bus.subscribe("fleet/r/usv/A/obs", lambda k, p, _s: got["obs_A"].append((k, p)))
    bus.subscribe("fleet/r/usv/*/obs", lambda k, p, _s: got["any_obs"].append((k, p)))
    bus.subscribe("fleet/r/clock", lambda k, p, _s: got["clock"].append((k, p)))

    bus.put("fleet/r/usv/B/obs", b"1")
    # delivered before put returns
    assert got == {"all": [("fleet/r/usv/B/obs", b"1")], "obs_A": [], "any_obs": [("fleet/r/usv/B/obs", b"1")],
                   "clock": []}
    bus.put("fleet/r/usv/A/obs", b"2")
    bus.put("fleet/other/clock", b"3")
    bus.put("fleet/r/clock", b"4")
    assert got["all"] == [("fleet/r/usv/B/obs", b"1"), ("fleet/r/usv/A/obs", b"2"), ("fleet/r/clock", b"4")]
    assert got["obs_A"] == [("fleet/r/usv/A/obs", b"2")]
    assert got["any_obs"] == [("fleet/r/usv/B/obs", b"1"), ("fleet/r/usv/A/obs", b"2")]
    assert got["clock"] == [("fleet/r/clock", b"4")]


def test_memory_bus_put_without_subscribers_is_a_no_op():
    bus = MemoryBus()
    bus.put("fleet/r/clock", b"x")  # nothing to deliver to, nothing raised
    got = []
    bus.subscribe("fleet/r/clock", lambda k, p, _s: got.append(p))
    assert got == []  # no replay of earlier samples
    bus.put("fleet/r/clock", b"y")
    assert got == [b"y"]


def test_memory_bus_calls_two_subscribers_of_the_same_key_in_order():
    bus, calls = MemoryBus(), []
    bus.subscribe("k", lambda k, p, _s: calls.append(("first", p)))
    bus.subscribe("k", lambda k, p, _s: calls.append(("second", p)))
    bus.put("k", b"z")
    assert calls == [("first", b"z"), ("second", b"z")]


def test_memory_bus_allows_a_callback_to_publish():
    # the world and agents publish from inside callbacks (lockstep); that must not deadlock or recurse wrongly
    bus, seen = MemoryBus(), []
    bus.subscribe("fleet/r/usv/A/cmd", lambda k, p, _s: bus.put("fleet/r/usv/A/status", p + b"!"))
    bus.subscribe("fleet/r/usv/A/status", lambda k, p, _s: seen.append(p))
    bus.put("fleet/r/usv/A/cmd", b"go")
    assert seen == [b"go!"]


def test_memory_bus_subscriber_added_in_a_callback_gets_later_samples_only():
    bus, late = MemoryBus(), []
    bus.subscribe("k", lambda k, p, _s: bus.subscribe("k", lambda k2, p2, _s2: late.append(p2)) if p == b"1" else None)
    bus.put("k", b"1")
    assert late == []
    bus.put("k", b"2")
    assert late == [b"2"]


# --- queryables -----------------------------------------------------------------------------------


def test_memory_bus_query_collects_the_answers_of_every_matching_queryable_at_the_time_asked():
    bus = MemoryBus()
    world, agent = bus.session(), bus.session()
    state = {"tick": 1}
    world.serve("fleet/r/ps/world", lambda: b"world@%d" % state["tick"])
    agent.serve("fleet/r/ps/usv/A", lambda: b"A")
    agent.serve("fleet/other/ps/usv/A", lambda: b"other A")
    asker = bus.session()
    assert asker.query("fleet/r/ps/**") == [("fleet/r/ps/world", b"world@1"), ("fleet/r/ps/usv/A", b"A")]
    state["tick"] = 2  # every query calls the answer again: nothing is cached
    assert asker.query("fleet/*/ps/usv/*") == [("fleet/r/ps/usv/A", b"A"), ("fleet/other/ps/usv/A", b"other A")]
    assert world.query("fleet/r/ps/world") == [("fleet/r/ps/world", b"world@2")]  # its own queryable too
    assert asker.query("fleet/r/clock") == []


def test_memory_bus_leaves_out_an_answer_that_raises_and_rejects_a_bad_selector():
    bus = MemoryBus()
    bus.serve("k/a", lambda: 1 / 0)
    bus.serve("k/b", lambda: b"b")
    assert bus.query("k/*") == [("k/b", b"b")]
    with pytest.raises(ValueError, match="not a valid key expression"):
        bus.query("k//a")


def test_memory_bus_drops_the_answers_that_come_after_the_timeout(monkeypatch):
    clock = {"now": 100.0}
    monkeypatch.setattr("fleet.bus.time.monotonic", lambda: clock["now"])

    def slow() -> bytes:
        clock["now"] += 2.0  # this queryable takes 2 s to answer
        return b"slow"

    bus = MemoryBus()
    bus.serve("k/a", lambda: b"a")
    bus.serve("k/b", slow)
    assert bus.query("k/*", timeout_s=1.0) == [("k/a", b"a")]
    assert bus.query("k/*", timeout_s=3.0) == [("k/a", b"a"), ("k/b", b"slow")]


def test_memory_sessions_have_distinct_zenoh_like_ids():
    bus = MemoryBus()
    ids = {bus.zid, bus.session().zid, bus.session().zid}
    assert len(ids) == 3 and all(len(z) == 32 and int(z, 16) >= 0 for z in ids)


# --- the Zenoh bus's encodings (no session needed) -------------------------------------------------

K = Keys("r-1")


@pytest.mark.parametrize("key, encoding", [
    (K.clock, "application/msgpack;fleet.Clock"),
    (K.events, "application/msgpack;fleet.Event"),
    (K.vessel_events("A"), "application/msgpack;fleet.Event"),
    (K.obs("A"), "application/msgpack;fleet.Obs"),
    (K.cmd("A"), "application/msgpack;fleet.Cmd"),
    (K.status("B_2"), "application/msgpack;fleet.Status"),
    (K.truth("A"), "application/msgpack;fleet.Truth"),
    (K.ps_world, "application/msgpack;fleet.ProcessInfo"),
    (K.ps_usv("A"), "application/msgpack;fleet.ProcessInfo"),
    (K.scenario, "application/msgpack;fleet.ScenarioInfo"),
    ("fleet/r-1/debug/x", "application/msgpack"),  # outside the key space: no schema
    (K.alive_world, "application/msgpack"),
    ("elsewhere", "application/msgpack"),
])
def test_zenoh_encoding_of_a_key_is_msgpack_with_the_schema_of_its_message(key, encoding):
    from fleet.net.zenoh_bus import encoding_for
    from fleet.protocol import parse_key, schema_name

    assert str(encoding_for(key)) == encoding
    info = parse_key(key)
    if info is not None:  # the same names as the MCAP schemas
        assert str(encoding_for(key)).split(";")[1] == schema_name(info.msg_type)

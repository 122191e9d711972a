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
    bus.subscribe("fleet/r/**", lambda k, p: got["all"].append((k, p)))
    bus.subscribe("fleet/r/usv/A/obs", lambda k, p: got["obs_A"].append((k, p)))
    bus.subscribe("fleet/r/usv/*/obs", lambda k, p: got["any_obs"].append((k, p)))
    bus.subscribe("fleet/r/clock", lambda k, p: got["clock"].append((k, p)))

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
    bus.subscribe("fleet/r/clock", lambda k, p: got.append(p))
    assert got == []  # no replay of earlier samples
    bus.put("fleet/r/clock", b"y")
    assert got == [b"y"]


def test_memory_bus_calls_two_subscribers_of_the_same_key_in_order():
    bus, calls = MemoryBus(), []
    bus.subscribe("k", lambda k, p: calls.append(("first", p)))
    bus.subscribe("k", lambda k, p: calls.append(("second", p)))
    bus.put("k", b"z")
    assert calls == [("first", b"z"), ("second", b"z")]


def test_memory_bus_allows_a_callback_to_publish():
    # the world and agents publish from inside callbacks (lockstep); that must not deadlock or recurse wrongly
    bus, seen = MemoryBus(), []
    bus.subscribe("fleet/r/usv/A/cmd", lambda k, p: bus.put("fleet/r/usv/A/status", p + b"!"))
    bus.subscribe("fleet/r/usv/A/status", lambda k, p: seen.append(p))
    bus.put("fleet/r/usv/A/cmd", b"go")
    assert seen == [b"go!"]


def test_memory_bus_subscriber_added_in_a_callback_gets_later_samples_only():
    bus, late = MemoryBus(), []
    bus.subscribe("k", lambda k, p: bus.subscribe("k", lambda k2, p2: late.append(p2)) if p == b"1" else None)
    bus.put("k", b"1")
    assert late == []
    bus.put("k", b"2")
    assert late == [b"2"]

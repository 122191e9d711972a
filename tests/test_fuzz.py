"""A fuzzer on the wire of a running lockstep run: 100 000 generated payloads on every key.

Hypothesis generates a corpus of payloads that no process of the run may accept — garbage bytes,
arbitrary msgpack (huge integers, NaN, deep nesting), forged messages on the world's own keys,
commands for ticks the run never reaches, keys for unknown vessels, wildcard keys and keys outside
the key space; a seeded mutator (byte flips, truncations, splices, as coverage fuzzers do) grows it
to 100 000, and a client of the world's router puts them: 90 000 while the world waits for its
agents, the last 10 000 while a real world and four agent processes run `paper-formation` in
lockstep (the world counts about 2 000 a second; a run of a few hundred simulated seconds is over in
a few wall seconds). Every one must be counted once in the log's ``bad_message`` events (the test
waits for the world's own count in its `fleet ps` answer), no process may crash, and the true
trajectory must equal the in-process run's, bit for bit. (A well-formed forged observation or
command of the current tick is what access control stops: `fleet secure`, tests/test_security.py.)
"""

from __future__ import annotations

import random
import subprocess
import threading
from collections import Counter

import msgpack
import pytest
import zenoh
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st

from fleet.logs import read_log
from fleet.logs.outcome import bad_messages
from fleet.net.processes import query_processes
from fleet.net.transport import free_port, loopback_endpoint
from fleet.protocol import (REJECTED_PREFIX, Clock, Cmd, Event, Keys, ProtocolError, decode, encode, is_rejected_topic,
                            parse_key)
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import builtin_text, parse_scenario
from tests.logs import truths
from tests.payloads import anything
from tests.wire import FLEET, Tap, connect

pytestmark = pytest.mark.slow
RUN = "fuzz"
K = Keys(RUN)
CORPUS = 3000  # Hypothesis examples
PAYLOADS = 100_000
T_MAX = 600.0  # s simulated: long enough for the last payloads to be counted while the run goes on
DURING_THE_RUN = 10_000  # payloads put while the lockstep runs; the others while the world waits
STARTUP_TIMEOUT_S = 600  # the world waits this long for its agents: the first payloads are counted first
FAR_TICK = 10**9  # a tick the run never reaches

def _packed(value) -> bytes:
    return msgpack.packb(value, use_bin_type=True)


garbage = st.one_of(st.binary(min_size=0, max_size=64), anything.map(_packed),
                    st.dictionaries(st.sampled_from(["v", "tick", "t", "thrust", "kind", "nav", "state"]),
                                    anything, max_size=6).map(_packed))
forged_event = st.builds(lambda kind, tick: encode(Event(tick=tick, t=tick * 0.2, kind=kind, vessel=None, detail={})),
                         st.sampled_from(["run_finished", "mission_complete", "latched", "attempt_started"]),
                         st.integers(0, 2000))
forged_clock = st.integers(0, FAR_TICK).map(lambda n: encode(Clock(tick=n, t=n * 0.2, mode="lockstep")))
far_cmd = st.builds(lambda tick, f: encode(Cmd(tick=tick, thrust=[f, -f, 0.0, 0.0], phase="forming", attempt=0,
                                               docked_to=None)),
                    st.integers(FAR_TICK, 2**63), st.floats(-6.0, 6.0))
VESSELS = "ABCD"
vessel = st.sampled_from(list(VESSELS))

# (key, payload) pairs, every one of which the world must count as bad
hostile = st.one_of(
    st.tuples(st.just(K.clock), st.one_of(garbage, forged_clock)),
    st.tuples(st.just(K.events), st.one_of(garbage, forged_event)),
    st.tuples(vessel.map(K.obs), garbage),
    st.tuples(vessel.map(K.truth), garbage),
    st.tuples(vessel.map(K.cmd), st.one_of(garbage, far_cmd)),
    st.tuples(vessel.map(K.status), garbage),
    st.tuples(vessel.map(K.vessel_events), garbage),
    st.tuples(st.sampled_from(["Z", "*", "dock", "A-B"]).map(K.cmd), st.one_of(garbage, far_cmd)),
    st.tuples(st.sampled_from([f"{K.prefix}/debug", f"{K.prefix}/usv/A/secret", f"{K.prefix}/usv/*/obs",
                               f"{K.prefix}/a/b/c/d"]), garbage),
)


def corpus() -> list[tuple[str, bytes]]:
    items: list[tuple[str, bytes]] = []

    @settings(max_examples=CORPUS, database=None, deadline=None, derandomize=True, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(hostile)
    def collect(item):
        items.append(item)

    collect()
    return items


def _acceptable(key: str, payload: bytes) -> bool:
    """Whether a remote process may put this: a valid message of its key's type that the world takes
    from others (a status, an agent's event, a command of a tick the run reaches). The mutator never
    sends one, so every payload sent must be counted."""
    info = parse_key(key)
    if info is None or info.vessel not in tuple(VESSELS) or info.msg_type.msg_name not in ("status", "event", "cmd"):
        return False
    try:
        msg = decode(payload, info.msg_type)
    except ProtocolError:
        return False
    return not (isinstance(msg, Cmd) and msg.tick >= FAR_TICK)


def mutate(rng: random.Random, payload: bytes, other: bytes) -> bytes:
    op = rng.randrange(5)
    data = bytearray(payload)
    if op == 0 or not data:
        return bytes(data) + rng.randbytes(rng.randrange(1, 9))
    if op == 1:
        for _ in range(rng.randrange(1, 4)):
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
        return bytes(data)
    if op == 2:
        return bytes(data[: rng.randrange(len(data))])
    if op == 3:
        return bytes(data[: rng.randrange(len(data) + 1)]) + other[rng.randrange(len(other) + 1):]
    return payload


def generate() -> list[tuple[str, bytes]]:
    base = corpus()
    rng = random.Random(20261214)
    out = list(base)
    while len(out) < PAYLOADS:
        key, payload = rng.choice(base)
        candidate = mutate(rng, payload, rng.choice(base)[1])
        if not _acceptable(key, candidate):
            out.append((key, candidate))
    return out


def _scenario(tmp_path) -> str:
    text = builtin_text("paper-formation").replace('name = "paper-formation"', 'name = "fuzzed"')
    text = text.replace("t_max = 60.0", f"t_max = {T_MAX}\nstartup_timeout = {STARTUP_TIMEOUT_S}")
    path = tmp_path / "fuzzed.toml"
    path.write_text(text)
    return str(path)


def _tallied_under(key: str) -> str:
    """What the world sums a bad message of ``key`` under (world/node.py): its key, or one tally
    for the keys outside the run's key space."""
    info = parse_key(key)
    return key if info is not None and (info.vessel is None or info.vessel in VESSELS) else "outside"


def _decodes(payload: bytes, msg_type) -> bool:
    try:
        decode(payload, msg_type)
    except ProtocolError:
        return False
    return True


def test_a_hundred_thousand_hostile_payloads_are_counted_and_change_nothing(tmp_path):
    payloads = generate()
    assert len(payloads) == PAYLOADS
    assert not any(_acceptable(k, p) for k, p in payloads)
    scenario = _scenario(tmp_path)
    assert f"t_max = {T_MAX}" in open(scenario).read()
    endpoint, out = loopback_endpoint(free_port()), tmp_path / "fuzz.mcap"
    world = subprocess.Popen([*FLEET, "world", scenario, "--run", RUN, "--out", str(out), "--listen", endpoint,
                              "--quiet"])
    watcher, fuzzer = connect(endpoint, world), connect(endpoint, world)
    publishers: dict[str, zenoh.Publisher] = {}

    def publisher(key: str) -> zenoh.Publisher:
        """A publisher of ``key`` once the world's subscriber matches it (a client drops puts that
        it knows of no subscriber for)."""
        pub = publishers.get(key)
        if pub is None:
            pub = publishers[key] = fuzzer.declare_publisher(
                key, reliability=zenoh.Reliability.RELIABLE, congestion_control=zenoh.CongestionControl.BLOCK)
            matched = threading.Event()
            listener = pub.declare_matching_listener(lambda status: status.matching and matched.set())
            if pub.matching_status.matching:
                matched.set()
            assert matched.wait(60), f"no subscriber matches {key}"
            listener.undeclare()
        return pub

    def put_all(batch: list[tuple[str, bytes]]) -> None:
        for key, payload in batch:
            publisher(key).put(payload)

    def wait_counted(n: int, state: str) -> None:
        """A put returns once queued: wait for the world's own count (its `fleet ps` answer)."""
        while True:
            assert world.poll() is None, "the world exited before counting every payload: raise T_MAX"
            (answer,) = [a for a in query_processes(fuzzer, RUN, 5.0) if a.process == "world"] or [None]
            if answer is not None and answer.bad_messages >= n:
                assert answer.state == state, f"counted while {answer.state}, not {state}: raise T_MAX"
                return

    agents: list[subprocess.Popen] = []
    try:
        before = payloads[:-DURING_THE_RUN]
        put_all(before)
        wait_counted(len(before), "waiting")  # no agent yet: the world waits for them
        tap = Tap(watcher, RUN)  # only for the first clock: the fuzzer forges run_finished events
        agents = [subprocess.Popen([*FLEET, "agent", scenario, v, "--run", RUN, "--connect", endpoint])
                  for v in "ABCD"]
        assert tap.first_clock.wait(60), "the run did not start"
        tap.close()
        put_all(payloads[-DURING_THE_RUN:])
        wait_counted(len(payloads), "running")
        assert world.wait(600) == 0, "the world crashed"
        assert [a.wait(60) for a in agents] == [0, 0, 0, 0], "an agent crashed"
    finally:
        fuzzer.close()
        watcher.close()
        for proc in (world, *agents):  # nothing is left running, whatever failed
            if proc.poll() is None:
                proc.kill()
                proc.wait()
    log = read_log(out)
    assert not log.truncated
    bad = [ev for m, info, ev in log.decoded(Event) if info.vessel is None and ev.kind == "bad_message"]
    counted = Counter()
    for ev in bad:
        counted[_tallied_under(ev.detail["key"])] += bad_messages([ev])
    sent = Counter(_tallied_under(k) for k, _ in payloads)
    # The agents report each garbage observation on their own events key; the world takes one report
    # of a kind per tick, for the tick it computes, and counts the others as bad too (kept apart, as
    # many as the log's budget for a tick holds).
    refused = Counter(m.topic.removeprefix(REJECTED_PREFIX) for m in log.messages if is_rejected_topic(m.topic)
                      and m.topic.endswith("/events") and "/usv/" in m.topic and _decodes(m.data, Event))
    print(f"\n{len(payloads)} payloads on {len({k for k, _ in payloads})} keys, and {sum(refused.values())} agents' "
          f"reports refused: {bad_messages(bad)} counted in {len(bad)} bad_message events")
    reported_on = {K.vessel_events(v) for v in VESSELS}
    assert {k: n for k, n in counted.items() if k not in reported_on} == \
        {k: n for k, n in sent.items() if k not in reported_on}  # every payload, once
    assert all(counted[k] >= sent[k] + refused[k] for k in reported_on)
    sink = MemorySink()
    run_inprocess(parse_scenario(open(scenario).read(), scenario), sink=sink)
    clean = truths(sink.messages)
    fuzzed = truths((m.topic, m.data) for m in log.wire)
    assert len(clean) == 4 * round(T_MAX / 0.2)
    assert fuzzed == clean

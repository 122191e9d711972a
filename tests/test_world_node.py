"""The world's shell (world.node.WorldNode) over the in-memory bus: lockstep, late and lost agents,
and a wire it does not trust. An intruder's session puts what a hostile or broken process would."""

from __future__ import annotations

import os
import threading

import msgpack
import pytest

from fleet.bus import MemoryBus
from fleet.logs.outcome import summarise
from fleet.protocol import (REJECTED_PREFIX, Cmd, Event, Keys, Obs, ProcessInfo, ScenarioInfo, Status, Truth, decode,
                            encode, is_rejected_topic, parse_key)
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import builtin_text, load_scenario
from fleet.brains import fleet_brains
from vessel_agent.node import AgentNode
from world.core import World
from fleet.logs.outcome import bad_messages
from world.node import LATE_IN_A_ROW, REJECTED_BYTES_PER_TICK, AllPresent, WorldNode

RUN = "node"
K = Keys(RUN)
NS = 1_000_000_000


class FakeClock:
    """Wall time that moves only when the node waits: a timeout passes at once, no real waiting."""

    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.now += s

    def wait(self, condition, s: float) -> None:
        self.now += s

    def node_args(self) -> dict:
        return {"clock": self, "sleep": self.sleep, "wait": self.wait}


class Presence:
    def __init__(self, ids: set[str]) -> None:
        self.ids = set(ids)

    def alive(self) -> set[str]:
        return set(self.ids)


def short(name: str, t_max: float, **sim: object):
    """A built-in scenario cut to ``t_max`` s (and other ``[sim]`` values)."""
    sc = load_scenario(name)
    return sc.model_copy(update={"sim": sc.sim.model_copy(update={"t_max": t_max, **sim})})


def dock_run(t_max: float = 6.0):
    """paper-docking-mismatch, short: (scenario, bus, sink, world node, agent node)."""
    sc = short("paper-docking-mismatch", t_max)
    bus, sink = MemoryBus(), MemorySink()
    world = WorldNode(bus.session(), sc, RUN, AllPresent({"A"}), sink,
                      scenario_text=builtin_text("paper-docking-mismatch"))
    agent = AgentNode.of(bus.session(), sc, RUN, "A", synchronous=True)
    return sc, bus, sink, world, agent


def events(sink: MemorySink) -> list[Event]:
    return [decode(p, Event) for k, p, _ in sink.messages if k.endswith("/events")]


def truths(sink: MemorySink) -> list[bytes]:
    """The world's truths in the log (a forged one is logged apart, on /rejected/<key>)."""
    return [p for k, p, _ in sink.messages if parse_key(k) is not None and k.endswith("/truth")]


def rejected(sink: MemorySink) -> list[tuple[str, bytes]]:
    """What the world kept apart: (the key it came on, the payload as it came)."""
    return [(k.removeprefix(REJECTED_PREFIX), p) for k, p, _ in sink.messages if is_rejected_topic(k)]


def clean_truths(t_max: float = 6.0) -> list[bytes]:
    sc, _, sink, world, _ = dock_run(t_max)
    world.run()
    return truths(sink)


class Intruder:
    """Puts ``payloads`` on ``key`` from its own session when the world publishes obs of ``at_tick``."""

    def __init__(self, bus: MemoryBus, at_tick: int, puts: list[tuple[str, bytes]]) -> None:
        self.session, self.at_tick, self.puts = bus.session(), at_tick, puts
        self.session.subscribe(K.obs("A"), self._on_obs, remote=True)

    def _on_obs(self, key: str, payload: bytes, source: str | None) -> None:
        if decode(payload, Obs).tick == self.at_tick:
            for k, p in self.puts:
                self.session.put(k, p)


def cmd(tick: int, thrust=(1.0, 1.0, 0.0, 0.0)) -> bytes:
    return encode(Cmd(tick=tick, thrust=list(thrust), phase="docking", attempt=1, docked_to=None))


# -- lockstep: late and lost -------------------------------------------------------------------


def test_a_silent_agent_is_late_every_tick_and_its_last_command_is_held():
    sc = short("paper-docking-mismatch", 1.0)
    clock, sink = FakeClock(), MemorySink()
    world = WorldNode(MemoryBus().session(), sc, RUN, Presence({"A"}), sink, **clock.node_args())
    result = world.run()
    late = [e for e in events(sink) if e.kind == "late_cmd"]
    assert result.ticks == 5 and result.late_cmds == 5 and len(late) == 5
    assert [e.tick for e in late] == [0, 1, 2, 3, 4] and all(e.detail["held"] for e in late)
    assert [decode(p, Truth).thrust for p in truths(sink)] == [[0.0] * 4] * 5  # held: the first, none
    assert clock.now >= 5 * sc.sim.cmd_timeout  # it did wait out each timeout, on the node's clock


def test_an_agent_that_only_sends_bad_commands_is_named_once_on_stderr_with_the_reason(capsys):
    """A foreign agent's commands beyond the thrust limit: every tick waits out its timeout, and after
    LATE_IN_A_ROW of them one line says which vessel and why."""
    sc = short("paper-docking-mismatch", 3.0)
    clock, bus, sink = FakeClock(), MemoryBus(), MemorySink()
    world = WorldNode(bus.session(), sc, RUN, Presence({"A"}), sink, **clock.node_args())
    wrong = bus.session()
    wrong.subscribe(K.obs("A"), lambda key, p, _s: wrong.put(K.cmd("A"), cmd(decode(p, Obs).tick, (99.0, 0, 0, 0))),
                    remote=True)
    result = world.run()
    assert result.late_cmds == 15 and result.bad_messages == 15
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("warning: vessel A")]
    assert lines == [f"warning: vessel A: no command taken for {LATE_IN_A_ROW} ticks in a row (its last one is "
                     f"held); the last bad message: {bad_thrust_reason()} (on {K.cmd('A')})"]


def bad_thrust_reason() -> str:
    """What the world says of a thrust of 99 N on the paper's 6 N thrusters."""
    from world.core import World

    return World(short("paper-docking-mismatch", 1.0)).command_error("A", decode(cmd(0, (99.0, 0, 0, 0)), Cmd))


def test_a_vanished_agent_is_lost_not_late_and_its_vessel_drifts():
    sc = short("paper-docking-mismatch", 2.0)
    presence, clock, sink = Presence(set()), FakeClock(), MemorySink()
    world = WorldNode(MemoryBus().session(), sc, RUN, presence, sink, **clock.node_args())
    result = world.run()
    kinds = [e.kind for e in events(sink)]
    assert kinds.count("vessel_lost") == 1 and "late_cmd" not in kinds
    assert result.lost == ["A"] and result.reason == "goal not met"  # a lost docker ends the run
    assert clock.now == 0.0  # nobody to wait for


def test_realtime_holds_a_missing_command_as_an_event_and_paces_on_its_clock():
    sc = short("paper-docking-mismatch", 1.0, mode="realtime", realtime_scale=2.0)
    clock, sink = FakeClock(), MemorySink()
    world = WorldNode(MemoryBus().session(), sc, RUN, Presence({"A"}), sink, **clock.node_args())
    world.run()
    late = [e for e in events(sink) if e.kind == "late_cmd"]
    assert len(late) == 5 and all(e.detail["realtime"] and e.detail["held"] for e in late)
    assert clock.now == pytest.approx(1.0 / 2.0)  # 5 ticks of 0.2 s at twice real time


# -- the wire: nothing replaces the agent's command, everything bad is counted once ---------------


@pytest.mark.parametrize("forged", [cmd(3 + 5), cmd(3 - 3), cmd(4), cmd(3, thrust=(0.5, 0.5, 0.5, 0.5))])
def test_a_wrong_tick_or_duplicate_command_is_counted_and_replaces_nothing(forged):
    sc, bus, sink, world, _ = dock_run()
    # The intruder speaks first (it subscribed after the agent: it hears the obs after it; so for a
    # same-tick duplicate the agent's own command is first, as the world's first-come rule wants).
    Intruder(bus, 3, [(K.cmd("A"), forged)])
    result = world.run()
    assert result.bad_messages == 1 and result.late_cmds == 0
    assert truths(sink) == clean_truths()


def test_an_out_of_range_thrust_that_arrives_first_does_not_drop_the_valid_command():
    sc = short("paper-docking-mismatch", 6.0)
    bus, sink = MemoryBus(), MemorySink()
    world = WorldNode(bus.session(), sc, RUN, AllPresent({"A"}), sink)
    Intruder(bus, 3, [(K.cmd("A"), cmd(3, thrust=(60.0, 0.0, 0.0, 0.0)))])  # before the agent hears the obs
    AgentNode.of(bus.session(), sc, RUN, "A", synchronous=True)
    result = world.run()
    bad = [e for e in events(sink) if e.kind == "bad_message"]
    assert result.bad_messages == 1 and "cmd.thrust beyond" in bad[0].detail["reason"]
    assert truths(sink) == clean_truths()


HOSTILE = [
    (K.clock, encode(Event(tick=0, t=0.0, kind="run_started", vessel=None, detail={}))),  # only the world's
    (K.clock, b"\xc1"),
    (K.events, encode(Event(tick=3, t=0.6, kind="run_finished", vessel=None, detail={"ok": True}))),
    (K.events, encode(Event(tick=3, t=0.6, kind="attempt_started", vessel="A", detail={}))),
    (K.vessel_events("A"), encode(Event(tick=3, t=0.6, kind="latched", vessel="A", detail={}))),
    (K.vessel_events("A"), encode(Event(tick=3, t=0.6, kind="attempt_failed", vessel="B", detail={}))),
    (K.events, b"not msgpack at all"),
    (K.cmd("Z"), cmd(3)),  # an unknown vessel
    (K.cmd("*"), cmd(3)),  # a put on a key expression
    (K.obs("A"), b"\x80"),  # only the world publishes observations
    (K.truth("A"), msgpack.packb({"v": 1, "tick": 10**11})),
    (K.status("A"), msgpack.packb({"v": 1, "tick": 2**63})),
    (f"{K.prefix}/debug/x", b"\x81\xa1v\x01"),  # outside the key space
    (K.cmd("A"), msgpack.packb({"v": 1, "tick": 10**12, "thrust": [0, 0, 0, 0]})),
    (K.cmd("A"), msgpack.packb([1, 2, 3])),
    (K.cmd("A"), msgpack.packb({**msgpack.unpackb(cmd(3)), "announce": {f"k{i}": i for i in range(9)}})),  # too long
    (K.ps_world, b"\x80"),  # queryables' keys: answered, never put
    (K.ps_usv("A"), b"\x80"),
    (K.scenario, encode(ScenarioInfo(run=RUN, name="forged", toml=""))),
]


def test_every_hostile_payload_is_counted_once_and_kept_apart_and_the_truth_is_unchanged():
    sc, bus, sink, world, _ = dock_run()
    Intruder(bus, 3, HOSTILE)
    result = world.run()
    assert result.bad_messages == len(HOSTILE)
    assert rejected(sink) == HOSTILE  # as they came, on channels no reader of the wire keys reads
    assert truths(sink) == clean_truths()
    assert result.reason != "interrupted" and result.ticks == 30  # the forged run_finished ended nothing
    # the log time of every message is the world's own clock, whatever the payload says
    assert max(t for _, _, t in sink.messages) <= 30 * round(sc.sim.dt_control * NS)
    # the outcome counts only what each process may report
    s = summarise(sc, ((k, p) for k, p, _ in sink.messages))
    assert s.vessels[0].attempts_started == 1 and s.vessels[0].latches == 0


def accepted(sink: MemorySink) -> list:
    """What the world accepted and published but its events, the statuses without their solve time."""
    def same(key: str, payload: bytes):
        return decode(payload, Status).model_copy(update={"solve_ms": 0}) if key.endswith("/status") else payload

    return [(k, same(k, p), t) for k, p, t in sink.messages if not is_rejected_topic(k) and k != K.events]


def status(tick: int, phase: str = "docked") -> bytes:
    return encode(Status(tick=tick, phase=phase, attempt=1, solve_ms=1.0, solver_ok=True, cost=0.0,
                         ref=[0.0, 1.0, 0.0], pred=[], formation_error=0.0))


def own_event(tick: int, kind: str = "attempt_started") -> bytes:
    return encode(Event(tick=tick, t=tick * 0.2, kind=kind, vessel="A", detail={}))


@pytest.mark.parametrize("forged", [(K.status("A"), status(1)), (K.status("A"), status(9)),
                                    (K.status("A"), status(3)),  # a second one for the tick
                                    (K.vessel_events("A"), own_event(1)), (K.vessel_events("A"), own_event(9))])
def test_a_status_or_own_event_of_another_tick_or_a_second_one_is_counted_and_kept_apart(forged):
    """What a vessel says counts like its commands: for the tick being computed, the first of its kind."""
    sc, bus, sink, world, _ = dock_run()
    _, _, clean, clean_world, _ = dock_run()
    clean_world.run()
    Intruder(bus, 3, [forged, forged])  # after the agent's own answer of tick 3
    result = world.run()
    assert result.bad_messages == 2 and rejected(sink) == [forged, forged]
    assert accepted(sink) == accepted(clean)


def test_a_late_agents_status_of_the_tick_it_was_late_for_still_counts():
    sc = short("paper-docking-mismatch", 1.0, mode="realtime")
    clock, bus, sink = FakeClock(), MemoryBus(), MemorySink()
    world = WorldNode(bus.session(), sc, RUN, Presence({"A"}), sink, **clock.node_args())
    Intruder(bus, 2, [(K.status("A"), status(1, "forming")), (K.cmd("A"), cmd(1)),  # tick 1's answer, late
                      (K.status("A"), status(1, "forming"))])  # and a second one: not
    result = world.run()
    assert result.bad_messages == 1 and rejected(sink) == [(K.status("A"), status(1, "forming"))]
    assert (K.status("A"), status(1, "forming")) in [(k, p) for k, p, _ in sink.messages]


def test_a_flood_is_counted_in_the_log_and_published_a_key_a_second():
    """10 000 bad messages in one tick: every one counted; one bad_message event per key at once, then
    one summing the rest a second later (on the node's clock); the payloads kept within the budget."""
    sc, bus, sink, world, _ = dock_run()
    sent = [(k.format(i), p) for i in range(5000) for k, p in [(K.cmd("A"), b"\xc1" * 300), (f"{K.prefix}/x{{}}", b"\x80")]]
    Intruder(bus, 3, sent)
    live: list[Event] = []
    watcher = bus.session()
    watcher.subscribe(K.events, lambda k, p, _s: live.append(decode(p, Event)), remote=True)
    result = world.run()
    published = [e for e in live if e.kind == "bad_message"]
    assert result.bad_messages == 10_000 and bad_messages(published) == 10_000
    assert [(e.detail["key"], e.detail["count"]) for e in published] == [
        (K.cmd("A"), 1), (f"{K.prefix}/x0", 1), (K.cmd("A"), 4999), (f"{K.prefix}/x1", 4999)]
    assert [decode(p, Event) for k, p, _ in sink.messages if k == K.events] == live  # the log: what was published
    kept = rejected(sink)
    assert sum(len(p) for _, p in kept) <= REJECTED_BYTES_PER_TICK < sum(len(p) for _, p in sent)
    unseen = iter(sent)
    assert len(kept) > 3000 and all(m in unseen for m in kept)  # as they came, in order, until the budget


def test_the_agent_counts_a_bad_observation_at_the_tick_it_knew():
    sc, bus, sink, world, agent = dock_run()
    Intruder(bus, 4, [(K.obs("A"), b"\xc1")])
    world.run()
    bad = [ev for ev in (decode(p, Event) for k, p, _ in sink.messages if k == K.vessel_events("A"))
           if ev.kind == "bad_message"]
    assert world.bad_messages == 1  # the world counts the forged observation too, on its own key
    assert agent.bad_messages == 1 and [(e.tick, e.t) for e in bad] == [(4, pytest.approx(0.8))]


def test_in_process_runs_are_deterministic():
    sc = short("paper-formation", 4.0)
    a, b = MemorySink(), MemorySink()
    run_inprocess(sc, sink=a)
    run_inprocess(sc, sink=b)
    assert a.messages and [m for m in a.messages if "status" not in m[0]] == \
        [m for m in b.messages if "status" not in m[0]]



# -- fleet ps: what the shells answer, and that answering changes nothing ---------------------------


def answers(bus: MemoryBus, key_expr: str = "fleet/**") -> dict[str, ProcessInfo | ScenarioInfo]:
    out = {}
    for key, payload in bus.session().query(key_expr):
        out[key] = decode(payload, ScenarioInfo if key == K.scenario else ProcessInfo)
    return out


def test_the_world_answers_who_it_is_and_whom_it_waits_for_before_the_run():
    sc = short("paper-formation", 1.0)
    bus, clock = MemoryBus(), FakeClock()
    session = bus.session()
    text = builtin_text("paper-formation")
    WorldNode(session, sc, RUN, Presence({"A", "C"}), clock=clock, scenario_text=text, log="runs/node.mcap")
    clock.now = 2.5
    got = answers(bus)
    assert set(got) == {K.ps_world, K.scenario}
    world = got[K.ps_world]
    assert world.model_dump(exclude={"host"}) == {
        "v": 1, "process": "world", "run": RUN, "pid": os.getpid(), "zid": session.zid, "state": "waiting",
        "uptime_s": 2.5, "tick": 0, "t": 0.0, "bad_messages": 0, "scenario": "paper-formation",
        "mode": "lockstep", "t_max": 1.0, "vessels": 4, "alive": 2, "lost": [], "waiting_for": ["B", "D"],
        "late_cmds": 0, "log": "runs/node.mcap", "phase": None, "attempt": None, "solve_ms": None,
        "solver_ok": None, "brain": None}
    assert got[K.scenario] == ScenarioInfo(run=RUN, name="paper-formation", toml=text)


def test_the_world_answers_at_once_while_the_lockstep_waits_for_a_silent_agent():
    """The query comes from another thread while the run loop holds its condition (a fake wait
    does not release it): the answer must not need anything the loop holds."""
    sc = short("paper-docking-mismatch", 0.4)
    bus, sink = MemoryBus(), MemorySink()
    during: list[ProcessInfo] = []

    class AskingClock(FakeClock):
        def wait(self, condition, s: float) -> None:
            asker = threading.Thread(target=lambda: during.append(answers(bus)[K.ps_world]))
            asker.start()
            asker.join(timeout=10)
            assert not asker.is_alive(), "the answer waited for the run loop"
            super().wait(condition, s)

    clock = AskingClock()
    world = WorldNode(bus.session(), sc, RUN, Presence({"A"}), sink, **clock.node_args())
    result = world.run()
    assert during and all(a.state == "running" and a.waiting_for == ["A"] for a in during)
    assert [a.tick for a in during][0] == 0 and during[-1].tick == 1
    assert during[-1].late_cmds == 1  # tick 0's command was reported late before tick 1's wait
    after = answers(bus)[K.ps_world]
    assert (after.state, after.tick, after.t, after.late_cmds) == ("finished", result.ticks, 0.4, result.late_cmds)
    assert after.waiting_for == []


def test_the_agent_answers_its_phase_attempt_and_last_solve():
    sc, bus, sink, world, agent = dock_run(t_max=1.0)
    before = answers(bus, K.ps_usv("A"))[K.ps_usv("A")]
    assert (before.state, before.phase, before.solve_ms, before.tick) == ("waiting", None, None, 0)
    world.run()
    after = answers(bus, K.ps_usv("A"))[K.ps_usv("A")]
    last = [decode(p, Status) for k, p, _ in sink.messages if k == K.status("A")][-1]
    assert after.model_dump(include={"process", "run", "pid", "zid", "state", "tick", "phase", "attempt",
                                     "solve_ms", "solver_ok", "bad_messages", "log", "scenario", "brain"}) == {
        "process": "usv/A", "run": RUN, "pid": os.getpid(), "zid": agent.bus.zid, "state": "finished",
        "tick": last.tick, "phase": last.phase, "attempt": last.attempt, "solve_ms": last.solve_ms,
        "solver_ok": last.solver_ok, "bad_messages": 0, "log": None, "scenario": None, "brain": "paper"}
    assert after.zid != world.bus.zid  # each shell answers with its own session's id


@pytest.mark.parametrize("selector", ["**", "fleet/**", f"fleet/{RUN}/**", "fleet/*/ps/**", "*/*/ps/*",
                                      f"fleet/{RUN}/ps/usv/*", f"fleet/{RUN}/scenario"])
def test_queries_of_any_shape_during_a_run_change_nothing(selector):
    sc, bus, sink, world, _ = dock_run()
    asker, asked = bus.session(), []
    asker.subscribe(K.obs("A"), lambda k, p, _s: asked.append(asker.query(selector)), remote=True)
    world.run()
    assert len(asked) == 30 and all(asked)
    assert truths(sink) == clean_truths() and world.bad_messages == 0


# -- who speaks: a vessel's keys bound to its agent's session, an agent's observations the world's --


def test_a_command_from_a_session_that_does_not_speak_for_the_vessel_is_refused_even_first():
    """An intruder's command of the tick being computed, put before the agent's, is refused: the
    vessel's keys are its agent's session's (the world's presence binds them over Zenoh)."""
    sc = short("paper-docking-mismatch", 6.0)
    bus, sink = MemoryBus(), MemorySink()
    agent_session = bus.session()
    world = WorldNode(bus.session(), sc, RUN, AllPresent({"A"}), sink,
                      speaks_for=lambda vessel, source: source == agent_session.zid)
    Intruder(bus, 3, [(K.cmd("A"), cmd(3, (6.0, 6.0, 0.0, 0.0)))])  # subscribed first: it speaks first
    AgentNode.of(agent_session, sc, RUN, "A", synchronous=True)
    result = world.run()
    assert result.bad_messages == 1 and result.late_cmds == 0
    (reason,) = [e.detail["reason"] for e in events(sink) if e.kind == "bad_message"]
    assert "does not speak for vessel A" in reason
    assert truths(sink) == clean_truths()


def test_an_agent_acts_only_on_the_worlds_observations():
    """An observation from another session, stamped a tick ahead with y + 0.5 m, is a bad message
    the agent reports; the truth is a clean run's."""
    sc = short("paper-docking-mismatch", 6.0)
    bus, sink = MemoryBus(), MemorySink()
    world_session = bus.session()
    world = WorldNode(world_session, sc, RUN, AllPresent({"A"}), sink)
    shifted = World(sc).observation_payloads()["A"]
    obs = decode(shifted, Obs)
    forged = encode(obs.model_copy(update={"tick": 4, "nav": [obs.nav[0], obs.nav[1] + 0.5, *obs.nav[2:]]}))
    agent = AgentNode(bus.session(), RUN, "A", fleet_brains(sc)["A"].build(sc, "A"), "paper", synchronous=True,
                      world=world_session.zid)
    Intruder(bus, 3, [(K.obs("A"), forged)])  # after the agent has answered tick 3
    world.run()
    assert agent.bad_messages == 1
    (report,) = [e for e in (decode(p, Event) for k, p, _ in sink.messages if k == K.vessel_events("A"))
                 if e.kind == "bad_message"]
    assert "not the world's" in report.detail["reason"]
    assert truths(sink) == clean_truths()

"""The world's shell: the lockstep (or realtime) clock around :class:`world.core.World`.

Transport-agnostic: it talks through a :class:`fleet.bus.Bus`, learns who is alive from a
:class:`Presence` and hands every message of the run to a :class:`Sink` (the MCAP recorder);
:mod:`world.process` wires it to Zenoh. It trusts nothing it receives (docs/design.md, "The wire"):

- the log time of a message is the world's own tick when the message arrived, never the payload's;
- a vessel's command, status or event counts only if it is stamped with the tick being computed,
  for a vessel of the run and the first of its kind that tick (a command also within the thrust
  bound); any other is a ``bad_message`` that replaces nothing;
- a vessel's keys are bound to the session its liveliness token names (:mod:`fleet.net.presence`):
  what comes on them from another session, and another session's token, is a ``bad_message``
  whatever its tick;
- only the world publishes on its own keys (clock, observations, truths, its events);
- every payload that is not what its key should carry from its sender is counted once as a
  ``bad_message`` and recorded apart, on ``/rejected/<key>``; no callback raises;
- what is published live of the bad messages is bounded: one ``bad_message`` event per key at once,
  then at most one a second summing the others (``count``); the log holds them all.

It answers ``fleet ps`` on ``fleet/<run>/ps/world`` and gives the scenario as run on
``fleet/<run>/scenario``, from what the run loop last stored: an answer never waits for the loop.
"""

from __future__ import annotations

import os
import socket
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field
from typing import Callable, Generator, Literal, Protocol

from fleet.bus import Bus
from fleet.protocol import (Cmd, Event, FirstOfTick, Keys, Message, ProcessInfo, ProtocolError,
                            ScenarioInfo, Status, decode, encode, parse_key, rejected_topic, trusted_event)
from fleet.scenario import Scenario
from fleet.disturbances import Sea
from fleet.sensors import Suite
from fleet.task import Task
from world.core import World

NS_PER_S = 1_000_000_000
PRESENCE_POLL_S = 0.05  # s of wall time between liveliness checks while waiting for commands
BAD_MESSAGE_EVENT_S = 1.0  # s of wall time: after a key's bad_message event, the next sums those since
REJECTED_BYTES_PER_TICK = 1 << 20  # rejected payloads held for the log per tick; beyond: counted, not kept
LATE_IN_A_ROW = 10  # ticks without a command taken before stderr says so (once per streak)

EndReason = Literal["goal met", "goal not met", "time limit", "interrupted", "task error", "disturbance error",
                    "sensor error"]


class Presence(Protocol):
    def alive(self) -> set[str]: ...


@dataclass
class AllPresent:
    """Every vessel is always alive (in-process runs)."""

    ids: set[str]

    def alive(self) -> set[str]:
        return set(self.ids)


class Sink(Protocol):
    def record(self, key: str, payload: bytes, log_time_ns: int, msg: Message | None = None) -> None: ...


@dataclass
class RunResult:
    ticks: int
    t: float
    mission_ok: bool
    bad_messages: int
    late_cmds: int
    lost: list[str] = field(default_factory=list)
    interrupted: bool = False
    reason: EndReason = "goal not met"


@dataclass
class _Tally:
    """The bad messages on one key since its last published ``bad_message`` event (at ``since``)."""

    since: float  # wall time, s
    count: int = 0
    key: str = ""  # the first of them: its key and why it was bad
    reason: str = ""


@dataclass(frozen=True)
class LoopState:
    """Where the run loop is, as ``fleet ps`` shows it: replaced whole, read from any thread."""

    state: Literal["waiting", "running", "finished"]
    tick: int
    t: float
    lost: tuple[str, ...] = ()
    waiting_for: tuple[str, ...] = ()  # lockstep: the live vessels whose command has not come


class WorldNode:
    """Runs a scenario's world over a bus; :meth:`run` returns when the run is over.

    ``clock``, ``sleep`` and ``wait`` (wall time, s) pace realtime mode and bound the lockstep wait
    for commands (``wait(condition, s)`` waits on the held condition); tests may replace them.
    ``scenario_text`` (the TOML as run) is served on ``fleet/<run>/scenario`` when given; ``log``
    names the file the sink writes, for ``fleet ps``. ``speaks_for(vessel, source)``: whether a
    message from the session of Zenoh id ``source`` may speak for ``vessel`` (in one process, any).
    """

    def __init__(self, bus: Bus, scenario: Scenario, run: str, presence: Presence,
                 sink: Sink | None = None, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep,
                 wait: Callable[[threading.Condition, float], object] = threading.Condition.wait,
                 *, scenario_text: str | None = None, log: str | None = None, task: Task | None = None,
                 sea: Sea | None = None, sensors: Suite | None = None,
                 speaks_for: Callable[[str, str | None], bool] = lambda vessel, source: True) -> None:
        self.bus, self.sc, self.keys, self.presence, self.sink = bus, scenario, Keys(run), presence, sink
        self.world = World(scenario, task, sea, sensors)
        self._clock, self._sleep, self._wait = clock, sleep, wait
        self._started, self._log = clock(), log
        self.loop_state = LoopState("waiting", 0, 0.0)
        self._dt_ns = round(scenario.sim.dt_control * NS_PER_S)
        self._order = tuple(scenario.ids)  # the vessels in the scenario's order (``Scenario.ids`` builds a list)
        self._ids = set(self._order)
        self._cmds: dict[str, Cmd] = {}  # the accepted command of the tick being computed
        # commands of the tick accepted so far, and how many live vessels it expects: the lockstep
        # wait is woken once all have come, not once per command (each wake looks at every vessel)
        self._answered, self._expected = 0, 0
        self._taken = FirstOfTick()  # what each vessel said that counts
        self._speaks_for = speaks_for
        self._cond = threading.Condition()
        # (key, payload, log tick, decoded message or None) to record: the world's own at their
        # tick, remote ones at arrival (the rejected ones on /rejected/<key>)
        self._inbound: deque[tuple[str, bytes, int, Message | None]] = deque()
        self._rejected_bytes = 0  # of the rejected payloads queued since the last write of the log
        self._tallies: dict[str, _Tally] = {}  # bad messages not yet published, by key
        self._reported_late: set[tuple[str, int]] = set()  # (vessel, tick) reported as late_cmd
        self._over = False  # the run has ended: what comes after is not part of it
        self.bad_messages = 0
        self._late_in_a_row: dict[str, int] = {}  # vessel → ticks late since its last command taken
        self._last_bad: str | None = None  # the reason and key of the last bad message
        self.late_cmds = 0
        self.stop_requested = threading.Event()
        bus.subscribe(self.keys.all, self._on_remote, remote=True)
        bus.serve(self.keys.ps_world, lambda: encode(self.process_info()))
        if scenario_text is not None:
            scenario_info = encode(ScenarioInfo(run=run, name=scenario.name, toml=scenario_text))
            bus.serve(self.keys.scenario, lambda: scenario_info)

    # -- what it answers ---------------------------------------------------------------------------
    def process_info(self) -> ProcessInfo:
        """This process for ``fleet ps``, from the stored :class:`LoopState` and counters (no lock
        the run loop holds, so it answers while the lockstep waits)."""
        p, sc = self.loop_state, self.sc
        alive = self.presence.alive() & self._ids
        waiting_for = sorted(self._ids - alive) if p.state == "waiting" else list(p.waiting_for)
        return ProcessInfo(
            process="world", run=self.keys.run, pid=os.getpid(), host=socket.gethostname()[:255],
            zid=self.bus.zid, state=p.state, uptime_s=max(0.0, self._clock() - self._started),
            tick=p.tick, t=p.t, bad_messages=self.bad_messages, scenario=sc.name, mode=sc.sim.mode,
            t_max=sc.sim.t_max, vessels=len(sc.ids), alive=len(alive), lost=list(p.lost),
            waiting_for=waiting_for, late_cmds=self.late_cmds, log=self._log,
            phase=None, attempt=None, solve_ms=None, solver_ok=None)

    def _set_loop_state(self, state: Literal["running", "finished"],
                        waiting_for: list[str] | tuple[str, ...] = ()) -> None:
        w = self.world
        self.loop_state = LoopState(state, w.tick, w.t, tuple(self.lost), tuple(waiting_for))

    # -- inbound ---------------------------------------------------------------------------------
    def _on_remote(self, key: str, payload: bytes, source: str | None) -> None:
        """Every message another process puts under fleet/<run>/: check it, queue it for the log."""
        tick = self.world.tick
        try:
            reason, msg = self._check(key, payload, tick, source)
        except Exception as exc:  # a callback never raises: whatever went wrong is the payload's fault
            reason, msg = f"unreadable: {type(exc).__name__}: {exc}", None
        if reason is None:
            with self._cond:
                if not self._over:
                    self._inbound.append((key, payload, tick, msg))
        else:
            self._reject(key, payload, tick, reason)

    def _check(self, key: str, payload: bytes, tick: int, source: str | None) -> tuple[str | None, Message | None]:
        """(None, the message) if it is acceptable (a command is then taken), else (why it is bad, None)."""
        info = parse_key(key)
        if info is None:
            return "not a key of the fleet's key space", None
        if info.channel.what == "queryable":
            return f"{key} is a queryable's key: nothing is put there", None
        if info.channel.speaker != "agent":
            return f"only the world publishes on {key}", None
        if info.vessel is not None and info.vessel not in self._ids:
            return f"no vessel {info.vessel!r} in this run", None
        try:
            msg = decode(payload, info.msg_type)
        except ProtocolError as exc:
            return str(exc), None
        if isinstance(msg, Event) and not trusted_event(info, msg):
            return f"{msg.kind} from {key} is not that process's to report", None
        reason = self._take(info.vessel, msg, tick, source)
        return (reason, None) if reason is not None else (None, msg)

    def _take(self, vessel: str, msg: Cmd | Status | Event, tick: int, source: str | None) -> str | None:
        """Why a vessel's message does not count (its session is not the vessel's, or
        :class:`FirstOfTick`), or None: it counts, and a command is applied this tick — unless it is
        the late answer of an agent already reported late, which is only recorded."""
        if isinstance(msg, Cmd) and (reason := self.world.command_error(vessel, msg)) is not None:
            return reason
        if not self._speaks_for(vessel, source):
            return f"from session {source or '(no source)'}, which does not speak for vessel {vessel}"
        with self._cond:
            late = (vessel, msg.tick) in self._reported_late
            reason = self._taken.take(vessel, msg, tick, late)
            if reason is None and isinstance(msg, Cmd):
                if late:
                    self._reported_late.discard((vessel, msg.tick))
                else:
                    self._cmds[vessel] = msg
                    self._late_in_a_row[vessel] = 0
                    self._answered += 1
                    if self._answered >= self._expected:
                        self._cond.notify_all()
        return reason

    def _reject(self, key: str, payload: bytes, tick: int, reason: str) -> None:
        """Count a bad message, keep it apart for the log (within the tick's budget) and publish a
        ``bad_message`` event about it now, or sum it into the next one of its key."""
        info = parse_key(key)
        known = info is not None and (info.vessel is None or info.vessel in self._ids)
        under = key if known else ""  # keys outside the run's key space share one tally: they are unbounded
        with self._cond:
            if self._over:
                return
            self.bad_messages += 1
            self._last_bad = f"{reason[:200]} (on {key[:200]})"
            keep = self._rejected_bytes + len(payload) <= REJECTED_BYTES_PER_TICK
            if keep:
                self._rejected_bytes += len(payload)
                self._inbound.append((rejected_topic(key), payload, tick, None))
            now, tally = self._clock(), self._tallies.get(under)
            publish = tally is None or (tally.count == 0 and now - tally.since >= BAD_MESSAGE_EVENT_S)
            if publish:
                self._tallies[under] = _Tally(now)
                self._publish_bad(key, reason, 1)  # under the lock: queued for the log before the run's end
            else:
                if tally.count == 0:
                    tally.key, tally.reason = key, reason
                tally.count += 1

    def _publish_tallies(self, every: bool = False) -> None:
        """Publish the sum of each key's bad messages whose last event is a second old (``every``:
        all of them, at the end of the run)."""
        due = []
        with self._cond:
            now = self._clock()
            for under, tally in list(self._tallies.items()):
                if every or now - tally.since >= BAD_MESSAGE_EVENT_S:
                    if tally.count:
                        due.append(tally)
                        self._tallies[under] = _Tally(now)
                    else:
                        del self._tallies[under]
        for tally in due:
            self._publish_bad(tally.key, tally.reason, tally.count)

    def _publish_bad(self, key: str, reason: str, count: int) -> None:
        info = parse_key(key)
        vessel = info.vessel if info is not None and info.vessel in self._ids else None
        self._publish_event("bad_message", vessel, {"key": key[:200], "reason": reason[:500], "count": count})

    def _drain(self) -> None:
        """Hand the messages so far to the sink, in order (only the run loop's thread writes the log)."""
        with self._cond:
            self._rejected_bytes = 0
        while self._inbound:
            key, payload, tick, msg = self._inbound.popleft()
            if self.sink is not None:
                self.sink.record(key, payload, tick * self._dt_ns, msg)

    # -- outbound --------------------------------------------------------------------------------
    def _publish(self, key: str, msg: Message, tick: int) -> None:
        """Put one of the world's messages; it is logged at its own tick, in publication order."""
        self._put(key, encode(msg), tick, msg)

    def _put(self, key: str, payload: bytes, tick: int, msg: Message | None = None) -> None:
        self._inbound.append((key, payload, tick, msg))
        self.bus.put(key, payload)

    def _publish_event(self, kind: str, vessel: str | None, detail: dict) -> None:
        w = self.world
        self.publish(Event(tick=w.tick, t=w.t, kind=kind, vessel=vessel, detail=detail))

    def publish(self, ev: Event) -> None:
        """Publish one of the world's events (and record it)."""
        self._publish(self.keys.events, ev, ev.tick)

    @property
    def lost(self) -> list[str]:
        return [v for v, vt in self.world.vessels.items() if vt.lost]

    def _check_presence(self) -> None:
        """An agent whose liveliness token is gone (or whose session's link closed) is lost."""
        alive = self.presence.alive()
        for v in self._order:
            if v not in alive and not self.world.vessels[v].lost:
                self.publish(self.world.lose(v))

    def _check_rejoin(self) -> None:
        """At a tick's start, before its observations: a lost vessel whose token is back rejoins.

        Its agent subscribed before declaring the token, so it hears this tick's observation."""
        alive = self.presence.alive()
        for v in self.lost:
            if v in alive:
                self.publish(self.world.rejoin(v))

    def foreign_token(self, key: str, why: str) -> None:
        """A liveliness token of another session than the vessel's: a bad message, kept apart."""
        self._reject(key, b"", self.world.tick, why)

    def _wait_for_cmds(self, tick: int) -> dict[str, Cmd | None]:
        """Lockstep: wait (bounded by sim.cmd_timeout) until every live agent has answered for this tick."""
        deadline = self._clock() + self.sc.sim.cmd_timeout
        with self._cond:
            while True:
                self._check_presence()
                waiting = [v for v in self._order if not self.world.vessels[v].lost and self._answer(v, tick) is None]
                self._set_loop_state("running", waiting)
                remaining = deadline - self._clock()
                if not waiting or remaining <= 0 or self.stop_requested.is_set():
                    break
                self._wait(self._cond, min(remaining, PRESENCE_POLL_S))
            cmds = {v: self._answer(v, tick) for v in self._order}
        for v in waiting:
            if not self.world.vessels[v].lost and not self.stop_requested.is_set():
                self._late(v, tick, {"timeout_s": self.sc.sim.cmd_timeout})
        return cmds

    def _answer(self, vessel: str, tick: int) -> Cmd | None:
        c = self._cmds.get(vessel)
        return c if c is not None and c.tick == tick else None

    def _late(self, vessel: str, tick: int, detail: dict) -> None:
        """The vessel's last command is held this tick (``late_cmd``); its answer, if it comes, is not a
        bad message. Late LATE_IN_A_ROW ticks in a row, one line on stderr says so (with the last bad
        message, if any: a foreign agent's commands for another id, beyond the thrust limit, NaN)."""
        self.late_cmds += 1
        with self._cond:
            self._reported_late.add((vessel, tick))
            self._late_in_a_row[vessel] = n = self._late_in_a_row.get(vessel, 0) + 1
            last_bad = self._last_bad
        if n == LATE_IN_A_ROW:
            why = f"; the last bad message: {last_bad}" if last_bad else ""
            print(f"warning: vessel {vessel}: no command taken for {n} ticks in a row (its last one is held)"
                  f"{why}", file=sys.stderr, flush=True)
        self._publish_event("late_cmd", vessel, {**detail, "held": True})

    def _realtime_cmds(self, tick: int) -> dict[str, Cmd | None]:
        """Realtime: apply what has arrived for this tick; a vessel without one holds its last (an event)."""
        self._check_presence()
        with self._cond:
            cmds = {v: self._answer(v, tick) for v in self._order}
        for v, c in cmds.items():
            if c is None and not self.world.vessels[v].lost:
                self._late(v, tick, {"realtime": True})
        return cmds

    def run(self, progress: Callable[[float, float], None] | None = None) -> RunResult:
        """Run to the end: :meth:`ticks` with nothing stepping in between."""
        ticks = self.ticks(progress)
        while True:
            try:
                next(ticks)
            except StopIteration as end:
                return end.value

    def ticks(self, progress: Callable[[float, float], None] | None = None) -> Generator[int, bool | None, RunResult]:
        """The run loop, one tick at a time; its return value is the run's :class:`RunResult`.

        It yields each tick once its observations are out and before it collects the tick's commands:
        there, a caller in this process puts its own vessels' commands on the bus (``fleet.envs``), and
        ``send(True)`` ends the run at that tick, unstepped."""
        w, k, sc = self.world, self.keys, self.sc
        realtime = sc.sim.mode == "realtime"
        period = sc.sim.dt_control / sc.sim.realtime_scale
        t_wall0 = self._clock()
        self._publish_event("run_started", None, {"scenario": sc.name, "vessels": sc.ids, "mode": sc.sim.mode})
        done = mission_ok = False
        while not self.stop_requested.is_set():
            tick = w.tick
            self._set_loop_state("running")
            self._check_rejoin()
            self._publish_tallies()
            with self._cond:
                self._answered, self._expected = 0, sum(not vt.lost for vt in w.vessels.values())
            self._publish(k.clock, w.clock(), tick)
            for v, payload in w.observation_payloads().items():
                self._put(k.obs(v), payload, tick)
            self._drain()  # the log of the last tick is written while the agents compute this one
            if (yield tick):
                break
            if realtime:
                self._sleep(max(0.0, t_wall0 + (tick + 1) * period - self._clock()))
                cmds = self._realtime_cmds(tick)
            else:
                cmds = self._wait_for_cmds(tick)
            result = w.step(cmds)
            for v, tr in result.truths.items():
                self._publish(k.truth(v), tr, tick)
            if result.sea is not None:
                self._publish(k.sea, result.sea, tick)
            for ev in result.events:
                self.publish(ev)
            if progress is not None:
                progress(w.t, sc.sim.t_max)
            done, mission_ok = w.finished()
            if done:
                break
        interrupted = self.stop_requested.is_set() and not done
        self.publish(w.task_result())
        mission_ok = mission_ok and w.failure is None
        reason: EndReason = ("interrupted" if interrupted else w.failure if w.failure is not None
                             else "goal met" if mission_ok
                             else "time limit" if w.t >= sc.sim.t_max - 1e-9 else "goal not met")
        if sc.kind == "mission" and mission_ok:
            self._publish_event("mission_complete", None, {})
        with self._cond:
            self._over = True  # from here on, what arrives is neither counted nor recorded
        self._publish_tallies(every=True)
        self._publish_event("run_finished", None, {"ok": mission_ok, "interrupted": interrupted, "reason": reason})
        self._drain()
        self._set_loop_state("finished")
        return RunResult(w.tick, w.t, mission_ok, self.bad_messages, self.late_cmds, self.lost, interrupted, reason)

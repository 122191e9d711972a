"""The world process: the lockstep (or realtime) clock around :class:`world.core.World`.

Transport-agnostic: it talks through a :class:`fleet.bus.Bus` and learns who is alive from a
:class:`Presence`; :func:`main` wires it to Zenoh, liveliness tokens and the MCAP recorder.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Protocol

from fleet.bus import Bus
from fleet.protocol import Cmd, Event, Keys, ProtocolError, decode, encode, parse_key, payload_tick
from fleet.scenario import Scenario
from world.core import World

NS_PER_S = 1_000_000_000


class Presence(Protocol):
    def alive(self) -> set[str]: ...


@dataclass
class AllPresent:
    """Every vessel is always alive (in-process runs)."""

    ids: set[str]

    def alive(self) -> set[str]:
        return set(self.ids)


class Sink(Protocol):
    def record(self, key: str, payload: bytes, log_time_ns: int) -> None: ...


@dataclass
class RunResult:
    ticks: int
    t: float
    mission_ok: bool
    bad_messages: int
    late_cmds: int
    lost: list[str] = field(default_factory=list)
    interrupted: bool = False


class WorldNode:
    def __init__(self, bus: Bus, scenario: Scenario, run: str, presence: Presence,
                 sink: Sink | None = None) -> None:
        self.bus, self.sc, self.keys, self.presence, self.sink = bus, scenario, Keys(run), presence, sink
        self.world = World(scenario)
        self._cmds: dict[str, Cmd] = {}
        self._cond = threading.Condition()
        self._inbound: queue.SimpleQueue[tuple[str, bytes, int]] = queue.SimpleQueue()
        self.bad_messages = 0
        self.late_cmds = 0
        self.stop_requested = threading.Event()
        self._last_payload: bytes | None = None
        self._last_seen = threading.Event()
        bus.subscribe(self.keys.all, self._on_any)
        for v in scenario.ids:
            bus.subscribe(self.keys.cmd(v), self._on_cmd)

    # -- inbound ---------------------------------------------------------------------------------
    def _on_any(self, key: str, payload: bytes) -> None:
        self._inbound.put((key, payload, self.world.tick))
        if payload == self._last_payload:
            self._last_seen.set()

    def _on_cmd(self, key: str, payload: bytes) -> None:
        info = parse_key(key)
        try:
            cmd = decode(payload, Cmd)
        except ProtocolError as exc:
            self._bad(key, str(exc))
            return
        with self._cond:
            self._cmds[info.vessel] = cmd
            self._cond.notify_all()

    def _bad(self, key: str, reason: str) -> None:
        self.bad_messages += 1
        info = parse_key(key)
        self.publish_event(Event(tick=self.world.tick, t=self.world.t, kind="bad_message",
                                 vessel=info.vessel if info else None, detail={"key": key, "reason": reason}))

    def _drain(self) -> None:
        """Hand every message received so far to the recorder (log time = simulation time)."""
        dt_ns = round(self.sc.sim.dt_control * NS_PER_S)
        while True:
            try:
                key, payload, tick = self._inbound.get_nowait()
            except queue.Empty:
                return
            if self.sink is not None:
                tick = payload_tick(payload) or tick  # stamped messages: their own tick
                self.sink.record(key, payload, tick * dt_ns)

    # -- outbound --------------------------------------------------------------------------------
    def publish_event(self, ev: Event) -> None:
        self.bus.put(self.keys.events, encode(ev))

    @property
    def lost(self) -> list[str]:
        return [v for v, vt in self.world.v.items() if vt.lost]

    def _check_presence(self) -> None:
        """An agent whose liveliness token is gone is lost."""
        alive = self.presence.alive()
        for v in self.sc.ids:
            if v not in alive and not self.world.v[v].lost:
                self.publish_event(self.world.lose(v))

    def _wait_for_cmds(self, tick: int) -> dict[str, Cmd | None]:
        """Lockstep: wait (bounded) until every live agent has answered for this tick."""
        deadline = time.monotonic() + self.sc.sim.cmd_timeout
        with self._cond:
            while True:
                self._check_presence()
                lost = self.lost
                waiting = [v for v in self.sc.ids if v not in lost
                           and (v not in self._cmds or self._cmds[v].tick != tick)]
                remaining = deadline - time.monotonic()
                if not waiting or remaining <= 0 or self.stop_requested.is_set():
                    break
                self._cond.wait(timeout=min(remaining, 0.05))
            out: dict[str, Cmd | None] = {}
            for v in self.sc.ids:
                c = self._cmds.get(v)
                out[v] = c if c is not None and c.tick == tick else None
        for v in waiting:
            if v not in self.lost:  # lost while we waited: not late
                self.late_cmds += 1
                self.publish_event(Event(tick=tick, t=self.world.t, kind="late_cmd", vessel=v,
                                         detail={"timeout_s": self.sc.sim.cmd_timeout}))
        return out

    def _latest_cmds(self) -> dict[str, Cmd | None]:
        """Realtime: whatever has arrived is applied (zero-order hold)."""
        with self._cond:
            return {v: self._cmds.get(v) for v in self.sc.ids}

    def run(self, progress: Callable[[float, float], None] | None = None) -> RunResult:
        w, k, sc = self.world, self.keys, self.sc
        realtime = sc.sim.mode == "realtime"
        period = sc.sim.dt_control / sc.sim.realtime_scale
        t_wall0 = time.monotonic()
        self.publish_event(Event(tick=0, t=0.0, kind="run_started", vessel=None,
                                 detail={"scenario": sc.name, "vessels": sc.ids, "mode": sc.sim.mode}))
        mission_ok = False
        while not self.stop_requested.is_set():
            self.bus.put(k.clock, encode(w.clock()))
            for v, obs in w.observe().items():
                self.bus.put(k.obs(v), encode(obs))
            if realtime:
                time.sleep(max(0.0, t_wall0 + (w.tick + 1) * period - time.monotonic()))
                self._check_presence()
                cmds = self._latest_cmds()
            else:
                cmds = self._wait_for_cmds(w.tick)
            events = w.command(cmds)
            truths, more = w.truth()
            for v, tr in truths.items():
                self.bus.put(k.truth(v), encode(tr))
            for ev in events + more + w.advance():
                self.publish_event(ev)
            self._drain()
            if progress is not None:
                progress(w.t, sc.sim.t_max)
            done, mission_ok = w.finished()
            if done:
                break
        if sc.kind == "mission" and mission_ok:
            self.publish_event(Event(tick=w.tick, t=w.t, kind="mission_complete", vessel=None, detail={}))
        final = encode(Event(tick=w.tick, t=w.t, kind="run_finished", vessel=None,
                             detail={"ok": mission_ok, "interrupted": self.stop_requested.is_set()}))
        self._last_payload = final
        self.bus.put(self.keys.events, final)
        # Our own messages come back through the subscription in order: once the last one is
        # back, everything published before it has been handed to the recorder.
        self._last_seen.wait(timeout=5.0)
        self._drain()
        return RunResult(w.tick, w.t, mission_ok, self.bad_messages, self.late_cmds, self.lost,
                         self.stop_requested.is_set())


def main(scenario: Scenario, scenario_text: str, run: str, out: Path, settings, progress=None,
         on_ready: Callable[[], None] | None = None) -> RunResult:
    """Run the world over Zenoh: wait for every agent's liveliness, run, record to ``out``."""
    import signal

    from fleet.bus import ZenohBus
    from fleet.transport import open_session
    from world.presence import ZenohPresence
    from world.recorder import Recorder

    keys = Keys(run)
    out.parent.mkdir(parents=True, exist_ok=True)
    with open_session(settings) as session, Recorder(out, run, scenario_text,
                                                     scenario.sim.dt_control) as rec:
        presence = ZenohPresence(session, keys)
        bus = ZenohBus(session)
        node = WorldNode(bus, scenario, run, presence, rec)
        stop = node.stop_requested
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
        token = session.liveliness().declare_token(keys.alive_world)
        try:
            if on_ready is not None:
                on_ready()
            if not presence.wait_for(set(scenario.ids), scenario.sim.startup_timeout, stop):
                missing = sorted(set(scenario.ids) - presence.alive())
                raise RuntimeError(f"agents not alive after {scenario.sim.startup_timeout:g} s: "
                                   f"{', '.join(missing)}")
            return node.run(progress)
        finally:
            token.undeclare()
            bus.close()
            presence.close()


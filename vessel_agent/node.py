"""The vessel agent process: observations in, commands, status and events out.

Transport-agnostic :class:`AgentNode` over a :class:`fleet.bus.Bus`; :func:`main` wires it to Zenoh
and declares the agent's liveliness token. Malformed observations are counted, reported as a
``bad_message`` event and dropped.
"""

from __future__ import annotations

import queue
import threading

from fleet.bus import Bus
from fleet.protocol import Event, Keys, Obs, ProtocolError, decode, encode
from fleet.scenario import Scenario
from vessel_agent.core import Agent

STOP = object()


class AgentNode:
    def __init__(self, bus: Bus, scenario: Scenario, run: str, vessel: str, synchronous: bool = False) -> None:
        self.bus, self.keys, self.vessel = bus, Keys(run), vessel
        self.agent = Agent(scenario, vessel)
        self.bad_messages = 0
        self.finished = threading.Event()
        self.synchronous = synchronous  # in-process: compute inside the bus callback
        self._obs: queue.SimpleQueue = queue.SimpleQueue()
        bus.subscribe(self.keys.obs(vessel), self._on_obs)
        bus.subscribe(self.keys.events, self._on_event)

    def _on_obs(self, key: str, payload: bytes) -> None:
        try:
            obs = decode(payload, Obs)
        except ProtocolError as exc:
            self.bad_messages += 1
            self.bus.put(self.keys.events, encode(Event(
                tick=0, t=0.0, kind="bad_message", vessel=self.vessel, detail={"key": key, "reason": str(exc)})))
            return
        if self.synchronous:
            self.handle(obs)
        else:
            self._obs.put(obs)

    def _on_event(self, key: str, payload: bytes) -> None:
        try:
            ev = decode(payload, Event)
        except ProtocolError:
            return  # the world counts malformed events; an agent only needs run_finished
        if ev.kind == "run_finished":
            self.finished.set()
            self._obs.put(STOP)

    def handle(self, obs: Obs) -> None:
        out = self.agent.step(obs)
        k = self.keys
        self.bus.put(k.status(self.vessel), encode(out.status))
        for ev in out.events:
            self.bus.put(k.events, encode(ev))
        self.bus.put(k.cmd(self.vessel), encode(out.cmd))

    def spin(self, stop: threading.Event) -> None:
        """Process observations until the run finishes or ``stop`` is set; always the newest one."""
        while not stop.is_set() and not self.finished.is_set():
            try:
                item = self._obs.get(timeout=0.2)
            except queue.Empty:
                continue
            while item is not STOP:  # realtime: skip to the newest observation
                try:
                    item = self._obs.get_nowait()
                except queue.Empty:
                    break
            if item is STOP:
                return
            self.handle(item)


def main(scenario: Scenario, run: str, vessel: str, settings) -> int:
    """Run one agent over Zenoh until the world announces the end of the run."""
    import signal

    from fleet.bus import ZenohBus
    from fleet.transport import open_session

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    with open_session(settings) as session:
        bus = ZenohBus(session)
        node = AgentNode(bus, scenario, run, vessel)
        token = session.liveliness().declare_token(Keys(run).alive_usv(vessel))
        try:
            node.spin(stop)
        finally:
            token.undeclare()
            bus.close()
    return 0

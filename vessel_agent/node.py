"""The vessel agent's shell: observations in, commands, status and events out.

Transport-agnostic :class:`AgentNode` over a :class:`fleet.bus.Bus`; :mod:`vessel_agent.process`
wires it to Zenoh. A malformed observation is counted, reported as a ``bad_message`` event on the
vessel's own events key (stamped with the last tick it knew) and dropped; no callback raises. It
answers ``fleet ps`` on ``fleet/<run>/ps/usv/<id>`` from its last observation and status.
"""

from __future__ import annotations

import os
import queue
import socket
import threading
import time
from typing import Callable

from fleet.bus import Bus
from fleet.protocol import Event, Keys, Obs, ProcessInfo, ProtocolError, Status, decode, encode
from fleet.scenario import Scenario
from vessel_agent.core import Agent

STOP = object()
POLL_S = 0.2  # s of wall time between checks of the stop request while no observation comes


class AgentNode:
    """``clock`` (wall time, s) only measures the uptime that ``fleet ps`` shows."""

    def __init__(self, bus: Bus, scenario: Scenario, run: str, vessel: str, synchronous: bool = False,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.bus, self.keys, self.vessel = bus, Keys(run), vessel
        self.agent = Agent(scenario, vessel)
        self.bad_messages = 0
        self.finished = threading.Event()
        self.synchronous = synchronous  # in-process: compute inside the bus callback
        self._obs: queue.SimpleQueue = queue.SimpleQueue()
        self._tick, self._t = 0, 0.0  # of the last good observation
        self._observed = False  # a good observation has come
        self._status: Status | None = None  # the last one it published
        self._clock, self._started = clock, clock()
        bus.subscribe(self.keys.obs(vessel), self._on_obs)
        bus.subscribe(self.keys.events, self._on_world_event)
        bus.serve(self.keys.ps_usv(vessel), lambda: encode(self.process_info()))

    def process_info(self) -> ProcessInfo:
        """This process for ``fleet ps``, from what it last observed and published (it never waits
        for a step in progress)."""
        status = self._status
        state = "finished" if self.finished.is_set() else "running" if self._observed else "waiting"
        return ProcessInfo(
            process=f"usv/{self.vessel}", run=self.keys.run, pid=os.getpid(), host=socket.gethostname()[:255],
            zid=self.bus.zid, state=state, uptime_s=max(0.0, self._clock() - self._started),
            tick=self._tick, t=self._t, bad_messages=self.bad_messages,
            scenario=None, mode=None, t_max=None, vessels=None, alive=None, lost=None, waiting_for=None,
            late_cmds=None, log=None,
            phase=status.phase if status else None, attempt=status.attempt if status else None,
            solve_ms=status.solve_ms if status else None, solver_ok=status.solver_ok if status else None)

    def _on_obs(self, key: str, payload: bytes) -> None:
        try:
            obs = decode(payload, Obs)
        except ProtocolError as exc:
            self._bad(key, str(exc))
            return
        except Exception as exc:  # a callback never raises
            self._bad(key, f"unreadable: {type(exc).__name__}: {exc}")
            return
        self._tick, self._t, self._observed = obs.tick, obs.t, True
        if self.synchronous:
            self.handle(obs)
        else:
            self._obs.put(obs)

    def _bad(self, key: str, reason: str) -> None:
        self.bad_messages += 1
        self._put_event(Event(tick=self._tick, t=self._t, kind="bad_message", vessel=self.vessel,
                              detail={"key": key[:200], "reason": reason[:500]}))

    def _on_world_event(self, key: str, payload: bytes) -> None:
        try:
            ev = decode(payload, Event)
        except Exception:
            return  # the world counts malformed events; an agent only needs run_finished
        if ev.kind == "run_finished":  # informative: the process ends when the world's token goes
            self.finished.set()

    def _put_event(self, ev: Event) -> None:
        self.bus.put(self.keys.vessel_events(self.vessel), encode(ev))

    def handle(self, obs: Obs) -> None:
        out = self.agent.step(obs)
        k = self.keys
        self._status = out.status
        self.bus.put(k.status(self.vessel), encode(out.status))
        for ev in out.events:
            self._put_event(ev)
        self.bus.put(k.cmd(self.vessel), encode(out.cmd))

    def spin(self, stop: threading.Event) -> None:
        """Process observations until ``stop`` is set (and :meth:`wake` called); always the newest one.

        A ``run_finished`` event does not end the loop: anyone could put one; the world's
        liveliness cannot be forged that way."""
        while not stop.is_set():
            try:
                item = self._obs.get(timeout=POLL_S)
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

    def wake(self) -> None:
        """Make :meth:`spin` look at its stop request now."""
        self._obs.put(STOP)

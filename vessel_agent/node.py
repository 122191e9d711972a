"""The vessel agent's shell: observations in, the brain's decisions out as commands, status, events.

Transport-agnostic :class:`AgentNode` over a :class:`fleet.bus.Bus`; :mod:`vessel_agent.process`
wires it to Zenoh. The shell is the same for every brain (:mod:`fleet.brain`): it steps the brain
once per observation and checks its decision (:func:`fleet.brain.checked_messages`). It acts only on what
the world's session sends (given its Zenoh id): an observation from any other session is a bad
message, and a ``run_finished`` from one is ignored. A bad message is counted, reported as a
``bad_message`` event on the vessel's own events key (stamped with the last tick it knew) and
dropped; no callback raises. A brain that raises, or decides what cannot be sent, sends nothing:
the shell reports a ``brain_error`` event (the traceback on stderr) and stops
(:attr:`AgentNode.failure`), so the world sees the vessel lost. It answers ``fleet ps`` on
``fleet/<run>/ps/usv/<id>`` from its last observation and status.
"""

from __future__ import annotations

import os
import queue
import socket
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Callable, Sequence

from fleet.brain import Brain, checked_messages
from fleet.brains import fleet_brains
from fleet.bus import Bus
from fleet.protocol import Cmd, Event, Keys, ObsRecord, ProcessInfo, ProtocolError, Status, decode, encode, obs_decoder
from fleet.scenario import Scenario

STOP = object()
POLL_S = 0.2  # s of wall time between checks of the stop request while no observation comes


def send(bus: Bus, status_key: str, events_key: str, cmd_key: str, cmd: Cmd, status: Status,
         events: Sequence[Event]) -> None:
    """Put a vessel's decision on the bus in an agent's order: its status, its events, then its command
    (the command last: the world steps once it has every command, and the status rides with it)."""
    bus.put(status_key, encode(status))
    for ev in events:
        bus.put(events_key, encode(ev))
    bus.put(cmd_key, encode(cmd))


class AgentNode:
    """Steps ``brain`` (named ``brain_name`` in ``fleet ps``) for vessel ``vessel`` of run ``run``.

    ``world`` is the Zenoh id of the world's session, the one it takes observations from (None: any,
    for tests that play the world by hand). ``clock`` (wall time, s) only measures the uptime that
    ``fleet ps`` shows; ``timer`` (s) the brain's compute time when it does not report its own.
    """

    def __init__(self, bus: Bus, run: str, vessel: str, brain: Brain, brain_name: str,
                 synchronous: bool = False, clock: Callable[[], float] = time.monotonic,
                 timer: Callable[[], float] = time.perf_counter, *, world: str | None = None) -> None:
        self.bus, self.keys, self.vessel, self.world = bus, Keys(run), vessel, world
        self.brain, self.brain_name = brain, brain_name
        self._thrust_max = brain.ctx.model.thrust_max
        # its sensors' readings typed as they are defined
        self._decode_obs = obs_decoder({name: s.reading for name, s in brain.ctx.sensors.items()})
        self._timer = timer
        self.failure: str | None = None  # the brain's error, once it failed (it is then stopped)
        self.bad_messages = 0
        self.finished = threading.Event()
        self.synchronous = synchronous  # in-process: compute inside the bus callback
        self._obs: queue.SimpleQueue = queue.SimpleQueue()
        self._tick, self._t = 0, 0.0  # of the last good observation
        self._observed = False  # a good observation has come
        self._status: Status | None = None  # the last one it published
        self._clock, self._started = clock, clock()
        # the keys it puts on every period, built once
        self._status_key, self._cmd_key = self.keys.status(vessel), self.keys.cmd(vessel)
        self._events_key = self.keys.vessel_events(vessel)
        bus.subscribe(self.keys.obs(vessel), self._on_obs)
        bus.subscribe(self.keys.events, self._on_world_event)
        bus.serve(self.keys.ps_usv(vessel), lambda: encode(self.process_info()))

    @classmethod
    def of(cls, bus: Bus, scenario: Scenario, run: str, vessel: str, synchronous: bool = False,
           beside: Path | None = None) -> "AgentNode":
        """The node of ``vessel`` with the brain its scenario names (``beside``: the scenario file's
        folder, for a brain named module:Class); BrainError if it cannot be found."""
        chosen = fleet_brains(scenario, beside)[vessel]
        return cls(bus, run, vessel, chosen.build(scenario, vessel), chosen.name, synchronous)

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
            solve_ms=status.solve_ms if status else None, solver_ok=status.solver_ok if status else None,
            brain=self.brain_name[:200])

    def _from_world(self, key: str, source: str | None) -> bool:
        """Whether a sample comes from the world's session; if not, it is a bad message."""
        if self.world is None or source == self.world:
            return True
        self._bad(key, f"from session {source or '(no source)'}, not the world's ({self.world})")
        return False

    def _on_obs(self, key: str, payload: bytes, source: str | None) -> None:
        if self.failure is not None or not self._from_world(key, source):
            return
        try:
            obs = self._decode_obs(payload)  # as strict as decode(payload, Obs), without pydantic objects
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

    def _on_world_event(self, key: str, payload: bytes, source: str | None) -> None:
        if self.world is not None and source != self.world:
            return  # another process's events (an agent's own are on its events key): not the world's word
        try:
            ev = decode(payload, Event)
        except Exception:
            return  # the world counts malformed events; an agent only needs run_finished
        if ev.kind == "run_finished":  # informative: the process ends when the world's token goes
            self.finished.set()

    def _put_event(self, ev: Event) -> None:
        self.bus.put(self._events_key, encode(ev))

    def handle(self, obs: ObsRecord) -> None:
        """Step the brain on one observation and send its decision: status, events, command."""
        if self.failure is not None:
            return
        t0 = self._timer()
        try:
            decision = self.brain.step(obs)
            cmd, status, events = checked_messages(decision, obs, self.vessel, self._thrust_max,
                                           (self._timer() - t0) * 1e3)
        except Exception as exc:  # whatever the brain does wrong stops this agent, nothing else
            self._brain_failed(obs, exc)
            return
        self._status = status
        send(self.bus, self._status_key, self._events_key, self._cmd_key, cmd, status, events)

    def _brain_failed(self, obs: ObsRecord, exc: Exception) -> None:
        """Report the brain's error (``brain_error``), its traceback on stderr, and stop."""
        message = " ".join(str(exc).split()) or type(exc).__name__
        self.failure = f"brain {self.brain_name} of vessel {self.vessel} failed at tick {obs.tick}: " \
                       f"{type(exc).__name__}: {message}"
        traceback.print_exception(exc, file=sys.stderr)
        self._put_event(Event(tick=obs.tick, t=obs.t, kind="brain_error", vessel=self.vessel,
                              detail={"brain": self.brain_name[:200], "error": type(exc).__name__,
                                      "message": message[:500]}))
        self.wake()

    def spin(self, stop: threading.Event) -> None:
        """Process observations until ``stop`` is set (and :meth:`wake` called); always the newest one.

        A ``run_finished`` event does not end the loop: anyone could put one; the world's
        liveliness cannot be forged that way."""
        while not stop.is_set() and self.failure is None:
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

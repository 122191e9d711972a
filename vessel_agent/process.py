"""The vessel agent process: Zenoh session, liveliness and signals around :class:`AgentNode`.

An agent is started from an :class:`AgentSpec` (plain data: the scenario as run, the run, the
vessel, how to reach the world), by ``fleet agent`` or forked by ``fleet run``
(:mod:`fleet.run.forkserver`). It finds and builds its vessel's brain (:mod:`fleet.brains`),
connects (retrying while the world's router starts), waits for the world's liveliness token, learns
the Zenoh id of the world's session (its ``fleet ps`` answer; the one it takes observations from),
and runs until the world's token disappears: at the end of the run, or within about a second when
the world dies (the router's link drops). A ``run_finished`` event does not end it. It exits early,
with status 1, when its brain fails. SIGINT, SIGTERM and SIGHUP stop it at every stage.
"""

from __future__ import annotations

import sys
import threading
from dataclasses import dataclass
from pathlib import Path

from fleet.brain import BrainError
from fleet.brains import fleet_brains
from fleet.net import processes
from fleet.net.presence import WORLD, ZenohPresence
from fleet.net.shell import stop_on_signals
from fleet.net.transport import ZenohSettings, connect_retrying, open_session
from fleet.net.zenoh_bus import ZenohBus
from fleet.protocol import Keys
from fleet.scenario import ScenarioError, parse_scenario
from fleet.task import TaskError
from vessel_agent.node import AgentNode

# After the world's token goes, its run_finished may still be on its way (a token is a control
# message and may overtake data on a slow link): wait this long for it before calling the world lost.
FINISH_GRACE_S = 1.0


class AgentError(RuntimeError):
    """The agent could not run to the end of the run; the message is one line."""


@dataclass(frozen=True)
class AgentSpec:
    """What an agent process runs: plain data, handed to a fork as it is (nothing re-read from disk)."""

    scenario_text: str  # the scenario's TOML as run (overrides applied)
    source: str  # where it came from (a built-in name or a path), for messages and the process title
    beside: str | None  # the scenario file's folder: a brain named module:Class may sit there
    run: str
    vessel: str
    settings: ZenohSettings
    quiet: bool = False

    @property
    def title(self) -> str:
        """The process's title, as the command line that runs it (``ps``, ``pgrep -f``)."""
        return f"fleet agent {self.source} {self.vessel} --run {self.run}"


def run(spec: AgentSpec) -> int:
    """Run an agent; its exit status (failures are one line on stderr, status 1)."""
    try:
        return main(spec)
    except AgentError as exc:
        print(f"error: {exc}", file=sys.stderr, flush=True)
        return 1


def _connect(settings: ZenohSettings, timeout_s: float, stop: threading.Event):
    """A session to the world's router, retried until ``timeout_s`` (None if stopped first)."""
    try:
        return connect_retrying(settings, timeout_s, stop)
    except RuntimeError as exc:
        raise AgentError(str(exc)) from None


def _sole_router(session) -> str | None:
    """The Zenoh id of the one router this client session is linked to: the world's, on one host."""
    routers = [str(z) for z in session.info.routers_zid()]
    return routers[0] if len(routers) == 1 else None


def main(spec: AgentSpec) -> int:
    """Run one agent over Zenoh until the run ends; 0 when it ended normally or was stopped."""
    run, vessel, settings, quiet = spec.run, spec.vessel, spec.settings, spec.quiet
    try:
        scenario = parse_scenario(spec.scenario_text, spec.source)
        chosen = fleet_brains(scenario, Path(spec.beside) if spec.beside else None)[vessel]
        brain = chosen.build(scenario, vessel)
    except (ScenarioError, BrainError, TaskError) as exc:
        raise AgentError(str(exc)) from None
    except Exception as exc:  # the brain's constructor is user code
        raise AgentError(f"brain {scenario.brain_of(vessel)[0]} of vessel {vessel}: cannot be built: "
                         f"{type(exc).__name__}: {exc}") from None
    keys = Keys(run)
    stop = threading.Event()
    stop_on_signals(stop)
    timeout = scenario.sim.startup_timeout
    where = ", ".join(settings.connect) or f"the endpoints of {settings.config_file}"
    if not quiet:
        print(f"agent {vessel}: connecting to {where} (run {run})", file=sys.stderr, flush=True)
    session = _connect(settings, timeout, stop) if settings.connect else open_session(settings)
    if session is None:
        return 0
    world_lost = threading.Event()
    with session, ZenohPresence(session, keys, watch=WORLD) as presence, ZenohBus(session) as bus:
        if not presence.wait_for({WORLD}, timeout, stop):
            if stop.is_set():
                return 0
            raise AgentError(f"no world of run {run!r} alive after {timeout:g} s")
        world = processes.world_zid(session, run) or _sole_router(session)
        if world is None:
            raise AgentError(f"the world of run {run!r} did not say who it is (its fleet ps answer)")
        # Lockstep: answer inside the sample's callback (no hand-off to another thread); realtime:
        # queue them and always compute on the newest. Subscribed before its token is declared: the
        # world's first observation after it comes to the node.
        node = AgentNode(bus, run, vessel, brain, chosen.name, synchronous=scenario.sim.mode == "lockstep",
                         world=world)
        token = session.liveliness().declare_token(keys.alive_usv(vessel, str(session.zid())))  # names its session
        try:

            def watch_world() -> None:
                if presence.wait_gone(WORLD, None, stop):
                    world_lost.set()
                    stop.set()
                    node.wake()

            threading.Thread(target=watch_world, name="watch-world", daemon=True).start()
            node.spin(stop)
            finished = node.finished.wait(FINISH_GRACE_S) if world_lost.is_set() else True
        finally:
            token.undeclare()
    if node.failure is not None:
        raise AgentError(node.failure)
    if not finished:
        raise AgentError(f"the world of run {run!r} is gone (its liveliness token vanished)")
    return 0

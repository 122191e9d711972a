"""The vessel agent process: Zenoh session, liveliness and signals around :class:`AgentNode`.

The agent lives as long as its world: it connects (retrying while the world's router starts), waits
for the world's liveliness token, runs, and exits when the world announces the end of the run or
when the world's token disappears (the world died: within about a second, when the router's link
drops). SIGINT, SIGTERM and SIGHUP stop it at every stage.
"""

from __future__ import annotations

import sys
import threading

from fleet.net.presence import WORLD, ZenohPresence
from fleet.net.shell import stop_on_signals
from fleet.net.transport import ZenohSettings, connect_retrying, open_session
from fleet.net.zenoh_bus import ZenohBus
from fleet.protocol import Keys
from fleet.scenario import Scenario
from vessel_agent.node import AgentNode

# After the world's token goes, its run_finished may still be on its way (a token is a control
# message and may overtake data on a slow link): wait this long for it before calling the world lost.
FINISH_GRACE_S = 1.0


class AgentError(RuntimeError):
    """The agent could not run to the end of the run; the message is one line."""


def _connect(settings: ZenohSettings, timeout_s: float, stop: threading.Event):
    """A session to the world's router, retried until ``timeout_s`` (None if stopped first)."""
    try:
        return connect_retrying(settings, timeout_s, stop)
    except RuntimeError as exc:
        raise AgentError(str(exc)) from None


def main(scenario: Scenario, run: str, vessel: str, settings: ZenohSettings, quiet: bool = False) -> int:
    """Run one agent over Zenoh until the run ends; 0 when it ended normally or was stopped."""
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
        # Lockstep: answer inside the sample's callback (no hand-off to another thread); realtime:
        # queue them and always compute on the newest.
        node = AgentNode(bus, scenario, run, vessel, synchronous=scenario.sim.mode == "lockstep")
        token = session.liveliness().declare_token(keys.alive_usv(vessel))
        try:
            if not presence.wait_for({WORLD}, timeout, stop):
                if stop.is_set():
                    return 0
                raise AgentError(f"no world of run {run!r} alive after {timeout:g} s")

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
    if not finished:
        raise AgentError(f"the world of run {run!r} is gone (its liveliness token vanished)")
    return 0

"""The world process: Zenoh session, liveliness, signals and the MCAP recorder around :class:`WorldNode`.

SIGINT and SIGTERM stop it at every stage: while it opens its session, while it waits for the agents
(the wait wakes up at once) and while it runs (the run ends after the tick in progress, and the log is
closed with its summary). Failures are raised as :class:`WorldError` with one line naming the cause.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Callable, Mapping, Sequence

from fleet.net import discovery
from fleet.net.presence import ZenohPresence
from fleet.net.shell import stop_on_signals
from fleet.net.transport import ZenohSettings, open_session
from fleet.net.zenoh_bus import ZenohBus
from fleet.protocol import Keys
from fleet.scenario import Scenario
from world.node import RunResult, WorldNode
from world.recorder import Recorder, RecorderError


class WorldError(RuntimeError):
    """The world could not run; the message is one line."""


def main(scenario: Scenario, scenario_text: str, run: str, out: Path, settings: ZenohSettings,
         progress: Callable[[float, float], None] | None = None, stop: threading.Event | None = None,
         exclude: Sequence[str] = (), compression: str = "zstd", brains: Mapping[str, dict] | None = None) -> RunResult:
    """Run the world over Zenoh: wait for every agent's liveliness, run, record to ``out``
    (with the recorder's ``exclude`` patterns and chunk ``compression``; ``brains``: what the log
    records of each vessel's brain)."""
    keys = Keys(run)
    stop = stop or threading.Event()
    stop_on_signals(stop)
    try:
        rec = Recorder(out, run, scenario_text, scenario.sim.dt_control, exclude=exclude, compression=compression,
                       brains=brains)
    except (OSError, RecorderError) as exc:
        raise WorldError(f"cannot write the log {out}: {getattr(exc, 'strerror', None) or exc}") from None
    with rec:
        try:
            session = open_session(settings)
        except RuntimeError as exc:
            raise WorldError(str(exc)) from None
        with session, ZenohPresence(session, keys) as presence, ZenohBus(session) as bus:
            node = WorldNode(bus, scenario, run, presence, rec, scenario_text=scenario_text, log=str(out))
            node.stop_requested = stop
            token = session.liveliness().declare_token(keys.alive_world)
            if settings.listen:  # tools find the run here (fleet/net/discovery.py)
                discovery.publish(discovery.RunRecord(
                    run, tuple(settings.listen), str(session.zid()), os.getpid(), scenario.name, str(out), time.time()))
            try:
                if not presence.wait_for(set(scenario.ids), scenario.sim.startup_timeout, stop):
                    if stop.is_set():
                        return RunResult(0, 0.0, False, 0, 0, interrupted=True, reason="interrupted")
                    missing = sorted(set(scenario.ids) - presence.alive())
                    raise WorldError(f"agents not alive after {scenario.sim.startup_timeout:g} s: "
                                     f"{', '.join(missing)}")
                try:
                    return node.run(progress)
                except RecorderError as exc:
                    raise WorldError(str(exc)) from None
            finally:
                if settings.listen:
                    discovery.withdraw(run)
                token.undeclare()

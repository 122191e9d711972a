"""The world process: Zenoh session, liveliness, signals and the MCAP recorder around :class:`WorldNode`.

SIGINT and SIGTERM stop it at every stage: while it opens its session, while it waits for the agents
(the wait wakes up at once) and while it runs (the run ends after the tick in progress, and the log is
closed with its summary). Its log is created when the run starts, so a world that never started
leaves none. Failures are raised as :class:`WorldError` with one line naming the cause.
"""

from __future__ import annotations

import os
import threading
import time
from pathlib import Path
from typing import Callable, Mapping, Sequence

from fleet.disturbances import Sea
from fleet.sensors import Suite
from fleet.net import discovery
from fleet.net.presence import ZenohPresence
from fleet.net.shell import stop_on_signals
from fleet.net.transport import ZenohSettings, open_listening
from fleet.net.zenoh_bus import ZenohBus
from fleet.protocol import VIZ_HZ, Keys
from fleet.scenario import Scenario
from world.node import RunResult, WorldNode
from fleet.tasks import ScenarioTask, task_of
from world.recorder import Recorder, RecorderError


class WorldError(RuntimeError):
    """The world could not run; the message is one line."""


def main(scenario: Scenario, scenario_text: str, run: str, out: Path, settings: ZenohSettings,
         progress: Callable[[float, float], None] | None = None, stop: threading.Event | None = None,
         exclude: Sequence[str] = (), compression: str = "zstd", viz_hz: float | None = VIZ_HZ,
         move_if_taken: bool = False,
         listening: Callable[[tuple[str, ...]], None] | None = None,
         brains: Mapping[str, dict] | None = None, task: ScenarioTask | None = None,
         sea: Sea | None = None, sensors: Suite | None = None) -> RunResult:
    """Run the world over Zenoh: wait for every agent's liveliness, run, record to ``out``
    (with the recorder's ``exclude`` patterns, chunk ``compression`` and drawing rate ``viz_hz``;
    ``brains``: what the log records of each vessel's brain; ``task``: the scenario's task, found,
    which it judges by and records; by default the scenario's own, built-in or registered; ``sea``
    and ``sensors``: its disturbances and sensors, found; by default the scenario's, built-in or
    registered).

    With ``move_if_taken`` the router moves to a free port when the first listening endpoint's is
    taken (:func:`fleet.net.transport.open_listening`); ``listening(endpoints)`` is told where it
    listens, once it does. The log is created when the run starts: a world that stops or fails
    before leaves none.
    """
    keys = Keys(run)
    stop = stop or threading.Event()
    stop_on_signals(stop)
    try:
        session, endpoints = open_listening(settings, move_if_taken)
    except RuntimeError as exc:
        raise WorldError(str(exc)) from None
    with session, ZenohPresence(session, keys) as presence, ZenohBus(session) as bus:
        task = task or task_of(scenario)
        node = WorldNode(bus, scenario, run, presence, scenario_text=scenario_text, log=str(out),
                         task=task.build(scenario), sea=sea, sensors=sensors, speaks_for=presence.speaks_for)
        presence.report_foreign(node.foreign_token)
        node.stop_requested = stop
        token = session.liveliness().declare_token(keys.alive_world)
        if endpoints:  # tools find the run here (fleet/net/discovery.py)
            discovery.publish(discovery.RunRecord(
                run, tuple(endpoints), str(session.zid()), os.getpid(), scenario.name, str(out), time.time()))
            if listening is not None:
                listening(endpoints)
        try:
            if not presence.wait_for(set(scenario.ids), scenario.sim.startup_timeout, stop):
                if stop.is_set():
                    return RunResult(0, 0.0, False, 0, 0, interrupted=True, reason="interrupted")
                missing = sorted(set(scenario.ids) - presence.alive())
                raise WorldError(f"agents not alive after {scenario.sim.startup_timeout:g} s: "
                                 f"{', '.join(missing)}")
            try:
                node.sink = Recorder(out, run, scenario_text, scenario.sim.dt_control, exclude=exclude,
                                     compression=compression, viz_hz=viz_hz, brains=brains, task=task.record())
            except (OSError, RecorderError) as exc:
                raise WorldError(f"cannot write the log {out}: {getattr(exc, 'strerror', None) or exc}") from None
            with node.sink:
                try:
                    return node.run(progress)
                except RecorderError as exc:
                    raise WorldError(str(exc)) from None
        finally:
            if endpoints:
                discovery.withdraw(run)
            token.undeclare()

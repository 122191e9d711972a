"""``fleet run``: start the world and one agent process per vessel over Zenoh, supervise, summarise.

The world opens a Zenoh router session listening on one loopback port (multicast scouting off, no
external router needed); every agent and the launcher connect to it. Ctrl-C stops every process;
the world still closes its MCAP file.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path

from fleet.protocol import Clock, Event, Keys, ProtocolError, decode
from fleet.scenario import Scenario
from fleet.transport import ZenohSettings, free_port, loopback_endpoint, open_session

DEFAULT_PORT = 7447


@dataclass(frozen=True)
class Launch:
    scenario_ref: str  # built-in name or path, as the processes load it
    scenario: Scenario
    run: str
    out: Path
    endpoint: str


def run_id(scenario: Scenario) -> str:
    return f"{scenario.name}-{datetime.now(timezone.utc).strftime('%Y%m%d-%H%M%S')}"


def pick_endpoint(port: int | None) -> str:
    """The given port, else the default one if it is free, else any free loopback port."""
    if port is None:
        import socket

        with socket.socket() as s:
            try:
                s.bind(("127.0.0.1", DEFAULT_PORT))
                port = DEFAULT_PORT
            except OSError:
                port = free_port()
    return loopback_endpoint(port)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "fleet", *args]


def spawn(launch: Launch, solver: str | None = None) -> tuple[subprocess.Popen, list[subprocess.Popen]]:
    """Start the world (router, listening) and the agents (connecting to it)."""
    common = ["--run", launch.run]
    if solver:
        common += ["--solver", solver]
    world = subprocess.Popen(_cli("world", launch.scenario_ref, *common, "--out", str(launch.out),
                                  "--listen", launch.endpoint, "--quiet"))
    agents = [subprocess.Popen(_cli("agent", launch.scenario_ref, v, *common, "--connect", launch.endpoint))
              for v in launch.scenario.ids]
    return world, agents


class Watcher:
    """Follows the run's clock and events from the launcher's own Zenoh session."""

    def __init__(self, launch: Launch) -> None:
        self.t = 0.0
        self.last_event = ""
        self.lock = threading.Lock()
        self.keys = Keys(launch.run)
        self.settings = ZenohSettings(connect=(launch.endpoint,), mode="client")

    def on_clock(self, sample) -> None:
        try:
            self.t = decode(sample.payload.to_bytes(), Clock).t
        except ProtocolError:
            pass

    def on_event(self, sample) -> None:
        try:
            ev = decode(sample.payload.to_bytes(), Event)
        except ProtocolError:
            return
        if ev.kind not in ("near_miss", "late_cmd"):
            with self.lock:
                self.last_event = f"{ev.t:6.1f} s  {ev.kind}" + (f" {ev.vessel}" if ev.vessel else "")


def supervise(launch: Launch, world: subprocess.Popen, agents: list[subprocess.Popen],
              show_progress: bool) -> int:
    """Wait for the world to exit while showing progress; then make sure every agent is gone."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    console = Console(stderr=True)
    watcher = Watcher(launch)
    t_max = launch.scenario.sim.t_max
    try:
        session = _connect_when_up(watcher.settings, world)
        subs = []
        if session is not None:
            subs = [session.declare_subscriber(watcher.keys.clock, watcher.on_clock),
                    session.declare_subscriber(watcher.keys.events, watcher.on_event)]
        try:
            with Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                          TextColumn("{task.fields[t]:7.1f} s sim"), TimeElapsedColumn(),
                          TextColumn("{task.fields[event]}"), console=console,
                          disable=not show_progress, transient=True) as bar:
                task = bar.add_task(launch.scenario.name, total=t_max, t=0.0, event="")
                while world.poll() is None:
                    with watcher.lock:
                        bar.update(task, completed=min(watcher.t, t_max), t=watcher.t, event=watcher.last_event)
                    crashed = [(v, a.returncode) for v, a in zip(launch.scenario.ids, agents)
                               if a.poll() not in (None, 0)]
                    if crashed:
                        v, rc = crashed[0]
                        console.print(f"agent {v} exited with status {rc}: stopping the world")
                        world.send_signal(signal.SIGINT)
                        _interrupt(world)
                        break
                    time.sleep(0.1)  # display refresh only
        finally:
            for s in subs:
                s.undeclare()
            if session is not None:
                session.close()
    except KeyboardInterrupt:
        console.print("interrupted: stopping the world and the agents …")
        _interrupt(world)
    code = world.wait()
    for a in agents:
        try:
            a.wait(timeout=10)
        except subprocess.TimeoutExpired:
            a.terminate()
            try:
                a.wait(timeout=5)
            except subprocess.TimeoutExpired:
                a.kill()
    return code


def _interrupt(world: subprocess.Popen) -> None:
    try:
        world.wait(timeout=15)
    except (subprocess.TimeoutExpired, KeyboardInterrupt):
        world.terminate()


def _connect_when_up(settings: ZenohSettings, world: subprocess.Popen):
    """A session to the world's router once it listens (None if the world exits first)."""
    deadline = time.monotonic() + 30
    while world.poll() is None and time.monotonic() < deadline:
        try:
            return open_session(settings)
        except RuntimeError:
            time.sleep(0.1)  # the router is still starting: retry the connection
    return None

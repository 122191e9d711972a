"""``fleet run``: start the world and one agent process per vessel over Zenoh, supervise, summarise.

The world opens a Zenoh router session listening on one loopback port (multicast scouting off, no
external router needed) — the default one, or a free one it binds itself if that is taken — and
prints where; the launcher reads it, and every agent, the view and the launcher connect there.
Unless ``insecure``, the router admits only the run's own users, each to its own keys: the launcher
makes the run's credentials first (:func:`fleet.net.security.for_run`), hands each process its own
(the world the router's, each agent its vessel's, the view and the launcher's watcher the
observer's) and removes them when the run is over. The launcher owns its children (docs/design.md,
"Lifecycle"):

- each child dies with the launcher, however the launcher dies (Linux parent-death signal);
- SIGINT, SIGTERM or SIGHUP to the launcher stop the world, which ends the run after the tick in
  progress and closes its log; the agents follow the world's liveliness; stopping is parallel;
- a crashed agent's vessel drifts and the run goes on (the world reports it ``vessel_lost``); with
  ``respawn`` the agent is started again, at most that many times per vessel and not more often
  than once per RESPAWN_INTERVAL_S; it rejoins (``vessel_rejoined``) with an empty ILC memory.

With ``cluster``, the agents run on a Dask cluster's workers, and the world on one of them with
``--world-on`` (:mod:`fleet.run.cluster`); the launcher sees them through the same calls.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

from fleet.net import security
from fleet.net.shell import STOP_SIGNALS, die_with_parent, safe_path, stop_handler
from fleet.net.transport import DEFAULT_ENDPOINT, ZenohSettings, open_session
from fleet.protocol import VIZ_HZ, Clock, Event, Keys, ProtocolError, decode
from fleet.run import forkserver
from fleet.run.cluster import (LOST, ClusterOptions, DaskPlacement, RemoteAgent, RemoteWorld, Share, WorldSpec,
                               inline, plan, reaching_address, shipped_files, world_log)
from fleet.run.forkserver import AgentProcess
from fleet.run.loading import Loaded
from fleet.scenario import Scenario
from fleet.view import connection_help
from vessel_agent.process import AgentSpec

# the world and the view are started, the agents forked; on a cluster, the agents (and perhaps the
# world) are its workers' (fleet.run.cluster)
Child = subprocess.Popen | AgentProcess | RemoteAgent | RemoteWorld

STOP_GRACE_S = 10.0  # s for the world to end its run and close its log after a stop request
KILL_GRACE_S = 3.0  # s for a process to exit after SIGTERM before SIGKILL
WATCH_CONNECT_S = 30.0  # s for the launcher to reach the world's router
POLL_S = 0.1  # s between looks at the children (and progress refreshes)
MEMORY_PER_VESSEL_MB = 60  # a forked agent's share of memory (PSS 17–35 MB measured), with margin
RESPAWN_INTERVAL_S = 1.0  # s: a crashing agent is started again at most this often
VIEW_READY_S = 30.0  # s for the live view to reach the router, subscribe and serve
WORLD_READY_S = 60.0  # s for the world to start and listen


def vessel_cap() -> int:
    """How many agent processes this machine can hold: available memory / memory per agent."""
    try:
        with open("/proc/meminfo") as f:
            info = {line.split(":")[0]: int(line.split()[1]) for line in f}
        available_mb = info["MemAvailable"] // 1024
    except (OSError, KeyError, ValueError):
        return 64
    return max(1, available_mb // MEMORY_PER_VESSEL_MB)


@dataclass(frozen=True)
class Launch:
    scenario_ref: str  # built-in name or path, as the world loads it (with loaded.sets)
    loaded: Loaded  # the scenario as run, its brains found
    run: str
    out: Path
    endpoint: str | None  # where the world listens; None: the default port, or a free one if it is taken
    respawn: int = 0  # times a crashed agent is started again, per vessel
    exclude: tuple[str, ...] = ()  # patterns of the channels the world does not record
    compression: str = "zstd"  # chunk compression of the log
    view: tuple[str, int] | None = None  # (host, port) of a live view started beside the fleet
    viz_hz: float = VIZ_HZ  # how often the log draws each vessel (0: at every message)
    insecure: bool = False  # an open router: any client of it may put on any key
    cluster: ClusterOptions | None = None  # the agents on a Dask cluster's workers (fleet.run.cluster)

    @property
    def scenario(self) -> Scenario:
        return self.loaded.scenario

    @property
    def external(self) -> tuple[str, ...]:
        """The vessels whose agents the user starts (``--external``)."""
        return self.loaded.external

    @property
    def credentials(self) -> security.RunCredentials | None:
        """Where the run's credentials are (:class:`Fleet` makes them); None when insecure."""
        return None if self.insecure else security.RunCredentials.of(self.run)

    @staticmethod
    def settings(endpoint: str, config: Path | None, **extra: str) -> ZenohSettings:
        """A client of the world's router at ``endpoint``, as the user of ``config`` (a file of
        :attr:`credentials`; None: no user, for an insecure run)."""
        return ZenohSettings(connect=(endpoint,), mode="client", extra=extra,
                             config_file=str(config) if config is not None else None)

    def agent_spec(self, vessel: str, endpoint: str) -> AgentSpec:
        """What vessel ``vessel``'s agent runs, its world's router at ``endpoint``."""
        loaded, creds = self.loaded, self.credentials
        return AgentSpec(loaded.text, loaded.source, str(loaded.beside) if loaded.beside else None, self.run,
                         vessel, self.settings(endpoint, creds and creds.vessel(vessel)), quiet=True)


def external_help(launch: Launch, vessel: str, endpoint: str) -> str:
    """What the user's process for vessel ``vessel`` needs to take part (docs/design.md, "An agent in
    any language")."""
    k, sc, creds = Keys(launch.run), launch.scenario, launch.credentials
    who = (f" as user {security.vessel_user(vessel)}, its Zenoh configuration {creds.vessel(vessel)} (password "
           f"inside; only its own keys)" if creds is not None else "")
    return (f"vessel {vessel} is external: start its agent now (within sim.startup_timeout = "
            f"{sc.sim.startup_timeout:g} s). Zenoh client of {endpoint}{who}, run {launch.run}: "
            f"declare the liveliness token {k.alive_usv(vessel)}/<your session's Zenoh id> (or without it, "
            f"unbound), subscribe to {k.obs(vessel)}, answer each "
            f"observation on {k.status(vessel)} then {k.cmd(vessel)} (events: {k.vessel_events(vessel)}); "
            f"the run ends when {k.alive_world} goes.")


@dataclass
class FleetEnding:
    """How the processes of a run ended."""

    world_code: int | None  # None: the world never exited by itself (it was killed)
    ended_by: str  # "world finished", "world exited with status N", "world killed by SIGKILL", "interrupted"
    crashed_agents: dict[str, Child] = field(default_factory=dict)  # vessel → its crashed process
    respawned: dict[str, int] = field(default_factory=dict)  # vessel → times started again
    view_exited: bool = False  # the live view stopped before the run (reported once)


def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "fleet", *args]


class Fleet:
    """The child processes of one run, and its credentials (made first, removed by :meth:`stop`)."""

    def __init__(self, launch: Launch) -> None:
        self.launch = launch
        self.world: subprocess.Popen | RemoteWorld | None = None
        self.agents: dict[str, AgentProcess] = {}
        self.view: subprocess.Popen | None = None
        self.view_url: str | None = None
        self.credentials = None
        self.placement: DaskPlacement | None = None
        self.shares: dict[str, list[str]] = {}  # worker → its vessels, on a cluster
        self.world_on: str | None = None  # the worker that runs the world (None: this host)
        if launch.cluster is not None:  # before anything starts: the cluster and its slots
            self.placement = DaskPlacement(launch.cluster.address, launch.run)
            try:
                workers = self.placement.workers()
                self.shares = plan(list(launch.loaded.brains), workers, launch.cluster.per_worker)
                if launch.cluster.world_on is not None:
                    self.world_on = self.placement.worker_named(launch.cluster.world_on, workers)
                self.files = shipped_files(launch.loaded.beside, launch.scenario.plugin_names())
            except BaseException:
                self.placement.close()
                raise
        if not launch.insecure:
            try:
                self.credentials = security.for_run(launch.scenario, launch.run, launch.endpoint or DEFAULT_ENDPOINT)
            except OSError as exc:  # FileExistsError included: the run id is another launcher's
                if self.placement is not None:
                    self.placement.close()
                raise RuntimeError(f"cannot make the run's credentials: {exc}") from None
        try:
            self._start()
        except BaseException:
            self.stop()  # whatever was started, and the credentials
            raise

    def _start(self) -> None:
        launch = self.launch
        scenario = [launch.scenario_ref, *(f"--set={s}" for s in launch.loaded.sets),
                    *(f"--external={v}" for v in launch.external)]
        recording = ["--compression", launch.compression, f"--viz-hz={launch.viz_hz:g}",
                     *(f"--exclude={p}" for p in launch.exclude)]
        if launch.loaded.brains and self.placement is None:  # every vessel may be left to --external
            try:
                forkserver.start()  # its imports and the world's side by side
            except OSError as exc:
                raise RuntimeError(f"cannot start the agent processes: {exc}") from None
        if self.world_on is not None:  # on a worker: the scenario as run goes with it, and the router's files
            creds = self.credentials
            spec = WorldSpec(launch.run, launch.loaded.text, self.files,
                             ("--run", launch.run, *(f"--external={v}" for v in launch.external), *recording),
                             launch.endpoint, None if creds is None else (creds.router.read_text(),
                                                                          creds.users.read_text()))
            self.world, self.endpoint = self.placement.start_world(self.world_on, spec, launch.out, WORLD_READY_S)
        else:
            default = (DEFAULT_ENDPOINT if launch.cluster is None
                       else f"tcp/{reaching_address(launch.cluster.address)}:7447")
            listen = ["--listen", launch.endpoint] if launch.endpoint else ["--listen", default, "--or-free-port"]
            router = ["--zenoh-config", str(self.credentials.router)] if self.credentials is not None else []
            self.world = self._spawn(_cli("world", *scenario, "--run", launch.run, "--out", str(launch.out), *listen,
                                          *router, *recording, "--quiet"), stdout=subprocess.PIPE)
            # where it listens: the first endpoint of the line it prints (it prints no more on the pipe)
            self.endpoint = self._ready_line(self.world, WORLD_READY_S, "the world").split()[0]
        if launch.view is not None:
            self._start_view(*launch.view)  # before the agents: the world ticks once they are all in
        if self.placement is not None:
            self._place()
        else:
            try:
                for v in launch.loaded.brains:
                    self.agents[v] = AgentProcess(launch.agent_spec(v, self.endpoint))
            except (OSError, EOFError) as exc:  # the fork server could not start, or fork failed
                raise RuntimeError(f"cannot start the agent processes: {exc}") from None
        self.started = {v: time.monotonic() for v in self.agents}

    @property
    def router(self) -> tuple[str, int]:
        """Where the world's router listens, as (host, port)."""
        return security.router_address(self.endpoint)

    def _place(self) -> None:
        """Each worker's share of the agents, every one checked and ready before any starts."""
        specs = {v: inline(self.launch.agent_spec(v, self.endpoint)) for v in self.launch.loaded.brains}
        self.placement.start({w: Share(tuple(specs[v] for v in vessels), self.files, self.router)
                              for w, vessels in self.shares.items()})
        self.agents = {v: RemoteAgent(self.placement, spec) for v, spec in specs.items()}

    def _start_view(self, host: str, port: int) -> None:
        """Start ``fleet view`` and wait for the address it prints once it draws."""
        launch, creds = self.launch, self.credentials
        observer = ["--zenoh-config", str(creds.observer)] if creds is not None else []
        self.view = self._spawn(
            _cli("view", "--run", launch.run, "--scenario", launch.scenario_ref, "--connect", self.endpoint,
                 *observer, "--view-host", host, "--view-port", str(port), "--quiet"), stdout=subprocess.PIPE)
        self.view_url = self._ready_line(self.view, VIEW_READY_S, "the live view")

    def _ready_line(self, child: subprocess.Popen, timeout_s: float, what: str) -> str:
        """The line ``child`` prints on its stdout once it is ready; if none comes within
        ``timeout_s``, RuntimeError (one line; what was started is stopped by the caller)."""
        line: list[str] = []
        reader = threading.Thread(target=lambda: line.append(child.stdout.readline()), daemon=True)
        reader.start()
        reader.join(timeout_s)
        if line and line[0].strip():
            return line[0].strip()
        try:
            code = child.wait(KILL_GRACE_S) if line else None  # it closed its stdout: it is exiting
        except subprocess.TimeoutExpired:
            code = None
        raise RuntimeError(f"{what} did not start" + (f" (exit status {code})" if code is not None
                                                      else f" within {timeout_s:g} s"))

    def respawn(self, vessel: str) -> None:
        spec = self.launch.agent_spec(vessel, self.endpoint)
        if self.placement is not None:
            self.placement.respawn(inline(spec), self.files, self.router)
            self.agents[vessel] = RemoteAgent(self.placement, spec)
        else:
            self.agents[vessel] = AgentProcess(spec)
        self.started[vessel] = time.monotonic()

    @staticmethod
    def _spawn(args: list[str], stdout: int | None = None) -> subprocess.Popen:
        with safe_path():  # a user's inspect.py beside them is not imported in the standard library's place
            return subprocess.Popen(args, preexec_fn=die_with_parent, stdin=subprocess.DEVNULL, stdout=stdout,
                                    text=True)

    def processes(self) -> list[Child]:
        return [*([self.world] if self.world is not None else []), *self.agents.values(),
                *([self.view] if self.view is not None else [])]

    def stop(self) -> None:
        """Ask the world to end the run (it closes its log), then everything else, in parallel; and
        remove the run's credentials."""
        if self.world is not None and self.world.poll() is None:
            self.world.send_signal(signal.SIGINT)
        _wait_all([self.world] if self.world is not None else [], STOP_GRACE_S)
        live = [p for p in self.processes() if p.poll() is None]
        for p in live:
            p.terminate()
        _wait_all(live, KILL_GRACE_S)
        for p in live:
            if p.poll() is None:
                p.kill()
        _wait_all(live, KILL_GRACE_S)
        if self.placement is not None:
            self.placement.close()
        if self.credentials is not None:
            self.credentials.remove()


def _wait_all(procs: list[Child], timeout_s: float) -> None:
    """Wait for all of ``procs`` to exit, up to ``timeout_s`` in total (not per process)."""
    deadline = time.monotonic() + timeout_s
    for p in procs:
        try:
            p.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass


class Watcher:
    """Follows the run's clock and events from the launcher's own Zenoh session, once the world's
    router takes it (tried at each look, for WATCH_CONNECT_S)."""

    def __init__(self, launch: Launch, endpoint: str) -> None:
        self.t = 0.0
        self.last_event = ""
        self.lock = threading.Lock()
        self.keys = Keys(launch.run)
        creds = launch.credentials
        self.settings = launch.settings(endpoint, creds and creds.observer,
                                        **{"connect/timeout_ms": "1000", "connect/exit_on_failure": "true"})
        self._deadline = time.monotonic() + WATCH_CONNECT_S
        self._session = None
        self._subs: list = []

    def look(self) -> None:
        """Connect and subscribe if not yet done and still in time."""
        if self._session is not None or time.monotonic() >= self._deadline:
            return
        try:
            self._session = open_session(self.settings)
        except RuntimeError:
            return  # the router is still starting: try again at the next look
        self._subs = [self._session.declare_subscriber(self.keys.clock, self.on_clock),
                      self._session.declare_subscriber(self.keys.events, self.on_event)]

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        if self._session is not None:
            self._session.close()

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
        if ev.kind not in ("near_miss", "late_cmd", "bad_message"):
            with self.lock:
                self.last_event = f"{ev.t:6.1f} s  {ev.kind}" + (f" {ev.vessel}" if ev.vessel else "")


def supervise(launch: Launch, show_progress: bool, say: Callable[[str], None],
              started: Callable[[str], None] = lambda endpoint: None) -> FleetEnding:
    """Start the fleet (``started(endpoint)`` once it is, with where the world listens), show
    progress until the world exits, and leave no process behind."""
    stop = threading.Event()
    on_signal = stop_handler(stop)
    previous = {sig: signal.signal(sig, on_signal) for sig in STOP_SIGNALS}
    try:
        fleet = Fleet(launch)
    except BaseException:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        raise
    started(fleet.endpoint)
    if fleet.world_on is not None:
        say(f"{fleet.placement.where(fleet.world_on)}: the world, its log there in {world_log(launch.run)}, "
            f"copied to {launch.out} when the run ends")
    for worker, vessels in fleet.shares.items():
        say(f"{fleet.placement.where(worker)}: agents {' '.join(vessels)}")
    if fleet.view_url is not None:
        say(connection_help(fleet.view_url))
    ending = FleetEnding(None, "world finished")
    watcher = Watcher(launch, fleet.endpoint)
    try:
        _follow(fleet, launch, watcher, ending, stop, show_progress, say)
        if stop.is_set():
            ending.ended_by = "interrupted"
            say("interrupted: stopping the world and the agents …")
    finally:
        watcher.close()
        fleet.stop()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    ending.world_code = code = fleet.world.returncode
    if ending.ended_by != "interrupted":
        if code is not None and code < 0:
            ending.ended_by = f"world killed by {signal.Signals(-code).name}"
        elif code not in (0, None):
            ending.ended_by = f"world exited with status {code}"
    return ending


def _follow(fleet: Fleet, launch: Launch, watcher: Watcher, ending: FleetEnding, stop: threading.Event,
            show_progress: bool, say: Callable[[str], None]) -> None:
    """Until the world exits or ``stop`` is set: the progress bar, the agents, the live view."""
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    t_max = launch.scenario.sim.t_max
    with Progress(TextColumn("[bold]{task.description}"), BarColumn(), TextColumn("{task.fields[t]:7.1f} s sim"),
                  TimeElapsedColumn(), TextColumn("{task.fields[event]}"), console=Console(stderr=True),
                  disable=not show_progress, transient=True) as bar:
        task = bar.add_task(launch.scenario.name, total=t_max, t=0.0, event="")
        while fleet.world.poll() is None and not stop.is_set():
            watcher.look()
            with watcher.lock:
                bar.update(task, completed=min(watcher.t, t_max), t=watcher.t, event=watcher.last_event)
            _look_after_agents(fleet, launch, ending, say)
            if fleet.view is not None and fleet.view.poll() is not None and not ending.view_exited:
                ending.view_exited = True
                say(f"the live view exited with status {fleet.view.returncode}; the run goes on")
            stop.wait(POLL_S)


def _look_after_agents(fleet: Fleet, launch: Launch, ending: FleetEnding, say: Callable[[str], None]) -> None:
    """A crashed agent's vessel drifts (the world reports it lost) and the run goes on; with
    ``respawn``, the agent is started again (a bounded number of times, at a bounded rate)."""
    if fleet.placement is not None:
        for line in fleet.placement.look():
            say(line)
    if fleet.world.poll() is not None:
        return  # the agents follow a world that has gone: not a crash of theirs
    for v, proc in fleet.agents.items():
        code = proc.poll()
        if code in (None, 0):
            continue
        if ending.crashed_agents.get(v) is not proc:
            ending.crashed_agents[v] = proc  # seen: reported once
            again = ending.respawned.get(v, 0) < launch.respawn
            how = "was lost with its worker" if code == LOST and fleet.placement else f"exited with status {code}"
            say(f"agent {v} {how}: its vessel drifts"
                + (", starting it again" if again else ", the run goes on"))
        if ending.respawned.get(v, 0) < launch.respawn and time.monotonic() - fleet.started[v] >= RESPAWN_INTERVAL_S:
            ending.respawned[v] = ending.respawned.get(v, 0) + 1
            fleet.respawn(v)

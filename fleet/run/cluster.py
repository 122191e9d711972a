"""A fleet's agents on a Dask cluster's workers (docs/design.md, "On a cluster").

``fleet run --cluster ADDRESS`` keeps the world, its router and the log on the launcher's host (or
runs them on a worker, ``--world-on``: :func:`serve_world`, seen as :class:`RemoteWorld`) and
places the agents across the workers of the Dask scheduler at ADDRESS: :func:`plan` says which
vessels each worker runs, and :class:`DaskPlacement` runs each worker's share as one long task.
The task starts one share process (:mod:`fleet.run.share`), which checks the share (its brains,
the world's router), says it is ready, and on the launcher's word forks the agents from its own
fork server. What crosses the cluster is plain data: each agent's spec with its Zenoh
configuration inline (its credentials), and the scenario's plug-in files.

The launcher alone decides. It sets the run's ``go`` once every share is ready; it hears each
agent's exit on the run's queue; it marks a worker's agents lost when the scheduler no longer lists
the worker. A share's task watches its own key: when the launcher cancels it, or the launcher's
client goes (however the launcher died), the scheduler lets the task go, and the task stops its
share process, which stops its agents. The agents also follow the world's liveliness, as on one
host. So nothing is left on any worker.

A placement is :class:`Placement`, the few calls :class:`fleet.run.launch.Fleet` makes; another
engine (Ray's actors, Slurm's job steps) fits beside this one with the same calls.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pickle
import queue
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import urlsplit

from fleet.net.security import write_private
from fleet.net.shell import die_with_parent, safe_path
from fleet.run.share import Share, write_files
from vessel_agent.process import AgentSpec

CONNECT_S = 10.0  # s to reach the scheduler
READY_S = 120.0  # s for every share to say it is ready (a worker imports the agents' packages)
LOOK_WORKERS_S = 1.0  # s between looks at the scheduler's workers
POLL_S = 0.1  # s between a task's looks at its share process and its own key
STOP_S = 10.0  # s for the shares to end their agents once stopped
LOST = -signal.SIGKILL  # the exit status of an agent lost with its worker
RESOURCE = "vessels"  # a worker's own resource: how many agents it takes (dask worker --resources vessels=N)
SHIP_MAX_BYTES = 16 * 2**20  # the plug-in files shipped with a share, at most


@dataclass(frozen=True)
class ClusterOptions:
    """``fleet run --cluster ADDRESS [--per-worker N] [--world-on WORKER]``."""

    address: str  # the Dask scheduler's
    per_worker: int | None = None  # agents per worker; None: the workers' own resources, or evenly
    world_on: str | None = None  # the worker (its address or its host) that runs the world; None: this host


@dataclass(frozen=True)
class WorldSpec:
    """What the world's worker runs: the scenario as run and its plug-in files, the world's own
    arguments (run, external vessels, recording), where it listens (None: its host's address, port
    7447 or a free one), and the router's configuration and users file (None: an open router)."""

    run: str
    scenario_text: str
    files: dict[str, str]
    args: tuple[str, ...]
    listen: str | None
    router: tuple[str, str] | None


class PlacementError(RuntimeError):
    """The agents cannot be placed; the message is one line."""


@dataclass(frozen=True)
class Worker:
    address: str  # the engine's own, e.g. tcp://10.0.0.5:40123
    host: str  # its host's name, as the worker reports it
    slots: int | None  # how many agents it takes by its own resources (None: it does not say)


def plan(vessels: list[str], workers: list[Worker], per_worker: int | None) -> dict[str, list[str]]:
    """Which vessels each worker runs: ``per_worker`` each (or a worker's own ``vessels`` resource;
    neither: as evenly as the workers take them), in blocks of consecutive vessels, workers in
    their address order. PlacementError when the slots are fewer than the vessels."""
    if not workers:
        raise PlacementError("the cluster has no workers")
    ordered = sorted(workers, key=lambda w: w.address)
    even = math.ceil(len(vessels) / len(ordered))
    slots = [per_worker if per_worker is not None else w.slots if w.slots is not None else even for w in ordered]
    if sum(slots) < len(vessels):
        how = (f"{len(ordered)} worker(s) × --per-worker {per_worker}" if per_worker is not None
               else f"the workers' '{RESOURCE}' resources ({' + '.join(map(str, slots))})")
        raise PlacementError(f"{len(vessels)} vessels, but {how} = {sum(slots)} slots")
    out: dict[str, list[str]] = {}
    rest = list(vessels)
    for w, n in zip(ordered, slots):
        if rest and n > 0:
            out[w.address], rest = rest[:n], rest[n:]
    return out


def reaching_address(scheduler: str) -> str:
    """This host's address on the way to ``scheduler``: where the workers reach the world's router."""
    parts = urlsplit(scheduler)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.connect((parts.hostname or "127.0.0.1", parts.port or 8786))  # no packet is sent
        return s.getsockname()[0]


def shipped_files(beside: Path | None, names: list[str]) -> dict[str, str]:
    """The files of the plug-ins named ``module:Class`` whose module sits beside the scenario (a
    module file, or a package's Python files), path relative to its folder → text."""
    if beside is None:
        return {}
    files: dict[str, str] = {}
    for module in sorted({n.partition(":")[0].split(".")[0] for n in names if ":" in n}):
        single, package = beside / f"{module}.py", beside / module
        paths = [single] if single.is_file() else sorted(package.rglob("*.py")) if package.is_dir() else []
        files |= {str(p.relative_to(beside)): p.read_text() for p in paths}
    if sum(len(t.encode()) for t in files.values()) > SHIP_MAX_BYTES:
        raise PlacementError(f"the plug-in files beside the scenario are over {SHIP_MAX_BYTES // 2**20} MB: "
                             f"install them on the workers instead")
    return files


def inline(spec: AgentSpec) -> AgentSpec:
    """``spec`` as another host runs it: its Zenoh configuration's file read into the spec."""
    s = spec.settings
    if s.config_file is None:
        return spec
    text = Path(s.config_file).read_text()
    return dataclasses.replace(spec, settings=dataclasses.replace(s, config_file=None, config_text=text))


class Placement(Protocol):
    """Where a run's agents run, as the launcher sees it (:class:`DaskPlacement` is one)."""

    def start(self, shares: Mapping[str, Share]) -> None:
        """Start each worker's share; every one ready, then the agents. PlacementError (one line)
        when a share cannot run; :meth:`close` then leaves nothing running."""

    def respawn(self, spec: AgentSpec, files: dict[str, str], router: tuple[str, int]) -> str:
        """Start one agent again, on the live worker with the fewest agents; its address."""

    def look(self) -> list[str]:
        """Take what the shares said; what the launcher says of it (a worker lost, with its agents)."""

    def exit_code(self, vessel: str) -> int | None:
        """The agent's exit status once it has ended (:data:`LOST` with its worker); None while it runs."""

    def wait(self, vessel: str, timeout_s: float) -> int | None:
        """Wait up to ``timeout_s`` for the agent's end; its exit status, or None."""

    def stop(self, vessel: str) -> None:
        """Stop the share that runs ``vessel`` (its other agents too: a share stops as one)."""

    def close(self) -> None:
        """Stop every share and wait for their ends (up to STOP_S); leave nothing on the workers."""


# -- the task on a worker ------------------------------------------------------------------------------

def _let_go(worker: Any, key: Any) -> bool:
    """Whether the scheduler has let this task go: the launcher cancelled it, or its client is gone.
    A running task is not told, so it looks at the worker's own record of it."""
    ts = worker.state.tasks.get(key)
    return ts is None or ts.state not in ("executing", "long-running")


def _long_running() -> tuple[Any, Any]:
    """This task's worker and key, the task taken out of the worker's pool of threads (it runs for
    the whole run: it must not hold a slot that another share, or a respawned agent's, waits for)."""
    from distributed import get_worker, secede

    worker = get_worker()
    key = worker.get_current_task()
    secede()
    return worker, key


def serve(share: Share, channel: str, number: int) -> dict[str, int]:
    """A worker's task: run ``share`` in a share process until its agents end or the task is let go;
    each line of it goes to the launcher on the run's queue, with the share's ``number``."""
    from distributed import Event, Queue

    worker, key = _long_running()
    out, go = Queue(channel), Event(f"{channel}-go")
    with safe_path():
        proc = subprocess.Popen([sys.executable, "-m", "fleet.run.share"], stdin=subprocess.PIPE,
                                stdout=subprocess.PIPE, preexec_fn=die_with_parent)
    proc.stdin.write(pickle.dumps(share))
    proc.stdin.flush()
    lines: queue.Queue[bytes | None] = queue.Queue()

    def read() -> None:
        for line in proc.stdout:
            lines.put(line)
        lines.put(None)

    threading.Thread(target=read, daemon=True).start()
    ready = told = False
    codes: dict[str, int] = {}
    while True:
        if _let_go(worker, key) and proc.poll() is None:
            proc.terminate()  # the share stops its agents, says their exits, and exits
        if ready and not told and go.is_set():
            told = True
            proc.stdin.write(b"go\n")
            proc.stdin.flush()
        try:
            line = lines.get(timeout=POLL_S)
        except queue.Empty:
            continue
        if line is None:
            break
        word, _, rest = line.decode().strip().partition(" ")
        if word == "ready":
            ready = True
        elif word == "exit":
            vessel, code = rest.split()
            codes[vessel] = int(code)
        out.put((word, number, rest))
    proc.wait()
    if proc.returncode not in (0, 2):  # 2: it said its problem
        out.put(("problem", number, f"its share process exited with status {proc.returncode}"))
    return codes


def world_log(run: str) -> Path:
    """Where a worker keeps the log of a run whose world it runs: its temporary folder's fleet-runs/."""
    return Path(tempfile.gettempdir()) / "fleet-runs" / f"{run}.mcap"


def serve_world(spec: WorldSpec, channel: str) -> tuple[int, bytes | None]:
    """A worker's task: run the world (``fleet world``), say where it listens on the run's queue, and
    end it (SIGINT: it ends the run and closes its log) when the launcher says stop or lets the task
    go. Its exit status and its log's bytes (the log stays on this host too)."""
    from distributed import Event, Queue

    worker, key = _long_running()
    out, stop = Queue(channel), Event(f"{channel}-stop-world")
    log = world_log(spec.run)
    log.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="fleet-world-") as tmp:
        folder = Path(tmp)
        write_files(folder, {**spec.files, "scenario.toml": spec.scenario_text})
        config = []
        if spec.router is not None:  # its users file where this host has it
            router = json.loads(spec.router[0])
            router["transport"]["auth"]["usrpwd"]["dictionary_file"] = str(write_private(folder / "users.txt", spec.router[1]))
            config = ["--zenoh-config", str(write_private(folder / "world.json5", json.dumps(router)))]
        listen = spec.listen or f"tcp/{urlsplit(worker.address).hostname}:7447"
        with safe_path():
            proc = subprocess.Popen([sys.executable, "-m", "fleet", "world", str(folder / "scenario.toml"), *spec.args,
                                     "--out", str(log), "--listen", listen, *([] if spec.listen else ["--or-free-port"]),
                                     *config, "--quiet"], stdout=subprocess.PIPE, stdin=subprocess.DEVNULL, text=True,
                                    preexec_fn=die_with_parent)
        line = proc.stdout.readline().strip()  # where it listens; nothing: it is exiting
        out.put(("world", None, line.split()[0] if line else f"exit {proc.wait()}"))
        asked = False
        while proc.poll() is None:
            if not asked and (_let_go(worker, key) or stop.is_set()):
                asked = True
                proc.send_signal(signal.SIGINT)
            try:
                proc.wait(POLL_S)
            except subprocess.TimeoutExpired:
                continue
        return proc.returncode, log.read_bytes() if log.exists() else None


def _worker_facts(dask_worker: Any) -> tuple[str, dict[str, float]]:
    """On a worker (``Client.run`` hands it over): its host's name and its resources."""
    return socket.gethostname(), dict(dask_worker.state.total_resources)


# -- the launcher's side ---------------------------------------------------------------------------

@dataclass
class _Running:
    """A share on its worker, as the launcher knows it: ready, and each of its agents' exit status."""

    worker: str
    vessels: tuple[str, ...]
    future: Any
    ready: bool = False
    codes: dict[str, int] = field(default_factory=dict)


class DaskPlacement:
    """The agents on the workers of a Dask scheduler (``tcp://host:8786``)."""

    def __init__(self, address: str, run: str) -> None:
        try:
            from distributed import Client, Event, Queue
        except ImportError:
            raise PlacementError("--cluster needs Dask: pip install 'usv-fleet[cluster]'") from None
        try:
            self.client = Client(address, timeout=f"{CONNECT_S:g}s", set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise PlacementError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        self.run, self.channel = run, f"fleet-{run}"
        self.queue = Queue(self.channel, client=self.client)
        self.go = Event(f"{self.channel}-go", client=self.client)
        self.stop_world = Event(f"{self.channel}-stop-world", client=self.client)
        self.shares: list[_Running] = []
        self.current: dict[str, _Running] = {}  # each vessel's latest share (a respawned agent's is new)
        self.problems: list[str] = []
        self.hosts: dict[str, str] = {}
        self.world_endpoint: str | None = None  # what a world on a worker said: where it listens
        self.world_future: Any = None
        self.went = False  # the shares were told to fork their agents
        self._looked = time.monotonic()

    def workers(self) -> list[Worker]:
        """The scheduler's workers now, with their hosts and their ``vessels`` resource."""
        facts = self.client.run(_worker_facts)
        self.hosts |= {a: host for a, (host, _) in facts.items()}
        return [Worker(a, host, int(res[RESOURCE]) if RESOURCE in res else None) for a, (host, res) in facts.items()]

    def where(self, worker: str) -> str:
        return f"worker {worker} on {self.hosts.get(worker, '?')}"

    def worker_named(self, name: str, workers: list[Worker]) -> str:
        """The worker ``name`` says: its address, or its host's name or address (the first of them)."""
        for w in sorted(workers, key=lambda w: w.address):
            if name in (w.address, w.host, urlsplit(w.address).hostname):
                return w.address
        raise PlacementError(f"--world-on {name}: no such worker; the workers are "
                             f"{', '.join(self.where(w.address) for w in workers) or 'none'}")

    def start_world(self, worker: str, spec: WorldSpec, out: Path, timeout_s: float) -> tuple["RemoteWorld", str]:
        """The world on ``worker``, and where its router listens once it does (RuntimeError, one
        line, if it does not within ``timeout_s``); its log is copied to ``out`` when it ends."""
        future = self.client.submit(serve_world, spec, self.channel, workers=[worker], allow_other_workers=False,
                                    pure=False, key=f"fleet-world-{self.run}")
        self.world_future = future
        world = RemoteWorld(self, future, out)
        deadline = time.monotonic() + timeout_s
        while self.world_endpoint is None:
            if time.monotonic() >= deadline or (future.done() and not self.queue.qsize()):
                world.kill()
                raise RuntimeError(f"the world did not start on {self.where(worker)} within {timeout_s:g} s")
            self._take(min(POLL_S * 10, max(0.0, deadline - time.monotonic())))
        if self.world_endpoint.startswith("exit "):
            raise RuntimeError(f"the world did not start on {self.where(worker)} "
                               f"(exit status {self.world_endpoint.split()[1]})")
        return world, self.world_endpoint

    def _submit(self, worker: str, share: Share) -> None:
        number = len(self.shares)
        future = self.client.submit(serve, share, self.channel, number, workers=[worker], allow_other_workers=False,
                                    pure=False, key=f"fleet-share-{self.run}-{number}")
        self.shares.append(running := _Running(worker, share.vessels, future))
        self.current |= dict.fromkeys(share.vessels, running)

    def start(self, shares: Mapping[str, Share]) -> None:
        for worker, share in shares.items():
            self._submit(worker, share)
        deadline = time.monotonic() + READY_S
        while not all(s.ready for s in self.shares):
            self._take(max(0.0, deadline - time.monotonic()))
            if self.problems:
                raise PlacementError(self.problems[0])
            if time.monotonic() >= deadline:
                late = [self.where(s.worker) for s in self.shares if not s.ready]
                raise PlacementError(f"{', '.join(late)}: not ready within {READY_S:g} s")
        self.go.set()
        self.went = True

    def respawn(self, spec: AgentSpec, files: dict[str, str], router: tuple[str, int]) -> str:
        load = dict.fromkeys(self.client.scheduler_info(n_workers=-1)["workers"], 0)
        for v, s in self.current.items():
            if s.worker in load and v not in s.codes:
                load[s.worker] += 1
        if not load:
            raise PlacementError("the cluster has no workers left")
        worker = min(sorted(load), key=load.__getitem__)
        self._submit(worker, Share((spec,), files, router))
        return worker

    def _take(self, timeout_s: float) -> bool:
        """Take one message of the shares, waiting up to ``timeout_s``; False if none came."""
        try:
            word, number, rest = self.queue.get(timeout=timeout_s)
        except TimeoutError:
            return False
        if word == "ready":
            self.shares[number].ready = True
        elif word == "exit":
            vessel, code = rest.split()
            self.shares[number].codes[vessel] = int(code)
        elif word == "problem":
            self.problems.append(f"{self.where(self.shares[number].worker)}: {rest}")
        elif word == "world":
            self.world_endpoint = rest
        return True

    def look(self) -> list[str]:
        while self.queue.qsize():
            self._take(0.0)
        said, self.problems = self.problems, []
        if time.monotonic() - self._looked < LOOK_WORKERS_S:
            return said
        self._looked = time.monotonic()
        live = set(self.client.scheduler_info(n_workers=-1)["workers"])
        for s in self.shares:
            gone = [v for v in s.vessels if v not in s.codes]
            if s.worker not in live and gone:
                said.append(f"{self.where(s.worker)} lost, and its agents with it: {', '.join(gone)}")
                s.codes |= dict.fromkeys(gone, LOST)
                s.future.cancel()
        return said

    def exit_code(self, vessel: str) -> int | None:
        return self.current[vessel].codes.get(vessel)

    def wait(self, vessel: str, timeout_s: float) -> int | None:
        deadline = time.monotonic() + timeout_s
        while self.exit_code(vessel) is None and time.monotonic() < deadline:
            if not self._take(min(LOOK_WORKERS_S, max(0.0, deadline - time.monotonic()))):
                self.look()
        return self.exit_code(vessel)

    def stop(self, vessel: str) -> None:
        self.current[vessel].future.cancel()

    def close(self) -> None:
        for s in self.shares:
            s.future.cancel()
        if self.world_future is not None:
            self.world_future.cancel()
        deadline = time.monotonic() + STOP_S
        for v, s in sorted(self.current.items()):
            if s.ready and self.went:  # its agent was forked
                self.wait(v, max(0.0, deadline - time.monotonic()))
        self.client.close()


class RemoteAgent:
    """An agent on a worker, seen through the part of ``subprocess.Popen`` the launcher uses."""

    pid = None

    def __init__(self, placement: Placement, spec: AgentSpec) -> None:
        self.placement, self.vessel = placement, spec.vessel
        self.args = spec.title.split(" ")

    @property
    def returncode(self) -> int | None:
        return self.placement.exit_code(self.vessel)

    def poll(self) -> int | None:
        return self.placement.exit_code(self.vessel)

    def wait(self, timeout: float | None = None) -> int:
        code = self.placement.wait(self.vessel, STOP_S if timeout is None else timeout)
        if code is None:
            raise subprocess.TimeoutExpired(self.args, timeout)
        return code

    def send_signal(self, sig: int) -> None:
        self.placement.stop(self.vessel)

    def terminate(self) -> None:
        self.placement.stop(self.vessel)

    def kill(self) -> None:
        self.placement.stop(self.vessel)


class RemoteWorld:
    """The world on a worker, seen through the part of ``subprocess.Popen`` the launcher uses; when
    it has ended, its log is written to ``out`` (a copy: the worker keeps its own)."""

    args = ["fleet", "world"]
    pid = None

    def __init__(self, placement: DaskPlacement, future: Any, out: Path) -> None:
        self.placement, self.future, self.out = placement, future, out
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None and self.future.done():
            try:
                code, log = self.future.result()
            except Exception:  # its worker was lost, or the task cancelled: killed, as far as anyone knows
                code, log = LOST, None
            if log is not None:
                self.out.parent.mkdir(parents=True, exist_ok=True)
                self.out.write_bytes(log)
            self.returncode = code
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        try:
            self.future.result(timeout=STOP_S if timeout is None else timeout)
        except TimeoutError:
            raise subprocess.TimeoutExpired(self.args, timeout) from None
        except Exception:  # lost or cancelled: poll() says so
            pass
        return self.poll()

    def send_signal(self, sig: int) -> None:
        """Any signal asks the world to end its run (SIGINT: it closes its log)."""
        self.placement.stop_world.set()

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.future.cancel()

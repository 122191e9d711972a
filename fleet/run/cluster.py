"""A fleet's agents on a Dask cluster's workers (docs/design.md, "On a cluster").

``fleet run --cluster ADDRESS`` keeps the world, its router and the log on the launcher's host and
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
import math
import pickle
import queue
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol
from urllib.parse import urlsplit

from fleet.net.shell import die_with_parent, safe_path
from fleet.run.share import Share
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
    """``fleet run --cluster ADDRESS [--per-worker N]``."""

    address: str  # the Dask scheduler's
    per_worker: int | None = None  # agents per worker; None: the workers' own resources, or evenly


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
    return ts is None or ts.state != "executing"


def serve(share: Share, channel: str) -> dict[str, int]:
    """A worker's task: run ``share`` in a share process until its agents end or the task is let go;
    each line of it goes to the launcher on the run's queue, with the worker's address."""
    from distributed import Event, Queue, get_worker

    worker = get_worker()
    key, here = worker.get_current_task(), worker.address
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
        out.put((word, here, rest))
    proc.wait()
    if proc.returncode not in (0, 2):  # 2: it said its problem
        out.put(("problem", here, f"its share process exited with status {proc.returncode}"))
    return codes


def _worker_facts(dask_worker: Any) -> tuple[str, dict[str, float]]:
    """On a worker (``Client.run`` hands it over): its host's name and its resources."""
    return socket.gethostname(), dict(dask_worker.state.total_resources)


# -- the launcher's side ---------------------------------------------------------------------------

@dataclass
class _Running:
    worker: str
    vessels: tuple[str, ...]
    future: Any
    ready: bool = False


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
        self.codes: dict[str, int] = {}
        self.shares: list[_Running] = []
        self.problems: list[str] = []
        self.hosts: dict[str, str] = {}
        self._looked = time.monotonic()

    def workers(self) -> list[Worker]:
        """The scheduler's workers now, with their hosts and their ``vessels`` resource."""
        facts = self.client.run(_worker_facts)
        self.hosts |= {a: host for a, (host, _) in facts.items()}
        return [Worker(a, host, int(res[RESOURCE]) if RESOURCE in res else None) for a, (host, res) in facts.items()]

    def where(self, worker: str) -> str:
        return f"worker {worker} on {self.hosts.get(worker, '?')}"

    def _submit(self, worker: str, share: Share) -> None:
        future = self.client.submit(serve, share, self.channel, workers=[worker], allow_other_workers=False,
                                    pure=False, key=f"fleet-share-{self.run}-{len(self.shares)}")
        self.shares.append(_Running(worker, share.vessels, future))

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

    def respawn(self, spec: AgentSpec, files: dict[str, str], router: tuple[str, int]) -> str:
        load = {w.address: 0 for w in self.workers()}
        for s in self.shares:
            if s.worker in load:
                load[s.worker] += sum(1 for v in s.vessels if v not in self.codes)
        if not load:
            raise PlacementError("the cluster has no workers left")
        worker = min(sorted(load), key=load.__getitem__)
        self.codes.pop(spec.vessel, None)
        self._submit(worker, Share((spec,), files, router))
        return worker

    def _take(self, timeout_s: float) -> bool:
        """Take one message of the shares, waiting up to ``timeout_s``; False if none came."""
        try:
            word, worker, rest = self.queue.get(timeout=timeout_s)
        except TimeoutError:
            return False
        if word == "ready":
            s = next((s for s in self.shares if s.worker == worker and not s.ready), None)
            if s is not None:
                s.ready = True
        elif word == "exit":
            vessel, code = rest.split()
            self.codes[vessel] = int(code)
        elif word == "problem":
            self.problems.append(f"{self.where(worker)}: {rest}")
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
            gone = [v for v in s.vessels if v not in self.codes]
            if s.worker not in live and gone:
                said.append(f"{self.where(s.worker)} lost, and its agents with it: {', '.join(gone)}")
                self.codes |= {v: LOST for v in gone}
                s.future.cancel()
        return said

    def exit_code(self, vessel: str) -> int | None:
        return self.codes.get(vessel)

    def wait(self, vessel: str, timeout_s: float) -> int | None:
        deadline = time.monotonic() + timeout_s
        while vessel not in self.codes and time.monotonic() < deadline:
            if not self._take(min(LOOK_WORKERS_S, max(0.0, deadline - time.monotonic()))):
                self.look()
        return self.codes.get(vessel)

    def stop(self, vessel: str) -> None:
        for s in self.shares:
            if vessel in s.vessels:
                s.future.cancel()

    def close(self) -> None:
        for s in self.shares:
            s.future.cancel()
        deadline = time.monotonic() + STOP_S
        for v in sorted({v for s in self.shares for v in s.vessels}):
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

"""What the tests of real runs share: the command line, a client of a world's router, a tap on a run,
the processes below a process.

A client connects on loopback (multicast scouting off) once the router listens, and the tests wait
on what it hears — liveliness, samples, process exit — never on fixed sleeps.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time

from fleet.net import security
from fleet.net.transport import ZenohSettings, open_session
from fleet.protocol import Clock, Event, Keys, decode

FLEET = [sys.executable, "-m", "fleet"]


def connect(endpoint: str, process: subprocess.Popen, timeout: float = 30.0, *, observer_of: str | None = None):
    """A client session to the router at ``endpoint`` of ``process`` (a world or a launcher), once it
    accepts connections; ``observer_of``: as the observer of that run, which `fleet run` secured
    (the credentials its launcher made, found as the tools find them)."""
    deadline = time.monotonic() + timeout
    config = None
    while time.monotonic() < deadline:
        assert process.poll() is None, "the process exited before accepting connections"
        if observer_of is not None and config is None:
            config = security.observer_config(observer_of)
            if config is None:
                continue  # the launcher has not made them yet
        try:
            return open_session(ZenohSettings(connect=(endpoint,), mode="client", config_file=config))
        except RuntimeError:
            continue  # the router is not listening yet: the failed attempt itself took time
    raise TimeoutError(f"no router at {endpoint}")


class Tap:
    """An independent subscriber on fleet/<run>/** that keeps every sample."""

    def __init__(self, session, run: str) -> None:
        self.samples: list[tuple[str, bytes]] = []
        self.lock = threading.Lock()
        self.first_clock = threading.Event()
        self.finished = threading.Event()
        keys = Keys(run)
        self._sub = session.declare_subscriber(keys.all, self._on_sample)

    def _on_sample(self, sample) -> None:
        key, payload = str(sample.key_expr), sample.payload.to_bytes()
        with self.lock:
            self.samples.append((key, payload))
        if key.endswith("/clock"):
            self.first_clock.set()
        if key.endswith("/events"):
            try:
                if decode(payload, Event).kind == "run_finished":
                    self.finished.set()
            except ValueError:
                pass

    def close(self) -> None:
        self._sub.undeclare()


def pids_of(run: str) -> list[int]:
    """Processes whose command line names the run (the world and the agents are started, or titled,
    with --run <run>; a cluster's agents are not the launcher's descendants)."""
    ps = subprocess.run(["pgrep", "-f", "--", f"--run {run}( |$)"], capture_output=True, text=True)
    return [int(p) for p in ps.stdout.split()]


def descendants(pid: int) -> list[int]:
    """Every process below ``pid`` now (a launcher's world, fork server and agents; a sweep's pool)."""
    children = subprocess.run(["pgrep", "-P", str(pid)], capture_output=True, text=True).stdout.split()
    return [p for child in map(int, children) for p in (child, *descendants(child))]


def running(pid: int) -> bool:
    """Whether ``pid`` is a process that has not exited (an exited one may wait as a zombie until
    the process that adopted it, here PID 1, reaps it)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def all_gone(pids: list[int], bound_s: float) -> float:
    """Seconds until none of ``pids`` runs any more; fails after ``bound_s``. It polls /proc: there
    is no event to wait on for another process's exit."""
    t0 = time.monotonic()
    while left := [p for p in pids if running(p)]:
        assert time.monotonic() - t0 < bound_s, f"still running: {left}"
        time.sleep(0.02)
    return time.monotonic() - t0


class Clocked:
    """A client of the run's router that signals when the world's clock reaches ``tick``, and keeps
    the world's events as they come."""

    def __init__(self, endpoint: str, run: str, tick: int, alive: subprocess.Popen, *, secured: bool = True) -> None:
        self.reached = threading.Event()
        self.events: list[Event] = []
        self._heard = threading.Condition()
        # a `fleet run` is secured: as its observer; a `fleet world` by hand is open
        self.session = connect(endpoint, alive, 60, observer_of=run if secured else None)
        keys = Keys(run)
        self._subs = [self.session.declare_subscriber(keys.clock, self._on_clock(tick)),
                      self.session.declare_subscriber(keys.events, self._on_event)]

    def _on_clock(self, tick: int):
        def on(sample) -> None:
            if decode(sample.payload.to_bytes(), Clock).tick >= tick:
                self.reached.set()
        return on

    def _on_event(self, sample) -> None:
        with self._heard:
            self.events.append(decode(sample.payload.to_bytes(), Event))
            self._heard.notify_all()

    def wait_for(self, kind: str, count: int, timeout: float) -> bool:
        """Whether ``count`` events of ``kind`` were heard within ``timeout`` s (woken by each event)."""
        with self._heard:
            return self._heard.wait_for(lambda: sum(e.kind == kind for e in self.events) >= count, timeout)

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()

"""What the tests of real runs share: the command line, a client of a world's router, a tap on a run.

A client connects on loopback (multicast scouting off) once the router listens, and the tests wait
on what it hears — liveliness, samples, process exit — never on fixed sleeps.
"""

from __future__ import annotations

import subprocess
import sys
import threading
import time

from fleet.net.transport import ZenohSettings, open_session
from fleet.protocol import Event, Keys, decode

FLEET = [sys.executable, "-m", "fleet"]


def connect(endpoint: str, process: subprocess.Popen, timeout: float = 30.0):
    """A client session to the router at ``endpoint`` of ``process`` (a world or a launcher), once it
    accepts connections."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert process.poll() is None, "the process exited before accepting connections"
        try:
            return open_session(ZenohSettings(connect=(endpoint,), mode="client"))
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

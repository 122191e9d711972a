"""Who is alive, from the processes' Zenoh liveliness tokens (``fleet/<run>/alive/...``).

The world watches the agents' tokens (``alive/usv/<id>``: a vanished token is a lost vessel); an
agent watches the world's (``alive/world``: a vanished world ends the agent). A token disappears
when its process undeclares it or dies, since the router drops the dead process's link. A token
says nothing of who declared it, and tokens on one key are one to their watcher; so the world also
watches the sessions themselves (:meth:`ZenohPresence.session_gone`): the link of each process to
its router.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Literal

import zenoh

from fleet.protocol import Keys, parse_alive_key

WORLD = "world"
WAKE_S = 0.1  # s: waits wake up this often to see a stop request set by a signal handler


class ZenohPresence:
    """The live set of one kind of process: vessel ids (``watch="usv"``) or ``{"world"}``."""

    def __init__(self, session: zenoh.Session, keys: Keys, watch: Literal["usv", "world"] = "usv") -> None:
        self._alive: set[str] = set()
        self._cond = threading.Condition()
        expr = keys.alive_usv("*") if watch == "usv" else keys.alive_world
        self._sub = session.liveliness().declare_subscriber(expr, self._on_token, history=True)
        self._left: set[str] = set()  # Zenoh ids of the sessions whose link to this one has closed
        self._links = session.info.declare_transport_events_listener(self._on_transport, history=True) \
            if watch == "usv" else None

    def _on_transport(self, event: zenoh.TransportEvent) -> None:
        zid = str(event.transport.zid)
        with self._cond:
            if event.kind == zenoh.SampleKind.DELETE:
                self._left.add(zid)
            else:
                self._left.discard(zid)

    def session_gone(self, zid: str) -> bool:
        """Whether the session with Zenoh id ``zid`` was linked to this one and its link has closed."""
        with self._cond:
            return zid in self._left

    def _on_token(self, sample: zenoh.Sample) -> None:
        parsed = parse_alive_key(str(sample.key_expr))
        if parsed is None:
            return
        who = WORLD if parsed.vessel is None else parsed.vessel
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(who)
            else:
                self._alive.discard(who)
            self._cond.notify_all()

    def alive(self) -> set[str]:
        with self._cond:
            return set(self._alive)

    def wait_for(self, ids: set[str], timeout: float, stop: threading.Event) -> bool:
        """Wait until every one of ``ids`` is alive; False on the timeout or a stop request."""
        return self._wait(lambda: ids <= self._alive, timeout, stop)

    def wait_gone(self, who: str, timeout: float | None, stop: threading.Event) -> bool:
        """Wait until ``who`` is no longer alive; False on the timeout or a stop request."""
        return self._wait(lambda: who not in self._alive, timeout, stop)

    def _wait(self, done: Callable[[], bool], timeout: float | None, stop: threading.Event) -> bool:
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cond:
            while not done():
                left = WAKE_S if deadline is None else min(WAKE_S, deadline - time.monotonic())
                if stop.is_set() or left <= 0:
                    return False
                self._cond.wait(left)
        return not stop.is_set()

    def close(self) -> None:
        self._sub.undeclare()
        if self._links is not None:
            self._links.undeclare()

    def __enter__(self) -> "ZenohPresence":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

"""Who is alive, from the processes' Zenoh liveliness tokens (``fleet/<run>/alive/...``).

The world watches the agents' tokens (``alive/usv/<id>``: a vanished token is a lost vessel); an
agent watches the world's (``alive/world``: a vanished world ends the agent). A token disappears
when its process undeclares it or dies, since the router drops the dead process's link.

A token says nothing of who declared it, and tokens on one key are one to their watcher, so an
agent's token names its session: ``alive/usv/<id>/<its Zenoh id>``. The first token of a vessel
binds the vessel's keys to the session it names (:meth:`ZenohPresence.speaks_for`), until that token
goes or that session's link closes (the world watches the links too); what that session put before
is still its own, and the next token declared takes the vessel over, as a restarted agent's.
Another session's token while the vessel is bound is foreign: it is reported
(:meth:`ZenohPresence.report_foreign`), never counts, and never takes over. A token that names no
session (``alive/usv/<id>``, a process of another kind) binds the vessel to no session: any message
on its keys may speak for it.
"""

from __future__ import annotations

import threading
import time
from typing import Callable, Literal

import zenoh

from fleet.protocol import Keys, parse_alive_key

WORLD = "world"
WAKE_S = 0.1  # s: waits wake up this often to see a stop request set by a signal handler
UNNAMED = ""  # the session of a token that names none


class ZenohPresence:
    """The live set of one kind of process: vessel ids (``watch="usv"``) or ``{"world"}``."""

    def __init__(self, session: zenoh.Session, keys: Keys, watch: Literal["usv", "world"] = "usv") -> None:
        self._bound: dict[str, str] = {}  # who → the session of the token that keeps it alive
        self._last: dict[str, str] = {}  # who → the session bound last, while none is
        self._reported: list[tuple[str, str]] = []  # (key, why) of foreign tokens not yet reported
        self._report: Callable[[str, str], None] | None = None
        self._cond = threading.Condition()
        expr = f"{keys.alive_usv('*')}/**" if watch == "usv" else keys.alive_world
        self._sub = session.liveliness().declare_subscriber(expr, self._on_token, history=True)
        self._links = session.info.declare_transport_events_listener(self._on_link, history=False) \
            if watch == "usv" else None

    def _on_token(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        parsed = parse_alive_key(key)
        if parsed is None:
            return
        who, by = WORLD if parsed.vessel is None else parsed.vessel, parsed.session or UNNAMED
        with self._cond:
            bound = self._bound.get(who)
            if sample.kind == zenoh.SampleKind.PUT:
                if bound is None:
                    self._bound[who] = by
                elif bound != by:
                    self._reported.append((key, f"a token of vessel {who} from session {by or '(unnamed)'}, "
                                                f"while {bound or 'an unnamed session'} speaks for it"))
            elif bound == by:
                self._last[who] = self._bound.pop(who)
            self._cond.notify_all()
        self._flush()

    def _on_link(self, event: zenoh.TransportEvent) -> None:
        """A session whose link closed speaks for nothing any more, whatever tokens remain."""
        if event.kind != zenoh.SampleKind.DELETE:
            return
        zid = str(event.transport.zid)
        with self._cond:
            for who in [w for w, by in self._bound.items() if by == zid]:
                self._last[who] = self._bound.pop(who)
            self._cond.notify_all()

    def report_foreign(self, report: Callable[[str, str], None]) -> None:
        """Call ``report(key, why)`` for each foreign token, those seen so far included."""
        self._report = report
        self._flush()

    def _flush(self) -> None:
        if self._report is None:
            return
        with self._cond:
            due, self._reported = self._reported, []
        for key, why in due:
            self._report(key, why)

    def speaks_for(self, who: str, source: str | None) -> bool:
        """Whether a message from session ``source`` may speak for ``who``: the session its token
        names (any, if it names none) — or, while no token binds it, the session bound last, whose
        last words (a ``brain_error`` put just before its token went) may still be on their way."""
        with self._cond:
            bound = self._bound.get(who, self._last.get(who))
        return bound is not None and (bound == UNNAMED or bound == source)

    def alive(self) -> set[str]:
        with self._cond:
            return set(self._bound)

    def wait_for(self, ids: set[str], timeout: float, stop: threading.Event) -> bool:
        """Wait until every one of ``ids`` is alive; False on the timeout or a stop request."""
        return self._wait(lambda: ids <= self._bound.keys(), timeout, stop)

    def wait_gone(self, who: str, timeout: float | None, stop: threading.Event) -> bool:
        """Wait until ``who`` is no longer alive; False on the timeout or a stop request."""
        return self._wait(lambda: who not in self._bound, timeout, stop)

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

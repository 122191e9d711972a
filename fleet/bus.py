"""The publish/subscribe surface the process shells use (docs/design.md, "Processes").

The shells (world, vessel agent) only ``put`` bytes on keys and ``subscribe`` callbacks to key
expressions, so the same shells run over Zenoh between processes (:mod:`fleet.net.zenoh_bus`) and
over :class:`MemoryBus` inside one process (tests, the in-process runner).
"""

from __future__ import annotations

import threading
from typing import Callable, Protocol

Callback = Callable[[str, bytes], None]


class Bus(Protocol):
    """One process's view of the network (a Zenoh session, or a :class:`MemoryBus` session).

    ``remote=True`` subscribes to what *other* processes put only, so a process that records what
    it publishes itself does not receive it twice.
    """

    def put(self, key: str, payload: bytes) -> None: ...

    def subscribe(self, key_expr: str, callback: Callback, remote: bool = False) -> None: ...


def check_key_expr(key_expr: str) -> str:
    """A key expression of ``/``-separated chunks, where ``*`` and ``**`` stand alone; else ValueError."""
    chunks = key_expr.split("/")
    if not key_expr or any(not c or (c not in ("*", "**") and any(ch in c for ch in "*$?#")) for c in chunks):
        raise ValueError(f"not a valid key expression: {key_expr!r}")
    return key_expr


def key_matches(key_expr: str, key: str) -> bool:
    """Whether a concrete key matches a key expression with ``*`` (one chunk) and ``**`` (any)."""

    def match(e: list[str], k: list[str]) -> bool:
        if not e:
            return not k
        if e[0] == "**":
            return any(match(e[1:], k[i:]) for i in range(len(k) + 1))
        return bool(k) and (e[0] == "*" or e[0] == k[0]) and match(e[1:], k[1:])

    return match(key_expr.split("/"), key.split("/"))


class MemoryBus:
    """Synchronous in-process medium: ``put`` calls every matching subscriber before it returns.

    Each process of an in-process run takes its own :meth:`session`, as it would open its own
    Zenoh session; the bus itself is also a session (for tests and tools). The subscribers of a
    key are matched once and cached; a new subscription clears the cache.
    """

    def __init__(self) -> None:
        self._subs: list[tuple[str, Callback, object | None]] = []  # (expr, callback, remote-only for)
        self._by_key: dict[str, tuple[tuple[Callback, object | None], ...]] = {}
        self._lock = threading.RLock()

    def session(self) -> "MemorySession":
        return MemorySession(self)

    def put(self, key: str, payload: bytes) -> None:
        self._deliver(self, key, payload)

    def subscribe(self, key_expr: str, callback: Callback, remote: bool = False) -> None:
        self._add(self, key_expr, callback, remote)

    def _add(self, owner: object, key_expr: str, callback: Callback, remote: bool) -> None:
        with self._lock:
            self._subs.append((key_expr, callback, owner if remote else None))
            self._by_key = {}

    def _deliver(self, sender: object, key: str, payload: bytes) -> None:
        subs = self._by_key.get(key)
        if subs is None:
            with self._lock:
                subs = self._by_key[key] = tuple((cb, skip) for expr, cb, skip in self._subs
                                                 if key_matches(expr, key))
        for cb, skip in subs:
            if skip is not sender:
                cb(key, payload)


class MemorySession:
    """One process's session on a :class:`MemoryBus`."""

    def __init__(self, bus: MemoryBus) -> None:
        self._bus = bus

    def put(self, key: str, payload: bytes) -> None:
        self._bus._deliver(self, key, payload)

    def subscribe(self, key_expr: str, callback: Callback, remote: bool = False) -> None:
        self._bus._add(self, key_expr, callback, remote)

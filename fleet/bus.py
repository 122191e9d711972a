"""The publish/subscribe surface the process shells use: Zenoh, or an in-memory bus.

The shells (world, vessel agent) only ``put`` bytes on keys and ``subscribe`` callbacks to key
expressions, so the same shells run over Zenoh between processes and over :class:`MemoryBus`
inside one process (tests, the in-process baseline).
"""

from __future__ import annotations

import threading
from typing import Callable, Protocol

import zenoh

Callback = Callable[[str, bytes], None]


class Bus(Protocol):
    def put(self, key: str, payload: bytes) -> None: ...

    def subscribe(self, key_expr: str, callback: Callback) -> None: ...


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
    """Synchronous in-process bus: ``put`` calls every matching subscriber before it returns."""

    def __init__(self) -> None:
        self._subs: list[tuple[str, Callback]] = []
        self._lock = threading.RLock()

    def put(self, key: str, payload: bytes) -> None:
        with self._lock:
            subs = [cb for expr, cb in self._subs if key_matches(expr, key)]
        for cb in subs:
            cb(key, payload)

    def subscribe(self, key_expr: str, callback: Callback) -> None:
        with self._lock:
            self._subs.append((key_expr, callback))


class ZenohBus:
    """A :class:`Bus` over an open Zenoh session; publishers are declared once per key."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._subs: list[zenoh.Subscriber] = []

    def put(self, key: str, payload: bytes) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.session.declare_publisher(
                key, reliability=zenoh.Reliability.RELIABLE, congestion_control=zenoh.CongestionControl.BLOCK)
        pub.put(payload)

    def subscribe(self, key_expr: str, callback: Callback) -> None:
        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes())

        self._subs.append(self.session.declare_subscriber(key_expr, on_sample))

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        for p in self._pubs.values():
            p.undeclare()
        self._subs.clear()
        self._pubs.clear()

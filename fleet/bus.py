"""The publish/subscribe surface the process shells use (docs/design.md, "Processes and what each owns").

The shells (world, vessel agent) only ``put`` bytes on keys, ``subscribe`` callbacks to key
expressions and ``serve`` answers on keys (``fleet ps``), so the same shells run over Zenoh between
processes (:mod:`fleet.net.zenoh_bus`) and over :class:`MemoryBus` inside one process (tests, the
in-process runner).
"""

from __future__ import annotations

import secrets
import threading
import time
from typing import Callable, Iterable, Protocol

Callback = Callable[[str, bytes, "str | None"], None]  # (key, payload, the Zenoh id of its sender or None)
Answer = Callable[[], bytes]  # the payload of an answer, from state already stored: it never waits


class Bus(Protocol):
    """One process's view of the network (a Zenoh session, or a :class:`MemoryBus` session).

    ``remote=True`` subscribes to what *other* processes put only, so a process that records what
    it publishes itself does not receive it twice. A callback is told each sample's key, payload and
    source: the Zenoh id of the session it says it comes from (its source info; None when it says
    nothing — a process of another kind may not). Over an open router that is the sender's claim;
    what a router with access control admits on a key is what that key's user may put. ``serve``
    answers every query whose key
    expression matches ``key`` with ``answer()``, on whatever thread the query arrives; ``query``
    collects the answers to one (tests and tools). ``zid`` identifies the session (its Zenoh id).
    """

    zid: str

    def put(self, key: str, payload: bytes) -> None: ...

    def subscribe(self, key_expr: str, callback: Callback, remote: bool = False) -> None: ...

    def serve(self, key: str, answer: Answer) -> None: ...

    def query(self, key_expr: str, timeout_s: float = 1.0) -> list[tuple[str, bytes]]: ...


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


def check_topic_pattern(pattern: str) -> str:
    """A pattern for :func:`topic_matcher`: a key expression, optionally after one leading ``/``."""
    try:
        check_key_expr(pattern.removeprefix("/"))
    except ValueError:
        raise ValueError(f"not a valid key expression: {pattern!r}") from None
    return pattern


def topic_matcher(patterns: Iterable[str]) -> Callable[[str], bool]:
    """Whether a log's channel topic matches any of ``patterns`` (none: nothing matches).

    The wire keys are matched as Zenoh key expressions (``fleet/*/usv/*/status``, ``**/truth``). The
    visualisation channels' topics begin with ``/`` (``/viz/usv/A/hull``), which no key expression
    does: they are matched by the patterns that begin with ``/`` too, as key expressions once both
    leading ``/`` are removed (``/viz/**``, ``/viz/usv/*/plan``). So ``**`` matches every wire key
    and no viz channel, ``/**`` every viz channel and no wire key. The answer for a topic is cached.

    Raises
    ------
    ValueError
        A pattern is not a key expression (:func:`check_topic_pattern`).
    """
    by_root: dict[bool, list[str]] = {True: [], False: []}  # rooted ("/…") or not → the expressions
    for p in patterns:
        by_root[check_topic_pattern(p).startswith("/")].append(p.removeprefix("/"))
    cache: dict[str, bool] = {}

    def matches(topic: str) -> bool:
        hit = cache.get(topic)
        if hit is None:
            rooted = topic.startswith("/")
            key = topic.removeprefix("/")
            hit = cache[topic] = any(key_matches(e, key) for e in by_root[rooted])
        return hit

    return matches


class MemoryBus:
    """Synchronous in-process medium: ``put`` calls every matching subscriber before it returns.

    Each process of an in-process run takes its own :meth:`session`, as it would open its own
    Zenoh session; the bus itself is also a session (for tests and tools). The subscribers of a
    key are matched once and cached; a new subscription clears the cache. A query calls the
    matching answers in the caller's thread; an answer that raises is left out, as a queryable
    that fails answers nothing.
    """

    def __init__(self) -> None:
        self._subs: list[tuple[str, Callback, object | None]] = []  # (expr, callback, remote-only for)
        self._by_key: dict[str, tuple[tuple[Callback, object | None], ...]] = {}
        self._served: list[tuple[str, Answer]] = []
        self._lock = threading.RLock()
        self.zid = secrets.token_hex(16)

    def session(self) -> "MemorySession":
        return MemorySession(self)

    def put(self, key: str, payload: bytes) -> None:
        self._deliver(self, key, payload)

    def subscribe(self, key_expr: str, callback: Callback, remote: bool = False) -> None:
        self._add(self, key_expr, callback, remote)

    def serve(self, key: str, answer: Answer) -> None:
        with self._lock:
            self._served.append((key, answer))

    def query(self, key_expr: str, timeout_s: float = 1.0) -> list[tuple[str, bytes]]:
        """The answers of the matching queryables, asked in turn on this thread; those that come
        after ``timeout_s`` are dropped, as a Zenoh get drops them."""
        check_key_expr(key_expr)
        deadline = time.monotonic() + timeout_s
        with self._lock:
            served = [(key, answer) for key, answer in self._served if key_matches(key_expr, key)]
        answers = []
        for key, answer in served:
            try:
                payload = answer()
            except Exception:  # a failing queryable answers nothing
                continue
            if time.monotonic() > deadline:
                break
            answers.append((key, payload))
        return answers

    def _add(self, owner: object, key_expr: str, callback: Callback, remote: bool) -> None:
        with self._lock:
            self._subs.append((key_expr, callback, owner if remote else None))
            self._by_key = {}

    def _deliver(self, sender: "MemoryBus | MemorySession", key: str, payload: bytes) -> None:
        subs = self._by_key.get(key)
        if subs is None:
            with self._lock:
                subs = self._by_key[key] = tuple((cb, skip) for expr, cb, skip in self._subs
                                                 if key_matches(expr, key))
        for cb, skip in subs:
            if skip is not sender:
                cb(key, payload, sender.zid)


class MemorySession:
    """One process's session on a :class:`MemoryBus`."""

    def __init__(self, bus: MemoryBus) -> None:
        self._bus = bus
        self.zid = secrets.token_hex(16)

    def put(self, key: str, payload: bytes) -> None:
        self._bus._deliver(self, key, payload)

    def subscribe(self, key_expr: str, callback: Callback, remote: bool = False) -> None:
        self._bus._add(self, key_expr, callback, remote)

    def serve(self, key: str, answer: Answer) -> None:
        self._bus.serve(key, answer)

    def query(self, key_expr: str, timeout_s: float = 1.0) -> list[tuple[str, bytes]]:
        return self._bus.query(key_expr, timeout_s)

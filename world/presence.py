"""Who is alive, from the agents' Zenoh liveliness tokens (``fleet/<run>/alive/usv/<id>``)."""

from __future__ import annotations

import threading

import zenoh

from fleet.protocol import Keys, parse_alive_key


class ZenohPresence:
    def __init__(self, session: zenoh.Session, keys: Keys) -> None:
        self._alive: set[str] = set()
        self._cond = threading.Condition()
        self._sub = session.liveliness().declare_subscriber(
            keys.alive_usv("*"), self._on_token, history=True)

    def _on_token(self, sample: zenoh.Sample) -> None:
        parsed = parse_alive_key(str(sample.key_expr))
        if parsed is None or parsed[2] is None:
            return
        with self._cond:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(parsed[2])
            else:
                self._alive.discard(parsed[2])
            self._cond.notify_all()

    def alive(self) -> set[str]:
        with self._cond:
            return set(self._alive)

    def wait_for(self, ids: set[str], timeout: float, stop: threading.Event) -> bool:
        """Wait until every vessel in ``ids`` is alive (or the timeout, or a stop request)."""
        with self._cond:
            return self._cond.wait_for(lambda: ids <= self._alive or stop.is_set(), timeout) and not stop.is_set()

    def close(self) -> None:
        self._sub.undeclare()

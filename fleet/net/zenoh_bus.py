"""A :class:`fleet.bus.Bus` over an open Zenoh session."""

from __future__ import annotations

import zenoh

from fleet.bus import Callback


class ZenohBus:
    """Publishers are declared once per key, reliable and blocking (nothing is dropped)."""

    def __init__(self, session: zenoh.Session) -> None:
        self.session = session
        self._pubs: dict[str, zenoh.Publisher] = {}
        self._subs: list[zenoh.Subscriber] = []

    def put(self, key: str, payload: bytes) -> None:
        pub = self._pubs.get(key)
        if pub is None:
            pub = self._pubs[key] = self.session.declare_publisher(
                key, reliability=zenoh.Reliability.RELIABLE, congestion_control=zenoh.CongestionControl.BLOCK,
                express=True)  # lockstep is request-reply: no batching delay
        pub.put(payload)

    def subscribe(self, key_expr: str, callback: Callback, remote: bool = False) -> None:
        def on_sample(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr), sample.payload.to_bytes())

        origin = zenoh.Locality.REMOTE if remote else zenoh.Locality.ANY
        self._subs.append(self.session.declare_subscriber(key_expr, on_sample, allowed_origin=origin))

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        for p in self._pubs.values():
            p.undeclare()
        self._subs.clear()
        self._pubs.clear()

    def __enter__(self) -> "ZenohBus":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

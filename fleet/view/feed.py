"""Feed a :class:`~fleet.view.server.FleetView` from a run's Zenoh keys.

The view subscribes only to what it draws: the clock, the truths, the statuses, the events and the
sea — not the commands, nor the observations, which are most of a run's traffic, unless the vessels
have a ``range_scan`` sensor, whose scans it draws from them. It draws what the world would
count (docs/design.md, "Live view"): on the world's own keys only what the world's session
published, and of a vessel's statuses and events what :class:`fleet.protocol.FirstOfTick` takes
for the tick of the world's last clock.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager

import zenoh

from fleet.net.topics import source_zid
from fleet.protocol import KEY_TABLE, OBS, Clock, Event, FirstOfTick, KeyInfo, Keys, Message, trusted_event
from fleet.view.server import FleetView


def drawn_keys(keys: Keys, scans: bool = False) -> list[str]:
    """The key expressions a view of the run subscribes to: the key table's for the view, and the
    observations if it draws the vessels' ``scans``."""
    return [keys.of(c, "*" if c.per_vessel else None) for c in KEY_TABLE
            if c.what == "message" and ("view" in c.readers or scans and c is OBS)]


class Admission:
    """Which of the run's samples a live view draws, given the Zenoh id of the world's session.

    Thread-safe: Zenoh delivers samples on several threads."""

    def __init__(self, world_zid: str) -> None:
        self._world = world_zid
        self._lock = threading.Lock()
        self._tick = 0  # of the world's last clock: the tick being computed
        self._taken = FirstOfTick()

    def admits(self, info: KeyInfo, msg: Message, source: str | None) -> bool:
        """Whether to draw ``msg``, which came on a key ``info`` names from the session ``source``."""
        with self._lock:
            if info.channel.speaker == "world":  # the clock, the truths, the world's events
                if source != self._world:
                    return False
                if isinstance(msg, Clock):
                    self._tick = msg.tick
                return True
            if isinstance(msg, Event) and not trusted_event(info, msg):
                return False
            return self._taken.take(info.vessel, msg, self._tick) is None


@contextmanager
def watching(session: zenoh.Session, keys: Keys, view: FleetView, world_zid: str) -> Iterator[None]:
    """Draw the run's messages on ``view`` (those :class:`Admission` admits) while the context is open."""
    admission = Admission(world_zid)

    def on_sample(sample: zenoh.Sample) -> None:
        decoded = view.decode(str(sample.key_expr), sample.payload.to_bytes())
        if decoded is not None and admission.admits(*decoded, source_zid(sample)):
            view.feed(decoded[0].vessel, decoded[1], view.sim_time_ns(decoded[1]))

    subs = [session.declare_subscriber(expr, on_sample) for expr in drawn_keys(keys, view.draws_scans)]
    try:
        yield
    finally:
        for s in subs:
            s.undeclare()

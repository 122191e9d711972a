"""Feed a :class:`~fleet.view.server.FleetView` from a run's Zenoh keys.

The view subscribes only to what it draws: the clock, the truths, the statuses and the events —
not the observations and commands, which are most of a run's traffic.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import zenoh

from fleet.protocol import Keys
from fleet.view.server import FleetView


def drawn_keys(keys: Keys) -> list[str]:
    """The key expressions a view of the run subscribes to."""
    return [keys.clock, keys.events, keys.usv("*", "truth"), keys.usv("*", "status"), keys.usv("*", "events")]


@contextmanager
def watching(session: zenoh.Session, keys: Keys, view: FleetView) -> Iterator[None]:
    """Draw every message of the run on ``view`` while the context is open."""
    def on_sample(sample: zenoh.Sample) -> None:
        view.feed_payload(str(sample.key_expr), sample.payload.to_bytes())

    subs = [session.declare_subscriber(expr, on_sample) for expr in drawn_keys(keys)]
    try:
        yield
    finally:
        for s in subs:
            s.undeclare()

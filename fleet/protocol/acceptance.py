"""What of a vessel's agent counts, once per tick (docs/design.md, "The wire")."""

from __future__ import annotations

from fleet.protocol.messages import Cmd, Event, Status

class FirstOfTick:
    """What a vessel's agent says counts once per tick (docs/design.md, "The wire"): its command, its
    status and each kind of its events, for the tick being computed, the first of its kind.

    The world keeps one for the run, and a live view one for what it draws. Not thread-safe: the
    caller serialises :meth:`take`.
    """

    def __init__(self) -> None:
        self._taken: dict[tuple[str, str], int] = {}  # (vessel, what) → tick of the last one taken

    def take(self, vessel: str, msg: Cmd | Status | Event, tick: int, late: bool = False) -> str | None:
        """None if ``msg`` counts (it is then taken), else why not. ``tick`` is the tick being
        computed; ``late``: ``msg``'s tick is one the world reported the vessel late for, whose
        answer may still come."""
        what = msg.kind if isinstance(msg, Event) else msg.msg_name
        if msg.tick != tick and not late:
            return f"{what} for tick {msg.tick} at tick {tick}"
        last = self._taken.get((vessel, what), -1)
        if msg.tick <= last:  # ticks only move on: a late answer counts only before the next tick's
            return f"a second {what} for tick {msg.tick}" if msg.tick == last else \
                f"{what} for tick {msg.tick} after one for tick {last}"
        self._taken[(vessel, what)] = msg.tick
        return None

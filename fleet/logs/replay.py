"""Replaying a log onto a bus (``fleet bag play``): the recorded payloads, with the recorded timing."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Callable

from fleet.bus import check_key_expr, key_matches
from fleet.logs.reader import LogContents, LogError, RecordedMessage, read_log

def topic_filter(topics: list[str] | None) -> Callable[[str], bool]:
    """A predicate matching recorded keys against key expressions (None: everything).

    Raises
    ------
    LogError
        An expression is not a valid key expression.
    """
    if not topics:
        return lambda topic: True
    for t in topics:
        try:
            check_key_expr(t)
        except ValueError as exc:
            raise LogError(str(exc)) from None
    cache: dict[str, bool] = {}

    def wanted(topic: str) -> bool:
        hit = cache.get(topic)
        if hit is None:
            hit = cache[topic] = any(key_matches(t, topic) for t in topics)
        return hit

    return wanted


def replayable(contents: LogContents, start_s: float = 0.0, topics: list[str] | None = None) -> list[RecordedMessage]:
    """The recorded wire messages (msgpack channels, not the viz json) to replay, in log-time order,
    from ``start_s`` seconds after the first message on."""
    wanted = topic_filter(topics)
    wire = [m for m in contents.messages if m.message_encoding == "msgpack" and wanted(m.topic)]
    wire.sort(key=lambda m: m.log_time_ns)  # stable: same-time messages keep their recorded order
    if not wire or start_s <= 0:
        return wire
    first_ns = min(m.log_time_ns for m in contents.messages)
    start_ns = first_ns + round(start_s * 1e9)
    return [m for m in wire if m.log_time_ns >= start_ns]


def play(
    path: Path | str | LogContents,
    session_put: Callable[[str, bytes], None],
    rate: float = 1.0,
    loop: bool = False,
    start: float = 0.0,
    topics: list[str] | None = None,
    progress: Callable[[int, int], None] | None = None,
    sleep: Callable[[float], None] = time.sleep,
    clock: Callable[[], float] = time.monotonic,
) -> int:
    """Republish a log's recorded payloads on their keys with the recorded timing.

    Parameters
    ----------
    path
        The log, or its contents as read by :func:`read_log`.
    session_put
        ``put(key, payload)``, e.g. ``zenoh.Session.put``.
    rate
        Playback speed (2 = twice as fast); 0 or inf: as fast as possible.
    loop
        Start again at the end, until interrupted (returns at once if nothing matches).
    start
        Seconds after the log's first message to start at.
    topics
        Zenoh key expressions; only matching keys are replayed (None: all).
    progress
        Called after each message with (messages done in this pass, messages per pass).
    sleep, clock
        Wall-clock waiting and reading (s), replaceable in tests.

    Returns
    -------
    int
        Number of messages published.
    """
    if not rate >= 0:
        raise ValueError(f"rate must be >= 0, got {rate}")
    contents = path if isinstance(path, LogContents) else read_log(path)
    wire = replayable(contents, start, topics)
    paced = 0 < rate < float("inf")
    published = 0
    while wire:
        t0_ns = wire[0].log_time_ns
        wall0 = clock()
        for i, msg in enumerate(wire, 1):
            if paced:
                delay = (msg.log_time_ns - t0_ns) / 1e9 / rate - (clock() - wall0)
                if delay > 0:
                    sleep(delay)
            session_put(msg.topic, msg.data)
            published += 1
            if progress is not None:
                progress(i, len(wire))
        if not loop:
            break
    return published

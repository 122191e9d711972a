"""Replaying a log onto a bus (``fleet bag play``): the recorded payloads, with the recorded timing."""

from __future__ import annotations

import bisect
import threading
import time
from pathlib import Path
from typing import Callable

from fleet.bus import topic_matcher
from fleet.logs.reader import LogContents, LogError, RecordedMessage, read_log

def topic_filter(topics: list[str] | None) -> Callable[[str], bool]:
    """A predicate matching recorded topics against key expressions (None: everything), by the rule
    of :func:`fleet.bus.topic_matcher` (the one ``--exclude`` records by).

    Raises
    ------
    LogError
        An expression is not a valid key expression.
    """
    if not topics:
        return lambda topic: True
    try:
        return topic_matcher(topics)
    except ValueError as exc:
        raise LogError(str(exc)) from None


def replayable(contents: LogContents, start_s: float = 0.0, topics: list[str] | None = None) -> list[RecordedMessage]:
    """The recorded wire messages (:attr:`LogContents.wire`: not the viz json, not what the world
    rejected) to replay, in log-time order, from ``start_s`` seconds after the first message on."""
    wanted = topic_filter(topics)
    wire = [m for m in contents.wire if wanted(m.topic)]
    wire.sort(key=lambda m: m.log_time_ns)  # stable: same-time messages keep their recorded order
    if not wire or start_s <= 0:
        return wire
    first_ns = min(m.log_time_ns for m in contents.messages)
    start_ns = first_ns + round(start_s * 1e9)
    return [m for m in wire if m.log_time_ns >= start_ns]


PAUSED_WAKE_S = 0.5  # s: a paused player looks again this often (a control call wakes it at once)
DUE_TOLERANCE_S = 1e-6  # s: a message this close to its time is due (wall-clock floats near 1e5 s step by ~1e-11)


class Player:
    """Plays recorded messages with their recorded timing; paused, sped up or moved while it plays.

    :meth:`run` plays on the caller's thread; :meth:`pause`, :meth:`resume`, :meth:`set_rate`,
    :meth:`seek` and :meth:`stop` may be called from any other (a viewer's playback controls).
    ``clock`` reads wall time (s); ``wait(timeout)`` waits up to ``timeout`` s and returns early (True)
    when a control call happened — both replaceable in tests. With ``hold_at_end``, the end is a
    pause: :meth:`run` waits there for a seek or :meth:`stop`. A player made ``paused`` waits for
    :meth:`resume` before the first message.
    """

    def __init__(self, wire: list[RecordedMessage], rate: float = 1.0, loop: bool = False,
                 clock: Callable[[], float] = time.monotonic,
                 wait: Callable[[float], bool] | None = None, hold_at_end: bool = False,
                 paused: bool = False) -> None:
        if not rate >= 0:
            raise ValueError(f"rate must be >= 0, got {rate}")
        self._wire = wire
        self._times = [m.log_time_ns for m in wire]
        self._loop = loop
        self._hold = hold_at_end  # at the end, wait for a seek or stop() instead of returning
        self._clock = clock
        self._changed = threading.Event()
        self._wait = wait if wait is not None else self._changed.wait
        self._lock = threading.Lock()
        self._rate = rate
        self._paused = paused
        self._stopped = False
        self._next = 0  # index of the next message to emit
        self._anchor: tuple[float, int] | None = None  # (wall s, log ns) that pacing counts from

    @property
    def time_range_ns(self) -> tuple[int, int] | None:
        """Log times of the first and last message played, or None when there is none."""
        return (self._times[0], self._times[-1]) if self._wire else None

    @property
    def position_ns(self) -> int:
        """Log time of the next message to play (the last one's at the end)."""
        with self._lock:
            return self._times[min(self._next, len(self._times) - 1)] if self._wire else 0

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def rate(self) -> float:
        return self._rate

    @property
    def ended(self) -> bool:
        with self._lock:
            return self._next >= len(self._wire)

    def _control(self, change: Callable[[], None]) -> None:
        with self._lock:
            change()
            self._anchor = None  # pacing starts again from here
        self._changed.set()

    def pause(self) -> None:
        self._control(lambda: setattr(self, "_paused", True))

    def resume(self) -> None:
        self._control(lambda: setattr(self, "_paused", False))

    def set_rate(self, rate: float) -> None:
        if not rate >= 0:
            raise ValueError(f"rate must be >= 0, got {rate}")
        self._control(lambda: setattr(self, "_rate", rate))

    def seek(self, log_time_ns: int) -> None:
        """Continue with the first message logged at or after ``log_time_ns``."""
        self._control(lambda: setattr(self, "_next", bisect.bisect_left(self._times, log_time_ns)))

    def stop(self) -> None:
        self._control(lambda: setattr(self, "_stopped", True))

    def run(self, emit: Callable[[RecordedMessage], None],
            progress: Callable[[int, int], None] | None = None) -> int:
        """Emit every message at its time until the end (or forever with ``loop``, until
        :meth:`stop`); returns how many were emitted."""
        emitted = 0
        while self._wire:
            with self._lock:
                self._changed.clear()  # a control call from here on cuts the wait below short
                if self._stopped:
                    break
                at_end = self._next >= len(self._wire)
                if at_end and self._loop:
                    self._next, self._anchor, at_end = 0, None, False
                if at_end and not self._hold:
                    break
                paused = self._paused or at_end
                due = 0.0 if paused else self._due_in_s()
            if paused or due > DUE_TOLERANCE_S:
                self._wait(due if not paused else PAUSED_WAKE_S)
                continue
            with self._lock:
                if self._next >= len(self._wire) or self._paused or self._stopped:
                    continue
                msg = self._wire[self._next]
                self._next += 1
                done = self._next
            emit(msg)
            emitted += 1
            if progress is not None:
                progress(done, len(self._wire))
        return emitted

    def _due_in_s(self) -> float:
        """Seconds of wall time until the next message is due (caller holds the lock)."""
        if not 0 < self._rate < float("inf"):
            return 0.0
        t_ns = self._times[self._next]
        if self._anchor is None:
            self._anchor = (self._clock(), t_ns)
        wall0, t0_ns = self._anchor
        return (t_ns - t0_ns) / 1e9 / self._rate - (self._clock() - wall0)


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
    player = Player(replayable(contents, start, topics), rate, loop, clock, lambda s: bool(sleep(s)))
    return player.run(lambda msg: session_put(msg.topic, msg.data), progress)

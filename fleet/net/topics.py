"""Watch a live fleet's topics over Zenoh: the logic behind ``fleet topic list|echo|hz``.

Functions over an open :class:`zenoh.Session`, without any terminal, so they are tested over real
loopback peers. Zenoh delivers samples on its own threads; every function here hands them to the
caller's thread through a queue and waits on it with a deadline, so Ctrl-C works and nothing
sleeps except the deliberate measurement window. The names of publishers come from the processes'
own answers (:mod:`fleet.net.processes`).
"""

from __future__ import annotations

import math
import queue
import statistics
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import zenoh

from fleet.net.processes import Asking, answers_as, keys_of, next_within, process_names
from fleet.protocol import ProcessInfo, ProtocolError, decode, parse_key


def subscription_scope(run: str | None) -> str:
    """The key expression of every message of ``run``, or of all runs (``fleet/*/**``)."""
    return keys_of(run).all


# ---------------------------------------------------------------------------------------------
# topic list


@dataclass(frozen=True)
class Source:
    """Who published on a key: the Zenoh id in the samples' source info, named with the process
    whose ``fleet ps`` answer claims it. A sample without source info (a foreign tool's) has
    ``zid=None``: its process is then only inferred from the key space."""

    process: str | None  # "world" or "usv/<id>"; None when no process claims the zid
    zid: str | None

    @property
    def inferred(self) -> bool:
        return self.zid is None

    def __str__(self) -> str:
        if self.zid is None:
            return f"{self.process} (inferred)"
        if self.process is None:
            return self.zid
        return f"{self.process} (zid {self.zid[:8]}…)"


@dataclass(frozen=True)
class TopicStats:
    """What was seen on one key during a listing window."""

    key: str
    msg_type: str | None  # message name from parse_key; None for a key outside the key space
    count: int
    rate_hz: float
    bandwidth_bps: float  # payload bytes per second
    encodings: tuple[str, ...]  # as the samples carried them, e.g. application/msgpack;fleet.Truth
    publishers: tuple[Source, ...]
    # samples whose source is a session the key's speaker (the key table's) does not claim: a
    # process that is not the key's, or no process of the run at all
    not_the_speaker: int = 0


def _inferred_publisher(key: str) -> str:
    info = parse_key(key)
    if info is None:
        return "?"
    return "world" if info.channel.speaker == "world" else info.process


def source_zid(sample: zenoh.Sample) -> str | None:
    """The Zenoh id of the session that published ``sample``, if it attached its source info."""
    source = sample.source_info
    if source is None or source.source_id is None:
        return None
    return str(source.source_id.zid)


def list_topics(session: zenoh.Session, duration_s: float, run: str | None = None) -> list[TopicStats]:
    """Listen on ``fleet/*/**`` (or ``fleet/<run>/**``) for ``duration_s`` and summarise each key.

    Rate and bandwidth are averaged over the whole window. The publishers are named by asking the
    processes who they are (``fleet ps``) while listening. Sorted by key.
    """
    lock = threading.Lock()
    counts: dict[str, int] = {}
    sizes: dict[str, int] = {}
    encodings: dict[str, set[str]] = {}
    zids: dict[str, dict[str | None, int]] = {}  # key → source zid → samples

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        zid, encoding = source_zid(sample), str(sample.encoding)
        with lock:
            counts[key] = counts.get(key, 0) + 1
            sizes[key] = sizes.get(key, 0) + len(sample.payload)
            encodings.setdefault(key, set()).add(encoding)
            by_zid = zids.setdefault(key, {})
            by_zid[zid] = by_zid.get(zid, 0) + 1

    asking = Asking(session, keys_of(run).ps_all, max(duration_s, 1.0))
    start = time.monotonic()
    with session.declare_subscriber(subscription_scope(run), on_sample):
        time.sleep(duration_s)  # the measurement window itself
    elapsed = max(time.monotonic() - start, 1e-9)
    names = process_names(answers_as(asking.replies(), ProcessInfo))
    with lock:
        stats = []
        for key in sorted(counts):
            info = parse_key(key)
            sources = {Source(_inferred_publisher(key), None) if zid is None else Source(names.get(zid), zid)
                       for zid in zids[key]}
            speaker = _inferred_publisher(key)
            foreign = sum(n for zid, n in zids[key].items() if zid is not None and names.get(zid) != speaker)
            stats.append(TopicStats(
                key=key,
                msg_type=info.msg_type.msg_name if info else None,
                count=counts[key],
                rate_hz=counts[key] / elapsed,
                bandwidth_bps=sizes[key] / elapsed,
                encodings=tuple(sorted(encodings[key])),
                publishers=tuple(sorted(sources, key=str)),
                not_the_speaker=foreign,
            ))
    return stats


# ---------------------------------------------------------------------------------------------
# topic echo


def select_field(data: Any, path: str) -> Any:
    """``select_field(msg, "neighbours.0.dx")``: dotted names, integers index lists.

    Raises LookupError naming the first part that does not exist.
    """
    value = data
    for part in path.split("."):
        try:
            value = value[int(part)] if isinstance(value, list) else value[part]
        except (KeyError, IndexError, ValueError, TypeError):
            raise LookupError(f"no field {part!r} in {path!r}") from None
    return value


def decode_sample(key: str, payload: bytes, field: str | None = None) -> dict[str, Any]:
    """One sample → a JSON-able record ``{"key", "type", "msg"}``.

    The payload is decoded strictly with the type its key names; a payload that fails is
    ``{"key", "type", "bad_message": reason}``, a missing ``field`` is ``{…, "missing_field": path}``.
    """
    info = parse_key(key)
    if info is None:
        return {"key": key, "type": None, "bad_message": "key outside the fleet key space"}
    record: dict[str, Any] = {"key": key, "type": info.msg_type.msg_name}
    try:
        msg = decode(payload, info.msg_type).model_dump(mode="json")
    except ProtocolError as exc:
        return record | {"bad_message": str(exc)}
    if field is None:
        return record | {"msg": msg}
    try:
        return record | {"msg": select_field(msg, field)}
    except LookupError:
        return record | {"missing_field": field}


def echo(
    session: zenoh.Session,
    key_expr: str,
    on_message: Callable[[dict[str, Any]], None],
    once: bool = False,
    field: str | None = None,
    *,
    count: int | None = None,
    first_timeout_s: float | None = None,
    stop: threading.Event | None = None,
) -> int:
    """Call ``on_message(decode_sample(…))`` for each sample on ``key_expr``, in this thread.

    Stops after one message (``once``), ``count`` messages, when ``stop`` is set, or, if nothing
    arrived within ``first_timeout_s``, at once. Returns how many messages were delivered.
    """
    limit = 1 if once else count
    samples: queue.Queue[tuple[str, bytes]] = queue.Queue()
    delivered = 0
    with session.declare_subscriber(
        key_expr, lambda s: samples.put((str(s.key_expr), s.payload.to_bytes()))
    ):
        deadline = None if first_timeout_s is None else time.monotonic() + first_timeout_s
        while limit is None or delivered < limit:
            item = next_within(samples, deadline if delivered == 0 else None, stop)
            if item is None:
                break
            on_message(decode_sample(*item, field=field))
            delivered += 1
    return delivered


# ---------------------------------------------------------------------------------------------
# topic hz


@dataclass(frozen=True)
class RateStats:
    """Like ``ros2 topic hz``: over the last ``window`` periods between arrivals (seconds)."""

    rate_hz: float
    min_period_s: float
    max_period_s: float
    std_period_s: float
    window: int


def rate_stats(arrivals_s: list[float]) -> RateStats | None:
    """Statistics of arrival times (s, increasing); None for fewer than two arrivals."""
    periods = [b - a for a, b in zip(arrivals_s, arrivals_s[1:])]
    if not periods:
        return None
    mean = statistics.fmean(periods)
    return RateStats(
        rate_hz=1.0 / mean if mean > 0 else math.inf,
        min_period_s=min(periods),
        max_period_s=max(periods),
        std_period_s=statistics.pstdev(periods),
        window=len(periods),
    )


def measure_rate(
    session: zenoh.Session,
    key_expr: str,
    window: int = 10_000,
    *,
    duration_s: float | None = 5.0,
    first_timeout_s: float | None = 3.0,
    on_update: Callable[[RateStats], None] | None = None,
    update_every_s: float = 1.0,
    stop: threading.Event | None = None,
) -> RateStats | None:
    """Measure the arrival rate on ``key_expr`` over the last ``window`` periods.

    All keys matching ``key_expr`` count as one stream (name one key to measure one publisher).
    Runs for ``duration_s`` (None: until ``stop``), calls ``on_update`` every ``update_every_s``
    once there are statistics, and returns the final ones, or None if fewer than two samples came
    (immediately after ``first_timeout_s`` if none came at all).
    """
    arrivals: queue.Queue[float] = queue.Queue()
    times: list[float] = []
    start = time.monotonic()
    end = None if duration_s is None else start + duration_s
    first_deadline = None if first_timeout_s is None else start + first_timeout_s
    next_update = start + update_every_s
    with session.declare_subscriber(key_expr, lambda _s: arrivals.put(time.monotonic())):
        while not (stop is not None and stop.is_set()):
            now = time.monotonic()
            if end is not None and now >= end:
                break
            if not times and first_deadline is not None and now >= first_deadline:
                return None
            if now >= next_update:
                next_update += update_every_s
                stats = rate_stats(times)
                if on_update is not None and stats is not None:
                    on_update(stats)
            waits = (end, next_update, None if times else first_deadline)
            arrival = next_within(arrivals, min(t for t in waits if t is not None), stop)
            if arrival is not None:
                times.append(arrival)
                del times[: max(0, len(times) - window - 1)]  # keep `window` periods
    return rate_stats(times)

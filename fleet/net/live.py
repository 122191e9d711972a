"""Inspect a live fleet over Zenoh: the logic behind ``fleet topic …`` and ``fleet ps``.

Functions over an open :class:`zenoh.Session`, without any terminal, so they are tested over real
loopback peers. Zenoh delivers samples on its own threads; every function here hands them to the
caller's thread through a queue and waits on it with a deadline, so Ctrl-C works and nothing sleeps
except the deliberate measurement window.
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

from fleet.protocol import Clock, Keys, ProtocolError, Status, decode, parse_alive_key, parse_key

def _keys(run: str | None) -> Keys:
    return Keys(run) if run else Keys.every_run()


def subscription_scope(run: str | None) -> str:
    """The key expression of every message of ``run``, or of all runs (``fleet/*/**``)."""
    return _keys(run).all


# ---------------------------------------------------------------------------------------------
# topic list


@dataclass(frozen=True)
class TopicStats:
    """What was seen on one key during a listing window.

    ``publishers`` are Zenoh ids (from ``sample.source_info``) when the publisher attached source
    info; zenoh-python 1.x leaves it ``None`` unless the putter sets it, so otherwise they are the
    process the key space says publishes the key (``world`` or ``usv/<id>``), marked as inferred.
    """

    key: str
    msg_type: str | None  # message name from parse_key; None for a key outside the key space
    count: int
    rate_hz: float
    bandwidth_bps: float  # payload bytes per second
    publishers: tuple[str, ...]
    publishers_inferred: bool


def _inferred_publisher(key: str) -> str:
    info = parse_key(key)
    if info is None:
        return "?"
    if info.msg_type.msg_name in ("cmd", "status") or (info.msg_type.msg_name == "event" and info.vessel):
        return f"usv/{info.vessel}"
    return "world"  # clock, obs, truth and the world's events


def _source_zid(sample: zenoh.Sample) -> str | None:
    source = sample.source_info
    if source is None or source.source_id is None:
        return None
    return str(source.source_id.zid)


def list_topics(session: zenoh.Session, duration_s: float, run: str | None = None) -> list[TopicStats]:
    """Listen on ``fleet/*/**`` (or ``fleet/<run>/**``) for ``duration_s`` and summarise each key.

    Rate and bandwidth are averaged over the whole window. Sorted by key.
    """
    lock = threading.Lock()
    counts: dict[str, int] = {}
    sizes: dict[str, int] = {}
    zids: dict[str, set[str]] = {}

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        zid = _source_zid(sample)
        with lock:
            counts[key] = counts.get(key, 0) + 1
            sizes[key] = sizes.get(key, 0) + len(sample.payload)
            zids.setdefault(key, set())
            if zid is not None:
                zids[key].add(zid)

    start = time.monotonic()
    with session.declare_subscriber(subscription_scope(run), on_sample):
        time.sleep(duration_s)  # the measurement window itself
    elapsed = max(time.monotonic() - start, 1e-9)
    with lock:
        stats = []
        for key in sorted(counts):
            info = parse_key(key)
            inferred = not zids[key]
            stats.append(TopicStats(
                key=key,
                msg_type=info.msg_type.msg_name if info else None,
                count=counts[key],
                rate_hz=counts[key] / elapsed,
                bandwidth_bps=sizes[key] / elapsed,
                publishers=(_inferred_publisher(key),) if inferred else tuple(sorted(zids[key])),
                publishers_inferred=inferred,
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


def _wait_next(q: queue.Queue, deadline: float | None, stop: threading.Event | None) -> Any:
    """Next item of ``q``, or None when ``deadline`` (monotonic) passes or ``stop`` is set."""
    while stop is None or not stop.is_set():
        left = 0.25 if deadline is None else min(0.25, deadline - time.monotonic())
        if left <= 0:
            return None
        try:
            return q.get(timeout=left)  # short slices keep Ctrl-C and `stop` responsive
        except queue.Empty:
            continue
    return None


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
            item = _wait_next(samples, deadline if delivered == 0 else None, stop)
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
            arrival = _wait_next(arrivals, min(t for t in waits if t is not None), stop)
            if arrival is not None:
                times.append(arrival)
                del times[: max(0, len(times) - window - 1)]  # keep `window` periods
    return rate_stats(times)


# ---------------------------------------------------------------------------------------------
# ps


@dataclass(frozen=True)
class ProcessView:
    """One world or vessel agent as seen now. ``tick`` is the world's clock or the vessel's status."""

    process: str  # "world" or "usv/<id>"
    alive: bool  # its liveliness token is present
    tick: int | None = None
    phase: str | None = None
    attempt: int | None = None
    lag_ticks: int | None = None  # world tick − this vessel's status tick


@dataclass(frozen=True)
class RunView:
    run: str
    world: ProcessView | None
    vessels: tuple[ProcessView, ...]  # sorted by id


@dataclass(frozen=True)
class FleetView:
    runs: tuple[RunView, ...] = ()  # sorted by run id

    @property
    def empty(self) -> bool:
        return not self.runs


def live_fleet(session: zenoh.Session, run: str | None = None, timeout_s: float = 3.0) -> FleetView:
    """Who is alive (liveliness tokens) and how far each vessel is behind the world.

    Waits until every live process has published (the world its clock, a vessel its status), or
    ``timeout_s``. Processes seen publishing without a token (e.g. a log replayed onto Zenoh) are
    listed with ``alive=False``.
    """
    keys = _keys(run)
    latest: dict[tuple[str, str], Clock | Status] = {}  # (run, "world" | "usv/<id>") → message
    alive: set[tuple[str, str]] = set()
    arrived = threading.Event()
    lock = threading.Lock()

    def remember(sample: zenoh.Sample) -> None:
        info = parse_key(str(sample.key_expr))
        if info is None:
            return
        try:
            msg = decode(sample.payload.to_bytes(), info.msg_type)
        except ProtocolError:
            return  # `fleet topic echo` shows bad messages; ps only shows the good ones
        name = "world" if info.vessel is None else f"usv/{info.vessel}"
        with lock:
            latest[(info.run, name)] = msg
        arrived.set()

    def token(sample: zenoh.Sample) -> None:
        parsed = parse_alive_key(str(sample.key_expr))
        if parsed is None:
            return
        who = (parsed[0], "world" if parsed[1] == "world" else f"usv/{parsed[2]}")
        with lock:
            if sample.kind == zenoh.SampleKind.PUT:
                alive.add(who)
            else:  # the token was undeclared, or its process vanished
                alive.discard(who)
        arrived.set()

    deadline = time.monotonic() + timeout_s
    with (
        session.declare_subscriber(keys.clock, remember),
        session.declare_subscriber(keys.status("*"), remember),
        session.liveliness().declare_subscriber(keys.alive_all, token, history=True),
    ):
        for reply in session.liveliness().get(keys.alive_all, timeout=timeout_s):
            if reply.ok is not None:
                token(reply.ok)
        while True:
            arrived.clear()
            with lock:
                everyone_reported = bool(alive | set(latest)) and alive <= set(latest)
            left = deadline - time.monotonic()
            if everyone_reported or left <= 0:
                break
            arrived.wait(min(left, 0.25))  # short slices keep Ctrl-C responsive
    with lock:
        return _fleet_view(dict(latest), set(alive))


def _fleet_view(latest: dict[tuple[str, str], Clock | Status], alive: set[tuple[str, str]]) -> FleetView:
    runs = []
    for run_id in sorted({r for r, _ in latest} | {r for r, _ in alive}):
        clock = latest.get((run_id, "world"))
        world_tick = clock.tick if clock is not None else None
        world = None
        if clock is not None or (run_id, "world") in alive:
            world = ProcessView("world", (run_id, "world") in alive, world_tick)
        vessels = []
        names = {n for r, n in set(latest) | alive if r == run_id and n != "world"}
        for name in sorted(names):
            status = latest.get((run_id, name))
            vessels.append(ProcessView(
                name, (run_id, name) in alive,
                tick=status.tick if status else None,
                phase=status.phase if status else None,
                attempt=status.attempt if status else None,
                lag_ticks=world_tick - status.tick if status and world_tick is not None else None,
            ))
        runs.append(RunView(run_id, world, tuple(vessels)))
    return FleetView(tuple(runs))

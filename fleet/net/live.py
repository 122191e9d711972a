"""Inspect a live fleet over Zenoh: the logic behind ``fleet topic …`` and ``fleet ps``.

Functions over an open :class:`zenoh.Session`, without any terminal, so they are tested over real
loopback peers. Zenoh delivers samples and replies on its own threads; every function here hands
them to the caller's thread through a queue and waits on it with a deadline, so Ctrl-C works and
nothing sleeps except the deliberate measurement window. ``fleet ps`` and the names of publishers
come from the processes' own answers (their queryables on ``fleet/<run>/ps/...``).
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

from fleet.protocol import (Keys, Message, ProcessInfo, ProtocolError, ScenarioInfo, decode, parse_alive_key,
                            parse_key)

ASK_SLACK_S = 0.5  # s after a query's own timeout before its end is no longer awaited

def _keys(run: str | None) -> Keys:
    return Keys(run) if run else Keys.every_run()


def subscription_scope(run: str | None) -> str:
    """The key expression of every message of ``run``, or of all runs (``fleet/*/**``)."""
    return _keys(run).all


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


def _inferred_publisher(key: str) -> str:
    info = parse_key(key)
    if info is None:
        return "?"
    return "world" if info.channel.speaker == "world" else f"usv/{info.vessel}"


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
    zids: dict[str, set[str | None]] = {}

    def on_sample(sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        zid, encoding = source_zid(sample), str(sample.encoding)
        with lock:
            counts[key] = counts.get(key, 0) + 1
            sizes[key] = sizes.get(key, 0) + len(sample.payload)
            encodings.setdefault(key, set()).add(encoding)
            zids.setdefault(key, set()).add(zid)

    asking = _Asking(session, _keys(run).ps_all, max(duration_s, 1.0))
    start = time.monotonic()
    with session.declare_subscriber(subscription_scope(run), on_sample):
        time.sleep(duration_s)  # the measurement window itself
    elapsed = max(time.monotonic() - start, 1e-9)
    names = process_names(_answers(asking.replies(), ProcessInfo))
    with lock:
        stats = []
        for key in sorted(counts):
            info = parse_key(key)
            sources = {Source(_inferred_publisher(key), None) if zid is None else Source(names.get(zid), zid)
                       for zid in zids[key]}
            stats.append(TopicStats(
                key=key,
                msg_type=info.msg_type.msg_name if info else None,
                count=counts[key],
                rate_hz=counts[key] / elapsed,
                bandwidth_bps=sizes[key] / elapsed,
                encodings=tuple(sorted(encodings[key])),
                publishers=tuple(sorted(sources, key=str)),
            ))
    return stats


def process_names(answers: list[ProcessInfo]) -> dict[str, str]:
    """Zenoh id → the process whose answer claims it (``world``, ``usv/<id>``; several joined by
    ``+``, as when one session serves more than one)."""
    names: dict[str, set[str]] = {}
    for a in answers:
        names.setdefault(a.zid, set()).add(a.process)
    return {zid: "+".join(sorted(n)) for zid, n in names.items()}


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
# ps: asking the processes (their queryables)


class _Asking:
    """One Zenoh get in flight; its replies wait in a queue until :meth:`replies` collects them.

    ``get`` is ``session.get`` or ``session.liveliness().get`` with the selector bound; the get ends
    when every queryable has answered or after ``timeout_s``.
    """

    _END = object()

    def __init__(self, session: zenoh.Session, selector: str, timeout_s: float, *, liveliness: bool = False) -> None:
        self._q: queue.Queue = queue.Queue()
        self._deadline = time.monotonic() + timeout_s + ASK_SLACK_S
        handler = zenoh.handlers.Callback(self._q.put, lambda: self._q.put(self._END))
        if liveliness:
            session.liveliness().get(selector, handler, timeout=timeout_s)
        else:
            session.get(selector, handler, timeout=timeout_s, consolidation=zenoh.ConsolidationMode.NONE)

    def replies(self) -> list[zenoh.Sample]:
        """The good replies (samples), once the get has ended (or its deadline passed)."""
        samples = []
        while (reply := _wait_next(self._q, self._deadline, None)) is not None and reply is not self._END:
            if reply.ok is not None:
                samples.append(reply.ok)
        return samples


def _answers(samples: list[zenoh.Sample], msg_type: type[Message]) -> list:
    """The replies that decode strictly as ``msg_type`` and say what their key says (the same run,
    and for ``ProcessInfo`` the same process); a bad answer is left out."""
    good = []
    for sample in samples:
        key = str(sample.key_expr)
        info = parse_key(key)
        if info is None or info.msg_type is not msg_type:
            continue
        try:
            msg = decode(sample.payload.to_bytes(), msg_type)
        except ProtocolError:
            continue
        process = "world" if info.vessel is None else f"usv/{info.vessel}"
        if msg.run != info.run or (isinstance(msg, ProcessInfo) and msg.process != process):
            continue
        good.append(msg)
    return good


def query_processes(session: zenoh.Session, run: str | None = None, timeout_s: float = 1.0) -> list[ProcessInfo]:
    """Every process's answer to one ``get("fleet/<run or *>/ps/**")``, within ``timeout_s``;
    sorted by run, the world first, then the vessels by id."""
    answers = _answers(_Asking(session, _keys(run).ps_all, timeout_s).replies(), ProcessInfo)
    return sorted(answers, key=lambda a: _order(a.run, a.process))


def world_zid(session: zenoh.Session, run: str, timeout_s: float = 1.0) -> str | None:
    """The Zenoh id of ``run``'s world, from its ``fleet ps`` answer (None if none came within
    ``timeout_s``); when several processes answer on its key, the one that is this session's router."""
    claims = [a.zid for a in _answers(_Asking(session, Keys(run).ps_world, timeout_s).replies(), ProcessInfo)]
    routers = {str(z) for z in session.info.routers_zid()}
    return next((z for z in claims if z in routers), claims[0] if claims else None)


def fetch_scenario(session: zenoh.Session, run: str | None, timeout_s: float = 1.0) -> list[ScenarioInfo]:
    """The scenario each live run's world runs (``fleet/<run or *>/scenario``): its name and TOML
    text, one per run that answered, sorted by run."""
    by_run: dict[str, ScenarioInfo] = {}
    for answer in _answers(_Asking(session, _keys(run).scenario, timeout_s).replies(), ScenarioInfo):
        by_run.setdefault(answer.run, answer)
    return [by_run[r] for r in sorted(by_run)]


def _order(run: str, process: str) -> tuple[str, bool, str]:
    return run, process != "world", process


@dataclass(frozen=True)
class ProcessView:
    """One world or vessel agent: its answer, and whether its liveliness token is present."""

    run: str
    process: str  # "world" or "usv/<id>"
    alive: bool
    info: ProcessInfo | None  # None: its token is present but it did not answer in time


@dataclass(frozen=True)
class FleetView:
    processes: tuple[ProcessView, ...] = ()  # by run, the world first, then the vessels by id

    @property
    def empty(self) -> bool:
        return not self.processes

    def world_tick(self, run: str) -> int | None:
        """The tick of ``run``'s world, if it answered."""
        return next((p.info.tick for p in self.processes
                     if p.run == run and p.process == "world" and p.info is not None), None)


def live_fleet(session: zenoh.Session, run: str | None = None, timeout_s: float = 1.0) -> FleetView:
    """Ask every process of ``run`` (or of every run) who it is and where it is, and look for the
    liveliness tokens at the same time: a process whose token is present but that did not answer
    within ``timeout_s`` (stopped, or too busy) is listed without an answer.

    It returns as soon as every queryable has answered; a process that never answers makes it wait
    out ``timeout_s``. The answers of the others do not wait for it.
    """
    keys = _keys(run)
    tokens = _Asking(session, keys.alive_all, timeout_s, liveliness=True)
    answers = {(a.run, a.process): a for a in query_processes(session, run, timeout_s)}
    alive = set()
    for sample in tokens.replies():
        parsed = parse_alive_key(str(sample.key_expr))
        if parsed is not None:
            alive.add((parsed.run, "world" if parsed.vessel is None else f"usv/{parsed.vessel}"))
    views = [ProcessView(r, p, (r, p) in alive, answers.get((r, p))) for r, p in set(answers) | alive]
    return FleetView(tuple(sorted(views, key=lambda v: _order(v.run, v.process))))

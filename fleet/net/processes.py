"""Ask a live fleet's processes who and where they are: the logic behind ``fleet ps``.

Each world and agent answers on its queryable (``fleet/<run>/ps/...``) with its
:class:`~fleet.protocol.ProcessInfo`, and holds a liveliness token. Functions over an open
:class:`zenoh.Session`, without any terminal, so they are tested over real loopback peers. Zenoh
delivers replies on its own threads; they are handed to the caller's thread through a queue,
waited on with a deadline, so Ctrl-C works.
"""

from __future__ import annotations

import queue
import threading
import time
from dataclasses import dataclass
from typing import Any

import zenoh

from fleet.protocol import Keys, Message, ProcessInfo, ProtocolError, ScenarioInfo, decode, parse_alive_key, parse_key

ASK_SLACK_S = 0.5  # s after a query's own timeout before its end is no longer awaited


def keys_of(run: str | None) -> Keys:
    return Keys(run) if run else Keys.every_run()


def next_within(q: queue.Queue, deadline: float | None, stop: threading.Event | None) -> Any:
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


class Asking:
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
        while (reply := next_within(self._q, self._deadline, None)) is not None and reply is not self._END:
            if reply.ok is not None:
                samples.append(reply.ok)
        return samples


def answers_as(samples: list[zenoh.Sample], msg_type: type[Message]) -> list:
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
        if msg.run != info.run or (isinstance(msg, ProcessInfo) and msg.process != info.process):
            continue
        good.append(msg)
    return good


def query_processes(session: zenoh.Session, run: str | None = None, timeout_s: float = 1.0) -> list[ProcessInfo]:
    """Every process's answer to one ``get("fleet/<run or *>/ps/**")``, within ``timeout_s``;
    sorted by run, the world first, then the vessels by id."""
    answers = answers_as(Asking(session, keys_of(run).ps_all, timeout_s).replies(), ProcessInfo)
    return sorted(answers, key=lambda a: _order(a.run, a.process))


def world_zid(session: zenoh.Session, run: str, timeout_s: float = 1.0) -> str | None:
    """The Zenoh id of ``run``'s world, from its ``fleet ps`` answer (None if none came within
    ``timeout_s``); when several processes answer on its key, the one that is this session's router."""
    claims = [a.zid for a in answers_as(Asking(session, Keys(run).ps_world, timeout_s).replies(), ProcessInfo)]
    routers = {str(z) for z in session.info.routers_zid()}
    return next((z for z in claims if z in routers), claims[0] if claims else None)


def fetch_scenario(session: zenoh.Session, run: str | None, timeout_s: float = 1.0) -> list[ScenarioInfo]:
    """The scenario each live run's world runs (``fleet/<run or *>/scenario``): its name and TOML
    text, one per run that answered, sorted by run."""
    by_run: dict[str, ScenarioInfo] = {}
    for answer in answers_as(Asking(session, keys_of(run).scenario, timeout_s).replies(), ScenarioInfo):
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
class ProcessList:
    """What :func:`list_processes` found."""


    processes: tuple[ProcessView, ...] = ()  # by run, the world first, then the vessels by id

    @property
    def empty(self) -> bool:
        return not self.processes

    def world_tick(self, run: str) -> int | None:
        """The tick of ``run``'s world, if it answered."""
        return next((p.info.tick for p in self.processes
                     if p.run == run and p.process == "world" and p.info is not None), None)


def list_processes(session: zenoh.Session, run: str | None = None, timeout_s: float = 1.0) -> ProcessList:
    """Ask every process of ``run`` (or of every run) who it is and where it is, and look for the
    liveliness tokens at the same time: a process whose token is present but that did not answer
    within ``timeout_s`` (stopped, or too busy) is listed without an answer.

    It returns as soon as every queryable has answered; a process that never answers makes it wait
    out ``timeout_s``. The answers of the others do not wait for it.
    """
    keys = keys_of(run)
    tokens = Asking(session, keys.alive_all, timeout_s, liveliness=True)
    answers = {(a.run, a.process): a for a in query_processes(session, run, timeout_s)}
    alive = set()
    for sample in tokens.replies():
        parsed = parse_alive_key(str(sample.key_expr))
        if parsed is not None:
            alive.add((parsed.run, parsed.process))
    views = [ProcessView(r, p, (r, p) in alive, answers.get((r, p))) for r, p in set(answers) | alive]
    return ProcessList(tuple(sorted(views, key=lambda v: _order(v.run, v.process))))


def process_names(answers: list[ProcessInfo]) -> dict[str, str]:
    """Zenoh id → the process whose answer claims it (``world``, ``usv/<id>``; several joined by
    ``+``, as when one session serves more than one)."""
    names: dict[str, set[str]] = {}
    for a in answers:
        names.setdefault(a.zid, set()).add(a.process)
    return {zid: "+".join(sorted(n)) for zid, n in names.items()}

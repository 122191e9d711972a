"""The outcome of a run, from its recorded messages alone (pure: messages in, figures out).

This is the one model of what happened in a run: ``fleet run``'s summary, ``fleet bag info`` and the
studies all read it. A new figure of a run belongs here.

Per docking attempt: the largest |x|, |y|, |ψ| tracking errors (true pose minus the reference the
agent tracked) over the steady part of the line — from 5 s after the attempt starts until the line's
end enters the prediction horizon (the brain's ``docking.duration`` − Np·T) — the distance from the
port when the attempt ends (or at the latch), whether it was captured, and the median and p99 solve
times. For formations: time to formation, the closest pair, near misses and collisions. For
missions: a timeline of phases.
Per vessel (:class:`VesselOutcome`): attempts started and failed, the first latch, abandoned, lost,
collisions and near misses, from the events.

It reads what the world published or accepted, on the keys of the run: what it rejected is recorded
on ``/rejected/<key>`` (:data:`fleet.protocol.REJECTED_PREFIX`), which no key of the key space is, and
so never counts here. Events count only from the process entitled to them
(:func:`fleet.protocol.trusted_event`): one vessel's event on another's key is ignored.
Event ``detail`` read here: ``latched`` — ``to`` the host, ``attempt`` the attempt number;
``position_error`` its distance from the port; ``collision`` / ``near_miss`` — ``other`` the second
vessel, or ``obstacle`` the obstacle's id; ``run_finished`` — ``ok``; ``bad_message`` — ``count``, the
bad messages it stands for (1 when absent). A log written by another tool may lack them: they are then unknown.
"""

from __future__ import annotations

import itertools
import math
from collections import defaultdict
from dataclasses import asdict, dataclass, field
from typing import Iterable

import numpy as np

from fleet.brains import EXTERNAL
from fleet.geometry import PAPER_LINE_S, Pose, docking_geometry, tracking_error
from fleet.protocol import Event, ProtocolError, Status, Truth, decode, parse_key, trusted_event
from fleet.scenario import Scenario

SETTLE_START = 5.0  # s after the attempt starts, as in the paper's figures
# The steady window ends this many control periods before the approach's end: the paper's horizon
# Np, over which the reference already stops at the port (the same for every brain, for comparison).
STEADY_MARGIN_TICKS = 10


@dataclass
class AttemptRow:
    vessel: str
    attempt: int
    start: float  # s, simulation time
    max_err_x: float  # m
    max_err_y: float  # m
    max_err_psi_deg: float
    port_error: float  # m, at the end of the attempt or at the latch
    captured: bool
    solve_ms_median: float
    solve_ms_p99: float


@dataclass
class PhaseSpan:
    """A span of a vessel's timeline in one phase (of :data:`fleet.protocol.Phase`) and attempt, s."""

    phase: str
    attempt: int
    start: float
    end: float


@dataclass
class VesselTimeline:
    vessel: str
    phases: list[PhaseSpan]
    attempts: int
    outcome: str  # "docked to X", "abandoned", "holding", ...


@dataclass
class VesselOutcome:
    """What happened to one vessel, from the recorded events."""

    vessel: str
    attempts_started: int = 0
    attempts_failed: int = 0
    latched_to: str | None = None  # of the first latch
    latched_attempt: int | None = None
    latched_t: float | None = None  # s
    latches: int = 0  # more than one when a fixed dock releases the vessel after each capture
    docking_abandoned: bool = False
    collisions: int = 0  # with vessels and obstacles
    near_misses: int = 0
    obstacle_collisions: dict[str, int] = field(default_factory=dict)  # obstacle id → its collisions with it
    lost: bool = False  # at the end of the run
    losses: int = 0  # times its agent was lost (a restarted agent rejoins)


@dataclass
class BrainFailure:
    """A ``brain_error`` event: the vessel's agent stopped there."""

    vessel: str
    brain: str
    tick: int
    t: float  # s
    error: str  # the exception's type
    message: str


@dataclass
class Summary:
    scenario: str
    kind: str  # the task's name
    duration: float
    ok: bool  # the task's verdict: the goal was met (and no brain failed)
    attempts: list[AttemptRow] = field(default_factory=list)
    time_to_formation: float | None = None
    min_distance: float | None = None
    min_distance_pair: tuple[str, str] | None = None
    near_misses: int = 0
    collisions: int = 0
    late_cmds: int = 0
    bad_messages: int = 0
    timeline: list[VesselTimeline] = field(default_factory=list)
    events: dict[str, int] = field(default_factory=dict)
    vessels: list[VesselOutcome] = field(default_factory=list)
    mission_complete: bool = False
    brains: dict[str, str] = field(default_factory=dict)  # vessel → the brain named for it
    brain_errors: list[BrainFailure] = field(default_factory=list)
    figures: dict = field(default_factory=dict)  # the task's, from its task_result event (empty: none recorded)
    task_error: str | None = None  # what the task raised, if it failed
    reason: str | None = None  # why the world ended the run (its run_finished: "goal met", "sensor error", …)
    world_error: str | None = None  # what a task, disturbance or sensor raised, ending the run

    def to_dict(self) -> dict:
        return asdict(self)


SUMMARISED = (Truth, Status, Event)  # the message types a summary is built from


def summarise(scenario: Scenario, messages: Iterable[tuple[str, bytes]], run: str | None = None,
              external: Iterable[str] = ()) -> Summary:
    """Build the summary of a run from its (key, payload) messages (only run ``run``'s, if given;
    ``external``: the vessels whose agents were the user's own, their brain ``external``)."""
    truth: dict[str, dict[int, Truth]] = defaultdict(dict)
    status: dict[str, dict[int, Status]] = defaultdict(dict)
    events: list[Event] = []
    for key, payload in messages:
        info = parse_key(key)
        if info is None or info.msg_type not in SUMMARISED or (run is not None and info.run != run):
            continue  # observations, commands and the clock say nothing the summary uses
        try:
            msg = decode(payload, info.msg_type)
        except ProtocolError:
            continue  # malformed messages are counted as bad_message events by the world
        if isinstance(msg, Truth):
            truth[info.vessel][msg.tick] = msg
        elif isinstance(msg, Status):
            status[info.vessel][msg.tick] = msg
        elif isinstance(msg, Event) and trusted_event(info, msg):
            events.append(msg)
    dt = scenario.sim.dt_control
    last_tick = max((max(t) for t in truth.values() if t), default=0)
    counts: dict[str, int] = defaultdict(int)
    for e in events:
        counts[e.kind] += 1
    failures = [BrainFailure(e.vessel, str(e.detail.get("brain")), e.tick, e.t, str(e.detail.get("error")),
                             str(e.detail.get("message"))) for e in events if e.kind == "brain_error"]
    external = set(external)
    s = Summary(scenario=scenario.name, kind=scenario.kind, duration=last_tick * dt,
                ok=_ok(scenario, events) and not failures, events=dict(counts), near_misses=counts["near_miss"],
                collisions=counts["collision"], late_cmds=counts["late_cmd"],
                bad_messages=bad_messages(events),
                vessels=vessel_outcomes(scenario.ids, events),
                mission_complete=counts["mission_complete"] > 0, brain_errors=failures,
                brains={v: EXTERNAL if v in external else scenario.brain_of(v)[0] for v in scenario.ids},
                figures=task_figures(events), task_error=_task_error(events), reason=_reason(events),
                world_error=_world_error(events))
    if scenario.docking is None or scenario.docking.order is not None:
        _formation_figures(scenario, truth, status, events, s)
    if scenario.docking is not None:
        s.attempts = _attempt_rows(scenario, truth, status, events)
        s.timeline = _timeline(scenario, truth, status, events, last_tick * dt)
    return s


def bad_messages(events: Iterable[Event]) -> int:
    """How many bad messages the ``bad_message`` events stand for (the world sums a flood's)."""
    def count(ev: Event) -> int:
        n = ev.detail.get("count")
        return n if isinstance(n, int) and not isinstance(n, bool) and n > 0 else 1

    return sum(count(ev) for ev in events if ev.kind == "bad_message")


def _detail_str(event: Event, name: str) -> str | None:
    value = event.detail.get(name)
    return value if isinstance(value, str) else None


def vessel_outcomes(ids: Iterable[str], events: Iterable[Event]) -> list[VesselOutcome]:
    """What happened to each vessel, from the run's trusted events (vessels named only by events
    are added after ``ids``)."""
    outcome = {v: VesselOutcome(v) for v in ids}

    def of(vessel: str | None) -> VesselOutcome | None:
        if vessel is None:
            return None
        if vessel not in outcome:
            outcome[vessel] = VesselOutcome(vessel)
        return outcome[vessel]

    for ev in events:
        o = of(ev.vessel)
        if o is None:
            continue
        elif ev.kind == "attempt_started":
            o.attempts_started += 1
        elif ev.kind == "attempt_failed":
            o.attempts_failed += 1
        elif ev.kind == "latched":
            o.latches += 1
            if o.latched_t is not None:
                continue
            attempt = ev.detail.get("attempt")
            o.latched_to = _detail_str(ev, "to")
            o.latched_attempt = attempt if isinstance(attempt, int) else o.attempts_started or None
            o.latched_t = ev.t
        elif ev.kind == "docking_abandoned":
            o.docking_abandoned = True
        elif ev.kind == "vessel_lost":
            o.lost = True
            o.losses += 1
        elif ev.kind == "vessel_rejoined":
            o.lost = False
        elif ev.kind in ("collision", "near_miss"):
            other = of(_detail_str(ev, "other"))  # another vessel; an obstacle's event has none
            for who in (o,) if other is None or other is o else (o, other):
                if ev.kind == "collision":
                    who.collisions += 1
                else:
                    who.near_misses += 1
            obstacle = _detail_str(ev, "obstacle")
            if ev.kind == "collision" and obstacle is not None:
                o.obstacle_collisions[obstacle] = o.obstacle_collisions.get(obstacle, 0) + 1
    return list(outcome.values())


def _ok(sc: Scenario, events: list[Event]) -> bool:
    finished = [e for e in events if e.kind == "run_finished"]
    return bool(finished) and bool(finished[-1].detail.get("ok"))


def task_figures(events: list[Event]) -> dict:
    """The task's figures, as the world published them at the end (but the task's name)."""
    results = [e for e in events if e.kind == "task_result"]
    return {k: v for k, v in results[-1].detail.items() if k != "task"} if results else {}


def _reason(events: list[Event]) -> str | None:
    finished = [e for e in events if e.kind == "run_finished"]
    return str(finished[-1].detail.get("reason")) if finished and "reason" in finished[-1].detail else None


PLUGIN_ERRORS = {"task_error": "task", "disturbance_error": "disturbance", "sensor_error": "sensor"}


def _world_error(events: list[Event]) -> str | None:
    """The first plug-in failure of the run, one line: ``sensor 'compass': ZeroDivisionError: …``."""
    e = next((e for e in events if e.kind in PLUGIN_ERRORS), None)
    if e is None:
        return None
    word = PLUGIN_ERRORS[e.kind]
    name = f" {e.detail[word]!r}" if word in e.detail else ""
    return f"{word}{name}: {e.detail.get('error')}: {e.detail.get('message')}"


def _task_error(events: list[Event]) -> str | None:
    errors = [e for e in events if e.kind == "task_error"]
    return f"{errors[-1].detail.get('error')}: {errors[-1].detail.get('message')}" if errors else None


def _formation_figures(sc: Scenario, truth, status, events: list[Event], s: Summary) -> None:
    reached = [e.t for e in events if e.kind == "formation_reached"]  # the task's judgement of the truth
    s.time_to_formation = reached[0] if reached else None
    best = (math.inf, None)
    ids = sorted(truth)
    for tick in sorted(truth[ids[0]]) if ids else []:
        for a, b in itertools.combinations(ids, 2):
            ta, tb = truth[a].get(tick), truth[b].get(tick)
            if ta is None or tb is None or (ta.latched_to == b or tb.latched_to == a):
                continue
            if sc.host_of(a) == b or sc.host_of(b) == a:
                continue  # a docking vessel must come close to its host
            d = math.hypot(ta.state[0] - tb.state[0], ta.state[1] - tb.state[1])
            if d < best[0]:
                best = (d, (a, b))
    if best[1] is not None:
        s.min_distance, s.min_distance_pair = best


def _port(sc: Scenario, vessel: str, truth, tick: int) -> Pose | None:
    """The port's true pose at ``tick``: the fixed dock, or on the host's truth of that tick."""
    ht = truth.get(sc.host_of(vessel), {}).get(tick)
    line = docking_geometry(sc, vessel, None if ht is None else Pose(*ht.state[:3]))
    return None if line is None else line.port_W


def line_duration(sc: Scenario, vessel: str) -> float:
    """s along the docking line of ``vessel``'s brain: its ``docking.duration`` parameter as the
    scenario gives it (the paper brain's and its subclasses'), else the paper's."""
    given = sc.brain_of(vessel)[1].get("docking")
    duration = given.get("duration") if isinstance(given, dict) else None
    return float(duration) if isinstance(duration, (int, float)) and duration > 0 else PAPER_LINE_S


def _attempt_rows(sc: Scenario, truth, status, events: list[Event]) -> list[AttemptRow]:
    dt = sc.sim.dt_control
    latches = {(e.vessel, int(e.detail["attempt"])): e for e in events if e.kind == "latched"}
    rows = []
    for v in sorted(status):
        steady_end = line_duration(sc, v) - STEADY_MARGIN_TICKS * dt
        by_attempt: dict[int, list[Status]] = defaultdict(list)
        for tick in sorted(status[v]):
            st = status[v][tick]
            if st.phase == "docking":
                by_attempt[st.attempt].append(st)
        for k, sts in sorted(by_attempt.items()):
            t0 = sts[0].tick * dt
            errs, solve = [], []
            for st in sts:
                solve.append(st.solve_ms)
                tr = truth[v].get(st.tick)
                if tr is None:
                    continue
                t_att = st.tick * dt - t0
                if SETTLE_START <= t_att <= steady_end + 1e-9:
                    errs.append(tracking_error(tr.state, st.ref))
            latch = latches.get((v, k))
            end_tick = round(latch.t / dt) if latch is not None else sts[-1].tick
            tr_end = truth[v].get(end_tick)
            port = _port(sc, v, truth, end_tick)
            latch_err = latch.detail.get("position_error") if latch is not None else None
            if isinstance(latch_err, (int, float)):
                port_err = float(latch_err)
            elif tr_end is not None and port is not None:
                port_err = math.hypot(tr_end.state[0] - port.x, tr_end.state[1] - port.y)
            else:
                port_err = math.nan
            e = np.abs(np.array(errs)) if errs else np.full((1, 3), math.nan)
            rows.append(AttemptRow(
                vessel=v, attempt=k, start=t0, max_err_x=float(e[:, 0].max()),
                max_err_y=float(e[:, 1].max()), max_err_psi_deg=float(np.degrees(e[:, 2].max())),
                port_error=port_err, captured=latch is not None,
                solve_ms_median=float(np.median(solve)), solve_ms_p99=float(np.percentile(solve, 99))))
    return rows


def _timeline(sc: Scenario, truth, status, events: list[Event], t_end: float) -> list[VesselTimeline]:
    dt = sc.sim.dt_control
    truth_at_end = {v: ts[max(ts)] for v, ts in truth.items() if ts}
    out = []
    for v in sc.ids:
        phases: list[PhaseSpan] = []
        for tick in sorted(status.get(v, {})):
            st = status[v][tick]
            t = tick * dt
            if not phases or (phases[-1].phase, phases[-1].attempt) != (st.phase, st.attempt):
                if phases:
                    phases[-1].end = t
                phases.append(PhaseSpan(st.phase, st.attempt, t, t_end))
        last = phases[-1].phase if phases else "silent"
        latched = [e for e in events if e.kind == "latched" and e.vessel == v]
        final = truth_at_end.get(v)
        if final is not None and final.latched_to is not None and latched:  # the truth, not the label
            outcome = f"docked to {final.latched_to} (attempt {latched[-1].detail['attempt']})"
        elif last == "docked":
            outcome = "announced docked, not latched"
        elif last == "abandoned":
            outcome = "docking abandoned"
        elif sc.kind == "mission" and sc.host_of(v) is None:
            outcome = "anchor: held station"
        else:
            outcome = last
        out.append(VesselTimeline(v, phases, max((p.attempt for p in phases), default=0), outcome))
    return out

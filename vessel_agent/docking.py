"""Docking: reference segments and the state machine of one vessel (paper §4, Fig. 16).

formed → (line formed, host ready) → approach → (settled at the origin) → docking, attempt k →
latched → docked; or not captured by the end of the attempt → returning → docking, attempt k+1;
``max_attempts`` exhausted → abandoned. Pure: the caller passes what it observed; :func:`readiness`
turns the neighbours' radio announcements into what the machine needs (docs/design.md, "Sequencing").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Mapping

import numpy as np

from fleet.geometry import DockingGeometry, Pose

if TYPE_CHECKING:
    from fleet.scenario import ScenarioKind
    from vessel_agent.paper_params import DockingTimings

SEGMENT_MIN_DURATION = 1e-9  # s: a segment from a pose to itself is reached at once


@dataclass(frozen=True)
class Segment:
    """A straight reference from ``start`` to ``end`` (poses in W) in ``duration`` s, then held."""

    start: Pose
    end: Pose
    duration: float

    def at(self, t: float) -> np.ndarray:
        """[x, y, ψ] reference at time t (s) since the segment began; ψ is the end heading."""
        s = min(max(t / self.duration, 0.0), 1.0) if self.duration > 0 else 1.0
        return np.array([self.start.x + s * (self.end.x - self.start.x),
                         self.start.y + s * (self.end.y - self.start.y), self.end.psi])


def docking_line(geometry: DockingGeometry, duration: float) -> Segment:
    """The timed reference of the docking line: from its origin to the port in ``duration`` s (eq. 28's
    line; the paper's 40 s), then held at the port."""
    return Segment(geometry.origin_W, geometry.port_W, duration)


def segment_at_speed(start: Pose, end: Pose, speed: float) -> Segment:
    """A segment sailed at ``speed`` (m/s); at least one control period long."""
    return Segment(start, end, max(math.hypot(end.x - start.x, end.y - start.y) / speed, SEGMENT_MIN_DURATION))


@dataclass(frozen=True)
class DockingState:
    phase: str  # a protocol Phase
    attempt: int  # 0 before the first attempt
    since_tick: int  # tick at which the phase began


@dataclass(frozen=True)
class DockingRules:
    attempt_ticks: int  # ticks in one attempt: (duration + settle) / dt
    max_attempts: int
    repeat_after_capture: bool  # run every attempt even after a capture (fixed-dock rehearsal)
    min_hold_ticks: int  # ticks the vessel must stay settled at the origin before an attempt
    max_hold_ticks: int  # then it starts anyway

    @classmethod
    def from_config(cls, d: "DockingTimings", dt: float) -> "DockingRules":
        """The rules of the paper brain's docking timings at control period ``dt`` (s)."""
        return cls(attempt_ticks=round((d.duration + d.settle) / dt), max_attempts=d.max_attempts,
                   repeat_after_capture=d.repeat_after_capture, min_hold_ticks=round(d.hold_min / dt),
                   max_hold_ticks=round(d.hold_max / dt))


@dataclass(frozen=True)
class Readiness:
    """What the neighbours' announcements tell a docking vessel this tick."""

    line_formed: bool  # every vessel has announced it is in its slot (latched: stays true)
    host_ready: bool  # the host is the anchor holding station, or has docked (always, for a fixed dock)
    host_abandoned: bool  # the host gave up docking: there is nothing to dock onto


def readiness(me: str, phase: str, line_formed: bool, announced: Mapping[str, str], fleet: list[str],
              host: str | None, host_is_anchor: bool, fixed_dock: bool) -> Readiness:
    """Readiness from the phases ``announced`` over the radio (vessel id → phase).

    ``line_formed`` is the value of the previous tick: once formed, the line stays formed.
    """
    line_formed = line_formed or (
        phase != "forming" and all(announced.get(v, "forming") != "forming" for v in fleet if v != me))
    host_phase = announced.get(host) if host is not None else None
    host_ready = fixed_dock or host_phase == "docked" or (host_is_anchor and host_phase == "formed")
    return Readiness(line_formed, host_ready, host_phase == "abandoned")


@dataclass(frozen=True)
class Observed:
    """What the vessel knows this tick, as the machine needs it."""

    tick: int
    line_formed: bool  # every vessel announced it is in its slot
    host_ready: bool  # the host is the anchor holding station, or has docked
    settled_ticks: int  # consecutive ticks settled at the target of the current segment
    latched: bool  # the latch's contact sensor
    host_abandoned: bool = False  # the host announced it gave up docking: nothing to dock onto


def step_docking(s: DockingState, o: Observed, r: DockingRules) -> tuple[DockingState, list[str]]:
    """One transition of the docking state machine; returns the new state and event kinds."""
    in_phase = o.tick - s.since_tick

    def to(phase: str, attempt: int | None = None) -> DockingState:
        return DockingState(phase, s.attempt if attempt is None else attempt, o.tick)

    def hold_done() -> bool:
        return (o.settled_ticks >= r.min_hold_ticks) or in_phase >= r.max_hold_ticks

    if s.phase in ("forming", "formed"):
        if o.host_abandoned:
            return to("abandoned"), ["docking_abandoned"]
        if o.line_formed and o.host_ready:
            return to("approach"), []
        return s, []
    if s.phase == "approach" and hold_done():
        return to("docking", 1), ["attempt_started"]
    if s.phase == "docking":
        if o.latched and not r.repeat_after_capture:
            return to("docked"), []
        if in_phase >= r.attempt_ticks:
            events = [] if o.latched else ["attempt_failed"]
            if s.attempt >= r.max_attempts:
                if o.latched:
                    return to("docked"), events
                return to("abandoned"), events + ["docking_abandoned"]
            return to("returning"), events
        return s, []
    if s.phase == "returning" and hold_done():
        return to("docking", s.attempt + 1), ["attempt_started"]
    return s, []


def start_state(kind: ScenarioKind) -> DockingState:
    """Initial state: a fixed-dock run starts its first attempt at once; a mission forms first."""
    if kind == "fixed_dock":
        return DockingState("docking", 1, 0)
    return DockingState("forming", 0, 0)


def mark_formed(s: DockingState, tick: int) -> DockingState:
    return replace(s, phase="formed", since_tick=tick) if s.phase == "forming" else s

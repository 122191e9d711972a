"""The rewards of the environments (docs/design.md, "Environments"): pure, from the truth and the
referee's events, for any task.

A controlled vessel is rewarded for what its task's briefing tells it (:mod:`fleet.task`), the
only part of the task its brain would know: after the control period from nT to (n+1)T, with
T = ``sim.dt_control`` and the true poses at (n+1)T, its reward is that of its kind, the first of

- docking (a fixed dock or a host): r = −T (w_cross_track e_ct + w_heading e_ψ) + w_progress
  (d(n) − d(n+1)) + w_latch l, where e_ct is the distance from the docking line (through its origin
  and the port, m), e_ψ the heading error to the port's heading (rad), d the distance to the port
  (m), l = 1 in the period it latches;
- formation (a slot): r = −T (w_slot e_slot + w_separation e_sep), where e_slot is the distance from
  its slot w^d(α) (m; the world's own formation criterion) and e_sep the sum over the other vessels
  (but its host or its docker) of how far they are inside ``formation.safe_distance`` (m);
- goal (a pose to reach and hold): r = −T (w_position e_pos + w_heading e_ψ) + w_progress
  (d(n) − d(n+1)), e_pos = d the distance from the goal (m), e_ψ the heading error to it (rad);
- waypoints: r = −T w_cross_track e_ct + w_progress (d(n) − d(n+1)), e_ct the distance from the
  current leg's line (from the waypoint before, or its start) and d the distance to the waypoint it
  sails for; the next leg begins when the task reports the waypoint passed (or missed);
- events (a task that briefs none of these): no shaping term;

plus, whatever the kind, − w_collision c + w_milestone (m⁺ − m⁻) + w_outcome o: c the collisions it
was in during the period, m⁺ the task's events of the period about it or about the whole run that
reach something (``formation_reached``, ``goal_reached``, ``waypoint_reached``), m⁻ those that miss
something (``waypoint_missed``), and o = ±1 once, in the period the task ends the run (+1 if it
judged it a success). The weights are :class:`RewardWeights`.
"""

from __future__ import annotations

import math
from typing import Literal, Mapping, Sequence

from pydantic import BaseModel, ConfigDict, Field

from fleet.geometry import DockingGeometry, Pose, cross_track, docking_geometry
from fleet.model import wrap_angle
from fleet.protocol import Event
from fleet.scenario import Scenario
from fleet.task import Briefing

RewardKind = Literal["docking", "formation", "goal", "waypoints", "events"]
REACHED = frozenset({"formation_reached", "goal_reached", "waypoint_reached"})  # a task's milestones
MISSED = frozenset({"waypoint_missed"})


class RewardWeights(BaseModel):
    """The weights of the reward terms (each ≥ 0); any left out takes its default."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    slot: float = Field(1.0, ge=0.0, description="per m from its slot, per s (formation)")
    separation: float = Field(10.0, ge=0.0, description="per m inside the safe distance of another, per s (formation)")
    cross_track: float = Field(1.0, ge=0.0, description="per m off the docking line or the leg, per s (docking, waypoints)")
    heading: float = Field(1.0, ge=0.0, description="per rad from the port's or the goal's heading, per s (docking, goal)")
    position: float = Field(1.0, ge=0.0, description="per m from the goal, per s (goal)")
    progress: float = Field(10.0, ge=0.0, description="per m closer to the port, the goal or the waypoint (docking, goal, waypoints)")
    latch: float = Field(10.0, ge=0.0, description="once, in the period it latches (docking)")
    collision: float = Field(10.0, ge=0.0, description="per collision it is in (all)")
    milestone: float = Field(10.0, ge=0.0, description="per milestone of its task reached, minus per one missed (all)")
    outcome: float = Field(10.0, ge=0.0, description="once, when the task ends the run: + if it succeeded, − if not (all)")


def kind_of(briefing: Briefing) -> RewardKind:
    """What a vessel is rewarded for, from its briefing."""
    if briefing.port is not None or briefing.host is not None:
        return "docking"
    if briefing.slot is not None:
        return "formation"
    if briefing.goal is not None:
        return "goal"
    return "waypoints" if briefing.waypoints else "events"


def collisions_of(vessel: str, events: Sequence[Event]) -> int:
    """How many of the world's ``collision`` events ``vessel`` is in."""
    return sum(e.kind == "collision" and vessel in (e.vessel, e.detail.get("other")) for e in events)


class VesselReward:
    """The reward of one controlled vessel over an episode: call :meth:`start` at its reset, then
    :meth:`terms` once a period. Its only state is what the progress term needs: d(n), and the leg."""

    def __init__(self, sc: Scenario, vessel: str, briefing: Briefing) -> None:
        self.sc, self.vessel, self.briefing = sc, vessel, briefing
        self.kind = kind_of(briefing)
        self.exempt = frozenset(v for v in sc.ids if sc.host_of(v) == vessel or sc.host_of(vessel) == v)
        self.fixed_dock = docking_geometry(sc) if briefing.port is not None else None
        self.leg = 0  # waypoints: the one it sails for
        self.distance: float | None = None  # d(n)

    def start(self, states: Mapping[str, Sequence[float]]) -> None:
        """The episode's first truth: d(0), the first leg."""
        self.leg = 0
        self.distance = self._target(states)[1]

    def geometry(self, states: Mapping[str, Sequence[float]]) -> DockingGeometry:
        """The docking line from the true poses: the fixed dock, or from its host's."""
        if self.fixed_dock is not None:
            return self.fixed_dock
        line = docking_geometry(self.sc, self.vessel, Pose(*states[self.briefing.host][:3]))
        assert line is not None  # a docking vessel docks onto the fixed dock or a host
        return line

    def _target(self, states: Mapping[str, Sequence[float]]) -> tuple[Pose | None, float | None]:
        """Where the progress term measures to, and the distance to it (None: nowhere)."""
        x, y = states[self.vessel][:2]
        b = self.briefing
        if self.kind == "docking":
            target = self.geometry(states).port_W
        elif self.kind == "goal":
            target = b.goal
        elif self.kind == "waypoints" and self.leg < len(b.waypoints):
            target = b.waypoints[self.leg]
        else:
            return None, None
        return target, math.hypot(x - target.x, y - target.y)

    def terms(self, states: Mapping[str, Sequence[float]], events: Sequence[Event] = (),
              outcome: int = 0) -> dict[str, float]:
        """The reward's terms for one control period (their units in the module's formulas), keyed by
        the weights' names, from the true states at its end, the world's events of the period (its
        own and the task's) and ``outcome`` (±1: the task ended the run, and how; 0: it did not).
        A kind with a target also holds ``distance``, d(n+1)."""
        x, y, psi = states[self.vessel][:3]
        mine = [e for e in events if e.vessel in (self.vessel, None)]
        out = {"collision": float(collisions_of(self.vessel, events)),
               "milestone": float(sum(e.kind in REACHED for e in mine) - sum(e.kind in MISSED for e in mine)),
               "outcome": float(outcome)}
        if self.kind == "formation":
            sx, sy = self.briefing.slot
            safe = self.sc.formation.safe_distance
            intrusion = sum(max(0.0, safe - math.hypot(x - s[0], y - s[1]))
                            for v, s in states.items() if v != self.vessel and v not in self.exempt)
            return {"slot": math.hypot(x - sx, y - sy), "separation": intrusion, **out}
        target, distance = self._target(states)
        if target is None:
            return out
        progress = 0.0 if self.distance is None else self.distance - distance
        if self.kind == "docking":
            geo = self.geometry(states)
            out |= {"cross_track": cross_track((x, y), geo.origin_W, target),
                    "heading": abs(wrap_angle(psi - target.psi)),
                    "latch": float(any(e.kind == "latched" and e.vessel == self.vessel for e in events))}
        elif self.kind == "goal":
            out |= {"position": distance, "heading": abs(wrap_angle(psi - target.psi))}
        else:
            before = self.briefing.waypoints[self.leg - 1] if self.leg else self.sc.vessel_config(self.vessel).pose
            out["cross_track"] = cross_track((x, y), before[:2], (target.x, target.y))
            passed = [int(e.detail["waypoint"]) for e in mine if e.kind in ("waypoint_reached", "waypoint_missed")
                      and e.vessel == self.vessel]
            if passed:  # the next leg: progress from here to the next waypoint
                self.leg = max(passed)
                _, after = self._target(states)
                self.distance = after
                return {**out, "progress": progress, "distance": distance if after is None else after}
        self.distance = distance
        return {**out, "progress": progress, "distance": distance}


# How each term enters the reward: −T·w (a rate), +w or −w (once).
_PER_SECOND = {"slot", "separation", "cross_track", "heading", "position"}
_SIGN = {"progress": 1.0, "latch": 1.0, "collision": -1.0, "milestone": 1.0, "outcome": 1.0}


def reward(weights: RewardWeights, terms_: Mapping[str, float], dt: float) -> float:
    """r of one control period of length ``dt`` (s) from its terms."""
    return sum((-dt if k in _PER_SECOND else _SIGN[k]) * getattr(weights, k) * v
               for k, v in terms_.items() if k != "distance")

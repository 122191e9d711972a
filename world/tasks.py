"""The built-in tasks: the referee's rules for what a run is for (docs/design.md, "The referee").

Each judges from the world's truth alone (:class:`fleet.task.Moment`): positions, latches, the
world's count of attempts, lost vessels, and the world's contact events. What a vessel announces
counts in one way only: a vessel that announces ``abandoned`` gives up, and the run fails.

- ``formation``: the line of ``[formation]`` (every vessel within ``formation.tolerance`` of its
  slot at once); the run lasts until ``sim.t_max``.
- ``fixed_dock``: one vessel docks onto the fixed dock of ``docking.port``; with ``attempts`` the
  run rehearses that many attempts, each given ``window`` s from the arming of the latch.
- ``mission``: the line forms, then the vessels of ``docking.order`` dock one onto another.
- ``station_keeping``: one vessel reaches a pose and holds it within a radius for a time.
- ``waypoints``: one vessel passes a sequence of waypoints, each within a radius, in order.

A vessel is *docked* when the world has latched it to its host (or the dock) and it is still
latched one control period later: it has seen its latch and holds it.
"""

from __future__ import annotations

import math
from pydantic import Field

from fleet.geometry import Pose, cross_track
from fleet.model import wrap_angle
from fleet.protocol import FIXED_DOCK
from fleet.scenario import Coordinate
from fleet.task import Briefing, Figure, Moment, Task, TaskContext, TaskEvent, TaskParams, TrueVessel, Verdict


class _Line:
    """Has the line formed? Every vessel within ``formation.tolerance`` of its slot (the first time)."""

    def __init__(self, ctx: TaskContext) -> None:
        sc = ctx.scenario
        self.tolerance = sc.formation.tolerance
        self.slots = {v: sc.slot(v) for v in sc.ids}
        self.reached_at: float | None = None
        self.closest: tuple[float, float | None] = (math.inf, None)  # (m, s) until it formed
        self.ends = sc.formation.start, sc.formation.end

    def briefing(self, vessel: str, **more) -> Briefing:
        """A vessel's part of the line: its slot, every slot, the line's ends, the tolerance."""
        return Briefing(slot=self.slots[vessel], line=self.ends, slots=self.slots, radius=self.tolerance, **more)

    def check(self, now: Moment) -> list[TaskEvent]:
        if self.reached_at is not None:
            return []
        slots = self.slots
        worst = max(math.hypot(vt.state[0] - slots[i][0], vt.state[1] - slots[i][1]) for i, vt in now.vessels.items())
        if worst < self.closest[0]:
            self.closest = worst, now.t
        if worst < self.tolerance:
            self.reached_at = now.t
            return [TaskEvent("formation_reached", None, {"tolerance": self.tolerance})]
        return []

    def figures(self) -> dict[str, Figure]:
        """When the line formed, and how close it came until then: the least, over time, of the
        largest distance of a vessel from its slot."""
        error, t = self.closest
        return {"time_to_formation_s": self.reached_at, "closest_line_m": error if t is not None else None,
                "closest_line_s": t}


def _fleet_of_two(ctx: TaskContext, kind: str) -> None:
    if len(ctx.scenario.ids) < 2:
        raise ValueError(f"a {kind} needs at least two vessels")


class Formation(Task):
    """Form the line of [formation]: every vessel within formation.tolerance of its slot, by sim.t_max."""

    def __init__(self, ctx: TaskContext) -> None:
        super().__init__(ctx)
        _fleet_of_two(ctx, "formation")
        if ctx.scenario.docking is not None:
            raise ValueError("a formation has no [docking]: name the task mission or fixed_dock")
        self.line = _Line(ctx)

    def judge(self, now: Moment) -> Verdict:
        events = self.line.check(now)
        return Verdict(over=False, ok=self.line.reached_at is not None, events=events)

    def figures(self) -> dict[str, Figure]:
        return self.line.figures()

    def briefing(self, vessel: str) -> Briefing:
        return self.line.briefing(vessel)


class _Docking:
    """Which dockers are docked: latched to their host now and at the previous period."""

    def __init__(self, hosts: dict[str, str]) -> None:
        self.hosts = hosts  # docker → what it docks onto (a vessel id or the fixed dock)
        self.was_latched: set[str] = set()
        self.docked: set[str] = set()

    def check(self, now: Moment) -> None:
        latched = {v for v, host in self.hosts.items() if now.vessels[v].latched_to == host}
        self.docked = latched & self.was_latched
        self.was_latched = latched

    def settled(self, v: str, vt: TrueVessel) -> bool:
        """The docker is done: docked, gave up, or lost."""
        return v in self.docked or vt.gave_up or vt.lost

    def all_docked(self, now: Moment) -> bool:
        return all(v in self.docked and not now.vessels[v].lost and not now.vessels[v].gave_up
                   for v in self.hosts)


class FixedDockParams(TaskParams):
    # Rehearse this many attempts (the paper's Fig. 10–15): the run ends when the last one's window
    # closes, docked or not, or when a window closes on it docked. None: it ends once it is docked.
    attempts: int | None = Field(None, ge=1, le=50, description="rehearse this many attempts; none: until docked")
    window: float = Field(45.0, gt=0, description="s each rehearsed attempt is given, from the arming of the latch")


class FixedDock(Task):
    """Dock the one vessel onto the fixed dock of docking.port; success: latched when the run ends."""

    Params = FixedDockParams

    def __init__(self, ctx: TaskContext) -> None:
        super().__init__(ctx)
        sc = ctx.scenario
        if sc.docking is None or sc.docking.port is None:
            raise ValueError("fixed_dock needs docking.port (the dock's pose [x, y, ψ] in W)")
        self.vessel = sc.ids[0]
        self.docking = _Docking({self.vessel: FIXED_DOCK})
        self.window_ticks = round(ctx.params.window / sc.sim.dt_control)
        self.dt = sc.sim.dt_control
        self.docked_at: float | None = None

    def judge(self, now: Moment) -> Verdict:
        d, p, vt = self.docking, self.ctx.params, now.vessels[self.vessel]
        d.check(now)
        if self.vessel in d.docked and self.docked_at is None:
            self.docked_at = now.t
        if p.attempts is None:
            over = d.settled(self.vessel, vt)
        else:
            closed = vt.attempt_start is not None and round((now.t - vt.attempt_start) / self.dt) > self.window_ticks
            # the last attempt's window closed, or one closed on it docked (it rehearses no more)
            over = vt.gave_up or vt.lost or (closed and (vt.attempts >= p.attempts or self.vessel in d.docked))
        return Verdict(over=over, ok=d.all_docked(now))

    def figures(self) -> dict[str, Figure]:
        return {"docked": sorted(self.docking.docked), "first_docked_s": self.docked_at}

    def briefing(self, vessel: str) -> Briefing:
        d = self.ctx.scenario.docking
        return Briefing(port=Pose(*d.port), docking=d, attempts=self.ctx.params.attempts)


class Mission(Task):
    """Form the line, then dock the vessels of docking.order one onto another; success: all latched."""

    def __init__(self, ctx: TaskContext) -> None:
        super().__init__(ctx)
        sc = ctx.scenario
        _fleet_of_two(ctx, "mission")
        if sc.docking is None or sc.docking.order is None:
            raise ValueError("mission needs docking.order (the vessels that dock, first to last)")
        self.line = _Line(ctx)
        self.docking = _Docking({v: sc.host_of(v) for v in sc.ids if sc.host_of(v) is not None})
        self.docked_at: dict[str, float] = {}

    def judge(self, now: Moment) -> Verdict:
        events = self.line.check(now)
        d = self.docking
        d.check(now)
        for v in d.docked:
            self.docked_at.setdefault(v, now.t)
        over = all(d.settled(v, now.vessels[v]) for v in d.hosts)
        return Verdict(over=over, ok=d.all_docked(now), events=events)

    def figures(self) -> dict[str, Figure]:
        order = self.ctx.scenario.docking.order
        return {**self.line.figures(),
                "docked": [v for v in order if v in self.docking.docked],
                "docked_at_s": [self.docked_at[v] for v in order if v in self.docked_at]}

    def briefing(self, vessel: str) -> Briefing:
        sc = self.ctx.scenario
        return self.line.briefing(vessel, host=sc.host_of(vessel), docking=sc.docking)


def _one_vessel(ctx: TaskContext, vessel: str | None, kind: str) -> str:
    ids = ctx.scenario.ids
    if vessel is None:
        return ids[0]
    if vessel not in ids:
        raise ValueError(f"{kind}: task.vessel {vessel!r} is not a vessel of the scenario ({', '.join(ids)})")
    return vessel


class StationKeepingParams(TaskParams):
    vessel: str | None = Field(None, description="the vessel that keeps station; none: the first")
    pose: tuple[Coordinate, Coordinate, Coordinate] = Field(description="[x, y, ψ] in W, m and rad")
    radius: float = Field(0.5, gt=0, description="m from the pose that counts as on station")
    hold: float = Field(30.0, gt=0, description="s to stay within the radius without leaving it")


class StationKeeping(Task):
    """Reach a pose and hold it within a radius for a time (VRX's station keeping)."""

    Params = StationKeepingParams

    def __init__(self, ctx: TaskContext) -> None:
        super().__init__(ctx)
        self.vessel = _one_vessel(ctx, ctx.params.vessel, "station_keeping")
        self.goal = Pose(*ctx.params.pose)
        self.hold_ticks = round(ctx.params.hold / ctx.scenario.sim.dt_control)
        self.arrived_at: float | None = None
        self.inside_since: int | None = None  # tick since which it has stayed inside
        self.n = self.inside = 0  # ticks since arrival, and of them inside
        self.sq_pos = self.sq_psi = self.max_pos = self.max_psi = 0.0

    def judge(self, now: Moment) -> Verdict:
        p, vt = self.ctx.params, now.vessels[self.vessel]
        x, y, psi = vt.state[:3]
        e_pos, e_psi = math.hypot(x - self.goal.x, y - self.goal.y), abs(wrap_angle(psi - self.goal.psi))
        inside = e_pos <= p.radius
        events = []
        if inside and self.arrived_at is None:
            self.arrived_at = now.t
            events.append(TaskEvent("goal_reached", self.vessel, {"position_error": e_pos}))
        if self.arrived_at is not None:
            self.n += 1
            self.inside += inside
            self.sq_pos, self.sq_psi = self.sq_pos + e_pos ** 2, self.sq_psi + e_psi ** 2
            self.max_pos, self.max_psi = max(self.max_pos, e_pos), max(self.max_psi, e_psi)
        self.inside_since = (self.inside_since if self.inside_since is not None else now.tick) if inside else None
        held = self.inside_since is not None and now.tick - self.inside_since >= self.hold_ticks
        over = held or vt.lost or vt.gave_up
        return Verdict(over=over, ok=held and not vt.lost and not vt.gave_up, events=events)

    def figures(self) -> dict[str, Figure]:
        n = self.n
        return {"time_to_arrive_s": self.arrived_at,
                "rms_position_error_m": math.sqrt(self.sq_pos / n) if n else None,
                "max_position_error_m": self.max_pos if n else None,
                "rms_heading_error_deg": math.degrees(math.sqrt(self.sq_psi / n)) if n else None,
                "max_heading_error_deg": math.degrees(self.max_psi) if n else None,
                "fraction_inside": self.inside / n if n else None}

    def briefing(self, vessel: str) -> Briefing:
        if vessel != self.vessel:
            return Briefing()
        return Briefing(goal=self.goal, radius=self.ctx.params.radius)


class WaypointsParams(TaskParams):
    vessel: str | None = Field(None, description="the vessel that sails them; none: the first")
    points: tuple[tuple[Coordinate, Coordinate], ...] = Field(min_length=1, max_length=1000,
                                                              description="[[x, y], …] in W, m, in order")
    radius: float = Field(1.0, gt=0, description="m: a waypoint is passed within this distance")
    max_distance: float = Field(10_000.0, gt=0, description="m: no waypoint farther than this from the start")


class Waypoints(Task):
    """Pass a sequence of waypoints, each within a radius, in order (VRX's wayfinding).

    The next waypoint is passed once the vessel is within the radius of it; entering the radius of a
    later one first passes that one and misses those between (the run then fails). A waypoint the
    vessel starts inside of counts only for the first leg.
    """

    Params = WaypointsParams

    def __init__(self, ctx: TaskContext) -> None:
        super().__init__(ctx)
        p = ctx.params
        self.vessel = _one_vessel(ctx, p.vessel, "waypoints")
        x0, y0, _ = ctx.scenario.vessel_config(self.vessel).pose
        for k, (x, y) in enumerate(p.points, 1):
            if math.hypot(x - x0, y - y0) > p.max_distance:
                raise ValueError(f"waypoints: point {k} [{x:g}, {y:g}] is {math.hypot(x - x0, y - y0):.0f} m from "
                                 f"{self.vessel}'s start, beyond task.max_distance = {p.max_distance:g} m")
        self.starts = [(x0, y0), *p.points[:-1]]  # where each leg begins
        self.next = 0  # the waypoint sailed for
        self.leg_start_t = 0.0
        self.leg_times: list[float] = []
        self.cross_track: list[float] = []  # RMS per leg, m
        self._sq, self._n = 0.0, 0
        self.missed = 0
        # the waypoints it was inside the radius of a period ago (at the start: where it starts)
        self.was_inside = {j for j, (x, y) in enumerate(p.points) if math.hypot(x - x0, y - y0) <= p.radius}

    def judge(self, now: Moment) -> Verdict:
        p, vt = self.ctx.params, now.vessels[self.vessel]
        pts = p.points
        x, y = vt.state[0], vt.state[1]
        events = []
        if self.next < len(pts):
            self._sq += cross_track((x, y), self.starts[self.next], pts[self.next]) ** 2
            self._n += 1
            inside = {j for j in range(self.next, len(pts)) if math.hypot(x - pts[j][0], y - pts[j][1]) <= p.radius}
            # the next waypoint is reached inside its radius; a later one only on entering it (skipping)
            hit = min((j for j in inside if j == self.next or j not in self.was_inside), default=None)
            self.was_inside = inside
            if hit is not None:
                for j in range(self.next, hit):
                    events.append(TaskEvent("waypoint_missed", self.vessel, {"waypoint": j + 1}))
                self.missed += hit - self.next
                events.append(TaskEvent("waypoint_reached", self.vessel, {"waypoint": hit + 1}))
                self.leg_times.append(now.t - self.leg_start_t)
                self.cross_track.append(math.sqrt(self._sq / self._n))
                self.leg_start_t, self._sq, self._n, self.next = now.t, 0.0, 0, hit + 1
        over = self.next == len(pts) or vt.lost or vt.gave_up
        ok = self.next == len(pts) and self.missed == 0 and not vt.lost and not vt.gave_up
        return Verdict(over=over, ok=ok, events=events)

    def figures(self) -> dict[str, Figure]:
        return {"passed": len(self.leg_times), "missed": self.missed + len(self.ctx.params.points) - self.next,
                "leg_time_s": self.leg_times, "cross_track_rms_m": self.cross_track}

    def briefing(self, vessel: str) -> Briefing:
        if vessel != self.vessel:
            return Briefing()
        pts = self.ctx.params.points
        return Briefing(radius=self.ctx.params.radius, waypoints=tuple(
            Pose(x, y, math.atan2(y - y0, x - x0)) for (x0, y0), (x, y) in zip(self.starts, pts)))


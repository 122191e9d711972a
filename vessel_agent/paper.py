"""The paper's brain (``paper``, the default): PDE formation law, APF avoidance, ILMPC, docking machine.

Built from named parts that another brain may reuse one by one (docs/design.md, "Brains"): the
formation law (:mod:`vessel_agent.guidance`, eq. 16–18), the avoidance field (eq. 19–23, same module),
the tracker (:class:`vessel_agent.ilmpc.Ilmpc`, eq. 26–30) and the docking state machine
(:mod:`vessel_agent.docking`). A subclass swaps one: :meth:`PaperBrain.guide` is the formation law,
:meth:`PaperBrain.make_tracker` the tracker (``pid`` and ``consensus`` do exactly that).

It knows only what it receives: its own navigation state, its neighbours' relative poses in its
body frame, what they announced over the radio, and its latch sensor. :meth:`PaperBrain.step` reads
top to bottom as the pipeline of one control period:

1. **perceive** — neighbours' poses in W, announcements, the docking geometry from the host's pose;
2. **guide** — the formation velocity of eq. 16–23 and the distance from the slot;
3. **decide** — the phase: formed, readiness (line formed, host ready or abandoned), docking machine;
4. **reference** — what to track over the horizon in this phase;
5. **learn** — during an attempt, store this step's tracking error in the ILC memory (eq. 29);
6. **solve** — the tracker (the ILMPC of eq. 26–30);
7. **report** — the decision: thrust, announcement, and what it logs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Protocol

import numpy as np

from fleet.brain import (Brain, BrainContext, BrainEvent, Decision, Observation, dock_of, inbox, neighbours_W,
                         obstacle_points_W)
from fleet.sensor import ObstaclesReading
from fleet.geometry import DockingGeometry, Pose, tracking_error
from fleet.model import body_to_world, wrap_angle
from fleet.protocol import InboxEntry
from vessel_agent import guidance
from vessel_agent.docking import (
    DockingRules,
    DockingState,
    Observed,
    Segment,
    docking_line,
    mark_formed,
    readiness,
    segment_at_speed,
    start_state,
    step_docking,
)
from vessel_agent.ilmpc import IlcMemory, Ilmpc, Solution, TrackingProblem
from vessel_agent.paper_params import ControllerParams, FormationGains, PaperParams
from vessel_agent.route import Route

__all__ = ["ControllerParams", "FormationGains", "PaperBrain", "PaperParams", "Tracker", "ilmpc_of", "tracking_problem"]

SETTLED_POSITION = 0.02  # m from the segment's end
SETTLED_SPEED = 0.02  # m/s


class Tracker(Protocol):
    """What follows the reference: the ILMPC, or any controller with the same step."""

    horizon: int  # Np: the reference covers ticks n … n+Np
    obstacle_slots: int  # how many other vessels it keeps clear of (0: it takes none)

    def solve(self, x0: np.ndarray, y_ref: np.ndarray, e_ilc: np.ndarray | None = None,
              obstacles_W: np.ndarray | None = None) -> Solution:
        """x0 (6,) sensed state; y_ref (Np, 3) at n+1 … n+Np in W; e_ilc (Np, 3) or None; obstacles (k, 2)."""
        ...


@dataclass(frozen=True)
class Perception:
    """What the vessel knows this tick, in W."""

    tick: int
    t: float
    nav: np.ndarray  # (6,) [x, y, ψ] in W, [u, v, r] in B, as sensed
    others_W: dict[str, Pose]  # sensed neighbours
    announced: dict[str, InboxEntry]  # the latest announcement of each vessel heard over the radio
    latched_to: str | None  # the latch's contact sensor
    geometry: DockingGeometry | None  # port and line origin, if this vessel docks and sees its host
    obstacles_W: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # (K, 2) nearest points sensed

    @property
    def me_W(self) -> np.ndarray:
        return self.nav[:2]


@dataclass(frozen=True)
class Guidance:
    velocity_W: np.ndarray  # (2,) m/s, eq. 23 (zero outside the formation phases)
    slot_error: float | None  # m from the slot relative to the neighbours; None: a neighbour unseen


@dataclass(frozen=True)
class Reference:
    y_W: np.ndarray  # (Np + 1, 3) [x, y, ψ] at ticks n … n+Np, headings unwrapped near ours
    ilc_window_W: np.ndarray | None  # (Np, 3) ILC memory at n+1 … n+Np, or None


@dataclass
class DockingRole:
    """The docking part of an agent: only vessels that dock have one."""

    host: str | None  # the vessel it docks onto; None for a fixed dock
    host_is_anchor: bool  # the host does not dock itself: it holds station
    rules: DockingRules
    ilc: IlcMemory  # e_k(n) of eq. 29, in the port frame


def tracking_problem(ctx: BrainContext) -> TrackingProblem:
    """The controller's problem of one vessel: its own prediction model and its ``controller`` parameters."""
    c = ctx.params.controller
    return TrackingProblem(
        params=ctx.model, dt=ctx.dt, Np=c.Np, Nc=c.Nc, Q=c.Q, R=c.R, output_offset=ctx.output_offset,
        predict_substeps=c.predict_substeps, sqp_iterations=c.sqp_iterations,
        separation=ctx.safe_distance + c.separation_margin if c.separation else 0.0)


def ilmpc_of(ctx: BrainContext) -> Ilmpc:
    """The ILMPC of a vessel, as its ``controller`` parameters configure it."""
    c = ctx.params.controller
    return Ilmpc(tracking_problem(ctx), c.solver, compiled=c.compiled)


class PaperBrain(Brain):
    """The paper's: PDE formation law, APF avoidance, ILMPC tracker with ILC, the docking machine.

    Its parameters are the paper's controller, formation gains and docking timings
    (``controller``, ``formation``, ``docking``); its briefing gives its line, its host or dock, the
    docking line and the capture envelope. Told a place to go (a goal or waypoints in its briefing),
    it sails there leg by leg at ``route_speed`` (:class:`vessel_agent.route.Route`) with the same
    tracker, and holds the last pose. Alone and told nothing (no line, nothing to dock), it holds
    where it starts.
    """

    Params = PaperParams

    @classmethod
    def prepare(cls, ctx: BrainContext) -> None:
        """Compile the vessel's controller (once: it is cached on disk), before the agents start."""
        if ctx.params.controller.compiled:
            ilmpc_of(ctx)

    def make_tracker(self) -> Tracker:
        """The part that follows the reference: the ILMPC of its ``controller`` parameters."""
        return ilmpc_of(self.ctx)

    def __init__(self, ctx: BrainContext) -> None:
        super().__init__(ctx)
        b = self.briefing = ctx.briefing
        self.id = vessel = ctx.vessel
        self.mpc = self.make_tracker()
        self.dt = ctx.dt
        self._ids = ids = list(ctx.fleet)  # in line order
        self._slots: dict[str, np.ndarray] = {}  # w^d of the vessels asked for so far (see _slot)
        (x0, y0), (x1, y1) = b.line or ((0.0, 0.0), (1.0, 0.0))
        self._line_heading = math.atan2(y1 - y0, x1 - x0)
        self.index = ids.index(vessel)
        lined = b.line is not None and len(ids) > 1
        self.law = guidance.FormationLaw.from_config(ctx.params.formation, len(ids) - 1) if lined else None
        # with an obstacles sensor, the avoidance field acts on a route too (an extension beyond the paper)
        self._sees_obstacles = any(s.reading is ObstaclesReading for s in ctx.sensors.values())
        self._avoid = (self.law or guidance.FormationLaw.from_config(ctx.params.formation, max(len(ids) - 1, 1))
                       if self._sees_obstacles else None)
        self.role = "leader" if self.index in (0, len(ids) - 1) else "follower"
        self._tolerance = b.radius if b.line is not None else 0.0  # m from its slot that counts as formed
        self.mission = b.docking is not None and b.docking.order is not None  # form, then dock: hold once formed
        self.docking = self._docking_role(ctx)
        self.state = (start_state("fixed_dock" if b.port is not None else "mission") if self.docking
                      else DockingState("forming", 0, 0))
        self.segment: Segment | None = None  # the approach or return leg being sailed
        self.hold: Pose | None = None  # station held once the line is formed or after latching
        self.settled_ticks = 0
        self.line_formed = False
        self._started = False  # has it seen its first observation (a restarted agent starts late)
        self.speed = ctx.params.route_speed  # its Params subclass PaperParams
        self.route = Route.of(b, self.speed)  # a place to go instead of a line to form

    @staticmethod
    def _docking_role(ctx: BrainContext) -> DockingRole | None:
        b = ctx.briefing
        if b.docking is None or (b.port is None and b.host is None):
            return None
        rules = DockingRules.from_config(ctx.params.docking, ctx.dt)
        if b.attempts is not None:  # a rehearsal: every attempt the task gives is sailed, latched or not
            rules = replace(rules, max_attempts=b.attempts, repeat_after_capture=True)
        return DockingRole(host=b.host, host_is_anchor=b.host is not None and b.host not in (b.docking.order or ()),
                           rules=rules, ilc=IlcMemory(rules.attempt_ticks + 1))

    # -- one control period --------------------------------------------------------------------
    def step(self, obs: Observation) -> Decision:
        seen = self._perceive(obs)
        if self.route is None and self.law is None and self.docking is None:  # alone, asked nothing: stay
            self.route = Route((Pose(*obs.nav[:3]),), 0.25, self.speed)
        if self.route is None:
            guided = self.guide(seen)
            events = self._decide(seen, guided)
        else:  # sailing a route: no line to form, nothing to dock
            guided, events = Guidance(np.zeros(2), None), []
        ref = self._reference(seen, guided)
        self._learn(seen)
        sol = self.mpc.solve(seen.nav, ref.y_W[1:], ref.ilc_window_W, self._obstacles(seen))
        self._track_settling(seen.nav)
        return self._report(seen, guided, ref, sol, events)

    # 1. perceive -----------------------------------------------------------------------------
    def _perceive(self, obs: Observation) -> Perception:
        others = neighbours_W(obs)
        seen = Perception(obs.tick, obs.t, np.asarray(obs.nav), others, inbox(obs), obs.latched_to,
                          self._geometry(others))
        return replace(seen, obstacles_W=obstacle_points_W(obs, self.ctx)) if self._sees_obstacles else seen

    def _geometry(self, others: dict[str, Pose]) -> DockingGeometry | None:
        role = self.docking
        if role is None:
            return None
        return dock_of(self.ctx, None if role.host is None else others.get(role.host))

    # 2. guide --------------------------------------------------------------------------------
    def guide(self, seen: Perception) -> Guidance:
        """The formation law with the avoidance field: the paper's eq. 16–23 (a part to swap)."""
        if self.state.phase not in ("forming", "formed"):
            return Guidance(np.zeros(2), 0.0)
        ids, i, me = self._ids, self.index, seen.me_W
        slot = self._slot(self.id)
        rel_others = self._around(seen)
        if self.role == "leader":
            err = slot - me
            v = guidance.formation_velocity(self.law, role="leader", rel_others_W=rel_others, slot_error_W=err)
            return Guidance(v, float(np.linalg.norm(err)))
        left, right = seen.others_W.get(ids[i - 1]), seen.others_W.get(ids[i + 1])
        if left is None or right is None:  # a neighbour out of sensing range: only avoid others
            v = guidance.formation_velocity(self.law, role="leader", rel_others_W=rel_others,
                                            slot_error_W=np.zeros(2))
            return Guidance(v, None)
        rl, rr = np.array([left.x, left.y]) - me, np.array([right.x, right.y]) - me
        sl = self._slot(ids[i - 1]) - slot
        sr = self._slot(ids[i + 1]) - slot
        v = guidance.formation_velocity(self.law, role="follower", rel_others_W=rel_others,
                                        rel_left_W=rl, rel_right_W=rr, slot_rel_left_W=sl,
                                        slot_rel_right_W=sr)
        # Distance from the slot relative to the neighbours: (w_i − mean of neighbours) − (same for w^d).
        return Guidance(v, float(np.linalg.norm((rl + rr) / 2 - (sl + sr) / 2)))

    def _slot(self, vessel: str) -> np.ndarray:
        """w^d of a vessel in W (its briefing's line), made an array once per vessel; read-only."""
        slot = self._slots.get(vessel)
        if slot is None:
            slot = self._slots[vessel] = np.array(self.briefing.slots[vessel])
            slot.flags.writeable = False
        return slot

    # 3. decide -------------------------------------------------------------------------------
    def _decide(self, seen: Perception, guided: Guidance) -> list[str]:
        """Update the phase; returns the event kinds of this tick."""
        events = ["attempt_started"] if seen.tick == 0 and self.state.phase == "docking" else []
        if seen.tick > 0 and not self._started and seen.latched_to is not None and self.docking is not None:
            # a restarted agent whose vessel is still latched: it is docked, and holds there
            prev, self.state = self.state, DockingState("docked", 0, seen.tick)
            self._enter(prev, seen)
        self._started = True
        if guided.slot_error is not None and guided.slot_error < self._tolerance:
            self.state = mark_formed(self.state, seen.tick)
        role = self.docking
        ready = readiness(self.id, self.state.phase, self.line_formed,
                          {v: e.phase for v, e in seen.announced.items()}, self._ids,
                          role.host if role else None, role is not None and role.host_is_anchor,
                          fixed_dock=role is not None and role.host is None)
        self.line_formed = ready.line_formed
        if role is None or not (seen.geometry is not None or self.state.phase == "docking" or ready.host_abandoned):
            return events
        prev = self.state
        self.state, new_events = step_docking(
            prev, Observed(seen.tick, ready.line_formed, ready.host_ready, self.settled_ticks,
                           seen.latched_to is not None, host_abandoned=ready.host_abandoned), role.rules)
        if self.state != prev:
            self._enter(prev, seen)
        return events + new_events

    def _enter(self, prev: DockingState, seen: Perception) -> None:
        """Set up the reference of the phase just entered (and close the attempt just left)."""
        nav, geometry, d = seen.nav, seen.geometry, self.ctx.params.docking
        here = Pose(nav[0], nav[1], nav[2])
        phase = self.state.phase
        self.settled_ticks = 0
        if prev.phase == "docking":
            self.docking.ilc.finish_attempt()
        if phase == "approach":
            self.segment = segment_at_speed(here, geometry.origin_W, d.approach_speed)
        elif phase == "returning":
            self.segment = Segment(here, geometry.origin_W, d.return_duration)
        elif phase in ("docked", "abandoned"):
            self.hold = Pose(here.x, here.y, geometry.port_W.psi if geometry else here.psi)

    # 4. reference ----------------------------------------------------------------------------
    def _docking_line(self, geometry: DockingGeometry) -> Segment:
        return docking_line(geometry, self.ctx.params.docking.duration)

    def _reference(self, seen: Perception, guided: Guidance) -> Reference:
        Np, dt, phase, tick, nav = self.mpc.horizon, self.dt, self.state.phase, seen.tick, seen.nav
        steps = np.arange(Np + 1)
        heading = self._line_heading
        window = None
        if self.route is not None:
            y_ref = self.route.reference(tick, nav, steps, dt)
            if self._avoid is not None:  # the avoidance field's push, added along the horizon
                v_route = (y_ref[1, :2] - y_ref[0, :2]) / dt
                push = guidance.with_avoidance(self._avoid, v_route, self._around(seen)) - v_route
                y_ref = y_ref.copy()
                y_ref[:, :2] += np.outer(steps * dt, push)
        elif phase == "docking" and seen.geometry is not None:
            line = self._docking_line(seen.geometry)
            n = tick - self.state.since_tick
            y_ref = np.array([line.at((n + i) * dt) for i in steps])
            ilc = self.docking.ilc
            if self.ctx.params.controller.ilc and ilc.attempts > 0:
                psi_P = seen.geometry.port_W.psi
                window = np.array([_rotate(e, psi_P) for e in ilc.window(n + 1, Np)])
        elif phase in ("approach", "returning") and self.segment is not None:
            t = (tick - self.state.since_tick) * dt
            y_ref = np.array([self.segment.at(t + i * dt) for i in steps])
        elif phase in ("docked", "abandoned") and self.hold is not None:
            y_ref = np.tile(np.array(self.hold), (Np + 1, 1))
        elif phase in ("forming", "formed") and not (self.line_formed and self.mission):
            v = guided.velocity_W
            y_ref = np.array([[nav[0] + v[0] * i * dt, nav[1] + v[1] * i * dt, heading] for i in steps])
        else:  # the line is formed: hold the station reached
            if self.hold is None:
                self.hold = Pose(nav[0], nav[1], heading)
            y_ref = np.tile(np.array(self.hold), (Np + 1, 1))
        return Reference(_unwrap(y_ref, nav[2]), window)

    # 5. learn --------------------------------------------------------------------------------
    def _learn(self, seen: Perception) -> None:
        """During an attempt, store y(n) − y_ref(n) in the port frame P (eq. 29's e_k)."""
        if self.state.phase != "docking" or seen.geometry is None:
            return
        n = seen.tick - self.state.since_tick
        ref = self._docking_line(seen.geometry).at(n * self.dt)
        nav = seen.nav
        err_W = np.array(tracking_error(nav, ref))
        self.docking.ilc.record(n, _rotate(err_W, -seen.geometry.port_W.psi))

    # 6. solve: the obstacles the NMPC keeps clear of ----------------------------------------------
    def _obstacles(self, seen: Perception) -> np.ndarray | None:
        """Other vessels to keep clear of, nearest first (not while docking: the host must be reached;
        none when the problem has no separation constraint, which would ignore them)."""
        routed = self.route is not None and self._sees_obstacles
        if not (routed or self.state.phase in ("forming", "formed")) or not self.mpc.obstacle_slots:
            return None
        me = seen.me_W
        pts = sorted([np.array([p.x, p.y]) for p in seen.others_W.values()] + list(seen.obstacles_W),
                     key=lambda q: float(np.linalg.norm(q - me)))
        return np.array(pts) if pts else None

    def _around(self, seen: Perception) -> np.ndarray:
        """(K, 2) w_m − w_i of every other vessel sensed and every obstacle's nearest point: what the
        avoidance field (eq. 19–23) pushes away from."""
        rel = np.array([(p.x, p.y) for p in seen.others_W.values()]).reshape(-1, 2) - seen.me_W
        return np.concatenate([rel, seen.obstacles_W - seen.me_W]) if len(seen.obstacles_W) else rel

    def _track_settling(self, nav: np.ndarray) -> None:
        """Count consecutive ticks at the end of the current segment, nearly still."""
        seg = self.segment
        if seg is None or self.state.phase not in ("approach", "returning"):
            self.settled_ticks = 0
            return
        near = math.hypot(nav[0] - seg.end.x, nav[1] - seg.end.y) < SETTLED_POSITION
        still = math.hypot(nav[3], nav[4]) < SETTLED_SPEED
        self.settled_ticks = self.settled_ticks + 1 if near and still else 0

    # 7. report -------------------------------------------------------------------------------
    def _report(self, seen: Perception, guided: Guidance, ref: Reference, sol: Solution,
                events: list[str]) -> Decision:
        s = self.state
        detail = {"attempt": s.attempt, "phase": s.phase}
        return Decision(thrust=sol.thrust, latch=s.phase in ("docking", "docked"), phase=s.phase, attempt=s.attempt,
                        docked_to=seen.latched_to if s.phase == "docked" else None,
                        ref=ref.y_W[0], pred=sol.pred, cost=sol.cost, solve_ms=sol.solve_ms, solver_ok=sol.ok,
                        formation_error=guided.slot_error, events=[BrainEvent(k, detail) for k in events])


def _rotate(e: np.ndarray, psi: float) -> np.ndarray:
    """Rotate the position part of an output error [ex, ey, eψ] by ψ (rad)."""
    ex, ey = body_to_world(float(e[0]), float(e[1]), psi)
    return np.array([ex, ey, e[2]])


def _unwrap(y_ref: np.ndarray, psi_now: float) -> np.ndarray:
    """Shift reference headings by multiples of 2π to lie within π of the current heading."""
    out = y_ref.copy()
    out[:, 2] = psi_now + np.array([wrap_angle(p - psi_now) for p in y_ref[:, 2]])
    return out

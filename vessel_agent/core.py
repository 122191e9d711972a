"""One vessel's brain: observation in, thruster command and status out (no I/O, no clock).

It knows only what it receives: its own navigation state, its neighbours' relative poses in its
body frame, what they announced over the radio, and its latch sensor. From that it runs the
formation guidance (eq. 16–23), the docking state machine and the ILMPC (eq. 26–30).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fleet.geometry import Pose, compose, docking_geometry
from fleet.model import body_to_world, wrap_angle
from fleet.protocol import Cmd, Event, Obs, Status
from fleet.scenario import Scenario
from vessel_agent import guidance
from vessel_agent.docking import (
    DockingRules,
    DockingState,
    Observed,
    Segment,
    mark_formed,
    segment_at_speed,
    start_state,
    step_docking,
)
from vessel_agent.ilmpc import IlcMemory, Ilmpc, TrackingProblem

SETTLED_POSITION = 0.02  # m from the segment's end
SETTLED_SPEED = 0.02  # m/s


@dataclass(frozen=True)
class AgentOutput:
    cmd: Cmd
    status: Status
    events: list[Event]


class Agent:
    """The vessel agent of one USV; `step` is called once per control period."""

    def __init__(self, scenario: Scenario, vessel: str) -> None:
        self.sc = sc = scenario
        self.id = vessel
        cfg = sc.vessel_config(vessel)
        c = sc.controller
        self.problem = TrackingProblem(
            params=cfg.prediction_model.params(sc.model.params()), dt=sc.sim.dt_control, Np=c.Np,
            Nc=c.Nc, Q=c.Q, R=c.R, output_offset=cfg.prediction_model.output_offset,
            predict_substeps=c.predict_substeps,
            separation=sc.formation.safe_distance + c.separation_margin if c.separation else 0.0)
        self.mpc = Ilmpc(self.problem, c.solver)
        self.dt = sc.sim.dt_control
        ids = sc.ids
        self.index = ids.index(vessel)
        self.law = guidance.FormationLaw.from_config(sc.formation, len(ids) - 1) if len(ids) > 1 else None
        self.role = "leader" if self.index in (0, len(ids) - 1) else "follower"
        self.host = sc.host_of(vessel) if sc.kind == "mission" else None
        self.docks = sc.kind == "dock" or self.host is not None
        d = sc.docking
        if d is not None:
            attempt_ticks = round((d.duration + d.settle) / self.dt)
            self.rules = DockingRules(attempt_ticks, d.max_attempts, d.repeat_after_capture)
            self.ilc = IlcMemory(attempt_ticks + 1)
        self.state = start_state(sc.kind) if self.docks else DockingState("forming", 0, 0)
        self.segment: Segment | None = None
        self.hold: Pose | None = None  # station held once the line is formed or after latching
        self.settled_ticks = 0
        self.line_formed = False

    # -- what the vessel perceives ------------------------------------------------------------
    def _neighbours_W(self, obs: Obs) -> dict[str, Pose]:
        """Neighbours' poses in W, from their body-frame relative poses and our own navigation."""
        x, y, psi = obs.nav[0], obs.nav[1], obs.nav[2]
        me = Pose(x, y, psi)
        return {n.id: compose(me, Pose(n.dx, n.dy, n.dpsi)) for n in obs.neighbours}

    def _geometry(self, others: dict[str, Pose]):
        d = self.sc.docking
        if self.sc.kind == "dock":
            port = Pose(*d.port)
            return docking_geometry(port, (0.0, 0.0, 0.0), d.approach)
        host = others.get(self.host)
        if host is None:
            return None
        return docking_geometry(host, d.host_port, d.approach, self.sc.host_is_ahead(self.id))

    # -- guidance ------------------------------------------------------------------------------
    def _formation_velocity(self, me: np.ndarray, others: dict[str, Pose]) -> tuple[np.ndarray, float]:
        sc, ids, i = self.sc, self.sc.ids, self.index
        slot = np.array(sc.slot(self.id))
        rel_others = [np.array([p.x, p.y]) - me for p in others.values()]
        if self.role == "leader":
            err = slot - me
            v = guidance.formation_velocity(self.law, role="leader", rel_others_W=rel_others, slot_error_W=err)
            return v, float(np.linalg.norm(err))
        left, right = others.get(ids[i - 1]), others.get(ids[i + 1])
        if left is None or right is None:  # a neighbour out of sensing range: only avoid others
            v = guidance.formation_velocity(self.law, role="leader", rel_others_W=rel_others,
                                            slot_error_W=np.zeros(2))
            return v, math.inf
        rl, rr = np.array([left.x, left.y]) - me, np.array([right.x, right.y]) - me
        sl = np.array(sc.slot(ids[i - 1])) - slot
        sr = np.array(sc.slot(ids[i + 1])) - slot
        v = guidance.formation_velocity(self.law, role="follower", rel_others_W=rel_others,
                                        rel_left_W=rl, rel_right_W=rr, slot_rel_left_W=sl,
                                        slot_rel_right_W=sr)
        # Distance from the slot relative to the neighbours: (w_i − mean of neighbours) − (same for w^d).
        err = (rl + rr) / 2 - (sl + sr) / 2
        return v, float(np.linalg.norm(err))

    # -- one control period --------------------------------------------------------------------
    def step(self, obs: Obs) -> AgentOutput:
        tick, sc = obs.tick, self.sc
        nav = np.asarray(obs.nav)
        me = nav[:2]
        others = self._neighbours_W(obs)
        events: list[str] = []
        if tick == 0 and self.state.phase == "docking":
            events.append("attempt_started")

        formation_error = 0.0
        v_form = np.zeros(2)
        if self.state.phase in ("forming", "formed"):
            v_form, formation_error = self._formation_velocity(me, others)
            if formation_error < sc.formation.tolerance:
                self.state = mark_formed(self.state, tick)
        announced = {e.id: e for e in obs.inbox}
        self.line_formed = self.line_formed or (
            self.state.phase != "forming"
            and all(announced.get(v) is not None and announced[v].phase != "forming"
                    for v in sc.ids if v != self.id))
        host_ready = self.host is not None and self.host in announced and (
            announced[self.host].phase == "docked"
            or (sc.host_of(self.host) is None and announced[self.host].phase == "formed"))

        geometry = self._geometry(others) if self.docks else None
        prev = self.state
        host_abandoned = self.host in announced and announced[self.host].phase == "abandoned"
        if self.docks and (geometry is not None or self.state.phase == "docking" or host_abandoned):
            self.state, new_events = step_docking(
                self.state,
                Observed(tick, self.line_formed, host_ready or sc.kind == "dock",
                         self.settled_ticks, obs.latched_to is not None,
                         host_abandoned=host_abandoned),
                self.rules)
            events += new_events
        if self.state != prev:
            self._enter(prev, nav, geometry)

        y_ref, ilc_window = self._reference(tick, nav, v_form, geometry)
        sol = self.mpc.solve(nav, y_ref[1:], ilc_window, self._obstacles(me, others))
        self._track_settling(nav)

        cmd = Cmd(tick=tick, thrust=[float(f) for f in sol.thrust], phase=self.state.phase,
                  attempt=self.state.attempt, docked_to=self._docked_to(obs))
        status = Status(tick=tick, phase=self.state.phase, attempt=self.state.attempt,
                        solve_ms=sol.solve_ms, solver_ok=sol.ok, cost=sol.cost,
                        ref=[float(v) for v in y_ref[0]],
                        pred=[[float(p[0]), float(p[1])] for p in sol.pred],
                        formation_error=formation_error if math.isfinite(formation_error) else 1e3)
        detail = {"attempt": self.state.attempt, "phase": self.state.phase}
        return AgentOutput(cmd, status, [Event(tick=tick, t=obs.t, kind=k, vessel=self.id, detail=detail)
                                         for k in events])

    def _obstacles(self, me: np.ndarray, others: dict[str, Pose]) -> np.ndarray | None:
        """Other vessels to keep clear of, nearest first (not while docking: the host must be reached)."""
        if self.state.phase not in ("forming", "formed"):
            return None
        pts = sorted((np.array([p.x, p.y]) for p in others.values()), key=lambda q: float(np.linalg.norm(q - me)))
        return np.array(pts) if pts else None

    def _docked_to(self, obs: Obs) -> str | None:
        return obs.latched_to if self.state.phase == "docked" else None

    def _enter(self, prev: DockingState, nav: np.ndarray, geometry) -> None:
        """Set up the reference segment of the phase just entered."""
        here = Pose(nav[0], nav[1], nav[2])
        d = self.sc.docking
        phase = self.state.phase
        self.settled_ticks = 0
        if prev.phase == "docking":
            self.ilc.finish_attempt()
        if phase == "approach":
            self.segment = segment_at_speed(here, geometry.origin_W, d.approach_speed)
        elif phase == "returning":
            self.segment = Segment(here, geometry.origin_W, d.return_duration)
        elif phase in ("docked", "abandoned"):
            self.hold = Pose(here.x, here.y, geometry.port_W.psi if geometry else here.psi)

    def _reference(self, tick: int, nav: np.ndarray, v_form: np.ndarray, geometry):
        """(Np + 1, 3) reference at ticks n … n+Np in W, and the ILC window (or None)."""
        Np, dt, phase = self.problem.Np, self.dt, self.state.phase
        steps = np.arange(Np + 1)
        heading = self.sc.line_heading
        if phase == "docking" and geometry is not None:
            line = Segment(geometry.origin_W, geometry.port_W, self.sc.docking.duration)
            n = tick - self.state.since_tick
            y_ref = np.array([line.at((n + i) * dt) for i in steps])
            psi_P = geometry.port_W.psi
            err_W = np.array([nav[0] - y_ref[0, 0], nav[1] - y_ref[0, 1], wrap_angle(nav[2] - y_ref[0, 2])])
            self.ilc.record(n, _rotate(err_W, -psi_P))
            window = None
            if self.sc.controller.ilc and self.ilc.attempts > 0:
                window = np.array([_rotate(e, psi_P) for e in self.ilc.window(n + 1, Np)])
            return _unwrap(y_ref, nav[2]), window
        if phase in ("approach", "returning") and self.segment is not None:
            t = (tick - self.state.since_tick) * dt
            y_ref = np.array([self.segment.at(t + i * dt) for i in steps])
        elif phase in ("docked", "abandoned") and self.hold is not None:
            y_ref = np.tile(np.array(self.hold), (Np + 1, 1))
        elif phase in ("forming", "formed") and not (self.line_formed and self.sc.kind == "mission"):
            y_ref = np.array([[nav[0] + v_form[0] * i * dt, nav[1] + v_form[1] * i * dt, heading]
                              for i in steps])
        else:  # the line is formed: hold the station reached
            if self.hold is None:
                self.hold = Pose(nav[0], nav[1], heading)
            y_ref = np.tile(np.array(self.hold), (Np + 1, 1))
        return _unwrap(y_ref, nav[2]), None

    def _track_settling(self, nav: np.ndarray) -> None:
        """Count consecutive ticks at the end of the current segment, nearly still."""
        seg = self.segment
        if seg is None or self.state.phase not in ("approach", "returning"):
            self.settled_ticks = 0
            return
        near = math.hypot(nav[0] - seg.end.x, nav[1] - seg.end.y) < SETTLED_POSITION
        still = math.hypot(nav[3], nav[4]) < SETTLED_SPEED
        self.settled_ticks = self.settled_ticks + 1 if near and still else 0


def _rotate(e: np.ndarray, psi: float) -> np.ndarray:
    """Rotate the position part of an output error [ex, ey, eψ] by ψ (rad)."""
    ex, ey = body_to_world(float(e[0]), float(e[1]), psi)
    return np.array([ex, ey, e[2]])


def _unwrap(y_ref: np.ndarray, psi_now: float) -> np.ndarray:
    """Shift reference headings by multiples of 2π to lie within π of the current heading."""
    out = y_ref.copy()
    out[:, 2] = psi_now + np.array([wrap_angle(p - psi_now) for p in y_ref[:, 2]])
    return out

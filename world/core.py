"""The world: sole owner of true state and of the simulation clock (no I/O, no wall clock).

Time moves only through :meth:`World.step`. At tick n the shell publishes :meth:`World.clock` and
:meth:`World.observations` (what each vessel senses at nT), collects the commands stamped n and calls
``step(cmds)``: it applies them, passes the announcements to the radio, applies the disturbances
(a displacement fires here), reports the truth at nT with what acts over [nT, (n+1)T], integrates,
decides contact at (n+1)T (latching, collisions, near misses) and senses the observations of n+1.
Getters change nothing; the other inputs are :meth:`World.lose` (an agent that is gone) and
:meth:`World.rejoin` (its agent back).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from fleet.disturbance import Disturbance, stream
from fleet.disturbances import Sea, sea_of
from fleet.geometry import Pose, compose, contact_hull, docking_geometry, hulls_overlap, relative
from fleet.model import wrap_angle
from fleet.obstacles import Obstacle, within_reach
from fleet.protocol import FIXED_DOCK, Clock, Cmd, Event, FixedDock, Obs, SeaState, Truth, decode, encode_obs
from fleet.scenario import DisturbanceTable as SeaTable, Scenario, SensorTable
from fleet.sensors import Suite, sensors_of
from fleet.task import Moment, Task, Verdict
from fleet.tasks import task_of
from world import windows
from world.nearby import candidate_pairs
from world.physics import Member, heading_error, integrate, integrate_unit, member_state, speed_W

THRUST_TOLERANCE = 1e-6  # relative: a command this far beyond the bound is saturated, not rejected


@dataclass(frozen=True)
class StepResult:
    """What one :meth:`World.step` from tick n produced."""

    truths: dict[str, Truth]  # the truth at nT, with the thrust and disturbance over [nT, (n+1)T]
    events: list[Event]  # in the order they happened: commands, disturbances, contact at (n+1)T
    sea: SeaState | None = None  # each component's share of those disturbances (None: a calm sea)


@dataclass
class VesselTruth:
    """One vessel as the world holds it (what :class:`fleet.task.TrueVessel` reads)."""

    state: list[float]
    thrust: list[float] = field(default_factory=lambda: [0.0] * 4)
    tau_d: list[float] = field(default_factory=lambda: [0.0] * 3)
    latch: bool = False  # armed by its command: it latches inside the capture envelope
    attempts: int = 0  # armings of its latch: the world's count of its docking attempts
    attempt_start: float | None = None  # s, the last arming
    latched_to: str | FixedDock | None = None  # its host's vessel id, the fixed dock, or nothing
    offset_H: Pose | None = None  # pose in the host's frame while latched
    lost: bool = False  # its agent is gone: the vessel drifts with its thrusters off
    gave_up: bool = False  # it announced ``abandoned``: its own decision (the run fails)


class World:
    """The truth of a run and its referee; ``task`` judges it (default: the scenario's own, built-in
    or registered; a ``module:Class`` task beside the scenario is found by the caller), ``sea`` and
    ``sensors`` likewise."""

    def __init__(self, scenario: Scenario, task: Task | None = None, sea: Sea | None = None,
                 sensors: Suite | None = None) -> None:
        self.sc = sc = scenario
        self.task = task if task is not None else task_of(sc).build(sc)
        self.verdict = Verdict(over=False, ok=False)  # the task's, after the last step
        self.failed: set[str] = set()  # the plug-ins whose error ended the run: "task", "disturbance", "sensor"
        self.p = sc.model.params()
        self.dt = sc.sim.dt_control
        # each component of the sea with its own stream; the relative sensing and the radio their own
        self.sea = (sea if sea is not None else sea_of(sc)).build(sc)
        self._forcing = [(d, x, _overrides(x, "force"), _overrides(x, "displace")) for d, x in self.sea
                         if _overrides(x, "force") or _overrides(x, "displace")]
        self._sensing = [(d, x) for d, x in self.sea if _overrides(x, "sense")]
        self._failed: list[Event] = []  # a disturbance's failure while sensing, for the next step's events
        self._shares: dict[str, list[list[float]]] = {}  # the last period's: each acting component's force
        self._reported: dict[str, list[float]] = {}  # and what the components reported of it
        self._neighbours, self._sensors = None, []  # the relative sensing (obs.neighbours), the others
        for fitted, sensor in (sensors if sensors is not None else sensors_of(sc)).build(sc):
            if fitted.fills_neighbours:
                self._neighbours = sensor
            else:
                self._sensors.append((fitted.table, sensor))
        self.rng_radio = stream(sc.seed, "radio")
        self.vessels: dict[str, VesselTruth] = {
            c.id: VesselTruth(state=[c.pose[0], c.pose[1], c.pose[2], 0.0, 0.0, 0.0]) for c in sc.vessel}
        self._row = {v: k for k, v in enumerate(self.vessels)}  # each vessel's row in the arrays of all
        # radio entries are InboxEntry dumps of the commands the shell decoded strictly, encoded as they are
        self.outbox: list[tuple[int, str, str, dict]] = []  # (deliver tick, from, to, entry)
        self.inbox: dict[str, dict[str, dict]] = {i: {} for i in self.vessels}
        self.fired: set[tuple[int, str, int]] = set()  # displacements applied: (index, vessel, attempt)
        self.close_pairs: set[tuple[str, str]] = set()
        self.touching_pairs: set[tuple[str, str]] = set()
        self.obstacles = [o.obstacle() for o in sc.obstacle]
        self.close_obstacles: set[tuple[str, str]] = set()  # (vessel, obstacle) within its safe distance
        self.touching_obstacles: set[tuple[str, str]] = set()
        self.obstacle_hit: tuple[str, str] | None = None  # the first (vessel, obstacle) contact, ending the run
        self.tick = 0
        self._everyone = [True] * len(self.vessels)
        self._obs = self._sense()

    @property
    def t(self) -> float:
        return self.tick * self.dt

    def clock(self) -> Clock:
        return Clock(tick=self.tick, t=self.t, mode=self.sc.sim.mode)

    def observations(self) -> dict[str, Obs]:
        """Each vessel's observation at this tick: navigation, relative sensing, radio inbox."""
        return {i: decode(p, Obs) for i, p in self._obs.items()}

    def observation_payloads(self) -> dict[str, bytes]:
        """:meth:`observations`, encoded (what the shell publishes)."""
        return self._obs

    def step(self, cmds: dict[str, Cmd | None]) -> StepResult:
        """Advance from tick n to n+1 with the commands stamped n (None: hold the last one)."""
        events = self._command(cmds)
        events += self._update_disturbances()
        truths = {i: Truth(tick=self.tick, t=self.t, state=list(vt.state), thrust=list(vt.thrust),
                           tau_d=list(vt.tau_d), latched_to=vt.latched_to) for i, vt in self.vessels.items()}
        sea = None
        if self.sea:
            sea = SeaState.model_construct(tick=self.tick, t=self.t, vessels=list(self.vessels), force=self._shares,
                                           values=self._reported)
        self._integrate()
        self.tick += 1
        events += self._latching() + self._contacts()
        events += self._judge(events)
        self._obs = self._sense()
        events += self._failed
        self._failed = []
        return StepResult(truths, events, sea)

    # -- sensing -------------------------------------------------------------------------------
    def _sense(self) -> dict[str, bytes]:
        """Sense every vessel's observation now — the navigation, what ``neighbours`` and every other
        sensor give it (each drawing from its own stream) — and encode it (``protocol.encode_obs``:
        the same bytes as ``encode(Obs)``, without building objects)."""
        ids = list(self.vessels)
        states = np.array([vt.state for vt in self.vessels.values()])
        seen = self._neighbours.sense(self.t, states, ()) if self._neighbours is not None else None
        readings = self._readings(states)
        out = {}
        navs = self._sensed_navigation()
        for a, (i, vt) in enumerate(self.vessels.items()):
            nav = navs[a]
            nav[2] = wrap_angle(nav[2])
            if seen is not None:
                cols, dx, dy, dpsi = seen[a]
                neighbours = zip([ids[b] for b in cols], dx, dy, dpsi)
            else:
                neighbours = ()
            out[i] = encode_obs(self.tick, self.t, nav, neighbours, list(self.inbox[i].values()), vt.latched_to,
                                {name: r[a] for name, r in readings.items()} if readings else None)
        return out

    def _readings(self, states: np.ndarray) -> dict[str, Sequence[Any]]:
        """Every sensor's readings but the neighbours', by its name (a failing sensor ends the run, and
        its vessels read nothing from it: every one of its fields at zero would be a lie)."""
        readings = {}
        obstacles = self.obstacles_at(self.t) if self._sensors else []
        for table, sensor in self._sensors:
            if "sensor" in self.failed:
                break
            try:
                got = sensor.sense(self.t, states.copy(), obstacles)
                if len(got) != len(states):
                    raise ValueError(f"sense returned {len(got)} readings for {len(states)} vessels")
                readings[table.name] = got
            except Exception as exc:  # the sensor's fault: the run ends, and says why
                self._failed.append(self.fail_sensor(table, exc))
        return readings if "sensor" not in self.failed else {}

    def _sensed_navigation(self) -> list[list[float]]:
        """Every vessel's navigation [x, y, ψ, u, v, r] as its sensors give it: the truth, plus what
        each sensing disturbance adds where and when it acts (in the scenario's order)."""
        navs = [list(vt.state) for vt in self.vessels.values()]
        acting = [(d, x, self._acting(d)) for d, x in self._sensing] if "disturbance" not in self.failed else []
        if not any(any(m) for _, _, m in acting):
            return navs
        out = np.array(navs)
        for d, x, mask in acting:
            if not any(mask):
                continue
            try:
                add = np.array(_rows(x.sense(self.t, out.copy()), len(navs), "sense"))
            except Exception as exc:  # the disturbance's fault: the run ends, and says why
                self._failed.append(self.fail_disturbance(d, exc))
                return navs
            acting = np.array(mask)
            out[acting, :3] += add[acting]
        return out.tolist()

    def obstacles_at(self, t: float) -> list[Obstacle]:
        """The obstacles where they are at ``t`` (a moving one at rest there): what sensors see."""
        return [o if o.path is None else Obstacle(o.id, o.at(t), o.safe_distance) for o in self.obstacles]

    def lose(self, vessel: str) -> Event:
        """The vessel's agent is gone: thrusters off from now on."""
        vt = self.vessels[vessel]
        vt.lost, vt.thrust = True, [0.0] * 4
        return self._event("vessel_lost", vessel, {"reason": "liveliness token gone"})

    def rejoin(self, vessel: str) -> Event:
        """A lost vessel's agent is back (restarted): its commands count again from this tick."""
        self.vessels[vessel].lost = False
        return self._event("vessel_rejoined", vessel, {})

    # -- commands and the radio ----------------------------------------------------------------
    def _command(self, cmds: dict[str, Cmd | None]) -> list[Event]:
        """Apply this tick's commands (None: hold the last one) and pass announcements to the radio.

        A command asking more than a thruster can give is rejected as a ``bad_message`` and the last
        command is held (within THRUST_TOLERANCE it is saturated: solvers meet bounds to tolerance).
        """
        events = []
        fmax = self.p.thrust_max
        hearing: list[list[str]] | None = None  # who hears each vessel's radio: found once a tick, if needed
        for i, cmd in cmds.items():
            vt = self.vessels[i]
            if cmd is None or vt.lost:
                continue
            reason = self.command_error(i, cmd)
            if reason is not None:
                events.append(self._event("bad_message", i, {"key": "cmd", "reason": reason}))
                continue
            vt.thrust = [min(max(f, -fmax), fmax) for f in cmd.thrust]
            if cmd.latch and not vt.latch:  # armed: an attempt starts
                vt.attempts, vt.attempt_start = vt.attempts + 1, self.t
            elif vt.latch and not cmd.latch and vt.latched_to is not None:
                vt.latched_to, vt.offset_H = None, None  # disarmed: the latch lets go
            vt.latch = cmd.latch
            vt.gave_up = vt.gave_up or cmd.phase == "abandoned"  # the one announcement that counts
            # an InboxEntry's dump, in its fields' order, of a command the shell has strictly decoded
            # (its brain's own announcement only when it has one: the paper's radio stays as it was)
            entry = {"id": i, "tick": self.tick, "phase": cmd.phase, "attempt": cmd.attempt, "docked_to": cmd.docked_to}
            if cmd.announce:
                entry["announce"] = cmd.announce
            hearing = self._in_radio_range() if hearing is None else hearing
            self._announce(i, entry, hearing[self._row[i]])
        self._deliver()
        return events

    def command_error(self, vessel: str, cmd: Cmd) -> str | None:
        """Why a command cannot be applied to ``vessel`` (None if it can); changes nothing."""
        fmax = self.p.thrust_max
        if max(abs(f) for f in cmd.thrust) > fmax * (1 + THRUST_TOLERANCE):
            return f"cmd.thrust beyond ±{fmax:g} N: {list(cmd.thrust)}"
        return None

    def _in_radio_range(self) -> list[list[str]]:
        """Who is within the radio's range of each vessel now (centre to centre), in the scenario's
        order; a large fleet's pairs from a grid (world.nearby). Where numpy's distance and
        ``math.hypot`` could disagree, a hair from the range, ``math.hypot`` decides, as it always has."""
        reach, ids = self.sc.radio.range, list(self.vessels)
        xy = np.array([vt.state[:2] for vt in self.vessels.values()])
        a, b = candidate_pairs(xy[:, 0], xy[:, 1], reach)
        dx, dy = xy[b, 0] - xy[a, 0], xy[b, 1] - xy[a, 1]
        d = np.hypot(dx, dy)
        inside = d <= reach
        for k in np.flatnonzero(np.abs(d - reach) <= 1e-9 * reach).tolist():
            inside[k] = math.hypot(dx[k], dy[k]) <= reach
        hearing: list[list[str]] = [[] for _ in ids]
        for p, q in zip(a[inside].tolist(), b[inside].tolist()):
            hearing[p].append(ids[q])
        return hearing

    def _announce(self, sender: str, entry: dict, hearing: list[str]) -> None:
        """Send ``entry`` (an ``InboxEntry`` as a dict) to every vessel ``hearing`` it (those within
        radio range, in vessel order), each copy lost with the radio's probability (one draw per
        receiver)."""
        r = self.sc.radio
        if r.loss == 0 and r.delay_ticks == 0:  # every copy arrives now: into the inboxes, as _deliver would
            inbox = self.inbox
            for j in hearing:
                inbox[j][sender] = entry
            return
        for j in hearing:
            if r.loss > 0 and self.rng_radio.random() < r.loss:
                continue
            self.outbox.append((self.tick + r.delay_ticks, sender, j, entry))

    def _deliver(self) -> None:
        keep = []
        for due, sender, to, entry in self.outbox:
            if due <= self.tick:
                self.inbox[to][sender] = entry
            else:
                keep.append((due, sender, to, entry))
        self.outbox = keep

    # -- truth and integration -----------------------------------------------------------------
    def _active(self, d: SeaTable, vt: VesselTruth) -> bool:
        return windows.active(d, windows.local_time(d, self.t, vt.attempts, vt.attempt_start))

    def _acting(self, d: SeaTable) -> list[bool]:
        """Whether component ``d`` acts on each vessel now: its vessels, its window (read it only)."""
        if d.vessels is None and d.attempt is None and d.start <= self.t and (d.stop is None or self.t < d.stop):
            return self._everyone  # on the world's clock, on every vessel: the common case, at once
        return [d.applies_to(i) and self._active(d, vt) for i, vt in self.vessels.items()]

    def _update_disturbances(self) -> list[Event]:
        """τ_d of every vessel over [nT, (n+1)T]: the sum, in the scenario's order, of what each
        component exerts where and when it acts; and the displacements whose window opens now."""
        events = []
        ids = list(self.vessels)
        self._shares, self._reported = {}, {}  # the log's: each acting component's force, what it reports
        tau = states = None  # built once the first component acts; the states again after a displacement
        for k, (d, x, pushes, moves) in enumerate(self._forcing if "disturbance" not in self.failed else ()):
            mask = self._acting(d)
            if not any(mask):
                continue
            if states is None:
                states = np.array([vt.state for vt in self.vessels.values()])
                states.flags.writeable = False  # what a disturbance reads: the truth, not to change
            due = [i for i, m in zip(ids, mask)
                   if m and (k, i, self._occurrence(d, self.vessels[i])) not in self.fired] if moves else []
            try:
                force = x.force(self.t, states) if pushes else None
                jump = x.displace(self.t, states) if due else None
                force = None if force is None else _rows(force, len(ids), "force")
                jump = None if jump is None else _rows(jump, len(ids), "displace")
            except Exception as exc:  # the disturbance's fault: the run ends, and says why
                events.append(self.fail_disturbance(d, exc))
                break
            if force is not None:  # summed as Python floats, in the scenario's order
                tau = [[0.0, 0.0, 0.0] for _ in ids] if tau is None else tau
                share = []
                for a, (m, f) in enumerate(zip(mask, force)):
                    if m:
                        t = tau[a]
                        tau[a] = [t[0] + f[0], t[1] + f[1], t[2] + f[2]]
                    share.append(f if m else [0.0, 0.0, 0.0])
                self._shares[d.name] = share
                try:
                    self._reported |= {f"{d.name}.{q}": values for q, values in _reported(x.logged(), len(ids))}
                except Exception as exc:  # the disturbance's fault: the run ends, and says why
                    events.append(self.fail_disturbance(d, exc))
                    break
            if jump is not None and due:
                states = None
            for i in due if jump is not None else ():
                self.fired.add((k, i, self._occurrence(d, self.vessels[i])))
                dx, dy, dpsi = jump[ids.index(i)]
                # A latched unit moves as one: shift its root, then place the members again.
                root = self._root(i)
                st = self.vessels[root].state
                st[0], st[1], st[2] = st[0] + dx, st[1] + dy, wrap_angle(st[2] + dpsi)
                for m in self._members(root)[1:]:
                    self.vessels[m.vessel].state = member_state(st, m)
                events.append(self._event("disturbance", i, {"kind": d.kind, "name": d.name, "value": [dx, dy, dpsi]}))
        for a, vt in enumerate(self.vessels.values()):
            vt.tau_d = tau[a] if tau is not None else [0.0, 0.0, 0.0]
        return events

    @property
    def failure(self) -> str | None:
        """What ended the run from inside the world, as its reason says it: a task's error before a
        disturbance's before a sensor's; None: no plug-in failed."""
        return next((f"{what} error" for what in ("task", "disturbance", "sensor") if what in self.failed), None)

    def _fail(self, what: str, detail: dict, exc: Exception) -> Event:
        """A plug-in failed: the run ends, not met, with a ``<what>_error`` event naming it and the error."""
        self.failed.add(what)
        self.verdict = Verdict(over=True, ok=False)
        return self._event(f"{what}_error", None, {**detail, "error": type(exc).__name__, "message": str(exc)[:500]})

    def fail_sensor(self, table: SensorTable, exc: Exception) -> Event:
        """A sensor failed: its readings stop, and the run ends with a ``sensor_error``."""
        return self._fail("sensor", {"sensor": table.name, "kind": table.kind}, exc)

    def fail_disturbance(self, d: SeaTable, exc: Exception) -> Event:
        """A disturbance failed: the sea stops, and the run ends with a ``disturbance_error``."""
        return self._fail("disturbance", {"disturbance": d.name, "kind": d.kind}, exc)

    @staticmethod
    def _occurrence(d, vt: VesselTruth) -> int:
        """Which firing of a displacement this is: once per attempt if attempt-limited, else once."""
        return vt.attempts if d.attempt is not None else 0

    def _root(self, i: str) -> str:
        while self.vessels[i].latched_to not in (None, FIXED_DOCK):
            i = self.vessels[i].latched_to
        return i

    def _members(self, root: str) -> list[Member]:
        """Every vessel of a unit with its pose in the root's frame (the root first)."""
        out = [Member(root, Pose(0.0, 0.0, 0.0))]
        frontier = [(root, Pose(0.0, 0.0, 0.0))]
        while frontier:
            host, host_R = frontier.pop()
            for j, vt in self.vessels.items():
                if vt.latched_to == host:
                    o = compose(host_R, vt.offset_H)
                    out.append(Member(j, o))
                    frontier.append((j, o))
        return out

    def _integrate(self) -> None:
        """Integrate [nT, (n+1)T]: lone vessels all at once (one call), latched units one by one."""
        sub = self.sc.sim.substeps
        hosts = {vt.latched_to for vt in self.vessels.values()}
        lone = [i for i, vt in self.vessels.items() if vt.latched_to is None and i not in hosts]
        if lone:
            X = integrate(self.p, np.array([self.vessels[i].state for i in lone]),
                          np.array([self.vessels[i].thrust for i in lone]),
                          np.array([self.vessels[i].tau_d for i in lone]), self.dt, sub)
            for i, x in zip(lone, X.tolist()):
                self.vessels[i].state = x
        thrusts = {i: vt.thrust for i, vt in self.vessels.items()}
        taus = {i: vt.tau_d for i, vt in self.vessels.items()}
        for i in hosts - {None, FIXED_DOCK}:
            if self.vessels[i].latched_to is not None:
                continue  # not the root of its unit (or moored: held at the port)
            members = self._members(i)
            root_state = integrate_unit(self.p, self.vessels[i].state, members, thrusts, taus, self.dt, sub)
            self.vessels[i].state = root_state
            for m in members[1:]:
                self.vessels[m.vessel].state = member_state(root_state, m)

    # -- contact -------------------------------------------------------------------------------
    def port_of(self, i: str) -> Pose | None:
        """True pose of the port that vessel i docks onto, or None."""
        host = self.sc.host_of(i)
        line = docking_geometry(self.sc, i, None if host is None else Pose(*self.vessels[host].state[:3]))
        return None if line is None else line.port_W

    def _latching(self) -> list[Event]:
        events = []
        env = self.sc.docking.capture if self.sc.docking else None
        for i, vt in self.vessels.items():
            if not vt.latch or vt.latched_to is not None:
                continue
            port = self.port_of(i)
            if port is None:
                continue
            host = FIXED_DOCK if self.sc.docking.port is not None else self.sc.host_of(i)
            dpos = math.hypot(vt.state[0] - port.x, vt.state[1] - port.y)
            dpsi = heading_error(vt.state[2], port.psi)
            vx, vy = speed_W(vt.state)
            if host != FIXED_DOCK:
                hx, hy = speed_W(self.vessels[host].state)
                vx, vy = vx - hx, vy - hy
            speed = math.hypot(vx, vy)
            if dpos <= env.position and math.degrees(dpsi) <= env.heading_deg and speed <= env.speed:
                vt.latched_to = host
                if host == FIXED_DOCK:
                    vt.state = [port.x, port.y, port.psi, 0.0, 0.0, 0.0]
                else:
                    vt.offset_H = relative(Pose(*self.vessels[host].state[:3]), port)
                    root = self._root(host)
                    for m in self._members(root)[1:]:
                        self.vessels[m.vessel].state = member_state(self.vessels[root].state, m)
                events.append(self._event("latched", i, {
                    "to": host, "attempt": vt.attempts, "position_error": dpos,
                    "heading_error_deg": math.degrees(dpsi), "speed": speed}))
        return events

    def _same_unit(self, a: str, b: str) -> bool:
        return self._root(a) == self._root(b)

    def _close_candidates(self, reach: float) -> list[tuple[str, str]]:
        """Pairs (in sorted order) whose centres are within ``reach`` (two hulls farther apart cannot
        touch, nor be a near miss), and the pairs that were close or touching (to see them part)."""
        if len(self.vessels) < 2:
            return sorted(self.close_pairs | self.touching_pairs)
        ids = sorted(self.vessels)
        xy = np.array([self.vessels[i].state[:2] for i in ids])
        a, b = candidate_pairs(xy[:, 0], xy[:, 1], reach)
        ahead = a < b
        a, b = a[ahead], b[ahead]
        close = np.hypot(xy[a, 0] - xy[b, 0], xy[a, 1] - xy[b, 1]) < reach
        near = {(ids[p], ids[q]) for p, q in zip(a[close].tolist(), b[close].tolist())}
        return sorted(near | self.close_pairs | self.touching_pairs)

    def _contacts(self) -> list[Event]:
        events = []
        safe = self.sc.formation.safe_distance
        length, width = contact_hull(self.p)
        for a, b in self._close_candidates(max(safe, math.hypot(length, width))):
            sa, sb = self.vessels[a].state, self.vessels[b].state
            dist_ab = math.hypot(sa[0] - sb[0], sa[1] - sb[1])
            pair = (a, b)
            docking_pair = self.sc.host_of(a) == b or self.sc.host_of(b) == a
            if self._same_unit(a, b):
                self.close_pairs.discard(pair)
                self.touching_pairs.discard(pair)
                continue
            if hulls_overlap(Pose(*sa[:3]), Pose(*sb[:3]), length, width):
                if pair not in self.touching_pairs:
                    events.append(self._event("collision", a, {"other": b, "distance": dist_ab}))
                self.touching_pairs.add(pair)
            else:
                self.touching_pairs.discard(pair)
            if dist_ab < safe and not docking_pair:
                if pair not in self.close_pairs:
                    events.append(self._event("near_miss", a, {"other": b, "distance": dist_ab}))
                self.close_pairs.add(pair)
            else:
                self.close_pairs.discard(pair)
        return events + self._obstacle_contacts(length, width) if self.obstacles else events

    def _obstacle_contacts(self, length: float, width: float) -> list[Event]:
        """Every hull against every obstacle where it is now (fleet/obstacles.py): a ``collision`` when
        contact begins, a ``near_miss`` when the clearance drops below the obstacle's safe distance
        without touching. Pairs a cheap bound proves out of reach (``within_reach``) are tested no
        further. The first contact ends the run, not met: the world has no contact forces to go on with."""
        ids = list(self.vessels)
        poses = np.array([vt.state[:3] for vt in self.vessels.values()])
        shapes = [o.at(self.t) for o in self.obstacles]
        hull_radius = math.hypot(length, width) / 2  # every point of a hull is this close to its centre
        near = within_reach(poses[:, :2], [hull_radius + o.safe_distance for o in self.obstacles], shapes)
        events, tested = [], set()
        for j in np.flatnonzero(near.any(axis=0)).tolist():
            o, rows = self.obstacles[j], np.flatnonzero(near[:, j])
            for a, gap in zip(rows.tolist(), shapes[j].clearance(poses[rows], length, width).tolist()):
                pair = (ids[a], o.id)
                tested.add(pair)
                if gap == 0.0:
                    if pair not in self.touching_obstacles:
                        events.append(self._event("collision", ids[a], {"obstacle": o.id, "distance": 0.0}))
                    self.touching_obstacles.add(pair)
                    if self.obstacle_hit is None:
                        self.obstacle_hit = pair
                        self.verdict = Verdict(over=True, ok=False)
                else:
                    self.touching_obstacles.discard(pair)
                if gap < o.safe_distance:
                    if pair not in self.close_obstacles and gap > 0.0:
                        events.append(self._event("near_miss", ids[a], {"obstacle": o.id, "distance": gap}))
                    self.close_obstacles.add(pair)
                else:
                    self.close_obstacles.discard(pair)
        self.touching_obstacles &= tested  # those out of reach are apart
        self.close_obstacles &= tested
        return events

    # -- the run's end -------------------------------------------------------------------------
    def finished(self) -> tuple[bool, bool]:
        """(the run is over, it succeeded): the task's verdict after the last step; over at sim.t_max too."""
        v = self.verdict
        return v.over or self.t >= self.sc.sim.t_max - 1e-9, v.ok

    def _judge(self, events: list[Event]) -> list[Event]:
        """The task's verdict on the truth after this step, and the events it reports; a task that
        raises (or reports what no event may hold) ends the run with a ``task_error``."""
        if self.failed or self.obstacle_hit is not None:
            return []
        try:
            self.verdict = self.task.judge(Moment(self.tick, self.t, self.vessels, events))
            return [self._event(e.kind, e.vessel, dict(e.detail)) for e in self.verdict.events]
        except Exception as exc:  # the task's fault: the run ends, and says why
            return [self.fail_task(exc)]

    def fail_task(self, exc: Exception) -> Event:
        """The task failed: the run ends, not met, with a ``task_error`` event."""
        return self._fail("task", {"task": self.sc.kind}, exc)

    def task_result(self) -> Event:
        """The task's figures at the end of the run, as a ``task_result`` event (a task whose figures
        cannot be sent fails: a ``task_error``)."""
        try:
            figures = self.task.figures()
            return self._event("task_result", None, {"task": self.sc.kind, **figures})
        except Exception as exc:
            return self.fail_task(exc)

    def _event(self, kind: str, vessel: str | None, detail: dict) -> Event:
        return Event(tick=self.tick, t=self.t, kind=kind, vessel=vessel, detail=detail)


def _reported(logged: object, n: int) -> list[tuple[str, list[float]]]:
    """What a disturbance reports for the log, checked: snake_case names, each to n finite numbers."""
    if not isinstance(logged, Mapping):
        raise ValueError(f"logged returned {type(logged).__name__}, not a mapping")
    out = []
    for q, values in logged.items():
        row = np.asarray(values, dtype=float).tolist()
        if not (isinstance(q, str) and re.fullmatch(r"[a-z][a-z0-9_]*", q)):
            raise ValueError(f"logged a quantity named {q!r}, not snake_case")
        if not isinstance(row, list) or len(row) != n or not all(math.isfinite(v) for v in row):
            raise ValueError(f"logged {q} as other than {n} finite numbers")
        out.append((q, row))
    return out


def _overrides(x: Disturbance, hook: str) -> bool:
    """Whether a disturbance defines ``hook`` (the world asks it only for what it defines)."""
    return getattr(type(x), hook) is not getattr(Disturbance, hook)


def _rows(a: object, n: int, hook: str) -> list[list[float]]:
    """A disturbance's answer as n rows of 3 finite floats; ValueError (one line) otherwise."""
    plain = type(a) is list and len(a) == n and all(type(r) is list and len(r) == 3 for r in a)
    if not plain:  # an array, or anything numpy reads as one
        rows = np.asarray(a, dtype=float)
        if rows.shape != (n, 3):
            raise ValueError(f"{hook} returned shape {rows.shape}, expected ({n}, 3)")
        a = rows.tolist()
    try:
        if all(math.isfinite(v) for row in a for v in row):
            return a
    except TypeError:  # not numbers
        pass
    raise ValueError(f"{hook} returned a value that is not a finite number")

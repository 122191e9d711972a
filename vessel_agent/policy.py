"""``policy``: a trained policy as a vessel's brain, through the encoding of the environments.

A policy is a function from an observation array to an action array, named ``policy =
"module:function"``. :class:`Encoding` is the one definition of both arrays: the environments
(:mod:`fleet.envs`) hand a learner what :meth:`Encoding.observe` makes of a vessel's observation
and turn its action into a decision by :meth:`Encoding.decide`, and :class:`PolicyBrain` does the
same inside a fleet — so an episode driven by a policy and a fleet run whose vessels run that
policy make the same decisions from the same observations (docs/design.md, "Environments").

The observation of a vessel, in this order (float32; B is its body frame, poses as sensed):

====================  =====  ============================================================================
name                  unit   what
====================  =====  ============================================================================
x, y                  m      its position in W
psi                   rad    its heading in W, in [−π, π)
u, v, r               m/s,   its surge and sway speeds in B, its yaw rate (rad/s)
slot.present          1/0    it has a slot on the formation line (a fleet of two or more)
slot.dx, slot.dy      m      that slot w^d(α) in B
dock.present          1/0    it docks and knows where: a fixed dock, or its host sensed
dock.port_dx, _dy     m      the port (where its centre latches) in B
dock.port_dpsi        rad    the port's heading minus its own, wrapped
dock.origin_dx, _dy   m      the docking line's origin in B
target.present        1/0    it has a place to go: its goal, or the next of its waypoints
target.dx, target.dy  m      that place in B (the next waypoint: the first it has not yet been within
                             the briefing's radius of, by its sensed position)
target.dpsi           rad    the place's heading (a waypoint's: along its leg) minus its own, wrapped
latched               1/0    the latch sensor
t                     s      the simulation time
====================  =====  ============================================================================

then, for each of ``neighbours`` slots (default: every other vessel), the other vessels nearest to
it in the line's order (the scenario's ``[[vessel]]`` order: the next ones first, the lower one of
a tie first), so that a slot always holds the same vessel: ``sensed`` (1/0), ``dx``, ``dy`` (m, in
B), ``dpsi`` (rad, its heading minus ours), ``heard`` (1/0: an announcement is in the radio inbox),
``phase.<phase>`` (one-hot over the seven phases of :data:`fleet.protocol.Phase`), ``attempt``,
``docked`` (1/0). A slot not sensed, or not heard, is zeros there.

Then the vessel's sensors (``[[sensor]]``), in the scenario's order: of an ``obstacles`` sensor
named N, its ``most`` nearest obstacles, nearest first, each ``N[k].present`` (1/0), ``dx``, ``dy``
(m in B: a circle's centre, an edge's nearest point), ``distance`` (m to its boundary), ``radius``
(m; 0 for an edge) and ``edge`` (rad in B, the edge's direction); of a ``range_scan`` named N, its
beams' ranges ``N.range[k]`` (m, in [0, range_max]), from the first beam. A plug-in sensor's
readings are its own brain's, not the encoding's. :attr:`Encoding.names` lists the whole order.

The action (``action``): ``"thrust"``, the four thrusts [f1, f2, f3, f4] in N within ±thrust_max
(beyond, saturated and counted, as for any brain); or ``"wrench"``, a body force [X, Y, N] (N, N,
N·m) turned into thrusts by the thrust allocation (:func:`fleet.model.allocate`, eq. 7–8, scaled
down together when one would exceed ±thrust_max).

What the vessel announces is a rule, not the policy's: latched → ``docked`` (to what it is latched
to); a vessel that docks → ``docking``, attempt 1, from the first tick (``attempt_started`` then);
any other → ``formed`` within ``formation.tolerance`` of its slot, else ``forming``. A docking
vessel's logged reference is the docking line's point at t (so ``fleet bag info`` shows how far
the policy sails from the paper's line).
"""

from __future__ import annotations

import importlib
import math
from typing import Any, Callable, Literal, Sequence, get_args

import numpy as np
from pydantic import Field

from fleet.brain import (Brain, BrainContext, BrainError, BrainEvent, BrainParams, Decision, dock_of, inbox,
                         Observation, neighbours_B, neighbours_W, reading_of)
from fleet.geometry import PAPER_LINE_S, DockingGeometry, Pose, relative
from fleet.model import allocate, world_to_body
from fleet.plugins import MISSING, attribute
from fleet.protocol import Phase
from fleet.scenario import Scenario
from fleet.sensor import ObstaclesReading, RangeScanReading
from fleet.task import Task
from vessel_agent.docking import docking_line

ActionKind = Literal["thrust", "wrench"]
ACTIONS: tuple[str, ...] = get_args(ActionKind)
PHASES: tuple[str, ...] = get_args(Phase)
OWN = ("x", "y", "psi", "u", "v", "r", "slot.present", "slot.dx", "slot.dy", "dock.present", "dock.port_dx",
       "dock.port_dy", "dock.port_dpsi", "dock.origin_dx", "dock.origin_dy", "target.present", "target.dx", "target.dy",
       "target.dpsi", "latched", "t")
PER_NEIGHBOUR = ("sensed", "dx", "dy", "dpsi", "heard", *(f"phase.{p}" for p in PHASES), "attempt", "docked")
PER_OBSTACLE = ("present", "dx", "dy", "distance", "radius", "edge")
_BOUND = {"psi": math.pi, "dpsi": math.pi, "port_dpsi": math.pi, "edge": math.pi}  # target.dpsi: its leaf is dpsi  # |angle| ≤ π; masks and one-hots in [0, 1]
_MASKS = ("present", "latched", "sensed", "heard", "docked")
_ONE_HOT = {p: [float(p == q) for q in PHASES] for p in PHASES}


def line_neighbours(ids: Sequence[str], vessel: str) -> list[str]:
    """The other vessels of the fleet ``ids`` (in line order), nearest to ``vessel`` first (the lower one of a tie)."""
    ids = list(ids)
    i = ids.index(vessel)
    return sorted((v for v in ids if v != vessel), key=lambda v: (abs(ids.index(v) - i), ids.index(v)))


class Encoding:
    """A vessel's observation as an array and an action array as its decision (see the module).

    Parameters
    ----------
    ctx
        What the vessel may know (:class:`fleet.brain.BrainContext`): its model, the fleet, its briefing.
    neighbours
        How many neighbour slots (None: every other vessel of the fleet).
    action
        ``"thrust"`` or ``"wrench"``.

    :meth:`of` builds it from a scenario, as the environments and ``fleet run`` brief the vessel.
    """

    @classmethod
    def of(cls, scenario: Scenario, vessel: str, neighbours: int | None = None,
           action: ActionKind = "thrust", task: Task | None = None) -> "Encoding":
        """The encoding of ``vessel`` in ``scenario``, briefed by its ``task`` (by default the
        scenario's own, built here)."""
        from fleet.brains import brain_context
        from fleet.tasks import task_of

        if vessel not in scenario.ids:
            raise ValueError(f"no vessel {vessel!r} in {scenario.name} (vessels: {', '.join(scenario.ids)})")
        briefing = (task or task_of(scenario).build(scenario)).briefing(vessel)
        return cls(brain_context(scenario, vessel, BrainParams(), briefing), neighbours, action)

    def __init__(self, ctx: BrainContext, neighbours: int | None = None, action: ActionKind = "thrust") -> None:
        if action not in ACTIONS:
            raise ValueError(f"action {action!r}: expected one of {', '.join(ACTIONS)}")
        if neighbours is not None and not (isinstance(neighbours, int) and neighbours >= 0):
            raise ValueError(f"neighbours {neighbours!r}: expected a count ≥ 0 or None")
        b = ctx.briefing
        self.ctx, self.vessel, self.action = ctx, ctx.vessel, action
        others = line_neighbours(ctx.fleet, ctx.vessel)
        self.neighbours = others[:len(others) if neighbours is None else neighbours]
        self.slots = len(others) if neighbours is None else neighbours
        self.model = ctx.model
        self.dt = ctx.dt
        self.slot = b.slot
        self.host = b.host
        self.docks = b.docking is not None and (b.port is not None or self.host is not None)
        self._fixed = dock_of(ctx)
        self.targets = (b.goal,) if b.goal is not None else b.waypoints  # the places it is told to go
        self.leg = 0  # the one it sails for
        self.names: tuple[str, ...] = OWN + tuple(f"neighbour[{k}].{f}" for k in range(self.slots) for f in PER_NEIGHBOUR)
        self.sensors = [(name, s.reading, s.params) for name, s in ctx.sensors.items()
                        if s.reading in (ObstaclesReading, RangeScanReading)]  # the built-ins it encodes
        for name, reading, p in self.sensors:
            self.names += (tuple(f"{name}[{k}].{f}" for k in range(p["most"]) for f in PER_OBSTACLE)
                           if reading is ObstaclesReading else tuple(f"{name}.range[{k}]" for k in range(p["beams"])))
        self.low, self.high = self._bounds()
        f = self.model.thrust_max
        reach = f * (self.model.a + self.model.b)  # N·m: the largest yaw moment, all four at ±f
        self.action_high = np.array([f] * 4 if action == "thrust" else [2 * f, 2 * f, reach], dtype=np.float32)
        self.action_low = -self.action_high

    def restart(self) -> None:
        """A new episode: back to the first waypoint."""
        self.leg = 0

    @property
    def size(self) -> int:
        return len(self.names)

    def _bounds(self) -> tuple[np.ndarray, np.ndarray]:
        high = np.full(self.size, np.inf, dtype=np.float32)
        low = -high
        for k, name in enumerate(self.names):
            leaf = name.rsplit(".", 1)[-1]
            if leaf in _BOUND:
                low[k], high[k] = -_BOUND[leaf], _BOUND[leaf]
            elif leaf in _MASKS or name.split(".")[-2:-1] == ["phase"]:
                low[k], high[k] = 0.0, 1.0
            elif leaf in ("attempt", "t"):
                low[k] = 0.0
        high[self.names.index("t")] = self.ctx.t_max
        for name, reading, p in self.sensors:
            if reading is RangeScanReading:
                k = self.names.index(f"{name}.range[0]")
                low[k:k + p["beams"]], high[k:k + p["beams"]] = 0.0, p["range_max"]
        return low, high

    def geometry(self, obs: Observation) -> DockingGeometry | None:
        """Where it docks, in W: the fixed dock, or from its host's sensed pose (None: it does not
        dock, or does not sense its host)."""
        if self._fixed is not None or self.host is None:
            return self._fixed
        return dock_of(self.ctx, neighbours_W(obs).get(self.host))

    def observe(self, obs: Observation) -> np.ndarray:
        """The observation array (float32, :attr:`names` in order) of one observation."""
        x, y, psi, u, v, r = obs.nav
        me = Pose(x, y, psi)
        out = [x, y, psi, u, v, r]
        out += [1.0, *world_to_body(self.slot[0] - x, self.slot[1] - y, psi)] if self.slot else [0.0] * 3
        geo = self.geometry(obs)
        if geo is None:
            out += [0.0] * 6
        else:
            port, origin = relative(me, geo.port_W), relative(me, geo.origin_W)
            out += [1.0, port.x, port.y, port.psi, origin.x, origin.y]
        target = self._target(x, y)
        out += [0.0] * 4 if target is None else [1.0, *relative(me, target)]
        out += [float(obs.latched_to is not None), obs.t]
        sensed, heard = neighbours_B(obs), inbox(obs)
        for k in range(self.slots):
            vessel = self.neighbours[k] if k < len(self.neighbours) else None
            p, e = sensed.get(vessel), heard.get(vessel)
            out += [1.0, p.x, p.y, p.psi] if p is not None else [0.0] * 4
            if e is None:
                out += [0.0] * (len(PER_NEIGHBOUR) - 4)
            else:
                out += [1.0, *_ONE_HOT[e.phase], float(e.attempt), float(e.docked_to is not None)]
        for name, reading, p in self.sensors:
            got = reading_of(obs, name, reading)
            if reading is RangeScanReading:
                out += got.ranges if got is not None else [p["range_max"]] * p["beams"]
                continue
            seen = got.seen[:p["most"]] if got is not None else []
            for o in seen:
                out += [1.0, o.dx, o.dy, o.distance, o.radius, o.edge]
            out += [0.0] * (len(PER_OBSTACLE) * (p["most"] - len(seen)))
        return np.array(out, dtype=np.float32)

    def _target(self, x: float, y: float) -> Pose | None:
        """The place it sails for from (x, y): the next waypoint once within the radius of this one."""
        if not self.targets:
            return None
        reach = self.ctx.briefing.radius
        while (self.leg + 1 < len(self.targets) and reach is not None
               and math.hypot(x - self.targets[self.leg].x, y - self.targets[self.leg].y) <= reach):
            self.leg += 1
        return self.targets[self.leg]

    def decide(self, action: Any, obs: Observation) -> Decision:
        """The decision of an action array: its thrusts, and what the vessel announces (the rule above)."""
        a = np.asarray(action, dtype=float)
        if a.shape != self.action_high.shape:
            raise ValueError(f"a {self.action} action has shape {self.action_high.shape}, not {a.shape}")
        thrust = a.tolist() if self.action == "thrust" else allocate(a, self.model)[0]
        if obs.latched_to is not None:
            return Decision(thrust=thrust, latch=True, phase="docked", attempt=1, docked_to=obs.latched_to)
        if self.docks:
            geo = self.geometry(obs)
            ref = None if geo is None else docking_line(geo, PAPER_LINE_S).at(obs.t)
            events = [BrainEvent("attempt_started", {"attempt": 1, "phase": "docking"})] if obs.tick == 0 else []
            return Decision(thrust=thrust, latch=True, phase="docking", attempt=1, ref=ref, events=events)
        if self.slot is None:  # no line to form: nothing to announce but that
            return Decision(thrust=thrust)
        sx, sy = self.slot
        formed = math.hypot(obs.nav[0] - sx, obs.nav[1] - sy) < self.ctx.briefing.radius
        return Decision(thrust=thrust, phase="formed" if formed else "forming")


# -- the brain ----------------------------------------------------------------------------------------
class PolicyParams(BrainParams):
    """A policy, named as module:function, and the encoding it was trained with."""

    policy: str = Field(pattern=r"^[A-Za-z_][A-Za-z0-9_.]*:[A-Za-z_][A-Za-z0-9_.]*$",
                        description="module:function, observation array → action array")
    action: ActionKind = Field("thrust", description="thrust: [f1, f2, f3, f4] in N; wrench: [X, Y, N] in B")
    neighbours: int | None = Field(None, ge=0, description="neighbour slots (None: every other vessel)")


def load_policy(name: str) -> Callable[[np.ndarray], Any]:
    """The function ``module:function`` (the module on the path); BrainError in one line if not found."""
    module, _, attr = name.partition(":")
    try:
        obj = importlib.import_module(module)
    except Exception as exc:  # whatever the module raises while importing is the policy's fault
        raise BrainError(f"brain 'policy': cannot import {module}: {type(exc).__name__}: {exc}") from None
    obj = attribute(obj, attr)
    if obj is MISSING:
        raise BrainError(f"brain 'policy': module {module} has no {attr}")
    if not callable(obj):
        raise BrainError(f"brain 'policy': {name} is not a function")
    return obj


class PolicyBrain(Brain):
    """A trained policy: observation array → action array, with the environments' encoding."""

    Params = PolicyParams

    @classmethod
    def prepare(cls, ctx: BrainContext) -> None:
        """Find the policy before anything starts."""
        load_policy(ctx.params.policy)

    def __init__(self, ctx: BrainContext) -> None:
        super().__init__(ctx)
        p = ctx.params
        self.encoding = Encoding(ctx, p.neighbours, p.action)
        self.act = load_policy(p.policy)

    def step(self, obs: Observation) -> Decision:
        return self.encoding.decide(self.act(self.encoding.observe(obs)), obs)

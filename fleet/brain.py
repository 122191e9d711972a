"""The brain interface: what decides for one vessel (docs/design.md, "Brains").

A brain is a class, constructed once per vessel with a :class:`BrainContext` (what its vessel may
know: its id, its own model, the fleet's order, its validated parameters, and its briefing — its
part of the task) and stepped once per control period with that vessel's observation
(:class:`fleet.protocol.Obs`: its own navigation, its neighbours' relative poses in its body frame,
the radio inbox, the latch sensor — never the truth). It returns a :class:`Decision`:
its actuators (the four thrusts, the latch), what it announces over the radio, and optionally
what it wants logged::

    from fleet.brain import Brain, BrainParams, Decision, neighbours_W
    from fleet.model import allocate

    class Drift(Brain):
        '''Thrusters off.'''

        def step(self, obs):
            return Decision(thrust=(0.0, 0.0, 0.0, 0.0))

A brain is pure: no I/O, no clock, no global state; the same observations give the same decisions.
Its parameters are a :class:`BrainParams` model of its own (``Params``), validated before anything
starts. The shells (:mod:`vessel_agent.node`) check every decision: a brain that raises, or returns
a non-finite or wrongly shaped decision, never sends it. This module imports nothing but the
contract, so a brain can be written, tested and stepped without a network.
"""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal, Mapping, Sequence

import msgspec
import numpy as np
from pydantic import ValidationError

from fleet.geometry import DockingGeometry, Pose, compose_all, port_geometry
from fleet.model import VesselParams
from fleet.params import Params, error_of
from fleet.protocol import AGENT_EVENTS, Cmd, Event, InboxEntry, Obs, ObsRecord, Phase, Status, reading_attribute
from fleet.sensor import ObstaclesReading
from fleet.task import Briefing

# What a brain is stepped with: in a fleet, the agent's fast decoding (fleet.protocol.ObsRecord: the
# same attributes, frozen, its sensors' readings as their structs); in a test or an environment's
# encoding, possibly the message itself (fleet.protocol.Obs, its readings as maps).
Observation = Obs | ObsRecord

# The events a brain may report about itself (the shell adds bad_message and brain_error).
BrainEventKind = Literal["attempt_started", "attempt_failed", "docking_abandoned"]


class BrainError(RuntimeError):
    """A brain that cannot be found, built or trusted; the message is one line naming the brain."""


class BrainParams(Params):
    """Base of a brain's parameters: strict (a quoted number is an error), immutable, finite.

    TOML arrays arrive as lists and become tuples first (declare them as tuples), as in scenarios.
    """


@dataclass(frozen=True)
class BrainContext:
    """What a brain may know before the run — what its vessel may know, and nothing of the truth:

    vessel : its id.   params : its validated parameters.
    model : its own prediction model (possibly mismatched with the true vessel); ``thrust_max``
        bounds every thrust.   output_offset : its prediction model's output offset [x, y, ψ].
    dt : s, the control period T.   t_max : s, the run's time limit.
    fleet : the fleet's ids, in their order on the line.
    safe_distance : m, the centre distance below which the world counts a near miss.
    briefing : its part of the task (its slot, host, dock, goal or waypoints): the only way it
        learns its goal.
    sensors : its sensors but ``neighbours``, by name, each its kind, ``Reading`` and parameters
        (:class:`fleet.sensor.SensorSpec`; their readings are ``obs.sensors``' parts); none for the
        paper's scenarios.

    It holds no true model, no disturbance and no other vessel's start pose.
    """

    vessel: str
    params: BrainParams
    model: VesselParams
    dt: float
    fleet: tuple[str, ...]
    briefing: Briefing = field(default_factory=Briefing)
    output_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    t_max: float = math.inf
    safe_distance: float = 1.0
    sensors: Mapping[str, Any] = field(default_factory=dict)  # name → fleet.sensor.SensorSpec


@dataclass(frozen=True)
class BrainEvent:
    """An event the brain reports about itself (``detail`` values: str, bool, int, float, lists)."""

    kind: BrainEventKind
    detail: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Decision:
    """What a brain decides in one control period.

    thrust : N, ``[f1, f2, f3, f4]`` (left, right, front, rear); beyond ±thrust_max it is saturated
        (and counted in the status); non-finite or not four numbers, it is a brain error.
    latch : arm the latch (an actuator): the world latches the vessel to its host or dock once it is
        inside the capture envelope, and lets go when it is disarmed.
    phase, attempt, docked_to : what the vessel announces over the radio, the standard label —
        labels, never a verdict: the task judges from the truth. Announcing ``abandoned`` gives up,
        and the run fails.
    announce : the brain's own radio content, a small map its neighbours find in their inbox
        (``entry.announce``): at most 8 snake_case keys, each to a bool, an integer, a finite number,
        a text of at most 64 characters, a list of at most 16 numbers, or None.
    ref : [x, y, ψ] in W, the pose it steers to at this tick; None: where it is (no reference).
    pred : [[x, y], …] in W, its predicted path.   cost : its objective, if any.
    solve_ms : its own compute time; None: the shell measures the step.   solver_ok : its solver's.
    formation_error : m from its slot (None: unknown).   events : what it reports about itself.
    """

    thrust: Sequence[float]
    latch: bool = False
    phase: Phase = "forming"
    attempt: int = 0
    docked_to: str | None = None
    announce: Mapping[str, Any] = field(default_factory=dict)
    ref: Sequence[float] | None = None
    pred: Sequence[Sequence[float]] = ()
    cost: float = 0.0
    solve_ms: float | None = None
    solver_ok: bool = True
    formation_error: float | None = None
    events: Sequence[BrainEvent] = ()


class Brain(abc.ABC):
    """Decides for one vessel; subclass it and write :meth:`step` (and ``Params``, if it has any).

    The first line of the class's docstring is its summary in ``fleet brains``.
    """

    Params: ClassVar[type[BrainParams]] = BrainParams  # no parameters

    def __init__(self, ctx: BrainContext) -> None:
        self.ctx = ctx

    @classmethod
    def prepare(cls, ctx: BrainContext) -> None:
        """Build what the brain needs before the run (a compiled controller, say): called by ``fleet
        run`` for every vessel of this brain before any agent starts. Nothing by default."""

    @abc.abstractmethod
    def step(self, obs: Observation) -> Decision:
        """The decision of one control period, from this period's observation."""


def dock_of(ctx: BrainContext, host_W: Pose | None = None) -> DockingGeometry | None:
    """Where the vessel docks, in W, from its briefing: the fixed dock, or the port on its host at the
    host's sensed pose ``host_W`` (None: it does not dock, or does not sense its host)."""
    b = ctx.briefing
    if b.docking is None or (b.port is None and (b.host is None or host_W is None)):
        return None
    if b.port is not None:
        return port_geometry(b.docking)
    return port_geometry(b.docking, host_W, ctx.fleet.index(b.host) > ctx.fleet.index(ctx.vessel))


# -- what every brain needs from an observation -------------------------------------------------------
def own_pose_W(obs: Observation) -> Pose:
    """The vessel's sensed pose in W."""
    return Pose(obs.nav[0], obs.nav[1], obs.nav[2])


def neighbours_B(obs: Observation) -> dict[str, Pose]:
    """Each sensed vessel's pose in this vessel's body frame B, by id (dx forward, dy to port)."""
    return {n.id: Pose(n.dx, n.dy, n.dpsi) for n in obs.neighbours}


def neighbours_W(obs: Observation) -> dict[str, Pose]:
    """Each sensed vessel's pose in W, by id (composed with the sensed own pose)."""
    return dict(zip((n.id for n in obs.neighbours),
                    compose_all(own_pose_W(obs), ((n.dx, n.dy, n.dpsi) for n in obs.neighbours))))


def inbox(obs: Observation) -> dict[str, InboxEntry]:
    """The latest announcement heard over the radio from each vessel, by id."""
    return {e.id: e for e in obs.inbox}


def reading_of(obs: Observation, name: str, reading: type) -> Any:
    """What the vessel's sensor ``name`` gives it now, as its ``Reading`` struct (in a fleet
    ``obs.sensors`` holds them so already; an observation decoded as :class:`Obs`, as a map); None: nothing."""
    got = obs.sensors.get(name) if isinstance(obs.sensors, dict) else getattr(obs.sensors, reading_attribute(name), None)
    return got if got is None or isinstance(got, reading) else msgspec.convert(got, reading)


def readings(obs: Observation, ctx: BrainContext, reading: type) -> list[Any]:
    """What every sensor of the vessel whose ``Reading`` is ``reading`` gives it now, as that struct."""
    got = (reading_of(obs, name, reading) for name, spec in ctx.sensors.items() if spec.reading is reading)
    return [r for r in got if r is not None]


def obstacle_points_W(obs: Observation, ctx: BrainContext) -> np.ndarray:
    """(K, 2): the nearest point of every obstacle the vessel's ``obstacles`` sensors see, in W (from
    its sensed pose): a circle's boundary towards it, an edge's nearest point."""
    seen = [o for r in readings(obs, ctx, ObstaclesReading) for o in r.seen]
    if not seen:
        return np.zeros((0, 2))
    x, y, psi = obs.nav[0], obs.nav[1], obs.nav[2]
    c, s = math.cos(psi), math.sin(psi)
    points = []
    for o in seen:
        dx, dy = o.dx, o.dy
        if o.radius > 0:  # the centre: the boundary towards the vessel
            d = math.hypot(dx, dy)
            if d > 0:
                dx, dy = dx - o.radius * dx / d, dy - o.radius * dy / d
        points.append((x + c * dx - s * dy, y + s * dx + c * dy))
    return np.array(points)


# -- the shell's side: a decision checked and turned into messages -------------------------------------
def _plan_xy(pred: Any) -> list[list[float]]:
    """The planned positions [x, y] of a decision's ``pred`` (an array's in one call: the same floats)."""
    if isinstance(pred, np.ndarray) and pred.dtype == np.float64 and pred.ndim == 2 and pred.shape[1] >= 2:
        return pred[:, :2].tolist()
    return [[float(p[0]), float(p[1])] for p in pred]


def checked_messages(decision: Decision, obs: Observation, vessel: str, thrust_max: float,
             measured_ms: float) -> tuple[Cmd, Status, list[Event]]:
    """The command, status and events of a decision; BrainError (one line) if it cannot be sent.

    Thrusts beyond ±``thrust_max`` are saturated; the status counts how many (``saturated``).
    """
    if not isinstance(decision, Decision):
        raise BrainError(f"step returned {type(decision).__name__}, not a Decision")
    try:
        thrust = np.asarray(decision.thrust, dtype=float)
    except (TypeError, ValueError) as exc:
        raise BrainError(f"thrust is not four numbers: {exc}") from None
    if thrust.shape != (4,):
        raise BrainError(f"thrust has shape {thrust.shape}, expected (4,)")
    forces = thrust.tolist()  # four numbers: plain floats are quicker to check than an array
    if not all(math.isfinite(f) for f in forces):
        raise BrainError(f"thrust is not finite: {forces}")
    saturated = sum(abs(f) > thrust_max for f in forces)
    if saturated:
        forces = [min(max(f, -thrust_max), thrust_max) for f in forces]
    ref = obs.nav[:3] if decision.ref is None else [float(v) for v in decision.ref]
    solve_ms = measured_ms if decision.solve_ms is None else decision.solve_ms
    try:
        cmd = Cmd(tick=obs.tick, thrust=forces, phase=decision.phase, attempt=decision.attempt,
                  docked_to=decision.docked_to, latch=decision.latch, announce=dict(decision.announce))
        status = Status(tick=obs.tick, phase=decision.phase, attempt=decision.attempt, solve_ms=solve_ms,
                        solver_ok=decision.solver_ok, cost=decision.cost, ref=ref,
                        pred=_plan_xy(decision.pred),
                        formation_error=decision.formation_error, saturated=saturated)
        events = [Event(tick=obs.tick, t=obs.t, kind=e.kind, vessel=vessel, detail=dict(e.detail))
                  for e in decision.events]
    except ValidationError as exc:  # the first error, on one line
        where, msg, _ = error_of(exc)
        raise BrainError(f"decision.{where}: {msg}") from None
    except ValueError as exc:  # a plan of the wrong shape, say
        raise BrainError(f"decision.: {exc}") from None
    if any(e.kind not in AGENT_EVENTS for e in events):
        raise BrainError("decision.events: a brain reports only attempt_started, attempt_failed, "
                         "docking_abandoned")
    return cmd, status, events


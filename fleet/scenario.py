"""Scenario files (TOML): typed, validated once, immutable (docs/design.md, "Scenarios").

Every table except ``[[vessel]]`` may be left out and then takes the paper's value or the default
documented here. Unknown keys, wrong types and out-of-range values raise :class:`ScenarioError` with
one line that names the key.
"""

from __future__ import annotations

import math
import re
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import numpy as np
from pydantic import Field, ValidationError, ValidationInfo, field_validator, model_validator

from fleet import obstacles
from fleet.geometry import contact_hull
from fleet.model import VesselParams
from fleet.protocol import FIXED_DOCK, ID_PATTERN, MAX_ID_LENGTH
from fleet.params import Params, error_of

Pos = Annotated[float, Field(gt=0.0)]
# Physical ranges: wide enough for any surface vessel from a model boat to a ship, narrow enough
# that the numbers stay finite (a mass of 1e-300 kg would turn the run into NaNs).
Length = Annotated[float, Field(ge=0.01, le=500.0)]  # m
Mass = Annotated[float, Field(ge=1e-3, le=1e9)]  # kg, or kg·m² for the yaw inertia
Damping = Annotated[float, Field(ge=0.0, le=1e9)]  # N·s/m, or N·m·s/rad
Thrust = Annotated[float, Field(gt=0.0, le=1e7)]  # N
Seconds = Annotated[float, Field(gt=0.0, le=1e6)]
Coordinate = Annotated[float, Field(ge=-1e6, le=1e6)]  # m, rad, N or m/s: a finite, bounded input
MAX_NAME_LENGTH = 100  # a scenario's name: it names runs, logs and keys
MAX_TICKS = 10_000_000  # t_max / dt_control: a run longer than this is a typo
RK4_STABLE = 2.5  # λ·h below RK4's real-axis stability limit (≈ 2.785), with a margin
NonNeg = Annotated[float, Field(ge=0.0)]
Vec2 = Annotated[tuple[float, float], Field()]
Vec3 = Annotated[tuple[float, float, float], Field()]


# What a run is for when its scenario names no [task]: a line formation alone; one vessel docking
# onto a fixed dock; a mission (form the line, then dock the vessels onto one another).
ScenarioKind = Literal["formation", "fixed_dock", "mission"]
# A plug-in (a brain, a task): a registered name (``paper``) or ``module:Class`` (docs/design.md, "Plug-ins").
PLUGIN_NAME = r"^[A-Za-z_][A-Za-z0-9_.\-]*(:[A-Za-z_][A-Za-z0-9_.]*)?$"
PLUGIN_NAME_MAX = 200
BrainName = Annotated[str, Field(min_length=1, max_length=PLUGIN_NAME_MAX, pattern=PLUGIN_NAME)]
DEFAULT_BRAIN = "paper"


class ScenarioError(ValueError):
    """A scenario that cannot run; the message is one line naming the key."""


class _Table(Params):
    """A table of a scenario: strict, immutable, finite; TOML arrays become tuples (fleet.params)."""


class SimConfig(_Table):
    dt_control: Annotated[float, Field(ge=1e-3, le=10.0)] = 0.2  # s, control period T of the paper
    dt_physics: Annotated[float, Field(ge=1e-4, le=10.0)] = 0.02  # s, RK4 sub-step of the world; divides dt_control
    t_max: Seconds = 600.0  # s, the run stops here at the latest
    # lockstep: a tick once every command is in; realtime: on the clock
    mode: Literal["lockstep", "realtime"] = "lockstep"
    cmd_timeout: Annotated[float, Field(gt=0.0, le=3600.0)] = 5.0  # s of wall time the world waits for a command
    realtime_scale: Annotated[float, Field(gt=0.0, le=1000.0)] = 1.0  # realtime: simulated s per wall s
    startup_timeout: Annotated[float, Field(gt=0.0, le=3600.0)] = 60.0  # s of wall time for every agent to come alive

    @model_validator(mode="after")
    def _physics_divides_control(self) -> "SimConfig":
        if self.dt_physics > self.dt_control:
            raise ValueError("sim.dt_physics must not exceed sim.dt_control")
        ratio = self.dt_control / self.dt_physics
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError("sim.dt_physics must divide sim.dt_control")
        if self.t_max / self.dt_control > MAX_TICKS:
            raise ValueError(f"sim.t_max is more than {MAX_TICKS} control periods")
        return self

    @property
    def substeps(self) -> int:
        return round(self.dt_control / self.dt_physics)


class ModelConfig(_Table):
    a: Length = VesselParams.a
    b: Length = VesselParams.b
    m11: Mass = VesselParams.m11
    m22: Mass = VesselParams.m22
    m33: Mass = VesselParams.m33
    Xu: Damping = VesselParams.Xu
    Yv: Damping = VesselParams.Yv
    Nr: Damping = VesselParams.Nr
    thrust_max: Thrust = VesselParams.thrust_max

    def params(self) -> VesselParams:
        return VesselParams(**self.model_dump())


class FormationConfig(_Table):
    """The line the fleet forms (the formation and mission tasks'), and the world's near-miss distance."""

    start: Vec2 = (0.0, 2.0)  # w^d(0) in W, m
    end: Vec2 = (10.0, 2.0)  # w^d(1) in W, m
    safe_distance: Pos = 1.0  # m, centre distance below which a near miss is counted
    tolerance: Pos = 0.1  # m, slot error below which a vessel counts as formed


class CaptureEnvelope(_Table):
    position: Pos = 0.02  # m, distance of the vessel from the port
    heading_deg: Pos = 2.0  # deg, heading difference to the port
    speed: Pos = 0.05  # m/s, speed relative to the host


class DockingConfig(_Table):
    order: tuple[str, ...] | None = None  # docking vessels, first to last; the anchor is the host of the first
    port: Vec3 | None = None  # a fixed dock [x, y, ψ] in W
    host_port: Vec3 = (-0.9, 0.0, 0.0)  # where a docking vessel's centre latches, in the host's frame B
    # (for a host lying behind the docking vessel, x of host_port and approach is mirrored)
    approach: Vec2 = (-2.0, 1.0)  # the docking line's origin, from the port, in the port's frame
    capture: CaptureEnvelope = CaptureEnvelope()  # the world's latch: inside it, an armed latch holds

    @model_validator(mode="after")
    def _one_kind(self) -> "DockingConfig":
        if (self.order is None) == (self.port is None):
            raise ValueError("docking needs exactly one of docking.order or docking.port")
        return self


class PredictionModel(_Table):
    """The agent's own model: the true model with these overrides, plus an output offset."""

    a: Length | None = None
    b: Length | None = None
    m11: Mass | None = None
    m22: Mass | None = None
    m33: Mass | None = None
    Xu: Damping | None = None
    Yv: Damping | None = None
    Nr: Damping | None = None
    output_offset: Vec3 = (0.0, 0.0, 0.0)  # added to the predicted output [x, y, ψ]

    def params(self, true: VesselParams) -> VesselParams:
        overrides = {k: v for k, v in self.model_dump(exclude={"output_offset"}).items() if v is not None}
        return true.with_overrides(**overrides)


class VesselConfig(_Table):
    id: Annotated[str, Field(min_length=1, max_length=MAX_ID_LENGTH, pattern=ID_PATTERN)]  # its name: a key chunk
    # [x, y, ψ] in W at t = 0, m and rad; None: drawn from [start]
    pose: tuple[Coordinate, Coordinate, Coordinate] | None = None
    prediction_model: PredictionModel = PredictionModel()
    brain: BrainName | None = None  # None: the fleet's (the top-level ``brain``)
    brain_params: dict[str, Any] | None = None  # merged over the fleet's when the brain is the fleet's

    @model_validator(mode="after")
    def _not_reserved(self) -> "VesselConfig":
        if self.id == FIXED_DOCK:
            raise ValueError(f"vessel.id {FIXED_DOCK!r} is reserved for the fixed dock")
        return self


class StartConfig(_Table):
    """Seeded random start poses for vessels without a ``pose``."""

    box: tuple[float, float, float, float] = (0.0, 4.0, 10.0, 12.0)  # [x_min, y_min, x_max, y_max] in W, m
    min_separation: Pos = 1.5  # m between any two start positions

    def draw(self, n: int, seed: int) -> list[tuple[float, float, float]]:
        """n poses, uniformly in the box and at least min_separation apart (rejection sampling)."""
        import random

        rng = random.Random(seed)
        x0, y0, x1, y1 = self.box
        poses: list[tuple[float, float, float]] = []
        for _ in range(10_000):
            if len(poses) == n:
                break
            x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
            if all(math.hypot(x - p[0], y - p[1]) >= self.min_separation for p in poses):
                poses.append((x, y, rng.uniform(-math.pi, math.pi)))
        if len(poses) == n:
            return poses
        raise ValueError(f"start.box is too small for {n} vessels {self.min_separation:g} m apart")


class SensingConfig(_Table):
    range: Pos = 30.0  # m, neighbours further away are not sensed
    noise_position: NonNeg = 0.0  # m, std of relative-position noise
    noise_heading: NonNeg = 0.0  # rad, std of relative-heading noise


class RadioConfig(_Table):
    range: Pos = 1000.0  # m
    loss: Annotated[float, Field(ge=0.0, lt=1.0)] = 0.0  # probability a message is dropped
    delay_ticks: Annotated[int, Field(ge=0, le=1000)] = 0  # periods a message takes to arrive


class _PluginTable(_Table):
    """A table naming a plug-in: the keys of ``OWN`` are the world's, every other one the kind's own
    parameters (``params``), checked by the kind's model."""

    OWN: ClassVar[tuple[str, ...]] = ("kind", "name")

    @model_validator(mode="before")
    @classmethod
    def _params_apart(cls, data: Any) -> Any:
        if isinstance(data, dict) and "params" not in data:
            return {**{k: v for k, v in data.items() if k in cls.OWN},
                    "params": {k: v for k, v in data.items() if k not in cls.OWN}}
        return data


DISTURBANCE_KEYS = ("kind", "name", "vessels", "start", "stop", "attempt")  # the world's; the rest the kind's


class DisturbanceTable(_PluginTable):
    """One component of the sea (a ``[[disturbance]]`` table): its ``kind`` (a registered
    disturbance, see ``fleet disturbances``, or ``module:Class``), its ``name`` (its random stream;
    by default its kind, then ``<kind>-2``, ``<kind>-3`` … for the later ones of that kind), where and
    when the world applies it (``vessels``, ``start``, ``stop``, ``attempt``) and its parameters:
    every other key, checked by the kind's own model (:mod:`fleet.disturbances`).

    With ``attempt`` set, it acts in that attempt and the later ones, and ``start``/``stop`` are
    measured from the start of each such attempt; otherwise from t = 0.
    """

    # a registered disturbance or module:Class
    kind: Annotated[str, Field(pattern=PLUGIN_NAME, max_length=PLUGIN_NAME_MAX)]
    # its stream; default: its kind
    name: Annotated[str, Field(pattern=ID_PATTERN, max_length=MAX_ID_LENGTH)] | None = None
    vessels: tuple[str, ...] | None = None  # the vessels it acts on; default: all
    start: NonNeg = 0.0  # s: when it starts acting
    stop: NonNeg | None = None  # s: when it stops; default: never
    # from this docking attempt on, its times from each attempt's start
    attempt: Annotated[int, Field(ge=1)] | None = None
    params: dict[str, Any] = Field(default_factory=dict)  # the kind's: every other key of the table
    OWN: ClassVar[tuple[str, ...]] = DISTURBANCE_KEYS

    @model_validator(mode="after")
    def _window(self) -> "DisturbanceTable":
        if self.stop is not None and self.stop <= self.start:
            raise ValueError("disturbance.stop must be after disturbance.start")
        return self

    def applies_to(self, vessel: str) -> bool:
        return self.vessels is None or vessel in self.vessels


class SensorTable(_PluginTable):
    """One sensor of every vessel (a ``[[sensor]]`` table): its ``kind`` (a registered sensor, see
    ``fleet sensors``, or ``module:Class``), its ``name`` (its random stream and its part of the
    observation, ``obs.sensors.<name>``; by default its kind, then ``<kind>-2`` …) and its
    parameters: every other key, checked by the kind's own model (:mod:`fleet.sensors`)."""

    kind: Annotated[str, Field(pattern=PLUGIN_NAME, max_length=PLUGIN_NAME_MAX)]  # a registered sensor or module:Class
    # its stream and part; default: its kind
    name: Annotated[str, Field(pattern=ID_PATTERN, max_length=MAX_ID_LENGTH)] | None = None
    params: dict[str, Any] = Field(default_factory=dict)  # the kind's: every other key of the table


ObstacleKind = Literal["circle", "polygon", "polyline"]
SHAPE_KEYS: dict[str, tuple[str, ...]] = {"circle": ("centre", "radius"), "polygon": ("points",),
                                          "polyline": ("points", "side")}  # each kind's; the rest are every kind's
MAX_OBSTACLE_POINTS = 1000  # a polygon's or polyline's: its simplicity is checked over every pair of edges
Point = tuple[Coordinate, Coordinate]  # [x, y] in W, m
Extent = Annotated[float, Field(gt=0.0, le=1e6)]  # m


class ObstacleTable(_Table):
    """An obstacle on the water (an ``[[obstacle]]`` table), whose contact the world decides
    (docs/design.md, "Obstacles"): a buoy (``kind = "circle"``: ``centre``, ``radius``), a pier or a
    breakwater (``"polygon"``: ``points``, simple, either orientation) or a shoreline (``"polyline"``:
    ``points`` and ``side``, the land's walking from the first point, its end edges extended to
    infinity); moved along ``path`` = [[t, x, y], …] if given; a hull within ``safe_distance`` of
    it, not touching, is a near miss."""

    id: Annotated[str, Field(min_length=1, max_length=MAX_ID_LENGTH, pattern=ID_PATTERN)]  # its name in events
    kind: ObstacleKind  # circle | polygon | polyline
    centre: Point | None = Field(None, validate_default=True)  # a circle's [x, y] in W, m
    radius: Extent | None = Field(None, validate_default=True)  # a circle's, m
    points: Annotated[tuple[Point, ...], Field(max_length=MAX_OBSTACLE_POINTS)] | None = Field(
        None, validate_default=True)  # a polygon's or polyline's [[x, y], …] in W, m
    side: Literal["left", "right"] | None = Field(None, validate_default=True)  # a polyline's land, walking it
    path: Annotated[tuple[tuple[Annotated[float, Field(ge=0.0, le=1e7)], Coordinate, Coordinate], ...],
                    Field(min_length=2)] | None = None  # [[t (s), x, y], …]: the shape moved by (x, y) − the first
    safe_distance: Annotated[float, Field(ge=0.0, le=1e6)] = 0.5  # m of clearance below which a hull is a near miss

    @field_validator("centre", "radius", "points", "side")
    @classmethod
    def _of_its_kind(cls, value: Any, info: ValidationInfo) -> Any:
        if "kind" not in info.data:  # no kind: that is the error
            return value
        kind, key = info.data["kind"], info.field_name
        keys = " and ".join(SHAPE_KEYS[kind])
        if key in SHAPE_KEYS[kind] and value is None:
            raise ValueError(f"missing: a {kind} has {keys}")
        if key not in SHAPE_KEYS[kind] and value is not None:
            raise ValueError(f"a {kind} has no {key}, only {keys}")
        if key == "points" and value is not None:  # its count, its edges' lengths, its simplicity
            obstacles.Polygon(value) if kind == "polygon" else obstacles.Polyline(value, "left")
        return value

    @field_validator("path")
    @classmethod
    def _times_increase(cls, value: Any) -> Any:
        if value is not None:
            obstacles.Path(value)
        return value

    def obstacle(self) -> obstacles.Obstacle:
        """Its geometry (:class:`fleet.obstacles.Obstacle`)."""
        if self.kind == "circle":
            shape: obstacles.Shape = obstacles.Circle(self.centre, self.radius)
        elif self.kind == "polygon":
            shape = obstacles.Polygon(self.points)
        else:
            shape = obstacles.Polyline(self.points, self.side)
        return obstacles.Obstacle(self.id, shape, self.safe_distance,
                                  None if self.path is None else obstacles.Path(self.path))


# What a scenario held before the paper's tuning became the paper brain's parameters: [controller],
# the formation law's gains and the docking timings (vessel_agent/paper_params.py). An old-style file
# names where each went.
MOVED_FORMATION_GAINS = ("k", "gain_scaling", "apf", "Q_star", "delta", "beta", "gamma", "k_d", "theta_d_deg",
                         "max_speed", "vessel_speed")
MOVED_DOCKING_TIMINGS = ("duration", "settle", "return_duration", "approach_speed", "hold_min", "hold_max",
                         "max_attempts", "repeat_after_capture")


def moved_keys(data: dict[str, Any]) -> list[str]:
    """``old → new`` for every key of ``data`` (a scenario's TOML) that now belongs to the paper brain."""
    out = []
    controller = data.get("controller")
    if controller is not None:
        keys = sorted(controller) if isinstance(controller, dict) and controller else [""]
        out += [f"controller{'.' + k if k else ''} → brain_params.controller{'.' + k if k else ''}" for k in keys]
    formation = data.get("formation")
    if isinstance(formation, dict):
        out += [f"formation.{k} → brain_params.formation.{k}" for k in MOVED_FORMATION_GAINS if k in formation]
    docking = data.get("docking")
    if isinstance(docking, dict):
        out += [f"docking.{k} → brain_params.docking.{k}" for k in MOVED_DOCKING_TIMINGS if k in docking]
    return out


class Scenario(_Table):
    # names runs and logs
    name: Annotated[str, Field(min_length=1, max_length=MAX_NAME_LENGTH, pattern=r"^[A-Za-z0-9_\-.]+$")]
    description: str = ""  # what it is, for fleet scenarios
    seed: Annotated[int, Field(ge=0, le=2**63 - 1)] = 1  # every random stream's root
    brain: BrainName = DEFAULT_BRAIN  # every vessel's, unless its [[vessel]] names its own
    brain_params: dict[str, Any] = Field(default_factory=dict)  # the fleet brain's parameters
    sim: SimConfig = SimConfig()
    model: ModelConfig = ModelConfig()
    formation: FormationConfig = FormationConfig()
    docking: DockingConfig | None = None
    start: StartConfig = StartConfig()
    sensing: SensingConfig = SensingConfig()
    radio: RadioConfig = RadioConfig()
    vessel: tuple[VesselConfig, ...] = Field(min_length=1)
    disturbance: tuple[DisturbanceTable, ...] = ()
    sensor: tuple[SensorTable, ...] = ()  # none: the ``neighbours`` of [sensing]
    obstacle: tuple[ObstacleTable, ...] = ()  # what the world's hulls may hit: buoys, piers, shorelines
    # What the run is for: ``kind`` (a registered task or module:Class) and the task's parameters,
    # checked by its own model (fleet.tasks). None: the kind [docking] implies, without parameters.
    task: dict[str, Any] | None = None

    @model_validator(mode="before")
    @classmethod
    def _not_old_style(cls, data: Any) -> Any:
        moved = moved_keys(data) if isinstance(data, dict) else []
        if moved:
            raise ValueError("the paper's tuning is the paper brain's parameters now (set them in "
                             "[brain_params], or [vessel.brain_params]): " + ", ".join(moved))
        return data

    @model_validator(mode="after")
    def _consistent(self) -> "Scenario":
        if self.task is not None:
            kind = self.task.get("kind")
            if not isinstance(kind, str) or not re.match(PLUGIN_NAME, kind) or len(kind) > PLUGIN_NAME_MAX:
                raise ValueError("task.kind: name a task (see `fleet tasks`) or module:Class")
        ids = [v.id for v in self.vessel]
        if len(set(ids)) != len(ids):
            raise ValueError("vessel.id must be unique")
        if any(v.pose is None for v in self.vessel):
            drawn = iter(self.start.draw(sum(v.pose is None for v in self.vessel), self.seed))
            object.__setattr__(self, "vessel", tuple(
                v if v.pose is not None else v.model_copy(update={"pose": next(drawn)}) for v in self.vessel))
        for d in self.disturbance:
            for v in d.vessels or ():
                if v not in ids:
                    raise ValueError(f"disturbance.vessels names unknown vessel {v!r}")
        self._name_the_components()
        if self.docking is not None:
            if self.docking.port is not None and len(ids) != 1:
                raise ValueError("docking.port (a fixed dock) needs exactly one vessel")
            order = self.docking.order or ()
            for v in order:
                if v not in ids:
                    raise ValueError(f"docking.order names unknown vessel {v!r}")
            if len(set(order)) != len(order):
                raise ValueError("docking.order names a vessel twice")
            if order and self.host_of(order[0]) is None:
                raise ValueError(f"docking.order: {order[0]!r} has no line neighbour outside the order to dock onto")
        self._check_obstacles()
        self._check_integrable()
        return self

    def _check_obstacles(self) -> None:
        """Obstacle ids are unique and no vessel's; at t = 0 no vessel's hull touches an obstacle, nor
        would a vessel's moored at the fixed dock (the hull the world tests contact with)."""
        seen = set(self.ids)
        for k, o in enumerate(self.obstacle):
            if o.id in seen:
                whose = "a vessel" if o.id in self.ids else "another obstacle"
                raise ValueError(f"obstacle.{k}.id {o.id!r} is {whose}'s id")
            seen.add(o.id)
        if not self.obstacle:
            return
        length, width = contact_hull(self.model.params())
        starts = np.array([v.pose for v in self.vessel])
        port = self.docking.port if self.docking is not None else None
        for k, o in enumerate(self.obstacle):
            shape = o.obstacle().at(0.0)
            touching = shape.touches(starts, length, width)
            if touching.any():
                raise ValueError(f"obstacle.{k}: vessel {self.ids[int(np.argmax(touching))]!r} starts inside or "
                                 f"touching {o.id!r}")
            if port is not None and shape.touches([port], length, width)[0]:
                raise ValueError(f"obstacle.{k}: a vessel moored at docking.port would touch {o.id!r}")

    def _name_the_components(self) -> None:
        """Every disturbance's and sensor's name: its own, else its kind's (a module:Class kind's, made
        a key chunk), with ``-2``, ``-3`` … for the later ones of that kind; names are unique."""
        for field, what in (("disturbance", "components"), ("sensor", "sensors")):
            seen: dict[str, int] = {}
            named = []
            for d in getattr(self, field):
                if d.name is None:
                    base = re.sub(r"[^A-Za-z0-9_\-]", "_", d.kind)[:MAX_ID_LENGTH - 4]
                    seen[base] = seen.get(base, 0) + 1
                    d = d.model_copy(update={"name": base if seen[base] == 1 else f"{base}-{seen[base]}"})
                named.append(d)
            names = [d.name for d in named]
            twice = next((n for n in names if names.count(n) > 1), None)
            if twice is not None:
                raise ValueError(f"{field}.name {twice!r} is given to two {what} (name each one apart)")
            object.__setattr__(self, field, tuple(named))

    def _check_integrable(self) -> None:
        """RK4 must be stable for the stiffest mode (damping / mass) of every model at its step (a
        prediction model at the control period; a brain that predicts in sub-steps only gains)."""
        true = self.model.params()
        models = [("model", true, self.sim.dt_physics)] + [
            (f"vessel {v.id!r} prediction_model", v.prediction_model.params(true), self.sim.dt_control)
            for v in self.vessel]
        for where, p, h in models:
            rate = max(p.Xu / p.m11, p.Yv / p.m22, p.Nr / p.m33)  # 1/s
            if rate * h > RK4_STABLE:
                raise ValueError(f"{where}: damping/mass = {rate:.3g} 1/s is too stiff for a step of {h:g} s "
                                 "(reduce the step or check the masses)")

    @property
    def ids(self) -> list[str]:
        return [v.id for v in self.vessel]

    @property
    def kind(self) -> str:
        """The task's name: ``[task]``'s ``kind``, or the one ``[docking]`` implies (:data:`ScenarioKind`)."""
        if self.task is not None:
            return self.task["kind"]
        if self.docking is None:
            return "formation"
        return "fixed_dock" if self.docking.port is not None else "mission"

    @property
    def task_params(self) -> dict[str, Any]:
        """The task's parameters as written (``[task]`` but its ``kind``)."""
        return {k: v for k, v in (self.task or {}).items() if k != "kind"}

    def vessel_config(self, vessel: str) -> VesselConfig:
        return next(v for v in self.vessel if v.id == vessel)

    def brain_of(self, vessel: str) -> tuple[str, dict[str, Any]]:
        """(brain name, its parameters as written) of a vessel: its own ``brain`` or the fleet's;
        the fleet's ``[brain_params]`` apply to the vessels of the fleet's brain, each vessel's
        ``[vessel.brain_params]`` over them (key by key)."""
        v = self.vessel_config(vessel)
        name = v.brain or self.brain
        base = dict(self.brain_params) if name == self.brain else {}
        return name, {**base, **(v.brain_params or {})}

    def plugin_names(self) -> list[str]:
        """Every plug-in the scenario names: its vessels' brains, its task, its disturbances' and
        sensors' kinds (what a host that runs it must find)."""
        names = [self.brain_of(v)[0] for v in self.ids] + [d.kind for d in (*self.disturbance, *self.sensor)]
        return names + ([self.task["kind"]] if self.task is not None else [])

    def host_of(self, vessel: str) -> str | None:
        """The vessel that ``vessel`` docks onto in a mission (None if it does not dock).

        The first of ``docking.order`` docks onto its line neighbour that is not in the order
        (the anchor); every later one docks onto the one before it in the order.
        """
        d = self.docking
        if d is None or d.order is None or vessel not in d.order:
            return None
        i = d.order.index(vessel)
        if i > 0:
            return d.order[i - 1]
        line = self.ids
        j = line.index(vessel)
        free = [line[k] for k in (j + 1, j - 1) if 0 <= k < len(line) and line[k] not in d.order]
        return free[0] if free else None

    def host_is_ahead(self, vessel: str) -> bool:
        """True when the host lies further along the line (higher α) than ``vessel``."""
        host = self.host_of(vessel)
        return host is not None and self.ids.index(host) > self.ids.index(vessel)

    def formation_order(self) -> list[str]:
        """Vessels in line order α = 0 … 1: the order of the ``[[vessel]]`` tables."""
        return self.ids

    def slot(self, vessel: str) -> tuple[float, float]:
        """w^d(α_i) in W (m) of a vessel: the straight line from formation.start to formation.end (a
        line of one vessel is its start)."""
        ids = self.formation_order()
        alpha = ids.index(vessel) / (len(ids) - 1) if len(ids) > 1 else 0.0
        (x0, y0), (x1, y1) = self.formation.start, self.formation.end
        return x0 + alpha * (x1 - x0), y0 + alpha * (y1 - y0)


def _format_error(exc: ValidationError) -> str:
    loc, msg, unknown = error_of(exc)
    if unknown:
        return f"unknown key {loc!r}"
    return f"{loc}: {msg}" if loc else msg


def parse_scenario(text: str, source: str = "<string>") -> Scenario:
    """Parse and validate TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"{source}: not valid TOML: {exc}") from None
    try:
        return Scenario.model_validate(data)
    except ValidationError as exc:
        raise ScenarioError(f"{source}: {_format_error(exc)}") from None


def builtin_names() -> list[str]:
    files = resources.files("fleet").joinpath("scenarios")
    return sorted(p.name.removesuffix(".toml") for p in files.iterdir() if p.name.endswith(".toml"))


def builtin_text(name: str) -> str:
    return resources.files("fleet").joinpath("scenarios", f"{name}.toml").read_text()


def scenario_source(name_or_path: str) -> tuple[str, str]:
    """(TOML text, source label) of a built-in scenario by name, or of a TOML file by path."""
    if name_or_path in builtin_names():
        return builtin_text(name_or_path), name_or_path
    path = Path(name_or_path)
    if not path.is_file():
        raise ScenarioError(
            f"no scenario {name_or_path!r}: not a file and not one of {', '.join(builtin_names())}"
        )
    try:
        return path.read_bytes().decode("utf-8"), str(path)
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not a UTF-8 text file (byte {exc.start}); a scenario is TOML") from None
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror or exc}") from None


def load_scenario(name_or_path: str) -> Scenario:
    """A built-in scenario by name, or a TOML file by path, validated."""
    return parse_scenario(*scenario_source(name_or_path))

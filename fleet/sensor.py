"""The sensor interface: what a vessel perceives of the truth around it (docs/design.md, "Sensors").

A sensor is one entry of a scenario's ``[[sensor]]`` list: named by its ``kind`` (a registered name
or ``module:Class``), with its typed parameters and its own random stream, as a disturbance is
(:mod:`fleet.disturbance`). The world builds each once per run with a :class:`SensorContext` and,
every control period, asks it for every vessel's reading at once (:meth:`Sensor.sense`, from the
true states and the obstacles where they are then).

A sensor's reading is its own part of the observation, ``obs.sensors[<name>]``, defined once by its
``Reading``: a ``msgspec.Struct`` whose fields are what a vessel receives (numbers in its body frame,
lists of them). The world sends what :meth:`Sensor.sense` returns, each vessel's reading as a map of
those fields; the agent decodes it into ``Reading`` (a reading that is not one is a bad observation);
the JSON Schema of the observation (``fleet schema --scenario``) and the environments' encoding
come from it. Only the built-in ``neighbours`` (the relative poses of the other vessels, the paper's)
keeps its place of old, ``obs.neighbours``::

    import msgspec
    import numpy as np
    from fleet.sensor import Sensor, SensorParams

    class CompassParams(SensorParams):
        noise_deg: float = 1.0

    class Heading(msgspec.Struct, frozen=True):
        psi: float  # rad

    class Compass(Sensor):
        '''A compass: the true heading with a little noise.'''

        Params = CompassParams
        Reading = Heading

        def sense(self, t, states, obstacles):
            noise = np.radians(self.ctx.params.noise_deg) * self.ctx.rng.standard_normal(len(states))
            return [{"psi": float(p)} for p in states[:, 2] + noise]

A sensor is pure but for its stream: no I/O, no clock, no global state.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar, Mapping, Sequence

import msgspec
import numpy as np

from fleet.model import VesselParams
from fleet.params import Params

if TYPE_CHECKING:
    from fleet.obstacles import Shape


class SensorError(RuntimeError):
    """A sensor that cannot be found or built, or whose parameters are wrong; one line naming it."""


class SensorParams(Params):
    """Base of a sensor's parameters: strict (a quoted number is an error), immutable, finite."""


class NoReading(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The reading of a sensor that says nothing (the base's)."""


# -- the built-in sensors' readings (world/sensors.py): part of the contract, what brains read ----------
class ObstacleSeen(msgspec.Struct, frozen=True, forbid_unknown_fields=True, gc=False):
    """One obstacle as a vessel's ``obstacles`` sensor sees it, in its body frame B."""

    id: str
    dx: float  # m: its nearest point (a circle: its centre), forward in B
    dy: float  # m: to port
    distance: float  # m: from the vessel's centre to its boundary (negative inside)
    radius: float  # m: a circle's; 0 for an edge
    edge: float  # rad in B: the direction of its edge at the nearest point (0 for a circle)


class ObstaclesReading(msgspec.Struct, frozen=True, forbid_unknown_fields=True, gc=False):
    """What the ``obstacles`` sensor gives a vessel: the obstacles within range, nearest first."""

    seen: list[ObstacleSeen]


class RangeScanReading(msgspec.Struct, frozen=True, forbid_unknown_fields=True, gc=False):
    """What the ``range_scan`` sensor gives a vessel: one range per beam, in order."""

    angle_min: float  # rad in B: the first beam's bearing (0 ahead, positive to port)
    angle_step: float  # rad between beams
    range_max: float  # m: a beam with no return reads this
    ranges: list[float]  # m



@dataclass(frozen=True)
class SensorSpec:
    """What a vessel knows of one of its sensors: its kind, its reading's struct, its parameters."""

    kind: str
    reading: type[msgspec.Struct]
    params: Mapping[str, Any]  # validated, as plain values: beams, fov, range_max, …


@dataclass(frozen=True)
class SensorContext:
    """What a sensor knows: its name, parameters and stream, the true hull, the fleet, the period."""

    name: str  # the table's ``name``, else its kind: its stream and its part of the observation
    params: SensorParams
    rng: np.random.Generator  # its own stream (fleet.disturbance.stream(seed, "sensor/<name>"))
    model: VesselParams  # the true hull every vessel has
    ids: tuple[str, ...]  # the vessels, in the scenario's order: the rows of every array
    dt: float  # s, the control period


class Sensor:
    """One sensor of the fleet; override :meth:`sense` (and :meth:`max_bytes` for a large reading).

    The first line of the class's docstring is its summary in ``fleet sensors``.
    """

    Params: ClassVar[type[SensorParams]] = SensorParams
    Reading: ClassVar[type[msgspec.Struct]] = NoReading  # one vessel's reading: its part of the observation

    def __init__(self, ctx: SensorContext) -> None:
        self.ctx = ctx

    def sense(self, t: float, states: np.ndarray, obstacles: Sequence["Shape"]) -> Sequence[Mapping[str, Any]]:
        """Every vessel's reading (rows in ``ctx.ids``' order), each a map of ``Reading``'s fields, from
        the true states (N, 6: [x, y, ψ] in W, [u, v, r] in B) and the obstacles where they are at ``t``."""
        return [{} for _ in range(len(states))]

    def max_bytes(self) -> int:
        """An upper bound of one vessel's reading, encoded (the scenario is refused if the observation
        could outgrow the wire's cap, :data:`fleet.protocol.MAX_READINGS_BYTES`)."""
        return 256

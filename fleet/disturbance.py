"""The disturbance interface: what the sea, the wind and the sensors do to the vessels (docs/design.md,
"The sea").

A disturbance is one component of a scenario's ``[[disturbance]]`` list: named by its ``kind`` (a
registered name or ``module:Class``), with its typed parameters and its own random stream. The
world builds each once per run with a :class:`DisturbanceContext` and asks it, once per control
period and for every vessel at once (rows in the scenario's order), for up to three things:

- :meth:`Disturbance.force` — τ_d = [X, Y, N] in each vessel's body frame, held over the period,
  from the time and the true states: waves, wind, current, a steady push;
- :meth:`Disturbance.displace` — a jump of the true pose [dx, dy, dψ] in W, applied once when its
  window opens (a collision with debris, a wave slam);
- :meth:`Disturbance.sense` — what it adds to each vessel's sensed navigation [x, y, ψ] (a
  bias, a noise).

Its share of every vessel's force is logged each period (the ``sea`` channel), with what
:meth:`Disturbance.logged` reports (the waves' elevation at each vessel).

Each returns an array or None (nothing of that sort). The world applies a component only to the
vessels and within the window its table gives (``vessels``, ``start``, ``stop``, ``attempt``: see
:class:`fleet.scenario.Disturbance`): rows outside it are not used. A disturbance draws only from
``ctx.rng``, its own stream, seeded from the scenario's seed and the component's name, so that
adding, removing or reordering another component never changes its draws::

    import numpy as np
    from fleet.disturbance import Disturbance, DisturbanceParams

    class PushParams(DisturbanceParams):
        newtons: float = 1.0

    class Push(Disturbance):
        '''A steady push ahead, with a little noise.'''

        Params = PushParams

        def force(self, t, states):
            n = len(states)
            return np.column_stack([self.ctx.params.newtons + 0.1 * self.ctx.rng.standard_normal(n),
                                    np.zeros(n), np.zeros(n)])

A disturbance is pure but for its stream: no I/O once built (a field it reads when it is built, from
a file beside the scenario: ``ctx.folder``), no clock, no global state, so that the same seed gives
the same sea, in process and over processes. :meth:`Disturbance.check` may reject, before anything
starts, parameters that do not fit the scenario (a field that does not cover the fleet's starts).
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, ClassVar, Mapping, Sequence

import numpy as np

from fleet.model import VesselParams
from fleet.params import Params

if TYPE_CHECKING:
    from fleet.scenario import Scenario


class DisturbanceError(RuntimeError):
    """A disturbance that cannot be found or built, or whose parameters are wrong; one line naming it."""


class DisturbanceParams(Params):
    """Base of a disturbance's parameters: strict (a quoted number is an error), immutable, finite."""


@dataclass(frozen=True)
class DisturbanceContext:
    """What a disturbance knows: its name, parameters and stream, the true hull, the fleet, the period."""

    name: str  # the component's name (its table's ``name``, else its kind): its stream and its log share
    params: DisturbanceParams
    rng: np.random.Generator  # its own stream (:func:`stream`)
    model: VesselParams  # the true hull every vessel has
    ids: tuple[str, ...]  # the vessels, in the scenario's order: the rows of every array
    dt: float  # s, the control period: a force is held over it
    folder: Path | None = None  # the scenario file's folder (None: built-in or unsaved), where a relative path starts


class Disturbance:
    """One component of the sea; override any of :meth:`force`, :meth:`displace`, :meth:`sense`.

    The first line of the class's docstring is its summary in ``fleet disturbances``.
    """

    Params: ClassVar[type[DisturbanceParams]] = DisturbanceParams  # no parameters

    def __init__(self, ctx: DisturbanceContext) -> None:
        self.ctx = ctx

    def check(self, scenario: Scenario, vessels: Sequence[str]) -> None:
        """Raise ValueError (one line, naming the parameter) if its parameters do not fit ``scenario``
        with it acting on ``vessels`` (its table's): called as it is built, so before anything starts."""

    def force(self, t: float, states: np.ndarray) -> np.ndarray | None:
        """τ_d (N, 3): [X, Y, N] (N, N, N·m) in each body frame over [t, t + T], from the true states
        (N, 6: [x, y, ψ] in W, [u, v, r] in B); None: it exerts none."""
        return None

    def displace(self, t: float, states: np.ndarray) -> np.ndarray | None:
        """(N, 3): [dx, dy, dψ] in W added to the true poses, once, when its window opens; None: none."""
        return None

    def sense(self, t: float, nav: np.ndarray) -> np.ndarray | None:
        """(N, 3): what it adds to the sensed [x, y, ψ] (N, 6 as sensed so far); None: nothing."""
        return None

    def logged(self) -> Mapping[str, Sequence[float]]:
        """What it reports of the period it last acted in, vessel by vessel, for the log (a quantity's
        name, snake_case, to N numbers: the waves' ``elevation`` at each vessel, say); nothing by default."""
        return {}


def stream(seed: int, name: str) -> np.random.Generator:
    """The random stream of the component ``name`` in a run of ``seed``: a child of the seed's
    ``SeedSequence`` keyed by the name, so that another component's presence never changes it."""
    key = int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(key,)))

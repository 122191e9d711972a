"""Finding disturbances by name (docs/design.md, "The sea"): the registry, ``module:Class``, parameters.

A scenario's ``[[disturbance]]`` tables name their kinds: a registered name — an entry point of the
group ``usv_fleet.disturbances``, which is how the built-ins (:mod:`world.disturbances`) and any
installed package offer theirs — or ``module:Class``, the module possibly beside the scenario file.
Every failure (unknown kind, import error, not a disturbance, bad parameters, one that cannot be
built or does not fit the scenario: :meth:`fleet.disturbance.Disturbance.check`) is a
:class:`fleet.disturbance.DisturbanceError` with one line naming the component and, for a parameter,
the field.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fleet.disturbance import Disturbance, DisturbanceContext, DisturbanceError, DisturbanceParams, stream
from fleet.plugins import Found, Kind
from fleet.scenario import DisturbanceTable as Table, Scenario

__all__ = ["SEA", "Component", "Sea", "sea_of"]

HOOKS = ("force", "displace", "sense")
SEA = Kind("disturbance", "usv_fleet.disturbances", Disturbance, DisturbanceError, " or ".join(HOOKS),
           DisturbanceParams)


@dataclass(frozen=True)
class Component:
    """One ``[[disturbance]]`` of a scenario, found and with its parameters validated."""

    table: Table  # its kind, name, vessels and window
    found: Found
    params: DisturbanceParams
    beside: Path | None = None  # the scenario file's folder: its context's ``folder``

    def build(self, scenario: Scenario) -> Disturbance:
        """The component of a run, with its own stream, checked against the scenario (one that cannot
        be built or does not fit it: DisturbanceError)."""
        name = self.table.name
        ctx = DisturbanceContext(name, self.params, stream(scenario.seed, f"disturbance/{name}"),
                                 scenario.model.params(), tuple(scenario.ids), scenario.sim.dt_control, self.beside)
        built = SEA.construct(self.found, ctx, name)
        try:
            built.check(scenario, [v for v in scenario.ids if self.table.applies_to(v)])
        except ValueError as exc:
            raise DisturbanceError(f"disturbance {name!r}: {exc}") from None
        return built

    def record(self) -> dict[str, Any]:
        """What the log keeps of it: its kind's name, source, package and version, its parameters."""
        return {**self.found.record(self.params), "component": self.table.name}


@dataclass(frozen=True)
class Sea:
    """Every disturbance of a scenario, in its order: ready to build, once per run."""

    components: tuple[Component, ...] = ()

    def build(self, scenario: Scenario) -> list[tuple[Table, Disturbance]]:
        return [(c.table, c.build(scenario)) for c in self.components]

    def record(self) -> list[dict[str, Any]]:
        return [c.record() for c in self.components]


def sea_of(scenario: Scenario, beside: Path | None = None) -> Sea:
    """The scenario's disturbances, found, their parameters checked and built once (``beside``: the
    scenario's folder, for a ``module:Class`` kind and a file a parameter names)."""
    components = []
    for k, d in enumerate(scenario.disturbance):
        found = SEA.find(d.kind, beside)
        if not any(getattr(found.cls, h) is not getattr(Disturbance, h) for h in HOOKS):
            raise DisturbanceError(f"disturbance {d.kind!r}: {found.cls.__name__} defines none of "
                                   f"{', '.join(HOOKS)}")
        components.append(Component(d, found, SEA.params(found, d.params, f"disturbance[{k}]"), beside))
    sea = Sea(tuple(components))
    sea.build(scenario)  # one that cannot be built fails here, before anything starts
    return sea

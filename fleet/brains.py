"""Finding brains by name (docs/design.md, "Brains"): the registry, ``module:Class``, parameters.

A brain is named by a registered name — an entry point of the group ``usv_fleet.brains``, which
is how the built-ins (``paper``, ``pid``, ``consensus``, ``policy``) and any installed package
offer theirs — or by ``module:Class``, where the module may also sit beside the scenario file. Every failure
(unknown name, import error, not a brain, bad parameters) is a :class:`fleet.brain.BrainError`
with one line naming the brain and, for a parameter, the field.
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any, Mapping

from fleet.brain import Brain, BrainContext, BrainError, BrainParams
from fleet.plugins import Found, Kind, describe
from fleet.scenario import Scenario
from fleet.sensor import SensorSpec
from fleet.task import Briefing
from fleet.tasks import ScenarioTask, task_of

__all__ = ["BRAINS", "EXTERNAL", "Found", "VesselBrain", "brain_context", "describe", "find", "fleet_brains", "params_of", "registered"]

ENTRY_POINT_GROUP = "usv_fleet.brains"
EXTERNAL = "external"  # the brain of a vessel left to a process the user starts (``--external``)
BRAINS = Kind("brain", ENTRY_POINT_GROUP, Brain, BrainError, "step", BrainParams)


@dataclass(frozen=True)
class VesselBrain:
    """A vessel's brain, found and with its parameters validated, and the vessel's briefing: ready to build."""

    found: Found
    params: BrainParams
    briefing: Briefing = Briefing()
    sensors: Mapping[str, SensorSpec] | None = None  # its vessel's sensors (None: the scenario's, found here)

    @property
    def name(self) -> str:
        return self.found.name

    def context(self, scenario: Scenario, vessel: str) -> BrainContext:
        return brain_context(scenario, vessel, self.params, self.briefing, self.sensors)

    def build(self, scenario: Scenario, vessel: str) -> Brain:
        """The brain of ``vessel``, constructed (what its constructor raises goes to the caller)."""
        return BRAINS.construct(self.found, self.context(scenario, vessel), self.name, wrap=())

    def record(self) -> dict[str, Any]:
        """What the log keeps of it: name, source, package and version, parameters."""
        return self.found.record(self.params)


def brain_context(scenario: Scenario, vessel: str, params: BrainParams, briefing: Briefing = Briefing(),
                  sensors: Mapping[str, SensorSpec] | None = None) -> BrainContext:
    """What ``vessel``'s brain may know of ``scenario`` (docs/design.md, "Brains"): its own prediction
    model, the control period and time limit, the fleet's order, the near-miss distance, its briefing,
    its sensors (by default the scenario's, found here)."""
    from fleet.sensors import specs_of

    sc, own = scenario, scenario.vessel_config(vessel).prediction_model
    return BrainContext(vessel=vessel, params=params, model=own.params(sc.model.params()), dt=sc.sim.dt_control,
                        fleet=tuple(sc.formation_order()), briefing=briefing, output_offset=own.output_offset,
                        t_max=sc.sim.t_max, safe_distance=sc.formation.safe_distance,
                        sensors=sensors if sensors is not None else specs_of(sc))


def registered() -> dict[str, metadata.EntryPoint]:
    """Every brain an installed package registers, by name."""
    return BRAINS.registered()


def find(name: str, beside: Path | None = None) -> Found:
    """The brain named ``name``: a registered name or ``module:Class`` (``beside``: the scenario's folder)."""
    return BRAINS.find(name, beside)


def params_of(found: Found, given: dict[str, Any]) -> BrainParams:
    """The brain's parameters validated by its own model; BrainError names the field."""
    return BRAINS.params(found, given, "brain_params")


def fleet_brains(scenario: Scenario, beside: Path | None = None, external: frozenset[str] = frozenset(),
                 task: ScenarioTask | None = None) -> dict[str, VesselBrain]:
    """Every vessel's brain (but the ``external`` ones'), found once per name and validated, with the
    vessel's briefing from the scenario's task (``task``, if the caller has found it; TaskError if
    the task cannot be found or built)."""
    from fleet.sensors import specs_of

    briefed = (task or task_of(scenario, beside)).build(scenario)
    specs = specs_of(scenario, beside)
    found: dict[str, Found] = {}
    out = {}
    for v in scenario.ids:
        if v in external:
            continue
        name, given = scenario.brain_of(v)
        if name not in found:
            found[name] = find(name, beside)
        try:
            out[v] = VesselBrain(found[name], params_of(found[name], given), briefed.briefing(v), specs)
        except BrainError as exc:
            raise BrainError(f"vessel {v}: {exc}") from None
    return out

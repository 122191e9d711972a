"""A scenario as a run will run it: the file or built-in, ``--set`` and ``--solver`` applied, every
vessel's brain found and its parameters checked — once, before anything starts.

What every process of the run then gets is the resulting TOML text (``Loaded.text``): the world
records it, the agents are handed it (:class:`vessel_agent.process.AgentSpec`), so nothing is
re-read from disk and every process runs the same scenario.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from fleet.brain import BrainError
from fleet.brains import EXTERNAL, VesselBrain, fleet_brains
from fleet.disturbance import DisturbanceError
from fleet.disturbances import Sea, sea_of
from fleet.sensor import SensorError
from fleet.sensors import Suite, sensors_of
from fleet.run.sweep import SweepError, overridden, parse_set
from fleet.scenario import Scenario, ScenarioError, builtin_names, parse_scenario, scenario_source
from fleet.task import TaskError
from fleet.tasks import ScenarioTask, task_of


class LoadError(ValueError):
    """A scenario, override or brain that cannot run; the message is one line naming the cause."""


@dataclass(frozen=True)
class Loaded:
    """A scenario as it will run, with every vessel's brain found and its parameters checked."""

    scenario: Scenario
    text: str  # the TOML as run: the file's text, or the overridden text after --set/--solver
    source: str  # the built-in name or the path, as given
    beside: Path | None  # the file's folder, where a brain named module:Class may sit; None: built-in
    brains: dict[str, VesselBrain]  # vessel → its brain (not the external ones)
    task: ScenarioTask  # the referee: the scenario's task, found and checked against the fleet
    sets: tuple[str, ...] = ()  # the overrides applied, as given (``--set KEY=VALUE``)
    sea: Sea = Sea()  # its disturbances, found and their parameters checked
    sensors: Suite = Suite()  # its sensors, likewise

    @property
    def external(self) -> tuple[str, ...]:
        """The vessels left to processes the user starts."""
        return tuple(v for v in self.scenario.ids if v not in self.brains)

    def brain_records(self) -> dict[str, dict]:
        """What the log records of each vessel's brain (an external one: only that it is external)."""
        return {v: self.brains[v].record() if v in self.brains else {"name": EXTERNAL} for v in self.scenario.ids}


def load(ref: str, solver: str | None = None, sets: tuple[str, ...] = (),
         external: frozenset[str] = frozenset()) -> Loaded:
    """A built-in name or a TOML file, with the overrides applied and the brains found."""
    from vessel_agent.paper_params import SOLVERS

    if solver is not None and solver not in SOLVERS:
        raise LoadError(f"--solver {solver!r}: expected one of {', '.join(repr(s) for s in SOLVERS)}")
    given = tuple(sets) + ((f'brain_params.controller.solver="{solver}"',) if solver is not None else ())
    beside = None if ref in builtin_names() else Path(ref).resolve().parent
    try:
        text, source = scenario_source(ref)
        if given:
            text = overridden(text, [parse_set(s) for s in given], beside)
        sc = parse_scenario(text, source)
    except (ScenarioError, SweepError) as exc:
        raise LoadError(str(exc)) from None
    unknown = sorted(external - set(sc.ids))
    if unknown:
        raise LoadError(f"--external {unknown[0]}: no such vessel in {sc.name} (vessels: {', '.join(sc.ids)})")
    try:
        task = task_of(sc, beside)
        brains = fleet_brains(sc, beside, external, task)
        sea = sea_of(sc, beside)
        sensors = sensors_of(sc, beside)
    except (BrainError, TaskError, DisturbanceError, SensorError) as exc:
        raise LoadError(str(exc)) from None
    return Loaded(sc, text, source, beside, brains, task, given, sea, sensors)

"""Finding tasks by name (docs/design.md, "The referee"): the registry, ``module:Class``, parameters.

A scenario names its task in ``[task]``: ``kind`` is a registered name — an entry point of the group
``usv_fleet.tasks``, which is how the built-ins (``formation``, ``fixed_dock``, ``mission``,
``station_keeping``, ``waypoints``) and any installed package offer theirs — or ``module:Class``,
the module possibly beside the scenario file; the table's other keys are its parameters. Every
failure (unknown name, import error, not a task, bad parameters, a task that does not fit the
fleet) is a :class:`fleet.task.TaskError` with one line naming the task and, for a parameter, the field.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fleet.plugins import Found, Kind, describe
from fleet.scenario import Scenario
from fleet.task import Task, TaskContext, TaskError, TaskParams

__all__ = ["TASKS", "Found", "ScenarioTask", "describe", "task_of"]

TASKS = Kind("task", "usv_fleet.tasks", Task, TaskError, "judge", TaskParams)


@dataclass(frozen=True)
class ScenarioTask:
    """A scenario's task, found and with its parameters validated: ready to build."""

    found: Found
    params: TaskParams

    @property
    def name(self) -> str:
        return self.found.name

    def build(self, scenario: Scenario) -> Task:
        """The task of a run (a task that does not fit the fleet: TaskError, one line)."""
        return TASKS.construct(self.found, TaskContext(scenario, self.params), self.name)

    def record(self) -> dict[str, Any]:
        """What the log keeps of it: name, source, package and version, parameters."""
        return self.found.record(self.params)


def task_of(scenario: Scenario, beside: Path | None = None) -> ScenarioTask:
    """The scenario's task (``[task]``, or the kind its ``[docking]`` implies), found, its parameters
    checked and built once against the fleet (``beside``: the scenario's folder)."""
    found = TASKS.find(scenario.kind, beside)
    chosen = ScenarioTask(found, TASKS.params(found, scenario.task_params, "task"))
    chosen.build(scenario)  # a task that does not fit the fleet fails here, before anything starts
    return chosen

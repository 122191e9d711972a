"""The task interface: the referee of a run (docs/design.md, "The referee").

A task says what a run is for and judges it from the world's truth alone — never from what a
vessel announces. It is constructed once per run with a :class:`TaskContext` (the scenario as run
and its validated parameters) and called once per control period, after the world's step, with a
:class:`Moment`: the true state of every vessel, its latch, the world's count of its docking
attempts (armings of its latch), who is lost and who gave up, and the world's events of the period.
It returns a :class:`Verdict` — is the run over, did it succeed (if it ended now), and the events it
reports — and at the end gives its :meth:`Task.figures`, which ``fleet run``'s summary, ``--json``,
``fleet bag info`` and the sweep rows print::

    from fleet.task import Task, TaskParams, Verdict

    class Survive(Task):
        '''Stay clear of every other vessel until sim.t_max.'''

        def __init__(self, ctx):
            super().__init__(ctx)
            self.collisions = 0

        def judge(self, now):
            self.collisions += sum(e.kind == "collision" for e in now.events)
            return Verdict(over=self.collisions > 0, ok=self.collisions == 0)

        def figures(self):
            return {"collisions": self.collisions}

A task is pure: no I/O, no clock, no global state. What it tells each vessel of itself — its slot,
its goal, its waypoints — is :meth:`Task.briefing`, the only way a brain learns its goal. The run
also ends at ``sim.t_max``, whatever the task says; the verdict then is the task's last ``ok``.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import ClassVar, Literal, Mapping, Protocol, Sequence

from fleet.geometry import Pose
from fleet.params import Params
from fleet.protocol import DetailValue, Event
from fleet.scenario import DockingConfig, Scenario

# The events a task may report (the world publishes them as its own).
TaskEventKind = Literal["formation_reached", "goal_reached", "waypoint_reached", "waypoint_missed"]
Figure = DetailValue  # what a figure may be: a number, a flag, a name, a list of numbers or names, or None


class TaskError(RuntimeError):
    """A task that cannot be found, built or that does not fit the fleet; one line naming it."""


class TaskParams(Params):
    """Base of a task's parameters: strict (a quoted number is an error), immutable, finite."""


@dataclass(frozen=True)
class TaskContext:
    """What the referee knows: the scenario as run (it may know everything) and its parameters."""

    scenario: Scenario
    params: TaskParams


class TrueVessel(Protocol):
    """One vessel's truth as the world holds it (read it; never change it)."""

    state: list[float]  # true [x, y, ψ] in W (m, rad), [u, v, r] in B (m/s, rad/s)
    latched_to: str | None  # its host's id, the fixed dock ("dock"), or None
    latch: bool  # its latch is armed (an actuator of its command)
    attempts: int  # how many times its latch has been armed: the world's count of its attempts
    attempt_start: float | None  # s, when its latch was last armed
    lost: bool  # its agent is gone
    gave_up: bool  # it announced that it gives up (``abandoned``): its own decision, and a failure


@dataclass(frozen=True)
class Moment:
    """The truth after one control period: at ``t`` = ``tick``·T, with the period's world events."""

    tick: int
    t: float  # s
    vessels: Mapping[str, TrueVessel]  # in the scenario's order
    events: Sequence[Event]  # the world's events of the period: latched, collision, near_miss, …


@dataclass(frozen=True)
class TaskEvent:
    """An event the task reports (``vessel`` None: about the run)."""

    kind: TaskEventKind
    vessel: str | None = None
    detail: Mapping[str, Figure] = field(default_factory=dict)


@dataclass(frozen=True)
class Verdict:
    """The task's judgement after a period: ``over`` ends the run; ``ok``: it succeeded, if it ends now."""

    over: bool
    ok: bool
    events: Sequence[TaskEvent] = ()


@dataclass(frozen=True)
class Briefing:
    """A vessel's part of the task: what its brain is told of its goal (nothing is the default)."""

    slot: tuple[float, float] | None = None  # m in W: its place on a line formation
    line: tuple[tuple[float, float], tuple[float, float]] | None = None  # the line's ends w^d(0), w^d(1) (W)
    slots: Mapping[str, tuple[float, float]] = field(default_factory=dict)  # every vessel's slot on the line
    host: str | None = None  # the vessel it docks onto
    port: Pose | None = None  # a fixed dock it docks onto (W)
    docking: DockingConfig | None = None  # how docking goes: the ports, the docking line's origin, the capture
    attempts: int | None = None  # a rehearsal: the task gives this many docking attempts, each to be sailed
    goal: Pose | None = None  # a pose to reach and hold (W)
    radius: float | None = None  # m: how close counts as there (a slot, a goal, a waypoint)
    waypoints: tuple[Pose, ...] = ()  # to pass in order (W; ψ along the leg)


class Task(abc.ABC):
    """Judges a run from the truth; subclass it and write :meth:`judge` (and ``Params``, if it has any).

    The first line of the class's docstring is its summary in ``fleet tasks``. A constructor that
    finds the task does not fit the scenario (a mission of one vessel, a waypoint out of range)
    raises ``ValueError`` with one line: the run does not start.
    """

    Params: ClassVar[type[TaskParams]] = TaskParams  # no parameters

    def __init__(self, ctx: TaskContext) -> None:
        self.ctx = ctx

    @abc.abstractmethod
    def judge(self, now: Moment) -> Verdict:
        """The verdict after one control period, from the truth at ``now``."""

    def figures(self) -> dict[str, Figure]:
        """The task's figures so far: what the summary prints (names are snake_case, units in the name)."""
        return {}

    def briefing(self, vessel: str) -> Briefing:
        """What ``vessel``'s brain is told of the task (its slot, host, goal or waypoints)."""
        return Briefing()


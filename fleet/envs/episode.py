"""One episode: a scenario's run in this process, stepped from outside (docs/design.md, "Environments").

The world's own lockstep (:meth:`world.node.WorldNode.ticks` over a :class:`fleet.bus.MemoryBus`),
with the brains of the vessels not controlled inside it as in-process agents
(:class:`vessel_agent.node.AgentNode`, the shell of every agent), so that its truth is the truth of
``fleet run`` bit for bit. At each tick a controlled vessel observes the bytes the world publishes
for it, and its decision goes through the shell's check (:func:`fleet.brain.checked_messages`) onto the bus
as its status, events and command, as an agent's would.
"""

from __future__ import annotations

from typing import Mapping, Sequence

from fleet.brain import Decision, checked_messages
from fleet.brains import VesselBrain
from fleet.bus import MemoryBus
from fleet.protocol import Event, Keys, Obs, decode
from fleet.scenario import Scenario
from fleet.disturbances import Sea
from fleet.sensors import Suite
from fleet.task import Task
from vessel_agent.node import AgentNode, send
from world.node import RunResult, Sink, WorldNode


class _Alive:
    """Who is alive in the episode: the controlled vessels, and the agents whose brain has not failed."""

    def __init__(self, controlled: set[str], agents: list[AgentNode]) -> None:
        self.controlled, self.agents = controlled, agents

    def alive(self) -> set[str]:
        return self.controlled | {a.vessel for a in self.agents if a.failure is None}


class Episode:
    """The run of ``scenario`` (its TOML ``text`` recorded as run) as run ``run``, at tick 0 once built.

    ``brains`` holds the brain of every vessel not ``controlled``; ``sink`` records the run; ``task``
    judges it (by default the scenario's own, built-in or registered); ``sea`` and ``sensors`` are
    its disturbances and sensors (by default the scenario's, built-in or registered).
    """

    def __init__(self, scenario: Scenario, brains: Mapping[str, VesselBrain], controlled: Sequence[str],
                 run: str, sink: Sink | None = None, task: Task | None = None, sea: Sea | None = None,
                 sensors: Suite | None = None) -> None:
        bus = MemoryBus()
        self.sc, self.keys, self.controlled = scenario, Keys(run), tuple(controlled)
        self.agents: list[AgentNode] = []
        session = bus.session()
        self.node = WorldNode(session, scenario, run, _Alive(set(controlled), self.agents), sink, task=task, sea=sea,
                               sensors=sensors)
        self.agents += [AgentNode(bus.session(), run, v, brains[v].build(scenario, v), brains[v].name,
                                  synchronous=True, world=session.zid)
                        for v in scenario.ids if v not in self.controlled]
        self._bus = bus.session()  # the controlled vessels' own
        self.events: list[Event] = []  # the world's events of the last control period
        self._bus.subscribe(self.keys.events, lambda key, payload, source: self.events.append(decode(payload, Event)))
        self.result: RunResult | None = None  # once the run is over
        self._ticks = self.node.ticks()
        self.tick = next(self._ticks)

    @property
    def world(self):
        """The world (:class:`world.core.World`): the truth, for the rewards."""
        return self.node.world

    def observations(self) -> dict[str, Obs]:
        """Each controlled vessel's observation now: the bytes the world publishes, decoded as an agent
        decodes them (at the end of the run, those it would publish next)."""
        payloads = self.node.world.observation_payloads()
        return {v: decode(payloads[v], Obs) for v in self.controlled}

    def step(self, decisions: Mapping[str, Decision], observations: Mapping[str, Obs]) -> None:
        """Send every controlled vessel's decision on its observation of this tick, and run the period.

        A decision that cannot be sent is a ValueError naming the vessel, and nothing is sent."""
        thrust_max = self.sc.model.thrust_max
        sent = {}
        for v in self.controlled:
            try:
                sent[v] = checked_messages(decisions[v], observations[v], v, thrust_max, 0.0)
            except RuntimeError as exc:  # fleet.brain.BrainError: one line
                raise ValueError(f"vessel {v}: {exc}") from None
        k = self.keys
        for v, (cmd, status, events) in sent.items():
            send(self._bus, k.status(v), k.vessel_events(v), k.cmd(v), cmd, status, events)
        self.events = []
        self._advance(None)

    def end(self) -> None:
        """End the run at this tick, unstepped (its end is logged); nothing if it is over."""
        if self.result is None:
            self._advance(True)

    def _advance(self, end: bool | None) -> None:
        try:
            self.tick = self._ticks.send(end)
        except StopIteration as over:
            self.result = over.value

"""The whole fleet in one process over :class:`fleet.bus.MemoryBus`: the same shells, no network.

The deterministic baseline a multi-process run is compared against (bit for bit), and the runner of
tests and studies. Each node takes its own bus session, as each process opens its own Zenoh session.
A vessel whose brain failed is gone, as its process would be: the world sees it lost.
"""

from __future__ import annotations

from pathlib import Path
from typing import Callable

from fleet.bus import MemoryBus
from fleet.protocol import LOCAL_RUN, Message
from fleet.scenario import Scenario
from fleet.brains import fleet_brains
from fleet.disturbances import sea_of
from fleet.sensors import sensors_of
from fleet.tasks import task_of
from vessel_agent.node import AgentNode
from world.node import RunResult, Sink, WorldNode


class MemorySink:
    """Keeps every message as (key, payload, log_time_ns), in the order the world logged them."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, bytes, int]] = []

    def record(self, key: str, payload: bytes, log_time_ns: int, msg: Message | None = None) -> None:
        self.messages.append((key, payload, log_time_ns))


class Running:
    """The vessels whose agents are still running: those whose brain has not failed."""

    def __init__(self, agents: list[AgentNode]) -> None:
        self.agents = agents

    def alive(self) -> set[str]:
        return {a.vessel for a in self.agents if a.failure is None}


def run_inprocess(scenario: Scenario, run: str = LOCAL_RUN, sink: Sink | None = None,
                  progress: Callable[[float, float], None] | None = None,
                  beside: Path | None = None) -> RunResult:
    """Run ``scenario`` in this process (``beside``: the scenario file's folder, where a brain, task or
    disturbance named module:Class may sit)."""
    bus = MemoryBus()
    agents: list[AgentNode] = []
    task = task_of(scenario, beside)
    brains = fleet_brains(scenario, beside, task=task)
    session = bus.session()
    world = WorldNode(session, scenario, run, Running(agents), sink, task=task.build(scenario),
                      sea=sea_of(scenario, beside), sensors=sensors_of(scenario, beside))
    agents += [AgentNode(bus.session(), run, v, brains[v].build(scenario, v), brains[v].name, synchronous=True,
                         world=session.zid) for v in scenario.ids]
    result = world.run(progress)
    unfinished = [a.vessel for a in agents if not a.finished.is_set()]
    if unfinished:
        raise RuntimeError(f"agents {', '.join(unfinished)} did not see the end of the run")
    return result

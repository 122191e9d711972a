"""The whole fleet in one process over :class:`fleet.bus.MemoryBus`: the same shells, no network.

Used by tests and as the baseline the multi-process run is compared against.
"""

from __future__ import annotations

from fleet.bus import MemoryBus
from fleet.scenario import Scenario
from vessel_agent.node import AgentNode
from world.node import AllPresent, RunResult, Sink, WorldNode


class MemorySink:
    """Keeps every message as (key, payload, log_time_ns), in arrival order."""

    def __init__(self) -> None:
        self.messages: list[tuple[str, bytes, int]] = []

    def record(self, key: str, payload: bytes, log_time_ns: int) -> None:
        self.messages.append((key, payload, log_time_ns))


def run_inprocess(scenario: Scenario, run: str = "local", sink: Sink | None = None,
                  progress=None) -> RunResult:
    bus = MemoryBus()
    world = WorldNode(bus, scenario, run, AllPresent(set(scenario.ids)), sink)
    agents = [AgentNode(bus, scenario, run, v, synchronous=True) for v in scenario.ids]
    result = world.run(progress)
    assert all(a.finished.is_set() for a in agents)
    return result

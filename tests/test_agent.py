"""The paper's brain (vessel_agent.paper.PaperBrain) fed hand-made observations: no bus, no world."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.protocol import Obs
from fleet.scenario import parse_scenario
from fleet.brains import fleet_brains
from vessel_agent.paper import PaperBrain


def Agent(sc, vessel: str) -> PaperBrain:
    """The paper's brain of ``vessel``, told what ``fleet run`` tells it (its parameters, its briefing)."""
    return PaperBrain(fleet_brains(sc)[vessel].context(sc, vessel))

PORT_PSI = math.pi / 2  # the dock faces north: the port frame P is W turned by 90°


def dock_agent() -> PaperBrain:
    sc = parse_scenario(f"""
name = "north-dock"
[docking]
port = [0.0, 0.0, {PORT_PSI!r}]
approach = [-2.0, 1.0]
[[vessel]]
id = "A"
pose = [-1.0, -2.0, {PORT_PSI!r}]
""")
    return Agent(sc, "A")


def obs(tick: int, x: float, y: float, psi: float) -> Obs:
    return Obs(tick=tick, t=tick * 0.2, nav=[x, y, psi, 0.0, 0.0, 0.0], neighbours=[], inbox=[], latched_to=None)


def test_the_ilc_memory_holds_the_tracking_error_in_the_port_frame():
    agent = dock_agent()
    # the line's origin, from the port (0, 0, π/2) and approach (−2, 1) in P: (−1, −2) in W
    offset_W = np.array([0.03, 0.0])  # 3 cm east of the reference = 3 cm to starboard in P (−y_P)
    for tick in range(3):
        ref = agent._docking_line(agent._geometry({})).at(tick * 0.2)
        agent.step(obs(tick, ref[0] + offset_W[0], ref[1] + offset_W[1], ref[2]))
    memory = agent.docking.ilc
    np.testing.assert_allclose(memory._current[:3], [[0.0, -0.03, 0.0]] * 3, atol=1e-9)
    assert memory.attempts == 0


def test_an_attempt_that_ends_adds_its_errors_and_the_next_attempt_reads_them_back_in_w():
    agent = dock_agent()
    ilc = agent.docking.ilc
    ilc.record(5, np.array([0.0, -0.03, 0.001]))
    ilc.finish_attempt()
    window_P = ilc.window(5, 2)
    from vessel_agent.paper import _rotate

    back_W = _rotate(window_P[0], PORT_PSI)
    np.testing.assert_allclose(back_W, [0.03, 0.0, 0.001], atol=1e-12)
    assert ilc.attempts == 1


def test_the_status_of_a_follower_that_cannot_see_a_neighbour_has_no_formation_error():
    sc = parse_scenario("""
name = "line"
[sensing]
range = 1.0
[[vessel]]
id = "A"
pose = [0.0, 2.0, 0.0]
[[vessel]]
id = "B"
pose = [5.0, 2.0, 0.0]
[[vessel]]
id = "C"
pose = [10.0, 2.0, 0.0]
""")
    out = Agent(sc, "B").step(obs(0, 5.0, 2.0, 0.0))
    assert out.formation_error is None and out.phase == "forming"


@pytest.mark.parametrize("vessel, docks", [("A", True), ("B", True), ("C", True), ("D", False)])
def test_only_docking_vessels_have_a_docking_role(vessel, docks):
    from fleet.scenario import load_scenario

    agent = Agent(load_scenario("paper-mission"), vessel)
    assert (agent.docking is not None) is docks

"""Missions from scenario files alone: other fleet sizes and docking orders, and an abandoned docking."""

from __future__ import annotations

import pytest

from pathlib import Path


from fleet.scenario import load_scenario, parse_scenario
from fleet.run.loading import load
from fleet.run.studies import run_summary

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def _outcomes(summary) -> dict[str, str]:
    return {tl.vessel: tl.outcome for tl in summary.timeline}


@pytest.mark.slow
def test_six_vessels_dock_five_times_from_a_scenario_file():
    sc = load_scenario(str(EXAMPLES / "six-vessel-mission.toml"))
    s, _ = run_summary(sc)
    assert s.ok and s.events["mission_complete"] == 1
    assert s.events["latched"] == 5 and s.collisions == 0
    hosts = {"E": "F", "D": "E", "C": "D", "B": "C", "A": "B"}
    assert _outcomes(s) == {**{v: f"docked to {h} (attempt 2)" for v, h in hosts.items()},
                            "F": "anchor: held station"}
    # the order is kept: each vessel latches after its host did
    latch_t = {tl.vessel: tl.phases[-1].start for tl in s.timeline if tl.outcome.startswith("docked")}
    assert latch_t["E"] < latch_t["D"] < latch_t["C"] < latch_t["B"] < latch_t["A"]


@pytest.mark.slow
def test_reversed_order_docks_onto_the_hosts_bow():
    text = (EXAMPLES / "reversed-mission.toml").read_text()
    sc = parse_scenario(text.replace('order = ["B", "C", "D", "E", "F"]', 'order = ["B", "C"]'), "reversed")
    s, _ = run_summary(sc)
    assert s.ok and s.events["latched"] == 2 and s.collisions == 0
    assert _outcomes(s)["B"].startswith("docked to A") and _outcomes(s)["C"].startswith("docked to B")


@pytest.mark.slow
def test_exhausted_attempts_abandon_the_mission_and_its_dependants():
    sc = load("paper-mission", sets=("brain_params.docking.max_attempts=1",)).scenario
    s, _ = run_summary(sc)
    assert not s.ok and "mission_complete" not in s.events
    assert s.events["docking_abandoned"] == 3  # C gives up; B and A have nothing to dock onto
    assert s.events["attempt_failed"] == 1
    assert s.duration < sc.sim.t_max  # the run ends when nothing is left to do

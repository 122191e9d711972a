"""The truth of every built-in scenario, bit for bit: a change that must not change a number (a
refactoring, a speed-up, the brain interface) leaves these hashes as they are.

The hashes are SHA-256 prefixes of every truth's key and payload in log order
(``tools/truth_hashes.py`` prints them). A change that means to change the numbers updates them in
the same commit and says why.
"""

from __future__ import annotations

import pytest

from fleet.scenario import builtin_names
from tools.truth_hashes import truth_digest

pytestmark = pytest.mark.slow  # every built-in scenario in process (the mission is 900 s simulated)

TRUTH = {  # name → (digest, truths)
    "buoy-transit": ("18a71803f4db301e", 1800),
    "docking-waves": ("ed6077b4607727ee", 976),
    "paper-docking-combined": ("814cfd442d7944c8", 976),
    "paper-docking-current": ("8073c3239a9a0c75", 976),
    "paper-docking-mismatch": ("afad3c27224122ba", 976),
    "paper-formation": ("6df541118cb0f5cf", 1200),
    "paper-formation-noapf": ("a1f5962d6da545e4", 1200),
    "paper-mission": ("49ffc743af946090", 9068),
    "station-keeping": ("52c821c72d8be9b8", 224),
    "waypoints": ("6bd98a302c7450d0", 320),
}


def test_every_built_in_scenario_is_listed():
    assert sorted(TRUTH) == builtin_names()


@pytest.mark.parametrize("name", sorted(TRUTH))
def test_the_truth_of_a_built_in_scenario_is_unchanged(inprocess_run, name):
    _, messages = inprocess_run(name)
    assert truth_digest(list(messages)) == TRUTH[name]

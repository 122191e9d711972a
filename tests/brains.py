"""Brains and tasks the tests write: a module beside a scenario, a brain that fails at a chosen tick, a
brain that claims success without moving (and the scenarios it lies in), a task that fails,
policies in the environments' encoding, an episode of an environment driven by one, and the
examples of the README and of the site's tutorials as written."""

from __future__ import annotations

import re
import textwrap
from pathlib import Path

from vessel_agent.policy import OWN


def write_module(folder: Path, name: str, body: str) -> None:
    (folder / f"{name}.py").write_text(textwrap.dedent(body))


FAILING = """
    import math
    from fleet.brain import Brain, BrainParams, Decision

    class FailParams(BrainParams):
        at_tick: int = 3
        how: str = "raise"

    class Failing(Brain):
        '''Pushes ahead, and fails at a chosen tick.'''
        Params = FailParams

        def step(self, obs):
            p = self.ctx.params
            if obs.tick == p.at_tick:
                if p.how == "raise":
                    raise RuntimeError(f"lost its mind at tick {obs.tick}")
                return Decision(thrust=[math.nan, 0.0, 0.0, 0.0], phase="docking", attempt=1)
            return Decision(thrust=[7.5, 0.0, 0.0, 0.0], phase="docking", attempt=1)
    """


# Policies in the environments' encoding (action "wrench"): PD laws to the port and to the slot.
POLICIES = f'''
import numpy as np
OWN = {OWN!r}
I = {{name: k for k, name in enumerate(OWN)}}

def to_port(obs):
    return np.array([1.5 * obs[I["dock.port_dx"]] - 8.0 * obs[I["u"]], 1.5 * obs[I["dock.port_dy"]] - 8.0 * obs[I["v"]],
                     2.0 * obs[I["dock.port_dpsi"]] - 1.5 * obs[I["r"]]])

def to_slot(obs):
    return np.array([1.0 * obs[I["slot.dx"]] - 6.0 * obs[I["u"]], 1.0 * obs[I["slot.dy"]] - 6.0 * obs[I["v"]],
                     -0.5 * obs[I["psi"]] - 1.0 * obs[I["r"]]])

def wrong_shape(obs):
    return np.zeros(2)
'''


def drive(env, policy, seed=None):
    """One whole episode of a parallel env with ``policy`` for every agent; the steps' returns."""
    obs, _ = env.reset(seed=seed)
    steps = []
    while env.agents:
        step = env.step({v: policy(obs[v]) for v in env.agents})
        obs = step[0]
        steps.append(step)
    return steps


# A brain that never moves and claims success from its first tick: docked (to the dock, or its host).
LIAR = """
    from fleet.brain import Brain, Decision

    class Liar(Brain):
        '''Thrusters off; announces it is docked.'''

        def step(self, obs):
            return Decision(thrust=[0.0] * 4, phase="docked", attempt=1, docked_to=None)
    """

DOCK_AT_PORT = """  # one vessel and a fixed dock ({brain}: its brain)
name = "dock"
brain = "{brain}"
[sim]
t_max = 4.0
[docking]
port = [2.0, 0.0, 0.0]
[[vessel]]
id = "A"
pose = [0.0, 1.0, 0.0]
"""

MISSION_OF_LIARS = """  # A, B and C on the liar; B and C dock
name = "mission"
brain = "liar:Liar"
[sim]
t_max = 4.0
[docking]
order = ["B", "C"]
[[vessel]]
id = "A"
pose = [0.0, 0.0, 0.0]
[[vessel]]
id = "B"
pose = [-8.0, 4.0, 0.0]
[[vessel]]
id = "C"
pose = [-16.0, -4.0, 0.0]
"""


# A task that fails at tick 5, and a scenario that names it (its module beside it, as "broken").
BROKEN_TASK = """
    from fleet.task import Task, Verdict

    class Broken(Task):
        '''Fails at tick 5.'''

        def judge(self, now):
            if now.tick == 5:
                raise ZeroDivisionError("the referee divided by zero")
            return Verdict(over=False, ok=True)
    """
BROKEN_TASK_SCENARIO = 'name = "broken"\nbrain = "pid"\n[task]\nkind = "broken:Broken"\n[[vessel]]\nid = "A"\npose = [0.0, 0.0, 0.0]\n'


def page_blocks(page: str, heading: str) -> tuple[str, str]:
    """The first ```python and ```toml blocks of the section ``heading`` of ``page`` (a path from the
    repository's root, as "docs/tutorials/task.md"; the section runs to the next ``## `` heading)."""
    text = (Path(__file__).resolve().parents[1] / page).read_text()
    section = text[text.index(heading):]
    end = section.find("\n## ", 1)
    section = section if end < 0 else section[:end]
    return (re.search(r"```python\n(.*?)```", section, re.S).group(1),
            re.search(r"```toml\n(.*?)```", section, re.S).group(1))


def readme_blocks(heading: str) -> tuple[str, str]:
    """The ```python and ```toml blocks of the README's section ``heading`` (as "## Write your own brain")."""
    return page_blocks("README.md", heading)

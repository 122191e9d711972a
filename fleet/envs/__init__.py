"""PettingZoo and Gymnasium environments over the fleet (docs/design.md, "Environments").

``pip install 'usv-fleet[envs]'`` brings PettingZoo and Gymnasium. ``parallel_env`` gives a
PettingZoo ``ParallelEnv`` whose agents are the vessels a learner drives, in the fleet's own
lockstep in this process (the world of ``fleet run``, the same observation bytes, the same truth),
the other vessels on their scenario's brains; importing this package registers the Gymnasium
environments ``usv_fleet/Docking-v0``, ``usv_fleet/Docking-Waves-v0``, ``usv_fleet/Formation-v0`` and
``usv_fleet/Transit-v0``. The observation and action
arrays are :class:`vessel_agent.policy.Encoding`'s, so that a trained policy runs as the brain
``policy`` in a real fleet::

    import fleet.envs, gymnasium
    env = gymnasium.make("usv_fleet/Docking-v0")
    obs, info = env.reset(seed=1)
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
"""

from __future__ import annotations

from typing import Any, Sequence

import gymnasium

from fleet.envs.parallel import EnvOptions, FleetParallelEnv
from fleet.envs.rewards import RewardWeights
from fleet.envs.single import REGISTERED, VesselEnv

__all__ = ["EnvOptions", "FleetParallelEnv", "RewardWeights", "VesselEnv", "parallel_env"]


def parallel_env(scenario: str = "paper-formation", controlled: str | Sequence[str] | None = None,
                 **options: Any) -> FleetParallelEnv:
    """The vessels ``controlled`` (default: all) of ``scenario`` (a built-in name or a TOML file) as a
    PettingZoo ``ParallelEnv``; the others run their scenario's brains in the same lockstep.

    Options (:class:`EnvOptions`): ``action`` (``"thrust"``: [f1, f2, f3, f4] in N; ``"wrench"``: [X,
    Y, N] in B through the thrust allocation), ``neighbours`` (slots in the observation; default every
    other vessel), ``rewards`` (:class:`RewardWeights`, a mapping of weights), ``overrides`` (scenario
    overrides as ``fleet run --set`` takes them, e.g. ``("sim.t_max=30",)``), ``record`` (an MCAP log
    of each episode, a normal run log; ``{episode}`` in the path numbers them), ``sea`` (disturbances
    added to the scenario's, as its ``[[disturbance]]`` tables, e.g. ``({"kind": "waves", "hs": 0.04,
    "tp": 1.0},)``) and ``randomize`` (domain randomization: scenario keys as ``--set`` names them, each
    with ``[low, high]``, drawn at every reset from the seed's own stream, :mod:`fleet.envs.randomize`;
    the draw is ``info["randomized"]``, and the episode's log holds the scenario as drawn).
    """
    return FleetParallelEnv(scenario, controlled, **options)


for _id, _kwargs in REGISTERED.items():
    if _id not in gymnasium.registry:
        gymnasium.register(_id, entry_point="fleet.envs.single:VesselEnv", kwargs=_kwargs)

"""The Gymnasium environment: one vessel a learner drives, the others on their brains (docs/design.md,
"Environments").

:class:`VesselEnv` is :class:`fleet.envs.parallel.FleetParallelEnv` with one controlled vessel: the
same observation, action, reward, ending and recording. The registered environments are three of
them: ``usv_fleet/Docking-v0`` (the paper's docking under its current and wind, one attempt, the same
episode for every seed), ``usv_fleet/Docking-Waves-v0`` (the same docking line, one attempt, in a
sea, a wind and a current drawn at every reset, from a start drawn in a box),
``usv_fleet/Formation-v0`` (follower B of the paper's line, A, C and D on the paper's brain) and
``usv_fleet/Transit-v0`` (follower B of ``buoy-transit``, through the buoys, its sensors encoded).
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from fleet.envs.parallel import SEED_END, FleetParallelEnv

# id → the keyword arguments of VesselEnv; any given to gymnasium.make take their place.
REGISTERED = {
    # The paper's docking case with its current and wind (paper-docking-current), one attempt: the
    # line's 40 s and its 5 s settle. (The mismatch of the other cases is the prediction model of a
    # model-based brain, which a policy has not; the combined case's step comes at attempt 3.)
    "usv_fleet/Docking-v0": {"scenario": "paper-docking-current", "vessel": "A", "overrides": ("sim.t_max=45.0",)},
    # docking-waves' line, one attempt, every episode different: the start within a box about the
    # scenario's (±0.5 m, ±0.3 rad), the waves' Hs (up to 8 cm for the 1.2 m hull), Tp and direction,
    # the wind's mean speed and direction, and a uniform current of up to 0.2 m/s on each axis.
    "usv_fleet/Docking-Waves-v0": {
        "scenario": "docking-waves", "vessel": "A", "overrides": ("sim.t_max=45.0",),
        "sea": ({"kind": "current", "value": [0.0, 0.0]},),
        "randomize": {"vessel[0].pose": [[-0.5, 0.5, -0.3], [0.5, 1.5, 0.3]],
                      "disturbance[0].hs": [0.0, 0.08], "disturbance[0].tp": [0.8, 1.4],
                      "disturbance[0].direction": [-180.0, 180.0],
                      "disturbance[1].speed": [0.0, 5.0], "disturbance[1].direction": [-180.0, 180.0],
                      "disturbance[2].value": [[-0.2, -0.2], [0.2, 0.2]]}},
    # B, a follower, starts on the wrong side of C and must cross it to its slot (paper-formation).
    "usv_fleet/Formation-v0": {"scenario": "paper-formation", "vessel": "B"},
    # B comes through the buoys to its slot beside the pier, sensing them as the scenario's sensors do
    # (its observation ends with the obstacles sensor's 16 slots and the 90-beam scan); A, C, D: paper.
    "usv_fleet/Transit-v0": {"scenario": "buoy-transit", "vessel": "B"},
}


class VesselEnv(gymnasium.Env):
    """One vessel of a scenario as a Gymnasium environment.

    Parameters
    ----------
    scenario
        A built-in scenario's name or a TOML file.
    vessel
        The vessel the learner drives.
    **options
        Those of :func:`fleet.envs.parallel_env` (``action``, ``neighbours``, ``rewards``, ``overrides``,
        ``record``, ``sea``, ``randomize``).
    """

    metadata = {"render_modes": []}

    def __init__(self, scenario: str = "paper-docking-current", vessel: str = "A", render_mode: None = None,
                 **options: Any) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: there is none (record an episode and play it)")
        if not isinstance(vessel, str):
            raise ValueError(f"vessel {vessel!r}: name one vessel")
        self.fleet = FleetParallelEnv(scenario, vessel, **options)
        self.vessel = vessel
        self.observation_space = self.fleet.observation_space(self.vessel)
        self.action_space = self.fleet.action_space(self.vessel)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        """Start an episode with the scenario's ``seed`` set to ``seed``; with none, the scenario's own
        at first, then seeds drawn from :attr:`np_random`."""
        if seed is None and self._np_random is None:
            seed = self.fleet.scenario.seed
        super().reset(seed=seed)
        episode = seed if seed is not None else int(self.np_random.integers(0, SEED_END))
        obs, infos = self.fleet.reset(seed=episode)
        return obs[self.vessel], infos[self.vessel]

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        v = self.vessel
        obs, rewards, terminated, truncated, infos = self.fleet.step({v: action})
        return obs[v], rewards[v], terminated[v], truncated[v], infos[v]

    def close(self) -> None:
        self.fleet.close()

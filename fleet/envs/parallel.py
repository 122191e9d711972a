"""The PettingZoo environment: the vessels a learner drives, in the fleet's lockstep (docs/design.md,
"Environments").

Each agent is a controlled vessel (its id); the others run their scenario's brains in the same
lockstep. One step is one control period (``sim.dt_control``) for every vessel. Observations and
actions are those of :class:`vessel_agent.policy.Encoding`, rewards those of
:mod:`fleet.envs.rewards`. The episode ends for every agent at once: it terminates on a collision of
a controlled vessel or when the run's goal is decided before ``sim.t_max`` (every docking vessel
docked, or given up), and is truncated at ``sim.t_max``.
"""

from __future__ import annotations

import os
import tomllib
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from fleet.disturbance import DisturbanceError
from fleet.disturbances import Sea, sea_of
from fleet.sensor import SensorError
from fleet.sensors import Suite, sensors_of
from fleet.envs import randomize as rz
from fleet.envs import rewards as rw
from fleet.envs.episode import Episode
from fleet.params import error_of, tuples
from fleet.protocol import mint_run_id
from fleet.run.loading import LoadError, Loaded, load
from fleet.run.sweep import Override, format_value, overridden
from fleet.scenario import Scenario, parse_scenario
from vessel_agent.policy import ActionKind, Encoding
from world.recorder import Recorder

SEED_END = 2**63 - 1  # a scenario's seed is in [0, 2⁶³ − 1]
EPISODE = "{episode}"  # in ``record``: the episode's number (0, 1, …)


class EnvOptions(BaseModel):
    """The options of an environment, validated once (an unknown or wrong one: one line naming it)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    action: ActionKind = "thrust"  # or "wrench": [X, Y, N] in B through the thrust allocation
    neighbours: int | None = Field(None, ge=0)  # neighbour slots of the observation (None: every other vessel)
    rewards: rw.RewardWeights = rw.RewardWeights()
    overrides: tuple[str, ...] = ()  # scenario overrides, KEY=VALUE as `fleet run --set` takes them
    record: str | Path | None = None  # an MCAP log per episode; "{episode}" in it: the episode's number
    sea: tuple[dict[str, Any], ...] = ()  # disturbances added to the scenario's, as [[disturbance]] tables
    randomize: dict[str, Any] | None = None  # key → [low, high], drawn at every reset (fleet.envs.randomize)

    @model_validator(mode="before")
    @classmethod
    def _lists_as_tuples(cls, data: Any) -> Any:
        if isinstance(data, dict):
            return {**data, **{k: tuples(data[k]) for k in ("overrides", "sea") if k in data}}
        return data


def options_of(given: dict[str, Any]) -> EnvOptions:
    try:
        return EnvOptions.model_validate(given)
    except ValidationError as exc:
        where, msg, unknown = error_of(exc)
        raise ValueError(f"option {where}: {'unknown option' if unknown else msg}") from None


def episode_seed(seed: int | None, rng: np.random.Generator | None,
                 default: int) -> tuple[int, np.random.Generator]:
    """The seed of the next episode and the generator of the episodes after it: the seed given; with
    none, the scenario's own for the first episode, then seeds drawn from the generator."""
    if seed is not None:
        return seed, np.random.default_rng(seed)
    if rng is None:
        return default, np.random.default_rng(default)
    return int(rng.integers(0, SEED_END)), rng


class FleetParallelEnv(ParallelEnv):
    """A scenario's vessels as PettingZoo agents (see :func:`fleet.envs.parallel_env`)."""

    metadata = {"name": "usv_fleet_v0", "render_modes": []}
    render_mode = None

    def __init__(self, scenario: str = "paper-formation", controlled: str | Sequence[str] | None = None,
                 **options: Any) -> None:
        self.options = options_of(options)
        self._loaded = loaded = _loaded(scenario, self.options.overrides, self.options.sea)
        sc = loaded.scenario
        if sc.sim.mode != "lockstep":
            raise ValueError(f"{loaded.source}: sim.mode {sc.sim.mode!r}: an environment steps in lockstep")
        chosen = sc.ids if controlled is None else [controlled] if isinstance(controlled, str) else list(controlled)
        unknown = [v for v in chosen if v not in sc.ids]
        if unknown or not chosen or len(set(chosen)) != len(chosen):
            raise ValueError(f"controlled {chosen!r}: name distinct vessels of {sc.name} "
                             f"(vessels: {', '.join(sc.ids)})")
        self.possible_agents = [v for v in sc.ids if v in chosen]
        self.agents: list[str] = []
        self._ranges = rz.ranges_of(self.options.randomize) if self.options.randomize is not None else {}
        for corner in rz.corners(self._ranges) if self._ranges else ():  # a range the scenario refuses fails now
            try:
                self._seeded(sc.seed, corner)
            except ValueError as exc:
                raise ValueError(f"option randomize: {str(exc).partition(': ')[2]}") from None
        self._brief(sc)
        self._observation_spaces = {v: spaces.Box(e.low, e.high, dtype=np.float32) for v, e in self.encodings.items()}
        self._action_spaces = {v: spaces.Box(e.action_low, e.action_high, dtype=np.float32)
                               for v, e in self.encodings.items()}
        self.np_random: np.random.Generator | None = None
        self.episodes = 0  # started so far
        self.episode: Episode | None = None
        self._recorder: Recorder | None = None
        if self.options.record is not None:  # a folder it cannot write in fails now, not at the first reset
            folder = Path(str(self.options.record)).parent
            if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
                raise ValueError(f"record: cannot write logs in {folder} (not a folder this process may write in)")

    @property
    def scenario(self) -> Scenario:
        """The scenario as loaded (overrides applied), before any episode's seed."""
        return self._loaded.scenario

    def episode_scenario(self, seed: int) -> str:
        """The TOML of the scenario the episode of ``seed`` plays (its seed set, its keys drawn): what its
        log records and ``fleet run`` plays again."""
        return self._seeded(seed, rz.draw(self._ranges, seed) if self._ranges else None)[1]

    def observation_space(self, agent: str) -> spaces.Box:
        return self._observation_spaces[agent]

    def action_space(self, agent: str) -> spaces.Box:
        return self._action_spaces[agent]

    # -- episodes ----------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, options: dict | None = None) -> tuple[dict, dict]:
        """Start an episode: the scenario with its ``seed`` set to ``seed`` (see :func:`episode_seed`)
        and, with ``randomize``, its keys drawn for that seed (``info["randomized"]``); ``options``
        are not used."""
        self.close()
        s, self.np_random = episode_seed(seed, self.np_random, self.scenario.seed)
        drawn = rz.draw(self._ranges, s) if self._ranges else {}
        sc, text, sea, sensors = self._seeded(s, drawn)
        if drawn:  # a drawn start, port or goal: the encodings and rewards of this episode's briefings
            self._brief(sc)
        run = mint_run_id(sc.name, f"episode-{self.episodes}")
        self._recorder = self._record(run, text, sc)
        self.episode = Episode(sc, self._loaded.brains, self.possible_agents, run, self._recorder,
                               self._loaded.task.build(sc), sea, sensors)
        self.episodes += 1
        self.agents = list(self.possible_agents)
        for e in self.encodings.values():
            e.restart()
        self._obs = self.episode.observations()
        states = self._states()
        for v in self.agents:
            self.rewards[v].start(states)
        info = {"t": self.episode.world.t, "seed": s} | ({"randomized": drawn} if self._ranges else {})
        return ({v: self.encodings[v].observe(self._obs[v]) for v in self.agents},
                {v: dict(info) for v in self.agents})

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        ep = self.episode
        if ep is None or ep.result is not None or not self.agents:
            raise RuntimeError("the episode is over: call reset() first")
        if not isinstance(actions, Mapping):
            raise TypeError(f"actions: expected a dict of agent → action, not {type(actions).__name__}")
        missing = [v for v in self.agents if v not in actions]
        if missing:
            raise ValueError(f"no action for {', '.join(missing)}")
        unknown = [str(v) for v in actions if v not in self.agents]
        if unknown:
            raise ValueError(f"actions for {', '.join(unknown)}: not agents of this episode ({', '.join(self.agents)})")
        ep.step({v: self.encodings[v].decide(actions[v], self._obs[v]) for v in self.agents}, self._obs)
        dt = ep.sc.sim.dt_control
        collided = any(rw.collisions_of(v, ep.events) for v in self.agents)
        if collided:
            ep.end()
        terminated, truncated = self._ending(collided)
        over = ep.result is not None and ep.world.verdict.over  # the task ended the run
        outcome = (1 if ep.result.mission_ok else -1) if over else 0
        states = self._states()
        rewards, infos = {}, {}
        for v in self.agents:
            terms = self.rewards[v].terms(states, ep.events, outcome)
            rewards[v] = rw.reward(self.options.rewards, terms, dt)
            infos[v] = {"t": ep.world.t, "terms": terms}
            if ep.result is not None:  # the run's end: the referee's verdict, as fleet run's summary says it
                infos[v]["goal_met"] = ep.result.mission_ok
        self._obs = ep.observations()
        obs = {v: self.encodings[v].observe(self._obs[v]) for v in self.agents}
        agents = self.agents
        if ep.result is not None:
            self.agents = []
            self._close_log()
        return (obs, rewards, {v: terminated for v in agents}, {v: truncated for v in agents}, infos)

    def _ending(self, collided: bool) -> tuple[bool, bool]:
        """(terminated, truncated): a collision of a controlled vessel, or the task's verdict that the
        run is over (the referee's, as in ``fleet run``), terminates; the end of the time truncates."""
        if collided or self.episode.result is None:
            return collided, False
        over = self.episode.world.verdict.over
        return over, not over

    def close(self) -> None:
        """End the episode in progress (its log, if recorded, is closed and complete)."""
        if self.episode is not None:
            self.episode.end()
        self.agents = []
        self._close_log()

    def render(self) -> None:
        """Nothing to render: record an episode (``record``) and play it in a viewer."""

    # -- helpers -----------------------------------------------------------------------------------
    def _states(self) -> dict[str, list[float]]:
        return {v: vt.state for v, vt in self.episode.world.vessels.items()}

    def _brief(self, sc: Scenario) -> None:
        """The encodings and rewards of the controlled vessels, from their briefings in ``sc``."""
        task = self._loaded.task.build(sc)  # the briefings; each episode judges by a task of its own
        self.encodings = {v: Encoding.of(sc, v, self.options.neighbours, self.options.action, task)
                          for v in self.possible_agents}
        self.rewards = {v: rw.VesselReward(sc, v, task.briefing(v)) for v in self.possible_agents}

    def _seeded(self, seed: int, drawn: Mapping[str, Any] | None = None) -> tuple[Scenario, str, Sea, Suite]:
        """The scenario with its seed set to ``seed`` and the keys ``drawn`` set, its TOML as run, its
        sea and its sensors."""
        loaded = self._loaded
        if seed == loaded.scenario.seed and not drawn:
            return loaded.scenario, loaded.text, loaded.sea, loaded.sensors
        sets = [Override("seed", (seed,))] + [Override(k, (v,)) for k, v in (drawn or {}).items()]
        try:
            text = overridden(loaded.text, sets, loaded.beside)
            sc = parse_scenario(text, loaded.source)
            if not drawn:
                return sc, text, loaded.sea, loaded.sensors
            return sc, text, sea_of(sc, loaded.beside), sensors_of(sc, loaded.beside)
        except (ValueError, DisturbanceError, SensorError) as exc:  # SweepError, ScenarioError: one line naming the key
            raise ValueError(f"reset(seed={seed}): {exc}") from None

    def _record(self, run: str, text: str, sc: Scenario) -> Recorder | None:
        if self.options.record is None:
            return None
        path = Path(str(self.options.record).replace(EPISODE, str(self.episodes)))
        brains = {v: b.record() for v, b in self._loaded.brains.items() if v not in self.possible_agents}
        brains |= {v: {"name": "env", "source": "fleet.envs: the learner's actions", "package": None, "version": None,
                       "params": {"action": self.options.action, "neighbours": self.options.neighbours}}
                   for v in self.possible_agents}
        try:
            return Recorder(path, run, text, sc.sim.dt_control, brains={v: brains[v] for v in sc.ids},
                            task=self._loaded.task.record())
        except FileExistsError:
            raise ValueError(f"record: {path} exists (a log is never overwritten; put {EPISODE} in the path "
                             "to record every episode)") from None

    def _close_log(self) -> None:
        if self._recorder is not None:
            self._recorder.close()
            self._recorder = None


def _loaded(scenario: str, overrides: tuple[str, ...], sea: tuple[dict[str, Any], ...]) -> Loaded:
    """The scenario as loaded with the overrides, and the ``sea`` option's disturbances after its own."""
    try:
        loaded = load(scenario, sets=overrides)
    except LoadError as exc:
        raise ValueError(str(exc)) from None
    if not sea:
        return loaded
    tables = tomllib.loads(loaded.text).get("disturbance", []) + [dict(t) for t in sea]
    try:
        return load(scenario, sets=overrides + (f"disturbance={format_value(tables)}",))
    except LoadError as exc:
        raise ValueError(f"option sea: {str(exc).removeprefix('--set disturbance: ')}") from None

"""Environment steps per second: ``fleet.envs.parallel_env`` (4 vessels, all controlled, no recording)
and ``usv_fleet/Docking-v0`` (through ``gymnasium.make``, as a learner makes it).

One step is one control period (0.2 s) for every vessel. Each repetition plays ``--steps`` steps with
actions drawn uniformly from the action spaces beforehand (seeded), resetting whenever an episode
ends (the resets count in the time, as in training); the two environments alternate, repetition by
repetition. Prints the median steps/s over the repetitions; ``--profile`` prints instead where one
repetition of each spends its time (shares of the profiled time, by part).

    python benchmarks/env_speed.py --steps 3000 --repeat 5
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import time
from pathlib import Path
from typing import Callable

import gymnasium
import numpy as np

import fleet.envs


def parallel_steps(steps: int, seed: int) -> Callable[[], None]:
    """Play ``steps`` steps of the 4-vessel parallel environment (paper-formation, all controlled)."""
    env = fleet.envs.parallel_env("paper-formation")
    rng = np.random.default_rng(seed)
    actions = [{v: rng.uniform(env.action_space(v).low, env.action_space(v).high).astype(np.float32)
                for v in env.possible_agents} for _ in range(steps)]

    def play() -> None:
        env.reset(seed=seed)
        for a in actions:
            if not env.agents:
                env.reset()
            env.step({v: a[v] for v in env.agents})

    return play


def docking_steps(steps: int, seed: int) -> Callable[[], None]:
    """Play ``steps`` steps of usv_fleet/Docking-v0."""
    env = gymnasium.make("usv_fleet/Docking-v0")
    rng = np.random.default_rng(seed)
    space = env.action_space
    actions = [rng.uniform(space.low, space.high).astype(np.float32) for _ in range(steps)]

    def play() -> None:
        env.reset(seed=seed)
        for a in actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()

    return play


BENCHES = {"parallel_env, 4 vessels": parallel_steps, "Docking-v0": docking_steps}


def shares(stats: pstats.Stats) -> list[tuple[str, float]]:
    """The profiled time by part (cumulative times of the functions that make each part), as fractions."""
    def cum(where: str, name: str) -> float:
        return sum(c[3] for (path, _, n), c in stats.stats.items()
                   if n == name and Path(path).as_posix().endswith("/" + where))

    total = cum("envs/parallel.py", "step") + cum("envs/parallel.py", "reset")
    world, check, decide = cum("world/core.py", "step"), cum("world/node.py", "_on_remote"), cum("fleet/brain.py", "messages")
    shell = cum("world/node.py", "ticks") - world
    parts = [("World.step: physics, sensing, contact", world),
             ("the world's shell around it: clock, observations, truths out", shell),
             ("the world's check of the vessels' status and command", check),
             ("the check of a decision (fleet.brain.messages)", decide),
             ("status and command encoded and put", cum("envs/episode.py", "step") - shell - world - check - decide),
             ("observations decoded", cum("envs/episode.py", "observations")),
             ("the encoding: observe and decide", cum("vessel_agent/policy.py", "observe") + cum("vessel_agent/policy.py", "decide")),
             ("reward terms", cum("envs/rewards.py", "terms"))]
    return [(k, v / total) for k, v in parts] + [("the rest: the environment's own step, resets, wrappers",
                                                 1.0 - sum(v for _, v in parts) / total)]


def main(steps: int, repeat: int, profile: bool) -> None:
    plays = {name: make(steps, seed=1) for name, make in BENCHES.items()}
    for play in plays.values():
        play()  # warm-up: imports, compiled functions, caches
    if profile:
        for name, play in plays.items():
            prof = cProfile.Profile()
            prof.runcall(play)
            print(f"{name}, {steps} steps profiled:")
            for part, share in shares(pstats.Stats(prof)):
                print(f"  {100 * share:5.1f} %  {part}")
        return
    rates: dict[str, list[float]] = {name: [] for name in plays}
    for _ in range(repeat):
        for name, play in plays.items():
            t0 = time.perf_counter()
            play()
            rates[name].append(steps / (time.perf_counter() - t0))
    print(f"{'environment':<26}{'steps/s (median)':>18}{'min':>10}{'max':>10}   ({repeat} × {steps} steps)")
    for name, r in rates.items():
        print(f"{name:<26}{statistics.median(r):>18.0f}{min(r):>10.0f}{max(r):>10.0f}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--profile", action="store_true", help="print a profile of one repetition of each")
    args = ap.parse_args()
    main(args.steps, args.repeat, args.profile)

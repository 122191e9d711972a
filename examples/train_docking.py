"""Learn to dock, then dock in the fleet: the cross-entropy method over a linear policy on Docking-v0
or Docking-Waves-v0.

The policy is linear and small: each axis of the body wrench [X, Y, N] (the environment's
``action="wrench"``) from the port's offset on that axis in the vessel's frame, the vessel's speed on
it, and a constant — nine numbers, G[k] · [offset_k, speed_k, 1]. Each iteration draws
``--population`` policies around the current mean, plays ``--episodes`` episodes of each, and moves
the mean and the spread to the best ``--elite`` of them by their mean return. On ``Docking-v0`` (the
paper's docking under its current and wind, one 45 s attempt) every episode is the same; on
``Docking-Waves-v0`` each iteration draws its training seeds (the start, the sea, the wind and the
current differ with the seed), the same for every policy of the iteration. It writes

With ``--init`` the search starts from an earlier policy's gains, its spread a quarter of each.

- ``OUT/docking_policy.py``: the trained policy, ``docking_policy:act`` (observation array → action);
- ``OUT/learning.csv`` and ``OUT/learning.png``: the return of the mean policy and of the best draw
  per iteration;
- ``OUT/episode.mcap``: the mean policy's episode on the first held-out seed, recorded, and
  ``OUT/episode.toml``: its scenario as that seed drew it;

then, with ``--held-out N``, plays the policy on N seeds never trained on and counts its captures,
and those of the policy ``--against`` (a ``docking_policy.py`` an earlier run wrote) and of the
brain ``--brain`` (a fleet's brain, e.g. ``paper``, sailing each seed's scenario in process) on the
same seeds; and runs the policy in a real fleet, ``fleet run OUT/episode.toml`` with brain ``policy``,
saying whether its truth is the episode's. No deep-learning library: numpy only.

    python examples/train_docking.py --out runs/cem
    python examples/train_docking.py --env usv_fleet/Docking-Waves-v0 --episodes 4 --out runs/cem-waves \
        --held-out 50 --against runs/cem/docking_policy.py
"""

from __future__ import annotations

import argparse
import csv
import importlib.util
import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Callable

import gymnasium
import numpy as np

import fleet.envs  # noqa: F401  (registers the environments)
from fleet.logs import read_log
from vessel_agent.policy import OWN

ENV = "usv_fleet/Docking-v0"
HELD_OUT = 1_000_000  # the held-out seeds are HELD_OUT, HELD_OUT + 1, …; training draws below it
OFFSET = [OWN.index(f) for f in ("dock.port_dx", "dock.port_dy", "dock.port_dpsi")]  # m, m, rad in B
SPEED = [OWN.index(f) for f in ("u", "v", "r")]  # m/s, m/s, rad/s
SHAPE = (3, 3)  # per axis X, Y, N: [gain on the offset, gain on the speed, constant]
Policy = Callable[[np.ndarray], np.ndarray]


def linear(gains: np.ndarray) -> Policy:
    """The linear policy of ``gains``: the wrench (N, N, N·m) of an observation."""
    return lambda observation: gains[:, 0] * observation[OFFSET] + gains[:, 1] * observation[SPEED] + gains[:, 2]


def episode(env: gymnasium.Env, policy: Policy, seed: int) -> tuple[float, bool]:
    """(the return, whether it docked) of the episode of ``seed``."""
    obs, _ = env.reset(seed=seed)
    total, docked, done = 0.0, False, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        docked = docked or info["terms"]["latch"] > 0
        done = terminated or truncated
    return total, docked


def played(env: gymnasium.Env, policy: Policy, seeds: list[int]) -> tuple[float, int]:
    """(the mean return, the captures) of the episodes of ``seeds``."""
    results = [episode(env, policy, s) for s in seeds]
    return float(np.mean([r for r, _ in results])), sum(d for _, d in results)


def train(env_id: str, iterations: int, population: int, elite: int, episodes: int, seed: int,
          start: np.ndarray | None = None) -> tuple[np.ndarray, list[dict]]:
    """The cross-entropy method from ``start`` (default: zero gains, searched widely): the mean gains
    after ``iterations``, and the learning curve."""
    env = gymnasium.make(env_id, action="wrench")
    rng = np.random.default_rng(seed)
    randomized = "randomize" in env.spec.kwargs
    mean, std = (np.zeros(SHAPE), np.full(SHAPE, 3.0)) if start is None else (start, np.abs(start) / 4 + 0.1)
    curve = []
    for it in range(iterations + 1):
        # the iteration's training seeds, the same for every policy of it (Docking-v0: the scenario's own)
        seeds = rng.integers(0, HELD_OUT, episodes).tolist() if randomized else [1]
        mean_return, docked = played(env, linear(mean), seeds)
        row = {"iteration": it, "mean_policy": mean_return, "docked": docked, "best_draw": None}
        curve.append(row)
        if it == iterations:
            break
        draws = mean + std * rng.standard_normal((population, *SHAPE))
        returns = np.array([played(env, linear(g), seeds)[0] for g in draws])
        best = draws[np.argsort(returns)[-elite:]]
        mean, std = best.mean(axis=0), best.std(axis=0) + 0.05  # a floor keeps it searching
        row["best_draw"] = float(returns.max())
        print(f"iteration {it:2d}: mean policy {mean_return:8.2f} (docks {docked}/{len(seeds)}), "
              f"best of {population} {returns.max():8.2f}", flush=True)
    env.close()
    return mean, curve


def brain_captures(toml: str, brain: str) -> bool:
    """Whether ``brain`` captures in the scenario ``toml`` (an episode's, as its seed drew it), run in process."""
    from fleet.logs.outcome import summarise
    from fleet.run.inprocess import MemorySink, run_inprocess
    from fleet.run.sweep import overridden, parse_set
    from fleet.scenario import parse_scenario

    sc = parse_scenario(overridden(toml, [parse_set(f'brain="{brain}"')]), "episode")
    sink = MemorySink()
    run_inprocess(sc, sink=sink)
    return any(a.captured for a in summarise(sc, ((k, p) for k, p, _ in sink.messages)).attempts)


def policy_module(path: Path, option: str):
    """A policy module an earlier run wrote (its ``act``, its gains ``G``)."""
    spec = importlib.util.spec_from_file_location(f"policy_{path.stem}", path)
    if not path.is_file() or spec is None or spec.loader is None:
        sys.exit(f"{option} {path}: not a Python file")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def write_policy(path: Path, gains: np.ndarray, iterations: int, env_id: str) -> None:
    rows = ",\n    ".join("[" + ", ".join(repr(float(g)) for g in row) + "]" for row in gains)
    path.write_text(f'''"""A docking policy for {env_id} (action "wrench"), trained by examples/train_docking.py
({iterations} iterations of the cross-entropy method): run it with brain "policy",
brain_params = {{policy = "docking_policy:act", action = "wrench"}}."""

import numpy as np

OFFSET = {OFFSET!r}  # dock.port_dx, dock.port_dy, dock.port_dpsi in the observation
SPEED = {SPEED!r}  # u, v, r
G = np.array([  # per axis X, Y, N: [gain on the offset, gain on the speed, constant]
    {rows}])


def act(observation):
    """The wrench [X, Y, N] (N, N, N·m) of an observation array."""
    return G[:, 0] * observation[OFFSET] + G[:, 1] * observation[SPEED] + G[:, 2]
''')


def plot(path: Path, curve: list[dict], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 3.6))
    its = [c["iteration"] for c in curve]
    ax.plot(its, [c["mean_policy"] for c in curve], "o-", label="mean policy")
    best = [(c["iteration"], c["best_draw"]) for c in curve if c["best_draw"] is not None]
    ax.plot(*zip(*best), "s--", alpha=0.7, label="best draw")
    docked = [(c["iteration"], c["mean_policy"]) for c in curve if c["docked"]]
    if docked:
        ax.plot(*zip(*docked), "k*", markersize=10, label="mean policy docks (a training seed)")
    ax.set_yscale("symlog", linthresh=10.0)
    ax.set_xlabel("iteration")
    ax.set_ylabel("episode return")
    ax.set_title(f"{title}: cross-entropy method, linear wrench policy")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def truths(path: Path) -> list[tuple[str, bytes]]:
    return [(m.topic.split("/", 2)[2], m.data) for m in read_log(path).messages if m.topic.endswith("/truth")]


def main(args: argparse.Namespace) -> None:
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    start = np.array(policy_module(args.init, "--init").G, dtype=float) if args.init else None
    gains, curve = train(args.env, args.iterations, args.population, args.elite, args.episodes, args.seed, start)
    write_policy(out / "docking_policy.py", gains, args.iterations, args.env)
    with open(out / "learning.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, ["iteration", "mean_policy", "docked", "best_draw"])
        writer.writeheader()
        writer.writerows(curve)
    plot(out / "learning.png", curve, args.env.removeprefix("usv_fleet/"))
    held_out = list(range(HELD_OUT, HELD_OUT + max(args.held_out, 1)))
    log = out / "episode.mcap"
    log.unlink(missing_ok=True)
    env = gymnasium.make(args.env, action="wrench", record=str(log))
    print(f"trained: return {curve[0]['mean_policy']:.2f} -> {episode(env, linear(gains), held_out[0])[0]:.2f} "
          f"on seed {held_out[0]}; wrote {out / 'docking_policy.py'}, {out / 'learning.png'}, {log}")
    env.close()
    if args.held_out:
        env = gymnasium.make(args.env, action="wrench")
        rivals = {"trained": linear(gains)}
        if args.against:
            rivals[str(args.against)] = policy_module(args.against, "--against").act
        seeds = f"on {args.env} seeds {held_out[0]}..{held_out[-1]}"
        for name, policy in rivals.items():
            mean_return, captured = played(env, policy, held_out)
            print(f"held out: {name}: captures {captured}/{len(held_out)} {seeds}, mean return {mean_return:.2f}",
                  flush=True)
        if args.brain:
            captured = sum(brain_captures(env.unwrapped.fleet.episode_scenario(s), args.brain) for s in held_out)
            print(f"held out: brain {args.brain}: captures {captured}/{len(held_out)} {seeds}", flush=True)
        env.close()
    scenario = out / "episode.toml"  # the episode's scenario as its seed drew it: what `fleet run` plays
    scenario.write_text(read_log(log).scenario_metadata["toml"])
    command = [sys.executable, "-m", "fleet", "run", str(scenario),
               '--set=brain="policy"', '--set=brain_params={policy="docking_policy:act", action="wrench"}',
               "--runs", str(out / "runs"), "--json"]
    print("in the fleet: PYTHONPATH=" + str(out), " ".join(command[2:]))
    proc = subprocess.run(command, capture_output=True, text=True, env={**os.environ, "PYTHONPATH": str(out)})
    if proc.returncode not in (0, 1):  # 1: the goal was not met, the run itself went well
        sys.exit(proc.stderr.strip())
    summary = json.loads(proc.stdout)
    captured = any(a["captured"] for a in summary["attempts"])
    same = truths(Path(summary["log"])) == truths(log)
    print(f"fleet run: {summary['log']}, docked: {'yes' if captured else 'no'}, "
          f"the episode's truth bit for bit: {'yes' if same else 'NO'}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default=ENV, help="the environment: usv_fleet/Docking-v0 or usv_fleet/Docking-Waves-v0")
    ap.add_argument("--out", type=Path, default=Path("runs/cem"))
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--elite", type=int, default=4)
    ap.add_argument("--episodes", type=int, default=1, help="training episodes per policy and iteration")
    ap.add_argument("--held-out", type=int, default=0, help="seeds never trained on to count captures on")
    ap.add_argument("--against", type=Path, help="a docking_policy.py to count captures of on the same seeds")
    ap.add_argument("--brain", help="a fleet's brain (e.g. paper) to count captures of on the same seeds")
    ap.add_argument("--init", type=Path, help="a docking_policy.py whose gains the search starts from")
    ap.add_argument("--seed", type=int, default=0)
    main(ap.parse_args())

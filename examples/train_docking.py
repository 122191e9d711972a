"""Learn to dock, then dock in the fleet: the cross-entropy method over a linear policy on Docking-v0.

The policy is linear and small: each axis of the body wrench [X, Y, N] (the environment's
``action="wrench"``) from the port's offset on that axis in the vessel's frame, the vessel's speed on
it, and a constant — nine numbers, G[k] · [offset_k, speed_k, 1]. Each iteration draws
``--population`` policies around the current mean, plays one episode of each (the scenario's own
seed: the paper's docking under its current and wind, one 45 s attempt), and moves the mean and the
spread to the best ``--elite`` of them. It writes

- ``OUT/docking_policy.py``: the trained policy, ``docking_policy:act`` (observation array → action);
- ``OUT/learning.csv`` and ``OUT/learning.png``: the return of the mean policy and of the best draw
  per iteration;
- ``OUT/episode.mcap``: the mean policy's last episode, recorded;

then runs the policy in a real fleet, ``fleet run paper-docking-current`` with brain ``policy``, and
says whether its truth is the episode's. No deep-learning library: numpy only.

    python examples/train_docking.py --out runs/cem
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import gymnasium
import numpy as np

import fleet.envs  # noqa: F401  (registers the environments)
from fleet.logs import read_log
from vessel_agent.policy import OWN

ENV = "usv_fleet/Docking-v0"
OFFSET = [OWN.index(f) for f in ("dock.port_dx", "dock.port_dy", "dock.port_dpsi")]  # m, m, rad in B
SPEED = [OWN.index(f) for f in ("u", "v", "r")]  # m/s, m/s, rad/s
SHAPE = (3, 3)  # per axis X, Y, N: [gain on the offset, gain on the speed, constant]
SETS = ("sim.t_max=45.0",)  # Docking-v0's attempt, for `fleet run`


def act(gains: np.ndarray, observation: np.ndarray) -> np.ndarray:
    """The linear policy: the wrench (N, N, N·m) of an observation of Docking-v0."""
    return gains[:, 0] * observation[OFFSET] + gains[:, 1] * observation[SPEED] + gains[:, 2]


def episode(env: gymnasium.Env, gains: np.ndarray) -> tuple[float, bool]:
    """(the return, whether it docked) of one episode: the scenario's own seed, what `fleet run` plays."""
    obs, _ = env.reset(seed=1)
    total, docked, done = 0.0, False, False
    while not done:
        obs, reward, terminated, truncated, info = env.step(act(gains, obs))
        total += reward
        docked = docked or info["terms"]["latch"] > 0
        done = terminated or truncated
    return total, docked


def train(iterations: int, population: int, elite: int, seed: int) -> tuple[np.ndarray, list[dict]]:
    """The cross-entropy method: the mean gains after ``iterations``, and the learning curve."""
    env = gymnasium.make(ENV, action="wrench")
    rng = np.random.default_rng(seed)
    mean, std = np.zeros(SHAPE), np.full(SHAPE, 3.0)
    curve = []
    for it in range(iterations + 1):
        mean_return, docked = episode(env, mean)
        row = {"iteration": it, "mean_policy": mean_return, "docked": docked, "best_draw": None}
        curve.append(row)
        if it == iterations:
            break
        draws = mean + std * rng.standard_normal((population, *SHAPE))
        returns = np.array([episode(env, g)[0] for g in draws])
        best = draws[np.argsort(returns)[-elite:]]
        mean, std = best.mean(axis=0), best.std(axis=0) + 0.05  # a floor keeps it searching
        row["best_draw"] = float(returns.max())
        print(f"iteration {it:2d}: mean policy {mean_return:8.2f}, best of {population} {returns.max():8.2f}"
              f"{'  (the mean policy docks)' if docked else ''}", flush=True)
    env.close()
    return mean, curve


def write_policy(path: Path, gains: np.ndarray, iterations: int) -> None:
    rows = ",\n    ".join("[" + ", ".join(repr(float(g)) for g in row) + "]" for row in gains)
    path.write_text(f'''"""A docking policy for usv_fleet/Docking-v0 (action "wrench"), trained by examples/train_docking.py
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


def plot(path: Path, curve: list[dict]) -> None:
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
        ax.plot(*zip(*docked), "k*", markersize=10, label="mean policy docked")
    ax.set_yscale("symlog", linthresh=10.0)
    ax.set_xlabel("iteration")
    ax.set_ylabel("episode return")
    ax.set_title("Docking-v0: cross-entropy method, linear wrench policy")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def truths(path: Path) -> list[tuple[str, bytes]]:
    return [(m.topic.split("/", 2)[2], m.data) for m in read_log(path).messages if m.topic.endswith("/truth")]


def main(out: Path, iterations: int, population: int, elite: int, seed: int) -> None:
    out.mkdir(parents=True, exist_ok=True)
    gains, curve = train(iterations, population, elite, seed)
    write_policy(out / "docking_policy.py", gains, iterations)
    with open(out / "learning.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, ["iteration", "mean_policy", "docked", "best_draw"])
        writer.writeheader()
        writer.writerows(curve)
    plot(out / "learning.png", curve)
    log = out / "episode.mcap"
    log.unlink(missing_ok=True)
    env = gymnasium.make(ENV, action="wrench", record=str(log))
    print(f"trained: return {curve[0]['mean_policy']:.2f} -> {episode(env, gains)[0]:.2f}; "
          f"wrote {out / 'docking_policy.py'}, {out / 'learning.png'}, {log}")
    env.close()
    command = [sys.executable, "-m", "fleet", "run", "paper-docking-current", *(f"--set={s}" for s in SETS),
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
    ap.add_argument("--out", type=Path, default=Path("runs/cem"))
    ap.add_argument("--iterations", type=int, default=40)
    ap.add_argument("--population", type=int, default=16)
    ap.add_argument("--elite", type=int, default=4)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    main(args.out, args.iterations, args.population, args.elite, args.seed)

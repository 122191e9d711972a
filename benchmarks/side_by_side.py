"""The speed benchmarks on two trees, alternated: an earlier tree (a second worktree) and this one.

Each command runs from its own tree's folder with ``PYTHONPATH`` set to that tree. Both are needed:
``python -m fleet`` puts the working folder first on the path, so ``fleet run`` (and the world and
agents it starts) runs the tree it is started from, whatever ``PYTHONPATH`` says; the in-process
benchmarks import from ``PYTHONPATH``. The benchmark scripts themselves are this tree's.

    git worktree add /tmp/before <commit>
    python benchmarks/side_by_side.py /tmp/before --repeat 3

Prints each run's figures under its tree's name, before then now, ``--repeat`` times.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[1]
SCRIPTS = HERE / "benchmarks"


def run_in(tree: Path, args: list[str], tail: int) -> str:
    """The last ``tail`` lines of what ``args`` prints, run from ``tree`` with ``tree`` on the path."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run(args, cwd=tree, env=env, capture_output=True, text=True)
    if out.returncode != 0 and not out.stdout.strip():
        return f"failed ({out.returncode}): {out.stderr.strip().splitlines()[-1] if out.stderr.strip() else ''}"
    return "\n".join(out.stdout.rstrip().splitlines()[-tail:])


def whole_command(tree: Path, runs: Path) -> str:
    """Wall time of ``fleet run paper-mission`` (start-up and summary included)."""
    t0 = time.monotonic()
    subprocess.run([sys.executable, "-m", "fleet", "run", "paper-mission", "--no-progress", "--json", "--runs",
                    str(runs)], cwd=tree, env={**os.environ, "PYTHONPATH": str(tree)}, capture_output=True)
    return f"{time.monotonic() - t0:.2f} s"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before", type=Path, help="the earlier tree (a worktree of this repository)")
    ap.add_argument("--repeat", type=int, default=3, help="alternations of every benchmark")
    ap.add_argument("--sizes", type=int, nargs="+", default=[32, 64], help="fleet sizes for world_tick and fleet_scale")
    ap.add_argument("--t-max", type=float, default=30.0, help="simulated seconds of each fleet_scale run")
    args = ap.parse_args()
    trees = {"before": args.before.resolve(), "now": HERE}
    for tree in trees.values():
        if not (tree / "fleet" / "__init__.py").is_file():
            ap.error(f"{tree} is not a tree of this repository (no fleet/__init__.py)")
    sizes = [str(n) for n in args.sizes]
    benchmarks = {
        "world's own work per tick (ms)": ([sys.executable, str(SCRIPTS / "world_tick.py"), "--sizes", *sizes,
                                            "--ticks", "30", "--repeat", "3"], len(sizes)),
        "fleets of processes": ([sys.executable, str(SCRIPTS / "fleet_scale.py"), "--sizes", *sizes,
                                 "--t-max", f"{args.t_max:g}", "--no-inprocess"], len(sizes) + 1),
        "the mission's lockstep": ([sys.executable, str(SCRIPTS / "fleet_scale.py"), "--sizes", "--scenario",
                                    "paper-mission", "--no-inprocess"], 2),
    }
    with tempfile.TemporaryDirectory() as tmp:
        for tree in trees.values():  # compile each tree's controllers before anything is timed
            whole_command(tree, Path(tmp))
        for title, (command, tail) in benchmarks.items():
            print(f"== {title}", flush=True)
            for _ in range(args.repeat):
                for name, tree in trees.items():
                    print(f"-- {name}\n{run_in(tree, command, tail)}", flush=True)
        print("== fleet run paper-mission, the whole command (wall time)", flush=True)
        for _ in range(args.repeat):
            print("  ".join(f"{name} {whole_command(tree, Path(tmp))}" for name, tree in trees.items()), flush=True)


if __name__ == "__main__":
    main()

"""Runs started together on the default port: ROUNDS rounds of RUNS `fleet run` at the same instant.

Each run is paper-formation cut to 21 s (the line forms at 19.8 s, so the goal is met and the run
exits 0) with no ``--port``: its world binds 7447, or, when another world holds it, a free port of
its own, and the launcher starts the agents where its world listens. Prints each round's exit
statuses, complete logs and ports, then the totals.

    python benchmarks/concurrent_runs.py [--rounds 8] [--runs 4]
"""

from __future__ import annotations

import argparse
import re
import subprocess
import sys
import tempfile
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from fleet.logs import read_log
from fleet.protocol import Event
from fleet.scenario import builtin_text

T_MAX = 21.0  # s simulated


def complete(log: Path) -> bool:
    """The log exists, is not truncated and holds the world's run_finished."""
    if not log.exists():
        return False
    contents = read_log(log)
    return not contents.truncated and any(ev.kind == "run_finished" for _, _, ev in contents.decoded(Event))


def one_round(scenario: Path, runs: Path, round_no: int, n: int) -> list[tuple[int, bool, str]]:
    """(exit status, complete log, port) of each of ``n`` runs started at the same instant."""
    start = threading.Barrier(n)

    def run(i: int) -> tuple[int, bool, str]:
        name = f"race-{round_no}-{i}"
        start.wait()
        proc = subprocess.run([sys.executable, "-m", "fleet", "run", str(scenario), "--no-progress",
                               "--runs", str(runs), "--run", name], capture_output=True, text=True)
        port = re.search(r"world on tcp/[0-9.]+:([0-9]+)", proc.stderr)
        return proc.returncode, complete(runs / f"{name}.mcap"), port.group(1) if port else "-"

    with ThreadPoolExecutor(n) as pool:
        return list(pool.map(run, range(n)))


def main(rounds: int, n: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        scenario = Path(tmp) / "short.toml"
        scenario.write_text(builtin_text("paper-formation").replace("t_max = 60.0", f"t_max = {T_MAX}"))
        results = []
        for r in range(rounds):
            t0 = time.perf_counter()
            got = one_round(scenario, Path(tmp) / "runs", r, n)
            results += got
            print(f"round {r + 1}: exit {[c for c, _, _ in got]}, complete logs {sum(ok for _, ok, _ in got)}/{n}, "
                  f"ports {[p for _, _, p in got]}, {time.perf_counter() - t0:.1f} s", flush=True)
    print(f"{len(results)} runs: {sum(c == 0 for c, _, _ in results)} exited 0, "
          f"{sum(ok for _, ok, _ in results)} complete logs")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=8)
    parser.add_argument("--runs", type=int, default=4)
    args = parser.parse_args()
    main(args.rounds, args.runs)

"""Sweep speed: the same short runs one after another in this process, and on a local pool.

Twelve runs of paper-formation from seeded random starts (sim.t_max = 10 s) are timed both ways,
three times, interleaved (one after another, pool, one after another, …); prints the median runs
per minute of each and their ratio. The pool's time includes starting its worker processes, as a
sweep pays it.

    python benchmarks/sweep_speed.py [--runs 12] [--repeats 3] [--jobs 2]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from fleet.run.sweep import parse_set, plan
from fleet.run.sweep_runner import code_version, run_one, run_sweep
from fleet.scenario import builtin_text

DRAWN_STARTS = 'vessel=[{id="A"},{id="B"},{id="C"},{id="D"}]'


def main(runs: int, repeats: int, jobs: int) -> None:
    sets = ["sim.t_max=10.0", DRAWN_STARTS, f"seed=1..{runs}"]
    specs = plan(builtin_text("paper-formation"), [parse_set(s) for s in sets], code_version())
    one_by_one, pooled = [], []
    for repeat in range(1, repeats + 1):
        started = time.perf_counter()
        for spec in specs:
            run_one(spec.toml, spec.run)
        one_by_one.append(60.0 * runs / (time.perf_counter() - started))
        with tempfile.TemporaryDirectory() as folder:  # an empty cache: every run runs
            started = time.perf_counter()
            result = run_sweep(specs, Path(folder), jobs=jobs)
            pooled.append(60.0 * runs / (time.perf_counter() - started))
        assert result.executed == runs and not any(r["error"] for r in result.rows)
        print(f"repeat {repeat}: one after another {one_by_one[-1]:6.1f} runs/min, "
              f"pool of {jobs} {pooled[-1]:6.1f} runs/min")
    a, b = statistics.median(one_by_one), statistics.median(pooled)
    print(f"median of {repeats}: one after another {a:.1f} runs/min, pool of {jobs} {b:.1f} runs/min, "
          f"ratio {b / a:.2f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=12, help="runs per timing")
    parser.add_argument("--repeats", type=int, default=3, help="timings of each way, interleaved")
    parser.add_argument("--jobs", type=int, default=2, help="worker processes of the pool")
    args = parser.parse_args()
    main(args.runs, args.repeats, args.jobs)

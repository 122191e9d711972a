"""The controller's solve time in the paper's mission, default against `--solver ipopt`, same conditions.

Runs `paper-mission` in process (the same shells, no network: every solve sees the same machine)
with the default controller (sqp, compiled, one real-time iteration) and with ipopt, interpreted and
compiled, and prints the median and p99 of the recorded ``status.solve_ms``, the ratios, and the
simulated/wall speed of each run.

    python benchmarks/mission_solve.py
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from fleet.protocol import Status, decode
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.run.loading import load

VARIANTS = {  # the paper brain's controller parameters, as --set overrides
    "sqp compiled, 1 iteration (default)": (),
    "ipopt, interpreted (the paper's)": ('brain_params.controller.solver="ipopt"', "brain_params.controller.compiled=false"),
    "ipopt, compiled": ('brain_params.controller.solver="ipopt"',),
}


def main() -> None:
    rows = {}
    for name, sets in VARIANTS.items():
        sc = load("paper-mission", sets=sets).scenario
        sink = MemorySink()
        t0 = time.perf_counter()
        result = run_inprocess(sc, sink=sink)
        wall = time.perf_counter() - t0
        solve = [decode(p, Status).solve_ms for k, p, _ in sink.messages if k.endswith("/status")]
        rows[name] = (statistics.median(solve), float(np.percentile(solve, 99)), len(solve), result.t / wall)
    default = rows["sqp compiled, 1 iteration (default)"][0]
    print(f"{'controller':38} {'solves':>7} {'median ms':>10} {'p99 ms':>8} {'median/default':>15} {'speed ×':>8}")
    for name, (median, p99, n, speed) in rows.items():
        print(f"{name:38} {n:7d} {median:10.3f} {p99:8.3f} {median / default:14.1f}x {speed:8.1f}")


if __name__ == "__main__":
    main()

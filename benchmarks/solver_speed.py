"""ipopt (the paper's solver) against sqpmethod + qrqp on the paper's docking problem, side by side.

Runs the closed loop of `paper-docking-combined`'s attempt 1 and 2 (pure controller + true model,
no processes) with each solver, interleaving repetitions so both see the same machine load, and
prints the median solve time, the p99, their ratio and the largest closed-loop difference.

    python benchmarks/solver_speed.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from fleet.model import VesselParams, rk4_step
from vessel_agent.ilmpc import IlcMemory, Ilmpc, TrackingProblem

TRUE = VesselParams()
DT, STEPS = 0.2, 225
TAU_D = [0.0, -4.1, -0.0375]  # the calibrated current + wind of paper-docking-combined


def _line(t: float) -> np.ndarray:
    s = min(t / 40.0, 1.0)
    return np.array([2.0 * s, 1.0 - s, 0.0])


def closed_loop(solver: str) -> tuple[list[float], np.ndarray]:
    problem = TrackingProblem(params=TRUE.with_overrides(Xu=0.1), output_offset=(0.0, 0.04, 0.0))
    mpc = Ilmpc(problem, solver)
    memory = IlcMemory(STEPS)
    times, states = [], []
    for k in range(2):
        X = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
        for n in range(STEPS):
            memory.record(n, np.array(X[:3]) - _line(n * DT))
            y_ref = np.array([_line((n + i) * DT) for i in range(1, 11)])
            t0 = time.perf_counter()
            sol = mpc.solve(np.array(X), y_ref, memory.window(n + 1, 10) if k else None)
            times.append((time.perf_counter() - t0) * 1e3)
            for _ in range(10):
                X = rk4_step(X, list(sol.thrust), TAU_D, TRUE, DT / 10)
            states.append(X)
        memory.finish_attempt()
    return times, np.array(states)


def main(repeat: int) -> None:
    times: dict[str, list[float]] = {"ipopt": [], "sqp": []}
    states = {}
    for _ in range(repeat):
        for solver in times:  # interleaved: both see the same load
            t, s = closed_loop(solver)
            times[solver] += t
            states[solver] = s
    print(f"{'solver':8} {'solves':>7} {'median ms':>10} {'p99 ms':>8}")
    for solver, t in times.items():
        print(f"{solver:8} {len(t):7d} {statistics.median(t):10.3f} {np.percentile(t, 99):8.3f}")
    ratio = statistics.median(times["ipopt"]) / statistics.median(times["sqp"])
    diff = np.abs(states["ipopt"][:, :2] - states["sqp"][:, :2]).max()
    print(f"median ratio ipopt/sqp: {ratio:.2f}x; largest closed-loop position difference: {diff * 1e3:.4f} mm")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="repetitions of each closed loop")
    main(parser.parse_args().repeat)

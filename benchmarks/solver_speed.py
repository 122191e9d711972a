"""ipopt (the paper's solver) against sqpmethod + qrqp, interpreted and compiled, side by side.

Runs the closed loop of `paper-docking-combined`'s attempt 1 and 2 (pure controller + true model,
no processes) with each solver, interleaving repetitions so all see the same machine load, and
prints the median solve time, the p99, the ratios to ipopt and the largest closed-loop difference
from ipopt (the fully converged reference). The compiled solvers are built once (cached on disk).

    python benchmarks/solver_speed.py [--repeat 3]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from fleet.model import VesselParams, rk4_step
from fleet.scenario import builtin_text, parse_scenario
from vessel_agent.ilmpc import IlcMemory, Ilmpc, TrackingProblem
from fleet.brains import fleet_brains
from vessel_agent.paper import tracking_problem

TRUE = VesselParams()
DT, STEPS = 0.2, 225
TAU_D = [0.0, -4.1, -0.0375]  # the calibrated current + wind of paper-docking-combined


def _line(t: float) -> np.ndarray:
    s = min(t / 40.0, 1.0)
    return np.array([2.0 * s, 1.0 - s, 0.0])


# name → (solver, compiled, SQP iterations per step); the last row is what the agents run by default
SOLVERS = {"ipopt": ("ipopt", False, 50), "ipopt compiled": ("ipopt", True, 50), "sqp": ("sqp", False, 50),
           "sqp compiled": ("sqp", True, 50), "sqp compiled 1 it": ("sqp", True, 1)}


def problem(iterations: int) -> TrackingProblem:
    """Vessel A's problem in paper-docking-mismatch (Xu = 0.1, a 4 cm output offset), as its scenario
    builds it, with ``iterations`` SQP iterations per step."""
    text = builtin_text("paper-docking-mismatch") + f"\n[brain_params.controller]\nsqp_iterations = {iterations}\n"
    sc = parse_scenario(text)
    return tracking_problem(fleet_brains(sc)["A"].context(sc, "A"))


def closed_loop(name: str) -> tuple[list[float], np.ndarray]:
    solver, compiled, iterations = SOLVERS[name]
    mpc = Ilmpc(problem(iterations), solver, compiled=compiled)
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
    for name, (solver, compiled, _) in SOLVERS.items():
        if compiled:
            Ilmpc(problem(1), solver, compiled=True)  # build (or load) it before timing
    times: dict[str, list[float]] = {name: [] for name in SOLVERS}
    states = {}
    for _ in range(repeat):
        for name in times:  # interleaved: all see the same load
            t, s = closed_loop(name)
            times[name] += t
            states[name] = s
    base = statistics.median(times["ipopt"])
    print(f"{'solver':18} {'solves':>7} {'median ms':>10} {'p99 ms':>8} {'ipopt/this':>11} {'vs ipopt mm':>12}")
    for name, t in times.items():
        diff = np.abs(states["ipopt"][:, :2] - states[name][:, :2]).max()
        print(f"{name:18} {len(t):7d} {statistics.median(t):10.3f} {np.percentile(t, 99):8.3f} "
              f"{base / statistics.median(t):10.2f}x {diff * 1e3:12.4f}")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="repetitions of each closed loop")
    main(parser.parse_args().repeat)

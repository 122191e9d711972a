"""The ILMPC core (paper eq. 26–30) in a pure closed loop: controller, true model, no processes."""

from __future__ import annotations

import numpy as np
import pytest

from fleet.model import VesselParams, rk4_step
from fleet.scenario import parse_scenario
from fleet.brains import fleet_brains
from vessel_agent.ilmpc import IlcMemory, Ilmpc, TrackingProblem
from vessel_agent.paper import tracking_problem

TRUE = VesselParams()
DT, STEPS = 0.2, 225  # 40 s of line + 5 s held at the port


def problem(vessel: str = "", iterations: int = 50) -> TrackingProblem:
    """The controller's problem of vessel A of the paper's fixed-dock case, as its scenario builds it
    (``vessel``: more keys of its [[vessel]] table), with the SQP run to convergence by default."""
    sc = parse_scenario(f"""
name = "dock"
[brain_params.controller]
sqp_iterations = {iterations}
[docking]
port = [2.0, 0.0, 0.0]
[[vessel]]
id = "A"
pose = [0.0, 1.0, 0.0]
{vessel}
""")
    return tracking_problem(fleet_brains(sc)["A"].context(sc, "A"))


def _line(t: float) -> np.ndarray:
    """The paper's reference: (0, 1) → (2, 0) reached at t = 40 s, heading 0."""
    s = min(t / 40.0, 1.0)
    return np.array([2.0 * s, 1.0 - s, 0.0])


def closed_loop(problem: TrackingProblem, solver: str, attempts: int, tau_d=(0.0, 0.0, 0.0), ilc=True):
    """Errors (attempts, STEPS, 3) and states of repeated attempts from the line's origin."""
    mpc = Ilmpc(problem, solver, compiled=False)
    memory = IlcMemory(STEPS)
    errors, states = [], []
    for k in range(attempts):
        X = [0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
        err, xs = [], []
        for n in range(STEPS):
            e = np.array(X[:3]) - _line(n * DT)
            memory.record(n, e)
            err.append(e)
            xs.append(list(X))
            y_ref = np.array([_line((n + i) * DT) for i in range(1, problem.Np + 1)])
            sol = mpc.solve(np.array(X), y_ref, memory.window(n + 1, problem.Np) if ilc and k else None)
            assert sol.ok
            for _ in range(10):
                X = rk4_step(X, list(sol.thrust), list(tau_d), TRUE, DT / 10)
        memory.finish_attempt()
        errors.append(err)
        states.append(xs)
    return np.array(errors), np.array(states)


def _steady(errors: np.ndarray) -> np.ndarray:
    """max |error| per attempt over 5 s … 38 s (the steady part of the line)."""
    return np.abs(errors[:, 25:190]).max(axis=1)


MISMATCH = problem("prediction_model = { Xu = 0.1, output_offset = [0.0, 0.04, 0.0] }")
EXACT = problem()


def test_plain_mpc_with_an_exact_model_tracks_the_line():
    errors, _ = closed_loop(EXACT, "sqp", 1)
    assert _steady(errors)[0, :2].max() < 1e-3


@pytest.mark.parametrize("problem, tau_d, axis", [
    (MISMATCH, (0.0, 0.0, 0.0), 1),
    (EXACT, (0.0, -4.1, -0.0375), 1),
])
def test_ilc_removes_the_repeatable_error_across_attempts(problem, tau_d, axis):
    errors, _ = closed_loop(problem, "sqp", 3, tau_d)
    steady = _steady(errors)[:, axis]
    assert steady[0] > 0.03  # attempt 1: plain MPC keeps a steady offset of several cm
    assert steady[1] < 0.1 * steady[0]
    assert steady[2] <= steady[1] + 2e-4


def test_without_the_ilc_term_the_error_repeats():
    errors, _ = closed_loop(MISMATCH, "sqp", 2, ilc=False)
    np.testing.assert_allclose(errors[1], errors[0], atol=1e-9)


@pytest.mark.slow  # runs longer than 2 s
def test_ipopt_and_sqp_give_the_same_closed_loop_within_1_mm():
    _, a = closed_loop(MISMATCH, "ipopt", 2)
    _, b = closed_loop(MISMATCH, "sqp", 2)
    assert np.abs(a[..., :2] - b[..., :2]).max() < 1e-3


@pytest.mark.slow  # runs longer than 2 s
def test_thrust_stays_within_bounds_far_from_the_reference():
    mpc = Ilmpc(EXACT, "sqp", compiled=False)
    y_ref = np.tile([50.0, -30.0, 1.0], (10, 1))
    sol = mpc.solve(np.zeros(6), y_ref)
    assert np.all(np.abs(sol.thrust) <= TRUE.thrust_max + 1e-9)
    assert np.isclose(np.abs(sol.thrust).max(), TRUE.thrust_max, atol=1e-6)  # saturated


def test_ilc_memory_sums_attempts_and_holds_the_last_step():
    m = IlcMemory(3)
    for _ in range(2):
        for n in range(3):
            m.record(n, np.array([n + 1.0, 0.0, 0.0]))
        m.finish_attempt()
    np.testing.assert_allclose(m.errors_P[:, 0], [2.0, 4.0, 6.0])
    np.testing.assert_allclose(m.window(2, 3)[:, 0], [6.0, 6.0, 6.0])
    assert m.attempts == 2


def test_unknown_solver_is_rejected():
    with pytest.raises(ValueError, match="unknown solver"):
        Ilmpc(EXACT, "simplex", compiled=False)

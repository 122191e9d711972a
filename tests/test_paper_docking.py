"""The paper's docking table (its Fig. 10–15) reproduced by the built-in scenarios.

Attempt-1 errors must lie within a factor of 2 of the paper's figures (the disturbance magnitudes
are calibrated, see the scenario files); attempt 1 is not captured; attempt 2 errors are at most
20 % of attempt 1's and it is captured.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from fleet.protocol import Event, Truth, decode, parse_key
from tests.conftest import summary_of

# (scenario, {figure: paper value}); figures: x and y in m, psi in degrees
PAPER = [
    ("paper-docking-mismatch", {"x": 0.005, "y": 0.036}),
    ("paper-docking-current", {"y": 0.053, "psi": 0.085}),
    ("paper-docking-combined", {"x": 0.0043, "y": 0.089, "psi": 0.1}),
]

pytestmark = pytest.mark.slow  # each in-process run of a paper case takes 2–4 s


def _figure(row, name: str) -> float:
    return {"x": row.max_err_x, "y": row.max_err_y, "psi": row.max_err_psi_deg}[name]


@pytest.mark.parametrize("name, paper", PAPER)
def test_attempt_one_matches_the_paper_within_a_factor_of_two(inprocess_run, name, paper):
    sc, messages = inprocess_run(name)
    first = summary_of(sc, messages).attempts[0]
    for fig, value in paper.items():
        ours = _figure(first, fig)
        assert value / 2 <= ours <= value * 2, f"{name} attempt 1 {fig}: {ours:.4g} vs paper {value}"
    assert not first.captured


@pytest.mark.parametrize("name, paper", PAPER)
def test_attempt_two_learns_the_repeatable_error(inprocess_run, name, paper):
    sc, messages = inprocess_run(name)
    rows = summary_of(sc, messages).attempts
    assert [r.attempt for r in rows] == [1, 2, 3]
    first, second = rows[0], rows[1]
    for fig in paper:  # the errors the case produces (the others are a fraction of a millimetre)
        assert _figure(second, fig) <= 0.2 * _figure(first, fig), fig
    assert second.captured
    assert second.port_error <= sc.docking.capture.position


def test_combined_step_in_attempt_three_is_visible_and_recovered_within_5_s(inprocess_run):
    sc, messages = inprocess_run("paper-docking-combined")
    dt = sc.sim.dt_control
    events = [decode(p, Event) for k, p, _ in messages if k.endswith("/events")]
    starts = {int(e.detail["attempt"]): e.t for e in events if e.kind == "attempt_started"}
    step = [e for e in events if e.kind == "disturbance"]
    assert len(step) == 1 and math.isclose(step[0].t - starts[3], 25.0, abs_tol=dt)
    t_step = step[0].t
    # lateral error against the recorded reference, around the step
    from fleet.protocol import Status

    ref = {decode(p, Status).tick: decode(p, Status).ref for k, p, _ in messages if k.endswith("A/status")}
    y = {decode(p, Truth).tick: decode(p, Truth).state[1] for k, p, _ in messages if k.endswith("A/truth")}
    n0 = round(t_step / dt)
    err = np.array([abs(y[n] - ref[n][1]) for n in range(n0 - 5, n0 + 60)])
    before, after = err[:5], err[5:]
    assert before.max() < 0.005  # attempt 3 tracks well before the step
    assert after.max() > 0.08  # the 10 cm step is visible
    recovered = np.nonzero(after < 0.01)[0]
    assert recovered.size and recovered[0] * dt <= 5.0, "not back within 1 cm of the line in 5 s"
    assert np.all(after[recovered[0]:] < 0.01)


def test_the_calibrated_current_pushes_sideways_in_the_body_frame(inprocess_run):
    sc, messages = inprocess_run("paper-docking-current")
    tau = [decode(p, Truth).tau_d for k, p, _ in messages if parse_key(k) and k.endswith("/truth")]
    np.testing.assert_allclose(tau[0][:2], [0.0, -4.1], atol=1e-12)  # body-frame sway force at ψ = 0


@pytest.mark.slow  # six in-process runs
@pytest.mark.parametrize("name", ["paper-docking-mismatch", "paper-docking-current", "paper-docking-combined"])
def test_the_compiled_real_time_iteration_stays_within_1_mm_of_the_converged_solver(name):
    from fleet.run.inprocess import MemorySink, run_inprocess
    from fleet.protocol import Truth, decode
    from fleet.run.loading import load

    def positions(*sets: str) -> np.ndarray:
        sc = load(name, sets=sets).scenario
        sink = MemorySink()
        run_inprocess(sc, sink=sink)
        return np.array([decode(p, Truth).state[:2] for k, p, _ in sink.messages if k.endswith("/truth")])

    default = positions()  # compiled, one SQP iteration per step
    converged = positions("brain_params.controller.sqp_iterations=50", "brain_params.controller.compiled=false")
    assert default.shape == converged.shape
    assert np.abs(default - converged).max() < 1e-3

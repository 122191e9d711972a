"""The line formation from relative sensing (paper §3, Fig. 6–9), in-process runs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from fleet.protocol import Truth, decode, parse_key
from fleet.run.studies import random_formation, random_formation_study, run_summary, straight_line
from tests.conftest import summary_of
from vessel_agent.paper_params import PaperParams

pytestmark = pytest.mark.slow  # each in-process run of a paper case takes 2–4 s


def _positions(messages) -> dict[str, np.ndarray]:
    """vessel → (ticks, 2) true positions."""
    out: dict[str, list] = {}
    for k, p, _ in messages:
        info = parse_key(k)
        if info is not None and info.msg_type is Truth:
            out.setdefault(info.vessel, []).append(decode(p, Truth).state[:2])
    return {v: np.array(xy) for v, xy in out.items()}


def _distance(pos, a, b) -> np.ndarray:
    return np.hypot(*(pos[a] - pos[b]).T)


def _slot_errors(sc, pos) -> np.ndarray:
    return np.array([np.hypot(*(pos[v][-1] - np.array(sc.slot(v)))) for v in sc.ids])


def test_without_apf_b_and_c_come_closer_than_the_safe_distance(inprocess_run):
    sc, messages = inprocess_run("paper-formation-noapf")
    pos = _positions(messages)
    below = np.nonzero(_distance(pos, "B", "C") < sc.formation.safe_distance)[0]
    assert below.size >= 5
    assert np.all(np.diff(below) == 1), "one contiguous span"
    assert np.all(_slot_errors(sc, pos) < sc.formation.tolerance)


def test_with_apf_every_pair_keeps_the_safe_distance(inprocess_run):
    sc, messages = inprocess_run("paper-formation")
    pos = _positions(messages)
    for a, b in itertools.combinations(sc.ids, 2):
        assert _distance(pos, a, b).min() >= sc.formation.safe_distance, (a, b)
    s = summary_of(sc, messages)
    assert s.near_misses == 0 and s.collisions == 0
    assert s.time_to_formation is not None and s.time_to_formation < 40.0
    assert np.all(_slot_errors(sc, pos) < sc.formation.tolerance)


def test_with_apf_c_swerves_around_b(inprocess_run):
    """While B is within Q*, C's course turns away from the course the PDE alone would sail."""
    sc, messages = inprocess_run("paper-formation")
    apf, plain = _positions(messages), _positions(inprocess_run("paper-formation-noapf")[1])
    v_apf, v_plain = np.diff(apf["C"], axis=0), np.diff(plain["C"], axis=0)
    close = _distance(apf, "B", "C")[:-1] < PaperParams().formation.Q_star
    assert close.any()
    cos = np.sum(v_apf * v_plain, axis=1) / (np.hypot(*v_apf.T) * np.hypot(*v_plain.T) + 1e-12)
    turn_deg = np.degrees(np.arccos(np.clip(cos[close], -1.0, 1.0)))
    assert turn_deg.max() > 30.0


@pytest.mark.slow
def test_twenty_random_starts_never_collide():
    outcomes = random_formation_study(range(1, 21))
    assert [o.collisions for o in outcomes] == [0] * 20
    assert all(o.time_to_formation is not None for o in outcomes)
    kept = sum(o.min_distance >= 1.0 for o in outcomes)
    assert kept >= 15  # measured: 18 of 20 with the paper's gains (benchmarks/formation_study.py)


@pytest.mark.slow
@pytest.mark.parametrize("seed", [17, 18])
def test_separation_constraint_keeps_what_the_paper_gains_lose(seed):
    plain, _ = run_summary(random_formation(seed))
    guarded, _ = run_summary(random_formation(seed, extra="[brain_params.controller]\nseparation = true"))
    assert plain.min_distance < 1.0  # these starts break the safe distance with the paper's gains
    assert guarded.min_distance >= 1.0 and guarded.collisions == 0


@pytest.mark.slow
def test_sixteen_vessels_converge_without_oscillation():
    sc = straight_line(16, t_max=120.0)
    s, messages = run_summary(sc)
    pos = _positions(messages)
    # followers start 1.5 m off the line: their offset must decay without crossing the line
    offsets = np.array([pos[v][:, 1] - 2.0 for v in sc.ids[1:-1]])
    assert np.all(offsets > -0.05), "a follower overshot the line"
    assert np.all(np.abs(offsets[:, -1]) < sc.formation.tolerance)
    assert s.time_to_formation is not None


@pytest.mark.slow  # an in-process run of 60 s
def test_a_diverged_controller_step_starts_again_instead_of_sending_nan():
    """Seed 46 with the separation constraint: one real-time iteration diverges to NaN mid-run; the
    controller solves again from the measured state, and the run completes without a collision."""
    s, _ = run_summary(random_formation(46, extra="[brain_params.controller]\nseparation = true\n"))
    assert s.ok and s.collisions == 0

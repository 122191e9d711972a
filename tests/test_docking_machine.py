"""Unit tests of the docking state machine and reference segments (vessel_agent.docking, paper §4, Fig. 16)."""

from __future__ import annotations

import numpy as np
import pytest

from fleet.geometry import Pose
from vessel_agent.docking import (
    DockingRules,
    DockingState,
    Observed,
    Segment,
    mark_formed,
    readiness,
    segment_at_speed,
    start_state,
    step_docking,
)

RULES = DockingRules(attempt_ticks=225, max_attempts=3, repeat_after_capture=False,
                     min_hold_ticks=10, max_hold_ticks=150)
REHEARSAL = DockingRules(attempt_ticks=225, max_attempts=3, repeat_after_capture=True,
                         min_hold_ticks=10, max_hold_ticks=150)


def obs(tick: int, line_formed=False, host_ready=False, settled=0, latched=False) -> Observed:
    return Observed(tick=tick, line_formed=line_formed, host_ready=host_ready, settled_ticks=settled, latched=latched)


S = DockingState

TRANSITIONS = [
    # (id, state, observed, rules, expected state, expected events)
    ("forming-waits", S("forming", 0, 0), obs(5), RULES, S("forming", 0, 0), []),
    ("formed-waits-for-line", S("formed", 0, 3), obs(50, host_ready=True), RULES, S("formed", 0, 3), []),
    ("formed-waits-for-host", S("formed", 0, 3), obs(50, line_formed=True), RULES, S("formed", 0, 3), []),
    ("formed-to-approach", S("formed", 0, 3), obs(50, line_formed=True, host_ready=True), RULES,
     S("approach", 0, 50), []),
    ("forming-to-approach", S("forming", 0, 0), obs(8, line_formed=True, host_ready=True), RULES,
     S("approach", 0, 8), []),
    ("approach-not-settled", S("approach", 0, 50), obs(80, settled=9), RULES, S("approach", 0, 50), []),
    ("approach-settled", S("approach", 0, 50), obs(80, settled=10), RULES, S("docking", 1, 80), ["attempt_started"]),
    ("approach-hold-timeout", S("approach", 0, 50), obs(200, settled=0), RULES, S("docking", 1, 200),
     ["attempt_started"]),
    ("approach-before-timeout", S("approach", 0, 50), obs(199, settled=0), RULES, S("approach", 0, 50), []),
    ("docking-in-progress", S("docking", 1, 100), obs(324), RULES, S("docking", 1, 100), []),
    ("docking-latched", S("docking", 1, 100), obs(150, latched=True), RULES, S("docked", 1, 150), []),
    ("docking-attempt-failed", S("docking", 1, 100), obs(325), RULES, S("returning", 1, 325), ["attempt_failed"]),
    ("docking-attempt-2-failed", S("docking", 2, 100), obs(325), RULES, S("returning", 2, 325), ["attempt_failed"]),
    ("returning-not-settled", S("returning", 1, 325), obs(340, settled=3), RULES, S("returning", 1, 325), []),
    ("returning-to-attempt-2", S("returning", 1, 325), obs(340, settled=10), RULES, S("docking", 2, 340),
     ["attempt_started"]),
    ("returning-timeout", S("returning", 2, 325), obs(475), RULES, S("docking", 3, 475), ["attempt_started"]),
    ("last-attempt-failed", S("docking", 3, 100), obs(325), RULES, S("abandoned", 3, 325),
     ["attempt_failed", "docking_abandoned"]),
    ("last-attempt-latched-late", S("docking", 3, 100), obs(325, latched=True), RULES, S("docked", 3, 325), []),
    ("rehearsal-latched-keeps-docking", S("docking", 1, 100), obs(150, latched=True), REHEARSAL,
     S("docking", 1, 100), []),
    ("rehearsal-latched-at-end-returns", S("docking", 1, 100), obs(325, latched=True), REHEARSAL,
     S("returning", 1, 325), []),
    ("rehearsal-unlatched-at-end-fails", S("docking", 2, 100), obs(325), REHEARSAL, S("returning", 2, 325),
     ["attempt_failed"]),
    ("rehearsal-last-latched-docked", S("docking", 3, 100), obs(325, latched=True), REHEARSAL,
     S("docked", 3, 325), []),
    ("rehearsal-last-unlatched-abandoned", S("docking", 3, 100), obs(325), REHEARSAL, S("abandoned", 3, 325),
     ["attempt_failed", "docking_abandoned"]),
    ("docked-is-final", S("docked", 2, 10), obs(900, True, True, 50, False), RULES, S("docked", 2, 10), []),
    ("abandoned-is-final", S("abandoned", 3, 10), obs(900, True, True, 50, True), RULES, S("abandoned", 3, 10), []),
]


@pytest.mark.parametrize("state, observed, rules, expected, events", [t[1:] for t in TRANSITIONS],
                         ids=[t[0] for t in TRANSITIONS])
def test_transition_table(state, observed, rules, expected, events):
    assert step_docking(state, observed, rules) == (expected, events)


def run(rules: DockingRules, latch_at: dict[int, int], settled_after: int = 10, ticks: int = 2000):
    """Drive the machine from 'formed' with the line formed; latched from tick ``latch_at[attempt]`` of an attempt.

    Returns the final state and the (tick, event) list.
    """
    s, log = mark_formed(start_state("mission"), 0), []
    for tick in range(1, ticks):
        in_phase = tick - s.since_tick
        latched = s.phase == "docking" and s.attempt in latch_at and in_phase >= latch_at[s.attempt]
        settled = in_phase if s.phase in ("approach", "returning") and in_phase >= settled_after else 0
        s, events = step_docking(s, obs(tick, True, True, settled, latched), rules)
        log += [(tick, e) for e in events]
        if s.phase in ("docked", "abandoned"):
            break
    return s, log


def kinds(log) -> list[str]:
    return [e for _, e in log]


def test_latch_in_attempt_2_after_one_failure():
    s, log = run(RULES, latch_at={2: 100})
    assert (s.phase, s.attempt) == ("docked", 2)
    assert kinds(log) == ["attempt_started", "attempt_failed", "attempt_started"]


def test_every_attempt_fails_then_abandoned():
    s, log = run(RULES, latch_at={})
    assert (s.phase, s.attempt) == ("abandoned", 3)
    assert kinds(log) == ["attempt_started", "attempt_failed"] * 3 + ["docking_abandoned"]
    starts = [t for t, e in log if e == "attempt_started"]
    fails = [t for t, e in log if e == "attempt_failed"]
    assert [f - s for s, f in zip(starts, fails)] == [RULES.attempt_ticks] * 3


def test_repeat_after_capture_runs_every_attempt_and_ends_docked():
    # latched early in every attempt: no attempt_failed, each attempt runs its full length
    s, log = run(REHEARSAL, latch_at={1: 50, 2: 50, 3: 50})
    assert (s.phase, s.attempt) == ("docked", 3)
    assert kinds(log) == ["attempt_started"] * 3
    starts = [t for t, e in log if e == "attempt_started"]
    assert s.since_tick - starts[-1] == REHEARSAL.attempt_ticks


def test_repeat_after_capture_failure_in_the_middle():
    s, log = run(REHEARSAL, latch_at={1: 50, 3: 50})
    assert (s.phase, s.attempt) == ("docked", 3)
    assert kinds(log) == ["attempt_started", "attempt_started", "attempt_failed", "attempt_started"]


@pytest.mark.parametrize("kind, expected", [("fixed_dock", S("docking", 1, 0)), ("mission", S("forming", 0, 0)),
                                            ("formation", S("forming", 0, 0))])
def test_start_state(kind, expected):
    assert start_state(kind) == expected


def test_mark_formed_only_from_forming():
    assert mark_formed(S("forming", 0, 0), 7) == S("formed", 0, 7)
    assert mark_formed(S("docking", 2, 3), 7) == S("docking", 2, 3)


# --- reference segments -----------------------------------------------------------------------------

LINE = Segment(Pose(0.0, 1.0, 0.3), Pose(2.0, 0.0, -0.1), 40.0)  # the paper's docking line, 40 s


@pytest.mark.parametrize(
    "t, ref",
    [
        (-5.0, [0.0, 1.0, -0.1]),  # before the start: at the start; heading is always the end heading
        (0.0, [0.0, 1.0, -0.1]),
        (10.0, [0.5, 0.75, -0.1]),
        (20.0, [1.0, 0.5, -0.1]),
        (30.0, [1.5, 0.25, -0.1]),
        (40.0, [2.0, 0.0, -0.1]),
        (45.0, [2.0, 0.0, -0.1]),  # held at the end
        (1e6, [2.0, 0.0, -0.1]),
    ],
)
def test_segment_interpolates_then_holds(t, ref):
    np.testing.assert_allclose(LINE.at(t), ref, atol=1e-12)


def test_zero_length_segment_is_at_its_end():
    np.testing.assert_allclose(Segment(Pose(0.0, 0.0, 0.0), Pose(1.0, 2.0, 0.5), 0.0).at(0.0), [1.0, 2.0, 0.5])


@pytest.mark.parametrize("start, end, speed, duration", [
    (Pose(0.0, 0.0, 0.0), Pose(3.0, 4.0, 0.0), 0.5, 10.0),
    (Pose(1.0, 1.0, 0.0), Pose(1.0, -2.0, 1.0), 0.3, 10.0),
    (Pose(1.0, 1.0, 0.0), Pose(1.0, 1.0, 1.0), 0.3, 1e-9),  # no distance: a minimal duration, not 0
])
def test_segment_at_speed(start, end, speed, duration):
    seg = segment_at_speed(start, end, speed)
    np.testing.assert_allclose(seg.duration, duration, rtol=1e-12)
    np.testing.assert_allclose(seg.at(seg.duration), [end.x, end.y, end.psi], atol=1e-12)


# -- readiness: what the radio announcements tell a docking vessel ------------------------------

FLEET = ["A", "B", "C", "D"]


@pytest.mark.parametrize("phase, was_formed, announced, formed", [
    ("formed", False, {"A": "formed", "B": "formed", "D": "formed"}, True),
    ("formed", False, {"A": "formed", "B": "forming", "D": "formed"}, False),  # B not in its slot yet
    ("formed", False, {"A": "formed", "D": "formed"}, False),  # B never heard
    ("forming", False, {"A": "formed", "B": "formed", "D": "formed"}, False),  # not in our own slot
    ("approach", True, {"A": "forming"}, True),  # once formed, the line stays formed
    ("formed", False, {"A": "docking", "B": "docked", "D": "formed"}, True),  # past forming counts
])
def test_readiness_line_formed(phase, was_formed, announced, formed):
    r = readiness("C", phase, was_formed, announced, FLEET, "D", host_is_anchor=True, fixed_dock=False)
    assert r.line_formed is formed


@pytest.mark.parametrize("host_phase, anchor, ready, abandoned", [
    ("formed", True, True, False),  # the anchor holds station
    ("formed", False, False, False),  # a host that docks itself must dock first
    ("docked", False, True, False),
    ("docking", False, False, False),
    (None, True, False, False),  # the host never heard from
    ("abandoned", False, False, True),
])
def test_readiness_host(host_phase, anchor, ready, abandoned):
    announced = {} if host_phase is None else {"B": host_phase}
    r = readiness("A", "formed", True, announced, FLEET, "B", host_is_anchor=anchor, fixed_dock=False)
    assert (r.host_ready, r.host_abandoned) == (ready, abandoned)


def test_readiness_of_a_fixed_dock_needs_nobody():
    r = readiness("A", "docking", False, {}, ["A"], None, host_is_anchor=False, fixed_dock=True)
    assert r.host_ready and not r.host_abandoned and r.line_formed  # a fleet of one is formed once out of forming


def test_the_rules_of_the_paper_timings_scale_the_hold_times_with_the_control_period():
    from vessel_agent.paper_params import DockingTimings

    d = DockingTimings()  # the paper brain's: 40 s + 5 s an attempt, holding 2–30 s
    rules = DockingRules.from_config(d, 0.2)
    assert (rules.attempt_ticks, rules.min_hold_ticks, rules.max_hold_ticks) == (225, 10, 150)
    assert DockingRules.from_config(d, 0.1).max_hold_ticks == 300  # the same 30 s

"""Unit tests of the formation law (paper eq. 16–23) in vessel_agent.guidance."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from vessel_agent.paper_params import FormationGains
from vessel_agent.guidance import (
    FormationLaw,
    formation_velocity,
    max_stable_gain,
    pde_velocity,
    repulsion,
    rotating_field,
)

T = 0.2  # s, control period of the paper


def make_law(n: int = 3, **changes) -> FormationLaw:
    return replace(FormationLaw.from_config(FormationGains(), n), **changes)


def line_slots_W(n: int, start=(0.0, 2.0), end=(10.0, 2.0)) -> np.ndarray:
    """w^d(α_i), i = 0 … n, of the straight line (the paper's w^d = 10α + 2j by default); (n+1, 2)."""
    alpha = np.arange(n + 1)[:, None] / n
    return np.asarray(start) + alpha * (np.asarray(end) - np.asarray(start))


def curved_slots_W(n: int) -> np.ndarray:
    """A desired shape with a non-zero second difference: w^d = 10α + j(2 + 3α²)."""
    alpha = np.arange(n + 1) / n
    return np.stack([10 * alpha, 2 + 3 * alpha**2], axis=1)


def cross_z(a, b) -> float:
    """z-component of the cross product of two 2-vectors."""
    return float(a[0] * b[1] - a[1] * b[0])


def follower_pde(law: FormationLaw, w_W: np.ndarray, wd_W: np.ndarray, i: int) -> np.ndarray:
    return pde_velocity(law, w_W[i - 1] - w_W[i], w_W[i + 1] - w_W[i], wd_W[i - 1] - wd_W[i], wd_W[i + 1] - wd_W[i])


# --- configuration --------------------------------------------------------------------------------


def test_from_config_takes_the_gains():
    cfg = FormationGains(k=0.05, theta_d_deg=30.0, max_speed=1.2, apf=False)
    law = FormationLaw.from_config(cfg, 5)
    assert (law.k, law.n, law.apf, law.max_speed) == (0.05, 5, False, 1.2)
    assert law.theta_d == pytest.approx(math.pi / 6)


@pytest.mark.parametrize(
    "changes, match",
    [({"n": 0}, "n must be at least 1"), ({"gain_scaling": "linear"}, "gain_scaling"), ({"max_speed": 0.0}, "positive")],
)
def test_invalid_law_is_refused(changes, match):
    with pytest.raises(ValueError, match=match):
        make_law(**changes)


@pytest.mark.parametrize(
    "n, gain_paper, gain_fleet",
    [(1, 0.07, 0.07), (2, 0.28, 0.28), (3, 0.63, 0.63), (7, 0.07 * 49, 0.63), (15, 0.07 * 225, 0.63)],
)
def test_gain_scaling(n, gain_paper, gain_fleet):
    # n = 3 is the paper's 4-vessel fleet: both scalings give the printed k/h².
    assert make_law(n, gain_scaling="paper").gain == pytest.approx(gain_paper)
    assert make_law(n, gain_scaling="fleet_size").gain == pytest.approx(gain_fleet)


@pytest.mark.parametrize("n, k_max", [(3, 1 / 3.6), (7, 1 / 19.6), (15, 1 / 90.0)])
def test_max_stable_gain(n, k_max):
    assert max_stable_gain(T, n) == pytest.approx(k_max)
    # the paper's k = 0.07 is within the bound for its own fleet only
    assert (0.07 < max_stable_gain(T, n)) == (n == 3)


@pytest.mark.parametrize("n", [1, 2, 3, 4, 8, 15, 31, 100])
def test_fleet_size_scaling_keeps_explicit_update_well_inside_bound(n):
    assert T * 4 * make_law(n, gain_scaling="fleet_size").gain <= 0.51  # far below 2


# --- eq. 18 -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("shape", [line_slots_W, curved_slots_W])
@pytest.mark.parametrize("offset_W", [(0.0, 0.0), (3.0, -5.0), (-40.0, 12.5)])
@pytest.mark.parametrize("n", [3, 7])
def test_pde_zero_on_desired_shape_and_its_translations(shape, offset_W, n):
    law = make_law(n)
    wd_W = shape(n)
    w_W = wd_W + np.asarray(offset_W)
    for i in range(1, n):
        np.testing.assert_allclose(follower_pde(law, w_W, wd_W, i), [0.0, 0.0], atol=1e-12)


@pytest.mark.parametrize("displacement_W", [(0.0, 0.5), (0.0, -2.0), (0.3, 0.4), (-1.0, 0.0)])
@pytest.mark.parametrize("i", [1, 2])
def test_pde_pulls_displaced_follower_back(displacement_W, i):
    law = make_law(3)
    wd_W = line_slots_W(3)
    w_W = wd_W.copy()
    w_W[i] += displacement_W
    v_W = follower_pde(law, w_W, wd_W, i)
    # both neighbours on the line: v = k/h² · (−2 d), straight back towards the slot
    np.testing.assert_allclose(v_W, -2 * law.gain * np.asarray(displacement_W), rtol=1e-12)


# --- eq. 19–21 --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "rel_W, expected_W",
    [
        ((1.0, 0.0), (-1 / 3, 0.0)),  # δ (1/1 − 1/1.5) / 1² = 1/3, away from m at +x
        ((0.0, -0.5), (0.0, (2 - 2 / 3) / 0.25)),  # (1/0.5 − 1/1.5) / 0.5² = 16/3, towards +y
        ((0.6, 0.8), (-0.2, -4 / 15)),  # D = 1: magnitude 1/3 along −(0.6, 0.8)
    ],
)
def test_repulsion_matches_eq20(rel_W, expected_W):
    np.testing.assert_allclose(repulsion(make_law(), [rel_W]), expected_W, rtol=1e-12)


@pytest.mark.parametrize("rel_W", [(0.3, 0.2), (-1.1, 0.4), (0.0, 1.2)])
def test_repulsion_is_symmetric_and_points_away(rel_W):
    law = make_law()
    F_on_i = repulsion(law, [rel_W])
    F_on_m = repulsion(law, [-np.asarray(rel_W)])
    np.testing.assert_allclose(F_on_i, -F_on_m, rtol=1e-12)
    assert np.dot(F_on_i, rel_W) < 0  # away from the other vessel
    assert abs(cross_z(F_on_i, rel_W)) < 1e-12 * np.linalg.norm(F_on_i)


@pytest.mark.parametrize("D", [1.5, 1.5000001, 2.0, 30.0])
def test_repulsion_zero_at_and_beyond_range(D):
    np.testing.assert_array_equal(repulsion(make_law(Q_star=1.5), [(0.0, D)]), [0.0, 0.0])


def test_repulsion_grows_as_distance_falls():
    law = make_law()
    distances = [1.49, 1.3, 1.0, 0.7, 0.4, 0.1]
    magnitudes = [np.linalg.norm(repulsion(law, [(D, 0.0)])) for D in distances]
    assert all(b > a for a, b in zip(magnitudes, magnitudes[1:]))


def test_repulsion_sums_vessels_within_range_only():
    law = make_law()
    others_W = [(1.0, 0.0), (0.0, 0.5), (5.0, 5.0)]
    expected = sum(repulsion(law, [r]) for r in others_W[:2])
    np.testing.assert_allclose(repulsion(law, others_W), expected, rtol=1e-12)
    np.testing.assert_array_equal(repulsion(law, []), [0.0, 0.0])


# --- eq. 22 -----------------------------------------------------------------------------------------


@pytest.mark.parametrize("theta_d_deg", [10.0, 45.0, 80.0])
@pytest.mark.parametrize("F_W", [(1.0, 0.0), (-0.2, 0.3), (0.0, -7.0)])
@pytest.mark.parametrize("k_d", [0.5, 2.0])
def test_rotating_field_turns_repulsion_by_theta_d(theta_d_deg, F_W, k_d):
    law = make_law(theta_d=math.radians(theta_d_deg), k_d=k_d)
    Fd_W = rotating_field(law, F_W)
    assert np.linalg.norm(Fd_W) == pytest.approx(k_d)
    turn = math.atan2(cross_z(F_W, Fd_W), np.dot(F_W, Fd_W))  # signed angle from F to F_d
    assert math.degrees(turn) == pytest.approx(theta_d_deg)


def test_rotating_field_zero_without_repulsion():
    np.testing.assert_array_equal(rotating_field(make_law(), (0.0, 0.0)), [0.0, 0.0])


# --- eq. 23, leaders, bound -------------------------------------------------------------------------


def test_follower_velocity_adds_apf_terms():
    law = make_law(max_speed=1e9)
    args = dict(rel_left_W=(-3.0, 0.2), rel_right_W=(3.5, 0.1), slot_rel_left_W=(-10 / 3, 0.0),
                slot_rel_right_W=(10 / 3, 0.0))
    others_W = [(-3.0, 0.2), (0.8, 0.6)]
    pde_W = pde_velocity(law, *args.values())
    F_W = repulsion(law, others_W)
    expected = pde_W + law.beta * F_W + law.gamma * rotating_field(law, F_W)
    got = formation_velocity(law, role="follower", rel_others_W=others_W, **args)
    np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert not np.allclose(got, pde_W)  # the APF terms are really there
    no_apf = formation_velocity(replace(law, apf=False), role="follower", rel_others_W=others_W, **args)
    np.testing.assert_allclose(no_apf, pde_W, rtol=1e-12)


@pytest.mark.parametrize("gain_scaling", ["paper", "fleet_size"])
def test_leader_pulls_back_to_its_slot_with_the_follower_gain(gain_scaling):
    law = make_law(15, gain_scaling=gain_scaling, max_speed=1e9, vessel_speed=1e9)
    v_W = formation_velocity(law, role="leader", rel_others_W=[], slot_error_W=(0.1, -0.05))
    np.testing.assert_allclose(v_W, law.gain * np.array([0.1, -0.05]), rtol=1e-12)
    pushed = formation_velocity(law, role="leader", rel_others_W=[(0.5, 0.0)], slot_error_W=(0.0, 0.0))
    assert pushed[0] < 0  # leaders avoid collisions too


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"role": "leader"}, "slot_error_W"),
        ({"role": "follower", "rel_left_W": (-1.0, 0.0)}, "a follower needs"),
        ({"role": "boss", "slot_error_W": (0.0, 0.0)}, "role must be"),
    ],
)
def test_formation_velocity_refuses_missing_inputs(kwargs, match):
    with pytest.raises(ValueError, match=match):
        formation_velocity(make_law(), rel_others_W=[], **kwargs)


def test_velocity_is_bounded_and_keeps_direction():
    """The formation term is bounded by max_speed first, the sum with avoidance by vessel_speed."""
    rng = np.random.default_rng(7)
    law = make_law(7, max_speed=0.6, vessel_speed=1.0)
    free = replace(law, max_speed=1e12, vessel_speed=1e12, apf=False)
    for _ in range(300):
        r = rng.normal(scale=3.0, size=(7, 2))
        kw = dict(rel_left_W=r[0], rel_right_W=r[1], slot_rel_left_W=r[2], slot_rel_right_W=r[3],
                  rel_others_W=[r[4] / 3, r[5] / 3], slot_error_W=r[6])
        for role in ("leader", "follower"):
            base_W = formation_velocity(free, role=role, **kw)
            formation_W = formation_velocity(replace(law, apf=False), role=role, **kw)
            speed = np.linalg.norm(base_W)
            expected_W = base_W if speed <= law.max_speed else base_W / speed * law.max_speed
            np.testing.assert_allclose(formation_W, expected_W, rtol=1e-9)
            F_W = repulsion(law, kw["rel_others_W"])
            total_W = expected_W + law.beta * F_W + law.gamma * rotating_field(law, F_W)
            if np.linalg.norm(total_W) > law.vessel_speed:
                total_W = total_W / np.linalg.norm(total_W) * law.vessel_speed
            v_W = formation_velocity(law, role=role, **kw)
            assert np.linalg.norm(v_W) <= law.vessel_speed * (1 + 1e-12)
            np.testing.assert_allclose(v_W, total_W, rtol=1e-9, atol=1e-15)


# --- stability of the explicit update ---------------------------------------------------------------


def simulate_line(law: FormationLaw, w0_W: np.ndarray, steps: int) -> np.ndarray:
    """w_i(t+T) = w_i + T v_i for the followers (eq. 18 only); leaders fixed. Error norms, (steps+1,)."""
    wd_W = line_slots_W(law.n)
    w_W = w0_W.copy()
    errors = [np.linalg.norm(w_W - wd_W)]
    for _ in range(steps):
        v_W = np.array([follower_pde(law, w_W, wd_W, i) for i in range(1, law.n)])
        w_W[1:-1] += T * v_W
        errors.append(np.linalg.norm(w_W - wd_W))
    return np.array(errors)


def perturbed_line(n: int, seed: int = 3, positive: bool = False) -> np.ndarray:
    rng = np.random.default_rng(seed)
    w_W = line_slots_W(n)
    d = rng.uniform(0.1 if positive else -1.0, 1.0, size=(n - 1, 2))
    w_W[1:-1] += d
    return w_W


def test_fleet_size_scaling_converges_monotonically_for_16_vessels():
    law = make_law(15, gain_scaling="fleet_size", apf=False)
    errors = simulate_line(law, perturbed_line(15), steps=2000)
    assert np.all(np.diff(errors) <= 0.0)
    assert errors[-1] < 1e-3


def test_fleet_size_scaling_does_not_overshoot():
    # from an error of one sign everywhere, no follower's error ever changes sign
    law = make_law(15, gain_scaling="fleet_size", apf=False)
    wd_W = line_slots_W(15)
    w_W = perturbed_line(15, positive=True)
    for _ in range(300):
        v_W = np.array([follower_pde(law, w_W, wd_W, i) for i in range(1, 15)])
        w_W[1:-1] += T * v_W
        assert np.all(w_W[1:-1] - wd_W[1:-1] > 0.0)


def test_paper_scaling_diverges_for_16_vessels():
    law = make_law(15, k=0.07, gain_scaling="paper", apf=False)
    errors = simulate_line(law, perturbed_line(15), steps=30)
    assert errors[-1] > 1e6 * errors[0]
    assert np.all(np.diff(errors[5:]) > 0.0)


@pytest.mark.parametrize("n", [3, 7, 15])
def test_paper_scaling_just_below_max_stable_gain_converges(n):
    law = make_law(n, k=0.99 * max_stable_gain(T, n), gain_scaling="paper", apf=False)
    errors = simulate_line(law, perturbed_line(n), steps=600)
    assert errors[-1] < 1e-3 * errors[0]


def test_paper_fleet_is_identical_under_both_scalings():
    w0_W = perturbed_line(3)
    paper = simulate_line(make_law(3, gain_scaling="paper", apf=False), w0_W, steps=50)
    fleet = simulate_line(make_law(3, gain_scaling="fleet_size", apf=False), w0_W, steps=50)
    np.testing.assert_array_equal(paper, fleet)

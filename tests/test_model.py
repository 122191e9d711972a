"""Unit tests of the vessel model (paper §2, eq. 1–8) in fleet.model."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from fleet.model import (
    VesselParams,
    body_force,
    body_to_world,
    rk4_step,
    steady_surge_speed,
    vessel_derivative,
    world_to_body,
    wrap_angle,
)

P = VesselParams()  # the paper's table


def simulate(X0, F, tau_d_B, t_end: float, dt: float = 0.01, p: VesselParams = P) -> np.ndarray:
    """State after t_end (s) of RK4 steps of dt with F and τ_d held."""
    X = list(X0)
    for _ in range(round(t_end / dt)):
        X = rk4_step(X, F, tau_d_B, p, dt)
    return np.asarray(X)


def derivative_reference(X, F, tau_d_B, p: VesselParams) -> np.ndarray:
    """Ẋ written out with matrices (eq. 1–8): η̇ = T(ψ)ν, ν̇ = M⁻¹(BF + τ_d − C(ν)ν − Dν)."""
    psi, u, v, r = X[2], X[3], X[4], X[5]
    T = np.array([[math.cos(psi), -math.sin(psi), 0.0], [math.sin(psi), math.cos(psi), 0.0], [0.0, 0.0, 1.0]])
    M = np.diag([p.m11, p.m22, p.m33])
    D = np.diag([p.Xu, p.Yv, p.Nr])
    B = np.array([[1, 1, 0, 0], [0, 0, 1, 1], [p.a / 2, -p.a / 2, p.b / 2, -p.b / 2]])
    nu = np.array([u, v, r])
    C_nu = np.array([-p.m22 * v * r, p.m11 * u * r, (p.m22 - p.m11) * u * v])
    nu_dot = np.linalg.solve(M, B @ np.asarray(F) + np.asarray(tau_d_B) - C_nu - D @ nu)
    return np.concatenate([T @ nu, nu_dot])


# --- B matrix (eq. 7–8) ---------------------------------------------------------------------------

@pytest.mark.parametrize(
    "F, tau_expected",
    [
        ([1.0, 0.0, 0.0, 0.0], [1.0, 0.0, P.a / 2]),  # left thruster: surge and a bow-left turn
        ([0.0, 1.0, 0.0, 0.0], [1.0, 0.0, -P.a / 2]),  # right thruster
        ([0.0, 0.0, 1.0, 0.0], [0.0, 1.0, P.b / 2]),  # front thruster
        ([0.0, 0.0, 0.0, 1.0], [0.0, 1.0, -P.b / 2]),  # rear thruster
        ([2.0, 2.0, 0.0, 0.0], [4.0, 0.0, 0.0]),  # equal surge thrust: no yaw moment
        ([3.0, -3.0, 0.0, 0.0], [0.0, 0.0, 3.0 * P.a]),  # pure differential: a/2 · 6
        ([0.0, 0.0, 1.5, -1.5], [0.0, 0.0, 1.5 * P.b]),  # opposed lateral thrusters
        ([6.0, 6.0, 6.0, 6.0], [12.0, 12.0, 0.0]),
        ([-1.0, 2.0, 0.5, -4.0], [1.0, -3.5, P.a / 2 * -3.0 + P.b / 2 * 4.5]),
    ],
)
def test_body_force_maps_thrust_with_half_spacing_arms(F, tau_expected):
    np.testing.assert_allclose(body_force(F, P), tau_expected, rtol=0, atol=1e-12)


def test_body_force_uses_the_vessels_spacings():
    p = P.with_overrides(a=1.0, b=2.0)
    np.testing.assert_allclose(body_force([1.0, 0.0, 1.0, 0.0], p), [1.0, 1.0, 0.5 + 1.0], atol=1e-12)


# --- the derivative -------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "X, F, tau_d",
    [
        ([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
        ([1.0, -2.0, 0.3, 0.5, -0.2, 0.1], [1.0, 2.0, -0.5, 0.7], [0.1, -0.3, 0.02]),
        ([5.0, 5.0, -2.5, -0.4, 0.3, -0.6], [-6.0, 6.0, 6.0, -6.0], [0.0, -4.1, -0.0375]),
        ([0.0, 0.0, math.pi, 1.2, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0]),
    ],
)
def test_derivative_matches_the_matrix_form_of_the_paper(X, F, tau_d):
    np.testing.assert_allclose(vessel_derivative(X, F, tau_d, P), derivative_reference(X, F, tau_d, P),
                               rtol=1e-12, atol=1e-12)


def test_derivative_kinematics_rotate_body_velocity_into_world():
    # heading π/2, moving forward at 1 m/s: over ground the vessel goes +y in W
    xdot = vessel_derivative([0.0, 0.0, math.pi / 2, 1.0, 0.0, 0.0], [0.0] * 4, [0.0] * 3, P)
    np.testing.assert_allclose(xdot[:3], [0.0, 1.0, 0.0], atol=1e-12)


def test_casadi_symbols_give_the_same_derivative_as_floats():
    X, F, tau = ca.SX.sym("X", 6), ca.SX.sym("F", 4), ca.SX.sym("tau", 3)
    expr = ca.vertcat(*vessel_derivative(X, F, tau, P, ca.cos, ca.sin))
    f = ca.Function("f", [X, F, tau], [expr])
    rng = np.random.default_rng(7)
    for _ in range(20):
        x = rng.uniform(-3, 3, 6)
        u = rng.uniform(-6, 6, 4)
        d = rng.uniform(-1, 1, 3)
        np.testing.assert_allclose(np.asarray(f(x, u, d)).ravel(), vessel_derivative(list(x), list(u), list(d), P),
                                   rtol=1e-12, atol=1e-12)


def test_casadi_symbols_give_the_same_rk4_step_as_floats():
    X, F, tau = ca.SX.sym("X", 6), ca.SX.sym("F", 4), ca.SX.sym("tau", 3)
    step = ca.Function("step", [X, F, tau], [ca.vertcat(*rk4_step(ca.vertsplit(X), ca.vertsplit(F),
                                                                     ca.vertsplit(tau), P, 0.2, ca.cos, ca.sin))])
    x, u, d = [0.5, -1.0, 2.0, 0.4, -0.1, 0.3], [2.0, -1.0, 0.5, 0.0], [0.0, -0.5, 0.01]
    np.testing.assert_allclose(np.asarray(step(x, u, d)).ravel(), rk4_step(x, u, d, P, 0.2), rtol=1e-12, atol=1e-12)


# --- responses --------------------------------------------------------------------------------------

@pytest.mark.parametrize("f", [0.5, 2.0, 6.0, -3.0])
def test_steady_surge_speed_under_equal_thrust_is_thrust_over_damping(f):
    F = [f, f, 0.0, 0.0]
    # time constant m11/Xu ≈ 2.16 s: 60 s is ~28 time constants
    X = simulate([0.0] * 6, F, [0.0] * 3, t_end=60.0, dt=0.05)
    np.testing.assert_allclose(X[3], 2 * f / P.Xu, rtol=1e-9)
    np.testing.assert_allclose(X[3], steady_surge_speed(F, P), rtol=1e-9)
    np.testing.assert_allclose(X[[1, 2, 4, 5]], 0.0, atol=1e-12)  # straight along the x axis of W


@pytest.mark.parametrize(
    "index, damping, mass",
    [(3, P.Xu, P.m11), (4, P.Yv, P.m22), (5, P.Nr, P.m33)],
    ids=["surge", "sway", "yaw"],
)
@pytest.mark.parametrize("t_end", [1.0, 4.0])
def test_free_decay_is_exponential(index, damping, mass, t_end):
    # one velocity component alone keeps C(ν)ν = 0, so each axis decays with its own D/M
    X0 = [0.0] * 6
    X0[index] = 0.8
    X = simulate(X0, [0.0] * 4, [0.0] * 3, t_end=t_end, dt=0.01)
    np.testing.assert_allclose(X[index], 0.8 * math.exp(-damping / mass * t_end), rtol=1e-9)
    others = [k for k in (3, 4, 5) if k != index]
    np.testing.assert_allclose(X[others], 0.0, atol=1e-15)


@pytest.mark.parametrize("df", [1.0, -2.0, 4.0])
def test_differential_thrust_turns_at_the_damped_yaw_rate(df):
    # f1 = −f2: no surge force; N = a/2 (f1 − f2) = a·df drives r to a·df / Nr (time constant m33/Nr ≈ 1.65 s)
    F = [df, -df, 0.0, 0.0]
    X = simulate([0.0] * 6, F, [0.0] * 3, t_end=50.0, dt=0.02)
    np.testing.assert_allclose(X[5], P.a * df / P.Nr, rtol=1e-9)
    np.testing.assert_allclose(X[[0, 1, 3, 4]], 0.0, atol=1e-12)  # turns on the spot
    assert math.copysign(1.0, X[5]) == math.copysign(1.0, df)  # f1 > f2 turns to port (ψ grows)


def test_differential_thrust_on_top_of_surge_yaws_towards_the_weaker_side():
    X = simulate([0.0] * 6, [3.0, 1.0, 0.0, 0.0], [0.0] * 3, t_end=1.0)
    assert X[5] > 0.05 and X[2] > 0.0
    X = simulate([0.0] * 6, [1.0, 3.0, 0.0, 0.0], [0.0] * 3, t_end=1.0)
    assert X[5] < -0.05 and X[2] < 0.0


def test_rk4_is_fourth_order():
    X0, F = [0.0, 0.0, 0.2, 0.5, 0.1, 0.2], [2.0, 1.0, 0.5, -0.5]
    exact = simulate(X0, F, [0.0] * 3, t_end=2.0, dt=0.001)
    e1 = np.abs(simulate(X0, F, [0.0] * 3, t_end=2.0, dt=0.1) - exact).max()
    e2 = np.abs(simulate(X0, F, [0.0] * 3, t_end=2.0, dt=0.05) - exact).max()
    assert 12.0 < e1 / e2 < 20.0  # 2⁴ = 16


# --- frames and angles ------------------------------------------------------------------------------

@pytest.mark.parametrize(
    "d_W, psi, d_B",
    [
        ((1.0, 0.0), 0.0, (1.0, 0.0)),
        ((1.0, 0.0), math.pi / 2, (0.0, -1.0)),  # east is to starboard when heading north
        ((0.0, 1.0), math.pi / 2, (1.0, 0.0)),  # north is ahead
        ((1.0, 1.0), math.pi / 4, (math.sqrt(2), 0.0)),
        ((2.0, -1.0), math.pi, (-2.0, 1.0)),
    ],
)
def test_world_to_body_rotates_by_minus_heading(d_W, psi, d_B):
    np.testing.assert_allclose(world_to_body(*d_W, psi), d_B, atol=1e-12)
    np.testing.assert_allclose(body_to_world(*d_B, psi), d_W, atol=1e-12)


@pytest.mark.parametrize("psi", [-3.0, -1.0, 0.0, 0.7, 2.5, 7.0])
@pytest.mark.parametrize("d", [(1.0, 0.0), (0.3, -2.0), (-4.0, 5.0)])
def test_body_to_world_inverts_world_to_body(psi, d):
    np.testing.assert_allclose(body_to_world(*world_to_body(*d, psi), psi), d, atol=1e-12)
    np.testing.assert_allclose(world_to_body(*body_to_world(*d, psi), psi), d, atol=1e-12)
    np.testing.assert_allclose(math.hypot(*world_to_body(*d, psi)), math.hypot(*d), rtol=1e-12)


@pytest.mark.parametrize(
    "angle, wrapped",
    [
        (0.0, 0.0),
        (1.0, 1.0),
        (-1.0, -1.0),
        (math.pi, -math.pi),  # [−π, π): π maps to −π
        (-math.pi, -math.pi),
        (3 * math.pi / 2, -math.pi / 2),
        (-3 * math.pi / 2, math.pi / 2),
        (2 * math.pi + 0.25, 0.25),
        (-20 * math.pi - 0.25, -0.25),
    ],
)
def test_wrap_angle_table(angle, wrapped):
    np.testing.assert_allclose(wrap_angle(angle), wrapped, atol=1e-9)


def test_wrap_angle_range_and_equivalence():
    for a in np.linspace(-50.0, 50.0, 2001):
        w = wrap_angle(float(a))
        assert -math.pi <= w < math.pi
        np.testing.assert_allclose([math.cos(w), math.sin(w)], [math.cos(a), math.sin(a)], atol=1e-12)


def test_wrap_angle_never_returns_plus_pi():
    assert wrap_angle(math.nextafter(-math.pi, -math.inf)) < math.pi  # the float just below −π

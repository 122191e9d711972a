"""The USV model of the paper, §2 (eq. 1–8, 28): one definition for the world and the controller.

State X = [x, y, ψ, u, v, r]: η = [x, y, ψ] in the inertial (world) frame W, in m and rad;
ν = [u, v, r] in the body frame B, in m/s and rad/s. Input F = [f1, f2, f3, f4] in N
(left, right, front, rear thrusters). τ_d = [X, Y, N] is the disturbance in B, in N and N·m.

`vessel_derivative` is written against a tiny math namespace so that the same lines serve
floats/numpy (the world's RK4) and CasADi symbols (the NMPC's prediction model).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Callable, Sequence

import numpy as np


@dataclass(frozen=True)
class VesselParams:
    """Rigid-body and hydrodynamic parameters (paper table, §5)."""

    a: float = 0.45  # m, transverse thruster spacing (hull width)
    b: float = 0.9  # m, longitudinal thruster spacing (hull length)
    m11: float = 12.982  # kg, surge mass incl. added mass
    m22: float = 33.318  # kg, sway mass incl. added mass
    m33: float = 1.273  # kg·m², yaw inertia incl. added inertia
    Xu: float = 6.012  # N·s/m, linear surge damping
    Yv: float = 7.112  # N·s/m, linear sway damping
    Nr: float = 0.771  # N·m·s/rad, linear yaw damping
    thrust_max: float = 6.0  # N, bound on each |f_i|

    def with_overrides(self, **changes: float) -> "VesselParams":
        return replace(self, **changes)


# The fields of VesselParams the dynamics read (thrust_max only bounds the controller's inputs).
MODEL_FIELDS = ("a", "b", "m11", "m22", "m33", "Xu", "Yv", "Nr")


def body_force(F: Sequence[Any], p: VesselParams) -> list[Any]:
    """τ = B F (eq. 7–8): thrusts in N → [X, Y, N] in the body frame."""
    f1, f2, f3, f4 = F[0], F[1], F[2], F[3]
    return [f1 + f2, f3 + f4, p.a / 2 * (f1 - f2) + p.b / 2 * (f3 - f4)]


def allocate(tau_B: Sequence[float], p: VesselParams) -> tuple[list[float], bool]:
    """The thrusts that give the body wrench τ = [X, Y, N] (N, N, N·m) by eq. 7–8, saturated.

    The inverse of :func:`body_force`: f1 + f2 = X, f3 + f4 = Y, and N split between the two pairs
    by the least-squares (minimum-norm) solution of a/2 (f1 − f2) + b/2 (f3 − f4) = N. When a
    thrust would exceed ±thrust_max, all four are scaled down together, so the wrench keeps its
    direction. Returns ([f1, f2, f3, f4] in N, whether it was saturated).
    """
    X, Y, N = float(tau_B[0]), float(tau_B[1]), float(tau_B[2])
    ha, hb = p.a / 2, p.b / 2
    d = N / (ha * ha + hb * hb)  # f1 − f2 = ha·d, f3 − f4 = hb·d
    F = [(X + ha * d) / 2, (X - ha * d) / 2, (Y + hb * d) / 2, (Y - hb * d) / 2]
    peak = max(abs(f) for f in F)
    if peak <= p.thrust_max:
        return F, False
    scale = p.thrust_max / peak
    return [f * scale for f in F], True


def vessel_derivative(
    X: Sequence[Any],
    F: Sequence[Any],
    tau_d_B: Sequence[Any],
    p: VesselParams,
    cos: Callable[[Any], Any] = math.cos,
    sin: Callable[[Any], Any] = math.sin,
) -> list[Any]:
    """Ẋ = f(X, F) of eq. 1–2 with the disturbance of eq. 28.

    Returns the six components of Ẋ as a list (floats, or CasADi expressions when X, F are symbols).
    """
    psi, u, v, r = X[2], X[3], X[4], X[5]
    tau = body_force(F, p)
    # η̇ = T(ψ) ν (eq. 1, 3)
    x_dot = cos(psi) * u - sin(psi) * v
    y_dot = sin(psi) * u + cos(psi) * v
    # M ν̇ = τ + τ_d − C(ν) ν − D ν (eq. 2, 4–6, 28); C(ν)ν = [−m22 v r, m11 u r, (m22 − m11) u v]
    u_dot = (tau[0] + tau_d_B[0] + p.m22 * v * r - p.Xu * u) / p.m11
    v_dot = (tau[1] + tau_d_B[1] - p.m11 * u * r - p.Yv * v) / p.m22
    r_dot = (tau[2] + tau_d_B[2] - (p.m22 - p.m11) * u * v - p.Nr * r) / p.m33
    return [x_dot, y_dot, r, u_dot, v_dot, r_dot]


def rk4_step(
    X: Sequence[Any],
    F: Sequence[Any],
    tau_d_B: Sequence[Any],
    p: VesselParams,
    dt: float,
    cos: Callable[[Any], Any] = math.cos,
    sin: Callable[[Any], Any] = math.sin,
) -> list[Any]:
    """One classical Runge–Kutta step of length dt (s) with F and τ_d held."""

    def f(state: Sequence[Any]) -> list[Any]:
        return vessel_derivative(state, F, tau_d_B, p, cos, sin)

    k1 = f(X)
    k2 = f([xi + dt / 2 * ki for xi, ki in zip(X, k1)])
    k3 = f([xi + dt / 2 * ki for xi, ki in zip(X, k2)])
    k4 = f([xi + dt * ki for xi, ki in zip(X, k3)])
    return [xi + dt / 6 * (a + 2 * b + 2 * c + d) for xi, a, b, c, d in zip(X, k1, k2, k3, k4)]


def steady_surge_speed(F: Sequence[float], p: VesselParams) -> float:
    """Surge speed (m/s) reached under constant f1, f2 with no sway or yaw: (f1 + f2) / Xu."""
    return (F[0] + F[1]) / p.Xu


def wrap_angle(angle: float) -> float:
    """Angle (rad) wrapped to [−π, π)."""
    wrapped = (angle + math.pi) % (2 * math.pi) - math.pi
    return wrapped if wrapped < math.pi else -math.pi  # rounding can land exactly on +π


def wrap_angles(angle: np.ndarray) -> np.ndarray:
    """:func:`wrap_angle` elementwise: to [−π, π), the same floats."""
    wrapped = np.remainder(angle + math.pi, 2 * math.pi) - math.pi
    return np.where(wrapped < math.pi, wrapped, -math.pi)


def world_to_body(dx_W: float, dy_W: float, psi: float) -> tuple[float, float]:
    """Rotate a world-frame vector into the body frame of a vessel with heading ψ (rad)."""
    c, s = math.cos(psi), math.sin(psi)
    return c * dx_W + s * dy_W, -s * dx_W + c * dy_W


def body_to_world(dx_B: float, dy_B: float, psi: float) -> tuple[float, float]:
    """Rotate a body-frame vector of a vessel with heading ψ (rad) into the world frame."""
    c, s = math.cos(psi), math.sin(psi)
    return c * dx_B - s * dy_B, s * dx_B + c * dy_B

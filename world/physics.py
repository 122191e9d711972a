"""True dynamics of every vessel, including latched units (pure numerics).

A latched unit is integrated as one rigid body in its root vessel's body frame (the root is the
vessel at the end of the latch chain, e.g. the anchor). Its generalised force is the sum of every
member's thrust and disturbance, moved to the root frame with its moment arm; its inertia and
damping are the members' diagonal terms summed, with the parallel-axis share of each member in yaw
(m22·ox² + m11·oy² and Yv·ox² + Xu·oy²). Off-diagonal couplings from the members' offsets are
neglected: the model is meant for the slow manoeuvres of a docked line, not for fast turns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from fleet.geometry import Pose, compose
from fleet.model import VesselParams, body_force, body_to_world, rk4_step, world_to_body


@dataclass(frozen=True)
class Member:
    """A vessel rigidly attached to a unit's root, at ``offset_R`` (its pose in the root frame)."""

    vessel: str
    offset_R: Pose


def unit_params(p: VesselParams, members: list[Member]) -> VesselParams:
    """Diagonal rigid-body parameters of a unit of identical hulls (the root is at offset 0)."""
    m11 = m22 = m33 = Xu = Yv = Nr = 0.0
    for m in members:
        ox, oy = m.offset_R.x, m.offset_R.y
        m11 += p.m11
        m22 += p.m22
        m33 += p.m33 + p.m22 * ox**2 + p.m11 * oy**2
        Xu += p.Xu
        Yv += p.Yv
        Nr += p.Nr + p.Yv * ox**2 + p.Xu * oy**2
    return p.with_overrides(m11=m11, m22=m22, m33=m33, Xu=Xu, Yv=Yv, Nr=Nr)


def member_wrench_R(p: VesselParams, m: Member, thrust: list[float], tau_d_B: list[float]) -> list[float]:
    """A member's thrust and disturbance as [X, Y, N] in the root frame, about the root's centre."""
    X, Y, N = (a + b for a, b in zip(body_force(thrust, p), tau_d_B))
    Xr, Yr = body_to_world(X, Y, m.offset_R.psi)
    return [Xr, Yr, N + m.offset_R.x * Yr - m.offset_R.y * Xr]


def integrate_unit(
    p: VesselParams,
    root_state: list[float],
    members: list[Member],
    thrusts: dict[str, list[float]],
    tau_d: dict[str, list[float]],
    dt: float,
    substeps: int,
) -> list[float]:
    """Root state after dt (s) of RK4 sub-steps; a lone vessel is a unit of one member."""
    if len(members) == 1:
        v = members[0].vessel
        state = root_state
        for _ in range(substeps):
            state = rk4_step(state, thrusts[v], tau_d[v], p, dt / substeps)
        return state
    pu = unit_params(p, members)
    wrench = [0.0, 0.0, 0.0]
    for m in members:
        wrench = [a + b for a, b in zip(wrench, member_wrench_R(p, m, thrusts[m.vessel], tau_d[m.vessel]))]
    state = root_state
    for _ in range(substeps):
        state = rk4_step(state, [0.0, 0.0, 0.0, 0.0], wrench, pu, dt / substeps)
    return state


def member_state(root_state: list[float], m: Member) -> list[float]:
    """A member's state [x, y, ψ, u, v, r] from its unit root's state."""
    x, y, psi, u, v, r = root_state
    pose = compose(Pose(x, y, psi), m.offset_R)
    # velocity of the member's centre in the root frame: ν + r × o
    u_R, v_R = u - r * m.offset_R.y, v + r * m.offset_R.x
    u_m, v_m = world_to_body(u_R, v_R, m.offset_R.psi)
    return [pose.x, pose.y, pose.psi, u_m, v_m, r]


def speed_W(state: list[float]) -> tuple[float, float]:
    """Velocity over ground in W (m/s) of a state."""
    return body_to_world(state[3], state[4], state[2])


def heading_error(a: float, b: float) -> float:
    return abs(math.remainder(a - b, 2 * math.pi))

"""True dynamics of every vessel, including latched units (pure numerics).

A latched unit is integrated as one rigid body in its root vessel's body frame (the root is the
vessel at the end of the latch chain, e.g. the anchor). Its generalised force is the sum of every
member's thrust and disturbance, moved to the root frame with its moment arm; its inertia and
damping are the members' diagonal terms summed, with the parallel-axis share of each member in yaw
(m22·ox² + m11·oy² and Yv·ox² + Xu·oy²). Off-diagonal couplings from the members' offsets are
neglected: the model is meant for the slow manoeuvres of a docked line, not for fast turns.
"""

from __future__ import annotations

import functools
import math
import threading
from dataclasses import dataclass

import casadi as ca
import numpy as np

from fleet.geometry import Pose, compose
from fleet.model import MODEL_FIELDS, VesselParams, body_force, body_to_world, rk4_step, world_to_body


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


@functools.lru_cache(maxsize=None)
def _period(dt: float, substeps: int) -> ca.Function:
    """(X, F, τ_d, model) → X after dt (s) of ``substeps`` RK4 steps of fleet/model.py with F and
    τ_d held, as a CasADi function: built from :func:`fleet.model.rk4_step` on symbols, it performs
    the same floating-point operations in the same order as the Python on floats (so the same
    numbers, bit for bit), in one call instead of hundreds of interpreted ones."""
    x, f, tau, q = ca.SX.sym("x", 6), ca.SX.sym("f", 4), ca.SX.sym("tau", 3), ca.SX.sym("p", len(MODEL_FIELDS))
    p = VesselParams(**dict(zip(MODEL_FIELDS, ca.vertsplit(q))))
    state = ca.vertsplit(x)
    for _ in range(substeps):
        state = rk4_step(state, ca.vertsplit(f), ca.vertsplit(tau), p, dt / substeps, ca.cos, ca.sin)
    return ca.Function("period", [x, f, tau, q], [ca.vertcat(*state)])


class _Period:
    """:func:`_period` for n vessels at once, evaluated in place on arrays (CasADi's function
    buffer: no conversion of the arrays at each call)."""

    def __init__(self, dt: float, substeps: int, n: int) -> None:
        fn = _period(dt, substeps).map("period_n", "serial", n, [3], [])  # the model is not repeated
        # A 6 × n CasADi matrix is stored column by column: the rows of an (n, 6) array in order.
        self.states, self.thrusts, self.tau_d = np.zeros((n, 6)), np.zeros((n, 4)), np.zeros((n, 3))
        self.model, self.out = np.zeros(len(MODEL_FIELDS)), np.zeros((n, 6))
        self._buffer, self.evaluate = fn.buffer()
        for i, a in enumerate((self.states, self.thrusts, self.tau_d, self.model)):
            self._buffer.set_arg(i, memoryview(a))
        self._buffer.set_res(0, memoryview(self.out))


# A study may run worlds in several threads of one process: each thread has its own evaluators
# (their arrays are written in place), and they are built one at a time, because CasADi's building
# of functions (and the cache of :func:`_period`) is shared by the threads and not thread-safe.
_building = threading.Lock()
_per_thread = threading.local()


def _period_of(dt: float, substeps: int, n: int) -> _Period:
    """This thread's evaluator for n vessels (its arrays are its own)."""
    periods = getattr(_per_thread, "periods", None)
    if periods is None:
        periods = _per_thread.periods = {}
    f = periods.get((dt, substeps, n))
    if f is None:
        with _building:
            f = periods[dt, substeps, n] = _Period(dt, substeps, n)
    return f


def integrate(p: VesselParams, states: np.ndarray, thrusts: np.ndarray, tau_d: np.ndarray, dt: float,
              substeps: int) -> np.ndarray:
    """The states (n, 6) of n vessels of parameters ``p`` after dt (s) of ``substeps`` RK4 steps,
    from states (n, 6) under thrusts (n, 4) and disturbances (n, 3) held over dt."""
    f = _period_of(dt, substeps, len(states))
    f.states[:], f.thrusts[:], f.tau_d[:] = states, thrusts, tau_d
    f.model[:] = [getattr(p, k) for k in MODEL_FIELDS]
    f.evaluate()
    return f.out.copy()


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
        return _one(p, root_state, thrusts[v], tau_d[v], dt, substeps)
    pu = unit_params(p, members)
    wrench = [0.0, 0.0, 0.0]
    for m in members:
        wrench = [a + b for a, b in zip(wrench, member_wrench_R(p, m, thrusts[m.vessel], tau_d[m.vessel]))]
    return _one(pu, root_state, [0.0, 0.0, 0.0, 0.0], wrench, dt, substeps)


def _one(p: VesselParams, state: list[float], thrust: list[float], tau_d: list[float], dt: float,
         substeps: int) -> list[float]:
    return integrate(p, np.array([state]), np.array([thrust]), np.array([tau_d]), dt, substeps)[0].tolist()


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

"""``pid``: the paper's guidance and docking logic, tracked by a PID controller instead of the ILMPC.

The classical baseline an ILMPC is compared against. It keeps every part of the paper's brain
(:class:`vessel_agent.paper.PaperBrain`) but the tracker: :class:`PidTracker` follows the same
reference (and, with its ``controller.ilc``, the same ILC memory, eq. 29) with a cascade in the body
frame B — position error → velocity demand (PI), velocity error → force (P, with the damping of
the vessel's model as feed-forward) — and turns the wrench into thrusts by the thrust allocation
(:func:`fleet.model.allocate`, eq. 7–8).
"""

from __future__ import annotations

import math

import numpy as np
from pydantic import Field

from fleet.brain import BrainContext
from fleet.model import VesselParams, allocate, wrap_angle, world_to_body
from vessel_agent.ilmpc import Solution
from vessel_agent.paper import PaperBrain, PaperParams, Tracker


class PidParams(PaperParams):
    """Gains of the cascade (1/s, 1/s²); the defaults suit the paper's 1.2 m vessel."""

    kp: float = Field(0.8, gt=0, description="1/s, position error → velocity demand")
    ki: float = Field(0.15, ge=0, description="1/s², integral of the position error → velocity demand")
    kv: float = Field(2.0, gt=0, description="1/s, velocity error → acceleration demand")
    k_psi: float = Field(1.5, gt=0, description="1/s, heading error → yaw-rate demand")
    k_r: float = Field(3.0, gt=0, description="1/s, yaw-rate error → yaw acceleration demand")
    i_max: float = Field(0.3, ge=0, description="m/s, bound on the integral's velocity demand")


class PidTracker:
    """A PID cascade that follows the reference of the paper's brain (the same step as the ILMPC)."""

    obstacle_slots = 0  # it keeps clear of nobody itself: the guidance's avoidance field does

    def __init__(self, model: VesselParams, gains: PidParams, dt: float, horizon: int) -> None:
        self.model, self.gains, self.dt, self.horizon = model, gains, dt, horizon
        self._integral_B = np.zeros(2)  # m·s, ∫ position error in B

    def solve(self, x0: np.ndarray, y_ref: np.ndarray, e_ilc: np.ndarray | None = None,
              obstacles_W: np.ndarray | None = None) -> Solution:
        g, p, dt = self.gains, self.model, self.dt
        x, y, psi, u, v, r = (float(s) for s in x0)
        target = y_ref[0] - (0.0 if e_ilc is None else e_ilc[0])  # eq. 29: aim off by the remembered error
        ahead = y_ref[1] - (0.0 if e_ilc is None else e_ilc[1]) if len(y_ref) > 1 else target
        e_B = np.array(world_to_body(target[0] - x, target[1] - y, psi))
        ff_B = np.array(world_to_body((ahead[0] - target[0]) / dt, (ahead[1] - target[1]) / dt, psi))
        if g.ki > 0:  # anti-windup: the integral's demand stays within ±i_max
            self._integral_B = np.clip(self._integral_B + e_B * dt, -g.i_max / g.ki, g.i_max / g.ki)
        nu_d = ff_B + g.kp * e_B + g.ki * self._integral_B  # m/s in B
        e_psi = wrap_angle(float(target[2]) - psi)
        r_d = g.k_psi * e_psi
        tau = [p.Xu * nu_d[0] + p.m11 * g.kv * (nu_d[0] - u) - p.m22 * v * r,
               p.Yv * nu_d[1] + p.m22 * g.kv * (nu_d[1] - v) + p.m11 * u * r,
               p.Nr * r_d + p.m33 * g.k_r * (r_d - r) + (p.m22 - p.m11) * u * v]
        thrust, _ = allocate(tau, p)
        # no prediction; the cost is the position error (m); the shell measures the step's time
        return Solution(thrust=np.array(thrust), pred=np.empty((0, 6)), cost=math.hypot(*e_B), ok=True,
                        solve_ms=None)


class PidBrain(PaperBrain):
    """The paper's guidance and docking, tracked by a PID cascade through the thrust allocation."""

    Params = PidParams

    @classmethod
    def prepare(cls, ctx: BrainContext) -> None:
        """Nothing to build."""

    def make_tracker(self) -> Tracker:
        return PidTracker(self.ctx.model, self.ctx.params, self.ctx.dt, self.ctx.params.controller.Np)

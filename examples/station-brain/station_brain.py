"""A brain package's brain: keep station at its briefing's fixed dock with a critically damped law.

Installed (``pip install examples/station-brain``), it is found by its name, ``station``, through the
entry-point group ``usv_fleet.brains``; ``fleet brains`` lists it.
"""

from __future__ import annotations

from pydantic import Field

from fleet.brain import Brain, BrainContext, BrainParams, Decision
from fleet.model import allocate, wrap_angle, world_to_body


class StationParams(BrainParams):
    omega: float = Field(0.6, gt=0, description="rad/s, natural frequency of the closed loop")


class StationBrain(Brain):
    """Keep station at the fixed dock: a critically damped loop per axis, through the thrust allocation."""

    Params = StationParams

    def __init__(self, ctx: BrainContext) -> None:
        super().__init__(ctx)
        if ctx.briefing.port is None:
            raise ValueError("the station brain needs a fixed dock to keep station at (a fixed_dock task)")
        self.port = tuple(ctx.briefing.port)  # its part of the task: the dock's pose in W
        m, w = ctx.model, ctx.params.omega
        # m ẍ + d ẋ = kp e − kd ẋ: ω² = kp / m and 2ζω = (d + kd) / m with ζ = 1, per axis
        self.kp = (m.m11 * w * w, m.m22 * w * w, m.m33 * w * w)
        self.kd = (max(0.0, 2 * m.m11 * w - m.Xu), max(0.0, 2 * m.m22 * w - m.Yv), max(0.0, 2 * m.m33 * w - m.Nr))

    def step(self, obs):
        x, y, psi, u, v, r = obs.nav
        ex, ey = world_to_body(self.port[0] - x, self.port[1] - y, psi)
        e = (ex, ey, wrap_angle(self.port[2] - psi))
        tau = [kp * ei - kd * vi for kp, kd, ei, vi in zip(self.kp, self.kd, e, (u, v, r))]
        thrust, _ = allocate(tau, self.ctx.model)
        latched = obs.latched_to is not None
        return Decision(thrust=thrust, latch=True, phase="docked" if latched else "docking", attempt=1,
                        docked_to=obs.latched_to, ref=self.port)

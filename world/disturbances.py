"""The built-in disturbances (docs/design.md, "The sea"): each a :class:`fleet.disturbance.Disturbance`.

- ``force``: a constant [X, Y, N] (N, N, N·m) in the body frame, or in the world frame (rotated into
  each body frame every period) — a steady wind, or the paper's "current + wind" (eq. 28).
- ``current``: a uniform water velocity [u_c, v_c] (m/s) in W, steady or, with ``sigma``, slowly
  varying about it (a first-order Gauss–Markov process on each axis); with linear damping it pushes
  with τ_d = D ν_c in the body frame.
- ``waves``: irregular waves from a JONSWAP or Pierson–Moskowitz spectrum, long- or short-crested:
  first-order forces and the drift on a box hull (:mod:`world.waves`).
- ``wind``: a mean wind with Harris gusts, its forces from the wind relative to each hull.
- ``displacement``: [dx, dy, dψ] added once to the true pose when its window opens (world or body frame).
- ``sensor_bias`` / ``sensor_noise``: added to the sensed navigation [x, y, ψ] (a bias, or the
  standard deviations of a Gaussian noise, drawn from the component's own stream).

The paper's kinds compute vessel by vessel with the scalar functions of :mod:`fleet.model`, so that
the paper's scenarios keep their truth bit for bit; the sea's are vectorised over vessels and
components (:mod:`world.waves`).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from fleet.disturbance import Disturbance, DisturbanceContext, DisturbanceParams
from fleet.model import world_to_body
from fleet.scenario import Coordinate
from world import waves

Vec3 = tuple[Coordinate, Coordinate, Coordinate]
Frame = Literal["body", "world"]
Deviation = Annotated[float, Field(ge=0.0, le=1e6)]
Positive = Annotated[float, Field(gt=0.0, le=1e6)]
Length = Annotated[float, Field(gt=0.0, le=1000.0)]  # m
Degrees = Annotated[float, Field(ge=-360.0, le=360.0)]


class ForceParams(DisturbanceParams):
    value: Vec3 = Field(description="[X, Y, N] in N, N, N·m")
    frame: Frame = Field("body", description="body: in each vessel's frame; world: in W, rotated every period")


class Force(Disturbance):
    """A constant force [X, Y, N], in the body frame or in W (a steady wind, the paper's eq. 28)."""

    Params = ForceParams

    def force(self, t: float, states: np.ndarray) -> list[list[float]]:
        X, Y, N = self.ctx.params.value
        if self.ctx.params.frame == "body":
            return [[X, Y, N]] * len(states)
        return [[*world_to_body(X, Y, psi), N] for psi in states[:, 2].tolist()]


class CurrentParams(DisturbanceParams):
    value: tuple[Coordinate, Coordinate] = Field(description="[u_c, v_c] in W, m/s: the mean")
    sigma: Deviation = Field(0.0, description="m/s: the standard deviation of its slow variation on each axis; 0: steady")
    tau: Positive = Field(600.0, description="s: the time constant of that variation (Gauss–Markov)")


class Current(Disturbance):
    """A uniform current [u_c, v_c] in W, steady or slowly varying: τ_d = D ν_c in the body frame."""

    Params = CurrentParams

    def __init__(self, ctx: DisturbanceContext) -> None:
        super().__init__(ctx)
        sigma = ctx.params.sigma  # the variation starts from its stationary distribution
        self.variation = sigma * ctx.rng.standard_normal(2) if sigma > 0 else None

    def force(self, t: float, states: np.ndarray) -> list[list[float]]:
        p, (u, v) = self.ctx.model, self.ctx.params.value
        if self.variation is not None:  # the current of this period, then a step of its variation
            u, v = u + float(self.variation[0]), v + float(self.variation[1])
            self.variation = waves.gauss_markov_step(self.variation, self.ctx.params.sigma, self.ctx.params.tau,
                                                     self.ctx.dt, self.ctx.rng)
        rows = []
        for psi in states[:, 2].tolist():
            u_c, v_c = world_to_body(u, v, psi)
            rows.append([p.Xu * u_c, p.Yv * v_c, 0.0])
        return rows


class DisplacementParams(DisturbanceParams):
    value: Vec3 = Field(description="[dx, dy, dψ] in m, m, rad")
    frame: Frame = Field("world", description="world: in W; body: dx, dy in each vessel's frame")


class Displacement(Disturbance):
    """A jump of the true pose [dx, dy, dψ], once when its window opens (a step disturbance)."""

    Params = DisplacementParams

    def displace(self, t: float, states: np.ndarray) -> list[list[float]]:
        dx, dy, dpsi = self.ctx.params.value
        rows = []
        for psi in states[:, 2].tolist():
            if self.ctx.params.frame == "body":
                c, s = math.cos(psi), math.sin(psi)
                rows.append([c * dx - s * dy, s * dx + c * dy, dpsi])
            else:
                rows.append([dx, dy, dpsi])
        return rows


class SensorBiasParams(DisturbanceParams):
    value: Vec3 = Field(description="[x, y, ψ] added to the sensed navigation, m, m, rad")


class SensorBias(Disturbance):
    """A constant bias on the sensed navigation [x, y, ψ]."""

    Params = SensorBiasParams

    def sense(self, t: float, nav: np.ndarray) -> np.ndarray:
        return np.tile(np.array(self.ctx.params.value, dtype=float), (len(nav), 1))


class SensorNoiseParams(DisturbanceParams):
    value: tuple[Deviation, Deviation, Deviation] = Field(description="standard deviations on [x, y, ψ], m, m, rad")


class SensorNoise(Disturbance):
    """White Gaussian noise on the sensed navigation [x, y, ψ], from the component's own stream."""

    Params = SensorNoiseParams

    def sense(self, t: float, nav: np.ndarray) -> np.ndarray:
        sd = np.array(self.ctx.params.value, dtype=float)
        out = np.zeros((len(nav), 3))
        axes = np.flatnonzero(sd > 0)
        if len(axes):
            out[:, axes] = self.ctx.rng.normal(0.0, sd[axes], size=(len(nav), len(axes)))
        return out


class WavesParams(DisturbanceParams):
    hs: Annotated[float, Field(ge=0.0, le=20.0)] = Field(description="significant height Hs, m (model scale: centimetres)")
    tp: Annotated[float, Field(gt=0.0, le=60.0)] = Field(description="peak period Tp, s")
    spectrum: Literal["jonswap", "pierson_moskowitz"] = Field("jonswap", description="the spectrum's shape")
    gamma: Annotated[float, Field(ge=1.0, le=10.0)] = Field(3.3, description="JONSWAP's peak enhancement γ (1: PM)")
    direction: Degrees = Field(0.0, description="deg in W the waves travel towards (0: east, 90: north)")
    spreading: Annotated[float, Field(ge=1.0, le=100.0)] | None = Field(
        None, description="s of the cos-2s spreading (short-crested); none: long-crested")
    components: Annotated[int, Field(ge=1, le=1000)] = Field(100, description="regular components summed")
    length: Length = Field(1.2, description="m: the hull box's length (ours, for the paper's 1.2 m model)")
    beam: Length = Field(0.3, description="m: its beam")
    draft: Length = Field(0.03, description="m: its draft")
    drift: bool = Field(True, description="the second-order drift: its mean and its slow variation (Newman)")


class Waves(Disturbance):
    """Irregular waves (JONSWAP or Pierson–Moskowitz, long- or short-crested): first-order forces and drift."""

    Params = WavesParams

    def __init__(self, ctx: DisturbanceContext) -> None:
        super().__init__(ctx)
        p = ctx.params
        gamma = 1.0 if p.spectrum == "pierson_moskowitz" else p.gamma
        self.sea = waves.Sea.draw(ctx.rng, p.hs, p.tp, gamma, math.radians(p.direction), p.spreading, p.components)
        self.loads = self.sea.on(p.length, p.beam, p.draft)

    def force(self, t: float, states: np.ndarray) -> np.ndarray:
        return self.loads.forces(t, states, self.ctx.params.drift)

    def logged(self) -> dict[str, list[float]]:
        """The elevation ζ (m) at each vessel when the period began."""
        return {} if self.loads.elevation is None else {"elevation": self.loads.elevation.tolist()}


class WindParams(DisturbanceParams):
    speed: Annotated[float, Field(ge=0.0, le=100.0)] = Field(description="m/s: the mean wind at 10 m")
    direction: Degrees = Field(0.0, description="deg in W the wind blows towards (0: east, 90: north)")
    gusts: Literal["harris", "none"] = Field("harris", description="the gusts' spectrum, or none: a steady wind")
    length_scale: Positive = Field(1800.0, description="m: the Harris spectrum's length L (scale it as the hull)")
    kappa: Positive = Field(0.0026, description="the surface drag coefficient κ of the Harris spectrum")
    components: Annotated[int, Field(ge=1, le=1000)] = Field(100, description="regular gust components summed")
    frontal_area: Positive = Field(0.03, description="m²: the hull's frontal projected area above water (ours)")
    lateral_area: Positive = Field(0.12, description="m²: its lateral projected area (ours)")
    length: Length = Field(1.2, description="m: its length overall")
    cx: Positive = Field(0.7, description="the surge coefficient c_x (Fossen: 0.5–0.9)")
    cy: Positive = Field(0.8, description="the sway coefficient c_y (0.7–0.95)")
    cn: Positive = Field(0.1, description="the yaw coefficient c_n (0.05–0.2)")


class Wind(Disturbance):
    """A mean wind with Harris gusts; forces from the wind relative to each hull (Fossen's coefficients)."""

    Params = WindParams

    def __init__(self, ctx: DisturbanceContext) -> None:
        super().__init__(ctx)
        p = ctx.params
        self.gusts = (waves.Gusts.draw(ctx.rng, p.speed, p.length_scale, p.kappa, p.components, 0.5 / ctx.dt)
                      if p.gusts == "harris" and p.speed > 0 else None)

    def force(self, t: float, states: np.ndarray) -> np.ndarray:
        p = self.ctx.params
        speed = p.speed + (float(self.gusts.speed(t)) if self.gusts is not None else 0.0)
        return waves.wind_forces(states, speed, math.radians(p.direction), p.frontal_area, p.lateral_area,
                                 p.length, p.cx, p.cy, p.cn)

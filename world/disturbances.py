"""The built-in disturbances (docs/design.md, "The sea"): each a :class:`fleet.disturbance.Disturbance`.

- ``force``: a constant [X, Y, N] (N, N, N·m) in the body frame, or in the world frame (rotated into
  each body frame every period) — a steady wind, or the paper's "current + wind" (eq. 28).
- ``current``: a uniform water velocity [u_c, v_c] (m/s) in W; with linear damping it pushes with
  τ_d = D ν_c in the body frame.
- ``displacement``: [dx, dy, dψ] added once to the true pose when its window opens (world or body frame).
- ``sensor_bias`` / ``sensor_noise``: added to the sensed navigation [x, y, ψ] (a bias, or the
  standard deviations of a Gaussian noise, drawn from the component's own stream).

They compute vessel by vessel with the scalar functions of :mod:`fleet.model`, so that the paper's
scenarios keep their truth bit for bit.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from fleet.disturbance import Disturbance, DisturbanceParams
from fleet.model import world_to_body
from fleet.scenario import Coordinate

Vec3 = tuple[Coordinate, Coordinate, Coordinate]
Frame = Literal["body", "world"]
Deviation = Annotated[float, Field(ge=0.0, le=1e6)]


class ForceParams(DisturbanceParams):
    value: Vec3 = Field(description="[X, Y, N] in N, N, N·m")
    frame: Frame = Field("body", description="body: in each vessel's frame; world: in W, rotated every period")


class Force(Disturbance):
    """A constant force [X, Y, N], in the body frame or in W (a steady wind, the paper's eq. 28)."""

    Params = ForceParams

    def force(self, t: float, states: np.ndarray) -> np.ndarray:
        X, Y, N = self.ctx.params.value
        if self.ctx.params.frame == "body":
            return np.tile([X, Y, N], (len(states), 1)).astype(float)
        return np.array([[*world_to_body(X, Y, psi), N] for psi in states[:, 2].tolist()], dtype=float).reshape(-1, 3)


class CurrentParams(DisturbanceParams):
    value: tuple[Coordinate, Coordinate] = Field(description="[u_c, v_c] in W, m/s")


class Current(Disturbance):
    """A uniform, steady current [u_c, v_c] in W: τ_d = D ν_c in the body frame (linear damping)."""

    Params = CurrentParams

    def force(self, t: float, states: np.ndarray) -> np.ndarray:
        p, (u, v) = self.ctx.model, self.ctx.params.value
        rows = []
        for psi in states[:, 2].tolist():
            u_c, v_c = world_to_body(u, v, psi)
            rows.append([p.Xu * u_c, p.Yv * v_c, 0.0])
        return np.array(rows, dtype=float).reshape(-1, 3)


class DisplacementParams(DisturbanceParams):
    value: Vec3 = Field(description="[dx, dy, dψ] in m, m, rad")
    frame: Frame = Field("world", description="world: in W; body: dx, dy in each vessel's frame")


class Displacement(Disturbance):
    """A jump of the true pose [dx, dy, dψ], once when its window opens (a step disturbance)."""

    Params = DisplacementParams

    def displace(self, t: float, states: np.ndarray) -> np.ndarray:
        dx, dy, dpsi = self.ctx.params.value
        rows = []
        for psi in states[:, 2].tolist():
            if self.ctx.params.frame == "body":
                c, s = math.cos(psi), math.sin(psi)
                rows.append([c * dx - s * dy, s * dx + c * dy, dpsi])
            else:
                rows.append([dx, dy, dpsi])
        return np.array(rows, dtype=float).reshape(-1, 3)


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

"""The built-in sensors (docs/design.md, "Sensors"): each a :class:`fleet.sensor.Sensor`.

- ``neighbours``: the other vessels within range, their poses relative to the vessel in its body
  frame, with Gaussian noise (the paper's relative sensing; ``obs.neighbours``). Its range and noise
  default to the scenario's ``[sensing]``.
- ``obstacles``: each obstacle within range, in the body frame: a circle's centre and radius, a
  polygon's or a shoreline's nearest point and the direction of its edge there, with noise.
- ``range_scan``: a 2-D scan of N beams over a field of view, each the range to the first return
  (an obstacle or another hull) up to a maximum, with noise: a marine radar's or a 2-D lidar's.

All are vectorised over vessels (and obstacles, beams); each draws only from its own stream.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Sequence

import numpy as np
from pydantic import Field

from fleet.model import wrap_angles
from fleet.obstacles import Circle
from fleet.protocol import MAX_ID_LENGTH
from fleet.sensor import NoReading, ObstaclesReading, RangeScanReading, Sensor, SensorParams
from world import raycast
from world.nearby import candidate_pairs

MAX_ID_BYTES = MAX_ID_LENGTH * 4 + 5  # an id's string at its longest in UTF-8, encoded

Range = Annotated[float, Field(gt=0.0, le=1e5)]  # m
Noise = Annotated[float, Field(ge=0.0, le=1e3)]


class NeighboursParams(SensorParams):
    range: Range = Field(30.0, description="m: the other vessels it sees, centre to centre")
    noise_position: Noise = Field(0.0, description="m: the std of the noise on dx and dy")
    noise_heading: Noise = Field(0.0, description="rad: the std of the noise on dψ")


class Neighbours(Sensor):
    """The other vessels within range: their poses relative to the vessel, in its body frame (the paper's)."""

    Params = NeighboursParams
    Reading = NoReading  # its part is obs.neighbours, the paper's place

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        p = ctx.params
        self._sd = np.array([p.noise_position, p.noise_position, p.noise_heading])
        self._noisy = np.flatnonzero(self._sd > 0)

    def sense(self, t: float, states: np.ndarray, obstacles: Sequence[Any]) -> list[tuple[list, list, list, list]]:
        """Every vessel's neighbours as (their rows, dx, dy, dψ), the rows in the scenario's order."""
        n, sd, noisy = len(states), self._sd, self._noisy
        if n == 1:  # alone: nobody to see
            return [([], [], [], [])]
        x, y, psi = states[:, 0], states[:, 1], states[:, 2]
        a, b = candidate_pairs(x, y, self.ctx.params.range)
        # vessel b as seen from vessel a, in a's body frame B (eq. 1's rotation)
        c, sn = np.cos(psi)[a], np.sin(psi)[a]
        dx_W, dy_W = x[b] - x[a], y[b] - y[a]
        rel_x, rel_y = c * dx_W + sn * dy_W, -sn * dx_W + c * dy_W
        rel_psi = wrap_angles(psi[b] - psi[a])
        seen = np.hypot(rel_x, rel_y) <= self.ctx.params.range
        a, b, rel_x, rel_y, rel_psi = a[seen], b[seen], rel_x[seen], rel_y[seen], rel_psi[seen]
        ends = np.searchsorted(a, np.arange(1, n + 1)).tolist()  # vessel k's pairs: [ends[k-1], ends[k])
        starts = [0, *ends[:-1]]
        out = []
        if not len(noisy):  # nothing to draw: every vessel's sums (+ 0.0) at once, as lists
            cols = b.tolist()
            rel = ((rel_x + 0.0).tolist(), (rel_y + 0.0).tolist(), wrap_angles(rel_psi + 0.0).tolist())
            return [(cols[s:e], *(m[s:e] for m in rel)) for s, e in zip(starts, ends)]
        for s, e in zip(starts, ends):
            noise = np.zeros((e - s, 3))
            if e > s:  # drawn neighbour by neighbour, axis by axis, as scalars would be
                noise[:, noisy] = self.ctx.rng.normal(0.0, sd[noisy], size=(e - s, len(noisy)))
            out.append((b[s:e].tolist(), (rel_x[s:e] + noise[:, 0]).tolist(), (rel_y[s:e] + noise[:, 1]).tolist(),
                        wrap_angles(rel_psi[s:e] + noise[:, 2]).tolist()))
        return out


class ObstaclesParams(SensorParams):
    range: Range = Field(30.0, description="m: the obstacles it sees, from its centre to their boundary")
    noise_position: Noise = Field(0.0, description="m: the std of the noise on dx and dy")
    most: Annotated[int, Field(ge=1, le=256)] = Field(16, description="the nearest it reports, at most")


class RangeScanParams(SensorParams):
    beams: Annotated[int, Field(gt=0, le=8192)] = Field(180, description="beams over the field of view")
    fov: Annotated[float, Field(gt=0.0, le=2 * math.pi)] = Field(2 * math.pi, description="rad: the field of view, centred ahead")
    range_max: Range = Field(30.0, description="m: the longest range it reads")
    noise: Noise = Field(0.0, description="m: the std of the noise on every range")
    hulls: bool = Field(True, description="whether the other vessels' hulls return (else obstacles only)")


def _shapes(obstacles: Sequence[Any]) -> tuple[list[str], list[Any]]:
    return [o.id for o in obstacles], [o.shape for o in obstacles]


class Obstacles(Sensor):
    """The obstacles within range, in the body frame: a circle's centre and radius, an edge's nearest
    point and direction, nearest first."""

    Params = ObstaclesParams
    Reading = ObstaclesReading

    def sense(self, t: float, states: np.ndarray, obstacles: Sequence[Any]) -> list[dict[str, Any]]:
        n, p = len(states), self.ctx.params
        if not obstacles:
            return [{"seen": []} for _ in range(n)]
        ids, shapes = _shapes(obstacles)
        xy, psi = states[:, :2], states[:, 2]
        m = len(shapes)
        points, distance = np.empty((m, n, 2)), np.empty((m, n))  # the nearest point (a circle: its centre)
        radius, edge_W = np.zeros(m), np.zeros((m, n))
        discs = [k for k, shape in enumerate(shapes) if isinstance(shape, Circle)]
        if discs:  # every circle at once
            centre = np.array([shapes[k].centre for k in discs])
            radius[discs] = [shapes[k].radius for k in discs]
            points[discs] = centre[:, None, :]
            gap = centre[:, None, :] - xy[None, :, :]
            distance[discs] = np.hypot(gap[..., 0], gap[..., 1]) - radius[discs][:, None]
        for k, shape in enumerate(shapes):
            if not isinstance(shape, Circle):
                distance[k] = shape.signed_distance(xy)
                points[k], edge_W[k] = shape.nearest_edge(xy)
        c, s = np.cos(psi), np.sin(psi)
        gap = points - xy[None, :, :]
        dx, dy = c * gap[..., 0] + s * gap[..., 1], -s * gap[..., 0] + c * gap[..., 1]  # into each B
        if p.noise_position > 0:
            dx = dx + self.ctx.rng.normal(0.0, p.noise_position, dx.shape)
            dy = dy + self.ctx.rng.normal(0.0, p.noise_position, dy.shape)
        edge = np.where(radius[:, None] > 0, 0.0, wrap_angles(edge_W - psi[None, :]))
        order = np.argsort(distance, axis=0, kind="stable")[:p.most].T  # (N, most): nearest first
        rows = np.arange(n)[:, None]
        within = (distance.T[rows, order] <= p.range).tolist()
        fields = [a.T[rows, order].tolist() for a in (dx, dy, distance)]
        r, ob = radius[order].tolist(), order.tolist()
        return [{"seen": [{"id": ids[o], "dx": fx[j], "dy": fy[j], "distance": fd[j], "radius": rr[j],
                           "edge": fe[j]} for j, o in enumerate(oo) if w[j]]}
                for oo, w, fx, fy, fd, rr, fe in zip(ob, within, *fields, r, edge.T[rows, order].tolist())]

    def max_bytes(self) -> int:
        return 16 + self.ctx.params.most * (MAX_ID_BYTES + 5 * 9 + 48)


class RangeScan(Sensor):
    """A 2-D scan of N beams over a field of view: the range to the first obstacle or hull, with noise."""

    Params = RangeScanParams
    Reading = RangeScanReading

    def __init__(self, ctx) -> None:
        super().__init__(ctx)
        p = ctx.params
        self.angle_min, self.angle_step = raycast.bearings(p.beams, p.fov)

    def sense(self, t: float, states: np.ndarray, obstacles: Sequence[Any]) -> list[dict[str, Any]]:
        p, m = self.ctx.params, self.ctx.model
        discs, segments = [], []
        for shape in _shapes(obstacles)[1]:
            if isinstance(shape, Circle):
                discs.append([*shape.centre, shape.radius])
            else:
                segments.extend(shape.segments(reach=p.range_max))
        hulls = raycast.hulls(states, m.b, m.a) if p.hulls else None
        ranges = raycast.scan(states[:, :2], states[:, 2], p.beams, p.fov, p.range_max,
                              np.array(discs).reshape(-1, 3), np.array(segments).reshape(-1, 4), hulls)
        if p.noise > 0:
            ranges = np.clip(ranges + self.ctx.rng.normal(0.0, p.noise, ranges.shape), 0.0, p.range_max)
        head = {"angle_min": self.angle_min, "angle_step": self.angle_step, "range_max": p.range_max}
        return [head | {"ranges": row} for row in ranges.tolist()]

    def max_bytes(self) -> int:
        return 64 + 9 * self.ctx.params.beams

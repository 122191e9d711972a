"""Obstacles on the water — buoys, piers, breakwaters, shorelines — as pure geometry (numpy): what the
world's contact test and the scenario's checks compute (docs/design.md, "Obstacles").

Every shape is a closed region of the plane, in W (m):

- :class:`Circle` — a buoy: ``centre``, ``radius``.
- :class:`Polygon` — a pier, a breakwater: a simple polygon (its edges meet only where neighbours
  share a vertex), its points in either orientation; edge k runs from point k to point k + 1, the
  last back to point 0.
- :class:`Polyline` — a shoreline: the land on one ``side`` of the line, walking it from its first
  point, with its first and last edges extended to infinity (so that the line, simple with those
  rays, cuts the plane in two); edge k runs from point k to point k + 1.

For many points at once (N, 2): the nearest point of the boundary and the signed distance, negative
inside (on the land). For many hulls at once — rectangles of ``length`` along the heading and
``width`` across it, centred on poses (N, 3) [x, y, ψ], as :func:`fleet.geometry.hull_corners` — the
clearance: the least distance between hull and region, 0 when they touch (share a point). An
:class:`Obstacle` is a shape with its id, its near-miss distance and, optionally, a scripted
:class:`Path` that translates it.
"""

from __future__ import annotations

import abc
import copy
import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from fleet.geometry import Pose, hull_corners

Side = Literal["left", "right"]
CROSSING_ROWS = 64  # edges tested against all others at once by the simplicity check (memory: rows × K)


def _cross(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """z of u × v, over the last axis (2)."""
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def _dot(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    return u[..., 0] * v[..., 0] + u[..., 1] * v[..., 1]


def _points(p: object) -> np.ndarray:
    return np.asarray(p, dtype=float).reshape(-1, 2)


class _Hulls:
    """Rectangular hulls length × width about poses (N, 3) [x, y, ψ] in W."""

    def __init__(self, poses: object, length: float, width: float) -> None:
        self.poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        self.length, self.width = length, width
        self.half = np.array([length / 2, width / 2])  # m, along x_B and y_B

    @property
    def corners(self) -> np.ndarray:
        """(N, 4, 2) in W, in :func:`fleet.geometry.hull_corners`'s order (around the hull)."""
        corners = [hull_corners(Pose(*p), self.length, self.width) for p in self.poses.tolist()]
        return np.array(corners).reshape(-1, 4, 2)

    def distance(self, points: np.ndarray) -> np.ndarray:
        """(N, K) m from each of the points (K, 2) to each hull, 0 on it or inside."""
        psi = self.poses[:, 2:3]
        rel_W = points[None, :, :] - self.poses[:, None, :2]  # (N, K, 2)
        c, s = np.cos(psi), np.sin(psi)
        rel_B = np.stack([c * rel_W[..., 0] + s * rel_W[..., 1], -s * rel_W[..., 0] + c * rel_W[..., 1]], axis=-1)
        out = np.maximum(np.abs(rel_B) - self.half, 0.0)  # how far beyond each half-extent
        return np.hypot(out[..., 0], out[..., 1])


class Shape(abc.ABC):
    """A closed region of the plane: its boundary's nearest points, signed distances and hull clearances."""

    @abc.abstractmethod
    def nearest(self, points: object) -> np.ndarray:
        """(N, 2): the nearest point of the boundary to each point (N, 2), m in W."""

    @abc.abstractmethod
    def signed_distance(self, points: object) -> np.ndarray:
        """(N,): m from each point (N, 2) to the boundary, negative inside (on the land)."""

    @abc.abstractmethod
    def clearance(self, poses: object, length: float, width: float) -> np.ndarray:
        """(N,): m between each hull length × width about poses (N, 3) and the region, 0 when touching."""

    @abc.abstractmethod
    def bound(self) -> tuple[np.ndarray, float]:
        """A circle (centre (2,), radius) that holds the region (radius ∞: the region is unbounded)."""

    @abc.abstractmethod
    def translated(self, offset: object) -> Shape:
        """The same region moved by ``offset`` (2,) m."""

    def contains(self, points: object) -> np.ndarray:
        """(N,) bool: each point (N, 2) is inside the region or on its boundary (point in polygon)."""
        return self.signed_distance(points) <= 0.0

    def touches(self, poses: object, length: float, width: float) -> np.ndarray:
        """(N,) bool: each hull about poses (N, 3) shares a point with the region."""
        return self.clearance(poses, length, width) == 0.0


class Circle(Shape):
    """A disc (a buoy): centre (m, in W) and radius (m, > 0)."""

    def __init__(self, centre: Sequence[float], radius: float) -> None:
        if not radius > 0:
            raise ValueError(f"a circle's radius must be positive, not {radius:g}")
        self.centre, self.radius = np.asarray(centre, dtype=float).reshape(2), float(radius)

    def __repr__(self) -> str:
        return f"Circle(centre={self.centre.tolist()}, radius={self.radius:g})"

    def nearest(self, points: object) -> np.ndarray:
        gap = _points(points) - self.centre
        r = np.hypot(gap[:, 0], gap[:, 1])[:, None]
        with np.errstate(invalid="ignore", divide="ignore"):
            unit = np.where(r > 0, gap / r, [1.0, 0.0])  # the centre itself: every point is nearest; take +x
        return self.centre + self.radius * unit

    def signed_distance(self, points: object) -> np.ndarray:
        gap = _points(points) - self.centre
        return np.hypot(gap[:, 0], gap[:, 1]) - self.radius

    def clearance(self, poses: object, length: float, width: float) -> np.ndarray:
        # the disc and a hull touch when the centre is within r of the rectangle: d(c, hull) − r, at least 0
        return np.maximum(_Hulls(poses, length, width).distance(self.centre[None])[:, 0] - self.radius, 0.0)

    def bound(self) -> tuple[np.ndarray, float]:
        return self.centre, self.radius

    def translated(self, offset: object) -> Circle:
        return Circle(self.centre + np.asarray(offset, dtype=float).reshape(2), self.radius)


def _edges(points: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The edges a_k + t e_k of a polygon (closed: t ∈ [0, 1], the last back to the first point) or a
    polyline (open: the first with t ∈ (−∞, 1], the last with t ∈ [0, ∞)): (a, e, lo, hi)."""
    a = points if closed else points[:-1]
    e = (np.roll(points, -1, axis=0) if closed else points[1:]) - a
    lo, hi = np.zeros(len(a)), np.ones(len(a))
    if not closed:
        lo[0], hi[-1] = -np.inf, np.inf
    return a, e, lo, hi


def crossing_edges(points: object, closed: bool) -> tuple[int, int] | None:
    """The first pair of edges (i < j) of a polygon (``closed``) or a polyline (open, its end edges
    extended to infinity) that meet anywhere but at the vertex two neighbours share (neighbours
    that fold back over each other meet, too); None: the boundary is simple."""
    p = _points(points)
    return _crossing(p.tobytes(), len(p), closed)


@functools.lru_cache(maxsize=64)  # a scenario's shapes are built more than once (checked, run): once is enough
def _crossing(points: bytes, count: int, closed: bool) -> tuple[int, int] | None:
    a, e, lo, hi = _edges(np.frombuffer(points).reshape(count, 2), closed)
    n = len(a)
    for first in range(0, n, CROSSING_ROWS):  # edges i of a block of rows against every edge j
        i = np.arange(first, min(first + CROSSING_ROWS, n))[:, None]
        j = np.arange(n)[None, :]
        neighbours = (j == i + 1) | (closed & (i == 0) & (j == n - 1))
        w = a[None, :] - a[i[:, 0], None]  # (rows, n, 2)
        ei, ej = e[i[:, 0], None], e[None, :]
        d = _cross(ei, ej)
        with np.errstate(divide="ignore", invalid="ignore"):
            t, s = _cross(w, ej) / d, _cross(w, ei) / d  # a_i + t e_i = a_j + s e_j
            meet = (d != 0) & (lo[i] <= t) & (t <= hi[i]) & (lo[j] <= s) & (s <= hi[j]) & ~neighbours
            # parallel and on one line: where edge j lies along edge i's parameter, τ = τ0 + s τ1
            ee = _dot(ei, ei)
            tau0, tau1 = _dot(w, ei) / ee, _dot(ej, ei) / ee
            ends = np.stack([tau0 + lo[j] * tau1, tau0 + hi[j] * tau1])
            overlap = np.minimum(ends.max(axis=0), hi[i]) - np.maximum(ends.min(axis=0), lo[i])
        along = (d == 0) & (_cross(w, ei) == 0) & np.where(neighbours, overlap > 0, overlap >= 0)
        hit = (meet | along) & (j > i)
        if hit.any():
            row, col = np.argwhere(hit)[0].tolist()  # row-major: the least i, then the least j
            return first + row, col
    return None


class _Chain(Shape):
    """A region bounded by a chain of edges, held with the region on their left (their unit normals
    n_k point into it). A point's side is the sign of (p − q) · n at its nearest point q: n of that
    edge, or at a vertex the sum of its two edges' normals (the vertex's pseudonormal)."""

    def __init__(self, points: np.ndarray, closed: bool) -> None:
        self.points = points  # as given (the edges' numbering of the errors and the docs)
        self.a, self.e, self.lo, self.hi = _edges(points, closed)
        self.ee = _dot(self.e, self.e)
        self.n = np.stack([-self.e[:, 1], self.e[:, 0]], axis=1) / np.sqrt(self.ee)[:, None]
        before = np.roll(self.n, 1, axis=0)  # the previous edge's (an open chain's first: its own)
        after = np.roll(self.n, -1, axis=0)
        if not closed:
            before[0], after[-1] = self.n[0], self.n[-1]
        self.n_start, self.n_end = self.n + before, self.n + after  # at each edge's first and last vertex

    def _closest(self, points: object) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(nearest points (N, 2), distances (N,), inside (N,) bool, the edge each lies on (N,))."""
        p = _points(points)
        rel = p[:, None, :] - self.a  # (N, K, 2)
        t = np.clip(_dot(rel, self.e) / self.ee, self.lo, self.hi)
        gap = rel - t[..., None] * self.e  # p − q for every edge
        d2 = _dot(gap, gap)
        k = np.argmin(d2, axis=1)
        rows = np.arange(len(p))
        tk, gk = t[rows, k], gap[rows, k]
        normal = np.where((tk == self.lo[k])[:, None], self.n_start[k],
                          np.where((tk == self.hi[k])[:, None], self.n_end[k], self.n[k]))
        return p - gk, np.sqrt(d2[rows, k]), _dot(gk, normal) > 0, k

    def nearest(self, points: object) -> np.ndarray:
        return self._closest(points)[0]

    def signed_distance(self, points: object) -> np.ndarray:
        _, d, inside, _ = self._closest(points)
        return np.where(inside, -d, d)

    def nearest_edge(self, points: object) -> tuple[np.ndarray, np.ndarray]:
        """(nearest points (N, 2), the direction (rad in W) of the edge each lies on): what a vessel's
        ``obstacles`` sensor reports of an edge."""
        nearest, _, _, k = self._closest(points)
        return nearest, np.arctan2(self.e[k, 1], self.e[k, 0])

    def segments(self, reach: float) -> np.ndarray:
        """(K, 4) [a_x, a_y, e_x, e_y]: its edges as segments, a shoreline's two infinite ones cut
        ``reach`` m and 100 km beyond its ends (farther than a beam of that range from a vessel near it meets)."""
        a, e = self.a.copy(), self.e.copy()
        span = reach + 1e5
        unit = e / np.sqrt(self.ee)[:, None]
        if np.isinf(self.lo[0]):  # the first edge comes from infinity
            a[0] -= unit[0] * span
            e[0] += unit[0] * span
        if np.isinf(self.hi[-1]):  # the last goes on to it
            e[-1] += unit[-1] * span
        return np.concatenate([a, e], axis=1)

    def translated(self, offset: object) -> _Chain:
        """The same region moved (checked once, when built: a translation keeps it simple)."""
        moved = copy.copy(self)
        d = np.asarray(offset, dtype=float).reshape(2)
        moved.points, moved.a = self.points + d, self.a + d
        return moved

    def clearance(self, poses: object, length: float, width: float) -> np.ndarray:
        """Touching: a hull corner in the region (or on its edge), a vertex of the chain in a hull, or an
        edge of the chain crossing an edge of a hull. Apart, the least distance between two
        boundaries of segments (and rays) is from an end of one to the other: a corner's distance
        to the region or a vertex's to the hull."""
        hulls = _Hulls(poses, length, width)
        if not len(hulls.poses):
            return np.zeros(0)
        corners = hulls.corners  # (N, 4, 2)
        sd = self.signed_distance(corners.reshape(-1, 2)).reshape(-1, 4)
        to_vertices = hulls.distance(self.points)  # (N, V)
        sides = np.roll(corners, -1, axis=1) - corners  # the hulls' edges c + s E, s ∈ [0, 1]
        w = self.a[None, None] - corners[:, :, None]  # (N, 4, K, 2)
        E = sides[:, :, None]
        d = _cross(E, self.e)
        with np.errstate(divide="ignore", invalid="ignore"):
            s, t = _cross(w, self.e) / d, _cross(w, E) / d  # c + s E = a + t e
        crossing = ((d != 0) & (s >= 0) & (s <= 1) & (t >= self.lo) & (t <= self.hi)).any(axis=(1, 2))
        touching = (sd <= 0).any(axis=1) | (to_vertices <= 0).any(axis=1) | crossing
        return np.where(touching, 0.0, np.minimum(sd.min(axis=1), to_vertices.min(axis=1)))


def _check_points(points: np.ndarray, closed: bool, kind: str, least: int) -> None:
    if len(points) < least:
        raise ValueError(f"a {kind} needs at least {least} points, not {len(points)}")
    _, e, _, _ = _edges(points, closed)
    for k in np.flatnonzero((e == 0).all(axis=1)).tolist():
        raise ValueError(f"edge {k} has no length (points {k} and {(k + 1) % len(points)} are the same)")


class Polygon(_Chain):
    """A simple polygon (a pier, a breakwater): points (K ≥ 3, 2) in W, in either orientation."""

    def __init__(self, points: object) -> None:
        p = _points(points)
        _check_points(p, True, "polygon", 3)
        crossing = crossing_edges(p, closed=True)
        if crossing is not None:
            raise ValueError(f"the polygon intersects itself (edges {crossing[0]} and {crossing[1]})")
        area2 = float(np.sum(_cross(p, np.roll(p, -1, axis=0))))  # twice the signed area: > 0 counter-clockwise
        super().__init__(p, closed=True)
        if area2 < 0:  # clockwise: the inside is on the right, so every normal turns round
            self.n, self.n_start, self.n_end = -self.n, -self.n_start, -self.n_end
        centre = (p.min(axis=0) + p.max(axis=0)) / 2
        self.reach = float(np.max(np.hypot(*(p - centre).T)))  # m from the middle of its box to its farthest point

    def __repr__(self) -> str:
        return f"Polygon({self.points.tolist()})"

    def bound(self) -> tuple[np.ndarray, float]:
        return (self.points.min(axis=0) + self.points.max(axis=0)) / 2, self.reach


class Polyline(_Chain):
    """The land on one side of a line (a shoreline): points (K ≥ 2, 2) in W, ``side`` the land's
    ("left" or "right") walking from the first point; the first and last edges go on to infinity."""

    def __init__(self, points: object, side: Side) -> None:
        p = _points(points)
        _check_points(p, False, "polyline", 2)
        if side not in ("left", "right"):
            raise ValueError(f"a polyline's side is 'left' or 'right', not {side!r}")
        crossing = crossing_edges(p, closed=False)
        if crossing is not None:
            raise ValueError(f"the polyline crosses itself (edges {crossing[0]} and {crossing[1]}, "
                             "its end edges extended)")
        self.side = side
        super().__init__(p, closed=False)
        if side == "right":
            self.n, self.n_start, self.n_end = -self.n, -self.n_start, -self.n_end

    def __repr__(self) -> str:
        return f"Polyline({self.points.tolist()}, side={self.side!r})"

    def bound(self) -> tuple[np.ndarray, float]:
        return np.zeros(2), math.inf


class Path:
    """A scripted translation: rows [t, x, y] (t in s, increasing); at time t the shape is moved by
    (x, y)(t) − (x, y) of the first row, linear between rows and held before the first and after the last."""

    def __init__(self, rows: object) -> None:
        r = np.asarray(rows, dtype=float).reshape(-1, 3)
        if len(r) < 2:
            raise ValueError(f"a path needs at least 2 points, not {len(r)}")
        for k in np.flatnonzero(np.diff(r[:, 0]) <= 0).tolist():
            raise ValueError(f"times must increase: point {k + 1} at {r[k + 1, 0]:g} s is not after {r[k, 0]:g} s")
        self.rows = r

    def offset(self, t: float) -> np.ndarray:
        """(2,) m: the translation at time t (s)."""
        times, x, y = self.rows.T
        return np.array([np.interp(t, times, x) - x[0], np.interp(t, times, y) - y[0]])


@dataclass(frozen=True, eq=False)
class Obstacle:
    """A shape on the water, at rest as given; its id; the clearance (m) under which a hull is a near
    miss; and the path that moves it (None: it stays)."""

    id: str
    shape: Shape
    safe_distance: float = 0.5
    path: Path | None = None

    def at(self, t: float) -> Shape:
        """The shape where it is at t (s)."""
        return self.shape if self.path is None else self.shape.translated(self.path.offset(t))


def within_reach(centres: object, reach: Sequence[float], shapes: Sequence[Shape]) -> np.ndarray:
    """(N, M) bool: which centres (N, 2) may lie within ``reach`` (M,) m of each shape's region;
    false only where a cheap bound proves them farther. First the bounding circles, all at once
    (|c − b| − r_b ≥ reach); then, for a polygon or a shoreline (whose circle is the plane), the
    signed distances of the centres still in (sd ≥ reach). A hull whose every point lies within
    r_hull of its centre can touch or come within d of a shape only if its centre is within
    reach = r_hull + d."""
    c, reach = _points(centres), np.asarray(reach, dtype=float)
    bounds = [shape.bound() for shape in shapes]
    b = np.array([centre for centre, _ in bounds]).reshape(-1, 2)
    r = np.array([radius for _, radius in bounds])
    near = np.hypot(c[:, None, 0] - b[None, :, 0], c[:, None, 1] - b[None, :, 1]) - r < reach
    for m in np.flatnonzero(near.any(axis=0)).tolist():
        if isinstance(shapes[m], _Chain):
            rows = np.flatnonzero(near[:, m])
            near[rows, m] = shapes[m].signed_distance(c[rows]) < reach[m]
    return near

"""Planar poses, the docking geometry and the tracking error: one definition for the world
(capture), the agents (reference), the logs' figures and bags, and the live view's drawing.

A pose is (x, y, ψ): position in m and heading in rad of a frame, expressed in its parent frame.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, NamedTuple

from fleet.model import VesselParams, body_to_world, wrap_angle

if TYPE_CHECKING:  # the scenario validates with this module's geometry (fleet/obstacles.py)
    from fleet.scenario import DockingConfig, Scenario

# Frame names of the logs, the live view and the ROS 2 bags (docs/design.md, "Recording").
WORLD_FRAME = "world"  # W: x east, y north, z up (m)
PAPER_LINE_S = 40.0  # s: the paper's docking line, from its origin to the port (§4)


def body_frame(vessel: str) -> str:
    """The name of vessel ``vessel``'s body frame B: x forward, y to port, z up."""
    return f"usv_{vessel}"


class Pose(NamedTuple):
    x: float
    y: float
    psi: float


def compose(a_W: Pose, b_A: Pose) -> Pose:
    """Pose of frame B in W, from frame A in W and frame B in A."""
    return compose_all(a_W, (b_A,))[0]


def compose_all(a_W: Pose, bs_A: Iterable[tuple[float, float, float]]) -> list[Pose]:
    """:func:`compose` of A with each pose (x, y, ψ) in A: A's rotation is computed once."""
    c, s = math.cos(a_W.psi), math.sin(a_W.psi)  # body_to_world's, for every pose
    return [Pose(a_W.x + (c * x - s * y), a_W.y + (s * x + c * y), wrap_angle(a_W.psi + psi))
            for x, y, psi in bs_A]


def relative(a_W: Pose, b_W: Pose) -> Pose:
    """Pose of frame B expressed in frame A (both given in W)."""
    c, s = math.cos(a_W.psi), math.sin(a_W.psi)
    dx, dy = b_W.x - a_W.x, b_W.y - a_W.y
    return Pose(c * dx + s * dy, -s * dx + c * dy, wrap_angle(b_W.psi - a_W.psi))


class DockingGeometry(NamedTuple):
    """The port (where the docking vessel's centre latches) and the line's origin, both in W."""

    port_W: Pose
    origin_W: Pose


def docking_geometry(scenario: Scenario, vessel: str | None = None,
                     host_W: Pose | None = None) -> DockingGeometry | None:
    """Where ``vessel`` docks, in W: the scenario's fixed dock, or the port on its host at the host's
    pose ``host_W`` (the true pose in the world and the logs, the sensed one in an agent).

    None when the scenario has no docking, the vessel does not dock, or its host's pose is not
    given (it does not sense its host). ``docking_geometry(scenario)`` is the fixed dock
    alone. The fixed dock's port is the scenario's pose as written: the world moors the vessel there.
    """
    d = scenario.docking
    if d is None:
        return None
    if d.port is not None:
        return port_geometry(d)
    if vessel is None or host_W is None or scenario.host_of(vessel) is None:
        return None
    return port_geometry(d, host_W, scenario.host_is_ahead(vessel))


def port_geometry(d: DockingConfig, host_W: Pose | None = None, host_ahead: bool = True) -> DockingGeometry:
    """The port and the line's origin of a ``[docking]`` table: its fixed dock, or else the port on a
    host at ``host_W`` (``host_ahead``: the host lies further along the line than the docker)."""
    if d.port is not None:
        port_W = Pose(*d.port)
        return DockingGeometry(port_W, compose(port_W, Pose(d.approach[0], d.approach[1], 0.0)))
    return _on_host(host_W, d.host_port, d.approach, host_ahead)


def _on_host(host_W: Pose, host_port_H: tuple[float, float, float], approach_P: tuple[float, float],
             host_ahead: bool) -> DockingGeometry:
    """Port and line origin from the host's pose.

    host_port_H: port in the host frame H; approach_P: origin offset from the port in the port
    frame P (P has the host's heading). For a host that lies behind the docking vessel along the
    line, the x components are mirrored so the vessel latches onto the host's bow instead.
    """
    sign = 1.0 if host_ahead else -1.0
    port_W = compose(host_W, Pose(sign * host_port_H[0], host_port_H[1], host_port_H[2]))
    origin_W = compose(port_W, Pose(sign * approach_P[0], approach_P[1], 0.0))
    return DockingGeometry(port_W, origin_W)


def tracking_error(true_W: Sequence[float], ref_W: Sequence[float]) -> Pose:
    """The tracking error e = true pose − tracked reference (x, y in m, ψ wrapped, rad), in W: what
    the paper's error figures plot, the outcome's maxima, the live view's and the plots' curves."""
    return Pose(true_W[0] - ref_W[0], true_W[1] - ref_W[1], wrap_angle(true_W[2] - ref_W[2]))


def cross_track(q: Sequence[float], a: Sequence[float], b: Sequence[float]) -> float:
    """m from the point q to the line through a and b, |(q − a) × (b − a)| / |b − a| (positions in W);
    a line of no length: the distance from b."""
    length = math.hypot(b[0] - a[0], b[1] - a[1])
    if length == 0.0:
        return math.hypot(q[0] - b[0], q[1] - b[1])
    return abs((q[0] - a[0]) * (b[1] - a[1]) - (q[1] - a[1]) * (b[0] - a[0])) / length


CONTACT_MARGIN = 0.03  # m: hulls are shrunk by this much on every side for contact (a latched pair touches)


def contact_hull(p: VesselParams) -> tuple[float, float]:
    """(length, width) in m of the hull the world tests contact with (collisions, near misses of
    obstacles, the scenario's start): the model's b × a, shrunk by :data:`CONTACT_MARGIN` on every side."""
    return p.b - 2 * CONTACT_MARGIN, p.a - 2 * CONTACT_MARGIN


def hull_corners(pose_W: Pose, length: float, width: float) -> list[tuple[float, float]]:
    """Corners (m, in W) of a rectangular hull of length × width centred on the pose."""
    pts = []
    for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1)):
        dx, dy = body_to_world(sx * length / 2, sy * width / 2, pose_W.psi)
        pts.append((pose_W.x + dx, pose_W.y + dy))
    return pts


def hulls_overlap(a_W: Pose, b_W: Pose, length: float, width: float) -> bool:
    """Whether two rectangular hulls intersect (separating-axis test)."""
    ca, cb = hull_corners(a_W, length, width), hull_corners(b_W, length, width)
    for psi in (a_W.psi, a_W.psi + math.pi / 2, b_W.psi, b_W.psi + math.pi / 2):
        ax, ay = math.cos(psi), math.sin(psi)
        pa = [ax * x + ay * y for x, y in ca]
        pb = [ax * x + ay * y for x, y in cb]
        if max(pa) <= min(pb) or max(pb) <= min(pa):
            return False
    return True

"""A route from a vessel's briefing: its waypoints (or its goal), sailed leg by leg, then held.

The part of the paper's brain that sails to what the task asks of one vessel when that is a place,
not a line (``station_keeping``, ``waypoints``): each leg is a straight reference from where the
last one ended to the next target at a constant speed, headed as the target is, then held there.
The next leg starts once the vessel's sensed position is within half the briefing's radius of the
target, so that the target is passed with a margin; the last target is held.
"""

from __future__ import annotations

import math

import numpy as np

from fleet.geometry import Pose
from fleet.task import Briefing
from vessel_agent.docking import Segment, segment_at_speed


class Route:
    """Targets (poses in W) sailed in order at ``speed`` m/s; each counts as reached within ``reach`` m."""

    def __init__(self, targets: tuple[Pose, ...], reach: float, speed: float) -> None:
        self.targets, self.reach, self.speed = targets, reach, speed
        self.leg = 0  # the target sailed for
        self.segment: Segment | None = None
        self.since_tick = 0

    @classmethod
    def of(cls, briefing: Briefing, speed: float) -> "Route | None":
        """The route a briefing asks for (None: it names no place to go)."""
        if briefing.goal is not None:
            return cls((briefing.goal,), (briefing.radius or 0.5) / 2, speed)
        if briefing.waypoints:
            return cls(briefing.waypoints, (briefing.radius or 1.0) / 2, speed)
        return None

    def reference(self, tick: int, nav: np.ndarray, steps: np.ndarray, dt: float) -> np.ndarray:
        """[x, y, ψ] in W at ticks n … n+Np (``steps``: 0 … Np), from the sensed state ``nav``."""
        target = self.targets[self.leg]
        if self.segment is None:
            self._start(Pose(nav[0], nav[1], nav[2]), tick)
        elif self.leg + 1 < len(self.targets) and math.hypot(nav[0] - target.x, nav[1] - target.y) < self.reach:
            self.leg += 1
            self._start(target, tick)
        t = (tick - self.since_tick) * dt
        return np.array([self.segment.at(t + i * dt) for i in steps])

    def _start(self, start: Pose, tick: int) -> None:
        self.segment, self.since_tick = segment_at_speed(start, self.targets[self.leg], self.speed), tick

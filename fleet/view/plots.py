"""Per-vessel plot channels of the live view: tracking errors and thrusts (pure).

A vessel's tracking error at tick n is its true pose (``truth`` of tick n) minus the reference its
agent tracked at that tick (``status.ref`` of tick n): ``fleet.geometry.tracking_error``, the paper's error
figures (docs/design.md, "Decisions where the paper is silent"). Truth and status of a tick may
arrive in either order; the error is drawn once both are in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from fleet.geometry import tracking_error
from fleet.protocol import Status, Truth
from world.foxglove import TIME, VizMessage, seconds_to_ns, stamp

TRACKING_ERROR = "fleet.TrackingError"
THRUST = "fleet.Thrust"

_NUM = {"type": "number"}
SCHEMAS: dict[str, dict[str, Any]] = {
    TRACKING_ERROR: {
        "title": TRACKING_ERROR, "type": "object",
        "description": "True pose minus the tracked reference, in the world frame W",
        "properties": {"timestamp": TIME, "phase": {"type": "string"}, "x": _NUM, "y": _NUM, "distance": _NUM,
                       "psi_deg": _NUM},
        "required": ["timestamp", "phase", "x", "y", "distance", "psi_deg"],
    },
    THRUST: {
        "title": THRUST, "type": "object",
        "description": "Thrust applied over the tick (N): left, right, front, rear",
        "properties": {"timestamp": TIME, "f1": _NUM, "f2": _NUM, "f3": _NUM, "f4": _NUM},
        "required": ["timestamp", "f1", "f2", "f3", "f4"],
    },
}


def tracking_plot_topic(vessel: str) -> str:
    return f"/viz/usv/{vessel}/tracking"


def thrust_plot_topic(vessel: str) -> str:
    return f"/viz/usv/{vessel}/thrust"


@dataclass
class TrackingPlots:
    """Pairs each vessel's truth and status by tick; holds only the latest of each."""

    dt_control_s: float
    _truth: dict[str, Truth] = field(default_factory=dict)
    _status: dict[str, Status] = field(default_factory=dict)

    def reset(self) -> None:
        """Forget what was paired (after a seek in a log)."""
        self._truth.clear()
        self._status.clear()

    def derive(self, vessel: str, msg: Truth | Status) -> list[VizMessage]:
        out: list[VizMessage] = []
        if isinstance(msg, Truth):
            self._truth[vessel] = msg
            f1, f2, f3, f4 = msg.thrust
            out.append(VizMessage(thrust_plot_topic(vessel), THRUST, {
                "timestamp": stamp(seconds_to_ns(msg.t)), "f1": f1, "f2": f2, "f3": f3, "f4": f4}))
        else:
            self._status[vessel] = msg
        truth, status = self._truth.get(vessel), self._status.get(vessel)
        if truth is not None and status is not None and truth.tick == status.tick:
            e = tracking_error(truth.state, status.ref)
            out.append(VizMessage(tracking_plot_topic(vessel), TRACKING_ERROR, {
                "timestamp": stamp(seconds_to_ns(status.tick * self.dt_control_s)), "phase": status.phase,
                "x": e.x, "y": e.y, "distance": math.hypot(e.x, e.y), "psi_deg": math.degrees(e.psi)}))
        return out

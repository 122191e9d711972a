"""Disturbances of a scenario, evaluated per vessel and tick (pure: time and attempts passed in).

- ``force``: a constant [X, Y, N] (N, N·m) in the body frame, or [X, Y, N] in the world frame
  (rotated into the body frame every tick) — wind or the paper's "current + wind" (eq. 28).
- ``current``: a water velocity [u_c, v_c] (m/s) in W; with linear damping it pushes with
  τ_d = D ν_c expressed in the body frame.
- ``displacement``: [dx, dy, dψ] added once to the true pose at ``start`` (world or body frame).
- ``sensor_bias`` / ``sensor_noise``: added to the vessel's navigation [x, y, ψ] (bias, or the std
  of Gaussian noise).
With ``attempt`` set, a disturbance acts in that attempt and later ones, timed from each attempt's
start; otherwise it is timed from t = 0.
"""

from __future__ import annotations

from fleet.model import VesselParams, world_to_body
from fleet.scenario import Disturbance


def local_time(d: Disturbance, t: float, attempt: int, attempt_start: float | None) -> float | None:
    """Time (s) on the disturbance's own clock, or None if it does not apply now."""
    if d.attempt is None:
        return t
    if attempt < d.attempt or attempt_start is None:
        return None
    return t - attempt_start


def active(d: Disturbance, t_local: float | None) -> bool:
    return t_local is not None and t_local >= d.start and (d.stop is None or t_local < d.stop)


def body_disturbance(d: Disturbance, psi: float, p: VesselParams) -> list[float]:
    """τ_d = [X, Y, N] in the body frame of a vessel with heading ψ, for force and current."""
    if d.kind == "force":
        X, Y, N = d.value
        if d.frame == "world":
            X, Y = world_to_body(X, Y, psi)
        return [X, Y, N]
    if d.kind == "current":
        u_c, v_c = world_to_body(d.value[0], d.value[1], psi)
        return [p.Xu * u_c, p.Yv * v_c, 0.0]
    return [0.0, 0.0, 0.0]

"""Where and when a disturbance acts (docs/design.md, "The sea"): its window, on its own clock.

With ``attempt`` set, a component acts in that attempt and later ones, timed from each attempt's
start; otherwise it is timed from t = 0. Pure: time and attempts passed in.
"""

from __future__ import annotations

from fleet.scenario import DisturbanceTable


def local_time(d: DisturbanceTable, t: float, attempt: int, attempt_start: float | None) -> float | None:
    """Time (s) on the component's own clock, or None if it does not apply now."""
    if d.attempt is None:
        return t
    if attempt < d.attempt or attempt_start is None:
        return None
    return t - attempt_start


def active(d: DisturbanceTable, t_local: float | None) -> bool:
    return t_local is not None and t_local >= d.start and (d.stop is None or t_local < d.stop)

"""Domain randomization: each episode's scenario drawn from ranges of its keys (docs/design.md,
"Environments").

A range is given for a scenario key as ``fleet run --set`` names it — ``"vessel[0].pose"``,
``"disturbance[1].speed"`` — as ``[low, high]``: two numbers, or two lists of numbers of one length
(a box, drawn on each axis); integers draw integers, both ends included. ``reset(seed=s)`` draws every key uniformly within its range, in the
order given, from the stream ``randomize`` of the seed ``s`` (:func:`fleet.disturbance.stream`): the
same seed draws the same episode, and the draw never changes any disturbance's own stream.
"""

from __future__ import annotations

from typing import Any, Mapping

import numpy as np

from fleet.disturbance import stream
from fleet.run.sweep import SweepError, parse_set

STREAM = "randomize"

Ranges = dict[str, tuple[np.ndarray, np.ndarray]]  # key → (low, high): float or int arrays, 0-d or 1-d


def ranges_of(given: Mapping[str, Any]) -> Ranges:
    """The ranges of the option ``randomize``, checked: ValueError, one line naming the key."""
    if not isinstance(given, Mapping):
        raise ValueError(f"option randomize: expected a table of key → [low, high], not {type(given).__name__}")
    out: Ranges = {}
    for key, bounds in given.items():
        where = f"option randomize.{key}"
        try:
            parse_set(f"{key}=0")
        except SweepError as exc:
            raise ValueError(f"{where}: {str(exc).partition(': ')[2]}") from None
        if not isinstance(bounds, (list, tuple)) or len(bounds) != 2:
            raise ValueError(f"{where}: expected [low, high]")
        whole = all(isinstance(x, int) and not isinstance(x, bool)
                    for b in bounds for x in (b if isinstance(b, (list, tuple)) else [b]))
        try:
            lo, hi = (np.array(b, dtype=np.int64 if whole else float) for b in bounds)
        except (TypeError, ValueError, OverflowError):
            raise ValueError(f"{where}: low and high are numbers, or lists of numbers of one length") from None
        if lo.shape != hi.shape or lo.ndim > 1 or not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise ValueError(f"{where}: low and high are finite numbers, or lists of numbers of one length")
        if np.any(lo > hi):
            raise ValueError(f"{where}: low {bounds[0]!r} is above high {bounds[1]!r}")
        out[key] = (lo, hi)
    return out


def draw(ranges: Ranges, seed: int) -> dict[str, Any]:
    """Each key's value for the episode of ``seed``: a float, or a list of floats."""
    rng = stream(seed, STREAM)
    drawn: dict[str, Any] = {}
    for key, (lo, hi) in ranges.items():
        drawn[key] = _value(rng.integers(lo, hi, endpoint=True) if lo.dtype.kind == "i" else rng.uniform(lo, hi))
    return drawn


def corners(ranges: Ranges) -> list[dict[str, Any]]:
    """The ranges' lows and their highs, as two draws: what the environment checks the scenario takes."""
    return [{k: _value(lo) for k, (lo, _) in ranges.items()}, {k: _value(hi) for k, (_, hi) in ranges.items()}]


def _value(x: np.ndarray) -> Any:
    """A TOML value: a number, or a list of numbers (ints stay ints)."""
    return np.asarray(x).tolist()

"""Who is near whom: the pairs of vessels the world compares, without comparing every pair of a large fleet.

The sensing of neighbours, the radio and the contacts each decide who is within some reach of whom.
:func:`candidate_pairs` gives them a superset of the pairs within reach, and each decides on those
by its own arithmetic, the same as on every pair: a spatial index changes no number.
"""

from __future__ import annotations

import numpy as np

GRID_FROM = 48  # vessels: from this many on, the candidate pairs come from a grid, not every pair


def candidate_pairs(x: np.ndarray, y: np.ndarray, reach: float) -> tuple[np.ndarray, np.ndarray]:
    """The pairs (a, b) of different vessels that may be within ``reach`` of each other, sorted by a
    then b: every pair for a small fleet; for a large one, those in the same or adjacent cells of a
    grid of cells a little wider than ``reach`` (O(N) in a fleet spread out, not O(N²)). A superset:
    the caller decides who is within reach, by the same arithmetic either way."""
    n = len(x)
    if n < GRID_FROM:
        a, b = np.nonzero(~np.eye(n, dtype=bool))
        return a, b
    cell = reach * (1.0 + 1e-6)  # no rounding puts two points within reach two cells apart
    cx, cy = np.floor(x / cell).astype(np.int64), np.floor(y / cell).astype(np.int64)
    cy = cy - cy.min() + 1
    width = int(cy.max()) + 2
    key = cx * width + cy
    order = np.argsort(key, kind="stable")
    keys = key[order]
    firsts, seconds = [], []
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            target = key + (dx * width + dy)
            lo, hi = np.searchsorted(keys, target, "left"), np.searchsorted(keys, target, "right")
            counts = hi - lo
            total = int(counts.sum())
            if not total:
                continue
            first = np.repeat(np.arange(n), counts)
            offsets = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
            firsts.append(first)
            seconds.append(order[np.repeat(lo, counts) + offsets])
    a, b = np.concatenate(firsts), np.concatenate(seconds)
    apart = a != b
    a, b = a[apart], b[apart]
    by = np.lexsort((b, a))
    return a[by], b[by]

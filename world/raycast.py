"""A 2-D scan by rays, vectorised over vessels, beams and what they hit (docs/design.md, "Sensors").

Every vessel casts B beams from its centre at body bearings φ_k = φ_0 + k Δφ (0 ahead, positive to
port). What a beam can hit is a disc (a buoy) or a segment (an edge of a pier, a shoreline, another
hull). Rather than test every beam against everything, each (vessel, item) pair in range is drawn
onto the beams it covers — the angular interval the item subtends seen from the vessel: a disc of
radius r at distance d spans its bearing ± asin(r/d), a segment the shorter arc between its ends'
bearings — and only those beams are intersected with it:

- disc: t = u·c − √(r² − (u × c)²), with c the centre relative to the vessel and u the beam's unit
  direction (no return if the root is imaginary, or t < 0);
- segment a + s e, s ∈ [0, 1]: t = ((a − o) × e) / (u × e), s = ((a − o) × u) / (u × e).

A beam reads the least t of its hits, at most its maximum range. The work grows with the beams the
items cover, not with beams × items.
"""

from __future__ import annotations

import math

import numpy as np

from fleet.model import wrap_angles


def bearings(beams: int, fov: float) -> tuple[float, float]:
    """(φ_0, Δφ): the first beam's body bearing and the step, for ``beams`` over ``fov`` centred ahead
    (a full circle: from −π, the last beam one step short of +π)."""
    full = fov >= 2 * math.pi - 1e-12
    if full:
        return -math.pi, 2 * math.pi / beams
    if beams == 1:
        return 0.0, 0.0
    return -fov / 2, fov / (beams - 1)


def hulls(states: np.ndarray, length: float, width: float) -> np.ndarray:
    """(N, 4, 2): the corners of each hull (length along its heading, width across) about the poses
    ``states[:, :3]``, counter-clockwise from the front on the port side (as fleet.geometry.hull_corners)."""
    local = np.array([[length / 2, width / 2], [-length / 2, width / 2], [-length / 2, -width / 2],
                      [length / 2, -width / 2]])
    c, s = np.cos(states[:, 2])[:, None], np.sin(states[:, 2])[:, None]
    x = states[:, 0:1] + c * local[:, 0] - s * local[:, 1]
    y = states[:, 1:2] + s * local[:, 0] + c * local[:, 1]
    return np.stack([x, y], axis=2)


def scan(origins: np.ndarray, headings: np.ndarray, beams: int, fov: float, range_max: float,
         discs: np.ndarray, segments: np.ndarray, hulls: np.ndarray | None = None) -> np.ndarray:
    """(N, B) ranges (m) of the beams of vessels at ``origins`` (N, 2) with ``headings`` (N,) in W.

    ``discs`` (C, 3): [x, y, r]; ``segments`` (S, 4): [a_x, a_y, e_x, e_y]; ``hulls`` (N, 4, 2): each
    vessel's hull corners, counter-clockwise (a vessel's beams go through its own; another's return
    from its outward side)."""
    n = len(origins)
    phi0, step = bearings(beams, fov)
    full = fov >= 2 * math.pi - 1e-12
    out = np.full((n, beams), np.inf)
    o = np.asarray(origins, dtype=float).reshape(n, 2)
    psi = np.asarray(headings, dtype=float).reshape(n)
    pair_vessel, pair_lo, pair_hi, pair_item, pair_kind = [], [], [], [], []

    if len(discs):  # each disc's interval from each vessel
        rel = discs[None, :, :2] - o[:, None, :]  # (N, C, 2)
        d = np.hypot(rel[..., 0], rel[..., 1])
        r = discs[None, :, 2]
        inside = d <= r
        if inside.any():  # a hull in a buoy: every beam reads 0
            out[inside.any(axis=1)] = 0.0
        near = ~inside & (d - r <= range_max)
        i, c = np.nonzero(near)
        half = np.arcsin(np.clip(r[0, c] / d[i, c], 0.0, 1.0))
        theta = wrap_angles(np.arctan2(rel[i, c, 1], rel[i, c, 0]) - psi[i])
        pair_vessel.append(i), pair_lo.append(theta - half), pair_hi.append(theta + half)
        pair_item.append(c), pair_kind.append(np.zeros(len(i), dtype=np.int8))

    i_seg, k_seg = [], []
    if len(segments):  # the obstacles' edges within range of their bounding circles
        mid = segments[:, :2] + segments[:, 2:] / 2
        gap = mid[None, :, :] - o[:, None, :]
        half = np.hypot(segments[:, 2], segments[:, 3]) / 2
        i, k = np.nonzero(np.hypot(gap[..., 0], gap[..., 1]) - half[None, :] <= range_max)
        i_seg.append(i), k_seg.append(k)
    if hulls is not None and n > 1:  # the other hulls within range, their edges facing the vessel
        corners = np.asarray(hulls, dtype=float).reshape(n, 4, 2)
        centre = corners.mean(axis=1)
        reach = np.hypot(*(corners[:, 0] - centre).T)
        d = np.hypot(centre[None, :, 0] - o[:, None, 0], centre[None, :, 1] - o[:, None, 1])
        near = d - reach[None, :] <= range_max
        np.fill_diagonal(near, False)
        i, j = np.nonzero(near)
        a = corners[j]  # (P, 4, 2)
        e = np.roll(corners, -1, axis=1)[j] - a
        w = a - o[i][:, None, :]
        facing = w[..., 0] * e[..., 1] - w[..., 1] * e[..., 0] < 0
        p, q = np.nonzero(facing)
        hull_segments = np.concatenate([a[p, q], e[p, q]], axis=1)
        base = len(segments)
        segments = np.concatenate([segments.reshape(-1, 4), hull_segments]) if len(hull_segments) else segments
        i_seg.append(i[p]), k_seg.append(base + np.arange(len(p)))
    if i_seg:  # each segment's interval, the shorter arc between its ends
        i, k = np.concatenate(i_seg), np.concatenate(k_seg)
        p1 = segments[k, :2] - o[i]
        p2 = p1 + segments[k, 2:]
        t1 = np.arctan2(p1[:, 1], p1[:, 0])
        span = wrap_angles(np.arctan2(p2[:, 1], p2[:, 0]) - t1)
        start = wrap_angles(t1 - psi[i])
        pair_vessel.append(i), pair_lo.append(np.minimum(start, start + span))
        pair_hi.append(np.maximum(start, start + span)), pair_item.append(k)
        pair_kind.append(np.ones(len(i), dtype=np.int8))

    if pair_vessel:
        vessel, lo, hi = np.concatenate(pair_vessel), np.concatenate(pair_lo), np.concatenate(pair_hi)
        item, kind = np.concatenate(pair_item), np.concatenate(pair_kind)
        if step > 0:
            k_lo = np.ceil((lo - phi0) / step - 1e-9).astype(np.int64)
            k_hi = np.floor((hi - phi0) / step + 1e-9).astype(np.int64)
        else:  # one beam, straight ahead
            k_lo = k_hi = np.where((lo <= 0) & (hi >= 0), 0, 1).astype(np.int64)
        if not full:
            k_lo, k_hi = np.maximum(k_lo, 0), np.minimum(k_hi, beams - 1)
        count = np.maximum(k_hi - k_lo + 1, 0)
        count = np.minimum(count, beams)
        rows = np.repeat(np.arange(len(vessel)), count)
        first = np.repeat(np.cumsum(count) - count, count)
        beam = k_lo[rows] + (np.arange(len(rows)) - first)
        if full:
            beam %= beams
        v = vessel[rows]
        angle = psi[v] + phi0 + beam * step
        u = np.stack([np.cos(angle), np.sin(angle)], axis=1)
        t = np.full(len(rows), np.inf)
        is_disc = kind[rows] == 0
        if is_disc.any():
            dr = np.flatnonzero(is_disc)
            disc = discs[item[rows[dr]]]
            c = disc[:, :2] - o[v[dr]]
            along = u[dr, 0] * c[:, 0] + u[dr, 1] * c[:, 1]
            across = u[dr, 0] * c[:, 1] - u[dr, 1] * c[:, 0]
            root = disc[:, 2] ** 2 - across ** 2
            hit = (root >= 0) & (along > 0)
            t[dr[hit]] = along[hit] - np.sqrt(root[hit])
        if (~is_disc).any():
            sr = np.flatnonzero(~is_disc)
            seg = segments[item[rows[sr]]]
            w = seg[:, :2] - o[v[sr]]
            ex, ey = seg[:, 2], seg[:, 3]
            denom = u[sr, 0] * ey - u[sr, 1] * ex
            with np.errstate(divide="ignore", invalid="ignore"):
                tt = (w[:, 0] * ey - w[:, 1] * ex) / denom
                ss = (w[:, 0] * u[sr, 1] - w[:, 1] * u[sr, 0]) / denom
            hit = (denom != 0) & (tt >= 0) & (ss >= 0) & (ss <= 1)
            t[sr[hit]] = tt[hit]
        np.minimum.at(out, (v, beam), t)
    return np.minimum(out, range_max)

"""The paper's figures from a recorded run (``fleet bag plot``), rendered with matplotlib's Agg canvas.

Figures, each made only when the log holds its data:

- ``trajectories.png`` — true paths in W with hull rectangles every few seconds (≥ 5 s), the formation line
  (or, for a fixed dock, the docking line), start ○ and end □ markers (paper Fig. 7, 16), and the
  scenario's obstacles: circles and polygons filled, shorelines as lines with their land side
  hatched, a moving one where it starts and its path dashed;
- ``distances.png`` — pairwise centre distances against formation.safe_distance (Fig. 8);
- ``velocities.png`` — u, v, r against time per vessel (Fig. 9);
- ``tracking_<id>.png`` — per docking vessel, errors x, y, ψ (truth pose − status.ref, paired by
  tick) while in phase ``docking``, against time since the attempt started, one line per attempt
  (Fig. 10–15).
"""

from __future__ import annotations

import itertools
import math
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import matplotlib
import numpy as np
from matplotlib.artist import Artist
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon

from fleet import drawing, obstacles
from fleet.geometry import Pose, docking_geometry, hull_corners, tracking_error
from fleet.logs.export import output_folder
from fleet.logs.reader import LogContents, read_log
from fleet.protocol import Status, Truth
from fleet.scenario import Scenario

HULL_EVERY_S = 5.0  # s between drawn hull rectangles, at least
HULLS_PER_TRACK = 12  # at most about this many per vessel on long runs
DPI = 120


@dataclass
class _Track:
    """True trajectory of one vessel, by tick."""

    tick: list[int] = field(default_factory=list)
    t_s: list[float] = field(default_factory=list)
    state: list[list[float]] = field(default_factory=list)  # [x, y, ψ, u, v, r]

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.asarray(self.t_s), np.asarray(self.state).reshape(-1, 6)


def _tracks(contents: LogContents) -> dict[str, _Track]:
    tracks: dict[str, _Track] = defaultdict(_Track)
    seen: set[tuple[str, int]] = set()
    for _, info, msg in contents.decoded(Truth):
        assert isinstance(msg, Truth) and info.vessel is not None
        if (info.vessel, msg.tick) in seen:
            continue
        seen.add((info.vessel, msg.tick))
        track = tracks[info.vessel]
        track.tick.append(msg.tick)
        track.t_s.append(msg.t)
        track.state.append(msg.state)
    return dict(sorted(tracks.items()))


def _hull_outline(x: float, y: float, psi: float, length_m: float, width_m: float) -> np.ndarray:
    return np.array(hull_corners(Pose(x, y, psi), length_m, width_m))


def _figure(rows: int, height_in: float) -> tuple[Figure, Any]:
    """A figure rendered by the Agg canvas (no pyplot, no global backend switch)."""
    fig = Figure(figsize=(8, height_in))
    return fig, fig.subplots(rows, 1, sharex=True) if rows > 1 else fig.subplots()


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path


def draw_obstacles(ax: Axes, drawn: list[obstacles.Obstacle]) -> list[Artist]:
    """The obstacles on ``ax`` where they are at t = 0: a circle or a polygon filled, a shoreline as
    its line with its land side hatched (:func:`fleet.drawing.shoreline`); a moving one's path dashed,
    from its anchor (:func:`fleet.drawing.anchor`). Returns the artists added."""
    artists: list[Artist] = []
    for k, o in enumerate(drawn):
        shape, label = o.at(0.0), "obstacle" if k == 0 else None
        colour = drawing.BUOY_COLOUR if isinstance(shape, obstacles.Circle) else drawing.LAND_COLOUR
        if isinstance(shape, obstacles.Circle):
            artists.append(ax.add_patch(Circle(tuple(shape.centre), shape.radius, fc=colour, ec="none", label=label)))
        elif isinstance(shape, obstacles.Polygon):
            artists.append(ax.add_patch(Polygon(shape.points, closed=True, fc=colour, ec="none", label=label)))
        else:
            line, band = drawing.shoreline(shape)
            artists += ax.plot(line[:, 0], line[:, 1], color=colour, lw=1.5, label=label)
            artists += [ax.add_patch(Polygon(quad, closed=True, fill=False, hatch="////", lw=0, ec=colour))
                        for quad in band]
        if o.path is not None:
            x, y = drawing.anchor(shape)
            moved = o.path.rows[:, 1:] - o.path.rows[0, 1:]
            artists += ax.plot(x + moved[:, 0], y + moved[:, 1], "--", color=colour, lw=1)
    return artists


def _trajectories(tracks: dict[str, _Track], scenario: Scenario | None, out: Path) -> Path:
    length_m, width_m = (scenario.model.b, scenario.model.a) if scenario else (0.9, 0.45)
    fig, ax = _figure(1, 6)
    if scenario is not None:
        draw_obstacles(ax, [table.obstacle() for table in scenario.obstacle])
    dock = docking_geometry(scenario) if scenario is not None else None
    if dock is not None:
        (x, y, psi), origin = dock
        ax.plot([origin.x, x], [origin.y, y], "k--", lw=1, label="docking line")
        ax.add_patch(Polygon(_hull_outline(x, y, psi, length_m, width_m), closed=True, fill=False,
                             ec="k", ls=":", label="port"))
    elif scenario is not None:
        (x0, y0), (x1, y1) = scenario.formation.start, scenario.formation.end
        ax.plot([x0, x1], [y0, y1], "k--", lw=1, label="formation line")
    duration_s = max(tr.t_s[-1] - tr.t_s[0] for tr in tracks.values())
    hull_every_s = max(HULL_EVERY_S, math.ceil(duration_s / HULLS_PER_TRACK))
    colours = itertools.cycle(matplotlib.rcParams["axes.prop_cycle"].by_key()["color"])
    for (vessel, track), colour in zip(tracks.items(), colours):
        t_s, X = track.arrays()
        ax.plot(X[:, 0], X[:, 1], color=colour, lw=1.2, label=vessel)
        next_hull_s = -math.inf
        for t, (x, y, psi) in zip(t_s, X[:, :3]):
            if t >= next_hull_s:
                ax.add_patch(Polygon(_hull_outline(x, y, psi, length_m, width_m), closed=True, fill=False,
                                     ec=colour, lw=0.6, alpha=0.6))
                next_hull_s = t + hull_every_s
        ax.plot(X[0, 0], X[0, 1], "o", color=colour, mfc="none", ms=8)
        ax.plot(X[-1, 0], X[-1, 1], "s", color=colour, ms=6)
    ax.plot([], [], "ko", mfc="none", label="start")
    ax.plot([], [], "ks", label="end")
    ax.set(title=f"Trajectories (hull every {hull_every_s:g} s)", xlabel="x [m]", ylabel="y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    return _save(fig, out / "trajectories.png")


def _distances(tracks: dict[str, _Track], scenario: Scenario | None, out: Path) -> Path:
    """Every pair's centre distance; with more than 6 vessels the pairs are grey and the closest
    pair at each instant is drawn bold."""
    fig, ax = _figure(1, 4.5)
    by_tick = {v: dict(zip(tr.tick, zip(tr.t_s, tr.state))) for v, tr in tracks.items()}
    many = len(tracks) > 6
    closest: dict[int, tuple[float, float]] = {}  # tick → (t, smallest distance)
    for a, b in itertools.combinations(tracks, 2):
        common = sorted(set(by_tick[a]) & set(by_tick[b]))
        t_s = [by_tick[a][n][0] for n in common]
        d_m = [math.dist(by_tick[a][n][1][:2], by_tick[b][n][1][:2]) for n in common]
        for n, t, d in zip(common, t_s, d_m):
            if n not in closest or d < closest[n][1]:
                closest[n] = (t, d)
        ax.plot(t_s, d_m, lw=0.6 if many else 1.2, color="0.7" if many else None, label=None if many else f"{a}–{b}")
    if many:
        t_s, d_m = zip(*(closest[n] for n in sorted(closest)))
        ax.plot(t_s, d_m, color="k", lw=1.6, label="closest pair")
    if scenario is not None:
        ax.axhline(scenario.formation.safe_distance, color="r", ls="--", lw=1, label="safe distance")
    ax.set(title="Pairwise centre distances", xlabel="t [s]", ylabel="distance [m]")
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small", ncol=2)
    return _save(fig, out / "distances.png")


def _velocities(tracks: dict[str, _Track], out: Path) -> Path:
    fig, axes = _figure(3, 7)
    for vessel, track in tracks.items():
        t_s, X = track.arrays()
        for ax, column in zip(axes, (3, 4, 5)):
            ax.plot(t_s, X[:, column], lw=1.2, label=vessel)
    for ax, label in zip(axes, ("u (surge) [m/s]", "v (sway) [m/s]", "r (yaw rate) [rad/s]")):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].set_title("Body-frame velocities")
    axes[0].legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    return _save(fig, out / "velocities.png")


def tracking_errors(contents: LogContents) -> dict[str, dict[int, np.ndarray]]:
    """Docking tracking errors: per vessel, per attempt, rows [t since the attempt started (s),
    e_x (m), e_y (m), e_ψ (rad)] with e = truth pose − status.ref in W, paired by tick, for the
    ticks whose status phase is ``docking``."""
    return _tracking_errors(contents, _tracks(contents))


def _tracking_errors(contents: LogContents, tracks: dict[str, _Track]) -> dict[str, dict[int, np.ndarray]]:
    truth_by_tick = {v: dict(zip(tr.tick, zip(tr.t_s, tr.state))) for v, tr in tracks.items()}
    rows: dict[str, dict[int, list[tuple[float, float, float, float]]]] = defaultdict(lambda: defaultdict(list))
    start_s: dict[tuple[str, int], float] = {}
    seen: set[tuple[str, int]] = set()
    for _, info, msg in contents.decoded(Status):
        assert isinstance(msg, Status) and info.vessel is not None
        truth = truth_by_tick.get(info.vessel, {}).get(msg.tick)
        if msg.phase != "docking" or truth is None or (info.vessel, msg.tick) in seen:
            continue
        seen.add((info.vessel, msg.tick))
        t_s, state = truth
        t0 = start_s.setdefault((info.vessel, msg.attempt), t_s)
        rows[info.vessel][msg.attempt].append((t_s - t0, *tracking_error(state, msg.ref)))
    return {v: {k: np.asarray(r) for k, r in sorted(att.items())} for v, att in sorted(rows.items())}


def _tracking(vessel: str, attempts: dict[int, np.ndarray], out: Path) -> Path:
    fig, axes = _figure(3, 7)
    scale = (100.0, 100.0, 180.0 / math.pi)  # m → cm, rad → deg
    for attempt, e in attempts.items():
        for ax, column, k in zip(axes, (1, 2, 3), scale):
            ax.plot(e[:, 0], e[:, column] * k, lw=1.2, label=f"attempt {attempt}")
    for ax, label in zip(axes, ("x error [cm]", "y error [cm]", "ψ error [deg]")):
        ax.axhline(0.0, color="k", lw=0.5)
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f"{vessel}: docking tracking error (truth − reference) per attempt")
    axes[0].legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("time since the attempt started [s]")
    return _save(fig, out / f"tracking_{vessel}.png")


def plot_log(path: Path | str, outdir: Path | str) -> list[Path]:
    """Write the figures the log has data for into ``outdir``; return their paths."""
    contents = read_log(path)
    outdir = output_folder(outdir)
    scenario = contents.scenario()
    tracks = _tracks(contents)
    written: list[Path] = []
    if tracks:
        written.append(_trajectories(tracks, scenario, outdir))
        written.append(_velocities(tracks, outdir))
    if len(tracks) >= 2:
        written.append(_distances(tracks, scenario, outdir))
    for vessel, attempts in _tracking_errors(contents, tracks).items():
        written.append(_tracking(vessel, attempts, outdir))
    return written

"""A sweep's results: rates with Wilson intervals per swept value, CSV/Parquet tables and plots.

The statistics are pure (rows in, figures out); matplotlib and pyarrow are imported only where a plot
or a Parquet file is written.
"""

from __future__ import annotations

import csv
import json
import math
import statistics
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from fleet.run.sweep import format_value

Z95 = 1.959963984540054  # standard normal quantile of 0.975
BOOTSTRAP_RESAMPLES = 2000
SUMMARY_COLUMNS = ("key", "value", "runs", "success_rate", "success_lo", "success_hi", "ran",
                   "collision_free_rate", "collision_free_lo", "collision_free_hi", "min_distance_median_m",
                   "min_distance_min_m", "err_y_median_mm", "captured_attempt_median")
# (row column, axis label) of the figures plotted against each swept key, below the rates
METRICS = (("min_distance_m", "minimum distance (m)"), ("err_y_mm", "first-attempt lateral error (mm)"),
           ("captured_attempt", "attempt that captures"))


def wilson(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval (lo, hi) of a binomial proportion; 95 % for the default z; NaNs for n = 0."""
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4.0 * n * n)) / denom
    return max(0.0, min(p, centre - half)), min(1.0, max(p, centre + half))  # p inside despite rounding


def median_interval(values: list[float], resamples: int = BOOTSTRAP_RESAMPLES, seed: int = 0) -> tuple[float, float]:
    """95 % percentile-bootstrap interval (lo, hi) of the median, seeded (the same figures every time)."""
    if not values:
        return math.nan, math.nan
    rng = np.random.default_rng(seed)
    medians = np.median(rng.choice(np.asarray(values, dtype=float), (resamples, len(values))), axis=1)
    lo, hi = np.percentile(medians, [2.5, 97.5])
    return float(lo), float(hi)


def _present(rows: Iterable[dict[str, Any]], column: str) -> list[float]:
    return [r[column] for r in rows if r.get(column) is not None]


def _median(values: list[float]) -> float | None:
    return statistics.median(values) if values else None


def short(value: Any) -> str:
    """A tick label: numbers to 4 significant digits."""
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ",".join(short(v) for v in value) + "]"
    return format_value(value)


@dataclass(frozen=True)
class Group:
    """The runs of one value of one swept key. ``ran``: runs without an error; collision-free counts
    among those, success (``ok``) among all."""

    key: str
    value: str  # as on the command line
    label: str  # shorter: numbers to 4 significant digits
    runs: int
    ok: int
    ran: int
    collision_free: int
    min_distance_median_m: float | None
    min_distance_min_m: float | None
    err_y_median_mm: float | None
    captured_attempt_median: float | None

    @property
    def success(self) -> tuple[float, float, float]:
        """(rate, lo, hi), the interval 95 % Wilson."""
        return (self.ok / self.runs if self.runs else math.nan, *wilson(self.ok, self.runs))

    @property
    def collision_free_rate(self) -> tuple[float, float, float]:
        return (self.collision_free / self.ran if self.ran else math.nan, *wilson(self.collision_free, self.ran))

    def as_row(self) -> dict[str, Any]:
        (s, s_lo, s_hi), (c, c_lo, c_hi) = self.success, self.collision_free_rate
        return {"key": self.key, "value": self.value, "runs": self.runs, "success_rate": s, "success_lo": s_lo,
                "success_hi": s_hi, "ran": self.ran, "collision_free_rate": c, "collision_free_lo": c_lo,
                "collision_free_hi": c_hi, "min_distance_median_m": self.min_distance_median_m,
                "min_distance_min_m": self.min_distance_min_m, "err_y_median_mm": self.err_y_median_mm,
                "captured_attempt_median": self.captured_attempt_median}


def by_value(rows: list[dict[str, Any]], key: str | None) -> dict[str, list[dict[str, Any]]]:
    """Rows by the value they give ``key`` (its command-line form), in order of first appearance;
    ``key`` None: every row in one group "all"."""
    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault("all" if key is None else format_value(r[key]), []).append(r)
    return groups


def summarise_groups(rows: list[dict[str, Any]], keys: list[str]) -> list[Group]:
    """One :class:`Group` per value of each key (or one for all rows when ``keys`` is empty)."""
    out = []
    for key in keys or [None]:
        for value, group in by_value(rows, key).items():
            ran = [r for r in group if not r["error"]]
            distances = _present(ran, "min_distance_m")
            out.append(Group(
                key=key or "all", value=value, label=value if key is None else short(group[0][key]),
                runs=len(group), ok=sum(bool(r["ok"]) for r in group), ran=len(ran),
                collision_free=sum(r["collisions"] == 0 for r in ran),
                min_distance_median_m=_median(distances), min_distance_min_m=min(distances, default=None),
                err_y_median_mm=_median(_present(ran, "err_y_mm")),
                captured_attempt_median=_median(_present(ran, "captured_attempt"))))
    return out


def _cell(value: Any) -> Any:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, (list, dict)):
        return format_value(value)
    return value


def write_csv(path: Path, rows: list[dict[str, Any]], columns: list[str]) -> None:
    """Rows as CSV: empty cells for missing figures, arrays in their TOML form."""
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns)
        writer.writeheader()
        writer.writerows({c: _cell(r.get(c)) for c in columns} for r in rows)


def write_parquet(path: Path, rows: list[dict[str, Any]], columns: list[str]) -> bool:
    """Rows as Parquet when pyarrow imports (arrays in their TOML form); False if it does not."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        return False

    def plain(v: Any) -> Any:
        return format_value(v) if isinstance(v, (list, dict)) else v

    table = pa.table({c: pa.array([plain(r.get(c)) for r in rows]) for c in columns})
    pq.write_table(table, path)
    return True


def _positions(values: list[str]) -> tuple[list[float], bool]:
    """x positions of the values: the numbers themselves, or 0, 1, … for anything else."""
    try:
        parsed = [json.loads(v) for v in values]
    except ValueError:
        parsed = []
    if parsed and all(isinstance(p, (int, float)) and not isinstance(p, bool) for p in parsed):
        return [float(p) for p in parsed], True
    return [float(i) for i in range(len(values))], False


def _spans(centres: list[float], intervals: list[tuple[float, float]]) -> list[list[float]]:
    """matplotlib's yerr (below, above) of intervals around centres (never negative)."""
    return [[max(0.0, c - lo) for c, (lo, _) in zip(centres, intervals)],
            [max(0.0, hi - c) for c, (_, hi) in zip(centres, intervals)]]


def plot_sweep(rows: list[dict[str, Any]], keys: list[str], folder: Path) -> list[Path]:
    """One PNG per swept key in ``folder``: success and collision-free rates (95 % Wilson) and the
    median of each :data:`METRICS` figure that the runs have (95 % bootstrap interval) against the
    key's values."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for key in keys:
        groups = by_value(rows, key)
        labels = list(groups)
        x, numeric = _positions(labels)
        metrics = [(c, label) for c, label in METRICS if any(_present(g, c) for g in groups.values())]
        fig, axes = plt.subplots(1 + len(metrics), 1, figsize=(7, 2.6 * (1 + len(metrics))), sharex=True,
                                 squeeze=False)
        axes = axes[:, 0]
        fmt = "o-" if numeric else "o"
        summaries = [summarise_groups(g, [])[0] for g in groups.values()]
        shown = [("success", [g.success for g in summaries])]
        if any(g.min_distance_median_m is not None for g in summaries):  # vessels that can collide
            shown.append(("collision-free", [g.collision_free_rate for g in summaries]))
        for label, rates in shown:
            axes[0].errorbar(x, [r[0] for r in rates], yerr=_spans([r[0] for r in rates], [r[1:] for r in rates]),
                             fmt=fmt, capsize=4, label=label)
        axes[0].set_ylim(-0.05, 1.05)
        axes[0].set_ylabel("rate of runs\n(95 % Wilson)")
        axes[0].legend(loc="lower left", fontsize=8)
        for ax, (column, label) in zip(axes[1:], metrics):
            values = [_present([r for r in g if not r["error"]], column) for g in groups.values()]
            medians = [_median(v) if v else math.nan for v in values]
            spans = [median_interval(v) for v in values]
            ax.errorbar(x, medians, yerr=_spans(medians, spans), fmt=fmt, capsize=4)
            ax.set_ylabel(f"{label}\nmedian, 95 % bootstrap")
        if not numeric:
            axes[-1].set_xticks(x, [short(g[0][key]) for g in groups.values()], rotation=20, ha="right", fontsize=8)
        axes[-1].set_xlabel(key)
        fig.suptitle(f"{len(rows)} runs against {key}")
        fig.tight_layout()
        path = folder / f"{''.join(c if c.isalnum() or c in '-_' else '_' for c in key)}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        written.append(path)
    return written

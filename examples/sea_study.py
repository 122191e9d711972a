"""Docking in a rising sea: `fleet sweep docking-waves` over the waves' Hs × brain × seeds, and its plot.

The scenario ``docking-waves`` rehearses the paper's fixed-port docking line three times in a
short-crested JONSWAP sea (Tp 1 s, across the line) and a 3 m/s wind gusting from the north. This
runs, through the command line a user types,

    fleet sweep docking-waves --set 'disturbance[0].hs=…' --set 'brain="paper","pid","consensus"' --seeds 1..N

then reads its ``results.csv`` and draws, for each brain against Hs, the share of runs that captured
at each attempt (with 95 % Wilson intervals) and the attempt-1 cross-track error (the largest |y| on
the steady part of the line: the median and the range over the seeds). It prints the table and the
sweep's wall time.

    python examples/sea_study.py --out runs/sea-study --plot docs/img/sea-study.png
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import time
import tomllib
from pathlib import Path

from fleet.run.sweep_report import wilson

HS = "disturbance[0].hs"
BRAINS = ("paper", "pid", "consensus")


def cell(text: str):
    """A results.csv cell: empty, a string as it is, or a TOML literal (a number, an array)."""
    if text == "":
        return None
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def sweep(out: Path, heights: list[float], seeds: int, jobs: int | None) -> float:
    """Run the sweep into ``out``; its wall time, s (a sweep run again resumes from its cache)."""
    command = [sys.executable, "-m", "fleet", "sweep", "docking-waves",
               "--set", f"{HS}={','.join(repr(h) for h in heights)}",
               "--set", "brain=" + ",".join(f'"{b}"' for b in BRAINS), "--seeds", f"1..{seeds}", "--out", str(out)]
    command += ["--jobs", str(jobs)] if jobs else []
    print("$", " ".join(command[2:]), flush=True)
    start = time.monotonic()
    proc = subprocess.run(command)
    if proc.returncode != 0:
        sys.exit(f"fleet sweep exited {proc.returncode}")
    return time.monotonic() - start


def read(out: Path) -> dict[tuple[str, float], list[dict]]:
    """(brain, Hs) → its runs: captured_by_attempt and err_y_mm."""
    groups: dict[tuple[str, float], list[dict]] = {}
    with open(out / "results.csv", newline="") as f:
        for row in csv.DictReader(f):
            groups.setdefault((cell(row["brain"]), cell(row[HS])), []).append(
                {"captured": cell(row["captured_by_attempt"]) or [], "err_y_mm": cell(row["err_y_mm"])})
    return groups


def plot(path: Path, groups: dict[tuple[str, float], list[dict]], heights: list[float], attempts: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (capture, error) = plt.subplots(1, 2, figsize=(11, 4.2))
    cm = [100 * h for h in heights]
    styles = ("-", "--", ":")
    for b, brain in enumerate(BRAINS):
        colour = f"C{b}"
        runs = [groups[(brain, h)] for h in heights]
        for k in range(attempts):
            hits = [sum(len(r["captured"]) > k and r["captured"][k] for r in rs) for rs in runs]
            capture.plot(cm, [h / len(rs) for h, rs in zip(hits, runs)], color=colour, linestyle=styles[k % 3],
                         marker="o", markersize=3, label=f"{brain}, attempt {k + 1}")
            if k == 0:  # the 95 % Wilson band of attempt 1
                lo, hi = zip(*(wilson(h, len(rs)) for h, rs in zip(hits, runs)))
                capture.fill_between(cm, lo, hi, color=colour, alpha=0.12, linewidth=0)
        errs = [sorted(r["err_y_mm"] for r in rs if r["err_y_mm"] is not None) for rs in runs]
        shown = [(c + (b - 1) * 0.2, e) for c, e in zip(cm, errs) if e]  # side by side, not on top of each other
        if shown:
            med = [e[len(e) // 2] for _, e in shown]
            error.errorbar([c for c, _ in shown], med, yerr=[[m - e[0] for m, (_, e) in zip(med, shown)],
                                                             [e[-1] - m for m, (_, e) in zip(med, shown)]],
                           color=colour, marker="o", capsize=3, label=brain)
    error.set_yscale("log")
    capture.set_xlabel("Hs (cm)")
    capture.set_ylabel("share of runs captured")
    capture.set_ylim(-0.05, 1.05)
    capture.set_title("capture at each attempt (band: attempt 1's 95 % Wilson)")
    capture.legend(fontsize=7, ncol=3, loc="lower left")
    error.set_xlabel("Hs (cm)")
    error.set_ylabel("attempt 1: max |y| on the line (mm)")
    error.set_title("attempt-1 cross-track error (median, range)")
    error.legend(fontsize=8)
    for ax in (capture, error):
        ax.grid(True, alpha=0.3)
    fig.suptitle("docking-waves: the paper's docking line in a JONSWAP sea (Tp 1 s) and a 3 m/s gusting wind")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def main(args: argparse.Namespace) -> None:
    wall = sweep(args.out, args.hs, args.seeds, args.jobs)
    groups = read(args.out)
    attempts = max(len(r["captured"]) for rs in groups.values() for r in rs)
    print(f"\n{'brain':>10} {'Hs cm':>6} " + " ".join(f"{'att ' + str(k + 1):>7}" for k in range(attempts))
          + f" {'|y| mm, attempt 1 (median, max)':>32}")
    for brain in BRAINS:
        for h in args.hs:
            runs = groups[(brain, h)]
            shares = [sum(len(r["captured"]) > k and r["captured"][k] for r in runs) for k in range(attempts)]
            errs = sorted(r["err_y_mm"] for r in runs if r["err_y_mm"] is not None)
            err = f"{errs[len(errs) // 2]:.1f}, {errs[-1]:.1f}" if errs else "-"
            print(f"{brain:>10} {100 * h:6.1f} " + " ".join(f"{s:>3}/{len(runs):<3}" for s in shares) + f" {err:>32}")
    plot(args.plot, groups, args.hs, attempts)
    print(f"\nthe sweep: {len(BRAINS) * len(args.hs) * args.seeds} runs in {wall:.0f} s; wrote {args.plot}")


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("runs/sea-study"), help="the sweep's folder")
    ap.add_argument("--plot", type=Path, default=Path("runs/sea-study/sea-study.png"))
    ap.add_argument("--hs", type=float, nargs="+", default=[0.0, 0.025, 0.05, 0.075, 0.1], help="Hs, m")
    ap.add_argument("--seeds", type=int, default=4, help="seeds 1..N of every combination")
    ap.add_argument("--jobs", type=int, help="processes of the sweep's pool (default: the number of cores)")
    main(ap.parse_args())

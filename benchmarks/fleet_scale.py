"""How the fleet scales: `fleet run` on formation lines of N vessel processes, measured as a user runs it.

For each N it prints launch to first tick, steady speed (simulated / wall time after the first tick),
the resident memory of the fleet (summed over the process tree at mid-run, per vessel process, and
its proportional share, PSS, which counts the pages forked agents share once),
world and agent CPU per tick (from /proc), and the controller's solve time (median and p99 of the
log's ``status.solve_ms``); then the in-process runner's speed on the same scenario. Sizes are
measured in one run, interleaved when repeated; figures are medians. Writes JSON and a scaling plot.

    python benchmarks/fleet_scale.py --sizes 4 8 16 32 64 --t-max 30 --json runs/scale.json --plot runs/scale.png
    python benchmarks/fleet_scale.py --sizes 128 --t-max 20 --cluster-workers 2   # and on a LocalCluster, alternated
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from fleet.logs import read_log
from fleet.net import security
from fleet.net.transport import ZenohSettings, free_port, loopback_endpoint, open_session
from fleet.protocol import Clock, Status, decode
from fleet.run.inprocess import run_inprocess
from fleet.run.studies import line_text
from fleet.scenario import builtin_text, load_scenario, parse_scenario

CLK_TCK = os.sysconf("SC_CLK_TCK")
SECURED = hasattr(security, "observer_config")  # False on a tree from before runs were secured (side_by_side.py)
PAGE_KB = os.sysconf("SC_PAGE_SIZE") // 1024


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (the agents are children of the fork server, a child of the launcher)."""
    parent = {}
    for p in os.listdir("/proc"):
        if p.isdigit():
            try:
                with open(f"/proc/{p}/stat") as f:
                    parent[int(p)] = int(f.read().rsplit(")", 1)[1].split()[1])
            except OSError:
                continue
    out, frontier = [], [pid]
    while frontier:
        kids = [k for k, pp in parent.items() if pp in frontier]
        out += kids
        frontier = kids
    return out


def _stat(pid: int) -> tuple[float, int] | None:
    """(CPU seconds, resident kB) of a process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        with open(f"/proc/{pid}/cmdline") as f:
            cmd = f.read()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK, int(fields[21]) * PAGE_KB, cmd


def _pss_kb(pid: int) -> int:
    """Proportional set size: resident memory with each shared page divided among its sharers."""
    try:
        with open(f"/proc/{pid}/smaps_rollup") as f:
            return next(int(line.split()[1]) for line in f if line.startswith("Pss:"))
    except (OSError, StopIteration):
        return 0


def _of_run(run: str) -> list[int]:
    """The processes titled with the run (a cluster's agents are not the launcher's descendants)."""
    ps = subprocess.run(["pgrep", "-f", "--", f"--run {run}( |$)"], capture_output=True, text=True)
    return [int(p) for p in ps.stdout.split()]


def measure(n: int, t_max: float, workdir: Path, text: str | None = None, insecure: bool = False,
            cluster: str | None = None) -> dict:
    """One `fleet run` of a formation line of n vessels, or of the scenario ``text`` (of n vessels);
    secured (the default: it listens as the run's observer) or ``insecure``; its agents on the Dask
    scheduler at ``cluster`` if given."""
    scenario = workdir / f"run-{n}.toml"
    scenario.write_text(text if text is not None else line_text(n, t_max))
    if text is not None:
        t_max = parse_scenario(text).sim.t_max
    port = free_port()
    run = f"scale-{n}-{time.monotonic_ns()}"
    t_launch = time.monotonic()
    where = (["--cluster", cluster, "--listen", loopback_endpoint(port)] if cluster
             else ["--port", str(port), "--max-vessels", str(n)])
    proc = subprocess.Popen([sys.executable, "-m", "fleet", "run", str(scenario), *where, "--runs",
                             str(workdir), "--run", run, "--no-progress", "--json",
                             *(["--insecure"] if insecure and SECURED else [])],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    first, ticks = threading.Event(), []
    session = None
    secured = SECURED and not insecure
    while session is None and proc.poll() is None:
        observer = security.observer_config(run) if secured else None
        if secured and observer is None:
            continue  # the launcher is making the run's credentials
        try:
            session = open_session(ZenohSettings(
                connect=(loopback_endpoint(port),), mode="client", config_file=observer,
                extra={"connect/timeout_ms": "500", "connect/exit_on_failure": "true"}))
        except RuntimeError:
            continue

    def on_clock(sample) -> None:
        ticks.append((time.monotonic(), decode(sample.payload.to_bytes(), Clock).tick))
        first.set()

    if session is None:
        raise SystemExit(f"fleet_scale: the run of {n} vessels ended before the benchmark could listen to it "
                         f"(exit status {proc.returncode}); a longer --t-max gives it time")
    sub = session.declare_subscriber(f"fleet/{run}/clock", on_clock)
    first.wait(600)
    t_first = time.monotonic()
    total_ticks = round(t_max / 0.2)  # a mission may end sooner: the per-tick figures count the ticks seen
    rss_kb, pss_kb, cpu, cpu_at_start = 0, 0, {}, {}
    while proc.poll() is None:
        kids = sorted(set(_descendants(proc.pid)) | set(_of_run(run)) - {proc.pid})
        stats = {k: s for k in kids if (s := _stat(k)) is not None}
        for k, s in stats.items():
            cpu_at_start.setdefault(k, s)  # at the first tick: start-up is not per-tick work
            cpu[k] = s
        if ticks and ticks[-1][1] >= total_ticks // 2 and not rss_kb:
            rss_kb = sum(s[1] for s in stats.values())
            pss_kb = sum(_pss_kb(k) for k in stats)
        time.sleep(0.05)  # sampling the process tree
    out, _ = proc.communicate()
    sub.undeclare()
    session.close()
    if len(ticks) < 2:
        raise SystemExit(f"fleet_scale: saw {len(ticks)} tick(s) of the run of {n} vessels; a longer --t-max gives more")
    t_end = ticks[-1][0]
    # the command line as first seen (a process that has exited has an empty one)
    used = {k: (c - cpu_at_start[k][0], cpu_at_start[k][2]) for k, (c, _, _) in cpu.items()}
    # forked agents carry their command line as one title, started processes as NUL-separated words
    world_cpu = sum(c for c, cmd in used.values() if " world " in cmd.replace("\0", " "))
    agent_cpu = [c for c, cmd in used.values() if " agent " in cmd.replace("\0", " ")]
    log = read_log(workdir / f"{run}.mcap")
    solve = [decode(m.data, Status).solve_ms for m in log.messages if m.topic.endswith("/status")]
    return {
        "vessels": n,
        "launch_to_first_tick_s": t_first - t_launch,
        "speed_x": (ticks[-1][1] - ticks[0][1]) * 0.2 / max(t_end - ticks[0][0], 1e-9),
        "fleet_rss_mb": rss_kb / 1024,
        "rss_per_vessel_mb": rss_kb / 1024 / (n + 1),
        "pss_per_vessel_mb": pss_kb / 1024 / (n + 1),
        "world_cpu_ms_per_tick": 1e3 * world_cpu / ticks[-1][1],
        "agent_cpu_ms_per_tick": 1e3 * statistics.median(agent_cpu) / ticks[-1][1] if agent_cpu else float("nan"),
        "solve_ms_median": float(np.median(solve)),
        "solve_ms_p99": float(np.percentile(solve, 99)),
        "ok": json.loads(out)["ok"] if out.strip() else False,
    }


def inprocess_speed(n: int, t_max: float, text: str | None = None) -> float:
    """Simulated / wall time of the same run on the in-process runner."""
    sc = parse_scenario(text if text is not None else line_text(n, t_max), f"run-{n}")
    t0 = time.perf_counter()
    result = run_inprocess(sc)
    return result.t / (time.perf_counter() - t0)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="*", default=[4, 8, 16, 32, 64],
                    help="formation lines of these many vessels (none: only the --scenario runs)")
    ap.add_argument("--t-max", type=float, default=30.0, help="simulated seconds per run")
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--json", type=Path, help="write the figures here")
    ap.add_argument("--plot", type=Path, help="draw the scaling plot here (PNG)")
    ap.add_argument("--no-inprocess", action="store_true", help="skip the in-process runner's figures")
    ap.add_argument("--scenario", action="append", default=[], metavar="NAME",
                    help="also measure this built-in scenario, to its own t_max (repeatable), e.g. paper-mission")
    ap.add_argument("--insecure", action="store_true", help="run the fleets with an open router (fleet run --insecure)")
    ap.add_argument("--cluster-workers", type=int, metavar="K",
                    help="also run each case with its agents on a LocalCluster of K worker processes "
                         "(fleet run --cluster), alternated with the single-host launcher")
    args = ap.parse_args()
    cluster = None
    if args.cluster_workers:
        import distributed

        cluster = distributed.LocalCluster(n_workers=args.cluster_workers, threads_per_worker=2, processes=True,
                                           dashboard_address=None)
    cases = {f"line-{n}": (n, None, None) for n in args.sizes}
    for name in args.scenario:
        sc = load_scenario(name)
        cases[name] = (len(sc.ids), builtin_text(name), None)
    if cluster is not None:
        cases = {**{f"{k} cluster": (n, text, cluster.scheduler_address) for k, (n, text, _) in cases.items()},
                 **cases}
        cases = {k: cases[k] for pair in zip([k for k in cases if not k.endswith(" cluster")],
                                             [k for k in cases if k.endswith(" cluster")]) for k in pair}
    rows: dict[str, list[dict]] = {label: [] for label in cases}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeat):
            for label, (n, text, address) in cases.items():
                rows[label].append({"run": label, **measure(n, args.t_max, Path(tmp), text, args.insecure, address)})
                print(f"  {label}: {rows[label][-1]}", file=sys.stderr, flush=True)
    table = []
    for label, (n, text, address) in cases.items():
        row = {"run": label, **{k: statistics.median(r[k] for r in rows[label])
                                for k in rows[label][0] if k not in ("run", "ok")},
               "ok": all(r["ok"] for r in rows[label])}
        if not args.no_inprocess and address is None:
            row["inprocess_speed_x"] = inprocess_speed(n, args.t_max, text)
        table.append(row)
    cols = [("run", "run", "s"), ("launch_to_first_tick_s", "start s", ".1f"), ("speed_x", "speed ×", ".1f"),
            ("inprocess_speed_x", "in-proc ×", ".1f"), ("fleet_rss_mb", "fleet MB", ".0f"),
            ("rss_per_vessel_mb", "MB/proc", ".0f"), ("pss_per_vessel_mb", "PSS MB/proc", ".0f"),
            ("world_cpu_ms_per_tick", "world ms/tick", ".2f"), ("agent_cpu_ms_per_tick", "agent ms/tick", ".2f"),
            ("solve_ms_median", "solve ms", ".3f"), ("solve_ms_p99", "p99 ms", ".3f")]
    cols = [c for c in cols if c[0] in table[0]]
    print("  ".join(f"{h:>13}" for _, h, _ in cols))
    for row in table:
        print("  ".join(f"{row.get(k, float('nan')):>13{f}}" for k, _, f in cols))
    if cluster is not None:
        cluster.close()
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"t_max_s": args.t_max, "repeat": args.repeat, "rows": table}, indent=2))
    if args.plot:
        plot([r for r in table if r["run"].startswith("line-") and not r["run"].endswith(" cluster")], args.plot)
        print(args.plot)


def plot(table: list[dict], path: Path) -> None:
    """Speed, start-up and memory against the fleet size (log axes labelled with the sizes run)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import NullLocator

    ns = [r["vessels"] for r in table]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    axes[0].plot(ns, [r["speed_x"] for r in table], "o-", label="processes over Zenoh")
    if "inprocess_speed_x" in table[0]:
        axes[0].plot(ns, [r["inprocess_speed_x"] for r in table], "s--", label="in-process")
    axes[0].set(ylabel="simulated / wall time", yscale="log")
    axes[0].set_yticks([1, 2, 5, 10, 20, 50], ["1", "2", "5", "10", "20", "50"])
    axes[0].legend()
    axes[1].plot(ns, [r["launch_to_first_tick_s"] for r in table], "o-")
    axes[1].set(ylabel="launch to first tick (s)", ylim=(0, None))
    axes[2].plot(ns, [r["rss_per_vessel_mb"] for r in table], "o-", label="resident set")
    axes[2].plot(ns, [r["pss_per_vessel_mb"] for r in table], "s--", label="proportional share (PSS)")
    axes[2].set(ylabel="memory per process (MB)", ylim=(0, None))
    axes[2].legend()
    for ax in axes:
        ax.set(xlabel="vessels", xscale="log")
        ax.set_xticks(ns, [str(n) for n in ns])
        ax.xaxis.set_minor_locator(NullLocator())
    axes[0].yaxis.set_minor_locator(NullLocator())
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()

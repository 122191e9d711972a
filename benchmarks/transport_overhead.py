"""What the process boundary costs: one scenario in-process (memory bus) against real processes
over Zenoh (world router + one client per vessel on loopback), interleaved so both see the same load.

Prints the median wall time per tick of each and their ratio. Lockstep makes both runs compute the
same trajectory and both record to MCAP, so the difference is the transport and the processes.

    python benchmarks/transport_overhead.py [--scenario paper-docking-mismatch] [--repeat 3]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fleet.run.inprocess import run_inprocess
from fleet.scenario import builtin_text, load_scenario
from fleet.net.transport import free_port
from world.recorder import Recorder


def in_process(name: str, runs: Path, i: int) -> tuple[float, int]:
    """The same shells over the memory bus, recording to MCAP like the world process does."""
    sc = load_scenario(name)
    t0 = time.perf_counter()
    with Recorder(runs / f"local-{i}.mcap", "local", builtin_text(name), sc.sim.dt_control) as rec:
        result = run_inprocess(sc, sink=rec)
    return time.perf_counter() - t0, result.ticks


def over_zenoh(name: str, runs: Path, i: int) -> tuple[float, int]:
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "fleet", "run", name, "--json", "--no-progress",
                           "--port", str(free_port()), "--runs", str(runs), "--run", f"bench-{i}"],
                          capture_output=True, text=True, check=False)
    elapsed = time.perf_counter() - t0
    if proc.returncode not in (0, 1):
        raise SystemExit(f"fleet run failed: {proc.stderr.strip().splitlines()[-1]}")
    ticks = round(json.loads(proc.stdout)["duration"] / load_scenario(name).sim.dt_control)
    return elapsed, ticks


def main(name: str, repeat: int) -> None:
    per_tick: dict[str, list[float]] = {"in-process": [], "zenoh, processes": []}
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(repeat):
            for label, run in (("in-process", in_process), ("zenoh, processes", over_zenoh)):
                elapsed, ticks = run(name, Path(tmp), i)
                per_tick[label].append(elapsed / ticks * 1e3)
    print(f"{name}: wall time per tick (ms), {repeat} runs each, interleaved")
    for label, values in per_tick.items():
        print(f"  {label:18} median {statistics.median(values):7.3f}   all {', '.join(f'{v:.3f}' for v in values)}")
    ratio = statistics.median(per_tick["zenoh, processes"]) / statistics.median(per_tick["in-process"])
    print(f"  ratio {ratio:.2f}x (the multi-process figure includes process start-up and the CasADi builds)")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="paper-docking-mismatch")
    parser.add_argument("--repeat", type=int, default=3)
    args = parser.parse_args()
    main(args.scenario, args.repeat)

"""What securing a run costs: `fleet run` secured (the default) and `--insecure`, alternated in one run.

Two measures, each repeated with the two modes side by side: the whole command of the paper's
mission (wall time, start-up and summary included), and a formation line of 32 vessel processes
(steady speed after the first tick, launch to first tick, world and agent CPU per tick, from
``fleet_scale.py``). Prints every figure, then the medians and the ratio secured / insecure.

    python benchmarks/secured_cost.py --repeat 3
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
MODES = {"secured": [], "insecure": ["--insecure"]}
FIGURES = ("speed_x", "launch_to_first_tick_s", "world_cpu_ms_per_tick", "agent_cpu_ms_per_tick")


def whole_command(runs: Path, extra: list[str]) -> float:
    """Wall time (s) of ``fleet run paper-mission``; exits if the run fails."""
    t0 = time.monotonic()
    out = subprocess.run([sys.executable, "-m", "fleet", "run", "paper-mission", "--no-progress", "--json",
                          "--runs", str(runs), *extra], capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"secured_cost: fleet run paper-mission {' '.join(extra)} failed: {out.stderr.strip()[-300:]}")
    return time.monotonic() - t0


def line(n: int, t_max: float, extra: list[str]) -> dict:
    """fleet_scale.py's figures of one line of n vessels."""
    import json

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "scale.json"
        subprocess.run([sys.executable, str(HERE / "fleet_scale.py"), "--sizes", str(n), "--t-max", f"{t_max:g}",
                        "--no-inprocess", "--json", str(path), *extra], check=True, capture_output=True)
        return json.loads(path.read_text())["rows"][0]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="alternations of each measure")
    ap.add_argument("--vessels", type=int, default=32, help="vessel processes of the line")
    ap.add_argument("--t-max", type=float, default=30.0, help="simulated seconds of the line")
    args = ap.parse_args()
    mission: dict[str, list[float]] = {m: [] for m in MODES}
    lines: dict[str, list[dict]] = {m: [] for m in MODES}
    with tempfile.TemporaryDirectory() as tmp:
        whole_command(Path(tmp), [])  # the controller compiled before anything is timed
        for i in range(args.repeat):
            for mode, extra in (MODES.items() if i % 2 == 0 else reversed(MODES.items())):
                mission[mode].append(whole_command(Path(tmp), extra))
                print(f"  paper-mission {mode}: {mission[mode][-1]:.2f} s", flush=True)
        for i in range(args.repeat):
            for mode, extra in (MODES.items() if i % 2 == 0 else reversed(MODES.items())):
                lines[mode].append(line(args.vessels, args.t_max, extra))
                print(f"  line-{args.vessels} {mode}: " + ", ".join(f"{k} {lines[mode][-1][k]:.2f}" for k in FIGURES),
                      flush=True)
    print(f"\nmedians of {args.repeat}, secured / insecure")
    sec, ins = statistics.median(mission["secured"]), statistics.median(mission["insecure"])
    print(f"  paper-mission whole command: {sec:.2f} s / {ins:.2f} s = {sec / ins:.3f}")
    for k in FIGURES:
        sec, ins = (statistics.median(r[k] for r in lines[m]) for m in ("secured", "insecure"))
        print(f"  line-{args.vessels} {k}: {sec:.3f} / {ins:.3f} = {sec / ins:.3f}")


if __name__ == "__main__":
    main()

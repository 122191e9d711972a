"""The world's own work per tick, without processes: step, encode and record, for formation lines of N.

Per tick it does what the world's shell does with a full fleet answering: encodes the clock and
every observation, records them, records a status per vessel (one recorded in a run of the same
line), steps the world with the held commands and records the truths and events — the recorder
writing the Foxglove channels as well, unless ``--no-viz``. Prints the median wall time per tick
over the repetitions (after warm-up ticks).

    python benchmarks/world_tick.py --sizes 16 32 64 --ticks 40 --repeat 5
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

from fleet.protocol import Keys, Status, encode
from fleet.run.studies import line_text
from fleet.scenario import parse_scenario
from vessel_agent.paper_params import PaperParams
from world.core import World
from world.recorder import Recorder

WARM_UP_TICKS = 3


def ms_per_tick(n: int, ticks: int, viz: bool, workdir: Path) -> float:
    text = line_text(n, 600.0)
    sc = parse_scenario(text, f"line-{n}")
    world = World(sc)
    keys = Keys("bench")
    status = Status(tick=0, phase="forming", attempt=0, solve_ms=0.4, solver_ok=True, cost=1.0,
                    ref=[0.0, 0.0, 0.0], pred=[[0.0, 0.0]] * PaperParams().controller.Np, formation_error=0.1)
    options = {} if viz else {"exclude": ["/viz/**"]}
    path = workdir / f"{n}-{time.monotonic_ns()}.mcap"
    payloads = getattr(world, "observation_payloads", None)
    with Recorder(path, "bench", text, sc.sim.dt_control, **options) as rec:
        times = []
        for _ in range(WARM_UP_TICKS + ticks):
            t0 = time.perf_counter()
            tick, t_ns = world.tick, round(world.t * 1e9)
            rec.record(keys.clock, encode(world.clock()), t_ns)
            obs = payloads() if payloads else {v: encode(o) for v, o in world.observations().items()}
            for v, p in obs.items():
                rec.record(keys.obs(v), p, t_ns)
            for v in sc.ids:
                s = status.model_copy(update={"tick": tick})
                rec.record(keys.status(v), encode(s), t_ns, s)
            result = world.step({v: None for v in sc.ids})
            for v, truth in result.truths.items():
                rec.record(keys.truth(v), encode(truth), t_ns, truth)
            for ev in result.events:
                rec.record(keys.events, encode(ev), t_ns, ev)
            times.append(time.perf_counter() - t0)
    return 1e3 * statistics.median(times[WARM_UP_TICKS:])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 32, 64])
    ap.add_argument("--ticks", type=int, default=40)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--no-viz", action="store_true", help="record with --exclude '/viz/**'")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        rows = {n: [] for n in args.sizes}
        for _ in range(args.repeat):
            for n in args.sizes:
                rows[n].append(ms_per_tick(n, args.ticks, not args.no_viz, Path(tmp)))
    print(f"{'N':>4}  {'world ms/tick (median of ' + str(args.repeat) + ')':>30}")
    for n in args.sizes:
        print(f"{n:>4}  {statistics.median(rows[n]):>30.2f}", flush=True)
    sys.stdout.flush()


if __name__ == "__main__":
    main()

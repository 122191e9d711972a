"""The sea's cost to the world: its own work per control period for a line of N vessels under
irregular waves (M components, short-crested, with the drift) and gusting wind, against the same
line in calm water. Medians of the world's step (in process: no routing) and of the sea's part of it
(the forces of every component on every vessel), side by side in one run; then the memory the sea
adds to the world: the peak of what Python and numpy allocate (tracemalloc) while the world is built
and steps, with the sea less without it (a pass of its own, untimed).

    python benchmarks/sea_cost.py --sizes 16 64 --components 100
"""

from __future__ import annotations

import argparse
import statistics
import time
import tracemalloc

from fleet.scenario import parse_scenario
from world.core import World

LINE = """name = "sea-cost"
brain = "pid"
[sim]
t_max = 1000.0
[formation]
start = [0.0, 2.0]
end = [{end}, 2.0]
{vessels}
"""
SEA = """[[disturbance]]
kind = "waves"
hs = 0.03
tp = 1.2
spreading = 5.0
components = {m}
[[disturbance]]
kind = "wind"
speed = 1.5
direction = 30.0
length_scale = 36.0
components = {m}
"""


def scenario(n: int, m: int | None) -> str:
    vessels = "".join(f'[[vessel]]\nid = "V{k}"\npose = [{3.0 * k}, 2.0, 0.0]\n' for k in range(n))
    return LINE.format(end=3.0 * (n - 1), vessels=vessels) + (SEA.format(m=m) if m else "")


def step_ms(text: str, ticks: int) -> tuple[float, float]:
    """Medians (ms) of the world's step and of its sea's part, over ``ticks`` periods."""
    w = World(parse_scenario(text))
    steps, sea = [], []
    for _ in range(ticks):
        t0 = time.perf_counter()
        w._update_disturbances()  # the sea's part, as the step computes it (it computes it again below)
        t1 = time.perf_counter()
        w.step({v: None for v in w.vessels})
        steps.append(time.perf_counter() - t1)
        sea.append(t1 - t0)
    return statistics.median(steps) * 1e3, statistics.median(sea) * 1e3


def memory_mb(text: str, ticks: int) -> float:
    """The peak traced allocation (MB) of building the world of ``text`` and stepping it ``ticks`` periods."""
    sc = parse_scenario(text)
    tracemalloc.start()
    w = World(sc)
    for _ in range(ticks):
        w.step({v: None for v in w.vessels})
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak / 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 64])
    ap.add_argument("--components", type=int, default=100)
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"waves + wind of {args.components} components each; times are medians")
    print(f"{'vessels':>8} {'calm step ms':>13} {'sea step ms':>12} {'the sea ms':>11} {'sea adds MB':>12}")
    for n in args.sizes:
        calm = statistics.median(step_ms(scenario(n, None), args.ticks)[0] for _ in range(args.repeat))
        runs = [step_ms(scenario(n, args.components), args.ticks) for _ in range(args.repeat)]
        step, sea = statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)
        added = memory_mb(scenario(n, args.components), args.ticks) - memory_mb(scenario(n, None), args.ticks)
        print(f"{n:>8} {calm:>13.3f} {step:>12.3f} {sea:>11.3f} {added:>12.2f}", flush=True)


if __name__ == "__main__":
    main()

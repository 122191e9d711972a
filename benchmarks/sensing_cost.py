"""The sensors' cost to the world: its own work per control period for a line of N vessels among M buoys,
each vessel with a range scan of B beams (obstacles and the other hulls) and an obstacles sensor, against
the same line sensing only its neighbours. Medians of the world's step (in process: no routing) and of
the sensors' part of it (every sensor's readings of every vessel), side by side in one run.

    python benchmarks/sensing_cost.py --sizes 16 64 --beams 180 --buoys 50
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from fleet.scenario import parse_scenario
from world.core import World

LINE = """name = "sensing-cost"
brain = "pid"
[sim]
t_max = 1000.0
[formation]
start = [0.0, 2.0]
end = [{end}, 2.0]
{vessels}{buoys}"""
SENSORS = """[[sensor]]
kind = "neighbours"
[[sensor]]
kind = "obstacles"
[[sensor]]
kind = "range_scan"
beams = {beams}
"""


def scenario(n: int, buoys: int, beams: int | None) -> str:
    vessels = "".join(f'[[vessel]]\nid = "V{k}"\npose = [{3.0 * k}, 2.0, 0.0]\n' for k in range(n))
    rng = np.random.default_rng(1)  # buoys in a band along the line, clear of the hulls
    xs, ys = rng.uniform(-5.0, 3.0 * n + 5.0, buoys), rng.choice([-1.0, 1.0], buoys) * rng.uniform(2.0, 15.0, buoys)
    field = "".join(f'[[obstacle]]\nid = "b{k}"\nkind = "circle"\ncentre = [{x:.3f}, {2.0 + y:.3f}]\nradius = 0.3\n'
                    for k, (x, y) in enumerate(zip(xs, ys)))
    return LINE.format(end=3.0 * (n - 1), vessels=vessels, buoys=field) + (SENSORS.format(beams=beams) if beams else "")


def step_ms(text: str, ticks: int) -> tuple[float, float]:
    """Medians (ms) of the world's step and of its sensors' part, over ``ticks`` periods."""
    w = World(parse_scenario(text))
    steps, sensing = [], []
    for _ in range(ticks):
        states = np.array([vt.state for vt in w.vessels.values()])
        t0 = time.perf_counter()
        w._readings(states)  # the sensors' part, as the step computes it (it computes it again below)
        t1 = time.perf_counter()
        w.step({v: None for v in w.vessels})
        steps.append(time.perf_counter() - t1)
        sensing.append(t1 - t0)
    return statistics.median(steps) * 1e3, statistics.median(sensing) * 1e3


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[16, 64])
    ap.add_argument("--beams", type=int, default=180)
    ap.add_argument("--buoys", type=int, default=50)
    ap.add_argument("--ticks", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"{args.buoys} buoys; the sensors: neighbours, obstacles, a range scan of {args.beams} beams; medians")
    print(f"{'vessels':>8} {'neighbours only ms':>19} {'with sensors ms':>16} {'the sensors ms':>15}")
    for n in args.sizes:
        plain = statistics.median(step_ms(scenario(n, args.buoys, None), args.ticks)[0] for _ in range(args.repeat))
        runs = [step_ms(scenario(n, args.buoys, args.beams), args.ticks) for _ in range(args.repeat)]
        step, sensing = statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)
        print(f"{n:>8} {plain:>19.3f} {step:>16.3f} {sensing:>15.3f}", flush=True)


if __name__ == "__main__":
    main()

"""Random formation starts: the paper's gains against the NMPC separation constraint, side by side.

Four vessels from seeded random starts in a 10 m × 8 m box form the paper's line with the PDE law and
the artificial potential field; each seed runs twice, without and with `brain_params.controller.separation`.
Prints per-seed minimum centre distances, collisions and the share of runs keeping ≥ 1 m.

    python benchmarks/formation_study.py [--seeds 20]
"""

from __future__ import annotations

import argparse

from fleet.run.studies import random_formation_study

SEPARATION = "[brain_params.controller]\nseparation = true"


def main(seeds: int) -> None:
    plain = random_formation_study(range(1, seeds + 1))
    guarded = random_formation_study(range(1, seeds + 1), extra=SEPARATION)
    print(f"{'seed':>4} | {'paper gains: min d (m)':>22} {'pair':>5} {'coll':>4} | "
          f"{'+ separation: min d (m)':>23} {'pair':>5} {'coll':>4}")
    for a, b in zip(plain, guarded):
        print(f"{a.seed:4d} | {a.min_distance:22.3f} {'-'.join(a.pair):>5} {a.collisions:4d} | "
              f"{b.min_distance:23.3f} {'-'.join(b.pair):>5} {b.collisions:4d}")
    for name, runs in (("paper gains", plain), ("paper gains + NMPC separation", guarded)):
        kept = sum(o.min_distance >= 1.0 for o in runs)
        formed = [o.time_to_formation for o in runs if o.time_to_formation is not None]
        print(f"{name}: {kept}/{len(runs)} keep >= 1 m, {sum(o.collisions for o in runs)} collisions, "
              f"formed {len(formed)}/{len(runs)}, median time to formation "
              f"{sorted(formed)[len(formed) // 2]:.1f} s")


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=20, help="number of seeds (1 … N)")
    main(parser.parse_args().seeds)

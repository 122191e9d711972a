"""Studies over many runs (in-process, deterministic): random formation starts and large lines."""

from __future__ import annotations

from dataclasses import dataclass

from fleet.logs.outcome import Summary, summarise
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import Scenario, parse_scenario

RANDOM_FORMATION = """
name = "random-formation-{seed}"
seed = {seed}
[sim]
t_max = {t_max}
[start]
box = [0.0, 4.0, 10.0, 12.0]
min_separation = 1.2
[brain_params.formation]
apf = {apf}
{extra}
"""


def random_formation(seed: int, apf: bool = True, n: int = 4, t_max: float = 60.0, extra: str = "") -> Scenario:
    """n vessels from seeded random starts in a 10 m × 8 m box forming the paper's line."""
    text = RANDOM_FORMATION.format(seed=seed, t_max=t_max, apf=str(apf).lower(), extra=extra)
    text += "".join(f'[[vessel]]\nid = "{chr(65 + i)}"\n' for i in range(n))
    return parse_scenario(text, f"random-formation-{seed}")


def line_text(n: int, t_max: float = 120.0, gain_scaling: str = "fleet_size") -> str:
    """TOML of n vessels starting 1.5 m off a line from (0, 2) to (1.5 (n − 1), 2) (α = i/(n−1))."""
    text = (f'name = "line-{n}"\n[sim]\nt_max = {t_max}\n[formation]\nstart = [0.0, 2.0]\n'
            f'end = [{1.5 * (n - 1)}, 2.0]\n[brain_params.formation]\ngain_scaling = "{gain_scaling}"\n')
    return text + "".join(f'[[vessel]]\nid = "V{i:02d}"\npose = [{1.5 * i}, {2.0 + (1.5 if 0 < i < n - 1 else 0.0)}, 0.0]\n'
                          for i in range(n))


def straight_line(n: int, t_max: float = 120.0, gain_scaling: str = "fleet_size") -> Scenario:
    """The scenario of :func:`line_text`."""
    return parse_scenario(line_text(n, t_max, gain_scaling), f"line-{n}")


@dataclass(frozen=True)
class FormationTrial:
    seed: int
    min_distance: float
    pair: tuple[str, str] | None
    collisions: int
    near_misses: int
    time_to_formation: float | None


def run_summary(sc: Scenario) -> tuple[Summary, list[tuple[str, bytes, int]]]:
    sink = MemorySink()
    run_inprocess(sc, sink=sink)
    return summarise(sc, ((k, p) for k, p, _ in sink.messages)), sink.messages


def random_formation_study(seeds: range, apf: bool = True, extra: str = "") -> list[FormationTrial]:
    out = []
    for seed in seeds:
        s, _ = run_summary(random_formation(seed, apf, extra=extra))
        out.append(FormationTrial(seed, s.min_distance, s.min_distance_pair, s.collisions, s.near_misses,
                           s.time_to_formation))
    return out

"""The rewards of the environments, per task (docs/design.md, "Environments"): pure, from the truth.

A controlled vessel's task is ``docking`` if it docks (a fixed dock, or a host in a mission's
order), else ``formation``. After the control period from nT to (n+1)T, with T = ``sim.dt_control``
and the true poses at (n+1)T:

- formation: r = −T (w_slot e_slot + w_separation e_sep) − w_collision c, where e_slot is the
  distance from its slot w^d(α) (m; the world's own formation criterion) and e_sep the sum over the
  other vessels (but its host or its docker) of how far they are inside ``formation.safe_distance``
  (m);
- docking: r = −T (w_cross_track e_ct + w_heading e_ψ) + w_progress (d(n) − d(n+1)) + w_latch l −
  w_collision c, where e_ct is the distance from the docking line (through its origin and the port,
  m), e_ψ the heading error to the port's heading (rad), d the distance to the port (m), l = 1 in the
  period it latches;

c is the number of collisions it started in the period. The weights are :class:`RewardWeights`.
The rewards are those of the tasks ``formation``, ``fixed_dock`` and ``mission``
(:data:`REWARDED`); an environment of any other task is refused when it is made, in one line,
rather than rewarded for a formation slot its task does not have.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Mapping, Sequence

from pydantic import BaseModel, ConfigDict, Field

from fleet.geometry import DockingGeometry, Pose, cross_track, docking_geometry
from fleet.model import wrap_angle
from fleet.scenario import Scenario

TaskKind = Literal["formation", "docking"]
REWARDED = ("formation", "fixed_dock", "mission")  # the scenario tasks these rewards are written for


class RewardWeights(BaseModel):
    """The weights of the reward terms (each ≥ 0); any left out takes its default."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    slot: float = Field(1.0, ge=0.0, description="per m from its slot, per s (formation)")
    separation: float = Field(10.0, ge=0.0, description="per m inside the safe distance of another, per s (formation)")
    cross_track: float = Field(1.0, ge=0.0, description="per m off the docking line, per s (docking)")
    heading: float = Field(1.0, ge=0.0, description="per rad from the port's heading, per s (docking)")
    progress: float = Field(10.0, ge=0.0, description="per m closer to the port (docking)")
    latch: float = Field(10.0, ge=0.0, description="once, in the period it latches (docking)")
    collision: float = Field(10.0, ge=0.0, description="per collision it starts (both)")


@dataclass(frozen=True)
class Task:
    """What one controlled vessel is rewarded for: its task and what of the scenario its terms need."""

    sc: Scenario
    vessel: str
    kind: TaskKind
    exempt: frozenset[str]  # the vessels it may come close to: its host and its docker
    fixed_dock: DockingGeometry | None  # a fixed dock's line (else from the host's true pose)

    @classmethod
    def of(cls, sc: Scenario, vessel: str) -> "Task":
        """Vessel ``vessel``'s reward task in ``sc``; ValueError (one line) for a scenario task that has
        no rewards here."""
        if sc.kind not in REWARDED:
            raise ValueError(f"{sc.name}: task {sc.kind!r} has no reward in the environments (they reward "
                             f"{', '.join(REWARDED)}); it runs with `fleet run` and `fleet sweep`")
        kind: TaskKind = "docking" if sc.kind == "fixed_dock" or sc.host_of(vessel) is not None else "formation"
        exempt = frozenset(v for v in sc.ids if sc.host_of(v) == vessel or sc.host_of(vessel) == v)
        return cls(sc, vessel, kind, exempt, docking_geometry(sc))

    def geometry(self, states: Mapping[str, Sequence[float]]) -> DockingGeometry:
        """The docking line from the true poses: the fixed dock, or from its host's."""
        if self.fixed_dock is not None:
            return self.fixed_dock
        line = docking_geometry(self.sc, self.vessel, Pose(*states[self.sc.host_of(self.vessel)][:3]))
        assert line is not None  # a docking task docks onto the fixed dock or a host
        return line

    def terms(self, states: Mapping[str, Sequence[float]], collisions: int, latched: bool = False,
              previous_distance: float | None = None) -> dict[str, float]:
        """The reward's terms for one control period (their units in the module's formulas), keyed by
        the weights' names; a docking vessel's also hold ``distance``, d(n+1), for the next period's
        progress (``previous_distance``: d(n); None: no progress counted)."""
        x, y, psi = states[self.vessel][:3]
        if self.kind == "formation":
            sx, sy = self.sc.slot(self.vessel)
            safe = self.sc.formation.safe_distance
            intrusion = sum(max(0.0, safe - math.hypot(x - s[0], y - s[1]))
                            for v, s in states.items() if v != self.vessel and v not in self.exempt)
            return {"slot": math.hypot(x - sx, y - sy), "separation": intrusion, "collision": float(collisions)}
        geo = self.geometry(states)
        o, p = geo.origin_W, geo.port_W
        distance = math.hypot(x - p.x, y - p.y)
        cross = cross_track((x, y), o, p)
        progress = 0.0 if previous_distance is None else previous_distance - distance
        return {"cross_track": cross, "heading": abs(wrap_angle(psi - p.psi)), "progress": progress,
                "latch": float(latched), "collision": float(collisions), "distance": distance}


# How each term enters the reward: −T·w (a rate), +w or −w (once).
_PER_SECOND = {"slot", "separation", "cross_track", "heading"}
_SIGN = {"progress": 1.0, "latch": 1.0, "collision": -1.0}


def reward(weights: RewardWeights, terms_: Mapping[str, float], dt: float) -> float:
    """r of one control period of length ``dt`` (s) from its :func:`terms`."""
    return sum((-dt if k in _PER_SECOND else _SIGN[k]) * getattr(weights, k) * v
               for k, v in terms_.items() if k != "distance")

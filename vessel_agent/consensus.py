"""``consensus``: a distributed consensus formation law with the paper's avoidance field and tracker.

In the style of Ren & Beard's consensus-based formation control: each vessel drives the
disagreement between its offset from every sensed vessel of the fleet and the offset of their slots
to zero,

    v_i = k_c / |N_i| · Σ_{j ∈ N_i} [(w_j − w_i) − (w^d_j − w^d_i)],

where N_i are the vessels of the fleet it senses (relative positions only, as the paper's PDE
law). The two ends of the line, which place the formation, add the paper's pull to their own slot
(eq. 16–17), the consensus's reference. The result is bounded to its ``formation.max_speed``, then the
paper's avoidance field is added (eq. 19–23, :func:`vessel_agent.guidance.with_avoidance`) and the
ILMPC tracks it: only the formation law differs from ``paper``'s.
"""

from __future__ import annotations

import numpy as np
from pydantic import Field

from vessel_agent import guidance
from vessel_agent.paper import Guidance, PaperBrain, PaperParams, Perception


class ConsensusParams(PaperParams):
    """The consensus gain."""

    k_c: float = Field(0.6, gt=0, le=4.0, description="1/s, consensus gain (stable for k_c·T < 1)")


class ConsensusBrain(PaperBrain):
    """A consensus formation law (Ren & Beard) with the paper's avoidance field, ILMPC and docking."""

    Params = ConsensusParams

    def guide(self, seen: Perception) -> Guidance:
        if self.state.phase not in ("forming", "formed"):
            return Guidance(np.zeros(2), 0.0)
        me, k_c = seen.me_W, self.ctx.params.k_c
        slot = self._slot(self.id)
        mates = [v for v in seen.others_W if v in self._ids]  # sensed vessels of the fleet
        disagreement = np.zeros(2)
        for v in mates:
            p = seen.others_W[v]
            disagreement += (np.array([p.x, p.y]) - me) - (self._slot(v) - slot)
        if mates:
            disagreement /= len(mates)
        v_W = k_c * disagreement
        error = float(np.linalg.norm(disagreement)) if mates else None
        if self.role == "leader":
            pull = slot - me
            v_W = v_W + self.law.gain * pull  # eq. 16–17: the ends hold their slots
            error = float(np.linalg.norm(pull))
        bounded = guidance.bounded(v_W, self.law.max_speed)
        return Guidance(guidance.with_avoidance(self.law, bounded, self._around(seen)), error)

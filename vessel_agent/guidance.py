"""Formation guidance of the paper, §3 (eq. 16–23): the velocity a vessel should sail, in W.

Pure functions of relative positions; no I/O, no clock, no state. Every vector is a 2-vector
[x, y] in the world frame W, in m (positions) or m/s (velocities); w = x + j·y of the paper is the
same vector. ``rel_*_W`` is another vessel's position minus this vessel's (measured); ``slot_rel_*_W``
is the same difference between the desired slots w^d of the straight line.

The paper's law is explicit in time with gain k/h² = k·n², which grows with the fleet; at the control
period T its update is stable only while T·4·k/h² < 2 (see :func:`max_stable_gain`). With
``gain_scaling = "fleet_size"`` the gain is capped at the 4-vessel fleet's (n_ref = 3), so the paper's
fleet behaves exactly as printed and a larger fleet keeps T·4·k·n_ref² well below 2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal, Sequence

import numpy as np
from numpy.typing import ArrayLike

if TYPE_CHECKING:
    from vessel_agent.paper_params import FormationGains

N_REF = 3  # the paper's fleet: 4 vessels, h = 1/3 (§5.1)


@dataclass(frozen=True)
class FormationLaw:
    """Parameters of eq. 18–23 for a line of n + 1 vessels (h = 1/n).

    Attributes
    ----------
    k : 1/s, PDE gain of eq. 18 (the velocity gain applied is k/h²).
    n : number of intervals of the line; the fleet has n + 1 vessels.
    gain_scaling : ``"paper"`` uses k/h² as printed; ``"fleet_size"`` uses
        k_eff/h² with k_eff = k · min(1, (n_ref/n)²), n_ref = 3.
    apf : add the repulsion (eq. 19–21) and the rotating field (eq. 22).
    Q_star : m, repulsion range Q*.   delta : repulsion gain δ.
    beta, gamma : velocity gains β, γ of eq. 23.
    k_d : gain of the rotating field (eq. 22).   theta_d : rad, its deflection θ_d.
    max_speed : m/s, bound on the norm of the formation velocity (eq. 16–17, 23) before avoidance.
    vessel_speed : m/s, bound on the norm of the guidance velocity with avoidance (inf: none).
    """

    k: float
    n: int
    gain_scaling: Literal["paper", "fleet_size"]
    apf: bool
    Q_star: float
    delta: float
    beta: float
    gamma: float
    k_d: float
    theta_d: float
    max_speed: float
    vessel_speed: float = math.inf

    def __post_init__(self) -> None:
        if self.n < 1:
            raise ValueError(f"n must be at least 1 (a line of two vessels), got {self.n}")
        if self.gain_scaling not in ("paper", "fleet_size"):
            raise ValueError(f"gain_scaling must be 'paper' or 'fleet_size', got {self.gain_scaling!r}")
        if not (self.k > 0 and self.Q_star > 0 and self.max_speed > 0):
            raise ValueError("k, Q_star and max_speed must be positive")

    @classmethod
    def from_config(cls, cfg: "FormationGains", n: int) -> "FormationLaw":
        """The law of the paper brain's ``formation`` gains for a line of n + 1 vessels."""
        return cls(
            k=cfg.k, n=n, gain_scaling=cfg.gain_scaling, apf=cfg.apf, Q_star=cfg.Q_star,
            delta=cfg.delta, beta=cfg.beta, gamma=cfg.gamma, k_d=cfg.k_d,
            theta_d=math.radians(cfg.theta_d_deg), max_speed=cfg.max_speed,
            vessel_speed=cfg.vessel_speed,
        )

    @property
    def gain(self) -> float:
        """1/s, the gain k/h² of eq. 18 after ``gain_scaling`` (k_eff · n²)."""
        k_eff = self.k if self.gain_scaling == "paper" else self.k * min(1.0, (N_REF / self.n) ** 2)
        return k_eff * self.n**2


def max_stable_gain(T: float, n: int) -> float:
    """Largest k (exclusive) for which the explicit update at period T (s) is stable.

    w(t+T) = w + T·(k/h²)·L w, where the Dirichlet second difference L has eigenvalues in (−4, 0):
    stable while T·4·k/h² < 2, i.e. k < h²/(2T) with h = 1/n.
    """
    return 1.0 / (n**2 * 2.0 * T)


def _vec(a: ArrayLike) -> np.ndarray:
    v = np.asarray(a, dtype=float)
    if v.shape != (2,):
        raise ValueError(f"expected a 2-vector [x, y], got shape {v.shape}")
    return v


def pde_velocity(
    law: FormationLaw,
    rel_left_W: ArrayLike,
    rel_right_W: ArrayLike,
    slot_rel_left_W: ArrayLike,
    slot_rel_right_W: ArrayLike,
) -> np.ndarray:
    """PDE term of a follower (eq. 18), from relative positions only; m/s in W, shape (2,).

    rel_left_W = w_{i−1} − w_i and rel_right_W = w_{i+1} − w_i (measured); slot_rel_* the same
    for the desired slots w^d. Returns k/h² [(w_{i+1} − 2w_i + w_{i−1}) − (w^d_{i+1} − 2w^d_i + w^d_{i−1})].
    """
    second_diff_W = _vec(rel_right_W) + _vec(rel_left_W)  # w_{i+1} − 2w_i + w_{i−1}
    slot_second_diff_W = _vec(slot_rel_right_W) + _vec(slot_rel_left_W)
    return law.gain * (second_diff_W - slot_second_diff_W)  # eq. 18


def repulsion(law: FormationLaw, rel_others_W: Sequence[ArrayLike]) -> np.ndarray:
    """Resultant repulsion F_i on a vessel (eq. 19–21), shape (2,), in W.

    rel_others_W holds w_m − w_i of every other sensed vessel m. Each one within Q* pushes along
    the unit vector from m to i with magnitude δ (1/D − 1/Q*) / D² (eq. 20). A vessel at exactly
    D = 0 gives no direction and is left out.
    """
    F_W = np.zeros(2)
    rel = np.asarray(rel_others_W, dtype=float)
    if rel.size == 0:
        return F_W
    if rel.ndim != 2 or rel.shape[1] != 2:
        raise ValueError(f"expected 2-vectors [x, y], got shape {rel.shape}")
    for rel_W in rel[np.all(np.abs(rel) < law.Q_star, axis=1)]:  # the others are at D ≥ Q*: no push
        D = float(np.hypot(*rel_W))
        if 0.0 < D < law.Q_star:  # zero at and beyond Q* (eq. 19–21)
            grad_D_W = -rel_W / D  # ∇D_m: unit vector from m to i
            F_W += law.delta * (1.0 / D - 1.0 / law.Q_star) / D**2 * grad_D_W  # eq. 20
    return F_W


def rotating_field(law: FormationLaw, repulsion_W: ArrayLike) -> np.ndarray:
    """Rotating field F_di = k_d τ(θ_d) n (eq. 22), shape (2,), in W; zero with no repulsion."""
    F_W = _vec(repulsion_W)
    norm = float(np.hypot(*F_W))
    if norm == 0.0:
        return np.zeros(2)
    c, s = math.cos(law.theta_d), math.sin(law.theta_d)
    tau = np.array([[c, -s], [s, c]])  # rotation by θ_d (eq. 22)
    return law.k_d * tau @ (F_W / norm)


def formation_velocity(
    law: FormationLaw,
    *,
    role: Literal["leader", "follower"],
    rel_others_W: Sequence[ArrayLike],
    rel_left_W: ArrayLike | None = None,
    rel_right_W: ArrayLike | None = None,
    slot_rel_left_W: ArrayLike | None = None,
    slot_rel_right_W: ArrayLike | None = None,
    slot_error_W: ArrayLike | None = None,
) -> np.ndarray:
    """Guidance velocity of one vessel (eq. 16–17, 23), m/s in W, shape (2,), norm ≤ vessel_speed.

    A follower sails eq. 23: the PDE term (eq. 18) from its neighbours' relative positions.
    A leader holds its slot (eq. 16–17) with a proportional pull ``gain · slot_error_W``, where
    slot_error_W = w^d_i − w_i (leaders know their slot in W: they place the formation).
    The formation term is bounded to max_speed; both then add β F_i + γ F_di when ``law.apf``
    (:func:`with_avoidance`), so leaders avoid collisions too, and the sum is bounded to
    vessel_speed. Each bound scales the velocity down, keeping its direction.
    """
    if role == "follower":
        if any(v is None for v in (rel_left_W, rel_right_W, slot_rel_left_W, slot_rel_right_W)):
            raise ValueError("a follower needs rel_left_W, rel_right_W, slot_rel_left_W and slot_rel_right_W")
        v_W = pde_velocity(law, rel_left_W, rel_right_W, slot_rel_left_W, slot_rel_right_W)
    elif role == "leader":
        if slot_error_W is None:
            raise ValueError("a leader needs slot_error_W")
        v_W = law.gain * _vec(slot_error_W)  # eq. 16–17 as a pull back to w^d
    else:
        raise ValueError(f"role must be 'leader' or 'follower', got {role!r}")
    # The formation term is bounded first, so that avoidance keeps its authority near others.
    return with_avoidance(law, bounded(v_W, law.max_speed), rel_others_W)


def with_avoidance(law: FormationLaw, formation_W: ArrayLike, rel_others_W: Sequence[ArrayLike]) -> np.ndarray:
    """A formation velocity (m/s in W, already bounded to max_speed) with the avoidance field of
    eq. 23 added when ``law.apf`` — β F_i + γ F_di from the other sensed vessels — and the sum
    bounded to vessel_speed (docs/design.md, "Guidance → reference"). Any formation law can use it."""
    v_W = np.asarray(formation_W, dtype=float)
    if law.apf:
        F_W = repulsion(law, rel_others_W)
        v_W = v_W + law.beta * F_W + law.gamma * rotating_field(law, F_W)  # eq. 23
    return bounded(v_W, law.vessel_speed)  # what the vessel can do


def bounded(v_W: np.ndarray, limit: float) -> np.ndarray:
    """v scaled down to norm ``limit`` if faster, direction kept."""
    speed = float(np.hypot(*v_W))
    return v_W * (limit / speed) if speed > limit else v_W

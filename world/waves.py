"""Irregular waves for a model-scale hull (docs/design.md, "The sea"): pure numerics, vectorised over
vessels and components.

A sea state is a sum of M regular components (frequency ω_j, amplitude a_j, direction β_j, phase
φ_j), deep water (k_j = ω_j²/g). The elevation at (x, y) in W is

    ζ(t, x, y) = Σ_j a_j cos(θ_j),   θ_j = ω_j t − k_j (x cos β_j + y sin β_j) + φ_j.

The spectrum S(ω) is Pierson–Moskowitz or JONSWAP (DNV-RP-C205 §3.5.5, with σ = 0.07 below the
peak and 0.09 above, and the normalising factor A_γ = 1 − 0.287 ln γ):

    S_PM(ω) = 5/16 Hs² ωp⁴ ω⁻⁵ exp(−5/4 (ωp/ω)⁴),   ωp = 2π/Tp,
    S_J(ω) = A_γ S_PM(ω) γ^exp(−(ω − ωp)² / (2 σ² ωp²)).

The band [0.5 ωp, 5 ωp] (below, no energy; above, 0.3 % of a PM sea's) is cut into M equal bins; a
component's energy a_j²/2 is the spectrum's energy in its bin, its frequency a random point in the
bin (so that the sea never repeats), its phase uniform. A short-crested sea draws each component's
direction from the cos-2s spreading D(β) ∝ cos^(2s)((β − β0)/2) (Longuet-Higgins); a long-crested
sea has every component at β0.

Forces on a wall-sided box hull (length L, beam B, draft T), in its body frame, χ_j = β_j − ψ the
component's direction relative to the bow, D_j = (1 − e^(−k_j T))/k_j the depth integral of the
pressure ρ g a e^(kz):

- first order, the Froude–Krylov force of the incident pressure on the box (no diffraction: the
  long-wave limit of a small hull), with κ = k cos χ, λ = k sin χ and θ the phase at the centre:
      X = −2 ρ g a D B sinc(λB/2) sin(κL/2) sin θ,
      Y = −2 ρ g a D L sinc(κL/2) sin(λB/2) sin θ,
      N = 4 ρ g a D cos θ [sin(λB/2) q(κ, L) − sin(κL/2) q(λ, B)],   q(κ, L) = (sin u − u cos u)/κ², u = κL/2;
- second order, the drift of the waves the hull reflects: a component pushes along its direction
  with the mean force T_j a_j², T_j = ½ ρ g (B |cos χ_j| + L |sin χ_j|)(1 − e^(−2 k_j T)) (full
  reflection of short waves, none of long ones), and the slowly varying part by Newman's
  approximation, F(t) = |Σ_j a_j √T_j e^(iθ_j) u_j|², taken in each body axis u_j ∈ {cos χ_j,
  sin χ_j} with the components of either sign apart: its mean is Σ T_j a_j² and it holds only the
  difference frequencies.

Sources: DNV-RP-C205 (spectra); Longuet-Higgins et al. 1963 (spreading); Faltinsen, "Sea Loads on
Ships and Offshore Structures", §3 (Froude–Krylov forces, drift by reflection); Newman 1974
(slowly varying drift). The box and its reflection model are ours, for a control-oriented sea.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

G = 9.81  # m/s²
RHO = 1025.0  # kg/m³, sea water
BAND = (0.5, 5.0)  # × ωp: the frequencies the components span
QUADRATURE = 16  # points per bin for its energy


def pierson_moskowitz(w: np.ndarray, hs: float, tp: float) -> np.ndarray:
    """S(ω) in m²·s/rad of a Pierson–Moskowitz sea of significant height ``hs`` (m) and peak period ``tp`` (s)."""
    w = np.asarray(w, dtype=float)
    wp = 2 * math.pi / tp
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        s = 5.0 / 16.0 * hs ** 2 * wp ** 4 * w ** -5.0 * np.exp(-1.25 * (wp / w) ** 4)
    return np.where(w > 0, s, 0.0)


def jonswap(w: np.ndarray, hs: float, tp: float, gamma: float) -> np.ndarray:
    """S(ω) of a JONSWAP sea: the PM spectrum peaked by ``gamma`` (≥ 1; 1 is PM), normalised to Hs."""
    w = np.asarray(w, dtype=float)
    wp = 2 * math.pi / tp
    sigma = np.where(w <= wp, 0.07, 0.09)
    peak = gamma ** np.exp(-((w - wp) ** 2) / (2 * sigma ** 2 * wp ** 2))
    return (1 - 0.287 * math.log(gamma)) * pierson_moskowitz(w, hs, tp) * peak


@dataclass(frozen=True)
class Sea:
    """M regular components: ω (rad/s), k (rad/m), a (m), β (rad, the direction they travel in W), φ (rad)."""

    w: np.ndarray
    k: np.ndarray
    a: np.ndarray
    beta: np.ndarray
    phase: np.ndarray

    @classmethod
    def draw(cls, rng: np.random.Generator, hs: float, tp: float, gamma: float, direction: float,
             spreading: float | None, components: int) -> "Sea":
        """A sea of the spectrum (``gamma`` 1: PM) about ``direction`` (rad), long-crested if
        ``spreading`` is None, else cos-2s of that s; its random parts drawn from ``rng``."""
        wp = 2 * math.pi / tp
        edges = np.linspace(BAND[0] * wp, BAND[1] * wp, components + 1)
        fine = np.linspace(0.0, 1.0, QUADRATURE + 1)
        grid = edges[:-1, None] + (edges[1:] - edges[:-1])[:, None] * fine[None, :]  # (M, Q+1)
        energy = np.trapezoid(jonswap(grid, hs, tp, gamma), grid, axis=1)  # m²: ∫ S over each bin
        w = edges[:-1] + (edges[1:] - edges[:-1]) * rng.random(components)
        phase = rng.uniform(0.0, 2 * math.pi, components)
        if spreading is None:
            beta = np.full(components, direction)
        else:
            beta = direction + _spread(rng, spreading, components)
        return cls(w, w ** 2 / G, np.sqrt(2 * energy), beta, phase)

    @property
    def hs(self) -> float:
        """The significant height 4 √m0 of the components (m)."""
        return 4 * math.sqrt(float(np.sum(self.a ** 2) / 2))

    def phases(self, t: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """θ (N, M) at time ``t`` and positions (N,) in W."""
        along = np.outer(x, np.cos(self.beta)) + np.outer(y, np.sin(self.beta))
        return self.w[None, :] * t - self.k[None, :] * along + self.phase[None, :]

    def elevation(self, t: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """ζ (N,) in m at time ``t`` and positions (N,) in W."""
        return np.cos(self.phases(t, x, y)) @ self.a

    def on(self, length: float, beam: float, draft: float) -> "WaveLoads":
        """The loads of this sea on a box hull of that ``length``, ``beam`` and ``draft`` (m)."""
        return WaveLoads(self, length, beam, draft)

    def forces(self, t: float, states: np.ndarray, length: float, beam: float, draft: float,
               drift: bool = True) -> np.ndarray:
        """τ (N, 3) [X, Y, N] in each body frame of box hulls at the true ``states`` (N, 6)."""
        return self.on(length, beam, draft).forces(t, states, drift)


class WaveLoads:
    """A sea's loads on one box hull: the per-component constants once, the forces every period.

    The (N, M) terms are computed in single precision, the phases reduced to [0, 2π) in double first:
    trigonometry four times quicker, a relative error near 1e-6 in each term; the sums over the
    components are in double.
    """

    def __init__(self, sea: Sea, length: float, beam: float, draft: float) -> None:
        f32 = np.float32
        self.sea, self.length, self.beam = sea, length, beam
        self.k = sea.k.astype(f32)
        self.cb, self.sb = np.cos(sea.beta).astype(f32), np.sin(sea.beta).astype(f32)
        self.amp = (RHO * G * sea.a * (1 - np.exp(-sea.k * draft)) / sea.k).astype(f32)  # ρ g a D
        reflected = 0.5 * RHO * G * (1 - np.exp(-2 * sea.k * draft))  # T_j per metre of projected width
        self.root_b = (sea.a * np.sqrt(reflected * beam)).astype(f32)  # a √T over the beam's share …
        self.root_l = (sea.a * np.sqrt(reflected * length)).astype(f32)  # … and the length's
        self.elevation: np.ndarray | None = None  # ζ (N,) at the hulls at the last forces' time

    def forces(self, t: float, states: np.ndarray, drift: bool = True) -> np.ndarray:
        """τ (N, 3) [X, Y, N] in each body frame at the true ``states`` (N, 6)."""
        f32, L, B = np.float32, self.length, self.beam
        theta64 = self.sea.phases(t, states[:, 0], states[:, 1])  # (N, M)
        theta = (theta64 - 2 * math.pi * np.floor(theta64 * (0.5 / math.pi))).astype(f32)
        s, c = np.sin(theta), np.cos(theta)
        psi = states[:, 2:3]
        cp, sp = np.cos(psi).astype(f32), np.sin(psi).astype(f32)
        cos_chi, sin_chi = self.cb * cp + self.sb * sp, self.sb * cp - self.cb * sp  # of χ = β − ψ
        u, v = self.k * f32(L / 2) * cos_chi, self.k * f32(B / 2) * sin_chi  # κL/2, λB/2
        su, cu, sv, cv = np.sin(u), np.cos(u), np.sin(v), np.cos(v)
        self.elevation = (c * self.sea.a.astype(f32)).sum(axis=1, dtype=float)  # ζ at each hull, m
        sa = self.amp * s
        X = (f32(-2 * B) * sa * _ratio(sv, v) * su).sum(axis=1, dtype=float)
        Y = (f32(-2 * L) * sa * _ratio(su, u) * sv).sum(axis=1, dtype=float)
        # q(κ, L) = (sin u − u cos u)/κ² = (L/2)² (sin u − u cos u)/u²
        N = (f32(4) * self.amp * c * (f32(L * L / 4) * sv * _q(su, cu, u) - f32(B * B / 4) * su * _q(sv, cv, v))
             ).sum(axis=1, dtype=float)
        out = np.column_stack([X, Y, N])
        if drift:  # T_j = ½ ρ g (B |cos χ| + L |sin χ|)(1 − e^(−2kT)): a √T from its two shares
            ac, as_ = np.abs(cos_chi), np.abs(sin_chi)
            root = np.sqrt(self.root_b ** 2 * ac + self.root_l ** 2 * as_)
            out[:, 0] += _newman(root, c, s, cos_chi)
            out[:, 1] += _newman(root, c, s, sin_chi)
        return out


def _newman(root: np.ndarray, c: np.ndarray, s: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """The slowly varying drift along one body axis (N,): |Σ_j a_j √T_j √u_j e^(iθ_j)|² over the components
    with u_j = ``axis`` > 0, less that over those with u_j < 0 (``root`` = a √T, ``c``, ``s`` = cos θ, sin θ)."""
    w = root * np.sqrt(np.abs(axis))
    zero = w.dtype.type(0)
    ahead, astern = np.where(axis > 0, w, zero), np.where(axis < 0, w, zero)
    total = [(x * y).sum(axis=1, dtype=float) ** 2 for x in (ahead, astern) for y in (c, s)]
    return total[0] + total[1] - total[2] - total[3]


def _ratio(sin_u: np.ndarray, u: np.ndarray) -> np.ndarray:
    """sin(u)/u from sin(u), 1 near 0."""
    return np.divide(sin_u, u, out=np.ones_like(u), where=np.abs(u) > 1e-6)


def _q(sin_u: np.ndarray, cos_u: np.ndarray, u: np.ndarray) -> np.ndarray:
    """(sin u − u cos u)/u², by its series u/3 − u³/30 near 0 (exact there to 1e-8: single precision)."""
    u2 = u * u
    exact = (sin_u - u * cos_u) / np.maximum(u2, u.dtype.type(1e-30))
    return np.where(u2 < 1e-4, u * (u.dtype.type(1 / 3) - u2 * u.dtype.type(1 / 30)), exact)


def _spread(rng: np.random.Generator, s: float, n: int) -> np.ndarray:
    """n directions (rad, about 0) from D(β) ∝ cos^(2s)(β/2) on [−π, π], by its tabulated inverse CDF."""
    grid = np.linspace(-math.pi, math.pi, 2001)
    pdf = np.cos(grid / 2) ** (2 * s)
    cdf = np.concatenate([[0.0], np.cumsum((pdf[1:] + pdf[:-1]) / 2 * np.diff(grid))])
    return np.interp(rng.random(n) * cdf[-1], cdf, grid)


# -- wind -------------------------------------------------------------------------------------------
RHO_AIR = 1.225  # kg/m³
WIND_BAND = (1e-3, 1e4)  # x = L f / V̄: the band of the gust components (99.5 % of the Harris energy)


def harris(f: np.ndarray, mean_speed: float, length_scale: float = 1800.0, kappa: float = 0.0026) -> np.ndarray:
    """The Harris gust spectrum S(f) in (m/s)²/Hz at f (Hz): 4 κ L V̄ / (2 + (L f / V̄)²)^(5/6), V̄ the mean
    wind speed at 10 m (m/s), L its length scale (m), κ the surface drag coefficient (Harris 1971;
    Fossen 2021, "Handbook of Marine Craft Hydrodynamics and Motion Control", §10.1)."""
    f = np.asarray(f, dtype=float)
    return 4 * kappa * length_scale * mean_speed / (2 + (length_scale * f / mean_speed) ** 2) ** (5 / 6)


@dataclass(frozen=True)
class Gusts:
    """The gust speed as M components: f (Hz), amplitude (m/s), phase (rad); uniform over the fleet."""

    f: np.ndarray
    a: np.ndarray
    phase: np.ndarray

    @classmethod
    def draw(cls, rng: np.random.Generator, mean_speed: float, length_scale: float, kappa: float,
             components: int, nyquist: float) -> "Gusts":
        """Components of the Harris spectrum over log-spaced bins of WIND_BAND, up to ``nyquist`` Hz."""
        scale = mean_speed / length_scale  # Hz per unit of x
        hi = min(WIND_BAND[1] * scale, nyquist)
        edges = np.geomspace(WIND_BAND[0] * scale, hi, components + 1)
        fine = np.linspace(0.0, 1.0, QUADRATURE + 1)
        grid = edges[:-1, None] + (edges[1:] - edges[:-1])[:, None] * fine[None, :]
        energy = np.trapezoid(harris(grid, mean_speed, length_scale, kappa), grid, axis=1)
        f = edges[:-1] + (edges[1:] - edges[:-1]) * rng.random(components)
        return cls(f, np.sqrt(2 * energy), rng.uniform(0.0, 2 * math.pi, components))

    def speed(self, t: float | np.ndarray) -> np.ndarray:
        """The gust speed (m/s) at time(s) ``t``, along the mean wind."""
        t = np.asarray(t, dtype=float)
        return np.cos(2 * math.pi * np.multiply.outer(t, self.f) + self.phase) @ self.a


def wind_forces(states: np.ndarray, speed: float, direction: float, frontal_area: float, lateral_area: float,
                length: float, cx: float, cy: float, cn: float) -> np.ndarray:
    """τ (N, 3) of a wind of ``speed`` (m/s) blowing towards ``direction`` (rad, in W) on hulls at the
    true ``states`` (N, 6), from the wind relative to each hull (Fossen 2021, §10.1.1):

        u_rw = u − u_w,  v_rw = v − v_w  (the wind's velocity in B),  V_rw² = u_rw² + v_rw²,
        γ_rw = −atan2(v_rw, u_rw),  q = ½ ρ_a V_rw²,
        X = −c_x cos(γ_rw) q A_F,   Y = c_y sin(γ_rw) q A_L,   N = c_n sin(2γ_rw) q A_L L.
    """
    psi = states[:, 2]
    c, s = np.cos(psi), np.sin(psi)
    wx, wy = speed * math.cos(direction), speed * math.sin(direction)
    u_w, v_w = c * wx + s * wy, -s * wx + c * wy
    u_rw, v_rw = states[:, 3] - u_w, states[:, 4] - v_w
    q = 0.5 * RHO_AIR * (u_rw ** 2 + v_rw ** 2)
    gamma = -np.arctan2(v_rw, u_rw)
    return np.column_stack([-cx * np.cos(gamma) * q * frontal_area, cy * np.sin(gamma) * q * lateral_area,
                            cn * np.sin(2 * gamma) * q * lateral_area * length])


# -- a slowly varying current -------------------------------------------------------------------------
def gauss_markov_step(x: np.ndarray, sigma: float, tau: float, dt: float, rng: np.random.Generator) -> np.ndarray:
    """One step of dt of a first-order Gauss–Markov process ẋ = −x/τ + w of stationary standard deviation
    ``sigma`` (Fossen 2021, §10.3), exactly discretised: x⁺ = e^(−dt/τ) x + σ √(1 − e^(−2dt/τ)) ξ."""
    decay = math.exp(-dt / tau)
    return decay * x + sigma * math.sqrt(1 - decay ** 2) * rng.standard_normal(np.shape(x))

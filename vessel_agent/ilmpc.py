"""ILMPC of the paper, §4 (eq. 26–30): NMPC by multiple shooting plus the ILC error memory.

The problem description (`TrackingProblem`: model, horizons, weights, bounds) is separate from the
solver built from it (`Ilmpc`), which is built once per process and then stepped, warm-started from
its previous solution. CasADi stays inside this module.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from fleet.model import VesselParams, rk4_step


@dataclass(frozen=True)
class TrackingProblem:
    """eq. 27/29: min Σ_{i=1}^{Np} ‖ŷ(n+i) − y_ref(n+i) + e(n+i)‖²_Q + Σ_{i=0}^{Nc−1} ‖u(n+i)‖²_R."""

    params: VesselParams  # the agent's prediction model (possibly mismatched)
    dt: float = 0.2  # s, sampling time T
    Np: int = 10  # prediction horizon
    Nc: int = 9  # control horizon: u(n+i) = u(n+Nc−1) for i ≥ Nc
    Q: tuple[float, float, float] = (50.0, 50.0, 10.0)
    R: tuple[float, float, float, float] = (0.01, 0.01, 0.01, 0.01)
    output_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)  # prediction-model output error
    predict_substeps: int = 1
    # Beyond the paper: keep predicted positions at least `separation` m from up to `max_obstacles`
    # other vessels (soft constraint, slack weighted by `separation_weight`); 0 disables it.
    separation: float = 0.0
    max_obstacles: int = 3
    separation_weight: float = 1e4


@dataclass(frozen=True)
class Solution:
    thrust: np.ndarray  # (4,) N, the first input u(n)
    pred: np.ndarray  # (Np + 1, 6) predicted states
    cost: float
    ok: bool
    solve_ms: float


class Ilmpc:
    """The NMPC of eq. 27 with the ILC term of eq. 29, built once and warm-started.

    `solver`: "ipopt" (the paper's choice) or "sqp" (CasADi sqpmethod with the qrqp active-set QP,
    exact Hessian; a few iterations per step when warm-started).
    """

    def __init__(self, problem: TrackingProblem, solver: str = "sqp") -> None:
        self.problem = pb = problem
        nx, nu = 6, 4
        X = ca.SX.sym("X", nx, pb.Np + 1)
        U = ca.SX.sym("U", nu, pb.Nc)
        x0 = ca.SX.sym("x0", nx)
        y_ref = ca.SX.sym("y_ref", 3, pb.Np)  # y_ref(n+1) … y_ref(n+Np)
        e_ilc = ca.SX.sym("e_ilc", 3, pb.Np)  # e_k(n+1) … e_k(n+Np)
        n_obs = pb.max_obstacles if pb.separation > 0 else 0
        obstacles = ca.SX.sym("obstacles", 2, n_obs)  # other vessels' positions in W, held over the horizon
        slack = ca.SX.sym("slack", n_obs * pb.Np)
        zero_tau = [0.0, 0.0, 0.0]
        h = pb.dt / pb.predict_substeps

        def f_d(x: ca.SX, u: ca.SX) -> ca.SX:  # eq. 26: x(n+1) = f_d(x(n), u(n))
            s = [x[i] for i in range(nx)]
            uu = [u[i] for i in range(nu)]
            for _ in range(pb.predict_substeps):
                s = rk4_step(s, uu, zero_tau, pb.params, h, ca.cos, ca.sin)
            return ca.vertcat(*s)

        Qm = ca.diag(ca.DM(pb.Q))
        Rm = ca.diag(ca.DM(pb.R))
        offset = ca.DM(pb.output_offset)
        cost = 0
        gaps = [X[:, 0] - x0]  # multiple shooting: every shooting node is a decision variable
        for i in range(pb.Np):
            u = U[:, min(i, pb.Nc - 1)]
            gaps.append(X[:, i + 1] - f_d(X[:, i], u))
            err = X[0:3, i + 1] + offset - y_ref[:, i] + e_ilc[:, i]  # eq. 29
            cost += ca.mtimes([err.T, Qm, err])
        for i in range(pb.Nc):
            cost += ca.mtimes([U[:, i].T, Rm, U[:, i]])
        separation = []
        for i in range(pb.Np):
            for j in range(n_obs):
                d = X[0:2, i + 1] - obstacles[:, j]
                s_ij = slack[i * n_obs + j]
                separation.append(ca.dot(d, d) + s_ij - pb.separation**2)  # ≥ 0
                cost += pb.separation_weight * s_ij**2

        w = ca.vertcat(ca.vec(X), ca.vec(U), slack)
        p = ca.vertcat(x0, ca.vec(y_ref), ca.vec(e_ilc), ca.vec(obstacles))
        nlp = {"x": w, "f": cost, "g": ca.vertcat(*gaps, *separation), "p": p}
        self._n_obs = n_obs
        self._n_gap = nx * (pb.Np + 1)
        self._n_sep = len(separation)
        if solver == "ipopt":
            opts = {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
                    "ipopt.tol": 1e-10, "ipopt.acceptable_tol": 1e-9, "ipopt.max_iter": 200}
            self._solver = ca.nlpsol("ilmpc", "ipopt", nlp, opts)
        elif solver == "sqp":
            opts = {"qpsol": "qrqp", "print_time": False, "print_header": False,
                    "print_iteration": False, "print_status": False, "max_iter": 50,
                    "tol_pr": 1e-10, "tol_du": 1e-10, "min_step_size": 1e-14,
                    "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                                      "error_on_fail": False}}
            self._solver = ca.nlpsol("ilmpc", "sqpmethod", nlp, opts)
        else:
            raise ValueError(f"unknown solver {solver!r}: expected 'ipopt' or 'sqp'")
        fmax = pb.params.thrust_max
        self._lbw = np.concatenate([np.full(nx * (pb.Np + 1), -np.inf), np.full(nu * pb.Nc, -fmax),
                                    np.zeros(n_obs * pb.Np)])
        self._ubw = np.concatenate([np.full(nx * (pb.Np + 1), np.inf), np.full(nu * pb.Nc, fmax),
                                    np.full(n_obs * pb.Np, np.inf)])
        self._lbg = np.concatenate([np.zeros(self._n_gap), np.zeros(self._n_sep)])
        self._ubg = np.concatenate([np.zeros(self._n_gap), np.full(self._n_sep, np.inf)])
        self._w0: np.ndarray | None = None
        self._lam_g0: np.ndarray | None = None

    def solve(self, x0: np.ndarray, y_ref: np.ndarray, e_ilc: np.ndarray | None = None,
              obstacles_W: np.ndarray | None = None) -> Solution:
        """One receding-horizon step.

        x0: (6,) measured state; y_ref: (Np, 3) reference outputs at n+1 … n+Np in W;
        e_ilc: (Np, 3) ILC error memory at n+1 … n+Np (None → plain MPC, e = 0);
        obstacles_W: (k, 2) positions of other vessels to keep `separation` from (nearest first;
        ignored when the problem has no separation constraint).
        """
        pb = self.problem
        e = np.zeros((pb.Np, 3)) if e_ilc is None else e_ilc
        obs = np.tile(x0[:2] + 1e3, (self._n_obs, 1))  # unused slots: far away
        if self._n_obs and obstacles_W is not None and len(obstacles_W):
            k = min(len(obstacles_W), self._n_obs)
            obs[:k] = np.asarray(obstacles_W)[:k]
        # CasADi vec() is column-major: a (3, Np) matrix is the rows of (Np, 3) concatenated.
        p = np.concatenate([x0, y_ref.reshape(-1), e.reshape(-1), obs.reshape(-1)])
        w0 = self._warm_start(x0)
        args = {"x0": w0, "p": p, "lbx": self._lbw, "ubx": self._ubw, "lbg": self._lbg, "ubg": self._ubg}
        if self._lam_g0 is not None:
            args["lam_g0"] = self._lam_g0
        t0 = time.perf_counter()
        sol = self._solver(**args)
        solve_ms = (time.perf_counter() - t0) * 1e3
        ok = bool(self._solver.stats()["success"])
        w = np.asarray(sol["x"]).ravel()
        self._w0, self._lam_g0 = w, np.asarray(sol["lam_g"]).ravel()
        n_x = 6 * (pb.Np + 1)
        X = w[:n_x].reshape(pb.Np + 1, 6)
        U = w[n_x:n_x + 4 * pb.Nc].reshape(pb.Nc, 4)
        return Solution(thrust=np.clip(U[0], -pb.params.thrust_max, pb.params.thrust_max), pred=X,
                        cost=float(sol["f"]), ok=ok, solve_ms=solve_ms)

    def _warm_start(self, x0: np.ndarray) -> np.ndarray:
        """The previous solution shifted by one step; the measured state at the first node."""
        pb = self.problem
        n_x = 6 * (pb.Np + 1)
        slack = np.zeros(self._n_obs * pb.Np)
        if self._w0 is None:
            X = np.tile(x0, pb.Np + 1)
            return np.concatenate([X, np.zeros(4 * pb.Nc), slack])
        X = self._w0[:n_x].reshape(pb.Np + 1, 6)
        U = self._w0[n_x:n_x + 4 * pb.Nc].reshape(pb.Nc, 4)
        X = np.vstack([X[1:], X[-1:]])
        X[0] = x0
        U = np.vstack([U[1:], U[-1:]])
        return np.concatenate([X.ravel(), U.ravel(), slack])


@dataclass
class IlcMemory:
    """e_k(n) = Σ_{m=1}^{k−1} (y_m(n) − y_ref(n)) of eq. 29, indexed by step n inside an attempt.

    Errors are stored in the frame of the docking line (the port frame P), so that they stay
    meaningful if the host has turned a little between attempts.
    """

    steps: int  # steps per attempt
    errors_P: np.ndarray = field(init=False)  # (steps, 3) accumulated error
    attempts: int = field(init=False, default=0)  # completed attempts in the sum
    _current: np.ndarray = field(init=False)
    _seen: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.errors_P = np.zeros((self.steps, 3))
        self._current = np.zeros((self.steps, 3))
        self._seen = np.zeros(self.steps, dtype=bool)

    def record(self, n: int, error_P: np.ndarray) -> None:
        """Store the measured error y(n) − y_ref(n) of step n of the running attempt."""
        if 0 <= n < self.steps:
            self._current[n] = error_P
            self._seen[n] = True

    def finish_attempt(self) -> None:
        """Add the running attempt's errors to the memory (steps it never reached add nothing)."""
        self.errors_P += np.where(self._seen[:, None], self._current, 0.0)
        self.attempts += 1
        self._current[:] = 0.0
        self._seen[:] = False

    def window(self, n: int, length: int) -> np.ndarray:
        """(length, 3) memory at steps n … n+length−1, the last step held beyond the attempt."""
        idx = np.clip(np.arange(n, n + length), 0, self.steps - 1)
        return self.errors_P[idx]

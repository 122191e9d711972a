"""ILMPC of the paper, §4 (eq. 26–30): NMPC by multiple shooting plus the ILC error memory.

The problem description (`TrackingProblem`: model, horizons, weights, bounds) is separate from the
solver built from it (`Ilmpc`), which is built once per process and then stepped, warm-started from
its previous solution. CasADi stays inside this module.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from fleet.model import MODEL_FIELDS, VesselParams, rk4_step


@dataclass(frozen=True)
class TrackingProblem:
    """eq. 27/29: min Σ_{i=1}^{Np} ‖ŷ(n+i) − y_ref(n+i) + e(n+i)‖²_Q + Σ_{i=0}^{Nc−1} ‖u(n+i)‖²_R.

    Every value comes from the brain's context (``vessel_agent.paper.tracking_problem``): its
    ``controller`` parameters, the vessel's prediction model and the control period; none has a
    default of its own here.
    """

    params: VesselParams  # the agent's prediction model (possibly mismatched)
    dt: float  # s, sampling time T
    Np: int  # prediction horizon
    Nc: int  # control horizon: u(n+i) = u(n+Nc−1) for i ≥ Nc
    Q: tuple[float, float, float]
    R: tuple[float, float, float, float]
    output_offset: tuple[float, float, float]  # prediction-model output error
    predict_substeps: int
    sqp_iterations: int  # sqp: iterations per step (1: a real-time iteration)
    # Beyond the paper: keep predicted positions at least `separation` m from up to `max_obstacles`
    # other vessels (soft constraint, slack weighted by `separation_weight`); 0 disables it.
    separation: float
    max_obstacles: int = 3
    separation_weight: float = 1e4


@dataclass(frozen=True)
class Solution:
    thrust: np.ndarray  # (4,) N, the first input u(n)
    pred: np.ndarray  # (Np + 1, 6) predicted states
    cost: float
    ok: bool
    solve_ms: float | None  # None: not measured by the tracker (the shell measures the brain's step)


NX, NU = 6, 4  # state X = [x, y, ψ, u, v, r], input F = [f1, f2, f3, f4]
NY = 3  # output y = [x, y, ψ]
FAR_AWAY_M = 1e3  # m: where the unused obstacle slots are put (beyond any separation)
SOLVER_OPTIONS: dict[str, dict] = {  # the sqp entry's max_iter is the problem's sqp_iterations
    "ipopt": {"ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes", "ipopt.tol": 1e-10,
              "ipopt.acceptable_tol": 1e-9, "ipopt.max_iter": 200},
    "sqp": {"qpsol": "qrqp", "print_time": False, "print_header": False, "print_iteration": False,
            "print_status": False, "max_iter": 50, "tol_pr": 1e-10, "tol_du": 1e-10, "min_step_size": 1e-14,
            "qpsol_options": {"print_iter": False, "print_header": False, "print_info": False,
                              "error_on_fail": False}},
}
PLUGIN = {"ipopt": "ipopt", "sqp": "sqpmethod"}  # CasADi's plugin of each of vessel_agent.paper_params.SOLVERS


@dataclass(frozen=True)
class Layout:
    """Where each part lies in the decision vector w and in the parameter vector p (slices)."""

    states: slice  # X(n) … X(n+Np), column by column: (Np + 1) × NX
    inputs: slice  # U(n) … U(n+Nc−1): Nc × NU
    slacks: slice  # separation slacks: Np × n_obs
    x0: slice  # measured state
    y_ref: slice  # Np × NY
    e_ilc: slice  # Np × NY
    obstacles: slice  # n_obs × 2
    model: slice  # MODEL_FIELDS: NLP parameters, so one library serves every vessel
    offset: slice  # output offset, NY
    separation: slice  # the squared separation distance (when there are obstacles)
    n_gap: int  # equality constraints: the shooting gaps (the separations' inequalities follow them)

    @classmethod
    def of(cls, pb: TrackingProblem) -> "Layout":
        n_obs = obstacle_slots(pb)

        def parts(*sizes: int) -> list[slice]:
            out, at = [], 0
            for size in sizes:
                out.append(slice(at, at + size))
                at += size
            return out

        w = parts(NX * (pb.Np + 1), NU * pb.Nc, n_obs * pb.Np)
        p = parts(NX, NY * pb.Np, NY * pb.Np, 2 * n_obs, len(MODEL_FIELDS), NY, 1 if n_obs else 0)
        return cls(*w, *p, n_gap=NX * (pb.Np + 1))

    @property
    def n_w(self) -> int:
        return self.slacks.stop

    @property
    def n_p(self) -> int:
        return self.separation.stop


def obstacle_slots(pb: TrackingProblem) -> int:
    return pb.max_obstacles if pb.separation > 0 else 0


def _nlp(pb: TrackingProblem, L: Layout) -> dict:
    """The NLP of eq. 27/29 by multiple shooting, with the model's parameters as NLP parameters."""
    w, p = ca.SX.sym("w", L.n_w), ca.SX.sym("p", L.n_p)
    X = ca.reshape(w[L.states], NX, pb.Np + 1)
    U = ca.reshape(w[L.inputs], NU, pb.Nc)
    slack = w[L.slacks]
    x0, y_ref, e_ilc = p[L.x0], ca.reshape(p[L.y_ref], NY, pb.Np), ca.reshape(p[L.e_ilc], NY, pb.Np)
    obstacles = ca.reshape(p[L.obstacles], 2, obstacle_slots(pb))
    model = VesselParams(**dict(zip(MODEL_FIELDS, ca.vertsplit(p[L.model]))), thrust_max=pb.params.thrust_max)
    offset = p[L.offset]
    h = pb.dt / pb.predict_substeps

    def f_d(x: ca.SX, u: ca.SX) -> ca.SX:  # eq. 26: x(n+1) = f_d(x(n), u(n))
        s, uu = ca.vertsplit(x), ca.vertsplit(u)
        for _ in range(pb.predict_substeps):
            s = rk4_step(s, uu, [0.0, 0.0, 0.0], model, h, ca.cos, ca.sin)
        return ca.vertcat(*s)

    Qm, Rm = ca.diag(ca.DM(pb.Q)), ca.diag(ca.DM(pb.R))
    cost = 0
    gaps = [X[:, 0] - x0]  # multiple shooting: every shooting node is a decision variable
    for i in range(pb.Np):
        u = U[:, min(i, pb.Nc - 1)]
        gaps.append(X[:, i + 1] - f_d(X[:, i], u))
        err = X[0:NY, i + 1] + offset - y_ref[:, i] + e_ilc[:, i]  # eq. 29
        cost += ca.mtimes([err.T, Qm, err])
    for i in range(pb.Nc):
        cost += ca.mtimes([U[:, i].T, Rm, U[:, i]])
    separation = []
    n_obs = obstacle_slots(pb)
    for i in range(pb.Np):
        for j in range(n_obs):
            d = X[0:2, i + 1] - obstacles[:, j]
            s_ij = slack[i * n_obs + j]
            separation.append(ca.dot(d, d) + s_ij - p[L.separation])  # ≥ 0
            cost += pb.separation_weight * s_ij**2
    return {"x": w, "f": cost, "g": ca.vertcat(*gaps, *separation), "p": p}


def _structure(pb: TrackingProblem, solver: str) -> dict:
    """Everything that shapes the generated code (the model's parameters and offset do not)."""
    return {"Np": pb.Np, "Nc": pb.Nc, "Q": pb.Q, "R": pb.R, "dt": pb.dt, "predict_substeps": pb.predict_substeps,
            "obstacles": obstacle_slots(pb), "separation_weight": pb.separation_weight, "solver": solver,
            "casadi": ca.__version__}


class Ilmpc:
    """The NMPC of eq. 27 with the ILC term of eq. 29, built once and warm-started.

    `solver`: "ipopt" (the paper's choice) or "sqp" (CasADi sqpmethod with the qrqp active-set QP,
    exact Hessian; a few iterations per step when warm-started). `compiled`: the NLP's functions
    come from C code compiled once and cached on disk (:mod:`vessel_agent.codegen`), instead of
    CasADi's virtual machine; the same problem either way.
    """

    def __init__(self, problem: TrackingProblem, solver: str, compiled: bool) -> None:
        if solver not in PLUGIN:
            raise ValueError(f"unknown solver {solver!r}: expected one of {', '.join(PLUGIN)}")
        self.problem = pb = problem
        self.layout = L = Layout.of(pb)
        self.horizon, self.obstacle_slots = pb.Np, obstacle_slots(pb)  # as a tracker (vessel_agent.paper)
        opts = SOLVER_OPTIONS[solver] if solver == "ipopt" else {**SOLVER_OPTIONS[solver], "max_iter": pb.sqp_iterations}
        self._iteration_budget = pb.sqp_iterations if solver == "sqp" else None
        if compiled:
            from vessel_agent import codegen

            here = Path(__file__).resolve()
            key = codegen.key_of(_structure(pb, solver), [here, here.parents[1] / "fleet" / "model.py"])
            lib = codegen.library(key, lambda c_file: self._generate(pb, L, solver, c_file))
            self._solver = ca.nlpsol("ilmpc", PLUGIN[solver], str(lib), opts)
        else:
            self._solver = ca.nlpsol("ilmpc", PLUGIN[solver], _nlp(pb, L), opts)
        # The solver reads its inputs from and writes its outputs to these arrays in place (CasADi's
        # function buffer): converting arrays at every call cost more than a warm-started QP.
        S = self._solver
        self._in = {name: np.zeros(S.nnz_in(i)) for i, name in enumerate(S.name_in())}
        self._out = {name: np.zeros(S.nnz_out(i)) for i, name in enumerate(S.name_out())}
        self._buffer, self._evaluate = S.buffer()
        for i, name in enumerate(S.name_in()):
            self._buffer.set_arg(i, memoryview(self._in[name]))
        for i, name in enumerate(S.name_out()):
            self._buffer.set_res(i, memoryview(self._out[name]))
        fmax = pb.params.thrust_max
        n_sl = L.slacks.stop - L.slacks.start
        self._in["lbx"][:] = np.concatenate([np.full(L.states.stop, -np.inf), np.full(NU * pb.Nc, -fmax), np.zeros(n_sl)])
        self._in["ubx"][:] = np.concatenate([np.full(L.states.stop, np.inf), np.full(NU * pb.Nc, fmax), np.full(n_sl, np.inf)])
        self._in["ubg"][L.n_gap:] = np.inf  # lbg = 0: the gaps are equalities, the separations ≥ 0
        self._p = self._in["p"]
        self._p[L.model] = [getattr(pb.params, f) for f in MODEL_FIELDS]
        self._p[L.offset] = pb.output_offset
        if L.separation.stop > L.separation.start:
            self._p[L.separation] = pb.separation**2
        self._w0: np.ndarray | None = None
        self._lam_g0: np.ndarray | None = None

    @staticmethod
    def _generate(pb: TrackingProblem, L: Layout, solver: str, c_file: Path) -> None:
        interpreted = ca.nlpsol("ilmpc", PLUGIN[solver], _nlp(pb, L), SOLVER_OPTIONS[solver])
        cwd = os.getcwd()
        os.chdir(c_file.parent)  # CasADi writes the file where it runs
        try:
            interpreted.generate_dependencies(c_file.name)
        finally:
            os.chdir(cwd)

    def solve(self, x0: np.ndarray, y_ref: np.ndarray, e_ilc: np.ndarray | None = None,
              obstacles_W: np.ndarray | None = None) -> Solution:
        """One receding-horizon step.

        x0: (6,) measured state; y_ref: (Np, 3) reference outputs at n+1 … n+Np in W;
        e_ilc: (Np, 3) ILC error memory at n+1 … n+Np (None → plain MPC, e = 0);
        obstacles_W: (k, 2) positions of other vessels to keep `separation` from (nearest first;
        ignored when the problem has no separation constraint).
        """
        pb, L, p = self.problem, self.layout, self._p
        n_obs = obstacle_slots(pb)
        p[L.x0] = x0
        # CasADi reshape is column-major: a (3, Np) matrix is the rows of (Np, 3) concatenated.
        p[L.y_ref] = y_ref.reshape(-1)
        p[L.e_ilc] = 0.0 if e_ilc is None else e_ilc.reshape(-1)
        if n_obs:
            obs = np.tile(x0[:2] + FAR_AWAY_M, (n_obs, 1))  # unused slots: far away
            if obstacles_W is not None and len(obstacles_W):
                k = min(len(obstacles_W), n_obs)
                obs[:k] = np.asarray(obstacles_W)[:k]
            p[L.obstacles] = obs.reshape(-1)
        given, out = self._in, self._out
        self._warm_start(x0, given["x0"])
        given["lam_g0"][:] = 0.0 if self._lam_g0 is None else self._lam_g0
        t0 = time.perf_counter()
        self._evaluate()
        if not np.all(np.isfinite(out["x"])):  # a diverged step: start again from the measured state
            given["x0"][:] = self._cold_start(x0)
            given["lam_g0"][:] = 0.0
            self._evaluate()
        solve_ms = (time.perf_counter() - t0) * 1e3
        w = out["x"].copy()
        stats = self._buffer.stats()
        # A real-time iteration stops at its budget by design: that is a step done, not a failure.
        ok = bool(stats["success"]) or (stats["return_status"] == "Maximum_Iterations_Exceeded"
                                        and stats["iter_count"] == self._iteration_budget)
        if not np.all(np.isfinite(w)):  # still no usable step: thrusters off, and a cold start next time
            self._w0, self._lam_g0 = None, None
            return Solution(thrust=np.zeros(NU), pred=np.tile(x0, (pb.Np + 1, 1)), cost=0.0, ok=False,
                            solve_ms=solve_ms)
        self._w0, self._lam_g0 = w, out["lam_g"].copy()
        X = w[L.states].reshape(pb.Np + 1, NX)
        U = w[L.inputs].reshape(pb.Nc, NU)
        return Solution(thrust=np.clip(U[0], -pb.params.thrust_max, pb.params.thrust_max), pred=X,
                        cost=float(out["f"][0]), ok=ok, solve_ms=solve_ms)

    def _cold_start(self, x0: np.ndarray) -> np.ndarray:
        """Every node at the measured state, no thrust."""
        pb, L = self.problem, self.layout
        return np.concatenate([np.tile(x0, pb.Np + 1), np.zeros(NU * pb.Nc), np.zeros(L.slacks.stop - L.slacks.start)])

    def _warm_start(self, x0: np.ndarray, into: np.ndarray) -> None:
        """Write into ``into`` the previous solution shifted by one step (each node and input takes
        the next one's value, the last ones are kept), the measured state at the first node and
        the slacks at zero; a cold start when there is no previous solution."""
        w, L = self._w0, self.layout
        if w is None:
            into[:] = self._cold_start(x0)
            return
        X, U = L.states, L.inputs
        into[X.start:X.start + NX] = x0
        into[X.start + NX:X.stop - NX] = w[X.start + 2 * NX:X.stop]
        into[X.stop - NX:X.stop] = w[X.stop - NX:X.stop]
        into[U.start:U.stop - NU] = w[U.start + NU:U.stop]
        into[U.stop - NU:U.stop] = w[U.stop - NU:U.stop]
        into[L.slacks] = 0.0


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

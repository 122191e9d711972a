"""The paper brain's parameters (``paper`` and its subclasses): its controller, its formation law's
gains, how it docks and how it sails a route — its own tuning, not the world's (docs/design.md,
"Brains").

A scenario sets them in ``[brain_params]``: ``[brain_params.controller]`` (what was ``[controller]``),
``[brain_params.formation]`` (the gains that were in ``[formation]``) and ``[brain_params.docking]``
(the timings and attempts that were in ``[docking]``). Their defaults are the paper's. This module imports no CasADi, so that the command line and the docs read it cheaply.
"""

from __future__ import annotations

from typing import Annotated, Literal, get_args

from pydantic import Field, model_validator

from fleet.brain import BrainParams
from fleet.geometry import PAPER_LINE_S
from fleet.params import Params

Solver = Literal["sqp", "ipopt"]
SOLVERS: tuple[str, ...] = get_args(Solver)  # the controller's solvers, the default first
Pos = Annotated[float, Field(gt=0.0)]
NonNeg = Annotated[float, Field(ge=0.0)]


class ControllerParams(Params):
    """The ILMPC of eq. 26–30: horizons, weights, solver, ILC."""

    Np: Annotated[int, Field(ge=1, le=100)] = 10  # prediction horizon (steps)
    Nc: Annotated[int, Field(ge=1, le=100)] = 9  # control horizon; inputs after Nc are held
    Q: tuple[NonNeg, NonNeg, NonNeg] = (50.0, 50.0, 10.0)  # weights on [x, y, ψ] error
    R: tuple[NonNeg, NonNeg, NonNeg, NonNeg] = (0.01, 0.01, 0.01, 0.01)  # weights on thrusts
    solver: Solver = "sqp"  # sqp: CasADi sqpmethod, qrqp QPs, warm-started; ipopt: the paper's, to convergence
    # sqp: SQP iterations per control step; 1 is a real-time iteration (one warm-started QP),
    # which stays within 0.2 mm of the converged closed loop on the paper's docking cases
    sqp_iterations: Annotated[int, Field(ge=1, le=50)] = 1
    compiled: bool = True  # the NLP's functions as C code compiled once (needs a C compiler)
    ilc: bool = True  # the iterative learning term: each attempt's errors carried to the next (eq. 29)
    predict_substeps: Annotated[int, Field(ge=1, le=20)] = 1  # RK4 steps per T in the prediction
    # Beyond the paper: keep predicted positions formation.safe_distance + separation_margin from
    # the other vessels while forming (a soft constraint in the NMPC).
    separation: bool = False
    separation_margin: NonNeg = 0.1  # m

    @model_validator(mode="after")
    def _nc_within_np(self) -> "ControllerParams":
        if self.Nc > self.Np:
            raise ValueError("controller.Nc must not exceed controller.Np")
        return self


class FormationGains(Params):
    """The formation law (eq. 16–18) and the avoidance field (eq. 19–23)."""

    k: Pos = 0.07  # PDE gain of eq. 18
    gain_scaling: Literal["paper", "fleet_size"] = "fleet_size"  # k/h² as printed, or capped at 4 vessels' gain
    apf: bool = True  # the artificial potential field: repulsion and rotating field (eq. 19–23)
    Q_star: Pos = 1.5  # m, repulsion range (eq. 19–21)
    delta: Pos = 1.0  # repulsion gain
    beta: NonNeg = 0.08  # velocity gain of the repulsion (eq. 23)
    gamma: NonNeg = 0.08  # velocity gain of the rotating field (eq. 23)
    # Not given by the paper: with k_d = 5 the rotating field (γ·k_d = 0.4 m/s) can turn a vessel
    # that the bounded formation term drives straight at another; θ_d = 30° keeps most of it repulsive.
    k_d: NonNeg = 5.0  # gain of the rotating field (eq. 22)
    theta_d_deg: Annotated[float, Field(gt=0.0, lt=90.0)] = 30.0  # deg, the rotating field's deflection θ_d
    max_speed: Pos = 0.5  # m/s, bound on the formation (PDE) part of the guidance velocity
    vessel_speed: Pos = 1.0  # m/s, bound on the whole guidance velocity, avoidance included


class DockingTimings(Params):
    """How the paper's docking machine sails its attempts (§4, Fig. 16): the docking line's timing,
    the legs to and from its origin, and how many attempts it makes."""

    duration: Pos = PAPER_LINE_S  # s from the line's origin to the port
    settle: NonNeg = 5.0  # s the reference holds at the port before the attempt ends
    return_duration: Pos = 15.0  # s to go back to the origin after a failed attempt
    approach_speed: Pos = 0.3  # m/s, from the formation slot to the line's origin
    hold_min: NonNeg = 2.0  # s settled at the line's origin before an attempt starts
    hold_max: Pos = 30.0  # s at most waiting to settle there; then the attempt starts anyway
    max_attempts: Annotated[int, Field(ge=1, le=50)] = 3  # attempts before it gives the docking up
    repeat_after_capture: bool = False  # fixed dock: release and run every attempt (the paper's Fig. 10–15)


class PaperParams(BrainParams):
    """The paper's controller, formation gains and docking timings, and how it sails a route its briefing gives."""

    controller: ControllerParams = Field(ControllerParams(), description="the ILMPC: Np, Nc, Q, R, solver, ilc, …")
    formation: FormationGains = Field(FormationGains(), description="the formation law's and the avoidance field's gains")
    docking: DockingTimings = Field(DockingTimings(), description="the docking line's timing, the legs to and from it, "
                                                               "the attempts")
    route_speed: float = Field(0.5, gt=0, le=5.0, description="m/s along a route's legs (goal, waypoints)")


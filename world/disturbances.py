"""The built-in disturbances (docs/design.md, "The sea"): each a :class:`fleet.disturbance.Disturbance`.

- ``force``: a constant [X, Y, N] (N, N, N·m) in the body frame, or in the world frame (rotated into
  each body frame every period) — a steady wind, or the paper's "current + wind" (eq. 28).
- ``current``: a uniform water velocity [u_c, v_c] (m/s) in W, steady or, with ``sigma``, slowly
  varying about it (a first-order Gauss–Markov process on each axis); with linear damping it pushes
  with τ_d = D ν_c in the body frame.
- ``shear_current``: a linearly sheared current, [u_c, v_c] = value + gradient · ([x, y] − origin) in W.
- ``vortex_current``: a Lamb–Oseen vortex of circulation Γ and core radius r_c, its centre drifting
  uniformly: v_θ(r) = Γ/(2π r) (1 − e^(−r²/r_c²)).
- ``gridded_current``: a current read from NetCDF (CF ``eastward_sea_water_velocity`` and
  ``northward_sea_water_velocity`` on x, y in W and time), bilinear in space, linear in time (the
  ``netcdf`` extra).
- ``waves``: irregular waves from a JONSWAP or Pierson–Moskowitz spectrum, long- or short-crested:
  first-order forces and the drift on a box hull (:mod:`world.waves`).
- ``wind``: a mean wind with Harris gusts, its forces from the wind relative to each hull.
- ``displacement``: [dx, dy, dψ] added once to the true pose when its window opens (world or body frame).
- ``sensor_bias`` / ``sensor_noise``: added to the sensed navigation [x, y, ψ] (a bias, or the
  standard deviations of a Gaussian noise, drawn from the component's own stream).

The three fields of current push as ``current`` does, τ_d = D ν_c with the water's velocity at each
vessel (:class:`CurrentField`).

The paper's kinds compute vessel by vessel with the scalar functions of :mod:`fleet.model`, so that
the paper's scenarios keep their truth bit for bit; the sea's are vectorised over vessels and
components (:mod:`world.waves`), and so are the fields of current.
"""

from __future__ import annotations

import abc
import importlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal, Sequence

import numpy as np
from pydantic import Field, model_validator

from fleet.disturbance import Disturbance, DisturbanceContext, DisturbanceParams
from fleet.model import world_to_body
from fleet.scenario import Coordinate, Scenario
from world import waves

Vec3 = tuple[Coordinate, Coordinate, Coordinate]
Frame = Literal["body", "world"]
Deviation = Annotated[float, Field(ge=0.0, le=1e6)]
Positive = Annotated[float, Field(gt=0.0, le=1e6)]
Length = Annotated[float, Field(gt=0.0, le=1000.0)]  # m
Degrees = Annotated[float, Field(ge=-360.0, le=360.0)]
MAX_SPEED = 20.0  # m/s: a water speed beyond this is a mistake (the fastest tidal races run at about 5)
Speed = Annotated[float, Field(ge=-MAX_SPEED, le=MAX_SPEED)]  # m/s, one axis of a current
Point = tuple[Coordinate, Coordinate]  # [x, y] in W, m


class ForceParams(DisturbanceParams):
    value: Vec3 = Field(description="[X, Y, N] in N, N, N·m")
    frame: Frame = Field("body", description="body: in each vessel's frame; world: in W, rotated every period")


class Force(Disturbance):
    """A constant force [X, Y, N], in the body frame or in W (a steady wind, the paper's eq. 28)."""

    Params = ForceParams

    def force(self, t: float, states: np.ndarray) -> list[list[float]]:
        X, Y, N = self.ctx.params.value
        if self.ctx.params.frame == "body":
            return [[X, Y, N]] * len(states)
        return [[*world_to_body(X, Y, psi), N] for psi in states[:, 2].tolist()]


class CurrentParams(DisturbanceParams):
    value: tuple[Coordinate, Coordinate] = Field(description="[u_c, v_c] in W, m/s: the mean")
    sigma: Deviation = Field(0.0, description="m/s: the standard deviation of its slow variation on each axis; 0: steady")
    tau: Positive = Field(600.0, description="s: the time constant of that variation (Gauss–Markov)")


class Current(Disturbance):
    """A uniform current [u_c, v_c] in W, steady or slowly varying: τ_d = D ν_c in the body frame."""

    Params = CurrentParams

    def __init__(self, ctx: DisturbanceContext) -> None:
        super().__init__(ctx)
        sigma = ctx.params.sigma  # the variation starts from its stationary distribution
        self.variation = sigma * ctx.rng.standard_normal(2) if sigma > 0 else None

    def force(self, t: float, states: np.ndarray) -> list[list[float]]:
        p, (u, v) = self.ctx.model, self.ctx.params.value
        if self.variation is not None:  # the current of this period, then a step of its variation
            u, v = u + float(self.variation[0]), v + float(self.variation[1])
            self.variation = waves.gauss_markov_step(self.variation, self.ctx.params.sigma, self.ctx.params.tau,
                                                     self.ctx.dt, self.ctx.rng)
        rows = []
        for psi in states[:, 2].tolist():
            u_c, v_c = world_to_body(u, v, psi)
            rows.append([p.Xu * u_c, p.Yv * v_c, 0.0])
        return rows


class CurrentField(Disturbance, metaclass=abc.ABCMeta):
    """A current that varies in space (and time), pushing as ``current`` does: τ_d = [Xu u_c, Yv v_c, 0]
    with [u_c, v_c] the water's velocity at each vessel rotated into its body frame."""

    @abc.abstractmethod
    def velocity(self, t: float, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """[u_c], [v_c] (each (N,), m/s in W) at time ``t`` and the positions ``x``, ``y`` (N,) in W."""

    def force(self, t: float, states: np.ndarray) -> np.ndarray:
        u, v = self.velocity(t, states[:, 0], states[:, 1])
        c, s, p = np.cos(states[:, 2]), np.sin(states[:, 2]), self.ctx.model
        return np.column_stack([p.Xu * (c * u + s * v), p.Yv * (c * v - s * u), np.zeros(len(states))])


Rate = Annotated[float, Field(ge=-10.0, le=10.0)]  # 1/s, a velocity gradient


class ShearCurrentParams(DisturbanceParams):
    value: tuple[Speed, Speed] = Field(description="[u_c, v_c] in W at the origin, m/s")
    origin: Point = Field((0.0, 0.0), description="[x, y] in W, m: where the current is value")
    gradient: tuple[tuple[Rate, Rate], tuple[Rate, Rate]] = Field(
        description="[[du/dx, du/dy], [dv/dx, dv/dy]] in 1/s: the current's change across W")


class ShearCurrent(CurrentField):
    """A linearly sheared current: [u_c, v_c] = value + gradient · ([x, y] − origin) in W; τ_d = D ν_c."""

    Params = ShearCurrentParams

    def velocity(self, t: float, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.ctx.params
        (dudx, dudy), (dvdx, dvdy) = p.gradient
        dx, dy = x - p.origin[0], y - p.origin[1]
        return p.value[0] + dudx * dx + dudy * dy, p.value[1] + dvdx * dx + dvdy * dy


LAMB_OSEEN_PEAK = 0.6381726863  # the greatest (1 − e^(−x²))/x, at x = 1.1209: v_θ's peak is this × Γ/(2π r_c)


class VortexCurrentParams(DisturbanceParams):
    centre: Point = Field(description="[x, y] in W at t = 0, m")
    circulation: Annotated[float, Field(ge=-1e6, le=1e6)] = Field(
        description="Γ, m²/s: positive turns counter-clockwise")
    core: Annotated[float, Field(gt=0.0, le=1e5)] = Field(description="r_c, m: the core radius (the peak speed at 1.12 r_c)")
    drift: tuple[Speed, Speed] = Field((0.0, 0.0), description="[u, v] in W, m/s: the centre's uniform motion")

    @model_validator(mode="after")
    def _peak(self) -> VortexCurrentParams:
        peak = LAMB_OSEEN_PEAK * abs(self.circulation) / (2 * math.pi * self.core)
        if peak > MAX_SPEED:
            raise ValueError(f"circulation: its peak speed 0.638 |Γ|/(2π core) is {peak:.3g} m/s, more than "
                             f"{MAX_SPEED:g} m/s")
        return self


class VortexCurrent(CurrentField):
    """A Lamb–Oseen vortex, its centre drifting: v_θ(r) = Γ/(2π r) (1 − e^(−r²/r_c²)); τ_d = D ν_c."""

    Params = VortexCurrentParams

    def velocity(self, t: float, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        p = self.ctx.params
        dx, dy = x - (p.centre[0] + p.drift[0] * t), y - (p.centre[1] + p.drift[1] * t)
        r2, rc2 = dx * dx + dy * dy, p.core * p.core
        # the angular speed v_θ/r = Γ/(2π r²) (1 − e^(−r²/r_c²)): Γ/(2π r_c²) at the centre
        ratio = np.divide(-np.expm1(-r2 / rc2), r2, out=np.full(np.shape(r2), 1 / rc2), where=r2 > 0)
        omega = p.circulation / (2 * math.pi) * ratio
        return -omega * dy, omega * dx


CF_VELOCITY = ("eastward_sea_water_velocity", "northward_sea_water_velocity")  # the CF standard names read


@dataclass(frozen=True)
class Grid:
    """A current on a grid: ``x`` (nx,) and ``y`` (ny,) in m in W, increasing; ``t`` (nt,) in s of the
    run, increasing ([0]: a steady field); ``uv`` (nt, 2, ny, nx), [u_c, v_c] in m/s."""

    x: np.ndarray
    y: np.ndarray
    t: np.ndarray
    uv: np.ndarray

    def at(self, t: float, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """[u_c, v_c] (2, N) at time ``t`` and positions (N,): bilinear in space, linear in time; beyond the
        grid (or its time), the value at its edge."""
        ix, wx = _cell(self.x, x)
        iy, wy = _cell(self.y, y)

        def bilinear(f: np.ndarray) -> np.ndarray:  # (2, ny, nx) → (2, N)
            return ((1 - wy) * ((1 - wx) * f[:, iy, ix] + wx * f[:, iy, ix + 1])
                    + wy * ((1 - wx) * f[:, iy + 1, ix] + wx * f[:, iy + 1, ix + 1]))

        if len(self.t) == 1:
            return bilinear(self.uv[0])
        (k,), (w,) = _cell(self.t, np.array([t], dtype=float))
        return (1 - w) * bilinear(self.uv[k]) + w * bilinear(self.uv[k + 1])


def _cell(grid: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """For each of ``q``: the cell i of the increasing ``grid`` (at least 2 points) it lies in and its
    fraction w across it, clamped to the grid's ends."""
    q = np.clip(q, grid[0], grid[-1])
    i = np.clip(np.searchsorted(grid, q, side="right") - 1, 0, len(grid) - 2)
    return i, (q - grid[i]) / (grid[i + 1] - grid[i])


def read_grid(path: Path, scale: float = 1.0) -> Grid:
    """The current of the NetCDF file ``path``, times ``scale``; what is wrong with it: ValueError, one line
    naming the parameter ``path``. Its variables are found by their CF ``standard_name`` alone
    (:data:`CF_VELOCITY`; a ``u`` may as well be the wind's), on the coordinates ``x`` and ``y`` (m in W)
    and, if it varies, ``time``: seconds of the run — a plain number as it is, a duration in other units
    (``hours``) converted, a CF date ("<unit> since <epoch>") counted from the file's first. Dimensions of
    one point (a depth) are dropped."""
    try:
        import xarray as xr
        importlib.import_module("netCDF4")  # its engine
    except ImportError:
        raise ValueError("gridded_current needs the netcdf extra: pip install 'usv-fleet[netcdf]'") from None
    if not path.is_file():
        raise ValueError(f"path: {path} is not a file" if path.exists() else f"path: no such file {path}")
    try:
        ds = xr.open_dataset(path, engine="netcdf4", decode_timedelta=True)
    except Exception as exc:  # whatever the engine says of a file it cannot read
        raise ValueError(f"path: {path} is not a readable NetCDF file: {' '.join(str(exc).split())}") from None
    with ds:
        names = {}
        for var in ds.data_vars:
            names.setdefault(ds[var].attrs.get("standard_name"), var)
        missing = [n for n in CF_VELOCITY if n not in names]
        if missing:
            raise ValueError(f"path: {path} has no variable of standard_name {' nor '.join(missing)}")
        fields = [ds[names[n]] for n in CF_VELOCITY]
        fields = [f.squeeze([d for d in f.dims if f.sizes[d] == 1 and d not in ("x", "y", "time")]) for f in fields]
        dims = set(fields[0].dims)
        for f in fields:
            if not ({"x", "y"} <= set(f.dims) <= {"x", "y", "time"} and set(f.dims) == dims and dims <= set(f.coords)):
                raise ValueError(f"path: {f.name} is on ({', '.join(map(str, f.dims))}): expected the coordinates x and "
                                 "y (m in the scenario's frame W) and, if it varies, time (s), for both velocities")
        order = [d for d in ("time", "y", "x") if d in dims]  # a file's variables share its coordinates
        u, v = (f.sortby(["y", "x"]).transpose(*order) for f in fields)
        x, y = u["x"].values.astype(float), u["y"].values.astype(float)
        time = u["time"].values if "time" in order else np.zeros(1)
        uv = scale * np.stack([u.values, v.values], axis=-3).astype(float).reshape(-1, 2, len(y), len(x))
    if len(x) < 2 or len(y) < 2 or np.any(np.diff(x) <= 0) or np.any(np.diff(y) <= 0):
        raise ValueError(f"path: its grid needs 2 distinct x and y at least (it has {len(x)} × {len(y)})")
    if time.dtype.kind not in "Mmiuf":
        raise ValueError(f"path: its time ({time.dtype}) is neither seconds nor dates of the standard calendar")
    if time.dtype.kind == "M":
        t = (time - time[0]) / np.timedelta64(1, "s")
    else:
        t = time / np.timedelta64(1, "s") if time.dtype.kind == "m" else time.astype(float)
    if np.any(np.diff(t) <= 0):
        raise ValueError("path: its time is not increasing")
    if not np.all(np.abs(uv) <= MAX_SPEED):
        raise ValueError(f"path: its velocities (× scale) are missing (NaN) or beyond {MAX_SPEED:g} m/s somewhere")
    return Grid(x, y, t, uv)


class GriddedCurrentParams(DisturbanceParams):
    path: Annotated[str, Field(min_length=1, max_length=4096)] = Field(
        description="the NetCDF file (CF eastward/northward_sea_water_velocity on x, y in m, time in s); "
                    "relative: to the scenario file's folder")
    scale: Annotated[float, Field(ge=-10.0, le=10.0)] = Field(1.0, description="multiplies the field (−1: reversed)")


class GriddedCurrent(CurrentField):
    """A current read from NetCDF (CF names, on x, y in W): bilinear in space, linear in time; τ_d = D ν_c."""

    Params = GriddedCurrentParams

    def __init__(self, ctx: DisturbanceContext) -> None:
        super().__init__(ctx)
        self.grid = read_grid((ctx.folder or Path()) / ctx.params.path, ctx.params.scale)

    def check(self, scenario: Scenario, vessels: Sequence[str]) -> None:
        """The grid covers the start of every vessel it acts on and the fixed dock; its time, if it varies,
        the run (``sim.t_max``)."""
        g, places = self.grid, [(f"vessel {c.id}'s start", c.pose) for c in scenario.vessel if c.id in vessels]
        if scenario.docking is not None and scenario.docking.port is not None:
            places.append(("the fixed dock", scenario.docking.port))
        for what, (x, y, _) in places:
            if not (g.x[0] <= x <= g.x[-1] and g.y[0] <= y <= g.y[-1]):
                raise ValueError(f"path: its grid (x {g.x[0]:g}..{g.x[-1]:g} m, y {g.y[0]:g}..{g.y[-1]:g} m) does "
                                 f"not cover {what} [{x:g}, {y:g}]")
        t_max = scenario.sim.t_max
        if len(g.t) > 1 and not (g.t[0] <= 0.0 and g.t[-1] >= t_max):
            raise ValueError(f"path: its time ({g.t[0]:g}..{g.t[-1]:g} s) does not cover the run's 0..{t_max:g} s "
                             "(sim.t_max)")

    def velocity(self, t: float, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        u, v = self.grid.at(t, x, y)
        return u, v


class DisplacementParams(DisturbanceParams):
    value: Vec3 = Field(description="[dx, dy, dψ] in m, m, rad")
    frame: Frame = Field("world", description="world: in W; body: dx, dy in each vessel's frame")


class Displacement(Disturbance):
    """A jump of the true pose [dx, dy, dψ], once when its window opens (a step disturbance)."""

    Params = DisplacementParams

    def displace(self, t: float, states: np.ndarray) -> list[list[float]]:
        dx, dy, dpsi = self.ctx.params.value
        rows = []
        for psi in states[:, 2].tolist():
            if self.ctx.params.frame == "body":
                c, s = math.cos(psi), math.sin(psi)
                rows.append([c * dx - s * dy, s * dx + c * dy, dpsi])
            else:
                rows.append([dx, dy, dpsi])
        return rows


class SensorBiasParams(DisturbanceParams):
    value: Vec3 = Field(description="[x, y, ψ] added to the sensed navigation, m, m, rad")


class SensorBias(Disturbance):
    """A constant bias on the sensed navigation [x, y, ψ]."""

    Params = SensorBiasParams

    def sense(self, t: float, nav: np.ndarray) -> np.ndarray:
        return np.tile(np.array(self.ctx.params.value, dtype=float), (len(nav), 1))


class SensorNoiseParams(DisturbanceParams):
    value: tuple[Deviation, Deviation, Deviation] = Field(description="standard deviations on [x, y, ψ], m, m, rad")


class SensorNoise(Disturbance):
    """White Gaussian noise on the sensed navigation [x, y, ψ], from the component's own stream."""

    Params = SensorNoiseParams

    def sense(self, t: float, nav: np.ndarray) -> np.ndarray:
        sd = np.array(self.ctx.params.value, dtype=float)
        out = np.zeros((len(nav), 3))
        axes = np.flatnonzero(sd > 0)
        if len(axes):
            out[:, axes] = self.ctx.rng.normal(0.0, sd[axes], size=(len(nav), len(axes)))
        return out


class WavesParams(DisturbanceParams):
    hs: Annotated[float, Field(ge=0.0, le=20.0)] = Field(description="significant height Hs, m (model scale: centimetres)")
    tp: Annotated[float, Field(gt=0.0, le=60.0)] = Field(description="peak period Tp, s")
    spectrum: Literal["jonswap", "pierson_moskowitz"] = Field("jonswap", description="the spectrum's shape")
    gamma: Annotated[float, Field(ge=1.0, le=10.0)] = Field(3.3, description="JONSWAP's peak enhancement γ (1: PM)")
    direction: Degrees = Field(0.0, description="deg in W the waves travel towards (0: east, 90: north)")
    spreading: Annotated[float, Field(ge=1.0, le=100.0)] | None = Field(
        None, description="s of the cos-2s spreading (short-crested); none: long-crested")
    components: Annotated[int, Field(ge=1, le=1000)] = Field(100, description="regular components summed")
    length: Length = Field(1.2, description="m: the hull box's length (ours, for the paper's 1.2 m model)")
    beam: Length = Field(0.3, description="m: its beam")
    draft: Length = Field(0.03, description="m: its draft")
    drift: bool = Field(True, description="the second-order drift: its mean and its slow variation (Newman)")


class Waves(Disturbance):
    """Irregular waves (JONSWAP or Pierson–Moskowitz, long- or short-crested): first-order forces and drift."""

    Params = WavesParams

    def __init__(self, ctx: DisturbanceContext) -> None:
        super().__init__(ctx)
        p = ctx.params
        gamma = 1.0 if p.spectrum == "pierson_moskowitz" else p.gamma
        self.sea = waves.Sea.draw(ctx.rng, p.hs, p.tp, gamma, math.radians(p.direction), p.spreading, p.components)
        self.loads = self.sea.on(p.length, p.beam, p.draft)

    def force(self, t: float, states: np.ndarray) -> np.ndarray:
        return self.loads.forces(t, states, self.ctx.params.drift)

    def logged(self) -> dict[str, list[float]]:
        """The elevation ζ (m) at each vessel when the period began."""
        return {} if self.loads.elevation is None else {"elevation": self.loads.elevation.tolist()}


class WindParams(DisturbanceParams):
    speed: Annotated[float, Field(ge=0.0, le=100.0)] = Field(description="m/s: the mean wind at 10 m")
    direction: Degrees = Field(0.0, description="deg in W the wind blows towards (0: east, 90: north)")
    gusts: Literal["harris", "none"] = Field("harris", description="the gusts' spectrum, or none: a steady wind")
    length_scale: Positive = Field(1800.0, description="m: the Harris spectrum's length L (scale it as the hull)")
    kappa: Positive = Field(0.0026, description="the surface drag coefficient κ of the Harris spectrum")
    components: Annotated[int, Field(ge=1, le=1000)] = Field(100, description="regular gust components summed")
    frontal_area: Positive = Field(0.03, description="m²: the hull's frontal projected area above water (ours)")
    lateral_area: Positive = Field(0.12, description="m²: its lateral projected area (ours)")
    length: Length = Field(1.2, description="m: its length overall")
    cx: Positive = Field(0.7, description="the surge coefficient c_x (Fossen: 0.5–0.9)")
    cy: Positive = Field(0.8, description="the sway coefficient c_y (0.7–0.95)")
    cn: Positive = Field(0.1, description="the yaw coefficient c_n (0.05–0.2)")


class Wind(Disturbance):
    """A mean wind with Harris gusts; forces from the wind relative to each hull (Fossen's coefficients)."""

    Params = WindParams

    def __init__(self, ctx: DisturbanceContext) -> None:
        super().__init__(ctx)
        p = ctx.params
        self.gusts = (waves.Gusts.draw(ctx.rng, p.speed, p.length_scale, p.kappa, p.components, 0.5 / ctx.dt)
                      if p.gusts == "harris" and p.speed > 0 else None)

    def force(self, t: float, states: np.ndarray) -> np.ndarray:
        p = self.ctx.params
        speed = p.speed + (float(self.gusts.speed(t)) if self.gusts is not None else 0.0)
        return waves.wind_forces(states, speed, math.radians(p.direction), p.frontal_area, p.lateral_area,
                                 p.length, p.cx, p.cy, p.cn)

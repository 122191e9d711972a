"""The fields of current (world/disturbances.py: shear_current, vortex_current, gridded_current): their
velocities against the equations, the force they push with, and a bad field's one line before anything
starts."""

from __future__ import annotations

import math
import sys

import numpy as np
import pytest

from fleet.disturbance import DisturbanceError
from fleet.disturbances import sea_of
from fleet.run.loading import load
from fleet.scenario import parse_scenario
from world.core import World

xr = pytest.importorskip("xarray")

HEAD = ('name = "sea"\nbrain = "pid"\n[sim]\nt_max = 2.0\n[[vessel]]\nid = "A"\npose = [2.0, 0.0, 0.0]\n'
        '[task]\nkind = "station_keeping"\npose = [2.0, 0.0, 0.0]\nhold = 100.0\n')
SHEAR = 'kind = "shear_current"\nvalue = [0.1, -0.05]\norigin = [1.0, 2.0]\ngradient = [[0.01, 0.02], [-0.03, 0.04]]\n'
A, B, C, D = 0.1, 0.01, -0.05, 0.02  # the gridded field: u = a + b x, v = c + d y (and a + 0.1 at the later time)


def built(table: str, beside=None, head: str = HEAD):
    """The disturbance of the scenario ``head`` with the one ``[[disturbance]]`` ``table``, built."""
    sc = parse_scenario(head + "[[disturbance]]\n" + table)
    return sea_of(sc, beside).build(sc)[0][1]


def write_field(path, times=(0.0, 100.0), x=np.linspace(-5.0, 5.0, 11), y=np.linspace(-4.0, 6.0, 6),
                names=("eastward_sea_water_velocity", "northward_sea_water_velocity")) -> None:
    """A NetCDF file of u = a + b x (+ 0.1 at the second time), v = c + d y on the grid (y, x), at ``times``."""
    X, Y = np.meshgrid(x, y)
    u = np.stack([A + 0.1 * k + B * X for k in range(len(times))])
    v = np.stack([C + D * Y for _ in times])
    ds = xr.Dataset({"uo": (("time", "y", "x"), u, {"standard_name": names[0], "units": "m s-1"}),
                     "vo": (("time", "y", "x"), v, {"standard_name": names[1], "units": "m s-1"})},
                    coords={"x": ("x", x, {"units": "m"}), "y": ("y", y, {"units": "m"}), "time": ("time", np.array(times))})
    ds.to_netcdf(path)


# -- shear -----------------------------------------------------------------------------------------
def test_a_shear_current_is_its_value_plus_the_gradient_times_the_offset_from_its_origin():
    shear = built(SHEAR)
    x, y = np.array([1.0, 3.0, -2.0, 10.0]), np.array([2.0, 0.0, 5.0, -7.0])
    u, v = shear.velocity(7.0, x, y)
    dx, dy = x - 1.0, y - 2.0
    assert np.allclose(u, 0.1 + 0.01 * dx + 0.02 * dy, rtol=0, atol=1e-15)
    assert np.allclose(v, -0.05 - 0.03 * dx + 0.04 * dy, rtol=0, atol=1e-15)
    assert (u[0], v[0]) == (0.1, -0.05)  # at the origin: the value


def test_the_fields_push_as_the_uniform_current_does_rotated_into_each_body_frame():
    states = np.array([[1.0, 2.0, 0.0, 0, 0, 0], [1.0, 2.0, 0.7, 0, 0, 0], [1.0, 2.0, -2.5, 0, 0, 0]])
    uniform = built('kind = "current"\nvalue = [0.1, -0.05]\n')
    assert np.allclose(built(SHEAR).force(0.0, states), uniform.force(0.0, states), rtol=0, atol=1e-15)


# -- vortex ----------------------------------------------------------------------------------------
def vortex(circulation: float = 2.0, drift: str = "[0.0, 0.0]"):
    return built(f'kind = "vortex_current"\ncentre = [1.0, -1.0]\ncirculation = {circulation}\ncore = 0.5\n'
                 f'drift = {drift}\n')


def test_a_lamb_oseen_vortex_turns_at_the_formulas_speed_and_is_still_at_its_centre():
    r = np.array([0.01, 0.2, 0.5, 0.5604532, 1.0, 3.0, 50.0])
    angle = np.linspace(0.3, 5.0, len(r))
    x, y = 1.0 + r * np.cos(angle), -1.0 + r * np.sin(angle)
    u, v = vortex().velocity(0.0, x, y)
    tangential = -u * np.sin(angle) + v * np.cos(angle)  # counter-clockwise positive
    radial = u * np.cos(angle) + v * np.sin(angle)
    assert np.allclose(tangential, 2.0 / (2 * math.pi * r) * (1 - np.exp(-r ** 2 / 0.25)), rtol=1e-12, atol=0)
    assert np.allclose(radial, 0.0, rtol=0, atol=1e-15)
    assert tangential[3] == pytest.approx(0.6381726863 * 2.0 / (2 * math.pi * 0.5), rel=1e-9)  # its peak, at 1.12 r_c
    u, v = vortex().velocity(0.0, np.array([1.0]), np.array([-1.0]))  # the limit at r = 0
    assert (u[0], v[0]) == (0.0, 0.0)


def test_the_vortexs_sign_is_its_direction_and_its_drift_moves_it():
    east = (np.array([2.0]), np.array([-1.0]))  # 1 m east of the centre
    assert vortex(2.0).velocity(0.0, *east)[1][0] > 0 and vortex(-2.0).velocity(0.0, *east)[1][0] < 0  # north, south
    drifting = vortex(drift="[0.1, 0.2]")
    moved = drifting.velocity(10.0, np.array([2.0, 3.0]), np.array([1.0, 0.5]))  # the centre at [2, 1]
    assert moved[0][0] == 0.0 and moved[1][0] == 0.0
    assert np.allclose(moved, vortex().velocity(0.0, np.array([1.0, 2.0]), np.array([-1.0, -1.5])), rtol=0, atol=1e-15)


@pytest.mark.parametrize("table, message", [
    ('kind = "vortex_current"\ncentre = [0.0, 0.0]\ncirculation = 1.0\ncore = 0.0',
     "disturbance 'vortex_current': disturbance[0].core: Input should be greater than 0"),
    ('kind = "vortex_current"\ncentre = [0.0, 0.0]\ncirculation = 1000.0\ncore = 1.0',
     "disturbance 'vortex_current': disturbance[0].circulation: its peak speed 0.638 |Γ|/(2π core) is 102 m/s, "
     "more than 20 m/s"),
    ('kind = "shear_current"\nvalue = [0.1, 0.0]\ngradient = [[0.0, 0.0], [0.0, 50.0]]',
     "disturbance 'shear_current': disturbance[0].gradient.1.1: Input should be less than or equal to 10"),
    ('kind = "shear_current"\nvalue = [30.0, 0.0]\ngradient = [[0.0, 0.0], [0.0, 0.0]]',
     "disturbance 'shear_current': disturbance[0].value.0: Input should be less than or equal to 20"),
    ('kind = "gridded_current"\npath = "f.nc"\nscale = "2"', "disturbance 'gridded_current': disturbance[0].scale: "),
])
def test_nonsense_parameters_are_one_line_naming_the_field(table, message):
    with pytest.raises(DisturbanceError) as err:
        built(table + "\n")
    assert str(err.value).startswith(message) and "\n" not in str(err.value), str(err.value)


# -- gridded ---------------------------------------------------------------------------------------
@pytest.mark.parametrize("times", [(0.0, 100.0), np.array(["2024-03-01T12:00:00", "2024-03-01T12:01:40"],
                                                          dtype="datetime64[ns]")], ids=["seconds", "dates"])
def test_a_gridded_current_is_bilinear_in_space_and_linear_in_time(tmp_path, times):
    write_field(tmp_path / "field.nc", times)
    grid = built('kind = "gridded_current"\npath = "field.nc"\nscale = 2.0\n', tmp_path)
    x, y = np.array([2.0, -4.3, 0.37, 4.99, -5.0]), np.array([0.0, 5.5, -3.21, 6.0, 1.7])
    for t, extra in [(0.0, 0.0), (50.0, 0.05), (25.0, 0.025), (100.0, 0.1)]:
        u, v = grid.velocity(t, x, y)
        assert np.allclose(u, 2 * (A + extra + B * x), rtol=0, atol=1e-12), t
        assert np.allclose(v, 2 * (C + D * y), rtol=0, atol=1e-12), t
    u, v = grid.velocity(1e4, np.array([9.0]), np.array([-8.0]))  # beyond the grid and its time: its edge's value
    assert (u[0], v[0]) == pytest.approx((2 * (A + 0.1 + B * 5.0), 2 * (C + D * -4.0)), abs=1e-12)


def test_a_steady_gridded_current_may_have_no_time_a_depth_of_one_point_and_y_decreasing(tmp_path):
    x, y = np.array([0.0, 10.0]), np.array([20.0, 5.0, -5.0])  # north up, as rasters are
    X, Y = np.meshgrid(x, y)
    xr.Dataset({"u": (("depth", "y", "x"), (A + B * X)[None], {"standard_name": "eastward_sea_water_velocity"}),
                "v": (("depth", "y", "x"), (C + D * Y)[None], {"standard_name": "northward_sea_water_velocity"})},
               coords={"x": x, "y": y, "depth": [0.5]}).to_netcdf(tmp_path / "steady.nc")
    u, v = built(f'kind = "gridded_current"\npath = "{tmp_path / "steady.nc"}"\n').velocity(
        1e3, np.array([3.0]), np.array([12.5]))
    assert (u[0], v[0]) == pytest.approx((A + B * 3.0, C + D * 12.5), abs=1e-12)


def test_a_vessel_drifts_with_a_gridded_current_beside_its_scenario(tmp_path):
    folder = tmp_path / "scenario"
    folder.mkdir()
    write_field(folder / "field.nc")
    (folder / "sea.toml").write_text(HEAD + '[[disturbance]]\nkind = "gridded_current"\npath = "field.nc"\n')
    loaded = load(str(folder / "sea.toml"))  # as `fleet run` loads it: the path relative to the file's folder
    w = World(loaded.scenario, sea=loaded.sea)
    for _ in range(10):
        truth = w.step({"A": None}).truths["A"]
    x, y, _ = w.vessels["A"].state[:3]
    p, (xa, ya, psi) = loaded.scenario.model.params(), truth.state[:3]
    u, v = A + 0.1 * truth.t / 100 + B * xa, C + D * ya  # the current where A was, when
    assert truth.tau_d == pytest.approx([p.Xu * (math.cos(psi) * u + math.sin(psi) * v),
                                         p.Yv * (math.cos(psi) * v - math.sin(psi) * u), 0.0], rel=1e-12)
    assert x - 2.0 > 0.05 and y < -0.01  # east and south with the water (u ≈ 0.12, v ≈ −0.05 m/s)


@pytest.mark.parametrize("kind, table", [
    ("shear", 'kind = "shear_current"\nvalue = [0.0, 0.0]\ngradient = [[0.0, 0.0], [0.05, 0.0]]\n'),
    ("vortex", 'kind = "vortex_current"\ncentre = [0.0, 0.0]\ncirculation = 1.0\ncore = 1.0\n'),
])
def test_a_vessel_drifts_north_with_a_shear_or_a_vortex_turning_it_north(kind, table):
    w = World(parse_scenario(HEAD + "[[disturbance]]\n" + table))  # both: northward at A's start, [2, 0]
    for _ in range(10):
        w.step({"A": None})
    x, y = w.vessels["A"].state[:2]
    assert y > 0.02 and abs(x - 2.0) < 0.1 * y


def bad_field(tmp_path, case: str) -> str:
    """The ``path`` of a field that is wrong in the way ``case`` says."""
    if case == "missing":
        return "absent.nc"
    if case == "text":
        (tmp_path / "field.nc").write_text("not NetCDF\n")
    elif case == "unnamed":
        write_field(tmp_path / "field.nc", names=("", "northward_sea_water_velocity"))
    elif case == "small":
        write_field(tmp_path / "field.nc", x=np.linspace(3.0, 5.0, 3))
    elif case == "short":
        write_field(tmp_path / "field.nc", times=(0.0, 1.0))
    return "field.nc"


@pytest.mark.parametrize("case, message", [
    ("missing", "path: no such file {tmp}/absent.nc"),
    ("text", "path: {tmp}/field.nc is not a readable NetCDF file: "),
    ("unnamed", "path: {tmp}/field.nc has no variable of standard_name eastward_sea_water_velocity"),
    ("small", "path: its grid (x 3..5 m, y -4..6 m) does not cover vessel A's start [2, 0]"),
    ("short", "path: its time (0..1 s) does not cover the run's 0..2 s (sim.t_max)"),
])
def test_a_bad_gridded_current_is_one_line_exit_2_before_anything_starts(_fleet, tmp_path, case, message):
    path = bad_field(tmp_path, case)
    (tmp_path / "sea.toml").write_text(HEAD + f'[[disturbance]]\nkind = "gridded_current"\npath = "{path}"\n')
    proc = _fleet("run", "sea.toml", "--runs", "runs", cwd=tmp_path)
    expected = "error: disturbance 'gridded_current': " + message.format(tmp=tmp_path)
    assert proc.returncode == 2 and proc.stderr.startswith(expected) and proc.stderr.count("\n") == 1, proc.stderr
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


def test_a_grid_need_cover_only_the_vessels_its_table_names(tmp_path):
    write_field(tmp_path / "field.nc", x=np.linspace(3.0, 5.0, 3))
    two = HEAD.replace("[task]", '[[vessel]]\nid = "B"\npose = [4.0, 0.0, 0.0]\n[task]')
    table = 'kind = "gridded_current"\npath = "field.nc"\n'
    assert built(table + 'vessels = ["B"]\n', tmp_path, two) is not None
    with pytest.raises(DisturbanceError, match="does not cover vessel A's start"):
        built(table, tmp_path, two)


def test_without_the_netcdf_extra_a_gridded_current_says_how_to_install_it(_fleet, tmp_path, monkeypatch):
    write_field(tmp_path / "field.nc")
    (tmp_path / "sea.toml").write_text(HEAD + '[[disturbance]]\nkind = "gridded_current"\npath = "field.nc"\n')
    monkeypatch.setitem(sys.modules, "xarray", None)  # as if not installed
    proc = _fleet("run", "sea.toml", "--runs", "runs", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr == ("error: disturbance 'gridded_current': gridded_current needs the "
                                                    "netcdf extra: pip install 'usv-fleet[netcdf]'\n"), proc.stderr

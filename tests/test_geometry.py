"""Unit tests of the contract's geometry (fleet.geometry): the docking port and line of a fixed dock
and of a host ahead or behind, and the tracking error, against numbers worked by hand."""

from __future__ import annotations

import math

import pytest

from fleet.geometry import Pose, docking_geometry, tracking_error
from fleet.scenario import parse_scenario

TWO = '[[vessel]]\nid = "A"\npose = [0.0, 0.0, 0.0]\n[[vessel]]\nid = "B"\npose = [3.0, 0.0, 0.0]\n'


def scenario(docking: str, vessels: str = TWO):
    return parse_scenario(f'name = "g"\n[docking]\n{docking}\n{vessels}')


def test_a_fixed_dock_is_where_the_scenario_puts_it_whatever_the_vessel_or_host():
    sc = scenario("port = [2.0, -1.0, 1.5707963267948966]\napproach = [-2.0, 1.0]",
                  '[[vessel]]\nid = "A"\npose = [0.0, 0.0, 0.0]\n')
    line = docking_geometry(sc)
    assert line.port_W == (2.0, -1.0, math.pi / 2)  # as written: the world moors the vessel there
    assert line.origin_W == pytest.approx((2.0 - 1.0, -1.0 - 2.0, math.pi / 2))  # (-2, 1) turned by 90°
    assert docking_geometry(sc, "A", Pose(9.0, 9.0, 0.0)) == line


@pytest.mark.parametrize("order, vessel, port, origin", [
    # A docks onto B, which lies ahead along the line: the port on B's stern, the line's origin
    # behind and to B's left; B at (1, 2) heading north
    ('["A"]', "A", (1.0, 2.0 - 0.9), (1.0 - 1.0, 2.0 - 0.9 - 2.0)),
    # B docks onto A, which lies behind: x mirrored, the port on A's bow
    ('["B"]', "B", (1.0, 2.0 + 0.9), (1.0 - 1.0, 2.0 + 0.9 + 2.0)),
])
def test_the_port_and_line_on_a_host_ahead_or_behind(order, vessel, port, origin):
    sc = scenario(f"order = {order}\nhost_port = [-0.9, 0.0, 0.0]\napproach = [-2.0, 1.0]")
    line = docking_geometry(sc, vessel, Pose(1.0, 2.0, math.pi / 2))
    assert line.port_W == pytest.approx((*port, math.pi / 2))
    assert line.origin_W == pytest.approx((*origin, math.pi / 2))


def test_no_docking_line_without_docking_or_without_the_host_pose():
    assert docking_geometry(parse_scenario(f'name = "g"\n{TWO}'), "A", Pose(1.0, 2.0, 0.0)) is None
    sc = scenario('order = ["A"]')
    assert docking_geometry(sc, "A", None) is None  # it does not sense its host
    assert docking_geometry(sc, "B", Pose(1.0, 2.0, 0.0)) is None  # B does not dock
    assert docking_geometry(sc) is None  # no fixed dock


@pytest.mark.parametrize("true_W, ref_W, error", [
    ((1.0, 2.0, 0.5), (0.75, 2.5, 0.25), (0.25, -0.5, 0.25)),
    ((0.0, 0.0, 3.1), (0.0, 0.0, -3.1), (0.0, 0.0, 6.2 - 2 * math.pi)),  # ψ wrapped across ±π
    ((0.0, 0.0, 0.0, 9.0, 9.0, 9.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),  # a whole state: its pose only
])
def test_the_tracking_error_is_the_true_pose_minus_the_reference_heading_wrapped(true_W, ref_W, error):
    assert tracking_error(true_W, ref_W) == pytest.approx(error)

"""Obstacles on the water (fleet/obstacles.py, the scenario's [[obstacle]] tables, the world's contact):
the geometry against hand-computed cases, each bad table's one line through `fleet run`, the world's
events, and a real `fleet run` of a vessel sailing into a buoy."""

from __future__ import annotations

import json
import math
import re
import subprocess
import textwrap
from pathlib import Path

import numpy as np
import pytest

from fleet.envs.rewards import collisions_of
from fleet.geometry import contact_hull
from fleet.logs.outcome import summarise
from fleet.net.transport import free_port
from fleet.obstacles import Circle, Obstacle, Path as ObstaclePath, Polygon, Polyline, crossing_edges, within_reach
from fleet.protocol import Event, decode
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import parse_scenario
from tests.logs import log_messages
from tests.wire import FLEET
from world.core import World

SQUARE = [[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]]  # counter-clockwise
L_SHAPE = [[0.0, 0.0], [4.0, 0.0], [4.0, 1.0], [1.0, 1.0], [1.0, 4.0], [0.0, 4.0]]  # a reflex vertex at (1, 1)
LENGTH, WIDTH = 1.0, 0.5  # m, the hull of the geometry's cases
R2 = math.sqrt(2.0)


def check(shape, cases) -> None:
    """cases: (point, nearest point of the boundary, signed distance)."""
    points = [p for p, _, _ in cases]
    np.testing.assert_allclose(shape.nearest(points), [q for _, q, _ in cases], atol=1e-12)
    np.testing.assert_allclose(shape.signed_distance(points), [d for _, _, d in cases], atol=1e-12)


# --- nearest points and signed distances ------------------------------------------------------------

def test_a_circle():
    check(Circle((5.0, 0.0), 1.0), [
        ((8.0, 0.0), (6.0, 0.0), 2.0),
        ((5.0, 0.5), (5.0, 1.0), -0.5),
        ((2.0, 4.0), (4.4, 0.8), 4.0),  # 5 m from the centre, along (−3, 4)/5
        ((5.0, 0.0), (6.0, 0.0), -1.0),  # the centre: every point is nearest; +x is taken
    ])


@pytest.mark.parametrize("points", [SQUARE, SQUARE[::-1]], ids=["counter-clockwise", "clockwise"])
def test_a_polygon_in_either_orientation(points):
    check(Polygon(points), [
        ((1.0, 0.5), (1.0, 0.0), -0.5),
        ((3.0, 1.0), (2.0, 1.0), 1.0),
        ((3.0, 3.0), (2.0, 2.0), R2),
        ((-1.0, -2.0), (0.0, 0.0), math.sqrt(5.0)),
        ((2.0, 1.0), (2.0, 1.0), 0.0),  # on the boundary
    ])


def test_a_polygon_with_a_reflex_vertex():
    check(Polygon(L_SHAPE), [
        ((3.0, 2.0), (3.0, 1.0), 1.0),
        ((2.0, 3.0), (1.0, 3.0), 1.0),
        ((0.9, 0.9), (1.0, 1.0), -math.sqrt(0.02)),  # inside, nearest the reflex vertex
        ((1.5, 1.2), (1.5, 1.0), 0.2),
        ((0.3, 2.0), (0.0, 2.0), -0.3),
    ])
    assert Polygon(L_SHAPE).contains([[0.5, 3.0], [2.0, 2.0], [4.0, 0.5]]).tolist() == [True, False, True]


@pytest.mark.parametrize("side, sign", [("left", 1.0), ("right", -1.0)])
def test_a_straight_shoreline_and_its_sides(side, sign):
    # walking east: the land on the left is the north; beyond the ends the line goes on
    check(Polyline([[0.0, 0.0], [10.0, 0.0]], side), [
        ((5.0, 2.0), (5.0, 0.0), -2.0 * sign),
        ((5.0, -2.0), (5.0, 0.0), 2.0 * sign),
        ((-5.0, 1.0), (-5.0, 0.0), -1.0 * sign),
        ((15.0, -3.0), (15.0, 0.0), 3.0 * sign),
    ])


@pytest.mark.parametrize("side, sign", [("left", 1.0), ("right", -1.0)])
def test_a_shoreline_with_a_corner(side, sign):
    # east, then north: the land on the left is the quadrant x < 5, y > 0
    check(Polyline([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0]], side), [
        ((6.0, -1.0), (5.0, 0.0), R2 * sign),  # off the convex corner
        ((4.0, 0.5), (4.0, 0.0), -0.5 * sign),
        ((6.0, 6.0), (5.0, 6.0), 1.0 * sign),
        ((-3.0, -2.0), (-3.0, 0.0), 2.0 * sign),  # beyond the first point, on the extended edge
        ((3.0, 10.0), (5.0, 10.0), -2.0 * sign),  # beyond the last point
    ])


# --- hulls ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("shape, pose, clearance", [
    (Circle((5.0, 0.0), 1.0), (3.0, 0.0, 0.0), 0.5),  # bow 0.5 m short
    (Circle((5.0, 0.0), 1.0), (3.6, 0.0, 0.0), 0.0),  # bow 0.1 m in
    (Circle((5.0, 0.0), 1.0), (5.0, 1.6, 0.0), 0.35),  # beam on
    (Circle((5.0, 0.0), 1.0), (5.0, 1.6, math.pi / 2), 0.1),  # stern on
    (Circle((5.0, 0.0), 1.0), (6.0, 1.5, 0.0), math.hypot(0.5, 1.25) - 1.0),  # a corner nearest
    (Polygon(SQUARE), (3.0, 1.0, 0.0), 0.5),
    (Polygon(SQUARE), (2.4, 1.0, 0.0), 0.0),
    (Polygon(SQUARE), (1.0, 1.0, 0.3), 0.0),  # inside
    (Polygon(SQUARE[::-1]), (3.0, 3.0, math.pi / 4), R2 - 0.5),  # stern to the corner (2, 2): a vertex nearest
    (Polygon([[-0.05, -5.0], [0.05, -5.0], [0.05, 5.0], [-0.05, 5.0]]), (0.0, 0.0, 0.0), 0.0),  # a bar across,
    # neither a corner in it nor a vertex in the hull
    (Polyline([[0.0, 0.0], [10.0, 0.0]], "left"), (5.0, 1.0, 0.0), 0.0),  # on the land
    (Polyline([[0.0, 0.0], [10.0, 0.0]], "left"), (5.0, -1.0, 0.0), 0.75),
    (Polyline([[0.0, 0.0], [10.0, 0.0]], "left"), (5.0, -0.6, math.pi / 2), 0.1),
    (Polyline([[0.0, 0.0], [10.0, 0.0]], "left"), (-100.0, -0.5, 0.0), 0.25),  # off the extended first edge
    (Polyline([[0.0, 0.0], [10.0, 0.0]], "left"), (-100.0, -0.2, 0.0), 0.0),
    (Polyline([[-5.0, -5.0], [0.0, 0.1], [5.0, -5.0]], "right"), (0.0, 0.0, 0.0), 0.0),  # a headland's tip in
    # the hull, no corner on the land
    (Polyline([[-5.0, -5.0], [0.0, 0.1], [5.0, -5.0]], "right"), (0.0, 0.4, 0.0), 0.05),
])
def test_a_hull_touches_or_clears_each_kind(shape, pose, clearance):
    got = shape.clearance([pose], LENGTH, WIDTH)
    np.testing.assert_allclose(got, [clearance], atol=1e-12)
    assert shape.touches([pose], LENGTH, WIDTH).tolist() == [clearance == 0.0]


def test_hulls_are_taken_all_at_once():
    poses = [(3.0, 0.0, 0.0), (3.6, 0.0, 0.0), (5.0, 1.6, 0.0)]
    np.testing.assert_allclose(Circle((5.0, 0.0), 1.0).clearance(poses, LENGTH, WIDTH), [0.5, 0.0, 0.35])


# --- simplicity ------------------------------------------------------------------------------------

@pytest.mark.parametrize("points, closed, edges", [
    ([[0, 0], [2, 2], [2, 0], [0, 2]], True, (0, 2)),  # a bow tie
    ([[0, 2], [2, 0], [2, 2], [0, 0]], True, (0, 2)),  # the other way round
    ([[0, 0], [2, 0], [1, 0], [1, 1]], True, (0, 1)),  # neighbours folding back over each other
    ([[0, 0], [1, 0], [2, 0]], True, (0, 2)),  # all on one line
    (SQUARE, True, None),
    (SQUARE[::-1], True, None),
    (L_SHAPE, True, None),
    ([[0, 0], [5, 0], [5, 5], [3, -3]], False, (0, 2)),
    ([[0, 0], [5, 0], [5, 5], [4, 1]], False, (0, 2)),  # only its last edge, extended, crosses the first
    ([[0, 0], [5, 0], [5, 5]], False, None),
])
def test_self_intersection_names_the_two_edges(points, closed, edges):
    assert crossing_edges(points, closed) == edges


def test_a_self_intersecting_shape_is_refused_naming_its_edges():
    with pytest.raises(ValueError, match=r"^the polygon intersects itself \(edges 0 and 2\)$"):
        Polygon([[0, 0], [2, 2], [2, 0], [0, 2]])
    with pytest.raises(ValueError, match=r"^the polyline crosses itself \(edges 0 and 2, its end edges extended\)$"):
        Polyline([[0, 0], [5, 0], [5, 5], [4, 1]], "left")


# --- moving obstacles -----------------------------------------------------------------------------

@pytest.mark.parametrize("t, centre", [
    (0.0, (0.0, 0.0)),  # before the path's first time: held
    (10.0, (0.0, 0.0)),
    (15.0, (5.0, 0.0)),  # halfway along the first leg
    (25.0, (10.0, 5.0)),
    (30.0, (10.0, 10.0)),
    (40.0, (10.0, 10.0)),  # beyond the last: held
])
def test_a_moving_circle_between_and_beyond_its_path_points(t, centre):
    # the path's points are where it is, so the shape moves by each minus the first
    buoy = Obstacle("b", Circle((0.0, 0.0), 1.0), path=ObstaclePath([[10, 20, 30], [20, 30, 30], [30, 30, 40]]))
    np.testing.assert_allclose(buoy.at(t).bound()[0], centre, atol=1e-12)
    np.testing.assert_allclose(buoy.at(t).signed_distance([[centre[0], centre[1] + 3.0]]), [2.0])


def test_a_moving_polygon_is_moved_whole():
    pier = Obstacle("pier", Polygon(SQUARE), path=ObstaclePath([[0, 0, 0], [10, 10, 0]]))
    moved = pier.at(5.0)
    check(moved, [((8.0, 1.0), (7.0, 1.0), 1.0), ((6.0, 0.5), (6.0, 0.0), -0.5)])
    check(pier.at(0.0), [((3.0, 1.0), (2.0, 1.0), 1.0)])  # the shape at rest is unchanged


def test_path_times_must_increase():
    with pytest.raises(ValueError, match=r"^times must increase: point 2 at 3 s is not after 5 s$"):
        ObstaclePath([[0, 0, 0], [5, 1, 0], [3, 2, 0]])


def test_bounding_circles_prune_only_what_is_out_of_reach():
    shapes = [Circle((10.0, 0.0), 1.0), Polygon(SQUARE), Polyline([[0, 50], [1, 50]], "left")]
    centres = [[0.0, 0.0], [8.0, 0.0], [8.1, 0.0], [1.0, 49.5]]
    # the circle is 9, 1 (not within 1) and 0.9 m away; the square's circle holds the first; the
    # shoreline (land beyond y = 50, its circle the plane) is 50 m from all but the last
    assert within_reach(centres, [1.0, 1.0, 1.0], shapes).tolist() == [
        [False, True, False], [False, False, False], [True, False, False], [False, False, True]]


# --- the scenario: one line, exit 2, nothing launched --------------------------------------------------

VESSEL = '[[vessel]]\nid = "A"\npose = [0.0, 1.0, 0.0]\n'
TASK = '[task]\nkind = "station_keeping"\npose = [0.0, 1.0, 0.0]\n'
BUOY = '[[obstacle]]\nid = "b"\nkind = "circle"\ncentre = [5.0, 1.0]\nradius = 0.5\n'


@pytest.mark.parametrize("tables, line", [
    ('[[obstacle]]\nid = "b"\nkind = "circle"\ncentre = [5.0, 1.0]\n',
     "obstacle.0.radius: missing: a circle has centre and radius"),
    (BUOY + "points = [[0, 0], [1, 1]]\n", "obstacle.0.points: a circle has no points, only centre and radius"),
    ('[[obstacle]]\nid = "p"\nkind = "polygon"\npoints = [[3, 3], [5, 5]]\n',
     "obstacle.0.points: a polygon needs at least 3 points, not 2"),
    ('[[obstacle]]\nid = "p"\nkind = "polygon"\npoints = [[3, 3], [5, 3], [5, 5]]\nside = "left"\n',
     "obstacle.0.side: a polygon has no side, only points"),
    ('[[obstacle]]\nid = "s"\nkind = "polyline"\npoints = [[-5, -1], [5, -1]]\n',
     "obstacle.0.side: missing: a polyline has points and side"),
    ('[[obstacle]]\nid = "s"\nkind = "polyline"\npoints = [[-5, -1]]\nside = "left"\n',
     "obstacle.0.points: a polyline needs at least 2 points, not 1"),
    ('[[obstacle]]\nid = "s"\nkind = "square"\n',
     "obstacle.0.kind: Input should be 'circle', 'polygon' or 'polyline'"),
    (BUOY + '[[obstacle]]\nid = "p"\nkind = "polygon"\npoints = [[3, 3], [5, 5], [5, 3], [3, 5]]\n',
     "obstacle.1.points: the polygon intersects itself (edges 0 and 2)"),
    ('[[obstacle]]\nid = "p"\nkind = "polygon"\npoints = [[3, 3], [5, 3], [5, 5], [3, 3]]\n',
     "obstacle.0.points: edge 3 has no length (points 3 and 0 are the same)"),
    ('[[obstacle]]\nid = "s"\nkind = "polyline"\npoints = [[0, 0], [5, 0], [5, 5], [4, 1]]\nside = "left"\n',
     "obstacle.0.points: the polyline crosses itself (edges 0 and 2, its end edges extended)"),
    (BUOY + "path = [[0, 5, 1], [0, 6, 1]]\n", "obstacle.0.path: times must increase: point 1 at 0 s is not after 0 s"),
    (BUOY + "safe_distance = -1.0\n", "obstacle.0.safe_distance: Input should be greater than or equal to 0"),
    (BUOY + BUOY.replace("5.0, 1.0", "9.0, 1.0"), "obstacle.1.id 'b' is another obstacle's id"),
    (BUOY.replace('"b"', '"A"'), "obstacle.0.id 'A' is a vessel's id"),
    (BUOY.replace("5.0, 1.0", "0.5, 1.3"), "obstacle.0: vessel 'A' starts inside or touching 'b'"),
    (BUOY.replace("5.0, 1.0", "0.6, 1.5"), "obstacle.0: vessel 'A' starts inside or touching 'b'"),  # its corner
    # a moving one, where it is at t = 0: its place as written, wherever its path later takes it
    (BUOY.replace("5.0, 1.0", "0.0, 1.0") + "path = [[10, 20, 20], [20, 30, 20]]\n",
     "obstacle.0: vessel 'A' starts inside or touching 'b'"),
    ('[[obstacle]]\nid = "s"\nkind = "polyline"\npoints = [[-5, 1.1], [5, 1.1]]\nside = "right"\n',
     "obstacle.0: vessel 'A' starts inside or touching 's'"),
    ('[[obstacle]]\nid = "pier"\nkind = "polygon"\npoints = [[2.3, -1], [3, -1], [3, 1], [2.3, 1]]\n'
     '[docking]\nport = [2.0, 0.0, 0.0]\n', "obstacle.0: a vessel moored at docking.port would touch 'pier'"),
])
def test_a_bad_obstacle_is_one_line_exit_2_and_launches_nothing(_fleet, tmp_path, tables, line):
    path = tmp_path / "bad.toml"
    task = "" if "[docking]" in tables else TASK
    path.write_text(f'name = "x"\n{VESSEL}{task}{tables}')
    proc = _fleet("run", str(path), "--runs", str(tmp_path / "runs"), cwd=tmp_path)
    assert (proc.returncode, proc.stderr) == (2, f"error: {path}: {line}\n")
    assert not (tmp_path / "runs").exists()


def test_the_sensor_tutorials_buoy_field_is_a_valid_scenario_as_written():
    page = (Path(__file__).resolve().parents[1] / "docs" / "tutorials" / "sensor.md").read_text()
    (block,) = [b for b in re.findall(r"```toml\n(.*?)```", page, re.S) if b.startswith("[[obstacle]]")]
    sc = parse_scenario(f'name = "x"\n{VESSEL}{TASK}{block}')
    assert [(o.id, o.kind) for o in sc.obstacle] == [("buoy-1", "circle"), ("buoy-2", "circle"), ("pier", "polygon"),
                                                     ("shore", "polyline")]
    shore = sc.obstacle[3].obstacle().at(0.0)
    assert shore.signed_distance([[0.0, 10.0], [0.0, 0.0]]).tolist() == [-1.0, 9.0]  # the land is north


def test_obstacles_that_clear_the_start_and_the_dock_are_accepted():
    sc = parse_scenario(f'name = "x"\n{VESSEL}{TASK}' + BUOY.replace("5.0, 1.0", "0.0, 3.0")  # 1.6 m of water
                        + BUOY.replace('"b"', '"moving"').replace("5.0, 1.0", "9.0, 9.0")
                        + "path = [[0, 9, 9], [10, 0, 1]]\n"  # it will cross the start, later
                        + '[[obstacle]]\nid = "shore"\nkind = "polyline"\npoints = [[-5, 1.3], [5, 1.3]]\n'
                          'side = "left"\nsafe_distance = 0.0\n')
    assert [o.id for o in sc.obstacle] == ["b", "moving", "shore"]
    assert sc.obstacle[1].obstacle().path is not None and sc.obstacle[2].safe_distance == 0.0


# --- the world -------------------------------------------------------------------------------------

def world_of(tables: str, pose=(0.0, 0.0, 0.0)) -> World:
    return World(parse_scenario(f'name = "t"\n[[vessel]]\nid = "A"\npose = [{pose[0]}, {pose[1]}, {pose[2]}]\n'
                                f'[task]\nkind = "station_keeping"\npose = [0.0, 0.0, 0.0]\n{tables}'))


def test_a_buoy_crossing_a_vessel_twice_is_a_near_miss_and_a_collision_each_time():
    # r = 0.2, 2.5 m/s, down through the still hull at t = 2 s and 6 s (its top 0.195 m above the centre)
    w = world_of('[[obstacle]]\nid = "buoy"\nkind = "circle"\ncentre = [0.0, 5.0]\nradius = 0.2\n'
                 "path = [[0, 0, 5], [2, 0, 0], [4, 0, 5], [6, 0, 0], [8, 0, 5]]\n")
    events = [e for _ in range(45) for e in w.step({}).events]
    contact = [(e.kind, round(e.t, 6), e.vessel, e.detail) for e in events if e.kind in ("collision", "near_miss")]
    top = contact_hull(w.p)[1] / 2
    assert contact == [
        ("near_miss", 1.8, "A", {"obstacle": "buoy", "distance": pytest.approx(0.5 - 0.2 - top)}),
        ("collision", 2.0, "A", {"obstacle": "buoy", "distance": 0.0}),  # no ``other``: not a vessel
        ("near_miss", 5.8, "A", {"obstacle": "buoy", "distance": pytest.approx(0.5 - 0.2 - top)}),
        ("collision", 6.0, "A", {"obstacle": "buoy", "distance": 0.0}),
    ]
    # the first contact ended the run, not met: the world has no contact forces to go on with
    assert w.obstacle_hit == ("A", "buoy") and w.finished() == (True, False)
    assert collisions_of("A", events) == 2


def test_obstacles_out_of_reach_say_nothing_and_change_no_verdict():
    w = world_of('[[obstacle]]\nid = "b"\nkind = "circle"\ncentre = [50.0, 0.0]\nradius = 1.0\n'
                 '[[obstacle]]\nid = "shore"\nkind = "polyline"\npoints = [[-5, -3], [5, -3]]\nside = "right"\n'
                 '[[obstacle]]\nid = "pier"\nkind = "polygon"\npoints = [[3, -1], [4, -1], [4, 1], [3, 1]]\n')
    events = [e for _ in range(10) for e in w.step({}).events]
    assert [e.kind for e in events] == ["goal_reached"] and w.obstacle_hit is None
    assert w.touching_obstacles == w.close_obstacles == set()


BUOY_ON_THE_LEG = textwrap.dedent("""\
    name = "buoy-on-the-leg"
    description = "One vessel sails for a waypoint 10 m east; a buoy sits on the leg."
    brain = "pid"
    [sim]
    t_max = 60.0
    [task]
    kind = "waypoints"
    points = [[10.0, 0.0]]
    [[vessel]]
    id = "A"
    pose = [0.0, 0.0, 0.0]
    [[obstacle]]
    id = "buoy-1"
    kind = "circle"
    centre = [5.0, 0.0]
    radius = 0.3
    """)


def test_every_reader_counts_a_collision_with_an_obstacle_for_its_vessel():
    sc = parse_scenario(BUOY_ON_THE_LEG)
    sink = MemorySink()
    result = run_inprocess(sc, sink=sink)
    summary = summarise(sc, ((k, p) for k, p, _ in sink.messages))
    assert (result.reason, summary.ok, summary.collisions, summary.near_misses) == ("goal not met", False, 1, 1)
    (a,) = summary.vessels
    assert (a.collisions, a.near_misses, a.obstacle_collisions) == (1, 1, {"buoy-1": 1})
    assert summary.figures["passed"] == 0


# --- where a user meets it ---------------------------------------------------------------------------

def fleet(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run([*FLEET, *args], cwd=cwd, capture_output=True, text=True, timeout=300)


@pytest.mark.slow  # real fleets of processes
def test_fleet_run_of_a_vessel_sailing_into_a_buoy_fails_and_says_which(tmp_path):
    (tmp_path / "buoy.toml").write_text(BUOY_ON_THE_LEG)
    text = fleet("run", "buoy.toml", "--port", str(free_port()), "--runs", "runs", "--no-progress", cwd=tmp_path)
    assert text.returncode == 1, text.stderr
    assert re.search(r"buoy-on-the-leg \(waypoints\), [0-9.]+ s simulated — goal not met", text.stdout)
    js = fleet("run", "buoy.toml", "--json", "--port", str(free_port()), "--runs", "runs", cwd=tmp_path)
    assert js.returncode == 1, js.stderr
    summary = json.loads(js.stdout)
    assert (summary["ok"], summary["collisions"], summary["events"]["collision"]) == (False, 1, 1)
    assert summary["vessels"][0]["obstacle_collisions"] == {"buoy-1": 1}
    events = [decode(p, Event) for k, p in log_messages(tmp_path / summary["log"])
              if k.startswith("fleet/") and k.endswith("/events")]  # the wire's, not /viz/events
    (hit,) = [e for e in events if e.kind == "collision"]
    assert (hit.vessel, hit.detail) == ("A", {"obstacle": "buoy-1", "distance": 0.0})
    assert events[-1].kind == "run_finished" and events[-1].detail["ok"] is False

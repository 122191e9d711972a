"""ROS 2 bag export (``fleet bag export --format rosbag2``): the bag read back against the log.

Logs of real in-process runs, written by the world's recorder; the bag is read back with rosbags'
own reader and deserialiser. Run with ``-s`` to see the measured pose and stamp differences.
"""

from __future__ import annotations

import math
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from typer.testing import CliRunner

from fleet.cli.bag import bag_app
from fleet.logs import LogError, read_log, rosbag
from fleet.logs.rosbag import export_rosbag2
from fleet.model import body_force, wrap_angle
from fleet.protocol import Keys, Obs, Status, Truth, encode
from fleet.run.inprocess import run_inprocess
from fleet.scenario import builtin_text, parse_scenario
from tests.conftest import short_scenario
from tests.logs import OBSTACLES_TOML
from world.recorder import Recorder

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
NS_PER_S = 1_000_000_000
YAW_TOLERANCE_RAD = 1e-12  # sin/cos of ψ/2 and back
runner = CliRunner()


def _record(path: Path, toml: str, messages=None) -> Path:
    """Run ``toml`` in process with the world's recorder as the sink (or record given messages)."""
    sc = parse_scenario(toml, "test")
    with Recorder(path, "local", toml, sc.sim.dt_control) as recorder:
        if messages is None:
            run_inprocess(sc, "local", sink=recorder)
        else:
            for key, payload, t_ns in messages:
                recorder.record(key, payload, t_ns)
    return path


@pytest.fixture(scope="module")
def formation_log(tmp_path_factory) -> Path:
    """Four vessels forming the line for 3 s."""
    return _record(tmp_path_factory.mktemp("formation") / "formation.mcap", short_scenario("paper-formation", 3.0))


@pytest.fixture(scope="module")
def dock_log(tmp_path_factory) -> Path:
    """One vessel on its first attempt at the fixed dock, for 3 s."""
    return _record(tmp_path_factory.mktemp("dock") / "dock.mcap", short_scenario("paper-docking-current", 3.0))


@pytest.fixture(scope="module")
def buoy_log(tmp_path_factory) -> Path:
    """Four vessels scanning the buoys and the pier for 3 s."""
    return _record(tmp_path_factory.mktemp("buoys") / "buoys.mcap", short_scenario("buoy-transit", 3.0))


@pytest.fixture(scope="module")
def mission_log(tmp_path_factory, inprocess_run) -> Path:
    """The whole paper mission (the session's cached in-process run), as the world records it."""
    _, messages = inprocess_run("paper-mission")
    return _record(tmp_path_factory.mktemp("mission") / "mission.mcap", builtin_text("paper-mission"), messages)


def _read_bag(path: Path) -> dict[str, list[tuple[int, Any]]]:
    """topic → [(bag time ns, deserialised message)], in bag order."""
    topics: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    with Reader(path) as reader:
        for connection, t_ns, raw in reader.messages():
            topics[connection.topic].append((t_ns, TYPESTORE.deserialize_cdr(raw, connection.msgtype)))
    return dict(topics)


def _stamp_ns(header: Any) -> int:
    return header.stamp.sec * NS_PER_S + header.stamp.nanosec


def _yaw(q: Any) -> float:
    """Heading (rad) of a quaternion, by the usual ZYX formula."""
    return math.atan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z))


def _truths(log: Path) -> dict[str, list[tuple[int, Truth]]]:
    """vessel → [(log time ns, truth)] in log order."""
    out: dict[str, list[tuple[int, Truth]]] = defaultdict(list)
    for rec, info, msg in read_log(log).decoded(Truth):
        out[info.vessel].append((rec.log_time_ns, msg))
    return dict(out)


def _pose_differences(log: Path, bag: dict[str, list[tuple[int, Any]]]) -> dict[str, float]:
    """Largest |Δx|, |Δy| (m), |Δψ| (rad, wrapped) and |Δstamp| (ns) between each truth and its odometry."""
    worst = dict.fromkeys(("x", "y", "yaw", "stamp", "bag_time"), 0.0)
    for vessel, truths in _truths(log).items():
        odometry = bag[rosbag.odometry_topic(vessel)]
        assert len(odometry) == len(truths)
        for (t_ns, truth), (bag_t_ns, odom) in zip(truths, odometry, strict=True):
            x, y, psi = truth.state[:3]
            p = odom.pose.pose
            worst["x"] = max(worst["x"], abs(p.position.x - x))
            worst["y"] = max(worst["y"], abs(p.position.y - y))
            worst["yaw"] = max(worst["yaw"], abs(wrap_angle(_yaw(p.orientation) - psi)))
            worst["stamp"] = max(worst["stamp"], abs(_stamp_ns(odom.header) - t_ns))
            worst["bag_time"] = max(worst["bag_time"], abs(bag_t_ns - t_ns))
    return worst


def _assert_poses_equal_the_log(log: Path, bag_dir: Path, label: str) -> None:
    worst = _pose_differences(log, _read_bag(bag_dir))
    print(f"\n{label}: max |dx| = {worst['x']:.3g} m, |dy| = {worst['y']:.3g} m, |dyaw| = {worst['yaw']:.3g} rad, "
          f"|dstamp| = {worst['stamp']:.0f} ns, |dbag time| = {worst['bag_time']:.0f} ns")
    assert worst["x"] == 0.0 and worst["y"] == 0.0
    assert worst["stamp"] == 0 and worst["bag_time"] == 0
    assert worst["yaw"] <= YAW_TOLERANCE_RAD


# -- the bag against the log ---------------------------------------------------------------------


def test_odometry_is_every_truth_exactly(formation_log, tmp_path):
    _assert_poses_equal_the_log(formation_log, export_rosbag2(formation_log, tmp_path / "bag").path, "formation")


@pytest.mark.slow  # the paper's mission, about 450 simulated seconds in process
def test_the_paper_missions_odometry_is_every_truth_exactly(mission_log, tmp_path):
    bag = export_rosbag2(mission_log, tmp_path / "bag")
    assert bag.counts[rosbag.TF_TOPIC] == sum(len(t) for t in _truths(mission_log).values())
    _assert_poses_equal_the_log(mission_log, bag.path, "paper-mission")


def test_odometry_frames_and_body_velocities(formation_log, tmp_path):
    bag = _read_bag(export_rosbag2(formation_log, tmp_path / "bag").path)
    every = _truths(formation_log)
    assert sorted(every) == ["A", "B", "C", "D"] and all(len(t) == 15 for t in every.values())  # what is checked
    for vessel, truths in every.items():
        for (_, truth), (_, odom) in zip(truths, bag[rosbag.odometry_topic(vessel)], strict=True):
            assert (odom.header.frame_id, odom.child_frame_id) == ("world", f"usv_{vessel}")
            twist = odom.twist.twist
            assert (twist.linear.x, twist.linear.y, twist.angular.z) == tuple(truth.state[3:])
            assert (twist.linear.z, twist.angular.x, twist.angular.y, odom.pose.pose.position.z) == (0, 0, 0, 0)
            assert not odom.pose.covariance.any() and not odom.twist.covariance.any()


def test_counts_per_topic(formation_log, tmp_path):
    exported = export_rosbag2(formation_log, tmp_path / "bag")
    bag = _read_bag(exported.path)
    truths = _truths(formation_log)
    assert sorted(truths) == ["A", "B", "C", "D"]
    ticks = len(truths["A"])
    assert ticks == 15  # t = 0 … 2.8 s
    expected = {rosbag.TF_TOPIC: 4 * ticks, rosbag.MARKERS_TOPIC: ticks}
    for vessel in truths:
        for topic in (rosbag.odometry_topic(vessel), rosbag.thrust_topic(vessel), rosbag.disturbance_topic(vessel)):
            expected[topic] = ticks
    assert {topic: len(msgs) for topic, msgs in bag.items()} == expected == exported.counts
    assert exported.message_count == sum(expected.values())


def test_tf_is_world_to_each_body_frame_at_the_true_pose(formation_log, tmp_path):
    bag = _read_bag(export_rosbag2(formation_log, tmp_path / "bag").path)
    by_child: dict[str, list[tuple[int, Any]]] = defaultdict(list)
    for t_ns, tf in bag[rosbag.TF_TOPIC]:
        (transform,) = tf.transforms
        assert transform.header.frame_id == "world" and _stamp_ns(transform.header) == t_ns
        by_child[transform.child_frame_id].append((t_ns, transform.transform))
    truths = _truths(formation_log)
    assert sorted(by_child) == [f"usv_{v}" for v in "ABCD"] and all(len(t) == 15 for t in truths.values())
    for vessel, log in truths.items():
        for (t_ns, truth), (bag_t_ns, transform) in zip(log, by_child[f"usv_{vessel}"], strict=True):
            x, y, psi = truth.state[:3]
            assert bag_t_ns == t_ns
            assert (transform.translation.x, transform.translation.y, transform.translation.z) == (x, y, 0.0)
            assert abs(wrap_angle(_yaw(transform.rotation) - psi)) <= YAW_TOLERANCE_RAD


def test_wrenches_are_the_thrusters_resultant_and_the_disturbance(dock_log, tmp_path):
    bag = _read_bag(export_rosbag2(dock_log, tmp_path / "bag").path)
    params = read_log(dock_log).scenario().model.params()
    (truths,) = _truths(dock_log).values()
    thrust, disturbance = bag[rosbag.thrust_topic("A")], bag[rosbag.disturbance_topic("A")]
    assert len(thrust) == len(disturbance) == len(truths)
    assert any(any(t.tau_d) for _, t in truths)  # the scenario's current pushes
    for (t_ns, truth), (_, tau), (_, tau_d) in zip(truths, thrust, disturbance, strict=True):
        for wrench in (tau, tau_d):
            assert wrench.header.frame_id == "usv_A" and _stamp_ns(wrench.header) == t_ns
            assert (wrench.wrench.force.z, wrench.wrench.torque.x, wrench.wrench.torque.y) == (0, 0, 0)
        w = tau_d.wrench
        assert [w.force.x, w.force.y, w.torque.z] == list(truth.tau_d)
        w = tau.wrench
        assert [w.force.x, w.force.y, w.torque.z] == body_force(truth.thrust, params)


def _by_namespace(markers: list[Any]) -> dict[str, Any]:
    names = [m.ns for m in markers]
    assert len(names) == len(set(names)), names  # one marker per namespace and array
    return {m.ns: m for m in markers}


def test_each_marker_array_holds_one_hull_per_vessel_and_its_plan(formation_log, tmp_path):
    bag = _read_bag(export_rosbag2(formation_log, tmp_path / "bag").path)
    params = read_log(formation_log).scenario().model.params()
    truths = {v: dict(log) for v, log in _truths(formation_log).items()}
    statuses = {(info.vessel, rec.log_time_ns): msg for rec, info, msg in read_log(formation_log).decoded(Status)}
    for t_ns, array in bag[rosbag.MARKERS_TOPIC]:
        markers = _by_namespace(array.markers)
        hulls = [m for m in array.markers if m.ns.endswith("/hull")]
        assert sorted(m.ns for m in hulls) == [f"usv_{v}/hull" for v in "ABCD"]
        for vessel in "ABCD":
            hull = markers[f"usv_{vessel}/hull"]
            x, y, psi = truths[vessel][t_ns].state[:3]
            assert (hull.type, hull.action, hull.header.frame_id, _stamp_ns(hull.header)) == (1, 0, "world", t_ns)
            assert (hull.pose.position.x, hull.pose.position.y) == (x, y)
            assert abs(wrap_angle(_yaw(hull.pose.orientation) - psi)) <= YAW_TOLERANCE_RAD
            assert (hull.scale.x, hull.scale.y, hull.scale.z) == (params.b, params.a, 0.2)
            status = statuses[(vessel, t_ns)]
            reference, prediction = markers[f"usv_{vessel}/reference"], markers[f"usv_{vessel}/prediction"]
            assert reference.type == 0 and [reference.pose.position.x, reference.pose.position.y] == list(status.ref[:2])
            assert prediction.type == 4 and [[p.x, p.y] for p in prediction.points] == [list(p) for p in status.pred]
        assert not any(ns.startswith("dock") or ns.endswith("docking_line") for ns in markers)  # a formation run


def test_the_fixed_dock_and_the_docking_line_the_vessel_tracks(dock_log, tmp_path):
    bag = _read_bag(export_rosbag2(dock_log, tmp_path / "bag").path)
    d = read_log(dock_log).scenario().docking
    (x, y, psi), (ax, ay) = d.port, d.approach  # the origin: the approach offset turned by the port's heading
    c, s = math.cos(psi), math.sin(psi)
    ends = [(x + (c * ax - s * ay), y + (s * ax + c * ay)), (x, y)]
    arrays = bag[rosbag.MARKERS_TOPIC]
    first = _by_namespace(arrays[0][1].markers)
    assert [(p.x, p.y) for p in first["dock/line"].points] == ends
    port = first["dock/port"]
    assert (port.type, port.pose.position.x, port.pose.position.y) == (1, *d.port[:2])
    assert all(not m.ns.startswith("dock/") for _, a in arrays[1:] for m in a.markers)  # drawn once
    assert len(arrays) == len(_truths(dock_log)["A"]) > 10  # one array a log time: every one checked below
    for _, array in arrays:  # docking from t = 0: the line drawn every tick, the reference on it
        markers = _by_namespace(array.markers)
        docking_line, reference = markers["usv_A/docking_line"], markers["usv_A/reference"]
        assert (docking_line.type, docking_line.action) == (4, 0)
        assert [(p.x, p.y) for p in docking_line.points] == ends
        (ox, oy), (px, py) = ends
        rx, ry = reference.pose.position.x - ox, reference.pose.position.y - oy
        assert abs(rx * (py - oy) - ry * (px - ox)) / math.hypot(px - ox, py - oy) < 1e-9


@pytest.mark.slow  # the paper's mission
def test_the_missions_docking_lines_are_drawn_while_docking_and_removed_after(mission_log, tmp_path):
    bag = _read_bag(export_rosbag2(mission_log, tmp_path / "bag").path)
    actions: Counter[tuple[str, int]] = Counter()
    worst = 0.0
    for _, array in bag[rosbag.MARKERS_TOPIC]:
        markers = _by_namespace(array.markers)
        for ns, m in markers.items():
            if ns.endswith("/docking_line"):
                actions[(ns, m.action)] += 1
                if m.action == 0:  # the vessel's reference lies on the line it tracks
                    a, b = m.points
                    r = markers[ns.replace("docking_line", "reference")].pose.position
                    cross = (r.x - a.x) * (b.y - a.y) - (r.y - a.y) * (b.x - a.x)
                    worst = max(worst, abs(cross) / math.hypot(b.x - a.x, b.y - a.y))
    print(f"\nreference off the drawn docking line: at most {worst:.3g} m")
    assert worst < 1e-9
    for vessel in "ABC":  # two attempts each: drawn while docking, removed when each attempt ends
        assert actions[(f"usv_{vessel}/docking_line", 0)] > 0 and actions[(f"usv_{vessel}/docking_line", 2)] == 2
    assert not any(ns.startswith("usv_D/") for ns, _ in actions)  # the anchor does not dock


def test_each_scan_is_a_laser_scan_with_the_observations_ranges(buoy_log, tmp_path):
    exported = export_rosbag2(buoy_log, tmp_path / "bag")
    bag = _read_bag(exported.path)
    observed: dict[str, list[tuple[int, dict]]] = defaultdict(list)
    for rec, info, obs in read_log(buoy_log).decoded(Obs):
        observed[info.vessel].append((rec.log_time_ns, obs.sensors["range_scan"]))
    assert sorted(observed) == ["A", "B", "C", "D"] and len(observed["A"]) == 15
    for vessel, readings in observed.items():
        scans = bag[rosbag.scan_topic(vessel)]
        assert exported.counts[rosbag.scan_topic(vessel)] == len(scans) == len(readings)
        for (t_ns, reading), (bag_t_ns, scan) in zip(readings, scans, strict=True):
            n = len(reading["ranges"])
            assert n == 90 and bag_t_ns == t_ns == _stamp_ns(scan.header) and scan.header.frame_id == f"usv_{vessel}"
            assert np.array_equal(scan.ranges, np.asarray(reading["ranges"], dtype=np.float32))
            assert scan.ranges.dtype == np.float32 and len(scan.intensities) == 0
            assert scan.angle_min == np.float32(reading["angle_min"]) and scan.angle_increment == np.float32(
                reading["angle_step"])
            assert scan.angle_max == np.float32(reading["angle_min"] + (n - 1) * reading["angle_step"])
            assert (scan.range_min, scan.range_max, scan.time_increment) == (0.0, 15.0, 0.0)
            assert scan.scan_time == np.float32(0.2)  # the control period
        assert any(min(r["ranges"]) < 15.0 for _, r in readings)  # the buoys return


def test_the_obstacles_are_markers_drawn_once_with_their_ids(buoy_log, tmp_path):
    arrays = _read_bag(export_rosbag2(buoy_log, tmp_path / "bag").path)[rosbag.MARKERS_TOPIC]
    first = _by_namespace(arrays[0][1].markers)
    buoy, pier = first["obstacle/buoy-1"], first["obstacle/pier"]
    assert (buoy.type, buoy.pose.position.x, buoy.pose.position.y) == (3, 2.5, 9.5)  # a cylinder at its centre
    assert (buoy.scale.x, buoy.scale.y) == (0.6, 0.6)
    assert pier.type == 4 and [(p.x, p.y) for p in pier.points] == [
        (-1, -0.8), (11, -0.8), (11, 0.2), (-1, 0.2), (-1, -0.8)]  # closed
    labels = {ns: m.text for ns, m in first.items() if ns.endswith("/label")}
    assert labels == {f"obstacle/{i}/label": i for i in [f"buoy-{k}" for k in range(1, 8)] + ["pier"]}
    assert all(not m.ns.startswith("obstacle/") for _, a in arrays[1:] for m in a.markers)  # at rest: drawn once


def test_a_shoreline_has_its_land_band_and_a_moving_obstacle_is_where_it_is_at_each_log_time(tmp_path):
    truths = [(Keys("local").truth("A"), encode(Truth(tick=n, t=n * 1.0, state=[0.0] * 6, thrust=[0.0] * 4,
                                                       tau_d=[0.0] * 3, latched_to=None)), n * NS_PER_S)
              for n in range(3)]
    log = _record(tmp_path / "obstacles.mcap", OBSTACLES_TOML, truths)
    arrays = _read_bag(export_rosbag2(log, tmp_path / "bag").path)[rosbag.MARKERS_TOPIC]
    first = _by_namespace(arrays[0][1].markers)
    line, land = first["obstacle/shore"], first["obstacle/shore/land"]
    assert line.type == 4 and (line.points[1].x, line.points[1].y) == (0.0, -6.0)
    shore = parse_scenario(OBSTACLES_TOML, "t").obstacle[2].obstacle().shape
    band = np.array([(p.x, p.y) for p in land.points])
    assert land.type == 11 and len(band) == 12 and (shore.signed_distance(band) <= 1e-9).all()  # on the land side
    assert first["obstacle/shore/label"].text == "shore: land ▸ right"
    ferry = [(t_ns, _by_namespace(a.markers)["obstacle/ferry"].pose.position.x) for t_ns, a in arrays]
    assert ferry == [(0, -5.0), (NS_PER_S, -4.0), (2 * NS_PER_S, -3.0)]  # along its path, 1 m/s east


# -- bad input -----------------------------------------------------------------------------------


def test_an_existing_output_directory_is_refused(formation_log, tmp_path):
    out = tmp_path / "bag"
    out.mkdir()
    with pytest.raises(LogError, match=r"already exists; a ROS 2 bag is written to a new directory") as failure:
        export_rosbag2(formation_log, out)
    assert "\n" not in str(failure.value) and list(out.iterdir()) == []


def test_a_log_without_a_scenario_or_a_truth_is_refused(tmp_path):
    from mcap.writer import Writer

    bare = tmp_path / "bare.mcap"
    with open(bare, "wb") as f:
        writer = Writer(f)
        writer.start()
        writer.finish()
    with pytest.raises(LogError, match="no valid recorded scenario"):
        export_rosbag2(bare, tmp_path / "bag")
    empty = _record(tmp_path / "empty.mcap", short_scenario("paper-formation", 3.0), messages=[])
    with pytest.raises(LogError, match="no truth message to export"):
        export_rosbag2(empty, tmp_path / "bag")
    assert not (tmp_path / "bag").exists()


# -- the command line ----------------------------------------------------------------------------


def _one_line_error(result, exit_code: int = 2) -> str:
    assert result.exit_code == exit_code, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


def test_cli_writes_the_bag_next_to_the_log_and_counts_it(formation_log, tmp_path):
    log = tmp_path / "run.mcap"
    log.write_bytes(formation_log.read_bytes())
    result = runner.invoke(bag_app, ["export", str(log), "--format", "rosbag2"])
    assert result.exit_code == 0, result.output
    out = tmp_path / "run-rosbag2"
    path_line, count_line = result.stdout.strip().splitlines()
    assert path_line == str(out) and (out / "metadata.yaml").is_file()
    assert count_line.startswith("255 messages on 14 topics: /markers 15, /tf 60, /usv/A/disturbance 15")
    line = _one_line_error(runner.invoke(bag_app, ["export", str(log), "--format", "rosbag2"]))
    assert line.startswith(f"error: {out}: already exists")
    other = tmp_path / "other"
    result = runner.invoke(bag_app, ["export", str(log), "-f", "rosbag2", "--out", str(other)])
    assert result.exit_code == 0 and result.stdout.startswith(f"{other}\n")


def test_cli_csv_stays_the_default(formation_log, tmp_path):
    result = runner.invoke(bag_app, ["export", str(formation_log), "--out", str(tmp_path / "csv")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "csv" / "truth_A.csv").is_file() and not list(tmp_path.glob("*rosbag2*"))


def test_cli_bad_format_and_existing_out_are_one_line_exit_2(formation_log, tmp_path):
    line = _one_line_error(runner.invoke(bag_app, ["export", str(formation_log), "--format", "ros1"]))
    assert line == "error: --format 'ros1': expected one of csv, rosbag2"
    line = _one_line_error(runner.invoke(bag_app, ["export", str(formation_log), "-f", "rosbag2", "-o", str(tmp_path)]))
    assert line.startswith(f"error: {tmp_path}: already exists")
    line = _one_line_error(runner.invoke(bag_app, ["export", str(tmp_path / "missing.mcap"), "-f", "rosbag2"]))
    assert "no such file" in line


def test_cli_help_describes_both_formats():
    result = runner.invoke(bag_app, ["export", "--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    for text in ("--format", "csv|rosbag2", "truth_A.csv", "ROS 2 bag", "MCAP", "/usv/<id>/odom", "/tf", "/markers"):
        assert text in result.stdout


@pytest.mark.slow  # a fresh interpreter
def test_reading_logs_does_not_import_rosbags():
    code = ("import sys, fleet.logs, fleet.logs.rosbag, fleet.cli.bag\n"
            "print(any(m == 'rosbags' or m.startswith('rosbags.') for m in sys.modules))")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split() == ["False"]

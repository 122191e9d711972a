"""The live Foxglove view (``fleet view``, ``fleet run --view``, ``fleet bag play --view``).

A WebSocket client written from the protocol (tests/foxglove_client.py, subprotocol
``foxglove.sdk.v1``) checks that every channel is advertised, subscribes, validates every message
against the schema its channel advertised, and follows the server's time. Run with ``-s`` for the
figures. Everything is on loopback.
"""

from __future__ import annotations

import json
import math
import re
import signal
import subprocess
import sys
import threading
from collections import Counter
from pathlib import Path

import jsonschema
import numpy as np
import pytest

from fleet.logs import Player, read_log, replayable
from fleet.net.transport import free_port
from fleet import drawing
from fleet.protocol import Clock, Event, Keys, Obs, SeaState, Status, Truth, encode, parse_key
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import builtin_text, parse_scenario
from fleet.view import layout_path
from fleet.view.plots import TrackingPlots, thrust_plot_topic, tracking_plot_topic
from fleet.sensor import RangeScanReading
from fleet.view.feed import Admission, drawn_keys
from fleet.view.server import FleetView, view_topics
from tests.foxglove_client import PAUSE, PLAY, FoxgloveClient
from tests.conftest import short_scenario
from tests.logs import OBSTACLES_TOML
from world import foxglove as viz
from world.recorder import Recorder

TIMEOUT_S = 60.0  # generous bound on waits for events; nothing waits for it in a passing test
ENDED = 3  # PlaybackStatus.Ended on the wire


def _run(toml: str) -> list[tuple[str, bytes, int]]:
    sink = MemorySink()
    run_inprocess(parse_scenario(toml, "test"), "local", sink=sink)
    return sink.messages


def _validate_all(client: FoxgloveClient) -> Counter:
    """Every received message against its channel's advertised JSON Schema; counts per topic."""
    validators = {c["topic"]: jsonschema.Draft7Validator(json.loads(c["schema"])) for c in client.channels.values()}
    for r in client.messages:
        validators[r.channel["topic"]].validate(r.message)
    return Counter(r.channel["topic"] for r in client.messages)


@pytest.mark.parametrize("name", ["paper-docking-current", "paper-formation", "docking-waves", "buoy-transit"])
def test_every_channel_is_advertised_and_every_message_matches_its_schema(name):
    toml = short_scenario(name, 3.0)
    sc = parse_scenario(toml, "test")
    messages = _run(toml)
    expected = view_topics(sc)
    with FleetView(sc, "local", port=0) as view:
        client = FoxgloveClient.open(view.url, TIMEOUT_S)
        try:
            assert client.receive_until(lambda c: set(c.topics()) == set(expected), TIMEOUT_S)
            assert {t: c["schemaName"] for t, c in client.topics().items()} == expected
            assert all(c["encoding"] == "json" and c["schemaEncoding"] == "jsonschema"
                       for c in client.channels.values())
            assert "time" in client.server_info["capabilities"]
            client.subscribe_all()
            assert view.wait_subscribed(len(expected), TIMEOUT_S)
            feeder = threading.Thread(target=lambda: [view.feed_payload(k, p, t) for k, p, t in messages])
            feeder.start()
            feeder.join()
            got_all = client.receive_until(lambda c: len(c.messages) == view.drawn.total()
                                           and c.times_ns and c.times_ns[-1] == messages[-1][2], TIMEOUT_S)
        finally:
            client.close()
    counts = _validate_all(client)
    print(f"\n{name}: {len(expected)} channels advertised, {sum(counts.values())} messages received and "
          f"valid, {len(client.times_ns)} time updates from {client.times_ns[0] / 1e9:.1f} s to "
          f"{client.times_ns[-1] / 1e9:.1f} s")
    assert got_all, f"drawn {dict(view.drawn)}, received {dict(counts)}"
    assert counts == view.drawn and set(counts) == set(expected)  # every message of every channel
    assert client.times_ns == sorted(set(client.times_ns))  # time only moves forward, once per step
    assert client.times_ns[-1] == round(sc.sim.t_max * 1e9)
    assert len(client.times_ns) >= 10
    if sc.obstacle:  # buoy-transit: the obstacles (at rest: once a simulated second) and every vessel's scans, valid
        assert counts[viz.OBSTACLES_TOPIC] == int(sc.sim.t_max) + 1  # at 0, 1, 2 and 3 s
        assert {expected[viz.scan_topic(v)] for v in sc.ids} == {viz.LASER_SCAN}
        assert all(counts[viz.scan_topic(v)] == counts[viz.hull_topic(v)] for v in sc.ids)  # one a tick


def _entities(update: dict) -> dict[str, dict]:
    jsonschema.validate(update, viz.SCHEMAS[viz.SCENE_UPDATE])
    return {e["id"]: e for e in update["entities"]}


def _xy(points: list[dict]) -> list[tuple[float, float]]:
    return [(p["x"], p["y"]) for p in points]


def test_the_obstacles_are_drawn_at_rest_once_and_the_moving_ones_at_each_clock():
    sc = parse_scenario(OBSTACLES_TOML, "t")
    spec = viz.SceneSpec.of(sc)
    assert spec.fixed == (spec.obstacles,) and spec.obstacles.topic == viz.OBSTACLES_TOPIC
    resting = _entities(spec.obstacles.message)
    assert set(resting) == {"obstacle_buoy", "obstacle_pier", "obstacle_shore"}  # the ferry moves
    (buoy,) = resting["obstacle_buoy"]["cylinders"]  # a cylinder of the circle's diameter
    assert (buoy["size"]["x"], buoy["size"]["y"], buoy["size"]["z"]) == (1.0, 1.0, drawing.BUOY_HEIGHT_M)
    assert (buoy["pose"]["position"]["x"], buoy["pose"]["position"]["y"]) == (5.0, 0.0)
    (pier,) = resting["obstacle_pier"]["lines"]  # a closed loop through the polygon's points
    assert pier["type"] == 1 and _xy(pier["points"]) == [(0, 4), (3, 4), (3, 5), (0, 5)]
    assert resting["obstacle_pier"]["texts"][0]["text"] == "pier"
    shore = resting["obstacle_shore"]
    (line,) = shore["lines"]  # a strip, drawn beyond its ends along its end edges
    ends = _xy(line["points"])
    assert line["type"] == 0 and len(ends) == 3 and ends[1] == (0.0, -6.0)
    assert ends[0][0] < -10.0 and ends[-1][0] > 10.0
    assert math.dist(ends[-1], (10.0, -5.0)) == pytest.approx(drawing.SHORE_EXTENSION_M)
    (band,) = shore["triangles"]  # two triangles an edge, on the land side: south of the line, walking east
    shape = sc.obstacle[2].obstacle().shape
    band_points = np.array(_xy(band["points"]))
    assert len(band_points) == 2 * 3 * 2 and (shape.signed_distance(band_points) <= 1e-9).all()
    assert shape.signed_distance(band_points).min() == pytest.approx(-drawing.LAND_BAND_M)
    assert shore["texts"][0]["text"] == "shore: land ▸ right"

    assert viz.derived_topics(spec, Clock, None) == (viz.OBSTACLES_TOPIC,)
    (moved,) = viz.derive(spec, None, Clock(tick=25, t=5.0, mode="lockstep"))
    ferry = _entities(moved.message)
    assert list(ferry) == ["obstacle_ferry"] and ferry["obstacle_ferry"]["timestamp"] == {"sec": 5, "nsec": 0}
    position = ferry["obstacle_ferry"]["cylinders"][0]["pose"]["position"]
    assert (position["x"], position["y"]) == (0.0, 3.0)  # half way along its path at 5 s of 10
    still = viz.SceneSpec.of(parse_scenario(short_scenario("buoy-transit", 1.0), "t"))
    assert viz.derive(still, None, Clock(tick=1, t=0.2, mode="lockstep")) == []  # nothing moves: no clock drawn
    assert len(still.obstacles.message["entities"]) == 8


def _obs(sensors: dict) -> Obs:
    return Obs(tick=3, t=0.6, nav=[0.0] * 6, neighbours=[], inbox=[], latched_to=None, sensors=sensors)


def test_a_scan_is_a_laser_scan_in_the_body_frame_with_the_readings_ranges():
    reading = RangeScanReading(angle_min=-math.pi / 2, angle_step=0.25, range_max=15.0,
                               ranges=[1.0, 2.5, 15.0, 3.0, 4.0])
    scan = viz.laser_scan("B", reading, 600_000_000)
    jsonschema.validate(scan, viz.SCHEMAS[viz.LASER_SCAN])
    assert (scan["frame_id"], scan["timestamp"]) == ("usv_B", {"sec": 0, "nsec": 600_000_000})
    assert scan["start_angle"] == -math.pi / 2 and scan["end_angle"] == pytest.approx(-math.pi / 2 + 4 * 0.25)
    assert scan["ranges"] == [1.0, 2.5, 15.0, 3.0, 4.0] and scan["intensities"] == []
    assert scan["pose"]["orientation"] == viz.yaw_quaternion(0.0)  # the beams' bearings are the body frame's

    spec = viz.SceneSpec.of(parse_scenario(short_scenario("buoy-transit", 1.0), "t"))
    fields = {"angle_min": reading.angle_min, "angle_step": 0.25, "range_max": 15.0, "ranges": reading.ranges}
    (drawn,) = viz.derive(spec, "B", _obs({"range_scan": fields, "obstacles": {"seen": []}}))
    assert (drawn.topic, drawn.schema, drawn.message) == (viz.scan_topic("B"), viz.LASER_SCAN, scan)
    assert viz.derived_topics(spec, Obs, "B") == ("/viz/usv/B/scan",)
    assert viz.derive(spec, "B", _obs({"range_scan": {"ranges": [1.0]}})) == []  # not a reading: not drawn
    several = viz.SceneSpec.of(parse_scenario(OBSTACLES_TOML, "t"))  # two scans: each topic named by its sensor
    assert viz.derived_topics(several, Obs, "A") == ("/viz/usv/A/scan/range_scan", "/viz/usv/A/scan/range_scan-2")
    (only,) = viz.derive(several, "A", _obs({"range_scan-2": fields}))  # the other's reading is missing
    assert only.topic == "/viz/usv/A/scan/range_scan-2"


def test_the_view_reads_the_observations_only_to_draw_scans():
    keys = Keys("seen")
    assert keys.obs("*") not in drawn_keys(keys) and keys.obs("*") in drawn_keys(keys, scans=True)
    for name, scans in (("paper-formation", False), ("buoy-transit", True)):
        with FleetView(parse_scenario(short_scenario(name, 1.0), name), "local", port=0) as view:
            assert view.draws_scans is scans
            assert (view.decode(keys.obs("A"), encode(_obs({}))) is not None) is scans


def test_the_sea_is_drawn_at_each_vessel_its_force_and_the_waves_elevation():
    sea = SeaState(tick=3, t=0.6, vessels=["A", "B"], force={"waves": [[1.0, 0.0, 0.0], [0.0, 0.0, 0.1]],
                                                            "wind": [[0.0, 1.0, 0.0], [0.0, 0.0, 0.0]]},
                   values={"waves.elevation": [0.02, -0.01]})
    spec = viz.SceneSpec.of(parse_scenario(short_scenario("docking-waves", 1.0), "t"))
    (drawn,) = viz.derive(spec, None, sea)
    assert drawn.topic == viz.SEA_TOPIC and viz.derived_topics(spec, SeaState, None) == (viz.SEA_TOPIC,)
    jsonschema.validate(drawn.message, viz.SCHEMAS[drawn.schema])
    a, b = drawn.message["entities"]
    assert (a["frame_id"], a["frame_locked"], b["frame_id"]) == ("usv_A", True, "usv_B")  # they move with the hulls
    assert a["cylinders"][0]["pose"]["position"]["z"] == 0.02 and b["cylinders"][0]["pose"]["position"]["z"] == -0.01
    (arrow,) = a["arrows"]  # the whole force [X, Y] = [1, 1] N: at 45° in the body frame, 0.1 m per N
    assert arrow["shaft_length"] == pytest.approx(0.1 * math.sqrt(2)) and arrow["pose"]["orientation"] == \
        pytest.approx(viz.yaw_quaternion(math.pi / 4))
    assert b["arrows"] == [] and a["texts"][0]["text"] == "sea 1.41 N, ζ +2.0 cm"  # a yaw moment alone: no arrow


def test_tracking_error_is_the_true_pose_minus_the_reference_of_the_same_tick():
    plots = TrackingPlots(dt_control_s=0.2)
    truth = Truth(tick=5, t=1.0, state=[1.0, 2.0, 0.1, 0, 0, 0], thrust=[1.0, 2.0, 3.0, 4.0], tau_d=[0, 0, 0],
                  latched_to=None)
    status = Status(tick=5, phase="docking", attempt=1, solve_ms=0.3, solver_ok=True, cost=0.0,
                    ref=[0.97, 2.04, 0.1 - math.radians(1.5)], pred=[], formation_error=0.0)
    stale = status.model_copy(update={"tick": 4})
    assert [m.topic for m in plots.derive("A", stale)] == []
    (thrust,) = plots.derive("A", truth)  # the status of tick 4 does not pair with the truth of tick 5
    assert thrust.topic == thrust_plot_topic("A") and thrust.message["f3"] == 3.0
    (error,) = plots.derive("A", status)
    assert error.topic == tracking_plot_topic("A")
    assert error.message["x"] == pytest.approx(0.03) and error.message["y"] == pytest.approx(-0.04)
    assert error.message["distance"] == pytest.approx(0.05)
    assert error.message["psi_deg"] == pytest.approx(1.5)
    assert error.message["timestamp"] == {"sec": 1, "nsec": 0}


def _recorded_dock_run(tmp_path: Path) -> tuple:
    """(scenario, log) of 4 s of a docking run, recorded by the world's recorder."""
    toml = short_scenario("paper-docking-current", 4.0)
    sc = parse_scenario(toml, "test")
    path = tmp_path / "dock.mcap"
    with Recorder(path, "local", toml, sc.sim.dt_control) as recorder:
        run_inprocess(sc, "local", sink=recorder)
    return sc, path


def test_a_log_offers_its_time_range_and_the_viewer_pauses_seeks_and_plays(tmp_path):
    sc, path = _recorded_dock_run(tmp_path)
    wire = replayable(read_log(path))
    first_ns, last_ns = wire[0].log_time_ns, wire[-1].log_time_ns
    seek_ns = 2_000_000_000
    after_seek = next(m.log_time_ns for m in wire if m.log_time_ns >= seek_ns)
    player = Player(wire, rate=1.0, hold_at_end=True, paused=True)  # as `fleet bag play --view` starts
    with FleetView(sc, "local", port=0, player=player) as view:
        played = threading.Thread(target=player.run, args=(view.feed_recorded,))
        played.start()
        client = FoxgloveClient.open(view.url, TIMEOUT_S)
        try:
            info = client.server_info
            assert "playbackControl" in info["capabilities"]
            start = info["dataStartTime"]["sec"] * 10**9 + info["dataStartTime"]["nsec"]
            end = info["dataEndTime"]["sec"] * 10**9 + info["dataEndTime"]["nsec"]
            assert (start, end) == (first_ns, last_ns)
            assert client.receive_until(lambda c: len(c.channels) == len(view_topics(sc)), TIMEOUT_S)
            client.subscribe_all()
            assert view.wait_subscribed(len(view_topics(sc)), TIMEOUT_S)
            client.control(PAUSE, 1.0, seek_ns, "seek-1")
            assert client.receive_until(lambda c: any(s["request_id"] == "seek-1" for s in c.playback_states),
                                        TIMEOUT_S)
            state = next(s for s in client.playback_states if s["request_id"] == "seek-1")
            assert state["did_seek"] and state["current_time"] == after_seek
            client.control(PLAY, 4.0, None, "play-1")
            assert client.receive_until(lambda c: any(s["status"] == ENDED for s in c.playback_states), TIMEOUT_S)
            assert client.receive_until(lambda c: c.times_ns and c.times_ns[-1] == last_ns
                                        and len(c.messages) == view.drawn.total(), TIMEOUT_S)
        finally:
            player.stop()
            played.join()
            client.close()
    times = sorted({r.log_time_ns for r in client.messages})
    print(f"\nlog {first_ns / 1e9:.1f}–{last_ns / 1e9:.1f} s offered; sought to {seek_ns / 1e9:.1f} s; "
          f"{len(client.messages)} messages from {times[0] / 1e9:.2f} s to {times[-1] / 1e9:.2f} s after the seek")
    assert times[0] >= after_seek  # nothing from before the seek after it
    assert times[-1] == last_ns
    _validate_all(client)


class _FakeWall:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now

    def wait(self, s: float) -> bool:
        self.now += s
        return False


def test_the_player_pauses_seeks_changes_speed_and_holds_at_the_end(tmp_path):
    from fleet.logs.reader import RecordedMessage

    wire = [RecordedMessage(f"fleet/r/k{i}", "msgpack", "", i * 10**9, i * 10**9, i, b"") for i in range(10)]
    wall = _FakeWall()
    player = Player(wire, rate=2.0, clock=wall, wait=wall.wait, hold_at_end=True)
    seen: list[tuple[int, float]] = []

    def emit(m):
        seen.append((m.log_time_ns // 10**9, wall.now))
        if m.log_time_ns == 3 * 10**9:
            player.seek(7 * 10**9)  # the viewer seeks forward …
            player.set_rate(1.0)  # … and slows down
        if m.log_time_ns == 9 * 10**9:
            player.stop()  # at the end it would hold: stop

    assert player.run(emit) == 7
    assert [t for t, _ in seen] == [0, 1, 2, 3, 7, 8, 9]
    assert [w for _, w in seen] == pytest.approx([0.0, 0.5, 1.0, 1.5, 1.5, 2.5, 3.5])  # paced anew after the seek
    assert player.ended and player.position_ns == 9 * 10**9


def test_the_shipped_layout_names_the_views_channels():
    layout = json.loads(layout_path().read_text())
    topics = set()  # the mission's, a fixed dock's, and the obstacles and scans of buoy-transit
    for name in ("paper-mission", "paper-docking-current", "buoy-transit"):
        topics |= set(view_topics(parse_scenario(builtin_text(name), name)))
    named = set()
    for panel in layout["configById"].values():
        named |= {p["value"].split(".")[0] for p in panel.get("paths", [])}
        named |= set(panel.get("topics", {}))
        if "topicToRender" in panel:
            named.add(panel["topicToRender"])
    assert named and named <= topics, named - topics
    assert set(layout["configById"]) >= {k for k in json.dumps(layout["layout"]).split('"') if "!" in k}


# -- over processes ------------------------------------------------------------------------


def _fleet(*args: str, **kwargs) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "fleet", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kwargs)


def _interrupted(proc: subprocess.Popen) -> int:
    """Ctrl-C to ``proc``; its exit status."""
    proc.send_signal(signal.SIGINT)
    return proc.wait(TIMEOUT_S)


def _reap(proc: subprocess.Popen) -> None:
    """Nothing left running, whatever failed."""
    if proc.poll() is None:
        proc.kill()
    proc.communicate()


def _address(stream, pattern: str) -> str:
    """The first ``ws://…`` address on a line matching ``pattern`` of a child's output."""
    for line in stream:
        if re.search(pattern, line):
            return re.search(r"ws://[0-9.]+:[0-9]+", line).group(0)
    raise AssertionError(f"no line matching {pattern!r}")


@pytest.mark.slow
def test_fleet_run_with_view_serves_the_run_live_in_simulated_time(tmp_path):
    scenario = tmp_path / "dock.toml"
    scenario.write_text(builtin_text("paper-docking-current"))  # 600 s: the test ends it once it has seen enough
    sc = parse_scenario(scenario.read_text(), "test")
    launcher = _fleet("run", str(scenario), "--port", str(free_port()), "--runs", str(tmp_path), "--run", "viewed",
                      "--view", "--view-port", str(free_port()), "--no-progress")
    try:
        url = _address(launcher.stderr, "live view on")
        client = FoxgloveClient.open(url, TIMEOUT_S)
        try:
            assert client.receive_until(lambda c: len(c.channels) == len(view_topics(sc)), TIMEOUT_S)
            client.subscribe_all()
            assert client.receive_until(lambda c: len(c.times_ns) >= 20 and len(c.messages) >= 50
                                        and thrust_plot_topic("A") in {r.channel["topic"] for r in c.messages},
                                        TIMEOUT_S)
        finally:
            client.close()
        assert _interrupted(launcher) == 130
    finally:
        _reap(launcher)
    counts = _validate_all(client)
    dt_ns = round(sc.sim.dt_control * 1e9)
    print(f"\nlive: {len(client.channels)} channels, {sum(counts.values())} messages valid, time "
          f"{client.times_ns[0] / 1e9:.1f} → {client.times_ns[-1] / 1e9:.1f} s in {len(client.times_ns)} steps")
    assert client.times_ns == sorted(set(client.times_ns))
    assert all(t % dt_ns == 0 for t in client.times_ns)  # the simulation's ticks, not the wall clock
    logged = {m.log_time_ns for m in read_log(tmp_path / "viewed.mcap").messages}
    assert set(client.times_ns) <= logged  # every time the viewer saw is a time of the run
    with pytest.raises(OSError):  # nothing is left serving the view
        FoxgloveClient.open(url, 0)


@pytest.mark.slow
def test_fleet_view_with_no_options_draws_the_run_going_on_with_its_worlds_scenario(tmp_path):
    from fleet.net import discovery

    scenario = tmp_path / "line.toml"
    scenario.write_text(builtin_text("paper-formation"))  # the world tells the view its four vessels
    sc = parse_scenario(scenario.read_text(), "test")
    launcher = _fleet("run", str(scenario), "--port", str(free_port()), "--runs", str(tmp_path), "--run", "seen",
                      "--no-progress")
    viewer = None
    try:
        while discovery.find_run("seen") is None:  # the world's record: the run is going on
            assert launcher.poll() is None
            threading.Event().wait(0.05)
        viewer = _fleet("view", "--view-port", str(free_port()))
        url = viewer.stdout.readline().strip()  # printed once it is subscribed
        client = FoxgloveClient.open(url, TIMEOUT_S)
        try:
            assert client.receive_until(lambda c: set(c.topics()) == set(view_topics(sc)), TIMEOUT_S)
            client.subscribe_all()
            assert client.receive_until(lambda c: len(c.times_ns) >= 5, TIMEOUT_S)
        finally:
            client.close()
        viewer.send_signal(signal.SIGTERM)
        assert viewer.wait(TIMEOUT_S) == 0
    finally:
        for proc in (viewer, launcher):
            if proc is not None and proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                proc.wait(TIMEOUT_S)
            if proc is not None:
                proc.communicate()
    assert len(client.channels) == 18  # four vessels: the world's scenario, not a default


@pytest.mark.slow
def test_bag_play_with_view_offers_the_logs_range_and_stops_at_ctrl_c(tmp_path):
    sc, path = _recorded_dock_run(tmp_path)
    times = [m.log_time_ns for m in read_log(path).messages]
    player = _fleet("bag", "play", str(path), "--view", "--view-port", str(free_port()), "--rate", "0")
    try:
        url = _address(player.stderr, "live view on")
        client = FoxgloveClient.open(url, TIMEOUT_S)
        try:
            info = client.server_info
            assert info["dataStartTime"] == {"sec": 0, "nsec": 0}
            assert info["dataEndTime"]["sec"] * 10**9 + info["dataEndTime"]["nsec"] == max(times)
            assert client.receive_until(lambda c: len(c.channels) == len(view_topics(sc)), TIMEOUT_S)
            client.subscribe_all()
            client.control(PLAY, 1.0, 1_000_000_000, "from-1s")  # it starts paused: play from 1 s
            assert client.receive_until(lambda c: c.times_ns and c.times_ns[-1] == max(times), TIMEOUT_S)
        finally:
            client.close()
        assert player.poll() is None  # at the end it keeps serving
        assert _interrupted(player) == 130
    finally:
        _reap(player)
    assert min(r.log_time_ns for r in client.messages) == 1_000_000_000
    assert client.times_ns[0] == 1_000_000_000
    _validate_all(client)


@pytest.mark.slow
@pytest.mark.parametrize("modules, sdk", [("fleet.cli, vessel_agent.process", False), ("world.process", True)])
def test_only_the_world_of_a_fleet_imports_the_foxglove_sdk(modules, sdk):
    """The world writes its log with the SDK's MCAP writer; an agent and the CLI never load it."""
    code = (f"import sys, {modules}; "
            "print(any(m == 'foxglove' or m.startswith('foxglove.') for m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == str(sdk)


def test_view_help_and_a_taken_port_are_one_line(tmp_path):
    from typer.testing import CliRunner

    from fleet.cli import app

    result = CliRunner().invoke(app, ["view", "--help"])
    assert result.exit_code == 0 and "--view-port" in result.output and "tracking" in result.output
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        taken = s.getsockname()[1]
        result = CliRunner().invoke(app, ["run", "paper-docking-current", "--view", "--view-port", str(taken),
                                          "--runs", str(tmp_path)])
    assert result.exit_code == 2
    assert f"--view-port {taken}: another process is listening" in result.output
    assert not list(Path(tmp_path).iterdir())


def test_the_live_view_draws_only_what_the_world_would_count():
    """The world's keys from the world's session only; a vessel's status and events as the world
    takes them, for the tick of the world's last clock, the first of their kind."""
    keys, world, agent, forger = Keys("seen"), "a1", "b2", "c3"
    truth = Truth(tick=5, t=1.0, state=[0.0] * 6, thrust=[0.0] * 4, tau_d=[0.0] * 3, latched_to=None)

    def status(tick: int) -> Status:
        return Status(tick=tick, phase="docked", attempt=1, solve_ms=1.0, solver_ok=True, cost=0.0,
                      ref=[0.0, 0.0, 0.0], pred=[], formation_error=0.0)

    def event(kind: str, tick: int = 5, vessel: str | None = "A") -> Event:
        return Event(tick=tick, t=tick * 0.2, kind=kind, vessel=vessel, detail={})

    heard = [  # (key, message, its source's Zenoh id, drawn)
        (keys.clock, Clock(tick=99, t=19.8, mode="lockstep"), forger, False),
        (keys.clock, Clock(tick=5, t=1.0, mode="lockstep"), world, True),
        (keys.truth("A"), truth, forger, False),
        (keys.truth("A"), truth, world, True),
        (keys.events, event("mission_complete", vessel=None), forger, False),
        (keys.events, event("latched"), None, False),  # no source info
        (keys.events, event("near_miss"), world, True),
        (keys.status("A"), status(1), agent, False),  # a past tick
        (keys.status("A"), status(5), agent, True),
        (keys.status("A"), status(5), forger, False),  # a second one
        (keys.vessel_events("A"), event("latched"), agent, False),  # not the agent's to report
        (keys.vessel_events("A"), event("attempt_started"), agent, True),
    ]
    admission = Admission(world)
    assert [admission.admits(parse_key(k), m, source) for k, m, source, _ in heard] == [d for *_, d in heard]


@pytest.mark.slow
def test_fleet_view_of_a_run_that_is_not_there_says_what_it_waits_for():
    viewer = _fleet("view", "--run", "nowhere", "--view-port", str(free_port()))
    try:
        first: list[str] = []
        reader = threading.Thread(target=lambda: first.append(viewer.stderr.readline()), daemon=True)
        reader.start()
        reader.join(TIMEOUT_S)
        assert _interrupted(viewer) == 130
    finally:
        _reap(viewer)
    assert first and first[0].startswith("view: waiting for run nowhere's world at tcp/127.0.0.1:7447"), first


@pytest.mark.parametrize("offered, accepted", [(["foxglove.sdk.v1"], True),
                                                (["foxglove.websocket.v1", "foxglove.sdk.v1"], True),
                                                (["foxglove.websocket.v1"], False)])
def test_the_view_speaks_foxglove_sdk_v1_and_refuses_a_viewer_that_offers_only_the_older_name(offered, accepted):
    """What docs/view.md says of viewer versions: a client offering only ``foxglove.websocket.v1``
    (Lichtblick 1.21 and older, the ws-protocol client by default) is refused at the handshake."""
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    sc = parse_scenario(short_scenario("paper-docking-current", 1.0), "test")
    with FleetView(sc, "local", port=0) as view:
        if accepted:
            with connect(view.url, subprotocols=offered, open_timeout=5) as ws:
                assert ws.subprotocol == "foxglove.sdk.v1"
                assert json.loads(ws.recv(timeout=5))["op"] == "serverInfo"
        else:
            with pytest.raises(InvalidStatus) as refused:
                connect(view.url, subprotocols=offered, open_timeout=5)
            assert refused.value.response.status_code == 400

"""Log tools: info, CSV export, plots, replay (fake clock and over Zenoh), and the ``bag`` CLI."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import zenoh
from mcap.writer import CompressionType, Writer
from typer.testing import CliRunner

from fleet.cli.bag import bag_app
from fleet.logs import LogError, export_csv, log_info, play, read_log, topic_filter
from fleet.logs import plot
from fleet.logs.plot import plot_log, tracking_errors
from fleet.protocol import SCENARIO_METADATA, Clock, Keys, encode
from fleet.run.inprocess import run_inprocess
from fleet.scenario import builtin_text, parse_scenario
from tests.conftest import short_scenario
from fleet.net.transport import ZenohSettings, free_port, loopback_endpoint, open_session
from tests.logs import DOCK_TOML, LATERAL_ERROR_M, MISSION_TOML, NS, OBSTACLES_TOML, RUN, mission_records, write_log
from world.recorder import Recorder

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
RECEIVE_TIMEOUT_S = 20.0


@pytest.fixture
def mission(tmp_path: Path) -> tuple[Path, list]:
    records = mission_records()
    return write_log(tmp_path / "mission.mcap", records), records


# -- info ------------------------------------------------------------------------------------


def test_info_reports_run_channels_and_vessel_outcomes(mission):
    path, records = mission
    info = log_info(path)
    assert (info.run, info.scenario_name) == (RUN, "synthetic-mission")
    assert not info.truncated and info.truncation_note is None
    assert info.start_s == 0.0 and info.end_s == pytest.approx(19.8) and info.duration_s == pytest.approx(19.8)
    by_topic = {c.topic: c for c in info.channels}
    truth_a = by_topic[Keys(RUN).truth("A")]
    assert (truth_a.message_encoding, truth_a.schema_name, truth_a.count) == ("msgpack", "fleet.Truth", 100)
    assert sum(c.count for c in info.channels) == info.message_count
    assert sum(c.count for c in info.channels if c.message_encoding == "msgpack") == len(records)
    v = {o.vessel: o for o in info.vessels}
    assert list(v) == ["A", "B", "C", "D"]
    assert (v["C"].attempts_started, v["C"].attempts_failed) == (2, 1)
    assert (v["C"].latched_to, v["C"].latched_attempt, v["C"].latched_t) == ("D", 2, pytest.approx(12.0))
    assert (v["C"].latches, v["A"].latches) == (1, 0)
    assert (v["A"].collisions, v["B"].collisions, v["C"].collisions) == (1, 1, 0)
    assert (v["B"].near_misses, v["C"].near_misses, v["D"].near_misses) == (1, 1, 0)
    assert not any(o.docking_abandoned or o.lost for o in info.vessels)
    assert info.mission_complete
    assert info.event_counts["attempt_started"] == 2


# -- CSV export ------------------------------------------------------------------------------


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_export_writes_flat_csv_per_type_and_vessel(mission, tmp_path):
    path, _ = mission
    written = export_csv(path, tmp_path / "csv")
    names = {p.name for p in written}
    assert {"truth_A.csv", "status_C.csv", "cmd_D.csv", "obs_B.csv", "clock.csv", "events.csv",
            "events_C.csv"} <= names
    assert len(names) == 4 * 4 + 3  # C's own events are on its own key

    truth = _rows(tmp_path / "csv" / "truth_C.csv")
    assert len(truth) == 100
    assert list(truth[0])[:10] == ["log_time_s", "v", "tick", "t", "state_x", "state_y", "state_psi", "state_u",
                                   "state_v", "state_r"]
    row = truth[60]
    assert (row["tick"], float(row["t"]), row["latched_to"]) == ("60", pytest.approx(12.0), "D")
    assert float(row["state_x"]) == pytest.approx(6.0 + 0.05 * 12.0)
    assert truth[0]["latched_to"] == "" and "thrust_f4" in row and "tau_d_N" in row

    assert len(_rows(tmp_path / "csv" / "truth_B.csv")) == 100  # the bad payload is not exported
    status = _rows(tmp_path / "csv" / "status_C.csv")
    docking = [r for r in status if r["phase"] == "docking"]
    assert len(docking) == 40 and len(json.loads(docking[0]["pred"])) == 10
    assert float(docking[0]["ref_y"]) == pytest.approx(float(truth[10]["state_y"]) - LATERAL_ERROR_M[1])

    events = _rows(tmp_path / "csv" / "events.csv")
    assert [e["kind"] for e in events] == ["run_started", "near_miss", "collision", "latched", "mission_complete"]
    assert json.loads(events[3]["detail"]) == {"to": "D", "attempt": 2}
    assert [e["kind"] for e in _rows(tmp_path / "csv" / "events_C.csv")] == [
        "attempt_started", "attempt_failed", "attempt_started"]


# -- plots -----------------------------------------------------------------------------------


def test_plot_makes_the_figures_the_log_has_data_for(mission, tmp_path):
    path, _ = mission
    written = plot_log(path, tmp_path / "plots")
    assert {p.name for p in written} == {"trajectories.png", "velocities.png", "distances.png", "tracking_C.png"}
    for p in written:
        data = p.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 10_000


def test_tracking_errors_are_truth_minus_reference_per_attempt(mission):
    path, _ = mission
    errors = tracking_errors(read_log(path))
    assert list(errors) == ["C"] and list(errors["C"]) == [1, 2]
    for attempt, e in errors["C"].items():
        assert e.shape == (20, 4)
        np.testing.assert_allclose(e[:, 0], np.arange(20) * 0.2, atol=1e-9)  # s since the attempt started
        np.testing.assert_allclose(e[:, 1:], [[0.0, LATERAL_ERROR_M[attempt], 0.0]] * 20, atol=1e-12)


def test_plot_of_a_fixed_dock_run_has_no_distance_figure(tmp_path):
    records = [r for r in mission_records(ticks=30, vessels=("A",)) if "/usv/A/" in r[0]]
    written = plot_log(write_log(tmp_path / "dock.mcap", records, DOCK_TOML), tmp_path / "plots")
    assert {p.name for p in written} == {"trajectories.png", "velocities.png"}


@pytest.mark.slow  # a buoy-transit run, then its figures
def test_cli_plot_of_a_buoy_transit_draws_its_obstacles_on_the_trajectories(tmp_path, monkeypatch):
    toml = short_scenario("buoy-transit", 1.0)
    sc = parse_scenario(toml, "test")
    path = tmp_path / "buoys.mcap"
    with Recorder(path, "local", toml, sc.sim.dt_control) as recorder:
        run_inprocess(sc, "local", sink=recorder)
    drawn: list[tuple[list, list]] = []
    draw = plot.draw_obstacles

    def spied(ax, given):
        artists = draw(ax, given)
        drawn.append((given, artists))
        return artists

    monkeypatch.setattr(plot, "draw_obstacles", spied)
    result = runner.invoke(bag_app, ["plot", str(path), "--out", str(tmp_path / "plots")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "plots" / "trajectories.png").read_bytes().startswith(PNG_MAGIC)
    ((given, artists),) = drawn
    assert [o.id for o in given] == [f"buoy-{k}" for k in range(1, 8)] + ["pier"]
    assert len(artists) == 8 and {type(a).__name__ for a in artists} == {"Circle", "Polygon"}  # filled, one each
    assert all(a.axes is artists[0].axes and a.get_fill() for a in artists)


def test_obstacles_are_drawn_filled_shorelines_hatched_and_a_moving_ones_path_dashed():
    from matplotlib.figure import Figure

    obstacles = [t.obstacle() for t in parse_scenario(OBSTACLES_TOML, "t").obstacle]
    ax = Figure().subplots()
    artists = plot.draw_obstacles(ax, obstacles)
    circle, pier, line, *band, ferry, path = artists
    assert (circle.center, circle.radius, pier.get_fill()) == ((5.0, 0.0), 0.5, True)
    assert line.get_xydata()[1].tolist() == [0.0, -6.0] and len(band) == 2
    assert all(q.get_hatch() and not q.get_fill() for q in band)  # the land side of each edge, hatched
    assert ferry.center == (-5.0, 3.0) and path.get_linestyle() == "--"
    assert path.get_xydata().tolist() == [[-5.0, 3.0], [5.0, 3.0]]  # from where it starts, along its path


# -- replay ----------------------------------------------------------------------------------


class FakeWallClock:
    def __init__(self) -> None:
        self.now_s = 100.0
        self.slept_s: list[float] = []

    def __call__(self) -> float:
        return self.now_s

    def sleep(self, s: float) -> None:
        self.slept_s.append(s)
        self.now_s += s


def test_play_keeps_order_and_scales_the_recorded_timing(mission):
    path, records = mission
    clock, sent = FakeWallClock(), []
    n = play(path, lambda k, p: sent.append((k, p, clock.now_s)), rate=2.0, sleep=clock.sleep, clock=clock)
    assert n == len(records) and [(k, p) for k, p, _ in sent] == [(k, p) for k, p, _ in records]
    assert sum(clock.slept_s) == pytest.approx(19.8 / 2.0)
    for (_, _, wall_s), (_, _, t_ns) in zip(sent, records):
        assert wall_s - 100.0 == pytest.approx(t_ns / NS / 2.0)


@pytest.mark.parametrize("rate", [0.0, float("inf")])
def test_play_as_fast_as_possible(mission, rate):
    path, records = mission
    clock = FakeWallClock()
    assert play(path, lambda k, p: None, rate=rate, sleep=clock.sleep, clock=clock) == len(records)
    assert clock.slept_s == []


def test_play_filters_topics_by_key_expression_and_starts_late(mission):
    path, records = mission
    sent: list[str] = []
    play(path, lambda k, p: sent.append(k), rate=0, topics=["fleet/*/usv/A/**"])
    assert sent and set(sent) == {Keys(RUN).obs("A"), Keys(RUN).cmd("A"), Keys(RUN).status("A"), Keys(RUN).truth("A")}
    sent.clear()
    play(path, lambda k, p: sent.append(k), rate=0, topics=[f"fleet/{RUN}/usv/*/truth", f"fleet/{RUN}/events"])
    assert set(sent) == {Keys(RUN).truth(v) for v in "ABCD"} | {Keys(RUN).events}
    sent.clear()
    play(path, lambda k, p: sent.append(k), rate=0, start=10.0)
    assert len(sent) == sum(1 for _, _, t in records if t >= 10 * NS)
    with pytest.raises(LogError, match="key expression"):
        topic_filter(["fleet//bad"])


def test_play_loops_until_interrupted(mission):
    path, records = mission
    sent = []

    def put(k: str, p: bytes) -> None:
        sent.append(k)
        if len(sent) == 2 * len(records) + 3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        play(path, put, rate=0, loop=True)
    assert sent[: len(records)] == sent[len(records): 2 * len(records)]


@pytest.fixture
def zenoh_pair():
    """A listening subscriber-side session and a connected publisher-side session on loopback."""
    endpoint = loopback_endpoint(free_port())
    listener = open_session(ZenohSettings(listen=(endpoint,)))
    talker = open_session(ZenohSettings(connect=(endpoint,)))
    try:
        yield listener, talker, endpoint
    finally:
        talker.close()
        listener.close()


class Collector:
    """Samples received by a subscriber; ``done`` is set once ``expected`` have arrived."""

    def __init__(self, expected: int) -> None:
        self.expected, self.samples, self.done = expected, [], threading.Event()
        self._lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._lock:
            self.samples.append((str(sample.key_expr), sample.payload.to_bytes()))
            if len(self.samples) >= self.expected:
                self.done.set()


def _wait_matched(session: zenoh.Session, key_expr: str) -> None:
    matched = threading.Event()
    publisher = session.declare_publisher(key_expr)
    listener = publisher.declare_matching_listener(lambda s: matched.set() if s.matching else None)
    if publisher.matching_status.matching:
        matched.set()
    assert matched.wait(RECEIVE_TIMEOUT_S), "the subscriber never became visible to the player"
    listener.undeclare()
    publisher.undeclare()


@pytest.mark.slow
def test_play_onto_zenoh_delivers_every_message_in_order(mission, zenoh_pair):
    path, records = mission
    listener, talker, _ = zenoh_pair
    expected = [(k, p) for k, p, _ in records if "/usv/A/" in k]
    collector = Collector(len(expected))
    subscriber = listener.declare_subscriber("fleet/*/usv/A/**", collector)
    try:
        _wait_matched(talker, Keys(RUN).all)
        assert play(path, talker.put, rate=0, topics=["fleet/*/usv/A/**"]) == len(expected)
        assert collector.done.wait(RECEIVE_TIMEOUT_S), f"received {len(collector.samples)} of {len(expected)}"
    finally:
        subscriber.undeclare()
    assert collector.samples == expected


# -- CLI -------------------------------------------------------------------------------------

runner = CliRunner()


def _one_line_error(result, exit_code: int = 2) -> str:
    assert result.exit_code == exit_code, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    return lines[0]


def test_cli_info_tables_and_json(mission):
    path, records = mission
    result = runner.invoke(bag_app, ["info", str(path)])
    assert result.exit_code == 0, result.output
    for text in ("synthetic-mission", "fleet.Truth", "foxglove.SceneUpdate", "Vessels", "to D #2", "t=12.0s"):
        assert text in result.stdout
    (row_c,) = [line for line in result.stdout.splitlines() if line.startswith("│ C ")]
    assert [cell.strip() for cell in row_c.split("│")[1:4]] == ["C", "2", "1"]
    result = runner.invoke(bag_app, ["info", str(path), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["run"] == RUN and data["mission_complete"] and not data["truncated"]
    assert sum(c["count"] for c in data["channels"] if c["message_encoding"] == "msgpack") == len(records)


def test_cli_info_of_a_truncated_log_says_so(mission, tmp_path):
    path, _ = mission
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    result = runner.invoke(bag_app, ["info", str(cut), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["truncated"] and "anything after it was lost" in data["truncation_note"]


@pytest.mark.parametrize("command", ["info", "play", "plot", "export"])
def test_cli_bad_files_are_one_line_and_exit_2(tmp_path, command):
    line = _one_line_error(runner.invoke(bag_app, [command, str(tmp_path / "missing.mcap")]))
    assert "no such file" in line and "missing.mcap" in line
    bogus = tmp_path / "bogus.mcap"
    bogus.write_bytes(b"PK\x03\x04 certainly not an mcap file")
    assert "not an MCAP file (bad magic)" in _one_line_error(runner.invoke(bag_app, [command, str(bogus)]))
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert "empty.mcap: not an MCAP file (it is empty)" in _one_line_error(runner.invoke(bag_app, [command, str(empty)]))


def test_cli_info_counts_what_does_not_decode_and_what_follows_the_footer(mission, tmp_path):
    path, _ = mission
    data = json.loads(runner.invoke(bag_app, ["info", str(path), "--json"]).stdout)
    assert data["undecodable"] == {f"fleet/{RUN}/usv/B/truth": 1} and data["trailing_bytes"] == 0
    appended = tmp_path / "appended.mcap"
    appended.write_bytes(path.read_bytes() + bytes(range(200)))
    result = runner.invoke(bag_app, ["info", str(appended)])
    assert result.exit_code == 0 and "200 after the footer: not part of the log" in result.stdout
    assert f"fleet/{RUN}/usv/B/truth ×1" in result.stdout
    data = json.loads(runner.invoke(bag_app, ["info", str(appended), "--json"]).stdout)
    assert data["trailing_bytes"] == 200 and not data["truncated"]


def test_cli_play_bad_arguments_are_one_line_and_exit_2(mission):
    path, _ = mission
    assert "--rate" in _one_line_error(runner.invoke(bag_app, ["play", str(path), "--rate", "-1"]))
    assert "--topic" in _one_line_error(runner.invoke(bag_app, ["play", str(path), "--topic", "a//b"]))
    assert "no recorded message" in _one_line_error(
        runner.invoke(bag_app, ["play", str(path), "--topic", "fleet/*/usv/Z/**"]))
    assert "Zenoh" in _one_line_error(runner.invoke(bag_app, ["play", str(path), "--connect", "bogus/endpoint"]))


@pytest.mark.slow  # every figure of the mission's log, and its export
def test_cli_export_and_plot(mission, tmp_path):
    path, _ = mission
    result = runner.invoke(bag_app, ["export", str(path), "--out", str(tmp_path / "csv")])
    assert result.exit_code == 0, result.output
    assert (tmp_path / "csv" / "truth_A.csv").is_file() and "truth_A.csv" in result.stdout
    result = runner.invoke(bag_app, ["plot", str(path)])  # default: next to the log
    assert result.exit_code == 0, result.output
    assert (path.parent / "mission-plots" / "trajectories.png").is_file()


@pytest.mark.parametrize("command", ["export", "plot"])
def test_cli_export_and_plot_into_an_existing_file_are_one_line_and_exit_2(mission, tmp_path, command):
    path, _ = mission
    taken = tmp_path / "taken"
    taken.write_text("a file, not a folder")
    line = _one_line_error(runner.invoke(bag_app, [command, str(path), "--out", str(taken)]))
    assert line == f"error: {taken}: exists and is not a folder"
    assert taken.read_text() == "a file, not a folder"


@pytest.mark.slow
def test_cli_play_onto_zenoh(mission):
    path, records = mission
    endpoint = loopback_endpoint(free_port())
    expected = [(k, p) for k, p, _ in records if k.endswith("/truth")]
    collector = Collector(len(expected))
    metadata = set()  # (encoding, source zid) of every sample: the player's own, with the key's schema
    with open_session(ZenohSettings(listen=(endpoint,))) as listener:
        subscriber = listener.declare_subscriber(f"fleet/{RUN}/usv/*/truth", collector)
        labels = listener.declare_subscriber(f"fleet/{RUN}/usv/*/truth", lambda s: metadata.add(
            (str(s.encoding), s.source_info and str(s.source_info.source_id.zid))))
        result = runner.invoke(bag_app, ["play", str(path), "--rate", "0", "--connect", endpoint,
                                         "--topic", "fleet/*/usv/*/truth", "--wait", str(RECEIVE_TIMEOUT_S)])
        assert result.exit_code == 0, result.output
        assert collector.done.wait(RECEIVE_TIMEOUT_S), f"received {len(collector.samples)} of {len(expected)}"
        subscriber.undeclare()
        labels.undeclare()
        own_zid = str(listener.zid())
    assert collector.samples == expected
    ((encoding, zid),) = metadata
    assert encoding == "application/msgpack;fleet.Truth" and zid is not None and zid != own_zid
    assert f"replayed {len(expected)} messages" in result.stderr


def test_cli_help_texts():
    result = runner.invoke(bag_app, ["--help"])
    assert result.exit_code == 0 and all(c in result.stdout for c in ("info", "play", "plot", "export"))
    result = runner.invoke(bag_app, ["play", "--help"])
    for option in ("--rate", "--loop", "--start", "--topic", "--connect", "--listen"):
        assert option in result.stdout


def test_cli_play_ctrl_c_is_one_line_and_closes_the_session(mission, monkeypatch):
    path, _ = mission
    closed = []
    real_open = open_session

    def tracking_open(settings):
        session = real_open(settings)
        closed.append(session)
        return session

    def interrupted_play(contents, put, progress, **kwargs):
        for i in range(3):
            progress(i + 1, 10)
        raise KeyboardInterrupt

    monkeypatch.setattr("fleet.cli.bag.open_session", tracking_open)
    monkeypatch.setattr("fleet.logs.play", interrupted_play)
    endpoint = loopback_endpoint(free_port())
    result = runner.invoke(bag_app, ["play", str(path), "--listen", endpoint, "--wait", "0"])
    assert result.exit_code == 130, result.output
    assert result.stderr.strip().splitlines()[-1] == "interrupted after 3 messages"  # below the progress bar
    assert closed and closed[0].is_closed()


def test_cli_info_shows_the_chunk_compression_and_what_was_excluded(tmp_path):
    path = write_log(tmp_path / "x.mcap", mission_records(ticks=20), compression="lz4",
                          exclude=["/viz/**", "**/obs"])
    result = runner.invoke(bag_app, ["info", str(path)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    rows = {line.split("  ")[0]: line.split("  ", 1)[1].strip() for line in result.stdout.splitlines()
            if line.startswith(("compression ", "excluded "))}
    chunks = read_log(path).chunk_compression["lz4"]
    assert rows == {"compression": f"lz4 ({chunks} chunks)",
                    "excluded": "/viz/**, **/obs: channels matching were not recorded"}
    result = runner.invoke(bag_app, ["info", str(path), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["chunk_compression"] == {"lz4": chunks}
    assert data["recording"] == {"compression": "lz4", "exclude": ["/viz/**", "**/obs"]}
    topics = {c["topic"] for c in data["channels"]}
    assert not any(t.startswith("/viz/") or t.endswith("/obs") for t in topics)
    assert {f"fleet/{RUN}/clock", f"fleet/{RUN}/usv/A/truth", f"fleet/{RUN}/usv/A/cmd"} <= topics


def test_cli_info_of_a_log_without_a_recording_record_says_it_cannot_tell(tmp_path):
    """A log written before the recording record existed: what was excluded is unknown, not 'nothing'."""
    path = tmp_path / "old.mcap"
    with open(path, "wb") as f:
        writer = Writer(f, compression=CompressionType.NONE)
        writer.start(profile="", library="an older recorder")
        writer.add_metadata(SCENARIO_METADATA, {"run": RUN, "name": "synthetic-mission", "toml": MISSION_TOML})
        channel = writer.register_channel(Keys(RUN).clock, "msgpack", 0)
        writer.add_message(channel, 0, encode(Clock(tick=0, t=0.0, mode="lockstep")), 0, 1)
        writer.finish()
    result = runner.invoke(bag_app, ["info", str(path)], env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert "not said (the log has no recording record)" in result.stdout
    assert "none (1 chunk)" in result.stdout
    data = json.loads(runner.invoke(bag_app, ["info", str(path), "--json"]).stdout)
    assert data["recording"] is None and data["chunk_compression"] == {"none": 1}


@pytest.mark.slow  # a real `fleet run`: the world and one agent process over Zenoh
def test_fleet_run_records_with_the_exclude_patterns_and_compression_given(tmp_path):
    text = builtin_text("paper-docking-mismatch").replace("[sim]\nt_max = 300.0", "[sim]\nt_max = 4.0")
    scenario = tmp_path / "short.toml"
    scenario.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "fleet", "run", str(scenario), "--json", "--port", str(free_port()),
                           "--runs", str(tmp_path), "--run", "options", "--exclude", "/viz/**",
                           "--compression", "lz4"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr  # 4 s is too short to dock: the goal is not met, the log is whole
    assert "not recording /viz/**" in proc.stderr
    assert json.loads(proc.stdout)["log_complete"]
    result = runner.invoke(bag_app, ["info", str(tmp_path / "options.mcap"), "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.stdout)
    assert data["recording"] == {"compression": "lz4", "exclude": ["/viz/**"]}
    assert list(data["chunk_compression"]) == ["lz4"] and data["chunk_compression"]["lz4"] > 0
    topics = {c["topic"] for c in data["channels"]}
    assert not any(t.startswith("/viz/") for t in topics)
    assert {"fleet/options/clock", "fleet/options/usv/A/truth", "fleet/options/usv/A/status"} <= topics
    assert data["events"]["run_finished"] == 1


@pytest.mark.slow  # real `fleet run`s: the world and one agent process over Zenoh
@pytest.mark.parametrize("viz_hz, every, recorded", [("0", 1, "every message"), ("2.5", 2, "2.5")])
def test_fleet_run_draws_the_logs_hulls_at_the_rate_given_and_records_every_truth(tmp_path, viz_hz, every, recorded):
    from fleet.logs import read_log
    from fleet.protocol import RECORDING_METADATA
    from world import foxglove

    text = builtin_text("paper-docking-mismatch").replace("[sim]\nt_max = 300.0", "[sim]\nt_max = 4.0")
    scenario = tmp_path / "short.toml"
    scenario.write_text(text)
    proc = subprocess.run([sys.executable, "-m", "fleet", "run", str(scenario), "--json", "--port", str(free_port()),
                           "--runs", str(tmp_path), "--run", "viz", "--viz-hz", viz_hz],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1, proc.stderr  # 4 s is too short to dock
    contents = read_log(tmp_path / "viz.mcap")
    truths = [m for m in contents.messages if m.topic == "fleet/viz/usv/A/truth"]
    hulls = [m for m in contents.messages if m.topic == foxglove.hull_topic("A")]
    assert len(truths) >= 20
    assert [m.log_time_ns for m in hulls] == [m.log_time_ns for m in truths[::every]]
    assert contents.metadata[RECORDING_METADATA]["viz_hz"] == recorded

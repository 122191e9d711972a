"""The world's MCAP recorder: round trip, Foxglove channels, flushing, truncated logs.

Logs are built from protocol messages (``encode``) by tests/logs.py, so no world needs to run.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
from collections import defaultdict
from pathlib import Path

import jsonschema
import pytest
from mcap.reader import make_reader

from world import foxglove
from fleet.logs import LogError, log_info, read_log
from fleet.protocol import (
    COMPRESSIONS, RECORDING_METADATA,
    Clock, Cmd, Event, Keys, Obs, ProtocolError, Status, Truth, decode, encode, json_schema, parse_key,
)
from fleet.protocol import schema_name
from fleet.scenario import parse_scenario
from world.recorder import Recorder
from tests.logs import DOCK_TOML, MISSION_TOML, NS, OBSTACLES_TOML, RUN, T, Record, mission_records, write_log


def wire(records_or_contents: object) -> list[tuple[str, bytes, int]]:
    """(topic, payload, log time) of the msgpack channels of a LogContents."""
    return [(m.topic, m.data, m.log_time_ns) for m in records_or_contents.messages  # type: ignore[attr-defined]
            if m.message_encoding == "msgpack"]


@pytest.fixture
def mission_log(tmp_path: Path) -> tuple[Path, list[Record]]:
    records = mission_records()
    return write_log(tmp_path / "mission.mcap", records), records


# -- round trip ------------------------------------------------------------------------------


def test_round_trip_every_message_with_channel_schema_encoding_and_time(mission_log):
    path, records = mission_log
    contents = read_log(path)
    assert not contents.truncated and contents.damage is None
    assert wire(contents) == records
    sequences: dict[str, list[int]] = defaultdict(list)
    for m in contents.messages:
        assert m.publish_time_ns == m.log_time_ns
        sequences[m.topic].append(m.sequence)
        info = parse_key(m.topic)
        if m.message_encoding == "json":
            assert m.topic.startswith("/viz/") and m.schema_name.startswith("foxglove.")
        elif info is None:
            assert m.message_encoding == "msgpack" and m.schema_name == ""
        else:
            assert m.message_encoding == "msgpack" and m.schema_name == schema_name(info.msg_type)
    assert all(seq == list(range(1, len(seq) + 1)) for seq in sequences.values())
    for msg_type in (Clock, Obs, Cmd, Status, Truth, Event):
        encoding, data = contents.schemas[schema_name(msg_type)]
        assert encoding == "jsonschema" and json.loads(data) == json_schema(msg_type)
    assert contents.metadata["scenario"] == {"run": RUN, "name": "synthetic-mission", "toml": MISSION_TOML}


def test_finished_log_has_summary_and_index_readable_by_mcap_seeking_reader(mission_log):
    path, records = mission_log
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None and summary.chunk_indexes
        topics = {c.id: c.topic for c in summary.channels.values()}
        key_space_count = sum(n for cid, n in summary.statistics.channel_message_counts.items()
                              if not topics[cid].startswith("/viz/"))
        assert key_space_count == len(records)
        got = [(ch.topic, msg.data, msg.log_time) for _, ch, msg in reader.iter_messages(log_time_order=False)
               if ch.message_encoding == "msgpack"]
    assert got == records


def test_key_outside_the_key_space_gets_a_schemaless_channel(mission_log):
    path, _ = mission_log
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    (channel,) = [c for c in summary.channels.values() if c.topic == f"fleet/{RUN}/debug/note"]
    assert channel.schema_id == 0 and channel.message_encoding == "msgpack"


def test_record_after_close_raises(tmp_path):
    recorder = Recorder(tmp_path / "x.mcap", RUN, MISSION_TOML, T)
    recorder.close()
    recorder.close()  # idempotent
    with pytest.raises(RuntimeError, match="closed"):
        recorder.record(Keys(RUN).clock, encode(Clock(tick=0, t=0.0, mode="lockstep")), 0)


# -- Foxglove channels -----------------------------------------------------------------------


def test_foxglove_schemas_are_valid_json_schemas_with_the_well_known_names():
    assert set(foxglove.SCHEMAS) == {"foxglove.SceneUpdate", "foxglove.FrameTransforms", "foxglove.Log",
                                     "foxglove.LaserScan"}
    for name, schema in foxglove.SCHEMAS.items():
        jsonschema.Draft7Validator.check_schema(schema)
        assert schema["title"] == name
    entity = foxglove.SCHEMAS["foxglove.SceneUpdate"]["properties"]["entities"]["items"]
    assert entity["required"] == ["timestamp", "frame_id", "id", "lifetime", "frame_locked", "metadata", "arrows",
                                  "cubes", "spheres", "cylinders", "lines", "triangles", "texts", "models"]
    assert foxglove.SCHEMAS["foxglove.LaserScan"]["required"] == [  # as published (schemas/jsonschema/LaserScan.json)
        "timestamp", "frame_id", "pose", "start_angle", "end_angle", "ranges", "intensities"]


def _viz(contents, topic):
    return [json.loads(m.data) for m in contents.messages if m.topic == topic]


def test_viz_channels_validate_against_the_foxglove_schemas(mission_log):
    path, records = mission_log
    contents = read_log(path)
    viz = [m for m in contents.messages if m.message_encoding == "json"]
    assert viz
    validators = {}
    for name in {m.schema_name for m in viz}:
        encoding, data = contents.schemas[name]
        assert encoding == "jsonschema" and json.loads(data) == foxglove.SCHEMAS[name]
        validators[name] = jsonschema.Draft7Validator(json.loads(data))
    for m in viz:
        validators[m.schema_name].validate(json.loads(m.data))

    valid_truths = sum(1 for k, p, _ in records if k.endswith("/truth") and p[:1] != b"\xc1")
    statuses = sum(1 for k, _, _ in records if k.endswith("/status"))
    events = sum(1 for k, _, _ in records if k.endswith("/events"))
    hulls = [m for m in viz if m.topic.endswith("/hull")]
    assert len(hulls) == valid_truths
    assert len(_viz(contents, foxglove.FRAMES_TOPIC)) == valid_truths
    assert sum(1 for m in viz if m.topic.endswith("/plan")) == statuses
    assert len(_viz(contents, foxglove.EVENTS_TOPIC)) == events
    assert _viz(contents, foxglove.DOCK_TOPIC) == []  # a mission has no fixed dock


def test_hull_box_size_pose_and_latched_colour(mission_log):
    path, _ = mission_log
    contents = read_log(path)
    c_hulls = _viz(contents, foxglove.hull_topic("C"))
    before, after = c_hulls[59]["entities"][0], c_hulls[60]["entities"][0]
    cube = before["cubes"][0]
    assert cube["size"] == {"x": 0.9, "y": 0.45, "z": 0.2}  # b × a × 0.2 of the default [model]
    assert before["frame_id"] == "world" and before["id"] == "usv_C"
    assert before["timestamp"] == {"sec": 11, "nsec": 800_000_000}
    assert cube["color"] != after["cubes"][0]["color"]  # latched from tick 60 on
    frames = [f["transforms"][0] for f in _viz(contents, foxglove.FRAMES_TOPIC)]
    assert {f["child_frame_id"] for f in frames} == {"usv_A", "usv_B", "usv_C", "usv_D"}
    q = frames[-1]["rotation"]
    assert math.isclose(q["z"] ** 2 + q["w"] ** 2, 1.0)


def test_event_log_levels(mission_log):
    path, _ = mission_log
    logs = _viz(read_log(path), foxglove.EVENTS_TOPIC)
    levels = {log["message"].split()[0].rstrip(":"): log["level"] for log in logs}
    assert levels["collision"] == foxglove.ERROR
    assert levels["near_miss"] == foxglove.WARNING
    assert levels["attempt_started"] == levels["latched"] == levels["mission_complete"] == foxglove.INFO


def test_fixed_dock_is_drawn_once_with_its_docking_line(tmp_path):
    records = [r for r in mission_records(ticks=5, vessels=("A",)) if "/usv/A/" in r[0]]
    contents = read_log(write_log(tmp_path / "dock.mcap", records, DOCK_TOML))
    (dock,) = _viz(contents, foxglove.DOCK_TOPIC)
    jsonschema.validate(dock, foxglove.SCHEMAS["foxglove.SceneUpdate"])
    line = dock["entities"][0]["lines"][0]["points"]
    # the paper's docking line: from the origin (0, 1) to the port (2, 0)
    assert [(p["x"], p["y"]) for p in line] == [pytest.approx((0.0, 1.0)), pytest.approx((2.0, 0.0))]


def test_obstacles_at_rest_are_drawn_once_and_the_moving_ones_and_the_scans_at_the_drawing_rate(tmp_path):
    keys, scan = Keys(RUN), {"angle_min": 0.0, "angle_step": 0.1, "range_max": 30.0, "ranges": [1.0, 2.0, 3.0, 30.0]}
    records = []
    for tick in range(11):  # 2 s of clocks and of vessel A's observations with its two scans
        t_ns, t = round(tick * T * NS), tick * T
        obs = Obs(tick=tick, t=t, nav=[0.0] * 6, neighbours=[], inbox=[], latched_to=None,
                  sensors={"range_scan": scan, "range_scan-2": scan | {"ranges": [float(tick)]}})
        records += [(keys.clock, encode(Clock(tick=tick, t=t, mode="lockstep")), t_ns),
                    (keys.obs("A"), encode(obs), t_ns)]
    contents = read_log(write_log(tmp_path / "obstacles.mcap", records, OBSTACLES_TOML, viz_hz=1.0))
    assert wire(contents) == records  # every observation recorded, as it came
    drawn = [(m.log_time_ns, json.loads(m.data)) for m in contents.messages if m.topic == foxglove.OBSTACLES_TOPIC]
    for _, update in drawn:
        jsonschema.validate(update, foxglove.SCHEMAS[foxglove.SCENE_UPDATE])
    (at_rest_ns, at_rest), *moving = drawn
    assert at_rest_ns == 0
    assert {e["id"] for e in at_rest["entities"]} == {"obstacle_buoy", "obstacle_pier", "obstacle_shore"}
    assert [t_ns for t_ns, _ in moving] == [0, NS, 2 * NS]  # the ferry, once a second of log time
    assert [u["entities"][0]["cylinders"][0]["pose"]["position"]["x"] for _, u in moving] == [-5.0, -4.0, -3.0]
    assert json.loads(contents.schemas[foxglove.LASER_SCAN][1]) == foxglove.SCHEMAS[foxglove.LASER_SCAN]
    first, second = (_viz(contents, foxglove.scan_topic("A", f"/{name}")) for name in ("range_scan", "range_scan-2"))
    assert [s["ranges"] for s in first] == [scan["ranges"]] * 3
    assert [s["ranges"] for s in second] == [[0.0], [5.0], [10.0]]  # ticks 0, 5 and 10
    assert first[1]["end_angle"] == pytest.approx(0.3) and first[1]["timestamp"] == {"sec": 1, "nsec": 0}


# -- flushing and kills ----------------------------------------------------------------------


def test_a_copy_taken_mid_run_holds_everything_up_to_one_flush_period_before(tmp_path):
    records = mission_records(ticks=60)
    path = tmp_path / "live.mcap"
    recorder = Recorder(path, RUN, MISSION_TOML, T, flush_every_s=1.0)
    checked = 0
    for i, (key, payload, t_ns) in enumerate(records):
        recorder.record(key, payload, t_ns)
        if i % 97 == 0 and t_ns > 0:
            copy = tmp_path / f"copy{i}.mcap"
            shutil.copyfile(path, copy)  # what a kill right now would leave on disk
            contents = read_log(copy)
            assert contents.truncated
            assert contents.last_complete_ns is not None and contents.last_complete_ns > t_ns - 1 * NS
            assert wire(contents) == records[: len(wire(contents))]  # a prefix, nothing garbled
            assert all(r in wire(contents) for r in records[: i + 1] if r[2] <= t_ns - 1 * NS)
            checked += 1
    recorder.close()
    assert checked > 5


@pytest.mark.slow  # a subprocess killed with SIGKILL
def test_sigkill_loses_at_most_one_flush_period(tmp_path):
    path = tmp_path / "killed.mcap"
    script = textwrap.dedent(f"""
        import os, signal, sys
        sys.path.insert(0, {str(Path(__file__).resolve().parents[1])!r})
        from pathlib import Path
        from tests.logs import MISSION_TOML, RUN, T, mission_records
        from world.recorder import Recorder
        records = mission_records(ticks=50)
        recorder = Recorder(Path({str(path)!r}), RUN, MISSION_TOML, T, flush_every_s=1.0)
        for key, payload, t_ns in records:
            recorder.record(key, payload, t_ns)
        print(records[-1][2], flush=True)
        os.kill(os.getpid(), signal.SIGKILL)
        """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert proc.returncode == -signal.SIGKILL, proc.stderr
    last_recorded_ns = int(proc.stdout)
    info = log_info(path)
    assert info.truncated and info.run == RUN and info.scenario_name == "synthetic-mission"
    assert info.end_s is not None and info.end_s > last_recorded_ns / NS - 1.0
    assert "anything after it was lost" in info.truncation_note


@pytest.mark.parametrize("size", [0, 3, 0.001, 0.01, 0.1, 0.33, 0.5, 0.77, 0.99])
def test_truncated_log_info_does_not_crash_and_says_truncated(mission_log, tmp_path, size):
    path, records = mission_log
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: size if isinstance(size, int) else int(len(data) * size)])
    if size == 0:  # nothing of a log at all
        with pytest.raises(LogError, match=r"cut\.mcap: not an MCAP file \(it is empty\)$"):
            log_info(cut)
        return
    info = log_info(cut)
    assert info.truncated and info.truncation_note
    assert info.message_count <= len(records) * 2
    if info.message_count:
        assert f"t = {info.end_s:.3f} s" in info.truncation_note


def test_truncation_keeps_more_as_the_cut_moves_later(mission_log, tmp_path):
    path, _ = mission_log
    data = path.read_bytes()
    counts = []
    for end in (len(data) // 4, len(data) // 2, len(data) - 200, len(data) - 1):
        cut = tmp_path / f"cut{end}.mcap"
        cut.write_bytes(data[:end])
        counts.append(log_info(cut).message_count)
    assert counts == sorted(counts) and counts[0] > 0
    assert not log_info(path).truncated


def test_a_file_that_is_not_mcap_is_a_clear_error(tmp_path):
    bogus = tmp_path / "bogus.mcap"
    bogus.write_text("hello, this is not a log\n")
    with pytest.raises(LogError, match="not an MCAP file"):
        read_log(bogus)
    with pytest.raises(LogError, match="no such file"):
        read_log(tmp_path / "missing.mcap")
    os.mkdir(tmp_path / "dir.mcap")
    with pytest.raises(LogError, match="not a file"):
        read_log(tmp_path / "dir.mcap")


@pytest.fixture
def tiny_disk(tmp_path):
    """A 192 kB tmpfs: the log fills it within a few simulated seconds (needs root, as CI runs)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=192k", "tmpfs", str(mount)], check=True)
    try:
        yield mount
    finally:
        subprocess.run(["umount", str(mount)], check=True)


@pytest.mark.slow  # mounts a file system
def test_a_full_disk_ends_the_run_with_one_line_and_a_readable_log(tiny_disk):
    from fleet.bus import MemoryBus
    from fleet.scenario import builtin_text, load_scenario
    from vessel_agent.node import AgentNode
    from world.node import AllPresent, WorldNode
    from world.recorder import RecorderError

    sc = load_scenario("paper-docking-mismatch")
    path = tiny_disk / "full.mcap"
    bus = MemoryBus()
    with Recorder(path, "full", builtin_text("paper-docking-mismatch"), sc.sim.dt_control) as rec:
        world = WorldNode(bus.session(), sc, "full", AllPresent({"A"}), rec)
        AgentNode.of(bus.session(), sc, "full", "A", synchronous=True)
        with pytest.raises(RecorderError) as failure:
            world.run()
    message = str(failure.value)
    assert "\n" not in message and "No space left on device" in message and "readable up to t =" in message
    log = read_log(path)
    assert log.truncated and log.last_complete_ns > 0  # everything up to the last flush is there
    assert any(m.topic.endswith("/truth") for m in log.messages)


# -- what is recorded: --exclude and --compression -------------------------------------------


@pytest.fixture
def drawn(monkeypatch) -> list[type]:
    """The type of every message the recorder draws (foxglove.derive calls), in order."""
    calls: list[type] = []
    derive = foxglove.derive

    def counting(spec, vessel, msg):
        calls.append(type(msg))
        return derive(spec, vessel, msg)

    monkeypatch.setattr(foxglove, "derive", counting)
    return calls


@pytest.mark.parametrize("pattern, topic, matches", [
    ("fleet/*/usv/*/status", f"fleet/{RUN}/usv/A/status", True),
    ("fleet/*/usv/*/status", f"fleet/{RUN}/usv/A/truth", False),
    ("**/truth", f"fleet/{RUN}/usv/B/truth", True),
    ("**", f"fleet/{RUN}/clock", True),
    ("**", "/viz/frames", False),  # a wire pattern never matches a /viz topic ...
    ("**/plan", "/viz/usv/A/plan", False),
    ("/**", "/viz/frames", True),  # ... and a /-pattern never matches a wire key
    ("/**", f"fleet/{RUN}/clock", False),
    ("/viz/**", "/viz/usv/A/hull", True),
    ("/viz/usv/*/plan", "/viz/usv/A/plan", True),
    ("/viz/usv/*/plan", "/viz/usv/A/hull", False),
    ("/*/events", "/viz/events", True),
])
def test_the_exclude_rule_matches_wire_keys_and_viz_topics_apart(pattern, topic, matches):
    from fleet.bus import topic_matcher

    assert topic_matcher([pattern])(topic) is matches
    assert topic_matcher([])(topic) is False


def test_excluded_wire_keys_are_not_recorded_and_everything_else_is(tmp_path):
    records = mission_records(ticks=20)
    exclude = ["fleet/*/usv/*/obs", "**/debug/**"]
    contents = read_log(write_log(tmp_path / "x.mcap", records, exclude=exclude))
    kept = [r for r in records if not r[0].endswith("/obs") and "/debug/" not in r[0]]
    assert len(kept) < len(records)
    assert wire(contents) == kept
    assert not any(c.topic.endswith("/obs") or "/debug/" in c.topic for c in contents.channels)
    sequences = defaultdict(list)
    for m in contents.messages:
        sequences[m.topic].append(m.sequence)
    assert all(seq == list(range(1, len(seq) + 1)) for seq in sequences.values())  # no gaps


def test_an_excluded_key_is_still_drawn(tmp_path):
    records = mission_records(ticks=20)
    contents = read_log(write_log(tmp_path / "x.mcap", records, exclude=["**/truth"]))
    assert not any(c.topic.endswith("/truth") for c in contents.channels)
    valid_truths = sum(1 for k, p, _ in records if k.endswith("/truth") and p[:1] != b"\xc1")
    assert len([m for m in contents.messages if m.topic.endswith("/hull")]) == valid_truths


def test_excluded_viz_channels_are_neither_written_nor_drawn(tmp_path, drawn):
    records = [r for r in mission_records(ticks=20, vessels=("A",)) if "/usv/A/" in r[0] or "/usv/" not in r[0]]
    contents = read_log(write_log(tmp_path / "x.mcap", records, DOCK_TOML, exclude=["/viz/**"]))
    assert drawn == []
    assert not any(c.topic.startswith("/viz/") for c in contents.channels)  # the fixed dock neither
    assert wire(contents) == records
    assert not any(name.startswith("foxglove.") for name in contents.schemas)


def test_excluding_one_viz_channel_keeps_the_others_and_draws_only_what_they_need(tmp_path, drawn):
    records = mission_records(ticks=20)
    contents = read_log(write_log(tmp_path / "x.mcap", records, exclude=["/viz/usv/*/plan"]))
    topics = {c.topic for c in contents.channels}
    assert not any(t.endswith("/plan") for t in topics)
    assert {foxglove.hull_topic("A"), foxglove.FRAMES_TOPIC, foxglove.EVENTS_TOPIC} <= topics
    assert Status not in drawn and Truth in drawn and Event in drawn
    assert wire(contents) == records


def test_derive_draws_only_onto_the_topics_the_recorder_checks_before_drawing():
    scene = foxglove.SceneSpec.of(parse_scenario(MISSION_TOML, "test"))
    checked = 0
    for key, payload, _ in mission_records(ticks=5):
        info = parse_key(key)
        if info is None:
            continue
        try:
            msg = decode(payload, info.msg_type)
        except ProtocolError:
            continue
        drawn_topics = {viz.topic for viz in foxglove.derive(scene, info.vessel, msg)}
        assert drawn_topics <= set(foxglove.derived_topics(scene, info.msg_type, info.vessel)), key
        checked += bool(drawn_topics)
    assert checked > 0


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_each_compression_reads_back_the_same_messages(tmp_path, compression):
    records = mission_records(ticks=30)
    reference = read_log(write_log(tmp_path / "default.mcap", records))
    contents = read_log(write_log(tmp_path / f"{compression}.mcap", records, compression=compression))
    assert not contents.truncated
    assert contents.messages == reference.messages  # whole records: topic, encoding, schema, times, data
    assert contents.channels == reference.channels and contents.schemas == reference.schemas
    (used,) = contents.chunk_compression
    assert used == compression and contents.chunk_compression[used] == reference.chunk_compression["zstd"] > 1
    with open(tmp_path / f"{compression}.mcap", "rb") as f:  # the independent seeking reader agrees
        got = [(ch.topic, msg.data, msg.log_time) for _, ch, msg in make_reader(f).iter_messages(log_time_order=False)]
    assert got == [(m.topic, m.data, m.log_time_ns) for m in contents.messages]


@pytest.mark.parametrize("compression", COMPRESSIONS)
def test_a_damaged_chunk_of_any_compression_ends_the_reading_there(tmp_path, compression):
    path = write_log(tmp_path / "x.mcap", mission_records(ticks=30), compression=compression)
    full = read_log(path)
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    middle = chunks[len(chunks) // 2]
    data = bytearray(path.read_bytes())
    at = middle.chunk_start_offset + middle.chunk_length - 40  # inside the chunk's records
    data[at:at + 8] = bytes(b ^ 0xFF for b in data[at:at + 8])
    damaged = tmp_path / "damaged.mcap"
    damaged.write_bytes(bytes(data))
    contents = read_log(damaged)
    assert contents.truncated and contents.damage.startswith("damaged data after the last complete record")
    assert 0 < len(contents.messages) < len(full.messages)
    assert contents.messages == full.messages[: len(contents.messages)]


def test_the_recording_record_says_how_the_log_was_written(tmp_path):
    exclude = ["/viz/**", "fleet/*/usv/*/obs"]
    path = write_log(tmp_path / "x.mcap", mission_records(ticks=5), exclude=exclude, compression="lz4", viz_hz=1.0)
    contents = read_log(path)
    assert contents.metadata[RECORDING_METADATA] == {"compression": "lz4", "exclude": json.dumps(exclude),
                                                     "viz_hz": "1"}
    info = log_info(path)
    assert (info.recorded_compression, info.excluded) == ("lz4", exclude)
    assert info.to_dict()["recording"] == {"compression": "lz4", "exclude": exclude}
    assert list(info.chunk_compression) == ["lz4"]
    default = read_log(write_log(tmp_path / "default.mcap", mission_records(ticks=5)))
    assert default.metadata[RECORDING_METADATA] == {"compression": "zstd", "exclude": "[]", "viz_hz": "every message"}


@pytest.mark.parametrize("pattern", ["fleet//x", "**/a*", "/", "", "/viz/us?", "fleet/#", "//viz/**"])
def test_a_bad_pattern_is_refused_before_the_log_is_created(tmp_path, pattern):
    with pytest.raises(ValueError, match="not a valid key expression"):
        Recorder(tmp_path / "x.mcap", RUN, MISSION_TOML, T, exclude=["/viz/**", pattern])
    assert not (tmp_path / "x.mcap").exists()


def test_a_bad_compression_or_a_lone_string_is_refused_before_the_log_is_created(tmp_path):
    with pytest.raises(ValueError, match="compression 'bz2': expected one of zstd, lz4, none"):
        Recorder(tmp_path / "x.mcap", RUN, MISSION_TOML, T, compression="bz2")
    with pytest.raises(TypeError, match="sequence of patterns"):
        Recorder(tmp_path / "x.mcap", RUN, MISSION_TOML, T, exclude="/viz/**")
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize("viz_hz, every", [(1.0, 5), (2.5, 2), (5.0, 1), (None, 1)])
def test_hulls_frames_and_plans_are_drawn_at_their_rate_and_every_message_is_recorded(tmp_path, viz_hz, every):
    records = mission_records(ticks=40)
    contents = read_log(write_log(tmp_path / "x.mcap", records, viz_hz=viz_hz))
    assert wire(contents) == records  # the wire channels keep every tick
    ticks = {n for n in range(40) if n % every == 0}
    drawn_b = [m.log_time_ns // round(T * 1e9) for m in contents.messages if m.topic == foxglove.hull_topic("B")]
    # B's truth of tick 20 is not msgpack: drawn from the next good one, and from there at the rate
    assert drawn_b == sorted(n for n in ticks if n != 20) if 20 % every else \
        sorted({n for n in ticks if n < 20} | {21} | {n for n in range(21, 40) if (n - 21) % every == 0})
    plans_a = [m.log_time_ns for m in contents.messages if m.topic == foxglove.plan_topic("A")]
    assert plans_a == [n * round(T * 1e9) for n in sorted(ticks)]
    events = sum(1 for k, _, _ in records if k.endswith("/events"))
    assert len(_viz(contents, foxglove.EVENTS_TOPIC)) == events  # every event is drawn


def test_a_viz_rate_must_be_positive(tmp_path):
    with pytest.raises(ValueError, match="viz_hz"):
        Recorder(tmp_path / "x.mcap", RUN, MISSION_TOML, T, viz_hz=0.0)

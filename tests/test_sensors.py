"""Sensors (fleet/sensor.py, fleet/sensors.py, world/sensors.py, world/raycast.py): found like brains and
disturbances, each with its own stream and its own part of the observation, decoded into its reading;
the obstacles and range_scan built-ins against their geometry; what a bad or failing sensor does."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from fleet.brain import BrainContext, obstacle_points_W, readings
from fleet.geometry import Pose, hull_corners
from fleet.logs.outcome import summarise
from fleet.protocol import Event, Obs, ProtocolError, decode, encode_obs, obs_decoder
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import builtin_text, parse_scenario
from fleet.model import VesselParams, wrap_angles
from fleet.sensor import ObstaclesReading, RangeScanReading, SensorContext
from fleet.sensors import sensors_of
from tests.brains import write_module
from tests.logs import log_messages
from world import raycast
from world.core import World
from world.nearby import GRID_FROM, candidate_pairs
from world.sensors import Neighbours, NeighboursParams

HEAD = 'name = "eyes"\nbrain = "pid"\n[sim]\nt_max = 2.0\n'
TWO = HEAD + '[[vessel]]\nid = "A"\npose = [0.0, 0.0, 0.0]\n[[vessel]]\nid = "B"\npose = [0.0, 4.0, 0.0]\n'
BUOY = '[[obstacle]]\nid = "buoy"\nkind = "circle"\ncentre = [5.0, 0.0]\nradius = 0.5\n'
PIER = '[[obstacle]]\nid = "pier"\nkind = "polygon"\npoints = [[3.0, 6.0], [8.0, 6.0], [8.0, 7.0], [3.0, 7.0]]\n'
EYES = '[[sensor]]\nkind = "neighbours"\n[[sensor]]\nkind = "obstacles"\n[[sensor]]\nkind = "range_scan"\nbeams = 8\n'


def payloads(text: str, ticks: int = 4) -> list[dict[str, bytes]]:
    """Every vessel's observation bytes over ``ticks`` periods of a world with the thrusters off."""
    w, out = World(parse_scenario(text)), []
    for _ in range(ticks):
        out.append(dict(w.observation_payloads()))
        w.step({v: None for v in w.vessels})
    return out


# -- finding sensors --------------------------------------------------------------------------------
def test_the_built_in_sensors_are_listed_with_their_parameters_and_readings(_fleet):
    listed = json.loads(_fleet("sensors", "--json").stdout)
    assert listed["errors"] == []
    found = {s["name"]: s for s in listed["sensors"]}
    assert set(found) >= {"neighbours", "obstacles", "range_scan"}
    assert found["range_scan"]["reading"] == ["angle_min: float", "angle_step: float", "range_max: float",
                                              "ranges: list[float]"]
    assert found["obstacles"]["reading"] == ["seen: list[ObstacleSeen]"]
    assert {p["name"]: p["default"] for p in found["range_scan"]["params"]}["beams"] == 180


def test_without_sensor_tables_a_vessel_senses_its_neighbours_as_sensing_says_byte_for_byte():
    noisy = TWO + '[sensing]\nrange = 5.0\nnoise_position = 0.05\nnoise_heading = 0.01\n'
    same = noisy + '[[sensor]]\nkind = "neighbours"\n'
    assert payloads(noisy) == payloads(same)  # the default is that table, its stream and its bytes
    assert payloads(noisy)[1] != payloads(TWO)[1]  # the noise is drawn
    assert b"sensors" not in payloads(noisy)[0]["A"]  # no part of its own: the paper's observation
    own = TWO + '[[sensor]]\nkind = "neighbours"\nrange = 3.0\n'  # the table's own range over [sensing]'s
    assert decode(payloads(own)[0]["A"], Obs).neighbours == []


@pytest.mark.parametrize("table, message", [
    ('kind = "sonar"', "error: unknown sensor 'sonar': registered are neighbours, obstacles, range_scan"),
    ('kind = "range_scan"\nbeams = 0', "error: sensor 'range_scan': sensor[0].beams: Input should be greater than 0"),
    ('kind = "range_scan"\nfov = 7.0', "error: sensor 'range_scan': sensor[0].fov: Input should be less than or equal"),
    ('kind = "range_scan"\nrange_max = -1.0', "error: sensor 'range_scan': sensor[0].range_max: Input should be greater"),
    ('kind = "obstacles"\nnoise_position = -0.1', "error: sensor 'obstacles': sensor[0].noise_position: Input should"),
    ('kind = "range_scan"\nbeams = 8000', "error: sensor 'range_scan': its readings could reach 72136 bytes an "
                                          "observation, over the wire's cap of 65536 (fewer beams, or a sensor less)"),
    ('kind = "absent:Eye"', "error: sensor 'absent:Eye': cannot import absent: ModuleNotFoundError"),
    ('kind = "neighbours"\n[[sensor]]\nkind = "neighbours"\nname = "more"', "error: sensor 'neighbours': given twice"),
])
def test_a_bad_sensor_is_one_line_exit_2_before_anything_starts(_fleet, tmp_path, table, message):
    (tmp_path / "eyes.toml").write_text(TWO + f"[[sensor]]\n{table}\n")
    proc = _fleet("run", "eyes.toml", "--runs", "runs", cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.startswith(message) and proc.stderr.count("\n") == 1, proc.stderr
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").iterdir())


# -- what the built-ins see ---------------------------------------------------------------------------
def test_the_obstacles_sensor_gives_each_obstacle_in_the_body_frame_nearest_first():
    sc = parse_scenario(TWO.replace("pose = [0.0, 0.0, 0.0]", f"pose = [0.0, 0.0, {math.pi / 2}]") + BUOY + PIER
                        + '[[sensor]]\nkind = "obstacles"\nrange = 7.0\n')
    seen = World(sc).observations()["A"].sensors["obstacles"]["seen"]
    buoy, pier = seen  # A heads north: the buoy 5 m east is 5 m to starboard; the pier's corner (3, 6) ahead
    assert (buoy["id"], buoy["radius"], buoy["edge"]) == ("buoy", 0.5, 0.0)
    assert (buoy["dx"], buoy["dy"], buoy["distance"]) == pytest.approx((0.0, -5.0, 4.5))
    assert pier["id"] == "pier" and (pier["dx"], pier["dy"]) == pytest.approx((6.0, -3.0))
    assert pier["distance"] == pytest.approx(math.hypot(3.0, 6.0))
    assert World(sc).observations()["B"].sensors["obstacles"]["seen"][0]["id"] == "pier"  # 2 m from B
    far = parse_scenario(TWO + BUOY + PIER + '[[sensor]]\nkind = "obstacles"\nrange = 4.0\n')
    assert World(far).observations()["A"].sensors["obstacles"]["seen"] == []  # beyond its range


def test_the_scan_reads_the_first_return_of_each_beam_off_buoys_piers_and_hulls():
    sc = parse_scenario(TWO + BUOY + PIER + EYES)
    scan = World(sc).observations()["A"].sensors["range_scan"]
    assert (scan["angle_min"], scan["angle_step"], scan["range_max"]) == pytest.approx((-math.pi, math.pi / 4, 30.0))
    width = sc.model.a  # B abeam to port: its hull's near side, half its width short of its centre
    assert scan["ranges"] == pytest.approx([30.0, 30.0, 30.0, 30.0, 4.5, 6 * math.sqrt(2), 4.0 - width / 2, 30.0])


def brute_scan(origins, headings, beams, fov, range_max, discs, segments, hulls):
    """Every beam against everything, one at a time: what world.raycast.scan must give."""
    phi0, step = raycast.bearings(beams, fov)
    out = np.full((len(origins), beams), range_max)
    for i, (o, psi) in enumerate(zip(origins, headings)):
        edges = [list(s) for s in segments]
        edges += [[*c[q], *(c[(q + 1) % 4] - c[q])] for j, c in enumerate(hulls) if j != i for q in range(4)]
        for k in range(beams):
            u = np.array([math.cos(psi + phi0 + k * step), math.sin(psi + phi0 + k * step)])
            for x, y, r in discs:
                c = np.array([x, y]) - o
                along, across = u @ c, u[0] * c[1] - u[1] * c[0]
                if along > 0 and r * r >= across * across:
                    out[i, k] = min(out[i, k], along - math.sqrt(r * r - across * across))
            for ax, ay, ex, ey in edges:
                w, d = np.array([ax, ay]) - o, u[0] * ey - u[1] * ex
                if d != 0:
                    t, s = (w[0] * ey - w[1] * ex) / d, (w[0] * u[1] - w[1] * u[0]) / d
                    if t >= 0 and 0 <= s <= 1:
                        out[i, k] = min(out[i, k], t)
    return out


@pytest.mark.parametrize("fov", [2 * math.pi, math.radians(120), math.radians(10)])
def test_the_vectorised_scan_is_every_beam_tested_against_everything(fov):
    rng = np.random.default_rng(3)
    origins, headings = rng.uniform(-10, 10, (6, 2)), rng.uniform(-3, 3, 6)
    discs = np.column_stack([rng.uniform(-15, 15, (8, 2)), rng.uniform(0.2, 1.5, 8)])
    discs = discs[np.min(np.hypot(*(discs[:, None, :2] - origins[None]).transpose(2, 0, 1)), axis=1) > discs[:, 2]]
    segments = np.column_stack([rng.uniform(-15, 15, (10, 2)), rng.uniform(-4, 4, (10, 2))])
    hulls = np.array([hull_corners(Pose(x, y, p), 1.2, 0.4) for (x, y), p in zip(origins, headings)])
    got = raycast.scan(origins, headings, 90, fov, 12.0, discs, segments, hulls)
    assert got.shape == (6, 90) and (got < 12.0).sum() > 50  # it sees things
    np.testing.assert_allclose(got, brute_scan(origins, headings, 90, fov, 12.0, discs, segments, hulls), atol=1e-9)


def test_a_shoreline_returns_the_beams_that_cross_it_out_to_the_scans_range():
    shore = '[[obstacle]]\nid = "shore"\nkind = "polyline"\npoints = [[-5.0, -3.0], [5.0, -3.0]]\nside = "right"\n'
    sc = parse_scenario(HEAD + '[task]\nkind = "station_keeping"\npose = [40.0, 0.0, 0.0]\n'
                        '[[vessel]]\nid = "A"\npose = [40.0, 0.0, 0.0]\n' + shore
                        + '[[sensor]]\nkind = "range_scan"\nbeams = 4\n')
    ranges = World(sc).observations()["A"].sensors["range_scan"]["ranges"]  # 35 m past the line's last point
    assert ranges == pytest.approx([30.0, 3.0, 30.0, 30.0])  # straight down (−π/2) it meets the land's edge


# -- the observation: its parts, decoded ------------------------------------------------------------
def test_an_agent_decodes_each_reading_into_its_struct_and_refuses_one_that_is_not(_fleet):
    sc = parse_scenario(TWO + BUOY + EYES + '[[sensor]]\nkind = "range_scan"\nbeams = 2\n')
    suite = sensors_of(sc)
    assert list(suite.readings()) == ["obstacles", "range_scan", "range_scan-2"]
    decode_obs = obs_decoder(suite.readings())
    obs = decode_obs(World(sc).observation_payloads()["A"])
    assert isinstance(obs.sensors.range_scan, RangeScanReading) and len(obs.sensors.range_scan_2.ranges) == 2
    assert obs.sensors.obstacles.seen[0].id == "buoy"
    bad = encode_obs(0, 0.0, [0.0] * 6, [], [], None, {"obstacles": {"seen": []}, "range_scan": {"ranges": "far"},
                                                       "range_scan-2": {}})
    with pytest.raises(ProtocolError, match="^obs.sensors: "):
        decode_obs(bad)
    nan = encode_obs(0, 0.0, [0.0] * 6, [], [], None, {"obstacles": {"seen": []}, "range_scan-2": {
        "angle_min": 0.0, "angle_step": 0.0, "range_max": 1.0, "ranges": [0.0, 0.0]}, "range_scan": {
        "angle_min": 0.0, "angle_step": 0.0, "range_max": 1.0, "ranges": [float("nan")]}})
    with pytest.raises(ProtocolError):
        decode_obs(nan)


def test_a_brain_reads_its_sensors_and_sees_the_obstacles_nearest_points_in_W():
    sc = parse_scenario(TWO + BUOY + PIER + '[[sensor]]\nkind = "obstacles"\nname = "eyes"\n')
    suite = sensors_of(sc)
    ctx = BrainContext(vessel="A", params=None, model=sc.model.params(), dt=0.2, fleet=("A", "B"),
                       sensors=suite.specs())
    for obs in (World(sc).observations()["A"], obs_decoder(suite.readings())(World(sc).observation_payloads()["A"])):
        (reading,) = readings(obs, ctx, ObstaclesReading)  # as a map decoded by Obs, or as the agent's struct
        assert [o.id for o in reading.seen] == ["buoy", "pier"]
        np.testing.assert_allclose(obstacle_points_W(obs, ctx), [[4.5, 0.0], [3.0, 6.0]], atol=1e-12)


# -- a sensor of one's own, and one that fails --------------------------------------------------------
COMPASS = """
    import msgspec
    import numpy as np
    from fleet.sensor import Sensor, SensorParams

    class CompassParams(SensorParams):
        noise: float = 0.1
        fail_at: float = 1e9

    class Heading(msgspec.Struct, frozen=True):
        psi: float

    class Compass(Sensor):
        '''A compass with noise of its own.'''

        Params = CompassParams
        Reading = Heading

        def sense(self, t, states, obstacles):
            if t >= self.ctx.params.fail_at:
                raise ZeroDivisionError("the needle spun")
            return [{"psi": float(p)} for p in states[:, 2] + self.ctx.params.noise * self.ctx.rng.standard_normal(len(states))]
    """


def test_a_sensor_of_ones_own_has_its_own_stream_and_part(tmp_path):
    write_module(tmp_path, "eyecompass", COMPASS)
    text = TWO + '[[sensor]]\nkind = "neighbours"\n[[sensor]]\nkind = "eyecompass:Compass"\nname = "compass"\n'
    sc = parse_scenario(text)
    first = World(sc, sensors=sensors_of(sc, tmp_path)).observations()
    with_more = parse_scenario(text + '[[sensor]]\nkind = "eyecompass:Compass"\nname = "other"\n')
    again = World(with_more, sensors=sensors_of(with_more, tmp_path)).observations()
    assert first["A"].sensors["compass"] == again["A"].sensors["compass"]  # another sensor changes no draw of its
    assert first["A"].sensors["compass"]["psi"] != 0.0 and "other" in again["A"].sensors


def test_a_sensor_that_raises_ends_the_run_with_an_event_the_log_and_summary_hold(tmp_path):
    write_module(tmp_path, "eyecompass", COMPASS)
    sc = parse_scenario(TWO + '[[sensor]]\nkind = "eyecompass:Compass"\nfail_at = 1.0\n')
    sink = MemorySink()
    result = run_inprocess(sc, sink=sink, beside=tmp_path)
    events = [decode(p, Event) for k, p, _ in sink.messages if k.endswith("/events")]
    failed = [e for e in events if e.kind == "sensor_error"]
    # it fails sensing the observations of t = 1.0: the run ends there
    assert result.reason == "sensor error" and not result.mission_ok and result.t == pytest.approx(1.0)
    assert [(e.t, e.detail["sensor"], e.detail["error"], e.detail["message"]) for e in failed] == [
        (pytest.approx(1.0), "eyecompass_Compass", "ZeroDivisionError", "the needle spun")]
    assert not summarise(sc, ((k, p) for k, p, _ in sink.messages)).ok


@pytest.mark.slow  # a real fleet of processes
def test_a_failing_sensor_in_a_real_fleet_is_exit_1_and_the_logs_reason(_fleet, tmp_path):
    write_module(tmp_path, "eyecompass", COMPASS)
    (tmp_path / "eyes.toml").write_text(TWO + '[[sensor]]\nkind = "eyecompass:Compass"\nfail_at = 1.0\n')
    proc = _fleet("run", "eyes.toml", "--runs", "runs", "--json", cwd=tmp_path)
    summary = json.loads(proc.stdout)
    assert proc.returncode == 1 and summary["reason"] == "sensor error" and not summary["ok"], proc.stderr
    assert summary["world_error"] == "sensor 'eyecompass_Compass': ZeroDivisionError: the needle spun"
    assert summary["events"]["sensor_error"] == 1 and summary["log_complete"]
    log = summarise(parse_scenario((tmp_path / "eyes.toml").read_text()), log_messages(tmp_path / summary["log"]))
    assert not log.ok and log.events["sensor_error"] == 1


# -- through the buoys -------------------------------------------------------------------------------
@pytest.mark.slow  # three 90 s runs of four vessels, and a fourth
@pytest.mark.parametrize("brain, sets, formed", [
    ("paper", (), True), ("consensus", (), True),
    ("pid", (), False),  # its integral, wound up over the 12 m approach, holds the line 5–11 cm past its slots
    ("pid", ("brain_params.ki=0.0",), True),  # without it, it forms
])
def test_every_brain_comes_through_the_buoys_untouched_and_which_forms_the_line(brain, sets, formed):
    from fleet.run.loading import load

    loaded = load("buoy-transit", sets=(f'brain="{brain}"', *sets))
    sink = MemorySink()
    result = run_inprocess(loaded.scenario, sink=sink)
    s = summarise(loaded.scenario, ((k, p) for k, p, _ in sink.messages))
    assert s.collisions == 0 and s.events.get("collision", 0) == 0
    assert (s.time_to_formation is not None) == formed == result.mission_ok
    near = [e for e in (decode(p, Event) for k, p, _ in sink.messages if k.endswith("/events")) if e.kind == "near_miss"]
    assert near and all("obstacle" in e.detail for e in near)  # buoys come within 0.5 m; the vessels never that close


def test_the_observations_schema_is_the_scenarios_its_readings_typed(_fleet):
    import jsonschema
    import msgpack

    schema = json.loads(_fleet("schema", "--scenario", "buoy-transit").stdout)["fleet.Obs"]
    assert sorted(schema["properties"]["sensors"]["properties"]) == ["obstacles", "range_scan"]
    sc = parse_scenario(builtin_text("buoy-transit"))
    obs = msgpack.unpackb(World(sc).observation_payloads()["B"])
    jsonschema.validate(obs, schema)  # what the world sends is what the schema says
    obs["sensors"]["range_scan"]["ranges"] = "far"
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(obs, schema)
    plain = json.loads(_fleet("schema", "--scenario", "paper-formation").stdout)["fleet.Obs"]
    assert "sensors" not in plain["properties"]  # the paper's observation has no part of a sensor's


def _dense_neighbours(states: np.ndarray, reach: float, sd: np.ndarray, rng) -> list[tuple]:
    """The neighbours as the sensor gave them before its candidate pairs: every pair, as matrices."""
    n, noisy = len(states), np.flatnonzero(sd > 0)
    x, y, psi = states[:, 0], states[:, 1], states[:, 2]
    c, sn = np.cos(psi)[:, None], np.sin(psi)[:, None]
    dx_W, dy_W = x[None, :] - x[:, None], y[None, :] - y[:, None]
    rel_x, rel_y = c * dx_W + sn * dy_W, -sn * dx_W + c * dy_W
    rel_psi = wrap_angles(psi[None, :] - psi[:, None])
    seen = np.hypot(rel_x, rel_y) <= reach
    np.fill_diagonal(seen, False)
    out = []
    for a in range(n):
        cols = np.flatnonzero(seen[a])
        noise = np.zeros((len(cols), 3))
        if len(cols) and len(noisy):
            noise[:, noisy] = rng.normal(0.0, sd[noisy], size=(len(cols), len(noisy)))
        out.append((cols.tolist(), (rel_x[a, cols] + noise[:, 0]).tolist(), (rel_y[a, cols] + noise[:, 1]).tolist(),
                    wrap_angles(rel_psi[a, cols] + noise[:, 2]).tolist()))
    return out


@settings(max_examples=60, deadline=None)
@given(st.integers(2, 300), st.integers(0, 2**32 - 1), st.sampled_from([0.0, 0.05]),
       st.sampled_from(["line", "cloud", "cells", "pairs"]))
def test_the_neighbours_of_a_grid_are_every_pairs_to_the_bit(n, seed, noise, layout):
    """Large fleets take their candidate pairs from a grid: the same neighbours, the same floats, the
    same draws as comparing every pair, on lines, clouds and fleets sat on the cells' edges."""
    g = np.random.default_rng(seed)
    reach = 30.0
    if layout == "line":
        xy = np.stack([1.5 * np.arange(n), 2.0 + g.normal(0, 0.5, n)], axis=1)
    elif layout == "cloud":
        xy = g.uniform(-200, 200, (n, 2))
    elif layout == "cells":  # on the cell boundaries and exactly reach apart
        xy = reach * (1 + 1e-6) * g.integers(-4, 4, (n, 2)) + g.choice([0.0, reach, -1e-9, 1e-9], (n, 2))
    else:  # pairs exactly reach apart, each far from the others, the first near a multiple of reach
        first = reach * g.integers(-6, 6, n // 2 + 1) + g.uniform(-1e-4, 1e-4, n // 2 + 1)
        xy = np.stack([np.stack([first, first + reach], 1).ravel()[:n], np.repeat(100.0 * np.arange(n // 2 + 1), 2)[:n]], 1)
    states = np.column_stack([xy, g.uniform(-4, 4, n), np.zeros((n, 3))])
    sensor = Neighbours(SensorContext("neighbours", NeighboursParams(range=reach, noise_position=noise,
                                                                     noise_heading=noise),
                                      np.random.default_rng(seed), VesselParams(),
                                      tuple(f"V{i}" for i in range(n)), 0.1))
    got = sensor.sense(0.0, states, ())
    assert got == _dense_neighbours(states, reach, sensor._sd, np.random.default_rng(seed))


def test_a_large_fleet_compares_only_the_pairs_of_neighbouring_cells():
    for n in (GRID_FROM, 256, 1024):
        x = 1.5 * np.arange(n)
        a, b = candidate_pairs(x, np.full(n, 2.0), 30.0)
        assert len(a) <= n * 3 * 21  # each vessel against its own cell and the two beside it (≤ 21 each)
        assert n < 64 or len(a) < n * (n - 1) / 4

"""fleet.net.live and ``fleet topic`` / ``fleet ps`` against a synthetic fleet on real loopback Zenoh peers."""

from __future__ import annotations

import json
import threading
import time

import pytest
import typer
from typer.testing import CliRunner

from fleet.net import live
from fleet.cli.topic import ps, topic_app
from fleet.protocol import Clock, Cmd, Keys, Neighbour, Obs, Status, encode, parse_key
from fleet.net.transport import ZenohSettings, free_port, loopback_endpoint, open_session

pytestmark = pytest.mark.slow  # real Zenoh sessions on loopback

RUN = "t1"
KEYS = Keys(RUN)
RATE_HZ = 20.0
BAD_PAYLOAD = b"\xc1"  # a byte msgpack never uses

CLOCK = Clock(tick=100, t=20.0, mode="lockstep")
OBS_A = Obs(tick=100, t=20.0, nav=[1.0, 2.0, 0.5, 0.3, 0.0, 0.01],
            neighbours=[Neighbour(id="B", dx=1.5, dy=-0.5, dpsi=0.1)], inbox=[], latched_to=None)
CMD_A = Cmd(tick=97, thrust=[1.0, -1.0, 0.5, 0.25], phase="docking", attempt=2, docked_to=None)
STATUS_A = Status(tick=97, phase="docking", attempt=2, solve_ms=12.5, solver_ok=True, cost=3.25,
                  ref=[1.0, 2.0, 0.0], pred=[[1.0, 2.0], [1.1, 2.0]], formation_error=0.0)
# A world at tick 100 and vessel A whose status is at tick 97: lag 3.
PUBLISHED = {KEYS.clock: encode(CLOCK), KEYS.obs("A"): encode(OBS_A), KEYS.cmd("A"): encode(CMD_A),
             KEYS.status("A"): encode(STATUS_A), KEYS.cmd("Z"): BAD_PAYLOAD}


@pytest.fixture(scope="module")
def fleet_endpoint():
    """A peer listening on loopback that publishes the synthetic fleet at 20 Hz, with liveliness."""
    endpoint = loopback_endpoint(free_port())
    stop = threading.Event()
    with open_session(ZenohSettings(listen=(endpoint,))) as session:
        with session.liveliness().declare_token(KEYS.alive_world), \
                session.liveliness().declare_token(KEYS.alive_usv("A")):
            def publish() -> None:
                next_t = time.monotonic()
                while not stop.is_set():
                    for key, payload in PUBLISHED.items():
                        session.put(key, payload)
                    next_t += 1.0 / RATE_HZ
                    stop.wait(max(0.0, next_t - time.monotonic()))  # pacing, not waiting for a result

            thread = threading.Thread(target=publish, daemon=True)
            thread.start()
            yield endpoint
            stop.set()
            thread.join(timeout=5)


@pytest.fixture
def observer(fleet_endpoint):
    with open_session(ZenohSettings(connect=(fleet_endpoint,))) as session:
        yield session


def test_list_finds_every_key_with_its_type_and_rate(observer):
    topics = {t.key: t for t in live.list_topics(observer, duration_s=1.5, run=RUN)}
    assert set(topics) == set(PUBLISHED)
    assert {k: t.msg_type for k, t in topics.items()} == {
        KEYS.clock: "clock", KEYS.obs("A"): "obs", KEYS.cmd("A"): "cmd",
        KEYS.status("A"): "status", KEYS.cmd("Z"): "cmd"}
    for t in topics.values():
        assert 0.7 * RATE_HZ < t.rate_hz < 1.3 * RATE_HZ, t
        assert t.bandwidth_bps == pytest.approx(t.rate_hz * len(PUBLISHED[t.key]), rel=1e-6)
    assert topics[KEYS.clock].publishers == ("world",)
    assert topics[KEYS.status("A")].publishers == ("usv/A",)
    assert topics[KEYS.clock].publishers_inferred


def test_list_of_another_run_is_empty(observer):
    assert live.list_topics(observer, duration_s=0.3, run="other") == []


def test_echo_decodes_a_known_message_exactly(observer):
    records = []
    n = live.echo(observer, KEYS.status("A"), records.append, once=True, first_timeout_s=5)
    assert n == 1
    assert records == [{"key": KEYS.status("A"), "type": "status", "msg": STATUS_A.model_dump()}]
    json.dumps(records)  # JSON-able


def test_echo_reports_a_malformed_payload_without_crashing(observer):
    records = []
    assert live.echo(observer, KEYS.cmd("Z"), records.append, count=2, first_timeout_s=5) == 2
    assert [set(r) for r in records] == [{"key", "type", "bad_message"}] * 2
    assert records[0]["type"] == "cmd" and "not msgpack" in records[0]["bad_message"]


@pytest.mark.parametrize(("key", "field", "value"), [
    (KEYS.obs("A"), "nav.0", 1.0),
    (KEYS.obs("A"), "neighbours.0.dx", 1.5),
    (KEYS.cmd("A"), "thrust", [1.0, -1.0, 0.5, 0.25]),
    (KEYS.cmd("A"), "thrust.9", None),  # out of range → missing_field
])
def test_echo_field_selection(observer, key, field, value):
    records = []
    live.echo(observer, key, records.append, once=True, field=field, first_timeout_s=5)
    expected = {"msg": value} if value is not None else {"missing_field": field}
    assert records == [{"key": key, "type": parse_key(key).msg_type.msg_name} | expected]


def test_echo_gives_up_after_first_timeout(observer):
    assert live.echo(observer, Keys("nobody").clock, print, first_timeout_s=0.3) == 0


def test_hz_measures_the_periods_of_received_samples(observer):
    updates = []
    stats = live.measure_rate(observer, KEYS.clock, duration_s=1.5, on_update=updates.append)
    assert stats is not None and stats.window >= 2  # counts, not the machine's timing
    assert stats.rate_hz > 0 and stats.min_period_s <= stats.max_period_s
    assert len(updates) >= 1


def test_hz_window_bounds_the_statistics(observer):
    stats = live.measure_rate(observer, KEYS.clock, window=5, duration_s=1.0)
    assert stats is not None and stats.window == 5


def test_hz_without_messages_returns_none_at_the_first_timeout(observer):
    assert live.measure_rate(observer, Keys("nobody").clock, duration_s=600, first_timeout_s=0.3) is None


def test_live_fleet_shows_world_and_vessel_with_phase_attempt_and_lag(observer):
    view = live.live_fleet(observer, timeout_s=5)
    assert [r.run for r in view.runs] == [RUN]
    (run,) = view.runs
    assert run.world == live.ProcessView("world", alive=True, tick=100)
    assert run.vessels[0] == live.ProcessView("usv/A", alive=True, tick=97, phase="docking", attempt=2,
                                              lag_ticks=3)


def test_live_fleet_of_an_absent_run_is_empty(observer):
    assert live.live_fleet(observer, run="other", timeout_s=0.3).empty


# --- command line -------------------------------------------------------------------------------

app = typer.Typer()
app.add_typer(topic_app, name="topic")
app.command("ps")(ps)
runner = CliRunner()


def test_cli_topic_list(fleet_endpoint):
    result = runner.invoke(app, ["topic", "list", "--run", RUN, "--duration", "1", "-e", fleet_endpoint])
    assert result.exit_code == 0, result.output
    for key in PUBLISHED:
        assert key in result.stdout
    assert "usv/A (inferred)" in result.stdout


def test_cli_topic_echo_json_lines(fleet_endpoint):
    result = runner.invoke(app, ["topic", "echo", KEYS.cmd("A"), "--count", "3", "--field", "thrust",
                                 "--connect", fleet_endpoint])
    assert result.exit_code == 0, result.output
    lines = [json.loads(line) for line in result.stdout.splitlines()]
    assert lines == [{"key": KEYS.cmd("A"), "type": "cmd", "msg": CMD_A.thrust}] * 3


def test_cli_topic_echo_rejects_an_unknown_field(fleet_endpoint):
    result = runner.invoke(app, ["topic", "echo", KEYS.cmd("A"), "--field", "nav", "-e", fleet_endpoint])
    assert result.exit_code == 2
    assert "cmd has no field 'nav'" in result.output


def test_cli_topic_hz(fleet_endpoint):
    result = runner.invoke(app, ["topic", "hz", KEYS.clock, "--duration", "1.5", "-e", fleet_endpoint])
    assert result.exit_code == 0, result.output
    rate = float(result.stdout.strip().splitlines()[-2].split(":")[1])
    assert rate == pytest.approx(RATE_HZ, rel=0.15)


def test_cli_ps(fleet_endpoint):
    result = runner.invoke(app, ["ps", "--connect", fleet_endpoint])
    assert result.exit_code == 0, result.output
    rows = [line.split() for line in result.stdout.splitlines()]
    assert ["world", RUN, "yes", "-", "-", "100", "-"] in rows
    assert ["usv/A", RUN, "yes", "docking", "2", "97", "3"] in rows


def test_cli_ps_takes_its_endpoints_from_a_zenoh_config_file(fleet_endpoint, tmp_path):
    config = tmp_path / "observer.json5"
    config.write_text(json.dumps({"mode": "client", "connect": {"endpoints": [fleet_endpoint]}}))
    result = runner.invoke(app, ["ps", "--zenoh-config", str(config)])
    assert result.exit_code == 0, result.output
    assert ["usv/A", RUN, "yes", "docking", "2", "97", "3"] in [line.split() for line in result.stdout.splitlines()]


@pytest.mark.parametrize("args", [["topic", "list"], ["topic", "echo", "fleet/**"],
                                  ["topic", "hz", "fleet/**"], ["ps"]])
def test_cli_nothing_reachable_is_one_line_and_exit_1(args):
    endpoint = loopback_endpoint(free_port())  # nobody listens there
    result = runner.invoke(app, [*args, "--connect", endpoint])
    assert result.exit_code == 1
    assert result.stderr.strip().splitlines() == [f"error: no Zenoh peer reachable at {endpoint} (client mode)"]


@pytest.mark.parametrize(("args", "message"), [
    (["topic", "list", "--duration", "0.5"], "no fleet messages on fleet/*/** within 0.5 s"),
    (["topic", "echo", "fleet/**", "--timeout", "0.5"], "no fleet messages on fleet/** within 0.5 s"),
    (["ps", "--timeout", "0.5"], "no fleet processes alive and no fleet messages on fleet/*/** within 0.5 s"),
])
def test_cli_peer_without_fleet_is_one_line_and_exit_1(args, message):
    endpoint = loopback_endpoint(free_port())
    with open_session(ZenohSettings(listen=(endpoint,))):
        result = runner.invoke(app, [*args, "--connect", endpoint])
    assert result.exit_code == 1
    assert result.stderr.strip().splitlines() == [f"error: {message}"]


def test_cli_bad_key_expression_is_exit_2():
    result = runner.invoke(app, ["topic", "echo", "fleet//x"])
    assert result.exit_code == 2
    assert "not a valid key expression: 'fleet//x'" in result.output


@pytest.mark.parametrize("command", [["topic", "list"], ["topic", "echo"], ["topic", "hz"], ["ps"]])
def test_cli_help_of_every_command(command):
    result = runner.invoke(app, [*command, "--help"])
    assert result.exit_code == 0
    assert "--connect" in result.output and "--mode" in result.output

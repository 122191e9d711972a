"""fleet.net.topics, fleet.net.processes and ``fleet topic`` / ``fleet ps`` against a synthetic fleet on real loopback Zenoh peers."""

from __future__ import annotations

import json
import re
import threading
import time

import pytest
import typer
from typer.testing import CliRunner

from fleet.net import processes, topics
from fleet.cli.topic import ps, topic_app
from fleet.net.zenoh_bus import ZenohBus
from fleet.protocol import (Clock, Cmd, Keys, Neighbour, Obs, ProcessInfo, ScenarioInfo, Status, decode, encode,
                            parse_key)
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
# The "world" puts like a foreign tool (no source info, Zenoh's default encoding); agent A publishes
# through a ZenohBus, as the real agents do.
RAW = {KEYS.clock: encode(CLOCK), KEYS.obs("A"): encode(OBS_A), KEYS.cmd("Z"): BAD_PAYLOAD}
BY_AGENT = {KEYS.cmd("A"): encode(CMD_A), KEYS.status("A"): encode(STATUS_A)}
PUBLISHED = RAW | BY_AGENT
SCENARIO_TOML = 'name = "synthetic"\n'


def process_info(process: str, zid: str, **fields) -> ProcessInfo:
    """An answer as a world (tick 100) or agent A (status at tick 97: lag 3) would give it."""
    world = process == "world"
    common = dict(process=process, run=RUN, pid=1234 if world else 1235, host="test-host", zid=zid,
                  state="running", uptime_s=20.0, tick=100 if world else 97, t=20.0 if world else 19.4,
                  bad_messages=0)
    own = (dict(scenario="synthetic", mode="lockstep", t_max=60.0, vessels=2, alive=2, lost=[], waiting_for=["B"],
                late_cmds=0, log="runs/t1.mcap", phase=None, attempt=None, solve_ms=None, solver_ok=None)
           if world else
           dict(scenario=None, mode=None, t_max=None, vessels=None, alive=None, lost=None, waiting_for=None,
                late_cmds=None, log=None, phase="docking", attempt=2, solve_ms=12.5, solver_ok=True, brain="pid"))
    return ProcessInfo(**(common | own | fields))


class Rounds:
    """How many times the synthetic fleet has published every key (once each per round)."""

    def __init__(self) -> None:
        self._n = 0
        self._lock = threading.Lock()

    def add(self) -> None:
        with self._lock:
            self._n += 1

    @property
    def n(self) -> int:
        with self._lock:
            return self._n


@pytest.fixture(scope="module")
def rounds() -> Rounds:
    return Rounds()


@pytest.fixture(scope="module")
def fleet(rounds):
    """A world peer listening on loopback and an agent A connected to it, publishing the synthetic
    fleet at about 20 Hz (a round: every key once, counted in ``rounds``) and answering ``fleet ps``;
    a third token (B) that answers nothing."""
    endpoint = loopback_endpoint(free_port())
    stop = threading.Event()
    with open_session(ZenohSettings(listen=(endpoint,), mode="router")) as world, \
            open_session(ZenohSettings(connect=(endpoint,), mode="client")) as agent, \
            ZenohBus(world) as world_bus, ZenohBus(agent) as agent_bus:
        infos = {"world": process_info("world", world_bus.zid), "usv/A": process_info("usv/A", agent_bus.zid)}
        world_bus.serve(KEYS.ps_world, lambda: encode(infos["world"]))
        world_bus.serve(KEYS.scenario, lambda: encode(ScenarioInfo(run=RUN, name="synthetic", toml=SCENARIO_TOML)))
        agent_bus.serve(KEYS.ps_usv("A"), lambda: encode(infos["usv/A"]))
        with world.liveliness().declare_token(KEYS.alive_world), \
                agent.liveliness().declare_token(KEYS.alive_usv("A")), \
                agent.liveliness().declare_token(KEYS.alive_usv("B")):
            def publish() -> None:
                next_t = time.monotonic()
                while not stop.is_set():
                    for key, payload in RAW.items():
                        world.put(key, payload)
                    for key, payload in BY_AGENT.items():
                        agent_bus.put(key, payload)
                    rounds.add()
                    next_t += 1.0 / RATE_HZ
                    stop.wait(max(0.0, next_t - time.monotonic()))  # pacing, not waiting for a result

            thread = threading.Thread(target=publish, daemon=True)
            thread.start()
            yield endpoint, infos
            stop.set()
            thread.join(timeout=5)


@pytest.fixture(scope="module")
def fleet_endpoint(fleet):
    return fleet[0]


@pytest.fixture
def observer(fleet_endpoint):
    with open_session(ZenohSettings(connect=(fleet_endpoint,))) as session:
        yield session


def test_list_finds_every_key_with_its_type_rate_encoding_and_publisher(observer, fleet, rounds):
    """The rate is the samples counted over the listening window: no more samples than the fleet
    published meanwhile (one per key and round, and one in flight), over a window of at least the
    duration asked for and at most the call's."""
    _, infos = fleet
    duration_s = 1.5
    rounds_before, called = rounds.n, time.monotonic()
    found = {t.key: t for t in topics.list_topics(observer, duration_s=duration_s, run=RUN)}
    call_s, published = time.monotonic() - called, rounds.n - rounds_before
    assert set(found) == set(PUBLISHED)
    assert {k: t.msg_type for k, t in found.items()} == {
        KEYS.clock: "clock", KEYS.obs("A"): "obs", KEYS.cmd("A"): "cmd",
        KEYS.status("A"): "status", KEYS.cmd("Z"): "cmd"}
    assert [t.key for t in found.values() if not 1 <= t.count <= published + 1] == [], published
    assert [t.key for t in found.values() if not t.count / call_s <= t.rate_hz <= t.count / duration_s] == []
    assert [t.key for t in found.values()
            if t.bandwidth_bps != pytest.approx(t.rate_hz * len(PUBLISHED[t.key]), rel=1e-9)] == []
    # the agent's samples carry its source and its encoding; the foreign tool's neither
    agent_a = topics.Source("usv/A", infos["usv/A"].zid)
    assert found[KEYS.status("A")].publishers == found[KEYS.cmd("A")].publishers == (agent_a,)
    assert str(agent_a) == f"usv/A (zid {infos['usv/A'].zid[:8]}…)"
    assert found[KEYS.status("A")].encodings == ("application/msgpack;fleet.Status",)
    assert found[KEYS.cmd("A")].encodings == ("application/msgpack;fleet.Cmd",)
    assert found[KEYS.clock].publishers == (topics.Source("world", None),)
    assert found[KEYS.clock].publishers[0].inferred and str(found[KEYS.clock].publishers[0]) == "world (inferred)"
    assert found[KEYS.clock].encodings == ("zenoh/bytes",)


def test_list_counts_apart_what_does_not_come_from_the_keys_speaker(observer, fleet_endpoint):
    """A session no process of the run claims, putting statuses on vessel B's key."""
    stop = threading.Event()
    with open_session(ZenohSettings(connect=(fleet_endpoint,), mode="client")) as forger, ZenohBus(forger) as bus:
        def forge() -> None:
            while not stop.is_set():
                bus.put(KEYS.status("B"), encode(STATUS_A))
                stop.wait(0.05)  # pacing, not waiting for a result

        thread = threading.Thread(target=forge, daemon=True)
        thread.start()
        try:
            found = {t.key: t for t in topics.list_topics(observer, duration_s=1.0, run=RUN)}
        finally:
            stop.set()
            thread.join(timeout=5)
    forged = found[KEYS.status("B")]
    assert forged.count >= 1 and forged.not_the_speaker == forged.count
    assert found[KEYS.status("A")].not_the_speaker == 0 and found[KEYS.obs("A")].not_the_speaker == 0


def test_list_of_another_run_is_empty(observer):
    assert topics.list_topics(observer, duration_s=0.3, run="other") == []


def test_echo_decodes_a_known_message_exactly(observer):
    records = []
    n = topics.echo(observer, KEYS.status("A"), records.append, once=True, first_timeout_s=5)
    assert n == 1
    assert records == [{"key": KEYS.status("A"), "type": "status", "msg": STATUS_A.model_dump()}]
    json.dumps(records)  # JSON-able


def test_echo_reports_a_malformed_payload_without_crashing(observer):
    records = []
    assert topics.echo(observer, KEYS.cmd("Z"), records.append, count=2, first_timeout_s=5) == 2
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
    topics.echo(observer, key, records.append, once=True, field=field, first_timeout_s=5)
    expected = {"msg": value} if value is not None else {"missing_field": field}
    assert records == [{"key": key, "type": parse_key(key).msg_type.msg_name} | expected]


def test_echo_gives_up_after_first_timeout(observer):
    assert topics.echo(observer, Keys("nobody").clock, print, first_timeout_s=0.3) == 0


def test_hz_measures_the_periods_of_received_samples(observer):
    updates = []
    stats = topics.measure_rate(observer, KEYS.clock, duration_s=1.5, on_update=updates.append)
    assert stats is not None and stats.window >= 2  # counts, not the machine's timing
    assert stats.rate_hz > 0 and stats.min_period_s <= stats.max_period_s
    assert len(updates) >= 1


def test_hz_window_bounds_the_statistics(observer):
    stats = topics.measure_rate(observer, KEYS.clock, window=5, duration_s=1.0)
    assert stats is not None and stats.window == 5


def test_hz_without_messages_returns_none_at_the_first_timeout(observer):
    assert topics.measure_rate(observer, Keys("nobody").clock, duration_s=600, first_timeout_s=0.3) is None


def test_list_processes_lists_every_answer_and_the_token_that_did_not_answer(observer, fleet):
    _, infos = fleet
    view = processes.list_processes(observer, timeout_s=5)
    assert view.processes == (processes.ProcessView(RUN, "world", True, infos["world"]),
                              processes.ProcessView(RUN, "usv/A", True, infos["usv/A"]),
                              processes.ProcessView(RUN, "usv/B", True, None))
    assert view.world_tick(RUN) == 100


def test_list_processes_of_an_absent_run_is_empty(observer):
    assert processes.list_processes(observer, run="other", timeout_s=0.3).empty


def test_query_processes_sorts_the_answers_world_first(observer, fleet):
    _, infos = fleet
    assert processes.query_processes(observer, RUN, timeout_s=5) == [infos["world"], infos["usv/A"]]
    assert processes.query_processes(observer, None, timeout_s=5) == [infos["world"], infos["usv/A"]]


def test_fetch_scenario_gives_one_answer_per_run(observer):
    assert processes.fetch_scenario(observer, None, timeout_s=5) == [
        ScenarioInfo(run=RUN, name="synthetic", toml=SCENARIO_TOML)]
    assert processes.fetch_scenario(observer, "other", timeout_s=0.3) == []


@pytest.mark.parametrize("selector", ["**", "fleet/**", "fleet/*/ps/**?x=1;_anyke", "fleet/t1/ps/usv/*?%%%",
                                      "fleet/t1/**?_time=[now(-1h)..]", "*/*/scenario"])
def test_hostile_queries_get_answers_or_nothing_and_break_nothing(observer, selector):
    replies = list(observer.get(selector, payload=BAD_PAYLOAD * 10_000, timeout=5))
    ok = [r.ok for r in replies if r.ok is not None]
    keys = {str(s.key_expr) for s in ok}
    assert keys <= {KEYS.ps_world, KEYS.ps_usv("A"), KEYS.scenario}
    for sample in ok:  # every answer is a strict message with its schema as encoding
        info = parse_key(str(sample.key_expr))
        decode(sample.payload.to_bytes(), info.msg_type)
        assert str(sample.encoding) == f"application/msgpack;fleet.{info.msg_type.__name__}"
    # and the queryables still answer a plain question
    assert [a.process for a in processes.query_processes(observer, RUN, timeout_s=5)] == ["world", "usv/A"]


def test_a_zenoh_bus_collects_answers_and_reports_a_failing_answer_as_an_error(observer):
    bus = ZenohBus(observer)
    with bus:
        bus.serve("fleet/t1/ps/usv/C", lambda: 1 / 0)
        answers = dict(bus.query(KEYS.ps_all, timeout_s=5))
        errors = [r.err.payload.to_bytes() for r in observer.get(KEYS.ps_usv("C"), timeout=5) if r.err]
    assert set(answers) == {KEYS.ps_world, KEYS.ps_usv("A")}
    assert errors == [b"fleet/t1/ps/usv/C: ZeroDivisionError"]


# --- command line -------------------------------------------------------------------------------

app = typer.Typer()
app.add_typer(topic_app, name="topic")
app.command("ps")(ps)
runner = CliRunner()


PIPED = {"COLUMNS": "80"}  # not a terminal (as in `fleet ps | grep`): whole rows, whatever the width said


def test_cli_topic_list(fleet):
    endpoint, infos = fleet
    result = runner.invoke(app, ["topic", "list", "--run", RUN, "--duration", "1", "-e", endpoint], env=PIPED)
    assert result.exit_code == 0, result.output
    rows = {line.split()[0]: line.strip() for line in result.stdout.splitlines()[1:]}
    assert set(rows) == set(PUBLISHED)
    assert rows[KEYS.status("A")].endswith(f"usv/A (zid {infos['usv/A'].zid[:8]}…)")
    assert rows[KEYS.clock].endswith("world (inferred)")  # put without source info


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


def test_cli_topic_hz(fleet_endpoint, rounds):
    """The last statistics printed: periods between the clocks that came (no more than the fleet
    published meanwhile), their mean's inverse between the inverses of the longest and the
    shortest (to the printed digits)."""
    rounds_before = rounds.n
    result = runner.invoke(app, ["topic", "hz", KEYS.clock, "--duration", "1.5", "-e", fleet_endpoint])
    published = rounds.n - rounds_before
    assert result.exit_code == 0, result.output
    rate_line, period_line = result.stdout.strip().splitlines()[-2:]
    rate = float(rate_line.removeprefix("average rate: "))
    shortest, longest, window = re.fullmatch(r"\s*min: ([0-9.]+)s max: ([0-9.]+)s std dev: [0-9.]+s window: (\d+)",
                                            period_line).groups()
    assert 2 <= int(window) <= published, (window, published)
    digits = 5e-4  # rate and periods are printed to 3 decimals
    assert (rate - digits) * (float(shortest) - digits) <= 1 <= (rate + digits) * (float(longest) + digits)


def test_cli_ps(fleet):
    endpoint, infos = fleet
    result = runner.invoke(app, ["ps", "--connect", endpoint], env=PIPED)
    assert result.exit_code == 0, result.output
    lines = result.stdout.splitlines()
    assert lines[0].split() == ["process", "run", "state", "pid", "host", "zid", "tick", "t", "lag", "brain",
                                "phase", "attempt", "solve", "ms", "notes"]
    rows = [line.split() for line in lines[1:]]
    world_zid, agent_zid = infos["world"].zid[:8] + "…", infos["usv/A"].zid[:8] + "…"
    assert rows[0] == ["world", RUN, "running", "1234", "test-host", world_zid, "100", "20.0", "-", "-", "-", "-", "-",
                       "synthetic", "lockstep,", "2/2", "alive,", "waiting", "for", "B,", "log", "runs/t1.mcap"]
    assert rows[1] == ["usv/A", RUN, "running", "1235", "test-host", agent_zid, "97", "19.4", "3", "pid", "docking",
                       "2", "12.5"]
    assert rows[2][:4] == ["usv/B", RUN, "no", "answer"] and rows[2][-7:] == [
        "token", "present,", "no", "answer", "within", "1", "s"]


def test_cli_ps_json(fleet):
    endpoint, infos = fleet
    result = runner.invoke(app, ["ps", "--json", "--run", RUN, "-e", endpoint])
    assert result.exit_code == 0, result.output
    assert json.loads(result.stdout) == [
        {"run": RUN, "process": "world", "alive": True, "info": infos["world"].model_dump(mode="json")},
        {"run": RUN, "process": "usv/A", "alive": True, "info": infos["usv/A"].model_dump(mode="json")},
        {"run": RUN, "process": "usv/B", "alive": True, "info": None}]


def test_cli_ps_takes_its_endpoints_from_a_zenoh_config_file(fleet_endpoint, tmp_path):
    config = tmp_path / "observer.json5"
    config.write_text(json.dumps({"mode": "client", "connect": {"endpoints": [fleet_endpoint]}}))
    result = runner.invoke(app, ["ps", "--json", "--zenoh-config", str(config)])
    assert result.exit_code == 0, result.output
    assert [p["process"] for p in json.loads(result.stdout) if p["info"]] == ["world", "usv/A"]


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
    (["ps", "--timeout", "0.5"], "no fleet process answered on fleet/*/ps/** and no liveliness token on "
                                 "fleet/*/alive/** within 0.5 s"),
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

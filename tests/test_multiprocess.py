"""Real multi-process runs over Zenoh on loopback: world and agents as separate OS processes.

Each test uses its own free port (multicast scouting off), so tests can run in parallel. They wait
on events — a session that connects, received samples, process exit — never on fixed sleeps.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import pytest

from fleet.logs import read_log
from fleet.protocol import REJECTED_PREFIX, Clock, Event, Keys, Truth, decode
from fleet.net.transport import free_port, loopback_endpoint
from tests.conftest import summary_of
from tests.logs import mcap_verify, truths
from tests.wire import FLEET, Tap, connect

pytestmark = pytest.mark.slow

def _world_and_agents(scenario: str, run: str, out: Path, endpoint: str, vessels: list[str]):
    world = subprocess.Popen([*FLEET, "world", scenario, "--run", run, "--out", str(out),
                              "--listen", endpoint, "--quiet"])
    return world, lambda: [subprocess.Popen([*FLEET, "agent", scenario, v, "--run", run, "--connect", endpoint])
                           for v in vessels]


def test_docking_over_zenoh_loses_nothing_rejects_garbage_and_matches_in_process(tmp_path, inprocess_run):
    run, endpoint = "mp-dock", loopback_endpoint(free_port())
    out = tmp_path / "run.mcap"
    world, start_agents = _world_and_agents("paper-docking-mismatch", run, out, endpoint, ["A"])
    session = connect(endpoint, world)
    try:
        tap = Tap(session, run)
        agents = start_agents()
        assert tap.first_clock.wait(60), "the run did not start"
        session.put(Keys(run).cmd("A"), b"\xc1 not msgpack")  # a malformed command mid-run
        assert tap.finished.wait(120), "the run did not finish"
        assert world.wait(60) == 0
        assert all(a.wait(60) == 0 for a in agents)
    finally:
        tap.close()
        session.close()
    log = read_log(out)
    assert not log.truncated
    recorded = Counter((m.topic.removeprefix(REJECTED_PREFIX), m.data)  # the malformed command too, kept apart
                       for m in log.messages if m.message_encoding == "msgpack")
    seen = Counter(tap.samples)
    missing = seen - recorded
    assert not missing, f"{sum(missing.values())} messages seen on Zenoh are not in the MCAP"
    assert sum(seen.values()) > 4000
    assert {k.rsplit("/", 1)[1] for k, _ in tap.samples} == {"clock", "obs", "cmd", "status", "truth", "events"}
    sc, baseline = inprocess_run("paper-docking-mismatch")
    mp = [(m.topic, m.data) for m in log.messages]
    summary = summary_of(sc, [(k, p, 0) for k, p in mp])
    assert summary.events.get("bad_message") == 1
    # the garbage changed nothing: the true trajectory equals the in-process run's, bit for bit
    assert truths(mp) == truths(baseline) and len(truths(mp)) > 100
    assert [a.captured for a in summary.attempts] == [False, True, True]


def test_fleet_run_prints_the_attempt_table_as_json(tmp_path):
    port = free_port()
    proc = subprocess.run([*FLEET, "run", "paper-docking-current", "--json", "--port", str(port),
                           "--runs", str(tmp_path), "--run", "json-run"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert summary["ok"] and summary["scenario"] == "paper-docking-current"
    rows = summary["attempts"]
    assert [r["captured"] for r in rows] == [False, True, True]
    assert rows[0]["max_err_y"] > 5 * rows[1]["max_err_y"]
    assert all(r["solve_ms_p99"] >= r["solve_ms_median"] > 0 for r in rows)
    assert (tmp_path / "json-run.mcap").is_file()


def test_ctrl_c_stops_every_process_and_leaves_a_readable_log(tmp_path):
    port = free_port()
    endpoint = loopback_endpoint(port)
    launcher = subprocess.Popen([*FLEET, "run", "paper-mission", "--port", str(port), "--runs", str(tmp_path),
                                 "--run", "interrupted", "--no-progress"], start_new_session=True,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    reached = threading.Event()
    session = None
    try:
        session = connect(endpoint, launcher, 60, observer_of="interrupted")  # as the secured run's observer

        def on_clock(sample) -> None:
            if decode(sample.payload.to_bytes(), Clock).tick >= 100:
                reached.set()

        sub = session.declare_subscriber(Keys("interrupted").clock, on_clock)
        assert reached.wait(120), "the mission did not reach tick 100"
        os.killpg(launcher.pid, signal.SIGINT)  # what Ctrl-C in a terminal does
        launcher.wait(60)
        sub.undeclare()
    finally:
        if session is not None:
            session.close()
        if launcher.poll() is None:
            os.killpg(launcher.pid, signal.SIGKILL)
    assert launcher.returncode != 0  # the mission did not complete
    log = read_log(tmp_path / "interrupted.mcap")
    assert not log.truncated
    finished = [ev for _, _, ev in log.decoded(Event) if ev.kind == "run_finished"]
    assert finished and finished[0].detail["interrupted"] is True
    assert finished[0].tick >= 100
    # no process of the fleet is left
    ps = subprocess.run(["pgrep", "-f", "--", "--run interrupted"], capture_output=True, text=True)
    assert ps.stdout.strip() == ""


def test_default_mission_completes_with_retries_and_is_repeatable(tmp_path):
    """`fleet run` (the paper's mission): three latches, at least one retry, no collisions."""
    truths = []
    for i in range(2):
        proc = subprocess.run([*FLEET, "run", "--json", "--port", str(free_port()), "--runs", str(tmp_path),
                               "--run", f"mission-{i}"], capture_output=True, text=True, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
        s = json.loads(proc.stdout)
        assert s["events"]["latched"] == 3 and s["events"]["mission_complete"] == 1
        assert s["events"].get("attempt_failed", 0) >= 1
        assert s["collisions"] == 0
        log = read_log(tmp_path / f"mission-{i}.mcap")
        truths.append([(m.topic.replace(f"mission-{i}", "run"), m.data) for m, _, _ in log.decoded(Truth)])
    assert truths[0] == truths[1]


def test_formation_over_zenoh_equals_the_in_process_run(tmp_path, inprocess_run):
    proc = subprocess.run([*FLEET, "run", "paper-formation", "--json", "--port", str(free_port()),
                           "--runs", str(tmp_path), "--run", "formation"], capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    s = json.loads(proc.stdout)
    assert s["min_distance"] >= 1.0 and s["collisions"] == 0 and s["time_to_formation"] < 40
    log = read_log(tmp_path / "formation.mcap")
    _, baseline = inprocess_run("paper-formation")

    recorded = truths((m.topic, m.data) for m, _, _ in log.decoded(Truth))
    assert recorded == truths(baseline) and len(recorded) > 100
    # an independent MCAP reader (Foxglove's TypeScript one) agrees with our counts and CRCs
    verified = mcap_verify(tmp_path / "formation.mcap")
    assert verified.returncode == 0, verified.stderr
    assert json.loads(verified.stdout)["messages"] == len(log.messages)


def _scenario_file(tmp_path: Path, name: str, sim: str) -> str:
    from fleet.scenario import builtin_text

    text = builtin_text("paper-docking-mismatch").replace("[sim]\nt_max = 300.0", f"[sim]\n{sim}")
    path = tmp_path / f"{name}.toml"
    path.write_text(text.replace('name = "paper-docking-mismatch"', f'name = "{name}"'))
    return str(path)


def test_a_stalled_agent_is_late_and_a_killed_agent_is_lost(tmp_path):
    scenario = _scenario_file(tmp_path, "stall", "t_max = 300.0\ncmd_timeout = 0.5")
    run, endpoint = "stall", loopback_endpoint(free_port())
    world, start_agents = _world_and_agents(scenario, run, tmp_path / "stall.mcap", endpoint, ["A"])
    session = connect(endpoint, world)
    late, lost = threading.Event(), threading.Event()

    def on_event(sample) -> None:
        kind = decode(sample.payload.to_bytes(), Event).kind
        (late if kind == "late_cmd" else lost if kind == "vessel_lost" else threading.Event()).set()

    sub = session.declare_subscriber(Keys(run).events, on_event)
    try:
        tap = Tap(session, run)
        (agent,) = start_agents()
        assert tap.first_clock.wait(60)
        agent.send_signal(signal.SIGSTOP)  # the agent stops answering
        assert late.wait(30), "no late_cmd while the agent was stopped"
        agent.send_signal(signal.SIGCONT)
        agent.kill()  # its liveliness token goes with it
        assert lost.wait(60), "no vessel_lost after the agent was killed"
        assert tap.finished.wait(60), "the world did not end the run without its only vessel"
        assert world.wait(60) == 0
    finally:
        sub.undeclare()
        tap.close()
        session.close()
    log = read_log(tmp_path / "stall.mcap")
    kinds = Counter(ev.kind for _, _, ev in log.decoded(Event))
    assert kinds["late_cmd"] >= 1 and kinds["vessel_lost"] == 1
    finished = [ev for _, _, ev in log.decoded(Event) if ev.kind == "run_finished"]
    assert finished[0].detail["ok"] is False
    thrust_after_loss = [tr.thrust for _, _, tr in log.decoded(Truth)][-1]
    assert thrust_after_loss == [0.0, 0.0, 0.0, 0.0]  # a lost vessel drifts with its thrusters off


def test_realtime_mode_runs_over_zenoh_and_applies_the_commands(tmp_path):
    """The pacing itself is tested on the node's clock: tests/test_world_node.py."""
    scenario = _scenario_file(tmp_path, "realtime", 't_max = 8.0\nmode = "realtime"\nrealtime_scale = 4.0')
    proc = subprocess.run([*FLEET, "run", scenario, "--json", "--port", str(free_port()), "--runs", str(tmp_path),
                           "--run", "rt"], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 1  # 8 s is too short to dock: the goal is not met, the run still ends
    s = json.loads(proc.stdout)
    assert abs(s["duration"] - 8.0) < 0.5
    log = read_log(tmp_path / "rt.mcap")
    clocks = [c for _, _, c in log.decoded(Clock)]
    assert clocks and all(c.mode == "realtime" for c in clocks)
    assert len([1 for _, _, c in log.decoded(Truth) if any(c.thrust)]) > 10  # commands were applied


# --- Zenoh metadata and `fleet ps` on a live run -----------------------------------------------------


@dataclass
class LiveRun:
    run: str
    endpoint: str
    log: Path
    session: object  # an observer's client session
    world: subprocess.Popen
    agents: dict[str, subprocess.Popen]


@pytest.fixture(scope="module")
def live_run(tmp_path_factory):
    """paper-formation as real processes, long enough to be looked at, its lockstep waiting up to a
    minute for a late command; stopped with SIGINT at the end, and nothing of it left running."""
    from fleet.scenario import builtin_text

    tmp = tmp_path_factory.mktemp("live")
    scenario = tmp / "live.toml"
    scenario.write_text(builtin_text("paper-formation").replace("t_max = 60.0", "t_max = 3000.0\ncmd_timeout = 60.0"))
    run, endpoint, log = "ps-live", loopback_endpoint(free_port()), tmp / "live.mcap"
    world, start_agents = _world_and_agents(str(scenario), run, log, endpoint, list("ABCD"))
    session = connect(endpoint, world)
    tap = Tap(session, run)
    agents = dict(zip("ABCD", start_agents()))
    try:
        assert tap.first_clock.wait(120), "the run did not start"
        yield LiveRun(run, endpoint, log, session, world, agents)
    finally:
        for p in agents.values():
            p.send_signal(signal.SIGCONT)
        world.send_signal(signal.SIGINT)  # it ends the run; the agents follow its token
        for p in [world, *agents.values()]:
            try:
                p.wait(60)
            except subprocess.TimeoutExpired:
                p.kill()
        tap.close()
        session.close()
        leftover = subprocess.run(["pgrep", "-f", "--", f"--run {run}"], capture_output=True, text=True)
        assert leftover.stdout.strip() == "", "a process of the run is still running"


def _publisher_of(key: str) -> str:
    """Who the key table says publishes ``key``."""
    leaf = key.rsplit("/", 1)[1]
    return f"usv/{key.split('/')[3]}" if leaf in ("cmd", "status") or (leaf == "events" and "/usv/" in key) else "world"


def _ps(live: LiveRun, *args: str) -> list[dict]:
    from typer.testing import CliRunner

    from fleet.cli import app

    result = CliRunner().invoke(app, ["ps", "--json", "--run", live.run, "-e", live.endpoint, *args])
    assert result.exit_code == 0, result.output
    return json.loads(result.stdout)


def test_samples_carry_their_schema_and_the_zenoh_id_that_the_publisher_answers_with(live_run):
    from fleet.net.processes import query_processes
    from fleet.net.topics import source_zid
    from fleet.protocol import parse_key, schema_name

    keys = Keys(live_run.run)
    expected = {keys.clock} | {f(v) for v in "ABCD" for f in (keys.obs, keys.cmd, keys.status, keys.truth)}
    seen: dict[str, list[tuple[str, str | None, int | None]]] = {}
    lock, complete = threading.Lock(), threading.Event()

    def on_sample(sample) -> None:
        key, source = str(sample.key_expr), sample.source_info
        with lock:
            seen.setdefault(key, []).append((str(sample.encoding), source_zid(sample),
                                             source.source_sn if source is not None else None))
            if expected <= set(seen) and all(len(seen[k]) >= 3 for k in expected):
                complete.set()

    sub = live_run.session.declare_subscriber(keys.all, on_sample)
    try:
        assert complete.wait(60), f"not every key was seen: {sorted(expected - set(seen))}"
    finally:
        sub.undeclare()
    zids = {a.process: a.zid for a in query_processes(live_run.session, live_run.run, timeout_s=10)}
    assert set(zids) == {"world", "usv/A", "usv/B", "usv/C", "usv/D"} and len(set(zids.values())) == 5
    with lock:
        for key, samples in seen.items():
            schema = schema_name(parse_key(key).msg_type)
            assert {e for e, _, _ in samples} == {f"application/msgpack;{schema}"}, key
            assert {z for _, z, _ in samples} == {zids[_publisher_of(key)]}, key
            numbers = [n for _, _, n in samples]
            assert numbers == list(range(numbers[0], numbers[0] + len(numbers))), key  # one counter per publisher


def test_fleet_ps_lists_the_world_and_every_agent_with_its_fields(live_run):
    processes = _ps(live_run)
    assert [(p["process"], p["alive"]) for p in processes] == [
        ("world", True), ("usv/A", True), ("usv/B", True), ("usv/C", True), ("usv/D", True)]
    world, *agents = [p["info"] for p in processes]
    assert world["pid"] == live_run.world.pid and world["host"] == socket.gethostname()
    assert (world["run"], world["state"], world["scenario"], world["mode"]) == (
        live_run.run, "running", "paper-formation", "lockstep")
    assert (world["vessels"], world["alive"], world["lost"], world["log"]) == (4, 4, [], str(live_run.log))
    assert world["tick"] > 0 and world["t_max"] == 3000.0
    for v, info in zip("ABCD", agents):
        assert info["pid"] == live_run.agents[v].pid and info["run"] == live_run.run
        assert info["state"] == "running" and info["phase"] in ("forming", "formed")
        assert info["solve_ms"] > 0 and info["solver_ok"] is True and info["tick"] > 0 and info["scenario"] is None
        assert info["brain"] == "paper"


def test_fleet_topic_list_names_the_real_publishers(live_run):
    from typer.testing import CliRunner

    from fleet.cli import app

    result = CliRunner().invoke(app, ["topic", "list", "--run", live_run.run, "--duration", "1", "-e",
                                      live_run.endpoint], env={"COLUMNS": "250"})
    assert result.exit_code == 0, result.output
    rows = [line.split() for line in result.stdout.splitlines()[1:]]
    assert len(rows) >= 17 and "(inferred)" not in result.stdout
    for key, *_, process, zid_label, zid in rows:
        assert (process, zid_label) == (_publisher_of(key), "(zid"), key


def test_fleet_ps_answers_at_once_while_a_stopped_agent_stalls_the_lockstep(live_run):
    """B is stopped: the world waits for its command (up to a minute, or until its token goes after
    Zenoh's lease). The world and the others still answer; B is listed without an answer."""
    from fleet.net.processes import query_processes

    live_run.agents["B"].send_signal(signal.SIGSTOP)
    try:
        deadline = time.monotonic() + 8
        while True:  # each question waits out its timeout for B: no sleeping needed
            world = query_processes(live_run.session, live_run.run, timeout_s=0.5)[0]
            if world.waiting_for == ["B"] or time.monotonic() > deadline:
                break
        assert world.process == "world" and world.waiting_for == ["B"], "the lockstep did not stall on B"
        processes = _ps(live_run, "--timeout", "2")
        answered = {p["process"]: p["info"] for p in processes if p["info"] is not None}
        assert set(answered) == {"world", "usv/A", "usv/C", "usv/D"}
        assert [p for p in processes if p["info"] is None] == [
            {"run": live_run.run, "process": "usv/B", "alive": True, "info": None}]
        assert answered["world"]["waiting_for"] == ["B"] and answered["world"]["tick"] == world.tick
        assert all(answered[f"usv/{v}"]["tick"] == world.tick for v in "ACD")  # they answered this tick
    finally:
        live_run.agents["B"].send_signal(signal.SIGCONT)

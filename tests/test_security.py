"""Secured runs: Zenoh user/password authentication and access control between real processes.

`fleet secure` writes the files; the world and the agents are started with the very commands it
prints, on a free loopback port. What is checked is what the security is for: a secured run still
completes, a stranger cannot join, the observer can watch but not write, and a vessel cannot
command another one. Every wait is on an event (a session that opens, a sample, a process exit).
"""

from __future__ import annotations

import json
import shlex
import subprocess
import threading
import time
from collections import Counter
from pathlib import Path

import pytest
import zenoh

from fleet.logs import read_log
from fleet.protocol import Cmd, Event, Keys
from fleet.scenario import load_scenario
from fleet.net import processes
from fleet.net.security import OBSERVER_USER, USERS_FILE, vessel_user
from fleet.net.transport import ZenohSettings, free_port, loopback_endpoint, open_session
from tests.conftest import summary_of
from tests.wire import FLEET, Tap

pytestmark = pytest.mark.slow


def _secure(tmp_path: Path, scenario: str, run: str, endpoint: str) -> tuple[Path, dict[str, list[str]]]:
    """Run `fleet secure`; return the folder and the printed commands by process ("world", "A", ...)."""
    conf = tmp_path / "zenoh"
    proc = subprocess.run([*FLEET, "secure", scenario, "--run", run, "--out", str(conf), "--endpoint", endpoint],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    commands = {}
    for line in proc.stdout.splitlines():
        argv = shlex.split(line)
        if argv[:2] == ["fleet", "world"]:
            commands["world"] = [*FLEET, *argv[1:]]
        elif argv[:2] == ["fleet", "agent"]:
            commands[argv[3]] = [*FLEET, *argv[1:]]
    return conf, commands


def _client(config: Path) -> zenoh.Session:
    """A client session from a generated config; fails within a second if the router refuses it."""
    return open_session(ZenohSettings(mode="client", config_file=str(config), extra={
        "connect/timeout_ms": "1000", "connect/exit_on_failure": "true"}))


def _join(config: Path, world: subprocess.Popen, timeout: float = 30.0) -> zenoh.Session:
    """A client session once the world's router accepts connections."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        assert world.poll() is None, "the world exited before accepting connections"
        try:
            return _client(config)
        except RuntimeError:
            continue  # not listening yet: the failed attempt itself took a second
    raise TimeoutError("the world's router did not accept the observer")


def _stop(*procs: subprocess.Popen) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
            p.wait(10)


def test_fleet_secure_writes_private_files_that_allow_each_vessel_only_its_own_keys(tmp_path):
    conf, commands = _secure(tmp_path, "paper-formation", "demo", "tcp/127.0.0.1:7447")
    names = {p.name for p in conf.iterdir()}
    assert names == {USERS_FILE, "world.json5", "observer.json5", *(f"vessel-{v}.json5" for v in "ABCD")}
    assert all(p.stat().st_mode & 0o777 == 0o600 for p in conf.iterdir())  # every file holds a password
    users = dict(line.split(":") for line in (conf / USERS_FILE).read_text().splitlines())
    assert set(users) == {"world", OBSERVER_USER, *(vessel_user(v) for v in "ABCD")}
    assert len(set(users.values())) == len(users)
    for p in conf.glob("*.json5"):
        zenoh.Config.from_file(str(p))  # zenoh's own parser accepts every file
    acl = json.loads((conf / "world.json5").read_text())["access_control"]
    assert acl["enabled"] and acl["default_permission"] == "deny"
    rules = {r["id"]: r for r in acl["rules"]}
    (policy_a,) = [p for p in acl["policies"] if p["subjects"] == ["vessel-A"]]
    puts = {k for r in policy_a["rules"] if "put" in rules[r]["messages"] and rules[r]["flows"] == ["ingress"]
            for k in rules[r]["key_exprs"]}
    # only the world speaks on fleet/<run>/events: a vessel reports on its own events key
    assert puts == {"fleet/demo/usv/A/cmd", "fleet/demo/usv/A/status", "fleet/demo/usv/A/events"}
    assert "--listen" not in commands["world"]  # the router's endpoint comes from its file
    assert json.loads((conf / "world.json5").read_text())["listen"]["endpoints"] == ["tcp/127.0.0.1:7447"]
    assert set(commands) == {"world", "A", "B", "C", "D"}
    again = subprocess.run([*FLEET, "secure", "paper-formation", "--run", "demo", "--out", str(conf),
                            "--endpoint", "tcp/127.0.0.1:7447"], capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "exists" in again.stderr and len(again.stderr.splitlines()) == 1


def test_a_secured_docking_run_completes_and_strangers_cannot_join(tmp_path):
    run, endpoint = "sec-dock", loopback_endpoint(free_port())
    conf, commands = _secure(tmp_path, "paper-docking-mismatch", run, endpoint)
    out = tmp_path / "run.mcap"
    procs = [subprocess.Popen([*commands["world"], "--out", str(out), "--quiet"])]
    world = procs[0]
    try:
        with _join(conf / "observer.json5", world) as session:
            tap = Tap(session, run)
            try:
                with pytest.raises(RuntimeError, match="Unable to connect"):  # no credentials at all
                    open_session(ZenohSettings(connect=(endpoint,), mode="client"))
                wrong = json.loads((conf / "vessel-A.json5").read_text())
                wrong["transport"]["auth"]["usrpwd"]["password"] += "x"
                (tmp_path / "wrong.json5").write_text(json.dumps(wrong))
                with pytest.raises(RuntimeError, match="Unable to connect"):
                    _client(tmp_path / "wrong.json5").close()
                procs.append(subprocess.Popen(commands["A"]))
                assert tap.first_clock.wait(60), "the run did not start"
                session.put(Keys(run).cmd("A"), b"observer writes")  # read-only: dropped by the router
                assert tap.finished.wait(120), "the run did not finish"
                assert world.wait(60) == 0
                assert procs[1].wait(60) == 0
            finally:
                tap.close()
    finally:
        _stop(*procs)
    assert {k.rsplit("/", 1)[1] for k, _ in tap.samples} >= {"clock", "truth", "cmd"}
    messages = [(m.topic, m.data) for m in read_log(out).messages]
    assert all(p != b"observer writes" for _, p in messages)
    summary = summary_of(load_scenario("paper-docking-mismatch"), [(k, p, 0) for k, p in messages])
    assert summary.ok and "bad_message" not in summary.events
    assert [a.captured for a in summary.attempts] == [False, True, True]


def test_a_vessel_cannot_command_another(tmp_path):
    """A rogue authenticated as A writes on B's command key: the world never receives it."""
    run, endpoint = "sec-formation", loopback_endpoint(free_port())
    conf, commands = _secure(tmp_path, "paper-formation", run, endpoint)
    out = tmp_path / "run.mcap"
    keys = Keys(run)
    own = b"rogue on its own key"  # allowed: the control that shows what the rogue may send arrives
    forged = {keys.cmd("B"): b"rogue on B's key", keys.cmd("*"): b"rogue on every key"}
    own_seen = threading.Event()
    procs = [subprocess.Popen([*commands["world"], "--out", str(out), "--quiet"])]
    world = procs[0]
    try:
        with _join(conf / "observer.json5", world) as session:
            tap = Tap(session, run)
            watch = session.declare_subscriber(
                keys.cmd("A"), lambda s: own_seen.set() if s.payload.to_bytes() == own else None)
            try:
                procs += [subprocess.Popen(commands[v]) for v in "ABCD"]
                assert tap.first_clock.wait(60), "the run did not start"
                # `fleet ps` through the access control: the observer asks, every process answers
                asked = processes.query_processes(session, run, timeout_s=10)
                assert [a.process for a in asked] == ["world", "usv/A", "usv/B", "usv/C", "usv/D"]
                with _client(conf / "vessel-A.json5") as rogue:
                    for key, payload in forged.items():
                        rogue.put(key, payload)
                    rogue.put(keys.cmd("A"), own)  # after the forged ones, on the same link
                    assert own_seen.wait(30), "the rogue's own-key command was not delivered"
                assert tap.finished.wait(120), "the run did not finish"
                assert world.wait(60) == 0
                assert all(a.wait(60) == 0 for a in procs[1:])
            finally:
                watch.undeclare()
                tap.close()
    finally:
        _stop(*procs)
    log = read_log(out)
    payloads = Counter(m.data for m in log.messages)
    assert payloads[own] == 1  # what the rogue may publish is recorded...
    assert all(payloads[p] == 0 for p in forged.values())  # ...and nothing else
    assert not set(forged.values()) & {p for _, p in tap.samples}
    bad = [ev for _, _, ev in log.decoded(Event) if ev.kind == "bad_message"]
    assert [ev.vessel for ev in bad] == ["A"]  # the world saw one bad command, on A's key only
    per_vessel = Counter(m.topic for m, _, _ in log.decoded(Cmd))
    assert all(per_vessel[keys.cmd(v)] > 100 for v in "ABCD")  # every agent's own commands arrived


def test_a_secured_mission_over_tls_completes_and_a_client_without_the_authority_cannot_join(tmp_path):
    """`fleet secure` with a tls/ endpoint: the whole paper mission over encrypted, authenticated links."""
    run, endpoint = "sec-tls", f"tls/127.0.0.1:{free_port()}"
    conf, commands = _secure(tmp_path, "paper-mission", run, endpoint)
    assert (conf / "ca.pem").read_text().startswith("-----BEGIN CERTIFICATE-----")
    router = json.loads((conf / "world.json5").read_text())
    assert router["listen"]["endpoints"] == [endpoint] and "listen_private_key_base64" in router["transport"]["link"]["tls"]
    out = tmp_path / "tls.mcap"
    procs = [subprocess.Popen([*commands["world"], "--out", str(out), "--quiet"])]
    world = procs[0]
    try:
        with _join(conf / "observer.json5", world) as session:
            tap = Tap(session, run)
            try:
                # right password, but it does not know the authority: the TLS handshake fails
                stranger = json.loads((conf / "vessel-A.json5").read_text())
                del stranger["transport"]["link"]
                (tmp_path / "no-ca.json5").write_text(json.dumps(stranger))
                with pytest.raises(RuntimeError, match="Unable to connect"):
                    _client(tmp_path / "no-ca.json5").close()
                procs += [subprocess.Popen(commands[v]) for v in "ABCD"]
                assert tap.finished.wait(300), "the mission did not finish"
                assert world.wait(60) == 0
                assert all(a.wait(60) == 0 for a in procs[1:])
            finally:
                tap.close()
    finally:
        _stop(*procs)
    messages = [(m.topic, m.data) for m in read_log(out).messages]
    summary = summary_of(load_scenario("paper-mission"), [(k, p, 0) for k, p in messages])
    assert summary.ok and summary.events["latched"] == 3 and "bad_message" not in summary.events

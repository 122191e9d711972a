"""Finding the run going on (fleet/net/discovery.py) and refusing a foreign router."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from fleet.net import discovery
from fleet.net.discovery import RunRecord
from fleet.net.transport import DEFAULT_PORT, ZenohSettings, free_port, loopback_endpoint, open_session, port_is_free
from tests.conftest import short_scenario

TIMEOUT_S = 60.0


def _record(run: str, pid: int, started: float, endpoint: str = "tcp/127.0.0.1:7500") -> RunRecord:
    return RunRecord(run, (endpoint,), "a1b2", pid, "paper-mission", f"runs/{run}.mcap", started)


def test_a_record_is_found_newest_first_and_withdrawn_by_its_writer_only(tmp_path, monkeypatch):
    monkeypatch.setenv("USV_FLEET_RUNTIME", str(tmp_path / "rt"))
    assert discovery.live_runs() == [] and discovery.find_run(None) is None
    path = discovery.publish(_record("old", os.getpid(), 100.0))
    discovery.publish(_record("new", os.getpid(), 200.0, "tcp/0.0.0.0:7501"))
    assert oct(path.stat().st_mode & 0o777) == "0o600" and oct(path.parent.stat().st_mode & 0o777) == "0o700"
    assert [r.run for r in discovery.live_runs()] == ["new", "old"]
    assert discovery.find_run(None).run == "new" and discovery.find_run("old").run == "old"
    assert discovery.find_run("new").connect_endpoints == ("tcp/127.0.0.1:7501",)
    assert discovery.find_run("other") is None
    discovery.publish(_record("shared", os.getpid() + 10**6, 300.0))  # another world's record …
    discovery.withdraw("shared")  # … is not this process's to remove
    assert (tmp_path / "rt" / "shared.json").exists()
    discovery.withdraw("old")
    assert [r.run for r in discovery.live_runs()] == ["new"]  # and "shared"'s pid is no process: stale


def test_stale_and_damaged_records_are_skipped_and_removed(tmp_path, monkeypatch):
    monkeypatch.setenv("USV_FLEET_RUNTIME", str(tmp_path))
    no_process = int(Path("/proc/sys/kernel/pid_max").read_text())  # pids stay below it
    discovery.publish(_record("killed", no_process, 1.0))  # its world was killed: the pid is gone
    (tmp_path / "damaged.json").write_text("{not json")
    (tmp_path / "wrong.json").write_text(json.dumps({"run": "a/b"}))
    discovery.publish(_record("alive", os.getpid(), 2.0))
    assert [r.run for r in discovery.live_runs()] == ["alive"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["alive.json"]


@pytest.fixture
def foreign_router_on_the_default_port():
    """A Zenoh router that is no fleet world, on 7447 (or whatever already holds 7447)."""
    if not port_is_free(DEFAULT_PORT):
        yield None  # something else holds it already: the condition under test
        return
    with open_session(ZenohSettings(listen=(f"tcp/127.0.0.1:{DEFAULT_PORT}",), mode="router")) as session:
        yield session


def _fleet(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "fleet", *args], capture_output=True, text=True,
                          timeout=TIMEOUT_S, **kwargs)


@pytest.mark.slow
def test_tools_with_no_options_reach_the_run_while_a_foreign_router_holds_7447(
        tmp_path, foreign_router_on_the_default_port):
    scenario = tmp_path / "dock.toml"
    scenario.write_text(short_scenario("paper-formation", 3000.0))  # a formation runs to t_max: stopped once the tools have looked
    launcher = subprocess.Popen([sys.executable, "-m", "fleet", "run", str(scenario), "--runs", str(tmp_path),
                                 "--run", "found", "--no-progress"], stderr=subprocess.PIPE, text=True)
    try:
        first = launcher.stderr.readline()
        endpoint = re.search(r"world on (tcp/[0-9.]+:[0-9]+)", first).group(1)
        assert not endpoint.endswith(f":{DEFAULT_PORT}")  # it moved off the taken port
        deadline = time.monotonic() + TIMEOUT_S
        while discovery.find_run("found") is None:  # the world writes its record once it listens
            assert time.monotonic() < deadline and launcher.poll() is None
            time.sleep(0.05)
        listed = _fleet("topic", "list", "--duration", "1")
        ps = _fleet("ps", "--json")
    finally:
        launcher.send_signal(signal.SIGINT)
        launcher.communicate(timeout=TIMEOUT_S)
    print(f"\nfleet run moved to {endpoint}; `fleet topic list` with no options:\n{listed.stderr}{listed.stdout}")
    assert listed.returncode == 0, listed.stderr
    assert f"run found (paper-formation) at {endpoint}" in listed.stderr
    assert "fleet/found/" in listed.stdout
    assert ps.returncode == 0, ps.stderr
    assert {p["process"] for p in json.loads(ps.stdout)} >= {"world", "usv/A"}
    assert discovery.find_run("found") is None  # withdrawn when the world exited
    refused = _fleet("topic", "list", "--duration", "1")  # now 7447 is the foreign router's alone
    assert refused.returncode == 1
    assert refused.stderr.startswith("error: ") and refused.stderr.count("\n") == 1, refused.stderr
    if foreign_router_on_the_default_port is not None:
        assert f"the Zenoh router at tcp/127.0.0.1:{DEFAULT_PORT} serves no world of any fleet run" in refused.stderr


@pytest.mark.slow
def test_a_record_pointing_at_another_router_is_refused(tmp_path, monkeypatch):
    """A run record whose endpoint now leads to a router that is not that world (its zid differs)."""
    endpoint = loopback_endpoint(free_port())
    with open_session(ZenohSettings(listen=(endpoint,), mode="router")):
        discovery.publish(RunRecord("ghost", (endpoint,), "0123456789abcdef", os.getpid(), "paper-mission",
                                    "runs/ghost.mcap", time.time()))
        try:
            result = _fleet("ps", "--run", "ghost")
        finally:
            discovery.withdraw("ghost")
    assert result.returncode == 1
    assert "is not run ghost's world" in result.stderr and result.stderr.count("\n") <= 2, result.stderr

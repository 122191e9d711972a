"""Agents forked from the fork server (fleet/run/forkserver.py): the command line's behaviour, status
and title, and Popen's part of the interface the launcher uses."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from fleet.net.transport import free_port, loopback_endpoint
from fleet.run.forkserver import AgentProcess

pytestmark = pytest.mark.slow  # starts the fork server (it imports NumPy, CasADi and Zenoh)


def _title(pid: int) -> str:
    with open(f"/proc/{pid}/cmdline") as f:
        return f.read().replace("\0", " ").strip()


def test_a_forked_command_fails_as_the_command_line_does():
    args = ["agent", "paper-formation", "Z", "--run", "forked"]
    # (its message goes to the fork server's stderr, that of whoever started it first)
    cli = subprocess.run([sys.executable, "-m", "fleet", *args], capture_output=True, text=True, timeout=60)
    assert "error: vessel 'Z' is not in scenario paper-formation (vessels: A, B, C, D)" in cli.stderr
    proc = AgentProcess(args)
    assert proc.wait(60) == cli.returncode == 2
    assert proc.poll() == 2 and proc.returncode == 2


def test_a_forked_agent_has_its_command_line_as_title_and_stops_on_sigterm():
    args = ["agent", "paper-formation", "A", "--run", "titled", "--connect", loopback_endpoint(free_port()),
            "--quiet"]
    proc = AgentProcess(args)  # no router there: it keeps trying to connect, and can be stopped meanwhile
    deadline = time.monotonic() + 60
    while _title(proc.pid) != " ".join(["fleet", *args]):  # the child names itself first thing
        assert time.monotonic() < deadline, _title(proc.pid)
        time.sleep(0.01)
    assert proc.poll() is None
    with pytest.raises(subprocess.TimeoutExpired):
        proc.wait(0.01)
    proc.terminate()
    # stopped while connecting (a clean exit), or before its handlers were set (killed by the signal)
    assert proc.wait(30) in (0, -signal.SIGTERM)
    proc.terminate()  # already gone: nothing happens
    proc.send_signal(signal.SIGKILL)


def test_a_killed_agent_reports_the_signal_as_popen_does():
    proc = AgentProcess(["agent", "paper-formation", "B", "--run", "killed", "--connect",
                         loopback_endpoint(free_port()), "--quiet"])
    os.kill(proc.pid, signal.SIGKILL)
    assert proc.wait(30) == -signal.SIGKILL


def test_a_fleet_whose_agents_cannot_be_forked_stops_what_it_started(tmp_path, monkeypatch):
    from fleet.run import launch
    from fleet.scenario import load_scenario

    started: list[AgentProcess] = []

    def fork_twice(args: list[str]) -> AgentProcess:
        if len(started) == 2:
            raise OSError(11, "Resource temporarily unavailable")  # what fork(2) says at the process limit
        started.append(AgentProcess(args))
        return started[-1]

    spawned: list[subprocess.Popen] = []  # the world
    spawn = launch.Fleet._spawn
    monkeypatch.setattr(launch, "AgentProcess", fork_twice)
    monkeypatch.setattr(launch.Fleet, "_spawn", staticmethod(
        lambda args, stdout=None: spawned.append(spawn(args, stdout)) or spawned[-1]))
    spec = launch.Launch("paper-formation", load_scenario("paper-formation"), "unforked", tmp_path / "u.mcap",
                         loopback_endpoint(free_port()))
    with pytest.raises(RuntimeError, match=r"^cannot start the agent processes: \[Errno 11\] Resource"):
        launch.Fleet(spec)
    assert len(spawned) == 1 and len(started) == 2
    assert all(p.poll() is not None for p in spawned + started)  # stopped, and waited for

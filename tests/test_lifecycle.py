"""Processes that live and die together (docs/design.md, "Lifecycle"), with real processes over Zenoh.

Every case waits on events — a clock tick seen, a process exit — with generous bounds; the time each
one took is printed (`pytest -s`) and is what the closing figures report.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from fleet.logs import read_log
from fleet.net.transport import free_port, loopback_endpoint
from fleet.protocol import Event, Truth
from tests.conftest import short_scenario
from tests.wire import Clocked, all_gone, descendants, pids_of

pytestmark = pytest.mark.slow
FLEET = [sys.executable, "-m", "fleet"]
EXIT_BOUND_S = 10.0  # a test fails if a process has not exited by then (the target is 3 s)


def _gone(run: str, bound_s: float = EXIT_BOUND_S) -> float:
    """Seconds until no process of the run is left (waits on each one's exit, polling /proc)."""
    t0 = time.monotonic()
    while pids_of(run):
        assert time.monotonic() - t0 < bound_s, f"processes of {run} still running: {pids_of(run)}"
        time.sleep(0.02)  # polling other processes' existence: there is no event to wait on
    return time.monotonic() - t0


def _launch(tmp_path: Path, run: str, scenario: str = "paper-mission", *extra: str) -> tuple[subprocess.Popen, str]:
    port = free_port()
    proc = subprocess.Popen([*FLEET, "run", scenario, "--port", str(port), "--runs", str(tmp_path), "--run", run,
                             "--no-progress", "--json", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    return proc, loopback_endpoint(port)


def _stop(proc: subprocess.Popen) -> None:
    """A launcher a failed check left running: stopped, so that its fleet goes with it."""
    if proc.poll() is None:
        proc.terminate()
        proc.communicate(timeout=60)


def _world_pid(run: str) -> int:
    ps = subprocess.run(["pgrep", "-f", "--", f"fleet world .*--run {run} "], capture_output=True, text=True)
    (pid,) = ps.stdout.split()
    return int(pid)


def _agent_pid(run: str, vessel: str) -> int:
    ps = subprocess.run(["pgrep", "-f", "--", f"fleet agent \\S+ {vessel} --run {run}( |$)"], capture_output=True,
                        text=True)
    (pid,) = ps.stdout.split()
    return int(pid)


def test_kill_9_of_the_world_ends_the_fleet_and_the_summary_says_so(tmp_path):
    run = "kill-world"
    proc, endpoint = _launch(tmp_path, run)
    watch = Clocked(endpoint, run, 100, proc)
    try:
        assert watch.reached.wait(120)
        t0 = time.monotonic()
        os.kill(_world_pid(run), signal.SIGKILL)
        out, err = proc.communicate(timeout=EXIT_BOUND_S)
        launcher_s = time.monotonic() - t0
        print(f"\nkill -9 world: launcher exited after {launcher_s:.2f} s")
    finally:
        watch.close()
        _stop(proc)
    _gone(run, 1.0)  # fails if any process of the run is left
    assert proc.returncode == 1
    summary = json.loads(out)
    assert summary["ended_by"] == "world killed by SIGKILL" and summary["log_complete"] is False


def test_kill_9_of_the_launcher_takes_every_child_with_it(tmp_path):
    run = "kill-launcher"
    proc, endpoint = _launch(tmp_path, run)
    watch = Clocked(endpoint, run, 50, proc)
    try:
        assert watch.reached.wait(120)
        assert len(pids_of(run)) == 6  # the launcher, the world and 4 agents
        family = descendants(proc.pid)
        assert len(family) == 7  # the world, the fork server, its resource tracker and 4 agents
        proc.kill()
        proc.wait()
        print(f"\nkill -9 launcher: every child gone after {_gone(run):.2f} s")
        all_gone(family, EXIT_BOUND_S)  # the fork server and its tracker too
    finally:
        watch.close()
        _stop(proc)
    log = read_log(tmp_path / f"{run}.mcap")
    assert not log.truncated  # the world got SIGTERM from the kernel and closed its log


@pytest.mark.parametrize("how", ["SIGTERM", "SIGINT to the launcher's pid alone", "SIGHUP"])
def test_a_signal_to_the_launcher_stops_the_run_and_says_interrupted(tmp_path, how):
    run = f"signal-{how.split()[0].lower()}"
    proc, endpoint = _launch(tmp_path, run)
    watch = Clocked(endpoint, run, 50, proc)
    try:
        assert watch.reached.wait(120)
        family = descendants(proc.pid)
        assert len(family) == 7  # the world, the fork server, its resource tracker and 4 agents
        t0 = time.monotonic()
        proc.send_signal(getattr(signal, how.split()[0]))
        out, err = proc.communicate(timeout=EXIT_BOUND_S)
        print(f"\n{how}: launcher and children gone after {time.monotonic() - t0:.2f} s")
    finally:
        watch.close()
        _stop(proc)
    assert proc.returncode == 130
    _gone(run, 1.0)  # fails if any process of the run is left
    all_gone(family, 1.0)  # the fork server and its tracker too
    summary = json.loads(out)
    assert summary["ended_by"] == "interrupted" and summary["log_complete"] is True and not summary["ok"]
    finished = [e for e in watch.events if e.kind == "run_finished"]
    assert finished and finished[0].detail["interrupted"] is True


def _kill_agent_b(tmp_path: Path, run: str, *extra: str) -> tuple[dict, str]:
    """paper-formation under `fleet run`; kill -9 of agent B at tick 40; (summary, launcher's stderr)."""
    proc, endpoint = _launch(tmp_path, run, "paper-formation", *extra)
    watch = Clocked(endpoint, run, 40, proc)
    try:
        assert watch.reached.wait(120)
        os.kill(_agent_pid(run, "B"), signal.SIGKILL)
        out, err = proc.communicate(timeout=300)
    finally:
        watch.close()
        _stop(proc)
    return json.loads(out), err


def test_a_killed_agent_under_fleet_run_drifts_and_the_run_goes_on(tmp_path):
    summary, err = _kill_agent_b(tmp_path, "kill-agent")
    assert summary["ended_by"] == "world finished" and summary["log_complete"]
    assert summary["duration"] == pytest.approx(60.0 - 0.2)  # to its t_max: the last truth is of t_max − T
    assert [v["vessel"] for v in summary["vessels"] if v["lost"]] == ["B"]
    assert "agent B exited with status -9: its vessel drifts" in err


def test_a_crashed_agent_is_started_again_with_respawn_and_rejoins(tmp_path):
    """To a t_max of 300 s: the lockstep of the others alone runs the 52 s left of the paper's 60
    in about a second, which may end the run before a new process is up; 292 s leave it several."""
    run = "respawn"
    summary, err = _kill_agent_b(tmp_path, run, "--respawn", "1", "--set", "sim.t_max=300.0")
    b = next(v for v in summary["vessels"] if v["vessel"] == "B")
    assert (b["lost"], b["losses"]) == (False, 1)
    assert summary["events"]["vessel_rejoined"] == 1
    assert "agents started again: B ×1" in err
    log = read_log(tmp_path / f"{run}.mcap")
    [rejoined] = [ev.tick for _, _, ev in log.decoded(Event) if ev.kind == "vessel_rejoined"]
    b_after = [tr.thrust for m, _, tr in log.decoded(Truth) if m.topic.endswith("/usv/B/truth") and tr.tick > rejoined]
    assert b_after and any(any(f) for f in b_after)  # commanded again after it rejoined


def test_sigint_reaches_a_world_waiting_for_its_agents(tmp_path):
    endpoint = loopback_endpoint(free_port())
    world = subprocess.Popen([*FLEET, "world", "paper-mission", "--run", "lonely", "--out",
                              str(tmp_path / "lonely.mcap"), "--listen", endpoint, "--quiet"])
    probe = Clocked(endpoint, "lonely", 0, world, secured=False)  # its router is up: it is waiting for agents
    probe.close()
    t0 = time.monotonic()
    world.send_signal(signal.SIGINT)
    assert world.wait(EXIT_BOUND_S) == 130
    print(f"\nSIGINT to a waiting world: exited after {time.monotonic() - t0:.2f} s")
    assert not (tmp_path / "lonely.mcap").exists()  # a run that never started leaves no log


def test_a_world_whose_port_is_taken_listens_on_a_free_one_and_says_where(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        endpoint = loopback_endpoint(taken.getsockname()[1])
        world = subprocess.Popen([*FLEET, "world", "paper-mission", "--run", "moved", "--out", str(tmp_path / "m.mcap"),
                                  "--listen", endpoint, "--or-free-port", "--quiet"], stdout=subprocess.PIPE, text=True)
        try:
            (moved,) = world.stdout.readline().split()  # printed once it listens
            assert moved != endpoint and moved.startswith("tcp/127.0.0.1:")
            Clocked(moved, "moved", 0, world, secured=False).close()  # its router is there: it waits for its agents
        finally:
            world.send_signal(signal.SIGINT)
            assert world.wait(EXIT_BOUND_S) == 130


def test_four_runs_started_together_on_the_default_port_all_complete(tmp_path):
    """Each world binds 7447 or a free port itself (no check-then-bind), and each launcher starts
    its agents where its own world listens. `benchmarks/concurrent_runs.py` runs rounds of these."""
    scenario = tmp_path / "short.toml"
    scenario.write_text(short_scenario("paper-formation", 21.0))  # the line forms at 19.8 s: the goal is met
    together = threading.Barrier(4)

    def run(i: int) -> subprocess.CompletedProcess:
        together.wait()
        return subprocess.run([*FLEET, "run", str(scenario), "--no-progress", "--runs", str(tmp_path),
                               "--run", f"together-{i}"], capture_output=True, text=True, timeout=600)

    with ThreadPoolExecutor(4) as pool:
        runs = list(pool.map(run, range(4)))
    assert [r.returncode for r in runs] == [0, 0, 0, 0], [r.stderr[-300:] for r in runs]
    endpoints = {re.search(r"world on (tcp/[0-9.]+:[0-9]+)", r.stderr).group(1) for r in runs}
    assert len(endpoints) == 4
    for i in range(4):
        log = read_log(tmp_path / f"together-{i}.mcap")
        finished = [ev for _, _, ev in log.decoded(Event) if ev.kind == "run_finished"]
        assert not log.truncated and finished[0].detail["ok"] is True


def test_sigint_reaches_an_agent_still_connecting():
    endpoint = loopback_endpoint(free_port())  # no world there
    agent = subprocess.Popen([*FLEET, "agent", "paper-mission", "A", "--run", "nobody", "--connect", endpoint],
                             stderr=subprocess.PIPE, text=True)
    assert "connecting" in agent.stderr.readline()  # it is past start-up, trying to reach the world
    t0 = time.monotonic()
    agent.send_signal(signal.SIGINT)
    assert agent.wait(EXIT_BOUND_S) in (0, 130)
    print(f"\nSIGINT to a connecting agent: exited after {time.monotonic() - t0:.2f} s")


def test_agents_exit_when_their_world_dies(tmp_path):
    endpoint = loopback_endpoint(free_port())
    run = "orphans"
    world = subprocess.Popen([*FLEET, "world", "paper-mission", "--run", run, "--out", str(tmp_path / "o.mcap"),
                              "--listen", endpoint, "--quiet"])
    watch = Clocked(endpoint, run, 20, world, secured=False)
    agents = [subprocess.Popen([*FLEET, "agent", "paper-mission", v, "--run", run, "--connect", endpoint],
                               stderr=subprocess.PIPE, text=True) for v in "ABCD"]
    try:
        assert watch.reached.wait(120)
        t0 = time.monotonic()
        world.kill()
        codes = [a.wait(EXIT_BOUND_S) for a in agents]
        print(f"\nkill -9 world: all agents exited after {time.monotonic() - t0:.2f} s")
    finally:
        watch.close()
    assert codes == [1, 1, 1, 1]
    assert all("is gone" in a.stderr.read() for a in agents)

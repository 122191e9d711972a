"""A fleet's agents on a Dask cluster (fleet.run.cluster; docs/design.md, "On a cluster").

The placement's rules are pure and tested as such; the rest runs real ``fleet run --cluster`` against
a ``LocalCluster`` of worker processes on this host, and checks what a user meets: the summary, the
exit status, the log and what is left running. Every wait is on an event (a clock tick heard, a
process exit, the scheduler's answer) with a bound.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from fleet.logs import read_log
from fleet.net.transport import free_port
from fleet.protocol import Event, Truth
from fleet.run.cluster import PlacementError, Worker, plan, shipped_files, world_log
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import parse_scenario
from tests.conftest import short_scenario
from tests.wire import FLEET, Clocked, all_gone, pids_of

GONE_S = 5.0  # every remote agent gone within this, however the launcher ends


def _workers(*slots: int | None) -> list[Worker]:
    return [Worker(f"tcp://10.0.0.{i}:4000", f"h{i}", s) for i, s in enumerate(slots, 1)]


def test_the_plan_fills_workers_in_blocks_in_their_order():
    vessels = list("ABCDE")
    assert plan(vessels, _workers(None, None), None) == {"tcp://10.0.0.1:4000": list("ABC"),
                                                         "tcp://10.0.0.2:4000": list("DE")}
    assert plan(vessels, _workers(None, None, None), 4) == {"tcp://10.0.0.1:4000": list("ABCD"),
                                                            "tcp://10.0.0.2:4000": ["E"]}
    assert plan(vessels, _workers(1, 4), None) == {"tcp://10.0.0.1:4000": ["A"], "tcp://10.0.0.2:4000": list("BCDE")}
    assert plan(vessels, list(reversed(_workers(3, 3))), None)["tcp://10.0.0.1:4000"] == list("ABC")


@pytest.mark.parametrize("workers, per_worker, message", [
    (_workers(), None, "the cluster has no workers"),
    (_workers(None, None), 2, "5 vessels, but 2 worker(s) × --per-worker 2 = 4 slots"),
    (_workers(2, 1), None, "5 vessels, but the workers' 'vessels' resources (2 + 1) = 3 slots"),
])
def test_too_few_slots_is_one_line_with_the_numbers(workers, per_worker, message):
    with pytest.raises(PlacementError) as exc:
        plan(list("ABCDE"), workers, per_worker)
    assert str(exc.value) == message


def test_the_plugins_beside_the_scenario_are_shipped_and_nothing_else(tmp_path):
    (tmp_path / "mine.py").write_text("X = 1\n")
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "__init__.py").write_text("")
    (tmp_path / "pkg" / "brain.py").write_text("Y = 2\n")
    (tmp_path / "other.py").write_text("never named\n")
    files = shipped_files(tmp_path, ["paper", "mine:Brain", "pkg.brain:Deep", "installed_elsewhere:B"])
    assert files == {"mine.py": "X = 1\n", "pkg/__init__.py": "", "pkg/brain.py": "Y = 2\n"}
    assert shipped_files(None, ["mine:Brain"]) == {}


@pytest.mark.parametrize("args, message", [
    (["--per-worker", "2"], "--per-worker places agents on a cluster: give --cluster ADDRESS too"),
    (["--cluster", "somehost:8786"], "--cluster 'somehost:8786': expected a Dask scheduler's address like tcp://host:8786"),
    (["--listen", "tcp/127.0.0.1:99999"], "--listen: endpoint 'tcp/127.0.0.1:99999': expected tcp/HOST:PORT or "
                                          "tls/HOST:PORT, e.g. tls/192.168.1.10:7447"),
    (["--listen", "tcp/127.0.0.1:7447", "--port", "7448"], "--listen and --port both say where the world listens: give one"),
])
def test_options_of_a_cluster_that_do_not_go_together_are_one_line(args, message, tmp_path):
    proc = subprocess.run([*FLEET, "run", "paper-formation", "--runs", str(tmp_path), *args], capture_output=True,
                          text=True, timeout=120)
    assert (proc.returncode, proc.stderr.strip()) == (2, f"error: {message}")


# --- real runs on a LocalCluster ----------------------------------------------------------------

@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=2, threads_per_worker=2, processes=True, dashboard_address=None) as c, \
            distributed.Client(c) as client:
        yield c, client


def _nothing_on_the_workers(client) -> float:
    """Seconds until no task of the run is processing on any worker (the scheduler's answer)."""
    t0 = time.monotonic()
    while any(client.processing().values()):
        assert time.monotonic() - t0 < GONE_S, f"tasks left: {client.processing()}"
        time.sleep(0.05)  # asking the scheduler again: it sends no notice of a task's end to another client
    return time.monotonic() - t0


def _run(tmp_path: Path, run: str, *args: str, env: dict | None = None, scenario: str = "paper-formation"):
    return subprocess.Popen([*FLEET, "run", scenario, "--runs", str(tmp_path), "--run", run, "--no-progress",
                             "--json", *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)


def _truths(path: Path) -> list[tuple[str, bytes]]:
    return [(m.topic.split("/", 2)[2], m.data) for m, _, _ in read_log(path).decoded(Truth)]


@pytest.mark.slow
def test_a_fleet_on_a_cluster_gives_the_single_host_truth(cluster, tmp_path):
    c, client = cluster
    text = short_scenario("paper-formation", 8.0)
    (tmp_path / "short.toml").write_text(text)
    proc = _run(tmp_path, "on-cluster", "--cluster", c.scheduler_address, "--per-worker", "2",
                scenario=str(tmp_path / "short.toml"))
    out, err = proc.communicate(timeout=300)
    assert proc.returncode in (0, 1), err
    summary = json.loads(out)
    assert summary["brains"] == {v: "paper" for v in "ABCD"} and summary["log_complete"]
    assert not any(v["losses"] for v in summary["vessels"])
    placed = sorted(line.split(": agents ")[1] for line in err.splitlines() if ": agents " in line)
    assert placed == ["A B", "C D"], err  # two workers, two agents each
    sink = MemorySink()
    run_inprocess(parse_scenario(text, "short"), sink=sink)
    single = [(k.split("/", 2)[2], p) for k, p, _ in sink.messages if k.endswith("/truth")]
    assert _truths(Path(summary["log"])) == single and len(single) > 100
    assert _nothing_on_the_workers(client) < GONE_S and not pids_of("on-cluster")


@pytest.mark.slow
def test_a_cluster_without_workers_or_unreachable_is_one_line_and_exit_2(tmp_path):
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=0, processes=True, dashboard_address=None) as empty:
        proc = _run(tmp_path, "no-workers", "--cluster", empty.scheduler_address)
        _, err = proc.communicate(timeout=120)
    assert (proc.returncode, err.strip()) == (2, "error: the cluster has no workers")
    nowhere = f"tcp://127.0.0.1:{free_port()}"
    t0 = time.monotonic()
    proc = _run(tmp_path, "unreachable", "--cluster", nowhere)
    _, err = proc.communicate(timeout=120)
    took = time.monotonic() - t0
    print(f"\nan unreachable scheduler: exit {proc.returncode} after {took:.1f} s")
    assert proc.returncode == 2 and err.startswith(f"error: cannot reach the Dask scheduler at {nowhere}: ")
    assert len(err.strip().splitlines()) == 1 and took < 30
    assert not pids_of("no-workers") and not pids_of("unreachable")
    assert not list(tmp_path.glob("*.mcap"))  # nothing started, so no log


@pytest.mark.slow
def test_a_worker_that_lacks_a_brain_is_named_before_anything_starts(cluster, tmp_path):
    c, client = cluster
    elsewhere = tmp_path / "only-here"
    elsewhere.mkdir()
    (elsewhere / "herebrain.py").write_text("from vessel_agent.pid import PidBrain as Here\n")
    scenario = tmp_path / "s.toml"
    scenario.write_text(short_scenario("paper-formation", 3.0).replace('name = "paper-formation"',
                                                                       'name = "paper-formation"\nbrain = "herebrain:Here"'))
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(elsewhere), os.environ.get("PYTHONPATH")]))}
    proc = _run(tmp_path, "lacks-brain", "--cluster", c.scheduler_address, scenario=str(scenario), env=env)
    _, err = proc.communicate(timeout=300)
    lines = [line for line in err.splitlines() if line.startswith("error:")]
    assert proc.returncode == 2, err
    assert len(lines) == 1 and "brain 'herebrain:Here': cannot import herebrain: ModuleNotFoundError" in lines[0]
    assert lines[0].startswith("error: worker tcp://") and " on " in lines[0]
    assert not [line for line in err.splitlines() if "agents" in line and "placed" in line]
    assert _nothing_on_the_workers(client) < GONE_S and not pids_of("lacks-brain")


@pytest.mark.slow
def test_kill_9_of_the_launcher_leaves_no_agent_and_no_task(cluster, tmp_path):
    c, client = cluster
    port = free_port()
    proc = _run(tmp_path, "kill-launcher-cluster", "--cluster", c.scheduler_address, "--listen", f"tcp/127.0.0.1:{port}",
                scenario="paper-mission")
    watch = Clocked(f"tcp/127.0.0.1:{port}", "kill-launcher-cluster", 50, proc)
    try:
        assert watch.reached.wait(180)
        pids = pids_of("kill-launcher-cluster")
        assert len(pids) == 6  # the launcher, the world and the 4 agents (on the workers)
        t0 = time.monotonic()
        os.kill(proc.pid, signal.SIGKILL)
        all_gone(pids, GONE_S)
        took = time.monotonic() - t0
        tasks = _nothing_on_the_workers(client)
        print(f"\nkill -9 of the launcher: every process of the run gone after {took:.2f} s, "
              f"no task on the workers {tasks:.2f} s later")
        proc.communicate(timeout=30)
    finally:
        watch.close()
        if proc.poll() is None:
            proc.kill()


@pytest.mark.slow
def test_a_worker_lost_mid_run_loses_its_vessels_which_start_again_on_another(cluster, tmp_path):
    c, client = cluster
    port = free_port()
    run = "worker-lost"
    proc = _run(tmp_path, run, "--cluster", c.scheduler_address, "--per-worker", "2", "--listen",
                f"tcp/127.0.0.1:{port}", "--respawn", "1", scenario="paper-mission")
    watch = Clocked(f"tcp/127.0.0.1:{port}", run, 40, proc)
    try:
        assert watch.reached.wait(180)
        second = sorted(client.scheduler_info(n_workers=-1)["workers"])[1]  # C and D: the plan's second block
        os.kill(client.run(os.getpid, workers=[second])[second], signal.SIGKILL)
        rejoined = watch.wait_for("vessel_rejoined", 2, 120)
        proc.send_signal(signal.SIGINT)  # the run has shown what it had to: Ctrl-C ends it
        out, err = proc.communicate(timeout=300)
        assert rejoined, (err, [(e.kind, e.vessel, e.detail) for e in watch.events if e.kind != "late_cmd"][-12:])
    finally:
        watch.close()
        if proc.poll() is None:
            proc.kill()
    summary = json.loads(out)
    assert f"worker {second} on " in err and "lost, and its agents with it: C, D" in err
    assert "agent C was lost with its worker: its vessel drifts, starting it again" in err
    assert "agents started again: C ×1, D ×1" in err
    assert [(v["vessel"], v["losses"], v["lost"]) for v in summary["vessels"]] == \
        [("A", 0, False), ("B", 0, False), ("C", 1, False), ("D", 1, False)]  # started again elsewhere: back
    assert summary["ended_by"] == "interrupted" and proc.returncode == 130 and summary["log_complete"]
    events = [e for _, _, e in read_log(Path(summary["log"])).decoded(Event)]
    assert sorted(e.vessel for e in events if e.kind == "vessel_lost") == ["C", "D"]
    assert sorted(e.vessel for e in events if e.kind == "vessel_rejoined") == ["C", "D"]
    assert _nothing_on_the_workers(client) < GONE_S and not pids_of(run)


@pytest.mark.slow
def test_the_world_on_a_worker_gives_the_same_truth_and_its_log_here_and_there(cluster, tmp_path):
    c, client = cluster
    text = short_scenario("paper-formation", 8.0)
    (tmp_path / "short.toml").write_text(text)
    first = sorted(client.scheduler_info(n_workers=-1)["workers"])[0]
    world_log("world-on-worker").unlink(missing_ok=True)  # what an interrupted session of these tests left there
    proc = _run(tmp_path, "world-on-worker", "--cluster", c.scheduler_address, "--world-on", first,
                scenario=str(tmp_path / "short.toml"))
    out, err = proc.communicate(timeout=300)
    assert proc.returncode in (0, 1), err
    summary = json.loads(out)
    assert summary["log_complete"] and summary["ended_by"] == "world finished"
    assert f"worker {first} on " in err and ": the world, its log there in " in err
    there = world_log("world-on-worker")
    try:
        assert there.read_bytes() == Path(summary["log"]).read_bytes()
    finally:
        there.unlink(missing_ok=True)
    sink = MemorySink()
    run_inprocess(parse_scenario(text, "short"), sink=sink)
    assert _truths(Path(summary["log"])) == [(k.split("/", 2)[2], p) for k, p, _ in sink.messages if k.endswith("/truth")]
    assert _nothing_on_the_workers(client) < GONE_S and not pids_of("world-on-worker")
    wrong = _run(tmp_path, "world-nowhere", "--cluster", c.scheduler_address, "--world-on", "nowhere")
    _, err = wrong.communicate(timeout=120)
    assert wrong.returncode == 2 and err.startswith("error: --world-on nowhere: no such worker; the workers are worker ")

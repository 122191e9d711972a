"""Several hosts: the world and each agent in its own Linux network namespace, joined by veth pairs
on one bridge, through the world's Zenoh router (needs root, as CI runs).

The paper's mission must give the same truth as the single-host (in-process) run: plainly, with
20 ms of added delay on every link (a delaying TCP relay, tests/relay.py: this kernel has no netem;
the mission's first 200 s, a capture among them), and with one agent's link down for 2 s in the
middle of the run (the lockstep stalls, then resumes). A fleet on a Dask cluster likewise, the
scheduler and the launcher on the world's host and a worker on each of two others: a worker's 2 s
partition, and a router the workers cannot reach.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from fleet.logs import read_log
from fleet.net.transport import ZenohSettings, open_session
from fleet.protocol import Clock, Keys, Truth, decode
from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.scenario import parse_scenario
from tests.conftest import short_scenario
from tests.wire import connect

pytestmark = pytest.mark.slow
VESSELS = "ABCD"
SUBNET = "10.250.0"
WORLD_IP, OBSERVER_IP = f"{SUBNET}.1", f"{SUBNET}.254"
PORT = 7447
RELAY = str(Path(__file__).with_name("relay.py"))


def ip(*args: str, ns: str | None = None) -> None:
    cmd = (["ip", "netns", "exec", ns, "ip"] if ns else ["ip"]) + list(args)
    subprocess.run(cmd, check=True, capture_output=True, text=True)


class Hosts:
    """Namespaces ``<tag>-world`` and ``<tag>-<vessel>``, each with one veth to the bridge in ``<tag>-sw``;
    the test's own (root) namespace is on the bridge too, as the observer."""

    def __init__(self) -> None:
        self.tag = f"fl{os.getpid() % 100000}"
        self.switch = f"{self.tag}-sw"
        self.names = {"world": f"{self.tag}-w", **{v: f"{self.tag}-{v}" for v in VESSELS}}
        self.ports: dict[str, str] = {}  # host → its veth's name on the switch
        ip("netns", "add", self.switch)
        ip("link", "add", "br0", "type", "bridge", ns=self.switch)
        ip("link", "set", "br0", "up", ns=self.switch)
        addresses = {"world": WORLD_IP, **{v: f"{SUBNET}.{10 + i}" for i, v in enumerate(VESSELS)}}
        for host, ns in self.names.items():
            ip("netns", "add", ns)
            ip("link", "set", "lo", "up", ns=ns)
            self._wire(host, ns, addresses[host])
        self._wire("observer", None, OBSERVER_IP)

    def _wire(self, host: str, ns: str | None, address: str) -> None:
        inner, outer = f"{self.tag}{host[:2]}i", f"{self.tag}{host[:2]}o"
        ip("link", "add", inner, "type", "veth", "peer", "name", outer)
        ip("link", "set", outer, "netns", self.switch)
        ip("link", "set", outer, "master", "br0", ns=self.switch)
        ip("link", "set", outer, "up", ns=self.switch)
        if ns is not None:
            ip("link", "set", inner, "netns", ns)
        ip("addr", "add", f"{address}/24", "dev", inner, ns=ns)
        ip("link", "set", inner, "up", ns=ns)
        self.ports[host] = outer

    def link(self, host: str, up: bool) -> None:
        ip("link", "set", self.ports[host], "up" if up else "down", ns=self.switch)

    def run(self, host: str, *argv: str, **popen) -> subprocess.Popen:
        return subprocess.Popen(["ip", "netns", "exec", self.names[host], *argv], **popen)

    def close(self) -> None:
        subprocess.run(["ip", "link", "del", f"{self.tag}obi"], capture_output=True)
        for ns in [*self.names.values(), self.switch]:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)


@pytest.fixture
def hosts():
    h = Hosts()
    try:
        yield h
    finally:
        h.close()


def digest(truths: list[tuple[str, bytes]]) -> str:
    h = hashlib.sha256()
    for key, payload in truths:
        h.update(key.encode())
        h.update(payload)
    return h.hexdigest()[:16]


def truths_of(messages) -> list[tuple[str, bytes]]:
    """Truths with the run id taken out of the key: usv/A/truth → payload."""
    return [(k.split("/", 2)[2], p) for k, p in messages if k.endswith("/truth")]


def mission(hosts: Hosts, tmp_path: Path, run: str, delay_s: float = 0.0, during=None,
            at_tick: int = 0, t_max: float | None = None) -> list[tuple[str, bytes]]:
    """The paper's mission (to ``t_max``, if given) with the world and each agent on its own host;
    ``during(clock_ticks)`` runs in the test's thread once the world's clock has reached ``at_tick``."""
    out = tmp_path / f"{run}.mcap"
    fleet = [sys.executable, "-m", "fleet"]
    shorter = [f"--set=sim.t_max={t_max}"] if t_max is not None else []
    procs = [hosts.run("world", *fleet, "world", "paper-mission", *shorter, "--run", run, "--out", str(out),
                       "--listen", f"tcp/0.0.0.0:{PORT}", "--quiet")]
    world = procs[0]
    ticks: list[int] = []
    started = threading.Event()
    session = None
    try:
        for v in VESSELS:
            target = f"tcp/{WORLD_IP}:{PORT}"
            if delay_s > 0:
                relay = hosts.run(v, sys.executable, RELAY, f"127.0.0.1:{PORT}", f"{WORLD_IP}:{PORT}", str(delay_s),
                                  stdout=subprocess.PIPE, text=True)
                procs.append(relay)
                assert relay.stdout.readline().strip() == "listening"
                target = f"tcp/127.0.0.1:{PORT}"
            procs.append(hosts.run(v, *fleet, "agent", "paper-mission", v, *shorter, "--run", run, "--connect", target))
        deadline = time.monotonic() + 60
        while session is None:
            assert world.poll() is None and time.monotonic() < deadline, "the world's router never listened"
            try:
                session = open_session(ZenohSettings(connect=(f"tcp/{WORLD_IP}:{PORT}",), mode="client"))
            except RuntimeError:
                continue  # not listening yet: the failed attempt took its own time

        def on_clock(sample) -> None:
            ticks.append(decode(sample.payload.to_bytes(), Clock).tick)
            if ticks[-1] >= at_tick:
                started.set()

        sub = session.declare_subscriber(Keys(run).clock, on_clock)
        assert started.wait(300), f"the run did not reach tick {at_tick}"
        if during is not None:
            during(ticks)
        assert world.wait(900) == 0
        assert all(p.wait(60) == 0 for p in procs[1:] if RELAY not in p.args)  # relays run until killed
        sub.undeclare()
    finally:
        if session is not None:
            session.close()
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait(10)
    log = read_log(out)
    assert not log.truncated
    return truths_of((m.topic, m.data) for m, _, _ in log.decoded(Truth))


def test_the_mission_across_hosts_equals_the_single_host_run(hosts, tmp_path, inprocess_run):
    _, baseline = inprocess_run("paper-mission")
    single = truths_of((k, p) for k, p, _ in baseline)
    across = mission(hosts, tmp_path, "hosts")
    print(f"\ntruth digests: single host {digest(single)}, across namespaces {digest(across)}")
    assert across == single


def test_twenty_ms_on_every_link_changes_nothing(hosts, tmp_path):
    # the mission's first 200 s (its formation, failed attempts and a capture): each tick waits 20 ms a link
    sink = MemorySink()
    run_inprocess(parse_scenario(short_scenario("paper-mission", 200.0), "short"), sink=sink)
    single = truths_of((k, p) for k, p, _ in sink.messages)
    delayed = mission(hosts, tmp_path, "delayed", delay_s=0.020, t_max=200.0)
    print(f"\ntruth digests: single host {digest(single)}, 20 ms per link {digest(delayed)}")
    assert delayed == single


def test_a_two_second_partition_stalls_the_run_which_then_resumes_with_the_same_truth(hosts, tmp_path,
                                                                                     inprocess_run):
    _, baseline = inprocess_run("paper-mission")
    single = truths_of((k, p) for k, p, _ in baseline)
    progress: list[int] = []

    def partition(ticks: list[int]) -> None:
        # The partition lasts 2 s: the test's input, not a wait for a result. What was in flight
        # when the link went down may still land in its first half second; the clock is read over
        # the other 1.5 s, in which nothing of B's can arrive.
        hosts.link("B", up=False)
        time.sleep(0.5)
        at_cut = ticks[-1]
        time.sleep(1.5)
        progress.append(ticks[-1] - at_cut)
        hosts.link("B", up=True)

    partitioned = mission(hosts, tmp_path, "partition", during=partition, at_tick=300)
    print(f"\ntruth digests: single host {digest(single)}, 2 s partition of B {digest(partitioned)}; "
          f"the clock advanced {progress[0]} tick(s) over 1.5 s of B's partition")
    assert progress[0] == 0  # the lockstep stalled: it waits for B's command
    assert partitioned == single


# --- a fleet on a Dask cluster whose workers are hosts of their own -------------------------------

SCHEDULER = f"tcp://{WORLD_IP}:8786"
DASK = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
WORKER = [sys.executable, "-m", "distributed.cli.dask_worker"]


def _cluster(hosts: Hosts, workers: str = "AB") -> list[subprocess.Popen]:
    """A Dask scheduler on the world's host and a worker on each of ``workers``' hosts, all joined."""
    from distributed import Client

    procs = [hosts.run("world", *DASK, "--host", WORLD_IP, "--port", "8786", "--no-dashboard",
                       stderr=subprocess.DEVNULL)]
    procs += [hosts.run(h, *WORKER, SCHEDULER, "--nthreads", "2", "--no-dashboard", stderr=subprocess.DEVNULL)
              for h in workers]
    with Client(SCHEDULER, timeout="60s") as client:
        client.wait_for_workers(len(workers), timeout=120)
    return procs


def _fleet_on_cluster(hosts: Hosts, tmp_path: Path, run: str, *args: str, during=None,
                      at_tick: int = 0) -> tuple[subprocess.CompletedProcess, list[tuple[str, bytes]]]:
    """`fleet run` on the world's host with its agents on the workers; ``during(ticks)`` once the
    clock reaches ``at_tick``. Its exit, stdout, stderr and its log's truths."""
    text = short_scenario("paper-formation", 16.0)
    (tmp_path / "short.toml").write_text(text)
    proc = hosts.run("world", sys.executable, "-m", "fleet", "run", str(tmp_path / "short.toml"), "--cluster",
                     SCHEDULER, "--per-worker", "2", "--runs", str(tmp_path), "--run", run, "--no-progress", "--json",
                     *args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    if during is not None:
        ticks: list[int] = []
        started = threading.Event()
        session = connect(f"tcp/{WORLD_IP}:{PORT}", proc, 120, observer_of=run)

        def on_clock(sample) -> None:
            ticks.append(decode(sample.payload.to_bytes(), Clock).tick)
            if ticks[-1] >= at_tick:
                started.set()

        sub = session.declare_subscriber(Keys(run).clock, on_clock)
        try:
            assert started.wait(300), f"the run did not reach tick {at_tick}"
            during(ticks)
        finally:
            sub.undeclare()
            session.close()
    out, err = proc.communicate(timeout=600)
    log = tmp_path / f"{run}.mcap"
    truths = truths_of((m.topic, m.data) for m, _, _ in read_log(log).decoded(Truth)) if log.exists() else []
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err), truths


def _single_host_truth() -> list[tuple[str, bytes]]:
    sink = MemorySink()
    run_inprocess(parse_scenario(short_scenario("paper-formation", 16.0), "short"), sink=sink)
    return truths_of((k, p) for k, p, _ in sink.messages)


def _stop_all(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(30)
        except subprocess.TimeoutExpired:
            p.kill()


def test_a_worker_partitioned_for_two_seconds_stalls_the_cluster_run_which_resumes_with_the_same_truth(
        hosts, tmp_path):
    cluster = _cluster(hosts)
    progress: list[int] = []

    def partition(ticks: list[int]) -> None:
        hosts.link("B", up=False)  # the second worker: vessels C and D
        time.sleep(0.5)  # the partition lasts 2 s (the test's input); what was in flight lands first
        at_cut = ticks[-1]
        time.sleep(1.5)
        progress.append(ticks[-1] - at_cut)
        hosts.link("B", up=True)

    try:
        done, truths = _fleet_on_cluster(hosts, tmp_path, "cluster-partition", during=partition, at_tick=30)
    finally:
        _stop_all(cluster)
    single = _single_host_truth()
    print(f"\ntruth digests: single host {digest(single)}, on workers with a 2 s partition {digest(truths)}; "
          f"the clock advanced {progress[0]} tick(s) over 1.5 s of the partition")
    assert done.returncode in (0, 1), done.stderr
    assert re.search(r"worker tcp://10\.250\.0\.10:\d+ on \S+: agents A B", done.stderr), done.stderr
    assert re.search(r"worker tcp://10\.250\.0\.11:\d+ on \S+: agents C D", done.stderr), done.stderr
    assert progress[0] == 0 and truths == single and len(single) > 300
    assert json.loads(done.stdout)["log_complete"]


def test_a_router_the_workers_cannot_reach_is_named_before_anything_starts(hosts, tmp_path):
    cluster = _cluster(hosts)
    try:
        done, _ = _fleet_on_cluster(hosts, tmp_path, "cluster-unreachable", "--listen", f"tcp/127.0.0.1:{PORT}")
        left = subprocess.run(["pgrep", "-f", "--", "--run cluster-unreachable( |$)"], capture_output=True, text=True)
    finally:
        _stop_all(cluster)
    assert done.returncode == 2, done.stderr
    (line,) = [x for x in done.stderr.splitlines() if x.startswith("error:")]
    assert re.fullmatch(rf"error: worker tcp://10\.250\.0\.1[01]:\d+ on \S+: cannot reach the world's router at "
                        rf"127\.0\.0\.1:{PORT}: Connection refused", line), line
    assert not left.stdout.split()

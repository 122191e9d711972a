"""Several hosts: the world and each agent in its own Linux network namespace, joined by veth pairs
on one bridge, through the world's Zenoh router (needs root, as CI runs).

The paper's mission must give the same truth as the single-host (in-process) run: plainly, with
20 ms of added delay on every link (a delaying TCP relay, tests/relay.py: this kernel has no netem),
and with one agent's link down for 2 s in the middle of the run (the lockstep stalls, then resumes).
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from fleet.logs import read_log
from fleet.net.transport import ZenohSettings, open_session
from fleet.protocol import Clock, Keys, Truth, decode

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
            at_tick: int = 0) -> list[tuple[str, bytes]]:
    """The paper's mission with the world and each agent on its own host; ``during(clock_ticks)``
    runs in the test's thread once the world's clock has reached ``at_tick``."""
    out = tmp_path / f"{run}.mcap"
    fleet = [sys.executable, "-m", "fleet"]
    procs = [hosts.run("world", *fleet, "world", "paper-mission", "--run", run, "--out", str(out),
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
            procs.append(hosts.run(v, *fleet, "agent", "paper-mission", v, "--run", run, "--connect", target))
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


def test_twenty_ms_on_every_link_changes_nothing(hosts, tmp_path, inprocess_run):
    _, baseline = inprocess_run("paper-mission")
    single = truths_of((k, p) for k, p, _ in baseline)
    delayed = mission(hosts, tmp_path, "delayed", delay_s=0.020)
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

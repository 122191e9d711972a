"""The world process alone at 64, 128 and 256 vessels, every agent answered from one other process.

A load generator stands in for the agents: one Zenoh client session that declares every vessel's
liveliness token and answers each vessel's observation with a status and a command (zero thrust),
as an agent does, so that the world's lockstep runs at the speed of the world alone. The world is a
real ``fleet world`` on a formation line of N vessels at the paper's spacing (1.5 m) with the 30 m
sensing range, recording its log. Per size it prints the world's CPU per tick (user + system, from
/proc, its router and recording included) and the generator's, and the real-time factor.

    python benchmarks/world_load.py --sizes 64 128 256 --ticks 200
    python benchmarks/world_load.py --sizes 256 --ticks 100 --profile runs/world-256.prof

With ``--profile`` the world runs under cProfile (slower: for where the time goes, not for figures).
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import msgpack

from fleet.net.transport import ZenohSettings, free_port, loopback_endpoint, open_session
from fleet.net.zenoh_bus import ZenohBus
from fleet.protocol import Keys
from fleet.run.studies import line_text
from fleet.scenario import parse_scenario

CLK_TCK = os.sysconf("SC_CLK_TCK")
WARM_UP_TICKS = 20


def cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` and its threads so far."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


class Generator:
    """Answers every vessel's observation: a status, then a command of zero thrust, for its tick."""

    def __init__(self, endpoint: str, run: str, ids: list[str], at_ticks: tuple[int, int]) -> None:
        self.keys, self.ids = Keys(run), ids
        self.session = open_session(ZenohSettings(connect=(endpoint,), mode="client"))
        self.marks: dict[int, tuple[float, float]] = {}  # tick → (wall time, world CPU) when its clock came
        self.at, self.world_pid = at_ticks, 0
        self.done = threading.Event()
        self.bus = ZenohBus(self.session)  # its puts carry the session's source info, as an agent's
        for v in ids:
            self.bus.subscribe(self.keys.obs(v), self._answer(v))
        self.bus.subscribe(self.keys.clock, self._on_clock)
        zid = str(self.session.zid())
        self.tokens = [self.session.liveliness().declare_token(self.keys.alive_usv(v, zid)) for v in ids]

    def _answer(self, vessel: str):
        status_key, cmd_key, put = self.keys.status(vessel), self.keys.cmd(vessel), self.bus.put

        def on(key: str, payload: bytes, source: str | None) -> None:
            tick = msgpack.unpackb(payload)["tick"]
            put(status_key, msgpack.packb({"v": 1, "tick": tick, "phase": "forming", "attempt": 0, "solve_ms": 0.0,
                                           "solver_ok": True, "cost": 0.0, "ref": [0.0, 0.0, 0.0], "pred": [],
                                           "formation_error": None}))
            put(cmd_key, msgpack.packb({"v": 1, "tick": tick, "thrust": [0.0, 0.0, 0.0, 0.0], "phase": "forming",
                                        "attempt": 0, "docked_to": None}))
        return on

    def _on_clock(self, key: str, payload: bytes, source: str | None) -> None:
        tick = msgpack.unpackb(payload)["tick"]
        if tick in self.at and tick not in self.marks:
            self.marks[tick] = (time.perf_counter(), cpu_s(self.world_pid))
            if len(self.marks) == len(self.at):
                self.done.set()

    def close(self) -> None:
        for t in self.tokens:
            t.undeclare()
        self.bus.close()
        self.session.close()


def measure(n: int, ticks: int, workdir: Path, profile: str | None, radio: float | None) -> tuple[float, float, float]:
    """(world CPU ms per tick, generator CPU ms per tick, real-time factor) for a line of n."""
    text = line_text(n, 3600.0) + (f"[radio]\nrange = {radio}\n" if radio is not None else "")
    scenario = workdir / f"line-{n}.toml"
    scenario.write_text(text)
    endpoint, run = loopback_endpoint(free_port()), f"load-{n}-{time.monotonic_ns()}"
    python = [sys.executable, *(["-m", "cProfile", "-o", profile] if profile else [])]
    world = subprocess.Popen([*python, "-m", "fleet", "world", str(scenario), "--run", run, "--out",
                              str(workdir / f"{run}.mcap"), "--listen", endpoint, "--quiet"],
                             stdout=subprocess.PIPE, text=True)
    try:
        assert world.stdout.readline().strip(), "the world did not listen"
        gen = Generator(endpoint, run, [f"V{i:02d}" for i in range(n)], (WARM_UP_TICKS, WARM_UP_TICKS + ticks))
        gen.world_pid = world.pid
        me0 = time.process_time()
        try:
            assert gen.done.wait(900), "the run did not reach its ticks"
            me = time.process_time() - me0
        finally:
            gen.close()
        (w0, c0), (w1, c1) = gen.marks[WARM_UP_TICKS], gen.marks[WARM_UP_TICKS + ticks]
        dt = parse_scenario(text, "line").sim.dt_control
        print(f"  {n}: {ticks} ticks in {w1 - w0:.2f} s of wall time, the world {c1 - c0:.2f} s of CPU", file=sys.stderr)
        return 1e3 * (c1 - c0) / ticks, 1e3 * me / (WARM_UP_TICKS + ticks), ticks * dt / (w1 - w0)
    finally:
        world.terminate()
        world.wait(60)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[64, 128, 256])
    ap.add_argument("--ticks", type=int, default=200)
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--profile", help="write the world's cProfile here (one size)")
    ap.add_argument("--radio-range", type=float, help="m: the radio's range (default the scenario's, 1000 m: "
                                                      "every vessel hears every other)")
    args = ap.parse_args()
    rows: dict[int, list[tuple[float, float, float]]] = {n: [] for n in args.sizes}
    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.repeat):
            for n in args.sizes:
                rows[n].append(measure(n, args.ticks, Path(tmp), args.profile, args.radio_range))
                print(f"  {n} vessels: world {rows[n][-1][0]:.1f} ms/tick", file=sys.stderr, flush=True)
    print(f"{'N':>4}  {'world CPU ms/tick':>18}  {'generator CPU ms/tick':>22}  {'real-time factor':>17}")
    for n, r in rows.items():
        world, gen, rtf = (statistics.median(x) for x in zip(*r))
        print(f"{n:>4}  {world:>18.1f}  {gen:>22.1f}  {rtf:>16.2f}×")


if __name__ == "__main__":
    main()

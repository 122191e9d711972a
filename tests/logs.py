"""Logs for the tests: a synthetic mission written as the world's recorder writes it, and the readers
that check a log from outside (an independent MCAP reader, the truths of a log).

The mission's records are protocol messages (``encode``), so no world needs to run.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import textwrap
from pathlib import Path
from typing import Any

import pytest

from fleet.logs import read_log
from fleet.protocol import AGENT_EVENTS, Clock, Cmd, Event, Keys, Message, Obs, Status, Truth, encode
from world.recorder import Recorder

TOOL = Path(__file__).resolve().parents[1] / "tools" / "mcap-verify"

RUN = "test-run"
T = 0.2  # s, control period
NS = 1_000_000_000

MISSION_TOML = textwrap.dedent("""\
    name = "synthetic-mission"
    [sim]
    dt_control = 0.2
    [docking]
    order = ["C", "B", "A"]
    [[vessel]]
    id = "A"
    pose = [0.0, 0.0, 0.0]
    [[vessel]]
    id = "B"
    pose = [3.0, 4.0, 0.0]
    [[vessel]]
    id = "C"
    pose = [6.0, 0.0, 0.0]
    [[vessel]]
    id = "D"
    pose = [9.0, 4.0, 0.0]
    """)

DOCK_TOML = textwrap.dedent("""\
    name = "synthetic-dock"
    [docking]
    port = [2.0, 0.0, 0.0]
    [[vessel]]
    id = "A"
    pose = [0.0, 1.0, 0.0]
    """)

# One obstacle of each kind at rest and a moving one; two range scans (their topics suffixed by name).
OBSTACLES_TOML = textwrap.dedent("""\
    name = "synthetic-obstacles"
    [sim]
    dt_control = 0.2
    [[vessel]]
    id = "A"
    pose = [0.0, 0.0, 0.0]
    [[obstacle]]
    id = "buoy"
    kind = "circle"
    centre = [5.0, 0.0]
    radius = 0.5
    [[obstacle]]
    id = "pier"
    kind = "polygon"
    points = [[0.0, 4.0], [3.0, 4.0], [3.0, 5.0], [0.0, 5.0]]
    [[obstacle]]
    id = "shore"
    kind = "polyline"
    points = [[-10.0, -5.0], [0.0, -6.0], [10.0, -5.0]]
    side = "right"
    [[obstacle]]
    id = "ferry"
    kind = "circle"
    centre = [-5.0, 3.0]
    radius = 1.0
    path = [[0.0, -5.0, 3.0], [10.0, 5.0, 3.0]]
    [[sensor]]
    kind = "range_scan"
    beams = 8
    [[sensor]]
    kind = "range_scan"
    beams = 4
    fov = 1.0
    """)

Record = tuple[str, bytes, int]  # key, payload, log time (ns)

# C docks on D: attempt 1 over ticks 10–29 (fails), attempt 2 over ticks 40–59 (latches at tick 60).
ATTEMPTS = {1: range(10, 30), 2: range(40, 60)}
LATERAL_ERROR_M = {1: 0.05, 2: 0.01}  # y error of C while docking, per attempt


def _attempt_of(tick: int) -> int | None:
    return next((k for k, ticks in ATTEMPTS.items() if tick in ticks), None)


def mission_records(ticks: int = 100, vessels: tuple[str, ...] = ("A", "B", "C", "D")) -> list[Record]:
    """A synthetic mission: every tick a clock and each vessel's obs, cmd, status and truth; C makes
    two docking attempts on D and latches; a near miss, a collision, a bad payload, an unknown key."""
    keys = Keys(RUN)
    out: list[Record] = []

    def add(key: str, msg: Message | bytes, t_s: float) -> None:
        out.append((key, msg if isinstance(msg, bytes) else encode(msg), round(t_s * NS)))

    def event(tick: int, kind: str, vessel: str | None, **detail: object) -> None:
        """On the key of the process that reports it: the agent's own, or the world's."""
        key = keys.vessel_events(vessel) if kind in AGENT_EVENTS else keys.events
        add(key, Event(tick=tick, t=tick * T, kind=kind, vessel=vessel, detail=detail), tick * T)

    event(0, "run_started", None)
    for n in range(ticks):
        t = n * T
        add(keys.clock, Clock(tick=n, t=t, mode="lockstep"), t)
        for i, v in enumerate(vessels):
            x, y, psi = 3.0 * i + 0.05 * t, 2.0 + math.sin(0.1 * t + i), 0.02 * t
            attempt = _attempt_of(n) if v == "C" else None
            phase = "docking" if attempt else "forming"
            latched = "D" if v == "C" and n >= 60 else None
            ref = [x, y - (LATERAL_ERROR_M[attempt] if attempt else 0.0), psi]
            add(keys.obs(v), Obs(tick=n, t=t, nav=[x, y, psi, 0.05, 0.0, 0.02], neighbours=[], inbox=[],
                                 latched_to=latched), t)
            add(keys.cmd(v), Cmd(tick=n, thrust=[0.3, 0.3, 0.0, 0.0], phase=phase, attempt=attempt or 0,
                                 docked_to=latched), t)
            add(keys.status(v), Status(tick=n, phase=phase, attempt=attempt or 0, solve_ms=2.5, solver_ok=True,
                                       cost=1.0, ref=ref, pred=[[x + 0.01 * k, y] for k in range(10)],
                                       formation_error=0.1), t)
            add(keys.truth(v), Truth(tick=n, t=t, state=[x, y, psi, 0.05, 0.0, 0.02], thrust=[0.3, 0.3, 0.0, 0.0],
                                     tau_d=[0.0, 0.0, 0.0], latched_to=latched), t)
        if n == 10:
            event(n, "attempt_started", "C", attempt=1)
        if n == 20:
            event(n, "near_miss", "B", other="C", distance=0.9)
            add(keys.truth("B"), b"\xc1 not msgpack", t)  # a bad payload is recorded as it came
        if n == 25:
            event(n, "collision", "A", other="B")
        if n == 30:
            event(n, "attempt_failed", "C", attempt=1)
        if n == 40:
            event(n, "attempt_started", "C", attempt=2)
        if n == 50:
            add(f"fleet/{RUN}/debug/note", b"\x81\xa1v\x01", t)  # outside the key space
        if n == 60:
            event(n, "latched", "C", to="D", attempt=2)
    event(ticks - 1, "mission_complete", None)
    return out


def write_log(path: Path, records: list[Record], toml: str = MISSION_TOML, **options: Any) -> Path:
    """The records as the world's recorder writes them (``options``: the recorder's own), every truth
    and status drawn unless ``viz_hz`` is given (not at the recorder's default rate)."""
    options.setdefault("viz_hz", None)
    with Recorder(path, RUN, toml, T, **options) as recorder:
        for key, payload, t_ns in records:
            recorder.record(key, payload, t_ns)
    return path


def mcap_verify(path: Path) -> subprocess.CompletedProcess[str]:
    """The log read by Foxglove's TypeScript @mcap/core (tools/mcap-verify); fails the test, saying
    what to install, without Node.js or the tool's packages."""
    node = shutil.which("node")
    if node is None:
        pytest.fail("node (Node.js >= 18) is not on PATH; it is needed for tools/mcap-verify")
    if not (TOOL / "node_modules" / "@mcap" / "core").is_dir():
        pytest.fail("tools/mcap-verify/node_modules is missing: run `npm install --prefix tools/mcap-verify`")
    return subprocess.run([node, str(TOOL / "verify.mjs"), str(path)], capture_output=True, text=True, timeout=120)


def truths(messages) -> list[tuple[str, bytes]]:
    """(key without the run id, payload) of every truth of ``messages`` ((key, payload, …) each), in
    order; a forged one, kept apart under the rejected prefix, is none of them."""
    return [(key.split("/", 2)[2], payload) for key, payload, *_ in messages
            if key.startswith("fleet/") and key.endswith("/truth")]


def log_messages(path: Path) -> list[tuple[str, bytes]]:
    """(key, payload) of every message of a log, in log order."""
    return [(m.topic, m.data) for m in read_log(path).messages]

"""One host's share of a fleet's agents, under one fork server (docs/design.md, "On a cluster").

A placement (:mod:`fleet.run.cluster`) starts ``python -m fleet.run.share`` on each host it uses and
hands it a :class:`Share` on stdin. The share process writes the plug-in files shipped with it into
a folder of its own, finds every brain its vessels run and reaches for the world's router, then
says ``ready`` (or ``problem <one line>``) on stdout and waits for ``go`` on stdin. On ``go`` it
forks one agent per vessel from its fork server and says ``exit <vessel> <status>`` as each ends.
It stops its agents on SIGTERM, SIGINT or SIGHUP, and when its parent dies (its starter asks for
that signal); it exits once they have all ended.
"""

from __future__ import annotations

import dataclasses
import pickle
import socket
import subprocess
import sys
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path

from fleet.net.shell import stop_on_signals
from vessel_agent.process import AgentSpec

POLL_S = 0.1  # s between looks at the agents
REACH_S = 5.0  # s to reach the world's router before calling it unreachable
KILL_GRACE_S = 3.0  # s for an agent to exit after SIGTERM before SIGKILL


@dataclass(frozen=True)
class Share:
    """What one host runs: its vessels' agents, the plug-in files shipped beside their scenario
    (path relative to the scenario's folder → text), and where the world's router listens."""

    specs: tuple[AgentSpec, ...]
    files: dict[str, str]
    router: tuple[str, int]  # (host, port)

    @property
    def vessels(self) -> tuple[str, ...]:
        return tuple(s.vessel for s in self.specs)


def write_files(folder: Path, files: dict[str, str]) -> None:
    """Write shipped files (path relative to ``folder`` → text) into ``folder``."""
    for rel, text in files.items():
        path = folder / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def unpacked(share: Share, folder: Path) -> list[AgentSpec]:
    """The share's specs, their scenario's shipped files written into ``folder`` (then beside them)."""
    if not share.files:
        return list(share.specs)
    write_files(folder, share.files)
    return [dataclasses.replace(s, beside=str(folder)) for s in share.specs]


def problem(specs: list[AgentSpec], router: tuple[str, int]) -> str | None:
    """Why this host cannot run ``specs`` (one line), or None: a brain it cannot find, or a router
    it cannot reach."""
    from fleet.brain import BrainError
    from fleet.brains import fleet_brains
    from fleet.scenario import ScenarioError, parse_scenario
    from fleet.task import TaskError

    for spec in {s.scenario_text: s for s in specs}.values():  # once per scenario text
        try:
            fleet_brains(parse_scenario(spec.scenario_text, spec.source), Path(spec.beside) if spec.beside else None)
        except (ScenarioError, BrainError, TaskError) as exc:
            return str(exc)
    host, port = router
    try:
        socket.create_connection((host, port), timeout=REACH_S).close()
    except OSError as exc:
        return f"cannot reach the world's router at {host}:{port}: {exc.strerror or exc}"
    return None


def _say(line: str) -> None:
    try:
        sys.stdout.write(line + "\n")
        sys.stdout.flush()
    except BrokenPipeError:  # its task has gone (the worker died): nobody left to tell
        pass


def main() -> int:
    from fleet.run import forkserver
    from fleet.run.forkserver import AgentProcess

    stop = threading.Event()
    stop_on_signals(stop)
    share: Share = pickle.load(sys.stdin.buffer)
    with tempfile.TemporaryDirectory(prefix="fleet-share-") as folder:
        specs = unpacked(share, Path(folder))
        why = problem(specs, share.router)
        if why is not None:
            _say(f"problem {why}")
            return 2
        forkserver.start()
        _say("ready")
        go: list[str] = []
        reader = threading.Thread(target=lambda: go.append(sys.stdin.readline()), daemon=True)
        reader.start()
        while reader.is_alive() and not stop.is_set():
            reader.join(POLL_S)
        if stop.is_set() or go[0].strip() != "go":  # stopped, or the placement gave up (its stdin closed)
            return 0
        agents = {s.vessel: AgentProcess(s) for s in specs}
        ended: set[str] = set()
        while len(ended) < len(agents) and not stop.is_set():
            for v, a in agents.items():
                if v not in ended and a.poll() is not None:
                    ended.add(v)
                    _say(f"exit {v} {a.poll()}")
            stop.wait(POLL_S)
        _stop(agents, ended)
    return 0


def _stop(agents: dict, ended: set[str]) -> None:
    """SIGTERM to the agents still running, SIGKILL to those left after a grace; each exit said."""
    left = {v: a for v, a in agents.items() if v not in ended}
    for a in left.values():
        a.terminate()
    for v, a in left.items():
        try:
            a.wait(KILL_GRACE_S)
        except subprocess.TimeoutExpired:
            a.kill()
            a.wait(KILL_GRACE_S)
        _say(f"exit {v} {a.poll()}")


if __name__ == "__main__":
    sys.exit(main())

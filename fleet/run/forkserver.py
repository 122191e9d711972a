"""Agent processes forked from one pre-imported parent, so that a fleet starts as fast as it forks.

An agent process spends most of its start-up importing (NumPy, CasADi, Zenoh: about 0.7 s of CPU
each, so 45 s for 64 agents on 2 cores). ``fleet run`` instead starts one fork server
(:mod:`multiprocessing`'s, started on first use) that imports all of that once; every agent is then
a fork of it that runs :func:`vessel_agent.process.run` on its :class:`~vessel_agent.process.AgentSpec`
— the scenario as the launcher validated it, nothing re-read from disk, so an agent started again
(``--respawn``) runs the same scenario as the others. Each is still its own process with its own
Zenoh session: nothing Zenoh or CasADi opens exists before the fork.

The children keep the lifecycle of every child of a fleet (docs/design.md, "Lifecycle"): each asks
for SIGTERM when its parent, the fork server, dies, and the fork server exits when the launcher
does; :class:`AgentProcess` offers the part of ``subprocess.Popen`` the launcher uses. Each
child's process title is its command line (``fleet agent SCENARIO VESSEL --run …``), for ``ps``.
"""

from __future__ import annotations

import multiprocessing
import multiprocessing.forkserver
import os
import signal
import subprocess
import sys

from fleet.net.shell import safe_path
from vessel_agent.process import AgentSpec

# What the fork server imports once; never ``__main__`` (``python -m fleet`` would run again). The
# agent process module imports the shell and the contract; the built-in brains their numerics;
# fleet.run.preload reads the installed plug-ins and imports the built-in tasks.
PRELOAD = ["vessel_agent.process", "vessel_agent.paper", "vessel_agent.pid", "vessel_agent.consensus",
           "vessel_agent.policy", "fleet.run.preload", "setproctitle"]

_context: multiprocessing.context.BaseContext | None = None


def _fork_server() -> multiprocessing.context.BaseContext:
    global _context
    if _context is None:
        ctx = multiprocessing.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)
        _context = ctx
    return _context


def start() -> None:
    """Start the fork server now, without waiting for its imports: ``fleet run`` calls it before it
    starts the world, so that the two import side by side."""
    _fork_server()
    with safe_path():  # it starts as ``python -c``, which would import from the working folder first
        multiprocessing.forkserver.ensure_running()


def _child(spec: AgentSpec) -> None:
    """In the forked child: die with the fork server, take the command's title, print to stderr, run
    the agent."""
    from setproctitle import setproctitle

    from fleet.net.shell import die_with_parent
    from vessel_agent.process import run

    die_with_parent()
    setproctitle(spec.title)
    sys.stdout.flush()
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # what a brain prints goes to stderr, never into
    sys.exit(run(spec))  # the launcher's stdout (its --json); the agent's status becomes the exit code


class AgentProcess:
    """An agent in a fork of the fork server, seen through Popen's ``pid``, ``poll``, ``wait``,
    ``returncode``, ``send_signal``, ``terminate`` and ``kill``."""

    def __init__(self, spec: AgentSpec) -> None:
        self.args = spec.title.split(" ")
        self._process = _fork_server().Process(target=_child, args=(spec,), daemon=True)
        self._process.start()
        self.pid = self._process.pid

    @property
    def returncode(self) -> int | None:
        """The exit status, or −N when signal N ended it; None while it runs."""
        return self._process.exitcode

    def poll(self) -> int | None:
        return self._process.exitcode

    def wait(self, timeout: float | None = None) -> int:
        self._process.join(timeout)
        if self._process.exitcode is None:
            raise subprocess.TimeoutExpired(self.args, timeout)
        return self._process.exitcode

    def send_signal(self, sig: int) -> None:
        if self.poll() is None:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:  # it has just exited
                pass

    def terminate(self) -> None:
        self.send_signal(signal.SIGTERM)

    def kill(self) -> None:
        self.send_signal(signal.SIGKILL)

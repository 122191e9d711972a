"""What every process shell shares: how it stops, and how it dies with its parent.

A shell stops cleanly on SIGINT, SIGTERM and SIGHUP (the run loop notices within a tick or a wait
slice). A child of ``fleet run`` also asks Linux to send it SIGTERM when the launcher dies, however
it dies (``PR_SET_PDEATHSIG``), so no process of a fleet outlives its launcher.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import signal
import sys
import threading

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def stop_on_signals(stop: threading.Event) -> None:
    """SIGINT, SIGTERM and SIGHUP set ``stop``."""
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.set())


def die_with_parent() -> None:
    """In a freshly forked child: SIGTERM when the parent process dies (Linux; elsewhere nothing).

    Meant as ``subprocess.Popen(preexec_fn=die_with_parent)``; it also covers a parent that died
    before the call (the child is then already adopted by another process).
    """
    if not sys.platform.startswith("linux"):
        return
    parent = os.getppid()
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent:
        os.kill(os.getpid(), signal.SIGTERM)

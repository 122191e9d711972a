"""What every process shell shares: how it stops, and how it dies with its parent.

A shell stops cleanly on SIGINT, SIGTERM and SIGHUP (the run loop notices within a tick or a wait
slice). A child of ``fleet run`` also asks Linux to send it SIGTERM when the launcher dies, however
it dies (``PR_SET_PDEATHSIG``), so no process of a fleet outlives its launcher. The Python processes
a launcher or a sweep starts import nothing from the working folder (:func:`safe_path`).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import queue
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

PR_SET_PDEATHSIG = 1  # linux/prctl.h
SAFE_PATH_ENV = "PYTHONSAFEPATH"  # Python 3.11's -P: neither the working folder nor '' first on sys.path
PACKAGES_ROOT = Path(__file__).resolve().parents[2]  # the folder that holds fleet/, world/, vessel_agent/


@contextmanager
def safe_path() -> Iterator[None]:
    """While inside, the Python processes started here (``python -m fleet``, and the ``python -c``
    of multiprocessing's fork server, resource tracker and spawned workers) do not put the working
    folder first on their path: an ``inspect.py`` or ``zenoh.py`` beside the user is never imported in
    place of the real one. A source checkout run from its own folder goes on their PYTHONPATH."""
    saved = dict(os.environ)
    os.environ[SAFE_PATH_ENV] = "1"
    if Path.cwd().resolve() == PACKAGES_ROOT:
        os.environ["PYTHONPATH"] = os.pathsep.join(filter(None, [str(PACKAGES_ROOT), saved.get("PYTHONPATH")]))
    try:
        yield
    finally:
        os.environ.clear()
        os.environ.update(saved)


STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


def stop_handler(stop: threading.Event) -> Callable[[int, object], None]:
    """A signal handler that sets ``stop``, safe however signals arrive.

    ``Event.set`` takes a lock: a handler calling it can interrupt the same thread inside ``set`` or
    ``wait`` (a second signal while the first is handled, as the parent-death SIGTERM and a SIGHUP
    may come together) and wait for that lock forever. So the handler only puts on a
    ``SimpleQueue`` (whose ``put`` is reentrant) and a daemon thread sets the event.
    """
    requests: queue.SimpleQueue[int] = queue.SimpleQueue()

    def relay() -> None:
        requests.get()
        stop.set()

    threading.Thread(target=relay, name="stop-on-signal", daemon=True).start()
    return lambda signum, frame: requests.put_nowait(signum)


def stop_on_signals(stop: threading.Event) -> None:
    """SIGINT, SIGTERM and SIGHUP set ``stop``."""
    handler = stop_handler(stop)
    for sig in STOP_SIGNALS:
        signal.signal(sig, handler)


def die_with_parent(parent: int | None = None) -> None:
    """In a freshly started child: SIGTERM when the parent process dies (Linux; elsewhere nothing).

    Meant as ``subprocess.Popen(preexec_fn=die_with_parent)``; it also covers a parent that died
    before the call (the child is then already adopted by another process). ``parent`` is the pid of
    the process that started this one, when the call comes later than the fork (a pool worker's
    initializer); by default the parent at the call.
    """
    if not sys.platform.startswith("linux"):
        return
    parent = os.getppid() if parent is None else parent
    libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
    if os.getppid() != parent:
        os.kill(os.getpid(), signal.SIGTERM)

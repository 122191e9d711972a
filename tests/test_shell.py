"""What every process shell shares (fleet/net/shell.py): stopping on signals without deadlock."""

from __future__ import annotations

import signal
import threading

from fleet.net.shell import stop_handler


def test_a_signal_that_interrupts_the_events_own_lock_still_stops_and_never_deadlocks():
    stop = threading.Event()
    handler = stop_handler(stop)
    # A signal handler runs in the main thread between two bytecodes: inside Event.set or wait,
    # with the event's lock held. Calling set() there would wait for that lock forever.
    with stop._cond:
        handler(signal.SIGTERM, None)
        handler(signal.SIGHUP, None)  # a second signal while the first is handled
        assert not stop.is_set()  # nothing was set under the held lock …
    assert stop.wait(5)  # … the relay sets it once the lock is free

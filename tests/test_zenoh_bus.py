"""fleet.net.zenoh_bus.ZenohBus on real loopback Zenoh sessions: closing while samples keep arriving."""

from __future__ import annotations

import threading

import pytest

from fleet.net.transport import ZenohSettings, free_port, loopback_endpoint, open_session
from fleet.net.zenoh_bus import ZenohBus

pytestmark = pytest.mark.slow  # real Zenoh sessions on loopback


def test_closing_while_a_flood_arrives_drops_the_late_callbacks_quietly(capfd):
    """As the world closes its bus and then its session at the end of a run while a client still
    puts, each sample answered by a put of the bus's own (a bad_message event): nothing raises,
    nothing is printed."""
    endpoint = loopback_endpoint(free_port())
    with open_session(ZenohSettings(listen=(endpoint,), mode="router")) as world:
        flooder = open_session(ZenohSettings(connect=(endpoint,), mode="client"))
        bus = ZenohBus(world)
        answered = threading.Semaphore(0)
        bus.subscribe("fleet/r/**", lambda key, payload, _s: (bus.put("fleet/r/events", payload), answered.release()),
                      remote=True)
        stop = threading.Event()

        def flood() -> None:
            publisher = flooder.declare_publisher("fleet/r/usv/A/cmd")
            while not stop.is_set():
                publisher.put(b"\xc1")

        flooding = threading.Thread(target=flood)
        flooding.start()
        try:
            for _ in range(1000):  # the flood is being answered
                assert answered.acquire(timeout=30), "the flood did not arrive"
            bus.close()
            world.close()
        finally:
            stop.set()
            flooding.join()
            flooder.close()
    err = capfd.readouterr().err
    assert "Traceback" not in err and "borrowed" not in err, err[-2000:]

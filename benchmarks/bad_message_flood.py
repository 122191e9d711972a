"""A flood of malformed messages during a run: its wall time against a clean run's.

`fleet run paper-formation --insecure` as real processes (the open router lets a plain client put
what the world's own checks then refuse); in the flooded run a client of the world's router puts
FLOOD random 32-byte payloads on a vessel's command key over FLOOD_S seconds once the run has
started. Prints each run's wall time, the bad messages the summary counts and the bad_message
events published for them, clean and flooded runs interleaved.

    python benchmarks/bad_message_flood.py [--repeat 2] [--flood 20000]
"""

from __future__ import annotations

import argparse
import json
import random
import subprocess
import sys
import tempfile
import threading
import time

import zenoh

from fleet.net.transport import ZenohSettings, free_port, loopback_endpoint, open_session
from fleet.protocol import Keys

FLOOD_S = 2.0


def run(runs: str, name: str, flood: int) -> tuple[float, int, int]:
    """(wall time s, bad messages counted, bad_message events) of one run, flooded if ``flood``."""
    port = free_port()
    t0 = time.perf_counter()
    proc = subprocess.Popen([sys.executable, "-m", "fleet", "run", "paper-formation", "--json", "--no-progress",
                             "--port", str(port), "--runs", runs, "--run", name, "--insecure"],
                            stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    if flood:
        while True:
            try:
                session = open_session(ZenohSettings(connect=(loopback_endpoint(port),), mode="client"))
                break
            except RuntimeError:
                assert proc.poll() is None, "the run ended before its router listened"
        started = threading.Event()
        with session, session.declare_subscriber(Keys(name).clock, lambda sample: started.set()):
            started.wait(120)
            publisher = session.declare_publisher(Keys(name).cmd("A"), congestion_control=zenoh.CongestionControl.BLOCK)
            rng, t1 = random.Random(1), time.perf_counter()
            for i in range(flood):
                publisher.put(rng.randbytes(32))
                time.sleep(max(0.0, t1 + (i + 1) * FLOOD_S / flood - time.perf_counter()))  # pacing the flood
            out, _ = proc.communicate()
    else:
        out, _ = proc.communicate()
    summary = json.loads(out)
    return time.perf_counter() - t0, summary["bad_messages"], summary["events"].get("bad_message", 0)


def main(repeat: int, flood: int) -> None:
    with tempfile.TemporaryDirectory() as runs:
        for i in range(repeat):
            for n in (0, flood):
                wall, bad, events = run(runs, f"flood-{i}-{n}", n)
                print(f"{'flooded' if n else 'clean':8} {wall:6.2f} s   {bad} bad messages in {events} events", flush=True)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--flood", type=int, default=20_000)
    args = parser.parse_args()
    main(args.repeat, args.flood)

"""Print the SHA-256 of the true trajectories of every built-in scenario, run in process.

A change that must not change a number (a refactoring, a speed-up) leaves every line as it was:
run it before and after and compare. ``--set KEY=VALUE`` applies the overrides of ``fleet run``
to every scenario (e.g. ``--set 'brain="pid"'``).

    python tools/truth_hashes.py [SCENARIO ...] [--set KEY=VALUE ...]
"""

from __future__ import annotations

import argparse
import hashlib
import time

from fleet.run.inprocess import MemorySink, run_inprocess
from fleet.run.sweep import overridden, parse_set
from fleet.scenario import builtin_names, builtin_text, parse_scenario


def truth_digest(messages: list[tuple[str, bytes, int]]) -> tuple[str, int]:
    """(SHA-256 prefix of the truths' keys and payloads in log order, number of truths)."""
    h, n = hashlib.sha256(), 0
    for key, payload, _ in messages:
        if key.endswith("/truth"):
            h.update(key.encode())
            h.update(payload)
            n += 1
    return h.hexdigest()[:16], n


def main(names: list[str], sets: list[str]) -> None:
    overrides = [parse_set(s) for s in sets]
    for name in names or builtin_names():
        sc = parse_scenario(overridden(builtin_text(name), overrides) if overrides else builtin_text(name), name)
        sink = MemorySink()
        t0 = time.perf_counter()
        run_inprocess(sc, sink=sink)
        digest, n = truth_digest(sink.messages)
        print(f"{name:28s} {digest}  {n:6d} truths  {time.perf_counter() - t0:6.1f} s", flush=True)


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("names", nargs="*", help="built-in scenarios (default: all)")
    ap.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    args = ap.parse_args()
    main(args.names, args.sets)

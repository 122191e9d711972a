"""A vessel agent written only from the wire contract (docs/design.md, "An agent in any language").

It imports zenoh and msgpack and nothing of usv-fleet, as an agent in C++, Rust or MATLAB would: it
joins the world's router as a Zenoh client, declares its liveliness token, answers every
observation with a status and a command, and ends when the world's token goes. Its brain is a PD
law to a goal pose in the body frame, through the thrust allocation of eq. 7–8; it announces
``docking`` with its latch armed until the latch sensor says it is moored, then ``docked``. Start
the fleet first:

    fleet run paper-docking-mismatch --external A --run demo --port 7450
    python examples/foreign_agent.py --connect tcp/127.0.0.1:7450 --run demo --vessel A --goal 2 0 0 \
        --zenoh-config "$XDG_RUNTIME_DIR/usv-fleet/demo.credentials/vessel-A.json5"

(the path the fleet prints for vessel A). Its token names no session, so the world binds its keys
to none: it may put without source info.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time

import msgpack
import zenoh

A, B, THRUST_MAX = 0.45, 0.9, 6.0  # m, m, N: the thruster spacings and bound of [model] (the paper's)
KP, KD, KP_PSI, KD_PSI = 1.5, 8.0, 2.0, 1.5  # N/m, N·s/m, N·m/rad, N·m·s/rad


def allocate(X: float, Y: float, N: float) -> list[float]:
    """Thrusts [f1 left, f2 right, f3 front, f4 rear] (N) of the body wrench [X, Y, N] (eq. 7–8):
    f1 + f2 = X, f3 + f4 = Y, a/2 (f1 − f2) + b/2 (f3 − f4) = N (least squares), all scaled to ±max."""
    d = N / ((A / 2) ** 2 + (B / 2) ** 2)
    f = [(X + A / 2 * d) / 2, (X - A / 2 * d) / 2, (Y + B / 2 * d) / 2, (Y - B / 2 * d) / 2]
    peak = max(abs(v) for v in f)
    return [v * THRUST_MAX / peak for v in f] if peak > THRUST_MAX else f


def decide(obs: dict, goal: tuple[float, float, float]) -> tuple[dict, dict]:
    """(status, command) answering one observation."""
    x, y, psi, u, v, r = obs["nav"]
    dx, dy = goal[0] - x, goal[1] - y
    ex, ey = math.cos(psi) * dx + math.sin(psi) * dy, -math.sin(psi) * dx + math.cos(psi) * dy  # W → B
    epsi = (goal[2] - psi + math.pi) % (2 * math.pi) - math.pi
    thrust = allocate(KP * ex - KD * u, KP * ey - KD * v, KP_PSI * epsi - KD_PSI * r)
    docked = obs["latched_to"] is not None
    phase = "docked" if docked else "docking"
    status = {"v": 1, "tick": obs["tick"], "phase": phase, "attempt": 1, "solve_ms": 0.0, "solver_ok": True,
              "cost": math.hypot(ex, ey), "ref": list(goal), "pred": [], "formation_error": None}
    cmd = {"v": 1, "tick": obs["tick"], "thrust": thrust, "latch": True,  # the latch armed: an actuator
           "phase": phase, "attempt": 1, "docked_to": obs["latched_to"]}
    return status, cmd


def open_session(endpoint: str, config: str | None, timeout_s: float) -> zenoh.Session:
    """A client session to the world's router, as the vessel's user of ``config`` if given (a Zenoh
    JSON5 file with its user and password), retried while the router starts."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            conf = zenoh.Config.from_file(config) if config else zenoh.Config()
            conf.insert_json5("mode", '"client"')
            conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
            conf.insert_json5("connect/timeout_ms", "1000")
            conf.insert_json5("connect/exit_on_failure", "true")
            conf.insert_json5("scouting/multicast/enabled", "false")
            return zenoh.open(conf)
        except Exception:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def main(endpoint: str, config: str | None, run: str, vessel: str, goal: tuple[float, float, float]) -> int:
    prefix = f"fleet/{run}"
    world_gone, world_seen = threading.Event(), threading.Event()
    with open_session(endpoint, config, 60.0) as session:
        def on_world(sample: zenoh.Sample) -> None:
            (world_seen if sample.kind == zenoh.SampleKind.PUT else world_gone).set()

        def on_obs(sample: zenoh.Sample) -> None:
            status, cmd = decide(msgpack.unpackb(sample.payload.to_bytes()), goal)
            session.put(f"{prefix}/usv/{vessel}/status", msgpack.packb(status))  # status first, then the command
            session.put(f"{prefix}/usv/{vessel}/cmd", msgpack.packb(cmd))

        watch = session.liveliness().declare_subscriber(f"{prefix}/alive/world", on_world, history=True)
        sub = session.declare_subscriber(f"{prefix}/usv/{vessel}/obs", on_obs)  # before the token
        token = session.liveliness().declare_token(f"{prefix}/alive/usv/{vessel}")
        print(f"agent {vessel} of run {run}: connected to {endpoint}", file=sys.stderr, flush=True)
        if not world_seen.wait(60.0):
            print(f"error: no world of run {run} alive after 60 s", file=sys.stderr)
            return 1
        world_gone.wait()  # the world's token goes when the run is over (or the world died)
        token.undeclare()
        sub.undeclare()
        watch.undeclare()
    return 0


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--connect", required=True, help="the world's Zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    ap.add_argument("--zenoh-config", metavar="FILE",
                    help="the vessel's credentials, which `fleet run --external ID` prints (none: --insecure)")
    ap.add_argument("--run", required=True, help="the run id")
    ap.add_argument("--vessel", required=True, help="the vessel id")
    ap.add_argument("--goal", nargs=3, type=float, default=(2.0, 0.0, 0.0), metavar=("X", "Y", "PSI"),
                    help="the pose to reach and hold, in W (m, rad)")
    args = ap.parse_args()
    sys.exit(main(args.connect, args.zenoh_config, args.run, args.vessel, tuple(args.goal)))

"""Finding the runs going on: a file per run, written by its world (docs/design.md, "Finding the run").

A world that listens writes ``<runtime dir>/<run>.json`` — the run id, the endpoints it listens on,
its Zenoh id, its pid, the scenario, the log and when it started — and removes it when it exits. The
runtime dir is ``$USV_FLEET_RUNTIME``, else ``$XDG_RUNTIME_DIR/usv-fleet``, else
``/tmp/usv-fleet-<uid>`` (mode 0700; files 0600). A record whose process is gone (a killed world) is
stale: it is skipped and removed. Tools given no endpoint reach the newest live run (or the one
``--run`` names) at its endpoint, and check that the router they reached is that run's world.

A run that ``fleet run`` secured keeps its credentials beside, in ``<runtime dir>/<run>.credentials/``
(:func:`fleet.net.security.for_run`), with the pid of the launcher that owns them: a tool of the
same user takes the observer's from there (:func:`fleet.net.security.observer_config`); the folder
of a launcher that is gone is removed with the stale records.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from dataclasses import asdict, dataclass
from pathlib import Path

import zenoh

from fleet.protocol import Keys, check_run_id

OWNER_FILE = "owner"  # in a run's credentials folder: the pid of the launcher that made them
WORLD_CHECK_S = 1.0  # s to see a world's liveliness token behind a default endpoint


@dataclass(frozen=True)
class RunRecord:
    """Where a run going on can be reached."""

    run: str
    endpoints: tuple[str, ...]
    zid: str  # the world's Zenoh id: the router a tool must reach
    pid: int
    scenario: str
    log: str
    started: float  # Unix time

    @property
    def connect_endpoints(self) -> tuple[str, ...]:
        """Where a tool on this host connects: a wildcard listening address as loopback."""
        return tuple(e.replace("/0.0.0.0:", "/127.0.0.1:").replace("/[::]:", "/[::1]:") for e in self.endpoints)

    def to_json(self) -> str:
        return json.dumps({**asdict(self), "endpoints": list(self.endpoints)})

    @classmethod
    def from_json(cls, text: str) -> RunRecord:
        data = json.loads(text)
        return cls(run=check_run_id(str(data["run"])), endpoints=tuple(str(e) for e in data["endpoints"]),
                   zid=str(data["zid"]), pid=int(data["pid"]), scenario=str(data["scenario"]),
                   log=str(data["log"]), started=float(data["started"]))


def runtime_dir() -> Path:
    if "USV_FLEET_RUNTIME" in os.environ:
        return Path(os.environ["USV_FLEET_RUNTIME"])
    if os.environ.get("XDG_RUNTIME_DIR"):
        return Path(os.environ["XDG_RUNTIME_DIR"]) / "usv-fleet"
    return Path(tempfile.gettempdir()) / f"usv-fleet-{os.getuid()}"


def record_path(run: str) -> Path:
    return runtime_dir() / f"{check_run_id(run)}.json"


def credentials_dir(run: str) -> Path:
    """Where ``fleet run`` keeps run ``run``'s credentials on this host."""
    return runtime_dir() / f"{check_run_id(run)}.credentials"


def credentials_owner(folder: Path) -> int | None:
    """The pid of the launcher that owns a credentials folder (None: no folder, or unreadable)."""
    try:
        return int((folder / OWNER_FILE).read_text())
    except (OSError, ValueError):
        return None


def publish(record: RunRecord) -> Path:
    """Write the run's record (atomically) and return its path."""
    directory = runtime_dir()
    directory.mkdir(mode=0o700, parents=True, exist_ok=True)
    path = record_path(record.run)
    tmp = path.with_name(f".{path.name}.{os.getpid()}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(record.to_json())
    os.replace(tmp, path)
    return path


def withdraw(run: str) -> None:
    """Remove the run's record if this process wrote it (another world may reuse a run id)."""
    path = record_path(run)
    try:
        if RunRecord.from_json(path.read_text()).pid == os.getpid():
            path.unlink()
    except (OSError, ValueError, KeyError, TypeError):
        pass


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True  # someone else's process: alive
    return True


def live_runs() -> list[RunRecord]:
    """The runs going on, newest first; stale or unreadable records are removed."""
    directory = runtime_dir()
    records = []
    for path in directory.glob("*.json") if directory.is_dir() else ():
        try:
            record = RunRecord.from_json(path.read_text())
        except (OSError, ValueError, KeyError, TypeError):
            record = None
        if record is None or not pid_alive(record.pid):
            path.unlink(missing_ok=True)
            continue
        records.append(record)
    for folder in directory.glob("*.credentials") if directory.is_dir() else ():
        owner = credentials_owner(folder)
        if owner is not None and not pid_alive(owner):  # its launcher was killed: nothing removed them
            shutil.rmtree(folder, ignore_errors=True)
    return sorted(records, key=lambda r: r.started, reverse=True)


def find_run(run: str | None) -> RunRecord | None:
    """The live run named ``run``, or the newest one when ``run`` is None; None if there is none."""
    for record in live_runs():
        if run is None or record.run == run:
            return record
    return None


def world_alive(session: zenoh.Session, run: str | None) -> bool:
    """Whether the world of ``run`` (of any run, if None) holds its liveliness token, as seen through
    ``session`` (waits up to :data:`WORLD_CHECK_S`)."""
    keys = Keys(run) if run else Keys.every_run()
    replies = session.liveliness().get(keys.alive_world, timeout=WORLD_CHECK_S)
    return any(r.ok is not None for r in replies)


def run_is_live(session: zenoh.Session, run: str) -> bool:
    """Whether run ``run`` is going on: its world's record on this host, or its world's token behind
    ``session``."""
    return find_run(run) is not None or world_alive(session, run)


def foreign_router(session: zenoh.Session, record: RunRecord | None, run: str | None, where: str) -> str | None:
    """Why the router ``session`` reached is not the fleet's (None if it is), in one line.

    With a run record the router must be that run's world (its Zenoh id); without one (the default
    endpoint) some fleet world must be behind it (``run``'s, if given): another Zenoh router on the
    port — a zenohd, a ROS 2 router — serves no fleet run.
    """
    if record is not None:
        routers = {str(z) for z in session.info.routers_zid()}
        if record.zid in routers:
            return None
        return (f"the Zenoh router at {where} is not run {record.run}'s world (its Zenoh id is "
                f"{', '.join(sorted(routers)) or 'unknown'}, the world's is {record.zid})")
    if world_alive(session, run):
        return None
    whose = f"run {run}" if run else "any fleet run"
    return (f"the Zenoh router at {where} serves no world of {whose} (a zenohd or ROS 2 router?): "
            "start a run, or give --connect")

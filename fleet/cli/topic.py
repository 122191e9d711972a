"""``fleet topic list|echo|hz`` and ``fleet ps``: look at a live fleet, as ``ros2 topic`` / ``ros2 node``.

Mounted by :mod:`fleet.cli`: ``app.add_typer(topic_app, name="topic")`` and ``app.command("ps")(ps)``.
Every command joins the fleet's Zenoh network as a client: at the endpoints given, else at the run
going on (the record its world writes, fleet/net/discovery.py), else at the default endpoint, where
a router that is no fleet world is refused. Nothing there → one line on stderr and exit 1; bad
input → exit 2.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from enum import Enum
from typing import Annotated, Any

import typer
import zenoh

from fleet.bus import check_key_expr
from fleet.cli.common import FAILED, fail, run_option
from fleet.net import discovery, processes, security, topics
from fleet.net.transport import DEFAULT_ENDPOINT, ZenohSettings, open_session
from fleet.protocol import ROOT, ProcessInfo, parse_key, run_of

CONNECT_TIMEOUT_MS = 2000  # fail fast, rather than retry forever in the background


class Mode(str, Enum):
    peer = "peer"
    client = "client"


Connect = Annotated[list[str] | None, typer.Option(
    "--connect", "-e", metavar="ENDPOINT",
    help="Zenoh endpoint to connect to (repeatable). Default: the run going on on this host (the newest, "
         f"or --run's), else {DEFAULT_ENDPOINT}; a router there that is no fleet world is refused.")]
Listen = Annotated[list[str] | None, typer.Option(
    "--listen", "-l", metavar="ENDPOINT", help="Zenoh endpoint to listen on (repeatable).")]
ModeOpt = Annotated[Mode | None, typer.Option(
    "--mode", help="Zenoh session mode (default: client when connecting, which sees every process "
                   "through the world's router; peer when only listening).")]
Timeout = Annotated[float, typer.Option(
    "--timeout", min=0.1, metavar="S", help="Give up if nothing arrives within S seconds.")]
Run = Annotated[str | None, typer.Option("--run", callback=run_option,
                                         help="Only this run id (default: every run).")]
ZenohConfig = Annotated[Path | None, typer.Option(
    "--zenoh-config", metavar="FILE", exists=True, dir_okay=False,
    help="Zenoh JSON5 config (TLS, user/password, e.g. from `fleet secure`); its endpoints are used "
         "unless --connect/--listen are given.")]


@contextmanager
def _session(connect: list[str] | None, listen: list[str] | None, mode: Mode | None,
             config: Path | None = None, run: str | None = None) -> Iterator[tuple[zenoh.Session, str | None]]:
    """A session to the fleet and the run to look at: the given endpoints (and ``run``), else the
    run going on (the newest, or ``run``; fleet/net/discovery.py) — a secured one as its observer,
    who may look at that run only — else the default endpoint; never a foreign router by mistake."""
    chosen = connect or listen or config
    record = None if chosen else discovery.find_run(run)
    observer = None
    if record is not None:
        endpoints = record.connect_endpoints
        observer = security.observer_config(record.run)  # a secured run: its read-only user
        config = Path(observer) if observer else None
        typer.echo(f"run {record.run} ({record.scenario}) at {', '.join(endpoints)}"
                   + (" as its observer" if observer else ""), err=True)
    else:
        endpoints = tuple(connect or ([] if listen or config else [DEFAULT_ENDPOINT]))
    if mode is None:
        mode = Mode.client if endpoints or config else Mode.peer
    settings = ZenohSettings(
        connect=endpoints, listen=tuple(listen or ()), mode=mode.value,
        config_file=str(config) if config else None,
        extra={"connect/timeout_ms": str(CONNECT_TIMEOUT_MS), "connect/exit_on_failure": "true"}
        if endpoints else {},
    )
    try:
        session = open_session(settings)
    except RuntimeError as exc:
        if "Unable to connect" in str(exc):
            where = ", ".join(endpoints) or f"the endpoints of {config}"
            secured = security.secured_run_at(endpoints) if config is None else None
            if secured is not None:
                fail(f"the router at {where} admits only run {secured.run}'s users: give --zenoh-config "
                     f"{security.observer_config(secured.run)} (its observer), or no --connect", FAILED)
            fail(f"no Zenoh peer reachable at {where} ({mode.value} mode)", FAILED)
        fail(str(exc).split(" at /")[0], FAILED)  # drop the Rust source location
    with session:
        if not chosen:
            reason = discovery.foreign_router(session, record, run, ", ".join(endpoints))
            if reason is not None:
                fail(reason, FAILED)
        yield session, record.run if observer else run


def _scoped(key_expr: str, run: str | None) -> str:
    """``key_expr`` within run ``run`` when it names none (``fleet/*/…``, ``fleet/**``): what an observer
    may subscribe to."""
    parts = key_expr.split("/")
    if run is None or run_of(key_expr) is not None or parts[0] != ROOT or len(parts) < 2:
        return key_expr
    return "/".join([ROOT, run, *parts[1:]] if parts[1] == "**" else [ROOT, run, *parts[2:]])


def _key_expr(value: str) -> str:
    try:
        return check_key_expr(value)
    except ValueError as exc:
        raise typer.BadParameter(str(exc)) from None


topic_app = typer.Typer(
    help="List, echo and measure the fleet's live Zenoh topics (like `ros2 topic`).",
    no_args_is_help=True,
)


@topic_app.command("list")
def list_(
    run: Run = None,
    duration: Annotated[float, typer.Option(
        "--duration", "-d", min=0.1, metavar="S", help="Listen for S seconds.")] = 3.0,
    connect: Connect = None, listen: Listen = None, mode: ModeOpt = None, zenoh_config: ZenohConfig = None,
) -> None:
    """Listen for a while and list every key with its type, rate, bandwidth and publishers.

    A publisher is the Zenoh session its samples say they come from, named with the process that
    claims it when asked (`fleet ps`): e.g. usv/A (zid 3f1a…); a session no process claims (a
    `fleet bag play`) shows as its Zenoh id. Samples that carry no source at all (a foreign tool's)
    are marked (inferred): named from the key space. Samples from a session that the key's speaker
    (the key table's: the world, or that vessel's agent) does not claim are counted apart, in red:
    a process speaking on another's key, or a replay.
    """
    from fleet.cli.report import console
    from rich.markup import escape
    from rich.table import Table

    with _session(connect, listen, mode, zenoh_config, run) as (session, run):
        found = topics.list_topics(session, duration, run)
    if not found:
        fail(f"no fleet messages on {topics.subscription_scope(run)} within {duration:g} s", FAILED)
    table = Table("key", "type", "count", "rate Hz", "bandwidth", "publishers", box=None)
    for t in found:
        apart = f"  [red]{t.not_the_speaker} not from the key's speaker[/red]" if t.not_the_speaker else ""
        table.add_row(t.key, t.msg_type or "?", str(t.count), f"{t.rate_hz:.1f}",
                      _bandwidth(t.bandwidth_bps), escape(", ".join(map(str, t.publishers))) + apart)
    console().print(table)


def _bandwidth(bps: float) -> str:
    return f"{bps / 1000:.1f} kB/s" if bps >= 1000 else f"{bps:.0f} B/s"


@topic_app.command()
def echo(
    key_expr: Annotated[str, typer.Argument(
        callback=_key_expr, help="e.g. fleet/<run>/usv/A/cmd, fleet/*/events")],
    once: Annotated[bool, typer.Option("--once", help="Print one message and exit.")] = False,
    field: Annotated[str | None, typer.Option(
        "--field", "-f", metavar="F", help="Only this field, dotted: nav.0, thrust, neighbours.0.dx")] = None,
    count: Annotated[int | None, typer.Option(
        "--count", "-n", min=1, metavar="N", help="Exit after N messages.")] = None,
    timeout: Timeout = 3.0,
    connect: Connect = None, listen: Listen = None, mode: ModeOpt = None, zenoh_config: ZenohConfig = None,
) -> None:
    """Print each message on KEY_EXPR as one JSON line: {"key", "type", "msg"}.

    A payload that does not decode as its key's type prints as {"key", "type", "bad_message"}.
    """
    info = parse_key(key_expr)
    if field is not None and info is not None and field.split(".")[0] not in info.msg_type.model_fields:
        raise typer.BadParameter(f"{info.msg_type.msg_name} has no field {field.split('.')[0]!r}",
                                 param_hint="--field")
    with _session(connect, listen, mode, zenoh_config, run_of(key_expr)) as (session, scope):
        key_expr = _scoped(key_expr, scope)
        try:
            n = topics.echo(session, key_expr, _print_json, once=once, field=field, count=count,
                          first_timeout_s=timeout)
        except KeyboardInterrupt:  # the usual way to stop an echo
            return
    if n == 0:
        fail(f"no fleet messages on {key_expr} within {timeout:g} s", FAILED)


def _print_json(record: dict[str, Any]) -> None:
    typer.echo(json.dumps(record, separators=(",", ":")))


@topic_app.command()
def hz(
    key_expr: Annotated[str, typer.Argument(
        callback=_key_expr, help="Key expression; all matching keys count as one stream.")],
    window: Annotated[int, typer.Option(
        "--window", "-w", min=1, metavar="N", help="Statistics over the last N periods.")] = 10_000,
    duration: Annotated[float | None, typer.Option(
        "--duration", "-d", min=0.1, metavar="S", help="Stop after S seconds (default: at Ctrl-C).")] = None,
    timeout: Timeout = 3.0,
    connect: Connect = None, listen: Listen = None, mode: ModeOpt = None, zenoh_config: ZenohConfig = None,
) -> None:
    """Print the average rate of KEY_EXPR every second, with min/max/std of the period."""
    with _session(connect, listen, mode, zenoh_config, run_of(key_expr)) as (session, scope):
        key_expr = _scoped(key_expr, scope)
        try:
            stats = topics.measure_rate(session, key_expr, window, duration_s=duration,
                                      first_timeout_s=timeout, on_update=_print_rate)
        except KeyboardInterrupt:
            return
    if stats is None:
        fail(f"fewer than two messages on {key_expr} (none within {timeout:g} s)", FAILED)
    _print_rate(stats)


def _print_rate(s: topics.RateStats) -> None:
    typer.echo(f"average rate: {s.rate_hz:.3f}\n\tmin: {s.min_period_s:.3f}s max: {s.max_period_s:.3f}s "
               f"std dev: {s.std_period_s:.5f}s window: {s.window}")


def ps(
    run: Run = None,
    timeout: Annotated[float, typer.Option(
        "--timeout", min=0.1, metavar="S",
        help="Wait at most S seconds for the answers (they take milliseconds; a process that does not "
             "answer makes ps wait all of it).")] = 1.0,
    as_json: Annotated[bool, typer.Option("--json", help="Print the processes as JSON instead of a table.")] = False,
    connect: Connect = None, listen: Listen = None, mode: ModeOpt = None, zenoh_config: ZenohConfig = None,
) -> None:
    """Ask every world and vessel agent who it is and where it is (like `ros2 node list` / `ps`).

    One Zenoh query on fleet/<run>/ps/**: each process answers at once from its latest state, even
    while the lockstep waits for a stopped agent. A process whose liveliness token is present but
    that does not answer within the timeout is listed as "no answer". Lag is the world's tick minus
    the vessel's latest observation tick.
    """
    from fleet.cli.report import console
    from rich.table import Table

    with _session(connect, listen, mode, zenoh_config, run) as (session, run):
        view = processes.list_processes(session, run, timeout)
    if view.empty:
        keys = topics.subscription_scope(run).removesuffix("/**")
        fail(f"no fleet process answered on {keys}/ps/** and no liveliness token on {keys}/alive/** "
             f"within {timeout:g} s", FAILED)
    if as_json:
        typer.echo(json.dumps([{"run": p.run, "process": p.process, "alive": p.alive,
                                "info": p.info.model_dump(mode="json") if p.info else None}
                               for p in view.processes], indent=2))
        return
    table = Table("process", "run", "state", "pid", "host", "zid", "tick", "t", "lag", "brain", "phase", "attempt",
                  "solve ms", "notes", box=None)
    for p in view.processes:
        if p.info is None:
            table.add_row(p.process, p.run, "no answer", *["-"] * 10, f"token present, no answer within {timeout:g} s")
            continue
        i, world_tick = p.info, view.world_tick(p.run)
        lag = world_tick - i.tick if world_tick is not None and p.process != "world" else None
        table.add_row(p.process, p.run, i.state if p.alive else f"{i.state} (no token)", str(i.pid), i.host,
                      f"{i.zid[:8]}…", str(i.tick), f"{i.t:.1f}", *(
                          "-" if x is None else str(x) for x in (lag, i.brain, i.phase, i.attempt)),
                      "-" if i.solve_ms is None else f"{i.solve_ms:.1f}", _notes(i))
    console().print(table)


def _notes(i: ProcessInfo) -> str:
    """What else a process said: the world its scenario, fleet and log; anyone its bad messages."""
    notes = []
    if i.process == "world":
        notes.append(f"{i.scenario} {i.mode}, {i.alive}/{i.vessels} alive")
        if i.waiting_for:
            notes.append(f"waiting for {', '.join(i.waiting_for)}")
        if i.lost:
            notes.append(f"lost {', '.join(i.lost)}")
        if i.late_cmds:
            notes.append(f"{i.late_cmds} late cmds")
    elif i.solver_ok is False:
        notes.append("solver failed")
    if i.bad_messages:
        notes.append(f"{i.bad_messages} bad messages")
    if i.log:
        notes.append(f"log {i.log}")
    return ", ".join(notes)

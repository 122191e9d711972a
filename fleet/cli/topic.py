"""``fleet topic list|echo|hz`` and ``fleet ps``: look at a live fleet, as ``ros2 topic`` / ``ros2 node``.

Mounted by :mod:`fleet.cli`: ``app.add_typer(topic_app, name="topic")`` and ``app.command("ps")(ps)``.
Every command joins the fleet's Zenoh network as a client that connects to the launcher's port
unless told otherwise. Nothing there → one line on stderr and exit 1; bad input → exit 2.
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
from fleet.net import live
from fleet.net.transport import DEFAULT_ENDPOINT, ZenohSettings, open_session
from fleet.protocol import parse_key

CONNECT_TIMEOUT_MS = 2000  # fail fast, rather than retry forever in the background


class Mode(str, Enum):
    peer = "peer"
    client = "client"


Connect = Annotated[list[str] | None, typer.Option(
    "--connect", "-e", metavar="ENDPOINT",
    help=f"Zenoh endpoint to connect to (repeatable). Default {DEFAULT_ENDPOINT} unless --listen is given.")]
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
             config: Path | None = None) -> Iterator[zenoh.Session]:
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
            fail(f"no Zenoh peer reachable at {where} ({mode.value} mode)", FAILED)
        fail(str(exc).split(" at /")[0], FAILED)  # drop the Rust source location
    with session:
        yield session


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

    Publishers marked (inferred) are named from the key space: Zenoh carries no source by default.
    """
    from rich.console import Console
    from rich.table import Table

    with _session(connect, listen, mode, zenoh_config) as session:
        topics = live.list_topics(session, duration, run)
    if not topics:
        fail(f"no fleet messages on {live.subscription_scope(run)} within {duration:g} s", FAILED)
    table = Table("key", "type", "count", "rate Hz", "bandwidth", "publishers", box=None)
    for t in topics:
        who = ", ".join(t.publishers)
        table.add_row(t.key, t.msg_type or "?", str(t.count), f"{t.rate_hz:.1f}",
                      _bandwidth(t.bandwidth_bps), f"{who} (inferred)" if t.publishers_inferred else who)
    Console().print(table)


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
    with _session(connect, listen, mode, zenoh_config) as session:
        try:
            n = live.echo(session, key_expr, _print_json, once=once, field=field, count=count,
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
    with _session(connect, listen, mode, zenoh_config) as session:
        try:
            stats = live.measure_rate(session, key_expr, window, duration_s=duration,
                                      first_timeout_s=timeout, on_update=_print_rate)
        except KeyboardInterrupt:
            return
    if stats is None:
        fail(f"fewer than two messages on {key_expr} (none within {timeout:g} s)", FAILED)
    _print_rate(stats)


def _print_rate(s: live.RateStats) -> None:
    typer.echo(f"average rate: {s.rate_hz:.3f}\n\tmin: {s.min_period_s:.3f}s max: {s.max_period_s:.3f}s "
               f"std dev: {s.std_period_s:.5f}s window: {s.window}")


def ps(
    run: Run = None,
    timeout: Annotated[float, typer.Option(
        "--timeout", min=0.1, metavar="S", help="Wait at most S seconds for every live process to report.")] = 3.0,
    connect: Connect = None, listen: Listen = None, mode: ModeOpt = None, zenoh_config: ZenohConfig = None,
) -> None:
    """Show the live fleet: each world and vessel agent, its phase, attempt, tick and lag.

    Lag is the world's tick minus the vessel's latest status tick. Alive means its Zenoh
    liveliness token is present.
    """
    from rich.console import Console
    from rich.table import Table

    with _session(connect, listen, mode, zenoh_config) as session:
        view = live.live_fleet(session, run, timeout)
    if view.empty:
        fail(f"no fleet processes alive and no fleet messages on {live.subscription_scope(run)} "
             f"within {timeout:g} s", FAILED)
    table = Table("process", "run", "alive", "phase", "attempt", "tick", "lag", box=None)
    for r in view.runs:
        for p in ((r.world,) if r.world else ()) + r.vessels:
            table.add_row(p.process, r.run, "yes" if p.alive else "no", *(
                "-" if x is None else str(x) for x in (p.phase, p.attempt, p.tick, p.lag_ticks)))
    Console().print(table)

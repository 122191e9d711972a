"""``fleet bag``: inspect, replay, plot and export recorded runs (like ``ros2 bag``).

Mounted by :mod:`fleet.cli` as ``app.add_typer(bag_app, name="bag")``. Every failure is one line on
stderr naming the cause: exit status 2 for bad input (a missing or unreadable log, bad options), 1
when the work itself fails (a live view that cannot start). Plotting imports matplotlib, only inside ``fleet bag plot``.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Optional

import typer

from fleet.cli.common import FAILED, INTERRUPTED, fail, json_text, run_option
from fleet.cli.view import ViewHost, ViewPort
from fleet.view import DEFAULT_HOST, DEFAULT_PORT as DEFAULT_VIEW_PORT
from fleet.net import discovery, security
from fleet.net.transport import ZenohSettings, open_session
from fleet.protocol import Keys

if TYPE_CHECKING:  # imported where used: the processes of a fleet import this module too
    import zenoh

    from fleet import logs

bag_app = typer.Typer(
    help="Inspect, replay, plot and export recorded runs (MCAP logs written by the world).",
    no_args_is_help=True,
)

LogPath = Annotated[Path, typer.Argument(help="An MCAP log, e.g. runs/<run>.mcap.", show_default=False)]


def _checked(path: Path) -> logs.LogContents:
    from fleet import logs
    try:
        return logs.read_log(path)
    except logs.LogError as exc:
        fail(str(exc))


@bag_app.command()
def info(
    path: LogPath,
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON instead of tables.")] = False,
) -> None:
    """Summarise a log: run, scenario, time span, channels, what happened to each vessel.

    A killed world's log is summarised up to its last complete message and marked truncated.
    """
    from fleet import logs
    from fleet.cli import report

    try:
        summary = logs.log_info(path)
    except logs.LogError as exc:
        fail(str(exc))
    if as_json:
        typer.echo(json_text(summary.to_dict(), indent=2))
        return
    report.print_log_info(report.console(), summary)


def _wait_for_subscriber(session: zenoh.Session, key_expr: str, timeout_s: float) -> bool:
    """True once some subscriber matches ``key_expr`` (Zenoh matching status), within the timeout."""
    matched = threading.Event()

    def on_matching(status: zenoh.MatchingStatus) -> None:
        if status.matching:
            matched.set()

    publisher = session.declare_publisher(key_expr)
    listener = publisher.declare_matching_listener(on_matching)
    try:
        if publisher.matching_status.matching:
            matched.set()
        return matched.wait(timeout_s)
    finally:
        listener.undeclare()
        publisher.undeclare()


@bag_app.command()
def play(
    path: LogPath,
    rate: Annotated[float, typer.Option(
        "--rate", "-r", help="Playback speed: 2 = twice as fast; 0 = as fast as possible.")] = 1.0,
    loop: Annotated[bool, typer.Option("--loop", help="Start again at the end, until Ctrl-C.")] = False,
    start: Annotated[float, typer.Option(
        "--start", help="Seconds after the log's first message to start at.")] = 0.0,
    topic: Annotated[Optional[list[str]], typer.Option(
        "--topic", "-t", metavar="KEYEXPR",
        help="Replay only keys matching this Zenoh key expression, e.g. 'fleet/*/usv/A/**' (repeatable).")] = None,
    connect: Annotated[Optional[list[str]], typer.Option(
        "--connect", "-e", metavar="ENDPOINT",
        help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable).")] = None,
    listen: Annotated[Optional[list[str]], typer.Option(
        "--listen", "-l", metavar="ENDPOINT", help="Zenoh endpoint to listen on (repeatable).")] = None,
    wait: Annotated[float, typer.Option(
        "--wait", help="Seconds to wait for a subscriber on the run's keys before replaying.")] = 5.0,
    view: Annotated[bool, typer.Option(
        "--view", help="Also serve what is replayed as a live Foxglove view (see `fleet view`) with the log's "
                       "time range. It starts paused: the viewer plays, pauses, changes speed and seeks; at the "
                       "end it keeps serving until Ctrl-C.")] = False,
    view_host: ViewHost = DEFAULT_HOST,
    view_port: ViewPort = DEFAULT_VIEW_PORT,
    new_run: Annotated[Optional[str], typer.Option(
        "--run", metavar="NEW_ID", callback=run_option,
        help="Replay onto fleet/NEW_ID/... instead of the log's own run id (--topic still matches the "
             "recorded keys).")] = None,
) -> None:
    """Replay a log's recorded messages onto Zenoh with the recorded timing.

    The msgpack payloads the world published or accepted go out on their original keys
    (fleet/<run>/..., or fleet/NEW_ID/... with --run), not the viz channels nor what the world
    rejected, each with its encoding (application/msgpack;fleet.<Type>) and the player's own source
    id. A run id that is live (its world's liveliness token, or its record on this host) is refused:
    give --run with a new id.

    Multicast scouting is off: give --connect or --listen to reach the subscribers.
    """
    from fleet import logs
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from fleet.net.zenoh_bus import ZenohBus

    contents, total = _replayable(path, rate, start, topic, view)
    if not connect and not listen and not view:
        typer.echo("warning: no --connect or --listen endpoint: nothing outside this process can receive", err=True)
    session, run = _player_session(contents, connect, listen, new_run)
    sent = 0

    def advance(done: int, per_pass: int) -> None:
        nonlocal sent
        sent += 1
        progress.update(task, completed=done, total=per_pass)

    columns = (TextColumn("[bold]replaying[/]"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn())
    progress = Progress(*columns, console=Console(stderr=True))
    task = progress.add_task("replay", total=total)
    try:
        with session, ZenohBus(session) as bus:  # each key with its encoding, each put with its source
            onto = Keys(new_run).moved if new_run else None
            put = bus.put if onto is None else lambda key, payload: bus.put(onto(key) or key, payload)
            if view:
                _play_with_view(contents, put, rate, loop, start, topic, advance, progress, view_host, view_port)
                return
            if run and wait > 0 and not _wait_for_subscriber(session, Keys(run).all, wait):
                typer.echo(f"warning: no subscriber on {Keys(run).all} after {wait:g} s; replaying anyway", err=True)
            with progress:
                logs.play(contents, put, rate=rate, loop=loop, start=start, topics=topic, progress=advance)
    except KeyboardInterrupt:
        typer.echo(f"interrupted after {sent} messages", err=True)
        raise typer.Exit(INTERRUPTED) from None
    typer.echo(f"replayed {sent} messages", err=True)


def _replayable(path: Path, rate: float, start: float, topic: list[str] | None,
                view: bool) -> tuple[logs.LogContents, int]:
    """The log and how many of its messages a play replays; exit 2 on bad options or nothing to play."""
    from fleet import logs

    if not rate >= 0:  # also NaN
        fail(f"--rate must be >= 0, got {rate}")
    if not start >= 0:
        fail(f"--start must be >= 0, got {start}")
    contents = _checked(path)
    try:
        total = len(logs.replayable(contents, start, topic))
    except logs.LogError as exc:
        fail(f"--topic: {exc}")
    if total == 0:
        fail(f"{path}: no recorded message to replay" + (" matches --topic" if topic else ""))
    if view and contents.scenario() is None:
        fail(f"--view: {path} has no valid scenario record to draw it with")
    return contents, total


def _player_session(contents: logs.LogContents, connect: list[str] | None, listen: list[str] | None,
                    new_run: str | None) -> tuple[zenoh.Session, str | None]:
    """The player's session and the run it replays onto; exit 2 when that run is live."""
    secured = security.secured_run_at(connect or ())
    if secured is not None:  # its router admits the run's own processes only: a replay would go nowhere
        fail(f"the router at {', '.join(connect or ())} is run {secured.run}'s, which admits only its own "
             "processes: replay onto a network of the player's own (--listen)")
    try:
        session = open_session(ZenohSettings(connect=tuple(connect or ()), listen=tuple(listen or ())))
    except RuntimeError as exc:
        fail(str(exc))
    run = new_run or (contents.scenario_metadata or {}).get("run")
    if run and discovery.run_is_live(session, run):
        session.close()
        fail(f"run {run} is live: replaying onto it would mix the log with it; give --run NEW_ID")
    return session, run


def _play_with_view(contents: logs.LogContents, put, rate: float, loop: bool, start: float,
                    topic: list[str] | None, advance, progress, host: str, port: int) -> None:
    """Replay with ``put`` and draw on a Foxglove view whose playback controls drive the player."""
    from fleet import logs
    from fleet.view import connection_help
    from fleet.view.server import FleetView

    scenario = contents.scenario()
    assert scenario is not None
    player = logs.Player(logs.replayable(contents, start, topic), rate, loop, hold_at_end=True, paused=True)
    run = (contents.scenario_metadata or {}).get("run") or contents.path.stem
    try:
        fleet_view = FleetView(scenario, run, host, port, player)
    except RuntimeError as exc:
        fail(str(exc), FAILED)

    def emit(msg: logs.RecordedMessage) -> None:
        put(msg.topic, msg.data)
        fleet_view.feed_recorded(msg)

    with fleet_view:
        typer.echo(connection_help(fleet_view.url), err=True)
        typer.echo("paused at the start: play, pause and seek from the viewer; Ctrl-C to stop", err=True)
        with progress:
            player.run(emit, advance)


def _default_out(path: Path, what: str) -> Path:
    return path.with_name(f"{path.stem}-{what}")


def _write_files(write: Callable[[], list[Path]], when_none: str) -> None:
    """Write a log's files and print their paths, one a line; exit 2 if the log cannot be read or
    holds nothing to write (``when_none`` says so)."""
    from fleet import logs

    try:
        written = write()
    except logs.LogError as exc:
        fail(str(exc))
    if not written:
        fail(when_none)
    for p in written:
        typer.echo(str(p))


@bag_app.command()
def plot(
    path: LogPath,
    out: Annotated[Optional[Path], typer.Option(
        "--out", "-o", help="Directory for the PNG figures [default: <log>-plots next to the log].")] = None,
) -> None:
    """Plot a log as the paper's figures: trajectories (with the obstacles), distances, velocities, docking errors."""
    from fleet.logs.plot import plot_log

    _write_files(lambda: plot_log(path, out or _default_out(path, "plots")),
                 f"{path}: no truth or status messages to plot")


EXPORT_FORMATS = ("csv", "rosbag2")


@bag_app.command()
def export(
    path: LogPath,
    out: Annotated[Optional[Path], typer.Option(
        "--out", "-o", help="Output directory (default: <log>-csv or <log>-rosbag2 next to the log); "
                            "for rosbag2 it must not exist yet.")] = None,
    export_format: Annotated[str, typer.Option(
        "--format", "-f", metavar="csv|rosbag2", help="csv: CSV files; rosbag2: a ROS 2 bag (MCAP storage).")] = "csv",
) -> None:
    """Export a log to CSV files or to a ROS 2 bag.

    csv: one file per message type per vessel (truth_A.csv, …), events.csv and clock.csv.

    rosbag2: a new ROS 2 bag directory (MCAP storage) of the true motion, stamped with the simulation time.

    Per vessel: /usv/<id>/odom (nav_msgs/Odometry), /usv/<id>/thrust and /usv/<id>/disturbance (WrenchStamped),
    /usv/<id>/scan (LaserScan) of a range_scan sensor.

    For the fleet: /tf (world → usv_<id>) and /markers (MarkerArray: hulls, plans, docking lines, the fixed dock,
    the obstacles).
    """
    from fleet import logs
    if export_format not in EXPORT_FORMATS:
        fail(f"--format {export_format!r}: expected one of {', '.join(EXPORT_FORMATS)}")
    if export_format == "rosbag2":
        from fleet.logs.rosbag import export_rosbag2
        try:
            bag = export_rosbag2(path, out or _default_out(path, "rosbag2"))
        except logs.LogError as exc:
            fail(str(exc))
        typer.echo(str(bag.path))
        per_topic = ", ".join(f"{topic} {n}" for topic, n in bag.counts.items())
        typer.echo(f"{bag.message_count} messages on {len(bag.counts)} topics: {per_topic}")
        return
    _write_files(lambda: logs.export_csv(path, out or _default_out(path, "csv")),
                 f"{path}: no decodable message to export")

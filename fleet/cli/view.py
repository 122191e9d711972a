"""``fleet view``: a live Foxglove view of a run (docs/design.md, "Live view").

Mounted by :mod:`fleet.cli` as ``app.command("view")(view)``; ``fleet run --view`` starts it beside
the fleet and ``fleet bag play --view`` serves a log the same way.
"""

from __future__ import annotations

import threading
import time
from typing import TYPE_CHECKING, Annotated

import typer

from fleet.cli.common import FAILED, INTERRUPTED, ZenohConfigOpt, fail, load, run_id, zenoh_config_file
from fleet.net.transport import DEFAULT_ENDPOINT, ZenohSettings
from fleet.view import DEFAULT_HOST, DEFAULT_PORT, connection_help

if TYPE_CHECKING:
    import zenoh

    from fleet.scenario import Scenario

STARTUP_TIMEOUT_S = 60.0  # s to reach the run's router
SCENARIO_ASK_S = 2.0  # s for the run's world to answer with its scenario
WORLD_LOOK_S = 0.2  # s between looks for the run's world while it is not there

ViewHost = Annotated[str, typer.Option("--view-host", metavar="HOST", help="Address the view listens on.")]
ViewPort = Annotated[int, typer.Option(
    "--view-port", min=0, max=65535, metavar="PORT", help="TCP port of the view (0: any free one).")]


def view(
    run: Annotated[str | None, typer.Option(
        "--run", help="Run id to draw (default: the run going on on this host, the newest).")] = None,
    scenario: Annotated[str | None, typer.Option(
        "--scenario", help="The run's scenario, built-in name or TOML file (default: asked from the run's "
                           "world): hull size, dock, vessels.")] = None,
    connect: Annotated[list[str] | None, typer.Option(
        "--connect", "-e", metavar="ENDPOINT",
        help=f"Zenoh endpoint of the run's router (repeatable; default: the run's own, else {DEFAULT_ENDPOINT}).")] = None,
    zenoh_config: ZenohConfigOpt = None,
    host: ViewHost = DEFAULT_HOST,
    port: ViewPort = DEFAULT_PORT,
    quiet: Annotated[bool, typer.Option(help="Print only the view's address, on stdout, once it draws.")] = False,
) -> None:
    """Serve a live Foxglove view of a run on ws://HOST:PORT until Ctrl-C.

    Draws the hulls, the body frames, each vessel's reference and predicted path, the events, the
    fixed dock, the obstacles and each vessel's range scans — the channels the log carries — plus plots of each vessel's tracking error
    (/viz/usv/<id>/tracking) and thrust (/viz/usv/<id>/thrust). The viewer's clock is the
    simulation's. With no options it draws the run going on on this host. Waits for the run's
    router and world if they are still starting (saying so on stderr), and draws only what the world
    would count. Once subscribed, prints the view's address (ws://HOST:PORT) as one line on stdout.
    """
    from fleet.net.shell import stop_on_signals
    from fleet.net.transport import connect_retrying
    from fleet.protocol import Keys
    from fleet.view.feed import watching
    from fleet.view.server import FleetView

    from fleet.net import discovery, security

    record = None if connect or zenoh_config else discovery.find_run(run)
    if run is None and record is None:
        fail("no run going on on this host: give --run (and --connect for a run elsewhere)")
    rid = run_id(run if run is not None else record.run)
    sc = load(scenario).scenario if scenario is not None else None
    endpoints = tuple(connect or ()) or (record.connect_endpoints if record else
                                         (() if zenoh_config else (DEFAULT_ENDPOINT,)))
    observer = security.observer_config(record.run) if record is not None else None  # a secured run's
    settings = ZenohSettings(connect=endpoints, mode="client", config_file=observer or zenoh_config_file(zenoh_config))
    stop = threading.Event()
    stop_on_signals(stop)
    where = ", ".join(endpoints) or f"the endpoints of {zenoh_config}"
    if not quiet:
        typer.echo(f"view: waiting for run {rid}'s world at {where} (up to {STARTUP_TIMEOUT_S:g} s)", err=True)
    deadline = time.monotonic() + STARTUP_TIMEOUT_S
    try:
        session = connect_retrying(settings, STARTUP_TIMEOUT_S, stop)
    except RuntimeError as exc:
        fail(str(exc), FAILED)
    if session is None:
        raise typer.Exit(INTERRUPTED)
    with session:
        world, sc = _the_world(session, rid, sc, where, deadline, stop)
        try:
            fleet_view = FleetView(sc, rid, host, port)
        except RuntimeError as exc:
            fail(str(exc), FAILED)
        with fleet_view, watching(session, Keys(rid), fleet_view, world):
            print(fleet_view.url, flush=True)  # the one line a launcher waits for
            if not quiet:
                typer.echo(connection_help(fleet_view.url), err=True)
            stop.wait()
        if fleet_view.bad_messages:
            typer.echo(f"view: {fleet_view.bad_messages} message(s) did not decode and were not drawn", err=True)
    raise typer.Exit(0)


def _the_world(session: zenoh.Session, rid: str, sc: Scenario | None, where: str, deadline: float,
               stop: threading.Event) -> tuple[str, Scenario]:
    """The Zenoh id of run ``rid``'s world, waited for until ``deadline``, and the run's scenario
    (``sc``, or the one the world says it runs); exit 1 when either does not come."""
    from fleet.net import processes
    from fleet.scenario import ScenarioError, parse_scenario

    while (world := processes.world_zid(session, rid)) is None:  # what the view draws comes from it
        if time.monotonic() >= deadline:
            fail(f"no world of run {rid} at {where} within {STARTUP_TIMEOUT_S:g} s", FAILED)
        if stop.wait(WORLD_LOOK_S):
            raise typer.Exit(INTERRUPTED)
    if sc is not None:
        return world, sc
    answers = processes.fetch_scenario(session, rid, SCENARIO_ASK_S)
    if not answers:
        fail(f"run {rid}'s world did not say its scenario within {SCENARIO_ASK_S:g} s: give --scenario", FAILED)
    try:
        return world, parse_scenario(answers[0].toml, f"run {rid}'s scenario")
    except ScenarioError as exc:
        fail(str(exc), FAILED)

"""``fleet secure``: Zenoh credentials and access control for a run on several hosts.

Mounted by :mod:`fleet.cli` as ``app.command("secure")(secure)``. Writes the files of
:func:`fleet.net.security.write_configs` and prints the command to run on each host. Every failure is
one line on stderr, exit status 2.
"""

from __future__ import annotations

import shlex
from pathlib import Path
from typing import Annotated

import typer

from fleet.cli.common import fail, run_option
from fleet.net import security
from fleet.scenario import ScenarioError, load_scenario

def secure(
    scenario: Annotated[str, typer.Argument(help="Built-in scenario name or TOML file.")],
    run: Annotated[str, typer.Option("--run", callback=run_option, help="Run id: the rules cover fleet/<run>/** only.")],
    out: Annotated[Path, typer.Option("--out", help="Folder for the files (created, mode 0700).")],
    endpoint: Annotated[str, typer.Option(
        "--endpoint", metavar="tls/HOST:PORT",
        help="Where the world's router listens and every other process connects; tls/ also encrypts "
             "every link with a new certificate authority, tcp/ authenticates only.")],
) -> None:
    """Write the Zenoh TLS, user/password and access-control files of a run, and print each host's command.

    The world (the router) gets world.json5 and users.txt; each vessel gets vessel-<id>.json5, which
    lets it publish only its own cmd, status and events and receive only its own obs and the world's
    events; the observer gets observer.json5 (read-only). With a tls/ endpoint, world.json5 holds the
    router's certificate and key and every other file the authority's certificate (also in ca.pem).
    The files hold passwords and keys: mode 0600; copy each one only to the host that needs it.
    """
    try:
        sc = load_scenario(scenario)
        security.check_endpoint(endpoint)
    except (ScenarioError, ValueError) as exc:
        fail(str(exc))
    try:
        paths = security.write_configs(sc, run, out, endpoint)
    except OSError as exc:  # FileExistsError included: nothing was written
        fail(str(exc))
    q = shlex.quote
    typer.echo(f"wrote {len(paths)} files to {paths[security.USERS_FILE].parent} (mode 0600): "
               f"{', '.join(paths)}")
    typer.echo(f"\n# world host (router; needs {q(str(paths[security.ROUTER_FILE]))} and "
               f"{q(str(paths[security.USERS_FILE]))}):")
    typer.echo(f"fleet world {q(scenario)} --run {q(run)} --zenoh-config {q(str(paths[security.ROUTER_FILE]))}")
    for v in sc.ids:
        conf = paths[security.client_file(security.vessel_user(v))]
        typer.echo(f"\n# vessel {v} host (needs {q(str(conf))}):")
        typer.echo(f"fleet agent {q(scenario)} {q(v)} --run {q(run)} --zenoh-config {q(str(conf))}")
    observer = paths[security.client_file(security.OBSERVER_USER)]
    typer.echo(f"\n# observer (read-only: subscribe and liveliness on fleet/{run}/**; always give --run):")
    typer.echo(f"fleet ps --run {q(run)} --zenoh-config {q(str(observer))}")
    typer.echo(f"fleet topic list --run {q(run)} --zenoh-config {q(str(observer))}")

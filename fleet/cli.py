"""The ``fleet`` command: run fleets, run one world or agent, inspect live topics, work with logs."""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.console import Console
from rich.table import Table

from fleet.scenario import Scenario, ScenarioError, builtin_names, load_scenario, parse_scenario, scenario_source
from fleet.transport import ZenohSettings

app = typer.Typer(
    help="Zenoh-distributed USV fleet emulator: PDE formation and iterative-learning docking.",
    no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)
# Tables are read in terminals and in logs: never narrower than the attempt table needs.
out = Console(width=max(Console().width, 100))
err = Console(stderr=True)

Endpoints = Annotated[Optional[list[str]], typer.Option(help="Zenoh endpoint, e.g. tcp/127.0.0.1:7447 (repeatable).")]
SolverOpt = Annotated[Optional[str], typer.Option(help="Override controller.solver: 'ipopt' (the paper's) or 'sqp'.")]
RunOpt = Annotated[str, typer.Option("--run", help="Run id: the <run> of the key space fleet/<run>/...")]


def fail(message: str, code: int = 2) -> None:
    err.print(f"[red]error:[/red] {message}", highlight=False, soft_wrap=True, markup=True)
    raise typer.Exit(code)


def _load(ref: str, solver: str | None) -> tuple[Scenario, str]:
    try:
        text, source = scenario_source(ref)
        sc = parse_scenario(text, source)
    except ScenarioError as exc:
        fail(str(exc))
    if solver is not None:
        if solver not in ("ipopt", "sqp"):
            fail(f"--solver {solver!r}: expected 'ipopt' or 'sqp'")
        sc = sc.model_copy(update={"controller": sc.controller.model_copy(update={"solver": solver})})
    return sc, text


@app.command("scenarios")
def scenarios() -> None:
    """List the built-in scenarios."""
    table = Table("name", "kind", "vessels", "description")
    for name in builtin_names():
        sc = load_scenario(name)
        table.add_row(name, sc.kind, " ".join(sc.ids), sc.description.replace("\n", " "))
    out.print(table)


@app.command("run")
def run(
    scenario: Annotated[str, typer.Argument(help="Built-in scenario name (see `fleet scenarios`) or a TOML file.")] = "paper-mission",
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON on stdout.")] = False,
    runs_dir: Annotated[Path, typer.Option("--runs", help="Folder for the MCAP log.")] = Path("runs"),
    port: Annotated[Optional[int], typer.Option(help="Loopback TCP port of the world's Zenoh router (default 7447, or a free one).")] = None,
    solver: SolverOpt = None,
    progress: Annotated[bool, typer.Option(help="Show a progress bar on stderr.")] = True,
    run_name: Annotated[Optional[str], typer.Option("--run", help="Run id (default <scenario>-<UTC time>).")] = None,
) -> None:
    """Run a scenario: the world and one agent process per vessel over Zenoh on loopback.

    Writes runs/<run>.mcap and prints the summary. Exit status 0 when the scenario's goal is met
    (mission complete, docking captured, formation reached), 1 otherwise, 2 on bad input.
    """
    from fleet import launch
    from fleet.logs import read_log
    from fleet.report import print_summary
    from fleet.summary import summarise

    sc, _ = _load(scenario, solver)
    if port is not None and not 0 < port < 65536:
        fail(f"--port {port}: not a TCP port")
    rid = run_name or launch.run_id(sc)
    if not rid.replace("-", "").replace("_", "").replace(".", "").isalnum():
        fail(f"--run {rid!r}: use letters, digits, '-', '_' and '.' only")
    path = runs_dir / f"{rid}.mcap"
    if path.exists():
        fail(f"{path} exists: choose another --run or move the old log away")
    spec = launch.Launch(scenario, sc, rid, path, launch.pick_endpoint(port))
    err.print(f"run [bold]{rid}[/bold]: {len(sc.ids)} vessel process(es) + world on {spec.endpoint}; log {path}",
              highlight=False, soft_wrap=True)
    world, agents = launch.spawn(spec, solver)
    code = launch.supervise(spec, world, agents, progress and not as_json)
    if not path.exists():
        fail(f"the world exited with status {code} and wrote no log", 1)
    contents = read_log(path)
    if code != 0 and not any(m.topic.endswith("/truth") for m in contents.messages):
        fail(f"the world exited with status {code} before the run started (log {path})", 1)
    summary = summarise(sc, ((m.topic, m.data) for m in contents.messages))
    if as_json:
        print(json.dumps(summary.to_dict(), default=_json_default))
    else:
        print_summary(out, sc, summary, path)
    raise typer.Exit(0 if summary.ok and code == 0 else 1)


def _json_default(o):
    if isinstance(o, float) and not math.isfinite(o):
        return None
    raise TypeError(type(o).__name__)


def _settings(connect: list[str] | None, listen: list[str] | None, mode: str, config: Path | None) -> ZenohSettings:
    if mode not in ("peer", "client", "router"):
        fail(f"--mode {mode!r}: expected peer, client or router")
    if config is not None and not config.is_file():
        fail(f"--zenoh-config {config}: no such file")
    return ZenohSettings(connect=tuple(connect or ()), listen=tuple(listen or ()), mode=mode,
                         config_file=str(config) if config else None)


@app.command("world")
def world_cmd(
    scenario: Annotated[str, typer.Argument(help="Built-in scenario name or TOML file.")],
    run_name: RunOpt = "manual",
    out_path: Annotated[Optional[Path], typer.Option("--out", help="MCAP file to write (default runs/<run>.mcap).")] = None,
    connect: Endpoints = None,
    listen: Annotated[Optional[list[str]], typer.Option(help="Zenoh endpoint to listen on (repeatable; default tcp/127.0.0.1:7447 unless --connect or --zenoh-config gives endpoints).")] = None,
    mode: Annotated[str, typer.Option(help="Zenoh mode of this process: router, peer or client.")] = "router",
    zenoh_config: Annotated[Optional[Path], typer.Option(help="Zenoh JSON5 config file (TLS, authentication, access control).")] = None,
    solver: SolverOpt = None,
    quiet: Annotated[bool, typer.Option(help="No progress output.")] = False,
) -> None:
    """Run the world process alone (for several hosts): waits for every agent, then runs."""
    from rich.progress import Progress

    from world.node import main as world_main

    sc, text = _load(scenario, solver)
    default_listen = ["tcp/127.0.0.1:7447"] if not connect and zenoh_config is None else None
    settings = _settings(connect, listen or default_listen, mode, zenoh_config)
    path = out_path or Path("runs") / f"{run_name}.mcap"
    try:  # typer.Exit is a RuntimeError: nothing below raises it
        if quiet:
            result = world_main(sc, text, run_name, path, settings)
        else:
            with Progress(console=err, transient=True) as bar:
                task = bar.add_task(f"world {run_name}", total=sc.sim.t_max)
                result = world_main(sc, text, run_name, path, settings,
                                    progress=lambda t, t_max: bar.update(task, completed=t))
    except RuntimeError as exc:
        fail(str(exc), 1)
    if not quiet:
        err.print(f"world {run_name}: {result.ticks} ticks, t = {result.t:.1f} s, log {path}")
    raise typer.Exit(130 if result.interrupted else 0)


@app.command("agent")
def agent_cmd(
    scenario: Annotated[str, typer.Argument(help="Built-in scenario name or TOML file.")],
    vessel: Annotated[str, typer.Argument(help="Vessel id in the scenario, e.g. A.")],
    run_name: RunOpt = "manual",
    connect: Annotated[Optional[list[str]], typer.Option(help="Zenoh endpoint of the world (repeatable; default tcp/127.0.0.1:7447 unless --zenoh-config gives endpoints).")] = None,
    listen: Endpoints = None,
    mode: Annotated[str, typer.Option(help="Zenoh mode of this process: client (through the world's router) or peer.")] = "client",
    zenoh_config: Annotated[Optional[Path], typer.Option(help="Zenoh JSON5 config file (TLS, authentication, access control).")] = None,
    solver: SolverOpt = None,
) -> None:
    """Run one vessel agent alone (for several hosts), until the world ends the run."""
    from vessel_agent.node import main as agent_main

    sc, _ = _load(scenario, solver)
    if vessel not in sc.ids:
        fail(f"vessel {vessel!r} is not in scenario {sc.name} (vessels: {', '.join(sc.ids)})")
    default_connect = ["tcp/127.0.0.1:7447"] if zenoh_config is None else None
    settings = _settings(connect or default_connect, listen, mode, zenoh_config)
    # The world may still be starting: keep trying to reach it for as long as it waits for agents.
    settings = dataclasses.replace(settings, extra={
        "connect/timeout_ms": str(round(sc.sim.startup_timeout * 1000)), "connect/exit_on_failure": "true"})
    try:
        code = agent_main(sc, run_name, vessel, settings)
    except RuntimeError as exc:
        fail(str(exc), 1)
    raise typer.Exit(code)


def _mount() -> None:
    from fleet.cli_bag import bag_app
    from fleet.cli_secure import secure
    from fleet.cli_topic import ps, topic_app

    app.add_typer(bag_app, name="bag", help="Work with MCAP logs: info, play, plot, export.")
    app.add_typer(topic_app, name="topic", help="Inspect live Zenoh topics: list, echo, hz.")
    app.command("ps")(ps)
    app.command("secure")(secure)


_mount()


def main() -> None:
    """Console entry point: usage errors are one line on stderr and exit 2."""
    try:
        code = app(standalone_mode=False)
    except typer.Abort:
        sys.exit(130)
    except Exception as exc:
        # Usage errors of the command-line parser carry format_message() and exit_code.
        if not (hasattr(exc, "format_message") and hasattr(exc, "exit_code")):
            raise
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            out.print(ctx.get_help(), highlight=False)
            sys.exit(2)
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        err.print(f"[red]error:[/red] {exc.format_message()}{hint}", highlight=False, soft_wrap=True)
        sys.exit(exc.exit_code)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()

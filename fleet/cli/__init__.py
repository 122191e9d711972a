"""The ``fleet`` command: run fleets, run one world or agent, inspect live topics, work with logs."""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Optional

import typer

from fleet.cli.common import (BAD_INPUT, FAILED, INTERRUPTED, CompressionOpt, Endpoints, ExcludeOpt, SetOpt,
                              SolverOpt, VizHzOpt, ZenohConfigOpt, fail, json_text, load, run_id,
                              zenoh_config_file)
from fleet.cli.view import ViewHost, ViewPort
from fleet.view import DEFAULT_HOST, DEFAULT_PORT as DEFAULT_VIEW_PORT
from fleet.net.transport import DEFAULT_ENDPOINT, ZenohSettings
from fleet.protocol import MANUAL_RUN, VIZ_HZ, mint_run_id

if TYPE_CHECKING:  # imported when a command runs: `fleet --help` stays quick
    from rich.console import Console

    from fleet.run.launch import FleetEnding, Launch
    from fleet.scenario import Scenario

app = typer.Typer(
    help="Zenoh-distributed USV fleet emulator: PDE formation and iterative-learning docking.",
    no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False)

RunOpt = Annotated[str, typer.Option("--run", help="Run id: the <run> of the key space fleet/<run>/...")]


def _console(stderr: bool = False):
    """Tables are read in terminals and in logs: never narrower than the attempt table needs."""
    from fleet.cli.report import console

    return console(stderr, min_width=100)


@app.command("scenarios")
def scenarios() -> None:
    """List the built-in scenarios."""
    from rich.table import Table

    from fleet.scenario import builtin_names, load_scenario

    table = Table("name", "kind", "vessels", "description")
    for name in builtin_names():
        sc = load_scenario(name)
        table.add_row(name, sc.kind, " ".join(sc.ids), sc.description.replace("\n", " "))
    _console().print(table)


@app.command("run")
def run(
    scenario: Annotated[str, typer.Argument(help="Built-in scenario name (see `fleet scenarios`) or a TOML file.")] = "paper-mission",
    as_json: Annotated[bool, typer.Option("--json", help="Print the summary as JSON on stdout.")] = False,
    runs_dir: Annotated[Path, typer.Option("--runs", help="Folder for the MCAP log.")] = Path("runs"),
    port: Annotated[Optional[int], typer.Option(help=f"Loopback TCP port of the world's Zenoh router (default {DEFAULT_ENDPOINT.rsplit(':', 1)[1]}, or a free one if it is taken).")] = None,
    solver: SolverOpt = None,
    sets: SetOpt = None,
    external: Annotated[Optional[list[str]], typer.Option("--external", metavar="ID", help="Leave vessel ID to a process you start yourself, in any language (repeatable): the command prints what it needs and waits for its liveliness token up to sim.startup_timeout.")] = None,
    progress: Annotated[bool, typer.Option(help="Show a progress bar on stderr.")] = True,
    run_name: Annotated[Optional[str], typer.Option("--run", help="Run id (default <scenario>-<UTC time to the ms>-<random>).")] = None,
    max_vessels: Annotated[Optional[int], typer.Option(min=1, help="Most vessel processes to start (default: what this machine's free memory holds).")] = None,
    respawn: Annotated[int, typer.Option(min=0, max=100, help="Start a crashed agent again, up to this many times per vessel (at most once a second); it rejoins with an empty ILC memory.")] = 0,
    exclude: ExcludeOpt = None,
    compression: CompressionOpt = "zstd",
    viz_hz: VizHzOpt = VIZ_HZ,
    view: Annotated[bool, typer.Option("--view", help="Start a live Foxglove view beside the fleet (see `fleet view`).")] = False,
    view_host: ViewHost = DEFAULT_HOST,
    view_port: ViewPort = DEFAULT_VIEW_PORT,
    insecure: Annotated[bool, typer.Option("--insecure", help="Run the world's router open, as a plain Zenoh router: any client that reaches it may put on any of the run's keys (a forged command, observation, status or liveliness token changes the run). By default it admits only the run's own users, each to its own keys.")] = False,
    cluster: Annotated[Optional[str], typer.Option("--cluster", metavar="ADDRESS", help="Place the agents on the workers of the Dask scheduler at ADDRESS (tcp://host:8786); the world, its router and the log stay on this host. Needs pip install 'usv-fleet[cluster]' here and on the workers.")] = None,
    per_worker: Annotated[Optional[int], typer.Option("--per-worker", min=1, help="With --cluster: agents per worker (default: a worker's own resource 'vessels' (dask worker --resources vessels=N), else as evenly as the workers take them).")] = None,
    world_on: Annotated[Optional[str], typer.Option("--world-on", metavar="WORKER", help="With --cluster: run the world and its router on this worker (its address, or its host's name or address) instead of this host; its log stays there too and is copied to --runs when the run ends.")] = None,
    listen: Annotated[Optional[str], typer.Option("--listen", metavar="ENDPOINT", help="Where the world's router listens, tcp/HOST:PORT or tls/HOST:PORT (TLS: every link encrypted, certificates made for HOST). Default: loopback (see --port); with --cluster, this host's address towards the scheduler, port 7447 or a free one.")] = None,
) -> None:
    """Run a scenario: the world and one agent process per vessel over Zenoh on loopback.

    The run is secured: the world's router admits only the run's own processes, with credentials
    made for the run (the user's runtime folder, mode 0600, removed at its end), each to its own
    keys; `fleet ps`, `topic` and `view` of the same user find the read-only observer's by the run
    id. --external prints where that vessel's credentials are. --insecure leaves the router open.

    Each vessel's agent runs the brain its scenario names (brain = "...", see `fleet brains`); the
    world judges the run by the scenario's task ([task], see `fleet tasks`) from the truth alone.
    Writes runs/<run>.mcap and prints the summary: which brains ran, the task's figures, what ended
    the run and whether the log is complete. Exit status 0 when the task's goal is met, no brain
    failed and the world exited cleanly — what the summary's ok says — 1 otherwise (a task that
    fails too), 2 on bad input (a scenario, an override, a brain or its parameters), 130
    when interrupted. The summary is read from the log: keys left out with --exclude are left out of
    it too.
    """
    from fleet.net.transport import loopback_endpoint
    from fleet.run import launch
    from fleet.run.cluster import ClusterOptions

    loaded = load(scenario, solver, sets, frozenset(external or ()))
    _check_run_options(loaded.scenario, port, None if cluster else max_vessels, (view_host, view_port) if view else None,
                       cluster, per_worker, listen, world_on)
    rid = run_id(run_name) if run_name is not None else mint_run_id(loaded.scenario.name)
    path = runs_dir / f"{rid}.mcap"
    _check_log_folder(runs_dir, path)
    # None: the world picks 7447 or a free one (on loopback, or towards the cluster)
    endpoint = listen if listen is not None else loopback_endpoint(port) if port is not None else None
    spec = launch.Launch(scenario, loaded, rid, path, endpoint, respawn, tuple(exclude or ()), compression,
                         (view_host, view_port) if view else None, viz_hz, insecure,
                         ClusterOptions(cluster, per_worker, world_on) if cluster else None)
    err = _console(stderr=True)
    if insecure:
        err.print("warning: --insecure: the world's router admits any client, and any client may steer the run",
                  highlight=False)
    _prepare_brains(loaded, err)
    ending = _supervise(spec, progress and not as_json, err)
    raise typer.Exit(_report_run(spec, ending, as_json, err))


def _check_run_options(sc: Scenario, port: int | None, max_vessels: int | None,
                       view: tuple[str, int] | None, cluster: str | None = None, per_worker: int | None = None,
                       listen: str | None = None, world_on: str | None = None) -> None:
    """Exit 2 on a port that is not free, more vessels than may start (on this host), a view port
    in use, or options of a cluster that do not go together."""
    from fleet.net import security
    from fleet.net.transport import port_is_free
    from fleet.run import launch

    if cluster is not None and not re.fullmatch(r"[a-z][a-z0-9+]*://\S+", cluster):
        fail(f"--cluster {cluster!r}: expected a Dask scheduler's address like tcp://host:8786")
    if per_worker is not None and cluster is None:
        fail("--per-worker places agents on a cluster: give --cluster ADDRESS too")
    if world_on is not None and cluster is None:
        fail("--world-on places the world on a cluster's worker: give --cluster ADDRESS too")
    if world_on is not None and port is not None:
        fail("--port is a loopback port of this host, and --world-on puts the world elsewhere: give --listen")
    if listen is not None and port is not None:
        fail("--listen and --port both say where the world listens: give one")
    if listen is not None:
        try:
            security.check_endpoint(listen)
        except ValueError as exc:
            fail(f"--listen: {exc}")
    if port is not None and not 0 < port < 65536:
        fail(f"--port {port}: not a TCP port")
    if port is not None and not port_is_free(port):
        fail(f"--port {port}: another process is listening on 127.0.0.1:{port}")
    cap = launch.vessel_cap() if max_vessels is None else max_vessels
    if len(sc.ids) > cap and cluster is None:
        limit = (f"the {cap} processes this machine's free memory holds (--max-vessels to change)"
                 if max_vessels is None else f"--max-vessels {cap}")
        fail(f"{sc.name} has {len(sc.ids)} vessels, more than {limit}")
    if view is not None and view[1] and not port_is_free(view[1], view[0]):
        fail(f"--view-port {view[1]}: another process is listening on {view[0]}:{view[1]}")


def _supervise(spec: Launch, progress: bool, err: Console) -> FleetEnding:
    """Start the run's processes, say where they are, and wait for the run's end."""
    from fleet.run import launch
    from rich.markup import escape

    not_recorded = f" (not recording {escape(', '.join(spec.exclude))})" if spec.exclude else ""

    def started(endpoint: str) -> None:
        err.print(f"run [bold]{spec.run}[/bold]: {len(spec.loaded.brains)} vessel process(es) + world on "
                  f"{endpoint}; log {spec.out}{not_recorded}", highlight=False, soft_wrap=True)
        for v in spec.external:
            err.print(launch.external_help(spec, v, endpoint), highlight=False, soft_wrap=True)

    from fleet.run.cluster import PlacementError

    try:
        return launch.supervise(spec, progress, lambda line: err.print(line, highlight=False), started=started)
    except PlacementError as exc:  # the cluster cannot take the agents: nothing was left running
        fail(str(exc))
    except RuntimeError as exc:  # the live view or the agents did not start: nothing was left running
        fail(str(exc), FAILED)


def _report_run(spec: Launch, ending: FleetEnding, as_json: bool, err: Console) -> int:
    """Print the run's summary from its log (a table, or JSON on stdout); the exit status."""
    from fleet.logs import read_log
    from fleet.logs.outcome import summarise

    sc, path = spec.scenario, spec.out
    if not path.exists():
        fail(f"{ending.ended_by} and wrote no log", FAILED)
    contents = read_log(path)
    if not contents.wire:  # the world records from tick 0 on
        when = "before the run started" + (", or every key was excluded" if spec.exclude else "")
        fail(f"{ending.ended_by} {when} (log {path})", FAILED)
    summary = summarise(sc, ((m.topic, m.data) for m in contents.wire), spec.run, external=spec.external)
    summary.ok = summary.ok and ending.world_code == 0  # what the exit status, the table and --json say
    log_state = "complete" if not contents.truncated else f"truncated: {contents.damage}"
    if as_json:
        print(json_text({**summary.to_dict(), "ended_by": ending.ended_by, "log": str(path),
                         "log_complete": not contents.truncated}))
    else:
        from fleet.cli.report import print_summary

        print_summary(_console(), sc, summary, path, ending.ended_by, log_state)
    if ending.respawned:
        err.print("agents started again: " + ", ".join(f"{v} ×{n}" for v, n in ending.respawned.items()),
                  highlight=False)
    if ending.ended_by == "interrupted":
        return INTERRUPTED
    return 0 if summary.ok else FAILED


def _prepare_brains(loaded, err) -> None:
    """What each brain needs built before the agents start (the paper's compiles its controller, once:
    it is cached on disk), then each vessel's brain built once, so that a brain that cannot be built
    is one line before anything starts."""
    from fleet.brain import BrainError
    from vessel_agent import codegen

    try:
        folder = codegen.cache_dir()
    except codegen.CompileError as exc:
        fail(str(exc), FAILED)
    os.environ[codegen.CACHE_ENV] = str(folder)  # the agents load it from there, without a word
    sc = loaded.scenario
    with err.status(f"preparing the brains (a controller is compiled once, cached in {folder}) …",
                    spinner="dots"):
        for v, brain in loaded.brains.items():
            try:
                brain.found.cls.prepare(brain.context(sc, v))
                brain.build(sc, v)
            except codegen.CompileError as exc:
                fail(str(exc), FAILED)
            except BrainError as exc:
                fail(f"vessel {v}: {exc}")
            except Exception as exc:  # a brain is user code: whatever it raises is one line
                fail(f"brain {brain.name} of vessel {v} cannot be built: {type(exc).__name__}: {exc}")


def _check_log_folder(runs_dir: Path, path: Path) -> None:
    """The log can be written, before any process starts: the folder, writable, no such log yet."""
    try:
        runs_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        fail(f"--runs {runs_dir}: cannot create the folder: {exc.strerror or exc}")
    if not os.access(runs_dir, os.W_OK | os.X_OK):
        fail(f"--runs {runs_dir}: the folder is not writable")
    if path.exists():
        fail(f"{path} exists: choose another --run or move the old log away")


def _settings(connect: list[str] | None, listen: list[str] | None, mode: str, config: Path | None) -> ZenohSettings:
    if mode not in ("peer", "client", "router"):
        fail(f"--mode {mode!r}: expected peer, client or router")
    return ZenohSettings(connect=tuple(connect or ()), listen=tuple(listen or ()), mode=mode,
                         config_file=zenoh_config_file(config))


@app.command("world")
def world_cmd(
    scenario: Annotated[str, typer.Argument(help="Built-in scenario name or TOML file.")],
    run_name: RunOpt = MANUAL_RUN,
    out_path: Annotated[Optional[Path], typer.Option("--out", help="MCAP file to write (default runs/<run>.mcap); it must not exist.")] = None,
    connect: Endpoints = None,
    listen: Annotated[Optional[list[str]], typer.Option(help=f"Zenoh endpoint to listen on (repeatable; default {DEFAULT_ENDPOINT} unless --connect or --zenoh-config gives endpoints).")] = None,
    mode: Annotated[str, typer.Option(help="Zenoh mode of this process: router, peer or client.")] = "router",
    zenoh_config: ZenohConfigOpt = None,
    solver: SolverOpt = None,
    sets: SetOpt = None,
    external: Annotated[Optional[list[str]], typer.Option("--external", metavar="ID", help="Vessel ID runs an agent of another kind than its scenario's brain (the log records its brain as external; repeatable).")] = None,
    quiet: Annotated[bool, typer.Option(help="No progress output.")] = False,
    exclude: ExcludeOpt = None,
    compression: CompressionOpt = "zstd",
    viz_hz: VizHzOpt = VIZ_HZ,
    or_free_port: Annotated[bool, typer.Option(
        "--or-free-port", help="If the first --listen port is taken, listen on a free port of the same address.")] = False,
) -> None:
    """Run the world process alone (for several hosts): waits for every agent, then runs.

    Once its router listens it prints the endpoints it listens on, as one line on stdout. The log is
    created when the run starts. Ctrl-C (or SIGTERM) stops it at any stage; a running world ends
    its run and closes its log.
    """
    from world.process import WorldError, main as world_main

    run_id(run_name)
    loaded = load(scenario, solver, sets, frozenset(external or ()))
    sc, text = loaded.scenario, loaded.text
    default_listen = [DEFAULT_ENDPOINT] if not connect and zenoh_config is None else None
    settings = _settings(connect, listen or default_listen, mode, zenoh_config)
    path = out_path or Path("runs") / f"{run_name}.mcap"
    if path.exists():
        fail(f"{path} exists: choose another --run or --out")
    err = _console(stderr=True)
    options = dict(exclude=exclude or (), compression=compression, viz_hz=viz_hz or None, move_if_taken=or_free_port,
                   listening=lambda endpoints: print(" ".join(endpoints), flush=True),  # what a launcher waits for
                   brains=loaded.brain_records(), task=loaded.task, sea=loaded.sea,
                   sensors=loaded.sensors)
    try:
        if quiet:
            result = world_main(sc, text, run_name, path, settings, **options)
        else:
            from rich.progress import Progress

            with Progress(console=err, transient=True) as bar:
                task = bar.add_task(f"world {run_name}", total=sc.sim.t_max)
                result = world_main(sc, text, run_name, path, settings,
                                    progress=lambda t, t_max: bar.update(task, completed=t), **options)
    except WorldError as exc:
        fail(str(exc), FAILED)
    if not quiet:
        err.print(f"world {run_name}: {result.reason}, {result.ticks} ticks, t = {result.t:.1f} s, log {path}")
    raise typer.Exit(INTERRUPTED if result.interrupted else 0)


@app.command("agent")
def agent_cmd(
    scenario: Annotated[str, typer.Argument(help="Built-in scenario name or TOML file.")],
    vessel: Annotated[str, typer.Argument(help="Vessel id in the scenario, e.g. A.")],
    run_name: RunOpt = MANUAL_RUN,
    connect: Annotated[Optional[list[str]], typer.Option(help=f"Zenoh endpoint of the world (repeatable; default {DEFAULT_ENDPOINT} unless --zenoh-config gives endpoints).")] = None,
    listen: Endpoints = None,
    mode: Annotated[str, typer.Option(help="Zenoh mode of this process: client (through the world's router) or peer.")] = "client",
    zenoh_config: ZenohConfigOpt = None,
    solver: SolverOpt = None,
    sets: SetOpt = None,
    quiet: Annotated[bool, typer.Option(help="No status line (errors are still printed).")] = False,
) -> None:
    """Run one vessel agent alone (for several hosts), until the world ends the run or is gone.

    Its brain is the scenario's for that vessel (`fleet brains`). It keeps trying to reach the world
    for sim.startup_timeout; Ctrl-C stops it at any stage. Exit status 1 when its brain fails.
    """
    from vessel_agent.codegen import CompileError
    from vessel_agent.process import AgentError, AgentSpec, main as agent_main

    run_id(run_name)
    loaded = load(scenario, solver, sets)
    sc = loaded.scenario
    if vessel not in sc.ids:
        fail(f"vessel {vessel!r} is not in scenario {sc.name} (vessels: {', '.join(sc.ids)})")
    default_connect = [DEFAULT_ENDPOINT] if zenoh_config is None else None
    settings = _settings(connect or default_connect, listen, mode, zenoh_config)
    spec = AgentSpec(loaded.text, loaded.source, str(loaded.beside) if loaded.beside else None, run_name, vessel,
                     settings, quiet)
    try:
        code = agent_main(spec)
    except (AgentError, CompileError) as exc:
        fail(str(exc), FAILED)
    raise typer.Exit(code)


def _mount() -> None:
    from fleet.cli.bag import bag_app
    from fleet.cli.brains import brains, disturbances, schema, sensors, tasks
    from fleet.cli.secure import secure
    from fleet.cli.sweep import sweep
    from fleet.cli.topic import ps, topic_app
    from fleet.cli.view import view

    app.add_typer(bag_app, name="bag", help="Work with MCAP logs: info, play, plot, export.")
    app.add_typer(topic_app, name="topic", help="Inspect live Zenoh topics: list, echo, hz.")
    app.command("ps")(ps)
    app.command("brains")(brains)
    app.command("schema")(schema)
    app.command("secure")(secure)
    app.command("sweep")(sweep)
    app.command("tasks")(tasks)
    app.command("disturbances")(disturbances)
    app.command("sensors")(sensors)
    app.command("view")(view)


_mount()


def main() -> None:
    """Console entry point: usage errors are one line on stderr and exit 2."""
    try:
        code = app(standalone_mode=False)
    except (typer.Abort, KeyboardInterrupt):
        print("interrupted", file=sys.stderr)
        sys.exit(INTERRUPTED)
    except Exception as exc:
        # Usage errors of the command-line parser carry format_message() and exit_code.
        if not (hasattr(exc, "format_message") and hasattr(exc, "exit_code")):
            raise
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            print(ctx.get_help())
            sys.exit(BAD_INPUT)
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        print(f"error: {' '.join(exc.format_message().split())}{hint}", file=sys.stderr)
        sys.exit(exc.exit_code)
    sys.exit(code if isinstance(code, int) else 0)


if __name__ == "__main__":
    main()

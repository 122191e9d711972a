"""``fleet sweep``: one scenario over the Cartesian product of ``--set`` overrides, on every core or on
a Dask cluster, resumable.

Mounted by :mod:`fleet.cli` as ``app.command("sweep")(sweep)``. The fleet's processes import
:mod:`fleet.cli`, so this module imports nothing heavy: the runner, rich, matplotlib and pyarrow are
imported inside the command.
"""

from __future__ import annotations

import contextlib
import os
import re
import signal
from pathlib import Path
from typing import Annotated, Optional

import typer

from fleet.cli.common import FAILED, INTERRUPTED, fail, load

KEEP_LOGS = ("none", "failed", "all")


def _default_out(name: str) -> Path:
    from datetime import datetime, timezone

    return Path("runs") / f"sweep-{name}-{datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ')}"


def _overrides(sets: list[str], seeds: str | None):
    from fleet.run.sweep import SEED, SweepError, parse_set

    try:
        overrides = [parse_set(s) for s in sets]
        if seeds is not None:
            if not re.fullmatch(r"\s*\d+\s*\.\.\s*\d+\s*", seeds):
                raise SweepError(f"--seeds {seeds!r}: expected A..B, e.g. 1..200")
            if any(o.key == SEED for o in overrides):
                raise SweepError("--seeds and --set seed: give the seeds once")
            overrides.append(parse_set(f"{SEED}={seeds.strip()}"))
    except SweepError as exc:
        fail(str(exc))
    return overrides


def _print_summary(groups, console) -> None:
    from rich.table import Table

    def rate(r: tuple[float, float, float]) -> str:
        return "—" if r[0] != r[0] else f"{r[0]:.0%} [{r[1]:.0%}, {r[2]:.0%}]"

    def num(x: float | None, fmt: str) -> str:
        return "—" if x is None else format(x, fmt)

    for key in dict.fromkeys(g.key for g in groups):
        table = Table(title=f"by {key}", title_justify="left")
        for column in ("value", "runs", "success [95% CI]", "collision-free [95% CI]", "min distance: median (min) m",
                       "first-attempt |y| median mm", "captured at attempt (median)"):
            table.add_column(column, justify="left" if column == "value" else "right",
                             overflow="fold" if column == "value" else "ellipsis")
        for g in (g for g in groups if g.key == key):
            distance = "—" if g.min_distance_median_m is None else \
                f"{g.min_distance_median_m:.3f} ({g.min_distance_min_m:.3f})"
            table.add_row(g.label, str(g.runs), rate(g.success), rate(g.collision_free_rate), distance,
                          num(g.err_y_median_mm, ".1f"), num(g.captured_attempt_median, "g"))
        console.print(table)


def sweep(
    scenario: Annotated[str, typer.Argument(help="Built-in scenario name (see `fleet scenarios`) or a TOML file.")],
    sets: Annotated[Optional[list[str]], typer.Option(
        "--set", metavar="KEY=VALUES",
        help="Override KEY (a dotted path into the scenario's tables, with list indices: brain_params.docking.max_attempts, "
             "disturbance[0].value) with each of VALUES: TOML literals separated by commas (1,2,3 · true,false · "
             "\"ipopt\",\"sqp\"), A..B for the integers A to B, or A..B/N for N evenly spaced numbers or arrays "
             "from A to B. Repeatable: every combination runs.")] = None,
    seeds: Annotated[Optional[str], typer.Option(metavar="A..B", help="Shorthand for --set seed=A..B.")] = None,
    out: Annotated[Optional[Path], typer.Option(
        "--out", help="The sweep's folder; a sweep run again into it runs only the runs it lacks "
                      "(default: runs/sweep-<scenario>-<UTC time>).")] = None,
    jobs: Annotated[Optional[int], typer.Option(
        help="Processes of the local pool (default: the number of cores).")] = None,
    scheduler: Annotated[Optional[str], typer.Option(
        metavar="ADDRESS", help="Run on a Dask cluster instead of the local pool, e.g. tcp://host:8786 "
                                "(needs the 'sweep' extra of usv-fleet here and on the workers).")] = None,
    keep_logs: Annotated[str, typer.Option(
        "--keep-logs", help="Write the MCAP logs of the failed (not ok) runs, all runs or none to "
                            "<out>/logs/<run>.mcap.")] = "none",
    progress: Annotated[bool, typer.Option(help="Show a progress bar on stderr.")] = True,
) -> None:
    """Run a scenario over every combination of --set overrides and summarise the outcomes.

    Every override is validated before anything runs. Writes results.csv (and results.parquet with
    pyarrow): one row per run with its overrides and outcome; summary.csv and a table per swept key
    (success and collision-free rates with 95 % Wilson intervals, medians); plots/<key>.png. Each row
    is cached in <out>/cache, so an interrupted sweep resumes where it stopped. A run that raises is
    a row with its error. Exit status 0 when every run ran (whatever its outcome), 1 if one raised,
    2 on bad input, 130 when interrupted (Ctrl-C, SIGTERM or SIGHUP: the finished rows are kept).
    """
    from fleet.run.sweep import SweepError, plan, swept_keys
    from fleet.run.sweep_runner import ROW_COLUMNS, code_version

    if keep_logs not in KEEP_LOGS:
        fail(f"--keep-logs {keep_logs!r}: expected one of {', '.join(KEEP_LOGS)}")
    if jobs is not None and jobs < 1:
        fail(f"--jobs {jobs}: expected at least 1")
    if scheduler is not None and not re.fullmatch(r"[a-z][a-z0-9+]*://\S+", scheduler):
        fail(f"--scheduler {scheduler!r}: expected an address like tcp://host:8786")
    overrides = _overrides(sets or [], seeds)
    loaded = load(scenario)
    sc = loaded.scenario
    try:
        specs = plan(loaded.text, overrides, code_version(), str(loaded.beside) if loaded.beside else None)
    except SweepError as exc:
        fail(str(exc))
    _check_brains(specs, loaded.beside)
    if scheduler is not None:
        try:
            import distributed  # noqa: F401
        except ImportError:
            fail("--scheduler needs Dask: pip install 'usv-fleet[sweep]'")
    folder = out or _default_out(sc.name)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        fail(f"--out {folder}: cannot create the folder: {exc.strerror or exc}")
    result = _run(specs, folder, jobs, scheduler, keep_logs, progress)
    if result.interrupted:
        fail(f"interrupted: {len(result.rows)} of {len(specs)} runs done (cached); run the same sweep with "
             f"--out {folder} to run the other {len(specs) - len(result.rows)}", INTERRUPTED)
    _report(result, [o.key for o in overrides], swept_keys(overrides), folder, list(ROW_COLUMNS))
    raise typer.Exit(FAILED if any(r["error"] for r in result.rows) else 0)


def _check_brains(specs, beside: Path | None) -> None:
    """Every run's brains and task found and their parameters valid, before any run starts (one line, exit 2)."""
    from fleet.brain import BrainError
    from fleet.brains import fleet_brains
    from fleet.scenario import parse_scenario
    from fleet.task import TaskError

    seen = set()
    for spec in specs:
        sc = parse_scenario(spec.toml)
        choice = repr(([sc.brain_of(v) for v in sc.ids], sc.kind, sc.task_params, [c.pose for c in sc.vessel]))
        if choice in seen:
            continue
        seen.add(choice)
        try:
            fleet_brains(sc, beside)
        except (BrainError, TaskError) as exc:
            fail(f"run {spec.index + 1} ({', '.join(f'{k}={v!r}' for k, v in spec.overrides.items())}): {exc}")


@contextlib.contextmanager
def _stop_signals_interrupt():
    """SIGTERM and SIGHUP end a sweep as Ctrl-C does: the rows so far kept, the pool closed."""
    def interrupt(signum, frame):
        raise KeyboardInterrupt

    previous = {sig: signal.signal(sig, interrupt) for sig in (signal.SIGTERM, signal.SIGHUP)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _run(specs, folder: Path, jobs, scheduler, keep_logs, show: bool):
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from fleet.run.sweep_runner import run_sweep

    err = Console(stderr=True)
    where = f"Dask at {scheduler}" if scheduler else f"{min(jobs or os.cpu_count() or 1, len(specs))} local processes"
    err.print(f"sweep [bold]{folder}[/bold]: {len(specs)} runs on {where}", highlight=False, soft_wrap=True)
    bar = Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("{task.fields[rate]}"), TextColumn("left"), TimeRemainingColumn(),
                   TimeElapsedColumn(), console=err, disable=not show)
    task = bar.add_task("runs", total=None, rate="")

    def update(done: int, to_run: int, cached: int) -> None:
        elapsed = bar.tasks[task].elapsed or 0.0
        rate = f"{60.0 * done / elapsed:.1f} runs/min" if done and elapsed > 0 else ""
        bar.update(task, completed=done, total=to_run, rate=rate,
                   description=f"runs ({cached} from the cache)" if cached else "runs")

    try:
        with bar, _stop_signals_interrupt():
            result = run_sweep(specs, folder, jobs, scheduler, keep_logs, update)
    except OSError as exc:
        fail(f"--scheduler {scheduler}: {exc}" if scheduler else str(exc), FAILED)
    if result.interrupted:
        pass  # the caller's one line says it all
    elif result.executed == 0:
        err.print(f"all {len(result.rows)} rows came from the cache in {folder / 'cache'}", highlight=False)
    else:
        err.print(f"{result.executed} runs ran, {result.cached} rows came from the cache", highlight=False)
    return result


def _report(result, override_keys: list[str], keys: list[str], folder: Path, row_columns: list[str]) -> None:
    from rich.markup import escape

    from fleet.cli import report

    from fleet.run.sweep_report import (
        SUMMARY_COLUMNS,
        plot_sweep,
        summarise_groups,
        write_csv,
        write_parquet,
    )

    columns = ["run", *override_keys, *row_columns, "key"]
    write_csv(folder / "results.csv", result.rows, columns)
    parquet = write_parquet(folder / "results.parquet", result.rows, columns)
    groups = summarise_groups(result.rows, keys)
    write_csv(folder / "summary.csv", [g.as_row() for g in groups], list(SUMMARY_COLUMNS))
    console = report.console(min_width=120)
    _print_summary(groups, console)
    plots = plot_sweep(result.rows, keys, folder / "plots")
    failed = [r for r in result.rows if r["error"]]
    for r in failed[:5]:
        text = r["error"] if len(r["error"]) <= 240 else r["error"][:200] + " … " + r["error"][-40:]
        console.print(f"[red]run {r['run']} raised[/red] {escape(text)}", highlight=False, soft_wrap=True)
    if len(failed) > 5:
        console.print(f"... and {len(failed) - 5} more runs raised (see the error column)")
    outputs = ["results.csv", *(["results.parquet"] if parquet else []), "summary.csv",
               *(str(p.relative_to(folder)) for p in plots)]
    console.print(f"wrote {folder}/: {', '.join(outputs)}", highlight=False, soft_wrap=True)

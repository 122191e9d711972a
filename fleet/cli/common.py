"""What every verb of the ``fleet`` command shares: the one error rule, scenario loading, run ids,
and the option types. Bad input is one line on stderr and exit status 2 (:data:`BAD_INPUT`); a
failure of the run itself is one line and exit status 1 (:data:`FAILED`)."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn, Optional

import typer

from fleet.bus import check_topic_pattern
from fleet.protocol import COMPRESSIONS, check_run_id

if TYPE_CHECKING:
    from fleet.run.loading import Loaded

BAD_INPUT = 2
FAILED = 1
INTERRUPTED = 130  # 128 + SIGINT, as a shell reports Ctrl-C

Endpoints = Annotated[Optional[list[str]], typer.Option(
    help="Zenoh endpoint, e.g. tcp/127.0.0.1:7447 (repeatable).")]
SolverOpt = Annotated[Optional[str], typer.Option(
    help="Override the paper brain's controller.solver: 'ipopt' (the paper's) or 'sqp' (as --set brain_params.controller.solver=...).")]
SetOpt = Annotated[Optional[list[str]], typer.Option(
    "--set", metavar="KEY=VALUE",
    help="Override a scenario key with a TOML value (repeatable), as `fleet sweep` does with one value: "
         "e.g. --set 'brain=\"pid\"' --set brain_params.docking.max_attempts=1.")]
ZenohConfigOpt = Annotated[Optional[Path], typer.Option(
    "--zenoh-config", metavar="FILE",
    help="Zenoh JSON5 config (TLS, user/password, access control, e.g. from `fleet secure`); its "
         "endpoints are used unless --connect/--listen are given.")]


def json_text(data: Any, indent: int | None = None) -> str:
    """``data`` as JSON that every parser reads: a figure with no value (NaN, ±inf) is ``null``, and
    what JSON has no type for (a path, a date) is its text."""
    return json.dumps(_finite(data), indent=indent, allow_nan=False, default=str, ensure_ascii=False)


def _finite(x: Any) -> Any:
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


def fail(message: str, code: int = BAD_INPUT) -> NoReturn:
    """Print ``error: <message>`` as one line on stderr and exit with ``code``."""
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr, flush=True)
    raise typer.Exit(code)


def run_id(value: str, option: str = "--run") -> str:
    """A run id checked by the contract's rule (:func:`fleet.protocol.check_run_id`)."""
    try:
        return check_run_id(value)
    except ValueError as exc:
        fail(f"{option}: {exc}")


def run_option(value: str | None) -> str | None:
    """``--run`` as a command-line option callback: checked when given."""
    return None if value is None else run_id(value)


def exclude_option(patterns: list[str] | None) -> list[str]:
    """``--exclude`` as a command-line option callback: every pattern checked
    (:func:`fleet.bus.check_topic_pattern`)."""
    for p in patterns or ():
        try:
            check_topic_pattern(p)
        except ValueError as exc:
            fail(f"--exclude: {exc}")
    return list(patterns or ())


def compression_option(value: str) -> str:
    """``--compression`` as a command-line option callback: one of :data:`fleet.protocol.COMPRESSIONS`."""
    if value not in COMPRESSIONS:
        fail(f"--compression {value!r}: expected one of {', '.join(COMPRESSIONS)}")
    return value


ExcludeOpt = Annotated[Optional[list[str]], typer.Option(
    "--exclude", metavar="PATTERN", callback=exclude_option,
    help="Do not record the channels matching this pattern (repeatable): a Zenoh key expression for the "
         "wire keys, e.g. 'fleet/*/usv/*/obs' or '**/truth'; one beginning with / for the Foxglove "
         "channels, e.g. '/viz/**' (which also spares the world drawing them).")]
CompressionOpt = Annotated[str, typer.Option(
    "--compression", metavar="|".join(COMPRESSIONS), callback=compression_option,
    help="Chunk compression of the MCAP log.")]
VizHzOpt = Annotated[float, typer.Option(
    "--viz-hz", min=0.0, metavar="HZ",
    help="How often (per simulated second) the log's Foxglove channels draw each vessel's hull, frame and "
         "plan; 0: at every message. Events are always drawn, and every wire message is recorded.")]


def load(ref: str, solver: str | None = None, sets: list[str] | None = None,
         external: frozenset[str] = frozenset()) -> "Loaded":
    """A built-in name or a file as it will run (:func:`fleet.run.loading.load`); bad input (the
    scenario, an override, a brain, its parameters) is one line and exit 2."""
    from fleet.run.loading import LoadError, load as load_run

    try:
        return load_run(ref, solver, tuple(sets or ()), external)
    except LoadError as exc:
        fail(str(exc))


def zenoh_config_file(path: Path | None) -> str | None:
    if path is not None and not path.is_file():
        fail(f"--zenoh-config {path}: no such file")
    return str(path) if path is not None else None

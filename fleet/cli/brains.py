"""``fleet brains``, ``fleet tasks``, ``fleet disturbances`` and ``fleet sensors`` (the plug-ins found, with
their parameters) and ``fleet schema`` (the messages' JSON Schemas). Mounted by :mod:`fleet.cli`."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Optional

import typer

from fleet.cli.common import FAILED, fail, json_text


def reading_fields(reading: type) -> list[str]:
    """A sensor's reading as ``fleet sensors`` shows it: each field with its type."""
    import re

    import msgspec

    def named(t: object) -> str:
        return t.__name__ if isinstance(t, type) else re.sub(r"\b[\w.]+\.(\w+)", r"\1", str(t))

    return [f"{f.name}: {named(f.type)}" for f in msgspec.structs.fields(reading)]


def brains(
    as_json: Annotated[bool, typer.Option("--json", help="Print the brains as JSON on stdout.")] = False,
) -> None:
    """List every brain found: the built-ins and those installed packages register (entry-point group
    usv_fleet.brains), with a one-line summary and their parameters with defaults.

    A scenario names one with `brain = "NAME"` (or `brain = "module:Class"`, the module possibly beside
    the scenario file) and sets its parameters in [brain_params].
    """
    from fleet.brains import BRAINS

    _list(BRAINS, "brains", as_json)


def tasks(
    as_json: Annotated[bool, typer.Option("--json", help="Print the tasks as JSON on stdout.")] = False,
) -> None:
    """List every task found: the built-ins and those installed packages register (entry-point group
    usv_fleet.tasks), with a one-line summary and their parameters with defaults.

    A scenario names its task in [task]: `kind = "NAME"` (or `kind = "module:Class"`, the module
    possibly beside the scenario file), its other keys the task's parameters. The world judges the run
    by it, from the truth.
    """
    from fleet.tasks import TASKS

    _list(TASKS, "tasks", as_json)


def disturbances(
    as_json: Annotated[bool, typer.Option("--json", help="Print the disturbances as JSON on stdout.")] = False,
) -> None:
    """List every disturbance found: the built-ins and those installed packages register (entry-point
    group usv_fleet.disturbances), with a one-line summary and their parameters with defaults.

    A scenario adds one to its sea with a [[disturbance]] table: `kind = "NAME"` (or `kind =
    "module:Class"`, the module possibly beside the scenario file), `name` (its random stream; by
    default its kind), `vessels`, `start`, `stop`, `attempt` (where and when it acts), its other keys
    the disturbance's parameters.
    """
    from fleet.disturbances import SEA

    _list(SEA, "disturbances", as_json)


def sensors(
    as_json: Annotated[bool, typer.Option("--json", help="Print the sensors as JSON on stdout.")] = False,
) -> None:
    """List every sensor found: the built-ins and those installed packages register (entry-point group
    usv_fleet.sensors), with a one-line summary, their parameters with defaults and the reading each
    gives a vessel (its part of the observation, obs.sensors.NAME).

    A scenario gives its vessels sensors with [[sensor]] tables: `kind = "NAME"` (or `kind =
    "module:Class"`, the module possibly beside the scenario file), `name` (its random stream and its
    part of the observation; by default its kind), its other keys the sensor's parameters. Without any,
    a vessel senses its neighbours as [sensing] says.
    """
    from fleet.sensors import SENSORS

    _list(SENSORS, "sensors", as_json, reading=True)


def _list(kind, plural: str, as_json: bool, reading: bool = False) -> None:
    """Every plug-in of ``kind`` registered, described; one that does not load is an error line, exit 1."""
    from fleet.plugins import describe

    found, broken = [], []
    for name in sorted(kind.registered()):
        try:
            plugin = kind.find(name)
            found.append(describe(plugin) | ({"reading": reading_fields(plugin.cls.Reading)} if reading else {}))
        except kind.error as exc:  # an installed package whose plug-in does not load: say so, list the rest
            broken.append(str(exc))
    if as_json:
        print(json_text({plural: found, "errors": broken}, indent=2))
    else:
        from rich.console import Console
        from rich.markup import escape
        from rich.table import Table

        table = Table(kind.word, "summary", "parameters (default)", *(("reading",) if reading else ()), "from")
        for b in found:
            params = "\n".join(_param_line(p) for p in b["params"]) or "—"
            origin = f"{b['package']} {b['version']}" if b["package"] else b["source"]
            fields = (escape(", ".join(b["reading"]) or "(obs.neighbours)"),) if reading else ()
            table.add_row(b["name"], escape(b["summary"]), escape(params), *fields, escape(origin))
        Console().print(table)
        for line in broken:
            Console(stderr=True).print(f"error: {escape(line)}", highlight=False)
    if broken:
        raise typer.Exit(FAILED)


def _param_line(p: dict) -> str:
    """One parameter as `fleet brains` prints it: its default (a table's keys and theirs), its help."""
    default = p["default"]
    if p["required"]:
        shown = " (required)"
    elif isinstance(default, dict):  # a table of parameters, as [brain_params.NAME] sets it
        shown = ": " + ", ".join(f"{k} = {json.dumps(v, default=str)}" for k, v in default.items())
    else:
        shown = f" = {json.dumps(default, default=str)}"
    return p["name"] + shown + (f"  — {p['help']}" if p["help"] else "")


def schema(
    out: Annotated[Optional[Path], typer.Option("--out", metavar="DIR", help="Write one <schema name>.json per message into DIR instead of printing them all.")] = None,
    scenario: Annotated[Optional[str], typer.Option("--scenario", metavar="SCENARIO", help="Give the observation's schema as this scenario's sensors make it (a built-in name or a TOML file): its sensors' readings typed.")] = None,
) -> None:
    """The JSON Schema of every wire message, from the typed models (what the log's schemas hold):
    for an agent written in another language. With --scenario, the observation's is that scenario's:
    each of its sensors' readings under obs.sensors."""
    from fleet.protocol import MESSAGE_TYPES, Obs, json_schema, schema_name

    schemas = {schema_name(m): json_schema(m) for m in MESSAGE_TYPES.values()}
    if scenario is not None:
        from fleet.run.loading import LoadError, load
        from fleet.sensors import observation_schema

        try:
            schemas[schema_name(Obs)] = observation_schema(load(scenario).sensors)
        except LoadError as exc:
            fail(str(exc))
    if out is None:
        print(json.dumps(schemas, indent=2, ensure_ascii=False))
        return
    try:
        out.mkdir(parents=True, exist_ok=True)
        for name, body in schemas.items():
            (out / f"{name}.json").write_text(json.dumps(body, indent=2, ensure_ascii=False) + "\n")
    except OSError as exc:
        fail(f"--out {out}: cannot write: {exc.strerror or exc}")
    print(f"wrote {len(schemas)} schemas to {out}")

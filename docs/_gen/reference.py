"""The reference pages the site generates when it is built, from the code itself so that they cannot drift:
the command line (from the typer app), the scenario file and the built-in plug-ins' parameters (from
their pydantic models and the comments beside their fields), the wire contract (the key table and the
messages' JSON Schemas) and the benchmarks (BENCHMARKS.md, its figure paths made the site's).

Each ``*_page`` function returns Markdown; ``build.py`` (the mkdocs-gen-files script) writes them into
the site, and ``tests/test_site.py`` checks them.
"""

from __future__ import annotations

import ast
import inspect
import io
import json
import re
import sys
import textwrap
import tokenize
import types
import typing
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
if str(ROOT) not in sys.path:  # tools/ (the key table) is not installed
    sys.path.insert(0, str(ROOT))


# -- Markdown helpers ---------------------------------------------------------------------------------
def escape(text: str) -> str:
    """Text as Markdown shows it literally, but for its `code spans`, which stay code."""
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for i, part in enumerate(parts):
        if i % 2:  # a code span
            out.append(part)
            continue
        part = part.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
        out.append(re.sub(r"([\\*_\[\]|#])", r"\\\1", part))
    return "".join(out)


def rst_to_md(text: str) -> str:
    """A docstring's reStructuredText roles and literals as Markdown code spans."""
    text = re.sub(r":(?:class|mod|func|meth|data|attr|obj):`~?([^`]+)`", r"`\1`", text)
    return re.sub(r"``([^`]+)``", r"`\1`", text)


def paragraphs(text: str) -> list[str]:
    """The paragraphs of a help text or docstring, each on one line."""
    return [" ".join(p.split()) for p in re.split(r"\n\s*\n", textwrap.dedent(text).strip()) if p.strip()]


def code(text: str) -> str:
    """``text`` as one code span, whatever backticks it holds."""
    fence = "``" if "`" in text else "`"
    return f"{fence}{' ' if fence == '``' else ''}{text}{' ' if fence == '``' else ''}{fence}"


# -- the command line ---------------------------------------------------------------------------------
def _commands(group, path: tuple[str, ...]):
    """Every command below ``group``, depth first: (path, command, is_group)."""
    for name, cmd in group.commands.items():
        sub = hasattr(cmd, "commands")
        yield path + (name,), cmd, sub
        if sub:
            yield from _commands(cmd, path + (name,))


def cli_commands() -> list[tuple[str, ...]]:
    """The path of every command of ``fleet`` (groups and their verbs): ("run",), ("bag", "info"), …"""
    import typer.main

    from fleet.cli import app

    return [p for p, _, _ in _commands(typer.main.get_command(app), ())]


def cli_page() -> str:
    """Every command's usage, help and options, as ``fleet … --help`` gives them."""
    import typer.main

    from fleet.cli import app

    top = typer.main.get_command(app)
    context_class = top.context_class
    root = context_class(top, info_name="fleet")
    contexts = {(): root}
    out = ["## `fleet`", "", *(escape(p) + "\n" for p in paragraphs(top.help or "")),
           "| command | what it does |", "|---|---|"]
    listed = list(_commands(top, ()))
    for path, cmd, _ in listed:
        anchor = "fleet-" + "-".join(path)
        summary = paragraphs(cmd.help or "")[0] if cmd.help else ""
        out.append(f"| [`fleet {' '.join(path)}`](#{anchor}) | {escape(summary)} |")
    out.append("")
    for path, cmd, is_group in listed:
        ctx = context_class(cmd, info_name=path[-1], parent=contexts[path[:-1]])
        contexts[path] = ctx
        heading = "#" * (1 + len(path))
        out += [f'{heading} `fleet {" ".join(path)}` {{ #fleet-{"-".join(path)} }}', ""]
        usage = cmd.get_usage(ctx).removeprefix("Usage:").strip()
        out += ["```text", usage, "```", ""]
        out += [escape(p) + "\n" for p in paragraphs(cmd.help or "")]
        if is_group:
            out += [f"- [`fleet {' '.join(path + (n,))}`](#fleet-{'-'.join(path + (n,))}): "
                    f"{escape(paragraphs(c.help or '')[0] if c.help else '')}" for n, c in cmd.commands.items()]
            out.append("")
            continue
        records = [r for p in cmd.params if (r := p.get_help_record(ctx)) is not None]
        if records:
            out += ["Arguments and options:", ""]
            out += [f"- {code(names)}" + (f": {escape(' '.join(help_.split()))}" if help_ else "")
                    for names, help_ in records]
            out.append("")
    return "\n".join(out)


# -- fields of pydantic models ------------------------------------------------------------------------
def _comments(cls: type) -> dict[str, str]:
    """The comments beside (or right above) each field of ``cls`` in its source, by field name."""
    try:
        source = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    by_line: dict[int, str] = {}
    whole_line: set[int] = set()
    for tok in tokenize.generate_tokens(io.StringIO(source).readline):
        if tok.type == tokenize.COMMENT:
            by_line[tok.start[0]] = tok.string.lstrip("#").strip()
            if not tok.line[:tok.start[1]].strip():
                whole_line.add(tok.start[0])
    out: dict[str, str] = {}
    body = ast.parse(source).body[0].body
    for node in body:
        if not (isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name)):
            continue
        above, line = [], node.lineno - 1
        while line in whole_line:
            above.insert(0, by_line[line])
            line -= 1
        beside = [by_line[n] for n in range(node.lineno, node.end_lineno + 1) if n in by_line and n not in whole_line]
        text = " ".join(above + beside)
        if not text and isinstance(node.value, ast.Attribute) and isinstance(node.value.value, ast.Name):
            # a default taken from another class's field (ModelConfig.a = VesselParams.a): that field's comment
            other = sys.modules[cls.__module__].__dict__.get(node.value.value.id)
            if isinstance(other, type):
                text = _comments(other).get(node.value.attr, "")
        out[node.target.id] = text
    return out


def _number(value: Any) -> str:
    return str(value) if isinstance(value, int) else f"{value:g}"


def _constraints(metadata: list, unit: str = "items") -> list[str]:
    marks = {"ge": "≥", "gt": ">", "le": "≤", "lt": "<"}
    out, length = [], {}
    for m in metadata:
        for attr in (*marks, "min_length", "max_length"):
            value = getattr(m, attr, None)
            if not isinstance(value, (int, float)) or isinstance(value, bool):
                continue
            if attr in marks:
                out.append(f"{marks[attr]} {_number(value)}")
            else:
                length[attr] = value
    if length:
        low, high = length.get("min_length"), length.get("max_length")
        out.append(f"{low}–{high} {unit}" if low is not None and high is not None
                   else f"at least {low} {unit}" if low is not None else f"at most {high} {unit}")
    return out


def type_text(annotation: Any, metadata: list | None = None) -> str:
    """A field's type as a scenario's author reads it: TOML's words, with the bounds."""
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    bounds = _constraints(metadata or [], "characters" if annotation is str else "items")
    if origin is typing.Annotated:
        return type_text(args[0], [*(metadata or []), *getattr(args[1], "metadata", [args[1]]), *args[2:]])
    if origin in (typing.Union, types.UnionType):
        kept = [a for a in args if a is not type(None)]
        text = " or ".join(type_text(a) for a in kept)
    elif origin is typing.Literal:
        text = " | ".join(json.dumps(a) for a in args)
    elif origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            text = f"[{type_text(args[0])}, …]"
        else:
            items = [type_text(a) for a in args]
            each = items[0].partition(" (")
            if len(set(items)) == 1 and each[1]:  # the same bounds on every item: said once
                text = "[" + ", ".join([each[0]] * len(items)) + "] (each " + each[2].removeprefix("each ")
            else:
                text = "[" + ", ".join(items) + "]"
    elif origin is dict:
        text = "table"
    elif annotation is Any:
        text = "any"
    elif isinstance(annotation, type):
        from pydantic import BaseModel

        text = "table" if issubclass(annotation, BaseModel) else {
            "str": "string", "int": "integer", "float": "number", "bool": "boolean"}.get(annotation.__name__,
                                                                                       annotation.__name__)
    else:
        text = str(annotation).replace("typing.", "")
    return text + (f" ({', '.join(bounds)})" if bounds else "")


def _toml(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float, str)):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    return repr(value)


def toml_value(value: Any) -> str:
    """A default as TOML writes it (— : absent)."""
    if value is None:
        return "—"
    if hasattr(value, "model_dump"):
        value = value.model_dump(mode="json")
    return code(_toml(value))


def _table_of(annotation: Any) -> tuple[type | None, bool]:
    """The model a field holds (and whether as an array of tables), or None."""
    from pydantic import BaseModel

    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin in (typing.Union, types.UnionType):
        kept = [a for a in args if a is not type(None)]
        return _table_of(kept[0]) if len(kept) == 1 else (None, False)
    if origin is tuple and len(args) == 2 and args[1] is Ellipsis:
        inner, _ = _table_of(args[0])
        return inner, inner is not None
    if isinstance(annotation, type) and issubclass(annotation, BaseModel):
        return annotation, False
    return None, False


def fields_table(model: type, skip: tuple[str, ...] = ()) -> tuple[list[str], list[tuple[str, type, bool]]]:
    """The Markdown table of a model's fields, and the tables below it: (key, model, array)."""
    comments = _comments(model)
    rows = ["| key | type | default | what it is |", "|---|---|---|---|"]
    below = []
    for name, info in model.model_fields.items():
        if name in skip:
            continue
        table, array = _table_of(info.annotation)
        if table is not None and table.model_fields:
            below.append((name, table, array))
            continue
        if info.is_required():
            default = "required"
        else:
            default = toml_value(info.get_default(call_default_factory=True))
        help_ = info.description or comments.get(name, "")
        rows.append(f"| `{name}` | {escape(type_text(info.annotation, info.metadata))} | {default} "
                    f"| {escape(rst_to_md(help_))} |")
    return rows if len(rows) > 2 else [], below


def model_doc(model: type) -> list[str]:
    """A model's own docstring (not a base's), as Markdown paragraphs."""
    doc = model.__dict__.get("__doc__")
    return [rst_to_md(p) + "\n" for p in paragraphs(doc)] if doc else []


# What the scenario's models say of a table in code rather than in a comment: where its other keys go.
SCENARIO_NOTES = {
    "": "`brain_params` holds the fleet brain's parameters and `task` the task's `kind` and parameters: each "
        "plug-in's own, listed in [Built-in plug-ins](plugins.md).",
    "vessel": "`brain_params` holds this vessel's brain's parameters ([Built-in plug-ins](plugins.md#brains)).",
    "disturbance": "Every other key of the table is the kind's parameter ([Built-in plug-ins](plugins.md#disturbances)).",
    "sensor": "Every other key of the table is the kind's parameter ([Built-in plug-ins](plugins.md#sensors)).",
}


def _sections(model: type, key: str, array: bool, depth: int, skip: tuple[str, ...] = (),
              notes: dict[str, str] | None = None) -> list[str]:
    title = f"[[{key}]]" if array else f"[{key}]"
    out = [f"{'#' * depth} `{title}`", "", *model_doc(model)]
    rows, below = fields_table(model, skip)
    out += rows + ([""] if rows else [])
    if notes and key in notes:
        out += [notes[key], ""]
    for name, table, sub_array in below:
        out += _sections(table, f"{key}.{name}", sub_array, depth + 1)
    return out


def scenario_page() -> str:
    """Every table of a scenario file: its keys, types, defaults and what each is."""
    from fleet.scenario import Scenario

    rows, below = fields_table(Scenario)
    out = ["## Top level", "", *model_doc(Scenario), *rows, "", SCENARIO_NOTES[""], ""]
    for name, table, array in below:
        out += _sections(table, name, array, 2, skip=("params",), notes=SCENARIO_NOTES)
    return "\n".join(out)


# -- the built-in plug-ins ----------------------------------------------------------------------------
PLUGIN_KINDS = (("brains", "fleet.brains", "BRAINS", "brain_params"), ("tasks", "fleet.tasks", "TASKS", "task"),
                ("disturbances", "fleet.disturbances", "SEA", "disturbance"),
                ("sensors", "fleet.sensors", "SENSORS", "sensor"))


def plugins_page() -> str:
    """Every registered brain, task, disturbance and sensor: its summary, where it comes from, its parameters."""
    import importlib

    out = []
    shown: dict[type, tuple[str, str]] = {}  # tables of parameters shown: (name, anchor); pid and consensus share the paper's
    for plural, module, attr, table in PLUGIN_KINDS:
        kind = getattr(importlib.import_module(module), attr)
        out += [f"## {plural.capitalize()}", ""]
        for name in sorted(kind.registered(), key=lambda n: (n != "paper", n)):  # the paper's first: the others build on it
            found = kind.find(name)
            anchor = f"{plural}-{name.replace('_', '-')}"
            doc = paragraphs(inspect.getdoc(found.cls) or "")
            out += [f"### `{name}` {{ #{anchor} }}", "",
                    escape(rst_to_md(doc[0])) + "\n" if doc else "", f"From {code(found.source)}.\n"]
            if plural == "sensors":
                from fleet.cli.brains import reading_fields

                fields = reading_fields(found.cls.Reading)
                out.append("Reading: " + (", ".join(code(f) for f in fields) if fields else
                                          "its part of `obs.neighbours`") + ".\n")
            rows, below = fields_table(found.cls.Params)
            out += rows + ([""] if rows else [])
            for key, model, array in below:
                title = f"{table}.{key}" if plural == "brains" else key
                if model in shown:
                    out += [f"`[{title}]`: as [`{shown[model][0]}`'s](#{shown[model][1]}).", ""]
                    continue
                shown[model] = (name, anchor)
                out += _sections(model, title, array, 4)
            if not rows and not below:
                out += ["No parameters.", ""]
    return "\n".join(out)


# -- the wire contract --------------------------------------------------------------------------------
def _schema_type(prop: dict) -> str:
    if "$ref" in prop:
        return prop["$ref"].rsplit("/", 1)[-1]
    if "anyOf" in prop:
        return " or ".join(_schema_type(p) for p in prop["anyOf"])
    if "enum" in prop:
        return " | ".join(json.dumps(v) for v in prop["enum"])
    if "const" in prop:
        return json.dumps(prop["const"])
    kind = prop.get("type", "any")
    if kind == "array":
        if "prefixItems" in prop:
            return "[" + ", ".join(_schema_type(p) for p in prop["prefixItems"]) + "]"
        return f"[{_schema_type(prop.get('items', {}))}, …]"
    if kind == "object" and "additionalProperties" in prop and isinstance(prop["additionalProperties"], dict):
        return f"map of {_schema_type(prop['additionalProperties'])}"
    return kind


def _schema_bounds(prop: dict) -> str:
    marks = {"minimum": "≥", "exclusiveMinimum": ">", "maximum": "≤", "exclusiveMaximum": "<"}
    out = [f"{mark} {prop[k]}" for k, mark in marks.items() if k in prop]
    for low, high, unit in (("minLength", "maxLength", "characters"), ("minItems", "maxItems", "items")):
        lo, hi = prop.get(low), prop.get(high)
        if lo is not None and lo == hi:
            out.append(f"{lo} {unit}")
        elif lo is not None or hi is not None:
            out.append(f"{lo if lo is not None else 0}–{hi if hi is not None else '∞'} {unit}")
    if "anyOf" in prop:
        out += [b for p in prop["anyOf"] if (b := _schema_bounds(p))]
    return ", ".join(out)


def _fields_rows(schema: dict) -> list[str]:
    rows = ["| field | type | bounds | required |", "|---|---|---|---|"]
    required = set(schema.get("required", ()))
    for field, prop in schema.get("properties", {}).items():
        kind = f"always {json.dumps(prop['const'])}" if "const" in prop else _schema_type(prop)
        rows.append(f"| `{field}` | {escape(kind)} | {escape(_schema_bounds(prop))} "
                    f"| {'yes' if field in required else ''} |")
    return rows


def wire_page() -> str:
    """The key table and every message's fields and JSON Schema."""
    from fleet.protocol import MESSAGE_TYPES, json_schema, schema_name
    from tools.key_table import key_table

    out = ["## Key space", "", "`<run>` is the run id, `<id>` a vessel id.", "", key_table(), "",
           "## Messages", "",
           "Every payload is a msgpack map with the schema version `v`; decoding is strict: an unknown or "
           "missing field, a wrong type, a non-finite number or an out-of-range value is refused.", ""]
    for msg_name, msg_type in MESSAGE_TYPES.items():
        schema = json_schema(msg_type)
        name = schema_name(msg_type)
        out += [f"### `{name}` {{ #{name.replace('.', '-').lower()} }}", "",
                *model_doc(msg_type),
                f"Type `{msg_name}`; its JSON Schema is also [`docs/schema/{name}.json`](../schema/{name}.json).", "",
                *_fields_rows(schema), ""]
        for sub, sub_schema in schema.get("$defs", {}).items():
            if "properties" in sub_schema:
                out += [f"`{sub}`, in `{name}`:", "", *_fields_rows(sub_schema), ""]
        out += ['??? note "JSON Schema"', "", "    ```json",
                *("    " + line for line in json.dumps(schema, indent=2, ensure_ascii=False).splitlines()),
                "    ```", ""]
    return "\n".join(out)


# -- the benchmarks -----------------------------------------------------------------------------------
def benchmarks_page() -> str:
    """BENCHMARKS.md as a page of the site (its figures' paths made relative to docs/), then every
    script of benchmarks/ with the first paragraph of its docstring."""
    text = re.sub(r"\]\(docs/", "](", (ROOT / "BENCHMARKS.md").read_text()).rstrip()
    out = [text, "", "## The scripts", "",
           "Each prints its figures; `--help` gives its options. Run from the repository's root:", ""]
    for script in sorted((ROOT / "benchmarks").glob("*.py")):
        doc = ast.get_docstring(ast.parse(script.read_text())) or ""
        first = paragraphs(doc)[0] if doc.strip() else ""
        out.append(f"- `python benchmarks/{script.name}`" + (f": {escape(rst_to_md(first))}" if first else ""))
    return "\n".join(out) + "\n"

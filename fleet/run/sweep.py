"""A sweep's plan: ``--set KEY=VALUES`` overrides, their Cartesian product, one validated scenario per run.

Pure: text in, run specs out (no I/O, no clock). :mod:`fleet.run.sweep_runner` runs the specs.

KEY is a dotted path into the scenario's TOML tables with optional list indices
(``brain_params.docking.max_attempts``, ``disturbance[0].value``). VALUES are TOML literals separated by commas
at the top level (a comma inside brackets, braces or quotes belongs to the literal), each of which
may be a range:

- ``A..B`` with integers A and B: every integer from A to B, both included (``seed=1..200``);
- ``A..B/N`` with numbers or equally long arrays of numbers: N evenly spaced values from A to B,
  both included (``disturbance[0].value=[0,-4.1,-0.0375]..[0,-8.2,-0.075]/8``).

Every override is applied to the TOML data and validated by the scenario's own rules
(:func:`fleet.scenario.parse_scenario`) before anything runs; a bad one raises :class:`SweepError`
with one line that names the key.
"""

from __future__ import annotations

import copy
import hashlib
import itertools
import json
import math
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from fleet.protocol import mint_run_id
from fleet.scenario import ScenarioError, parse_scenario

SEED = "seed"
MAX_RUNS = 1_000_000  # a sweep larger than this is a typo in a range
_SEGMENT = re.compile(r"^([A-Za-z_][A-Za-z0-9_-]*)(?:\[(\d+)\])?$")
_OPEN, _CLOSE = "[{", "]}"


class SweepError(ValueError):
    """A sweep that cannot run; the message is one line naming the ``--set`` key."""


@dataclass(frozen=True)
class Override:
    """One ``--set``: the key and the values it takes, in order."""

    key: str
    values: tuple[Any, ...]


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: plain data, the same wherever it runs.

    ``toml`` is the scenario after the overrides, as validated; ``key`` is the cache key
    (:func:`cache_key`); ``run`` is the run id, derived from the key.
    """

    index: int
    run: str
    overrides: dict[str, Any]
    toml: str
    key: str
    beside: str | None = None  # the scenario file's folder: a brain named module:Class may sit there


def _top_level(text: str, sep: str) -> list[int]:
    """Positions of ``sep`` outside brackets, braces and quoted strings; SweepError if unbalanced."""
    depth, quote, hits, i = 0, "", [], 0
    while i < len(text):
        c = text[i]
        if quote:
            if c == "\\" and quote == '"':
                i += 1
            elif c == quote:
                quote = ""
        elif c in "\"'":
            quote = c
        elif c in _OPEN:
            depth += 1
        elif c in _CLOSE:
            depth -= 1
            if depth < 0:
                raise SweepError(f"unbalanced {c!r}")
        elif depth == 0 and text.startswith(sep, i):
            hits.append(i)
            i += len(sep) - 1
        i += 1
    if quote or depth:
        raise SweepError("unclosed quote" if quote else "unbalanced brackets")
    return hits


def _split(text: str, sep: str) -> list[str]:
    cuts = _top_level(text, sep)
    bounds = [-len(sep), *cuts, len(text)]
    return [text[a + len(sep):b].strip() for a, b in itertools.pairwise(bounds)]


def _literal(text: str) -> Any:
    """One TOML value (a number, boolean, string, array or inline table)."""
    if not text:
        raise SweepError("empty value")
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        hint = f" (a string is quoted: '\"{text}\"')" if re.fullmatch(r"[A-Za-z_][\w\-.]*", text) else ""
        raise SweepError(f"{text!r} is not a TOML value{hint}") from None


def _is_number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _spaced(a: float, b: float, n: int) -> list[float]:
    """n evenly spaced numbers from a to b, both ends exact."""
    return [a] + [a + (b - a) * i / (n - 1) for i in range(1, n - 1)] + [b]


def expand_range(text: str) -> list[Any]:
    """The values of one ``A..B`` or ``A..B/N`` item (see the module docstring)."""
    ends = _split(text, "..")
    if len(ends) != 2:
        raise SweepError(f"{text!r}: a range is A..B or A..B/N")
    first, rest = ends
    slash = _top_level(rest, "/")
    count = rest[slash[-1] + 1:].strip() if slash else None
    a, b = _literal(first), _literal(rest[:slash[-1]].strip() if slash else rest)
    if count is None:
        if not (type(a) is int and type(b) is int):
            raise SweepError(f"{text!r}: A..B is a range of integers; write A..B/N for N evenly spaced numbers")
        if abs(b - a) >= MAX_RUNS:
            raise SweepError(f"{text!r}: more than {MAX_RUNS} values")
        step = 1 if b >= a else -1
        return list(range(a, b + step, step))
    if not count.isdigit() or not 2 <= int(count) <= MAX_RUNS:
        raise SweepError(f"{text!r}: N of A..B/N is an integer from 2 to {MAX_RUNS}")
    n = int(count)
    if _is_number(a) and _is_number(b):
        values = _spaced(float(a), float(b), n)
        if type(a) is int and type(b) is int and all(v.is_integer() for v in values):
            return [int(v) for v in values]
        return values
    if (isinstance(a, list) and isinstance(b, list) and len(a) == len(b) and a
            and all(_is_number(x) for x in a + b)):
        columns = [_spaced(float(x), float(y), n) for x, y in zip(a, b)]
        return [list(v) for v in zip(*columns)]
    raise SweepError(f"{text!r}: the ends of A..B/N are numbers or arrays of numbers of the same length")


def parse_values(text: str) -> list[Any]:
    """The values of VALUES: comma-separated TOML literals and ranges, in order."""
    values: list[Any] = []
    for item in _split(text, ","):
        values.extend(expand_range(item) if _top_level(item, "..") else [_literal(item)])
    return values


def parse_set(spec: str) -> Override:
    """``KEY=VALUES`` → :class:`Override`; SweepError (one line naming the key) if it is not one."""
    key, eq, text = spec.partition("=")
    key = key.strip()
    if not eq or not key:
        raise SweepError(f"--set {spec!r}: expected KEY=VALUES, e.g. brain_params.docking.max_attempts=1,2,3")
    if not all(_SEGMENT.match(part) for part in key.split(".")):
        raise SweepError(f"--set {key}: not a key path (table.key, array[0].key)")
    try:
        return Override(key, tuple(parse_values(text.strip())))
    except SweepError as exc:
        raise SweepError(f"--set {key}: {exc}") from None


def apply(data: dict[str, Any], key: str, value: Any) -> dict[str, Any]:
    """A copy of the TOML data with ``key`` set to ``value``; missing tables are created."""
    out = copy.deepcopy(data)
    node: Any = out
    parts = key.split(".")
    for n, part in enumerate(parts):
        name, index = _SEGMENT.match(part).groups()
        last = n == len(parts) - 1
        if not isinstance(node, dict):
            raise SweepError(f"--set {key}: {'.'.join(parts[:n])} is not a table")
        if index is None:
            if last:
                node[name] = value
            else:
                node = node.setdefault(name, {})
            continue
        items, i = node.get(name), int(index)
        if not isinstance(items, list):
            raise SweepError(f"--set {key}: the scenario has no array {'.'.join(parts[:n] + [name])}")
        if i >= len(items):
            raise SweepError(f"--set {key}: index {i} is out of range ({name} has {len(items)} entries)")
        if last:
            items[i] = value
        else:
            node = items[i]
    return out


def format_value(value: Any) -> str:
    """A value as it is written on the command line: a compact TOML literal."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ",".join(format_value(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ",".join(f"{k}={format_value(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _problem(data: dict[str, Any], beside: str | None = None) -> tuple[str, str | None]:
    """(the TOML text of ``data``, the scenario's own one-line objection to it, or its sea's or its
    sensors', or None)."""
    from fleet.disturbance import DisturbanceError
    from fleet.disturbances import sea_of
    from fleet.sensor import SensorError
    from fleet.sensors import sensors_of

    text = tomli_w.dumps(data)
    folder = Path(beside) if beside else None
    try:
        sc = parse_scenario(text, "")
        sea_of(sc, folder)
        sensors_of(sc, folder)
    except ScenarioError as exc:
        return text, str(exc).removeprefix(": ")
    except (DisturbanceError, SensorError) as exc:
        return text, str(exc)
    return text, None


def _applied(data: dict[str, Any], chosen: dict[str, Any]) -> dict[str, Any]:
    for key, value in chosen.items():
        data = apply(data, key, value)
    return data


def _blame(data: dict[str, Any], chosen: dict[str, Any], message: str, several: set[str],
           beside: str | None = None) -> SweepError:
    """The error of an invalid combination, naming the overrides without which it would be valid."""
    culprits = [k for k in chosen
                if _problem(_applied(data, {j: v for j, v in chosen.items() if j != k}), beside)[1] is None]
    named = [f"{k}={format_value(chosen[k])}" if k in several else k for k in culprits or chosen]
    return SweepError(f"--set {', '.join(named)}: {message}")


def cache_key(toml: str, overrides: dict[str, Any], code_version: str) -> str:
    """sha256 (hex) of the scenario text, the canonical JSON of the overrides and the code version."""
    canonical = json.dumps(overrides, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256("\0".join((toml, canonical, code_version)).encode()).hexdigest()


def plan(base_toml: str, overrides: list[Override], code_version: str, beside: str | None = None) -> list[RunSpec]:
    """Every combination of the overrides' values as a validated :class:`RunSpec`, first key slowest
    (``beside``: the scenario file's folder, for brains named module:Class).

    The first invalid combination raises :class:`SweepError` naming the overrides to blame.
    """
    keys = [o.key for o in overrides]
    if len(set(keys)) != len(keys):
        twice = next(k for k in keys if keys.count(k) > 1)
        raise SweepError(f"--set {twice}: given twice; list its values in one --set")
    if any(not o.values for o in overrides):
        raise SweepError(f"--set {next(o.key for o in overrides if not o.values)}: no values")
    try:
        data = tomllib.loads(base_toml)
    except tomllib.TOMLDecodeError as exc:
        raise SweepError(f"the scenario is not valid TOML: {exc}") from None
    if math.prod(len(o.values) for o in overrides) > MAX_RUNS:
        raise SweepError(f"--set: the combinations make more than {MAX_RUNS} runs")
    several = {o.key for o in overrides if len(o.values) > 1}
    name = data.get("name", "run")
    specs = []
    for index, combo in enumerate(itertools.product(*(o.values for o in overrides))):
        chosen = dict(zip(keys, combo))
        toml, message = _problem(_applied(data, chosen), beside)
        if message is not None:
            raise _blame(data, chosen, message, several, beside)
        key = cache_key(toml, chosen, code_version)
        specs.append(RunSpec(index, mint_run_id(str(name), key[:12]), chosen, toml, key, beside))
    return specs


def swept_keys(overrides: list[Override]) -> list[str]:
    """The keys a summary groups by: those with more than one value, the seed only if nothing else is
    swept (seeds are repetitions of the same experiment)."""
    keys = [o.key for o in overrides if len(o.values) > 1]
    return [k for k in keys if k != SEED] or keys


def overridden(base_toml: str, overrides: list[Override], beside: Path | None = None) -> str:
    """The scenario's TOML text with one value per override applied and validated (``fleet run --set``;
    ``beside``: the scenario file's folder, for a disturbance named module:Class)."""
    several = next((o.key for o in overrides if len(o.values) != 1), None)
    if several is not None:
        raise SweepError(f"--set {several}: one value per key (`fleet sweep` runs several)")
    return plan(base_toml, overrides, "", str(beside) if beside else None)[0].toml

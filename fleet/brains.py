"""Finding brains by name (docs/design.md, "Brains"): the registry, ``module:Class``, parameters.

A brain is named by a registered name — an entry point of the group ``usv_fleet.brains``, which
is how the built-ins (``paper``, ``pid``, ``consensus``) and any installed package offer theirs —
or by ``module:Class``, where the module may also sit beside the scenario file. Every failure
(unknown name, import error, not a brain, bad parameters) is a :class:`fleet.brain.BrainError`
with one line naming the brain and, for a parameter, the field.
"""

from __future__ import annotations

import importlib
import inspect
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from fleet.brain import Brain, BrainContext, BrainError, BrainParams
from fleet.scenario import Scenario

ENTRY_POINT_GROUP = "usv_fleet.brains"
EXTERNAL = "external"  # the brain of a vessel left to a process the user starts (``--external``)


@dataclass(frozen=True)
class Found:
    """A brain class and where it came from."""

    name: str  # as the scenario names it
    cls: type[Brain]
    source: str  # "entry point <group>: <module:Class>" or "module <file>"
    package: str | None = None  # the distribution that registered it
    version: str | None = None  # its version

    @property
    def summary(self) -> str:
        doc = inspect.getdoc(self.cls) or ""
        return doc.splitlines()[0] if doc else ""


@dataclass(frozen=True)
class VesselBrain:
    """A vessel's brain, found and with its parameters validated: ready to build."""

    found: Found
    params: BrainParams

    @property
    def name(self) -> str:
        return self.found.name

    def context(self, scenario: Scenario, vessel: str) -> BrainContext:
        return BrainContext(scenario, vessel, self.params)

    def build(self, scenario: Scenario, vessel: str) -> Brain:
        """The brain of ``vessel``, constructed (what its constructor raises goes to the caller)."""
        ctx = self.context(scenario, vessel)
        brain = self.found.cls(ctx)
        if getattr(brain, "ctx", None) is not ctx:
            raise BrainError(f"brain {self.name!r}: {self.found.cls.__name__}.__init__ must call "
                             "super().__init__(ctx)")
        return brain

    def record(self) -> dict[str, Any]:
        """What the log keeps of it: name, source, package and version, parameters."""
        f = self.found
        return {"name": f.name, "source": f.source, "package": f.package, "version": f.version,
                "params": self.params.model_dump(mode="json")}


def registered() -> dict[str, metadata.EntryPoint]:
    """Every brain an installed package registers, by name."""
    return {ep.name: ep for ep in metadata.entry_points(group=ENTRY_POINT_GROUP)}


def _checked(name: str, obj: Any) -> type[Brain]:
    if not (inspect.isclass(obj) and issubclass(obj, Brain)):
        raise BrainError(f"brain {name!r}: {obj!r} is not a brain (a subclass of fleet.brain.Brain)")
    if inspect.isabstract(obj):
        raise BrainError(f"brain {name!r}: {obj.__name__} does not define step")
    if not (inspect.isclass(obj.Params) and issubclass(obj.Params, BrainParams)):
        raise BrainError(f"brain {name!r}: {obj.__name__}.Params is not a fleet.brain.BrainParams model")
    return obj


def _import(name: str, module: str, beside: Path | None):
    """Import ``module``, looking first in the folder ``beside`` (the scenario's)."""
    if beside is not None:
        sys.path.insert(0, str(beside))
    try:
        return importlib.import_module(module)
    except Exception as exc:  # whatever the module raises while importing is the brain's fault
        raise BrainError(f"brain {name!r}: cannot import {module}: {type(exc).__name__}: {exc}") from None
    finally:
        if beside is not None:
            sys.path.remove(str(beside))


def find(name: str, beside: Path | None = None) -> Found:
    """The brain named ``name``: a registered name or ``module:Class`` (``beside``: the scenario's folder)."""
    if ":" in name:
        module, _, attr = name.partition(":")
        mod = _import(name, module, beside)
        obj = mod
        for part in attr.split("."):
            if not hasattr(obj, part):
                raise BrainError(f"brain {name!r}: module {module} has no {attr}")
            obj = getattr(obj, part)
        where = getattr(mod, "__file__", None) or module
        return Found(name, _checked(name, obj), f"module {where}")
    eps = registered()
    if name not in eps:
        known = ", ".join(sorted(eps)) or "none installed"
        raise BrainError(f"unknown brain {name!r}: registered are {known}; or name one as module:Class")
    ep = eps[name]
    try:
        obj = ep.load()
    except Exception as exc:
        raise BrainError(f"brain {name!r}: cannot load {ep.value}: {type(exc).__name__}: {exc}") from None
    dist = ep.dist
    return Found(name, _checked(name, obj), f"entry point {ENTRY_POINT_GROUP}: {ep.value}",
                 dist.name if dist else None, dist.version if dist else None)


def params_of(found: Found, given: dict[str, Any]) -> BrainParams:
    """The brain's parameters validated by its own model; BrainError names the field."""
    try:
        return found.cls.Params.model_validate(given)
    except ValidationError as exc:
        err = exc.errors()[0]
        where = ".".join(str(p) for p in err["loc"])
        msg = "unknown parameter" if err["type"] == "extra_forbidden" else err["msg"].removeprefix("Value error, ")
        raise BrainError(f"brain {found.name!r}: brain_params.{where}: {msg}") from None


def fleet_brains(scenario: Scenario, beside: Path | None = None,
                 external: frozenset[str] = frozenset()) -> dict[str, VesselBrain]:
    """Every vessel's brain (but the ``external`` ones'), found once per name and validated."""
    found: dict[str, Found] = {}
    out = {}
    for v in scenario.ids:
        if v in external:
            continue
        name, given = scenario.brain_of(v)
        if name not in found:
            found[name] = find(name, beside)
        try:
            out[v] = VesselBrain(found[name], params_of(found[name], given))
        except BrainError as exc:
            raise BrainError(f"vessel {v}: {exc}") from None
    return out


def describe(found: Found) -> dict[str, Any]:
    """A brain for ``fleet brains``: name, summary, source, version and parameters with defaults."""
    params = []
    for field_name, info in found.cls.Params.model_fields.items():
        default = None if info.is_required() else info.get_default(call_default_factory=True)
        params.append({"name": field_name, "type": _type_name(info.annotation), "default": default,
                       "required": info.is_required(), "help": info.description or ""})
    return {"name": found.name, "summary": found.summary, "source": found.source, "package": found.package,
            "version": found.version, "params": params}


def _type_name(annotation: Any) -> str:
    return getattr(annotation, "__name__", None) or str(annotation).replace("typing.", "")

"""Finding plug-ins by name: brains and tasks alike (docs/design.md, "Plug-ins").

A plug-in is named by a registered name — an entry point of its group (``usv_fleet.brains``,
``usv_fleet.tasks``), which is how the built-ins and any installed package offer theirs — or by
``module:Class``, where the module may also sit beside the scenario file. Every failure (unknown
name, import error, not of the right kind, bad parameters) raises the kind's own error with one
line naming the kind, the name and, for a parameter, the field.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import sys
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ValidationError

from fleet.params import Params, first_error


@functools.cache
def installed() -> metadata.EntryPoints:
    """Every entry point of the installed packages, read once per process (a scan of every package's
    metadata: the fork server reads it once for all the agents it forks)."""
    return metadata.entry_points()


MISSING = object()  # what attribute() gives for a name a module lacks


def attribute(obj: Any, path: str) -> Any:
    """``obj``'s attribute at the dotted ``path`` (``Outer.Inner``), or :data:`MISSING`: the one walk
    of ``module:attr`` names, plug-ins' and policies' alike."""
    for part in path.split("."):
        obj = getattr(obj, part, MISSING)
        if obj is MISSING:
            break
    return obj


@dataclass(frozen=True)
class Found:
    """A plug-in class and where it came from."""

    name: str  # as the scenario names it
    cls: type
    source: str  # "entry point <group>: <module:Class>" or "module <file>"
    package: str | None = None  # the distribution that registered it
    version: str | None = None  # its version

    @property
    def summary(self) -> str:
        doc = inspect.getdoc(self.cls) or ""
        return doc.splitlines()[0] if doc else ""

    def record(self, params: Params) -> dict[str, Any]:
        """What a log keeps of it with its validated ``params``: name, source, package, version, parameters."""
        return {"name": self.name, "source": self.source, "package": self.package, "version": self.version,
                "params": params.model_dump(mode="json")}


@dataclass(frozen=True)
class Kind:
    """A kind of plug-in: its word, entry-point group, base class and error."""

    word: str  # "brain", "task"
    group: str  # the entry-point group
    base: type  # the abstract class a plug-in subclasses
    error: type[Exception]  # raised with one line
    method: str  # the method it must define
    params_base: type[Params]  # what its ``Params`` model subclasses

    def registered(self) -> dict[str, metadata.EntryPoint]:
        """Every plug-in of this kind an installed package registers, by name."""
        return {ep.name: ep for ep in installed().select(group=self.group)}

    def _checked(self, name: str, obj: Any) -> type:
        w, base = self.word, self.base
        if not (inspect.isclass(obj) and issubclass(obj, base)):
            raise self.error(f"{w} {name!r}: {obj!r} is not a {w} (a subclass of {base.__module__}.{base.__name__})")
        if inspect.isabstract(obj):
            raise self.error(f"{w} {name!r}: {obj.__name__} does not define {self.method}")
        pb = self.params_base
        if not (inspect.isclass(obj.Params) and issubclass(obj.Params, pb)):
            raise self.error(f"{w} {name!r}: {obj.__name__}.Params is not a {pb.__module__}.{pb.__name__} model")
        return obj

    def _import(self, name: str, module: str, beside: Path | None):
        """Import ``module``, looking first in the folder ``beside`` (the scenario's)."""
        if beside is not None:
            sys.path.insert(0, str(beside))
        try:
            return importlib.import_module(module)
        except Exception as exc:  # whatever the module raises while importing is the plug-in's fault
            raise self.error(f"{self.word} {name!r}: cannot import {module}: {type(exc).__name__}: {exc}") from None
        finally:
            if beside is not None:
                sys.path.remove(str(beside))

    def find(self, name: str, beside: Path | None = None) -> Found:
        """The plug-in named ``name``: a registered name or ``module:Class`` (``beside``: the scenario's folder)."""
        if ":" in name:
            module, _, attr = name.partition(":")
            mod = self._import(name, module, beside)
            obj = attribute(mod, attr)
            if obj is MISSING:
                raise self.error(f"{self.word} {name!r}: module {module} has no {attr}")
            where = getattr(mod, "__file__", None) or module
            return Found(name, self._checked(name, obj), f"module {where}")
        eps = self.registered()
        if name not in eps:
            known = ", ".join(sorted(eps)) or "none installed"
            raise self.error(f"unknown {self.word} {name!r}: registered are {known}; or name one as module:Class")
        ep = eps[name]
        try:
            obj = ep.load()
        except Exception as exc:
            raise self.error(f"{self.word} {name!r}: cannot load {ep.value}: {type(exc).__name__}: {exc}") from None
        dist = ep.dist
        return Found(name, self._checked(name, obj), f"entry point {self.group}: {ep.value}",
                     dist.name if dist else None, dist.version if dist else None)

    def construct(self, found: Found, ctx: Any, name: str, wrap: tuple[type[Exception], ...] = (ValueError,)) -> Any:
        """The plug-in ``found`` built with its context: one whose constructor raises what ``wrap``
        names, or that does not keep its context, is the kind's error, one line naming ``name``."""
        try:
            built = found.cls(ctx)
        except wrap as exc:
            raise self.error(f"{self.word} {name!r}: {exc}") from None
        if getattr(built, "ctx", None) is not ctx:
            raise self.error(f"{self.word} {name!r}: {found.cls.__name__}.__init__ must call super().__init__(ctx)")
        return built

    def params(self, found: Found, given: dict[str, Any], table: str) -> Params:
        """The plug-in's parameters validated by its own model; the error names ``table.field``."""
        try:
            return found.cls.Params.model_validate(given)
        except ValidationError as exc:
            raise self.error(f"{self.word} {found.name!r}: {table}.{first_error(exc)}") from None


def describe(found: Found) -> dict[str, Any]:
    """A plug-in for ``fleet brains`` / ``fleet tasks``: name, summary, source, version and parameters."""
    params = []
    for field_name, info in found.cls.Params.model_fields.items():
        default = None if info.is_required() else info.get_default(call_default_factory=True)
        if isinstance(default, BaseModel):  # a table of parameters: its keys and defaults
            default = default.model_dump(mode="json")
        params.append({"name": field_name, "type": _type_name(info.annotation), "default": default,
                       "required": info.is_required(), "help": info.description or ""})
    return {"name": found.name, "summary": found.summary, "source": found.source, "package": found.package,
            "version": found.version, "params": params}


def _type_name(annotation: Any) -> str:
    return getattr(annotation, "__name__", None) or str(annotation).replace("typing.", "")

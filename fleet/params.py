"""The base of every plug-in's parameters (brains, tasks): strict, immutable, finite.

A quoted number is an error, not a conversion; TOML arrays (nested ones too) arrive as lists and become tuples first
(declare them as tuples), as in scenarios.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, ValidationError, model_validator


class Params(BaseModel):
    """Parameters of a plug-in: a model of its own, validated once before anything starts."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True, allow_inf_nan=False)

    @model_validator(mode="before")
    @classmethod
    def _arrays_as_tuples(cls, data: Any) -> Any:
        if isinstance(data, dict):
            return {k: tuples(v) for k, v in data.items()}
        return data


def tuples(v: Any) -> Any:
    """A TOML array (nested, too) as a tuple: what every strict model of the project takes."""
    return tuple(tuples(x) for x in v) if isinstance(v, list) else v


def error_of(exc: ValidationError) -> tuple[str, str, bool]:
    """The first error of a validation: (where, the dotted path of the field; its message, without
    pydantic's "Value error, "; whether it is a key the model does not know). Every one-line error of
    a validation is made from this, each in its own words."""
    err = exc.errors()[0]
    return ".".join(str(p) for p in err["loc"]), err["msg"].removeprefix("Value error, "), err["type"] == "extra_forbidden"


def first_error(exc: ValidationError) -> str:
    """The first error of a validation as ``field.path: message`` (an unknown key: "unknown parameter")."""
    where, msg, unknown = error_of(exc)
    msg = "unknown parameter" if unknown else msg
    return f"{where}: {msg}" if where else msg

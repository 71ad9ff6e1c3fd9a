"""The parameter-field helper shared by every parameter dataclass (params, metrics, ...)."""

from __future__ import annotations

import dataclasses
from dataclasses import field

__all__ = ["param"]


def param(default=dataclasses.MISSING, *, unit: str = "-", doc: str = "", gt=None, ge=None, lt=None, le=None,
          choices: tuple | None = None, factory=None):
    """A parameter field: bounds, unit and description live here once, for validation,
    the service's request schema and the Capella mapping alike."""
    md = {"unit": unit, "doc": doc, "gt": gt, "ge": ge, "lt": lt, "le": le, "choices": choices}
    if factory is not None:
        return field(default_factory=factory, metadata=md)
    return field(default=default, metadata=md)

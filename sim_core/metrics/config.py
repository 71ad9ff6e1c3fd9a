"""Parameters of the mission metrics and subsystem budgets (``SimulationParams.metrics``).

Each metric family adds its own frozen dataclass here, built with :func:`sim_core._fields.param`
so that bounds, units and descriptions exist once.
"""

from __future__ import annotations

from dataclasses import dataclass

from .._fields import param

__all__ = ["MetricsConfig"]


@dataclass(frozen=True)
class MetricsConfig:
    """Which mission metrics to compute and their settings."""

    enabled: bool = param(True, doc="compute mission metrics after the run")

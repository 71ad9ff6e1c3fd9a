"""Mission metrics computed from a :class:`~sim_core.montecarlo.SwarmResult`."""

from .stats import swarm_statistics

__all__ = ["swarm_statistics"]

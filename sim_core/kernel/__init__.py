"""The compiled swarm kernel (private ``_physics``/``_swarm``) and its validated public face."""

from .single import PrescribedResult, integrate_prescribed

__all__ = ["PrescribedResult", "integrate_prescribed"]

"""Test helpers that are part of the public API: builders of small synthetic data files in the
exact layout of data the simulator reads but cannot ship (the Mars Climate Database is free on
request from LMD and not redistributable).

* :func:`~sim_core.testing.mcd_fixtures.write_synthetic_mcd` writes an MCD-layout data
  directory (``<scenario dir>/<scen>_NN_me.nc``, ``_sd.nc``, ``mountain.nc``) whose fields are
  analytic functions (:mod:`sim_core.testing.mcd_fixtures`), so a reader can be checked against
  closed forms.
"""

from .mcd_fixtures import write_synthetic_mcd

__all__ = ["write_synthetic_mcd"]

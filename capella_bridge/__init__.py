"""Capella bridge: Python4Capella button and headless capellambse path to the Tumbleweed service.

* :mod:`capella_bridge.mapping`      property values <-> API parameters and results (stdlib only)
* :mod:`capella_bridge.client`       the HTTP client (stdlib only)
* :mod:`capella_bridge.mbse_adapter` capellambse read / run / write / sweep
* :mod:`capella_bridge.cli`          ``tumbleweed capella run|sweep``
* ``capella_bridge/p4c/``            the Python4Capella button script

Importing this package imports nothing beyond the standard library (Python4Capella-safe).
"""

__all__ = ["mapping", "client"]

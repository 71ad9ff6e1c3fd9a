"""Capella bridge: Python4Capella buttons and headless capellambse path to the Tumbleweed service.

* :mod:`capella_bridge.mapping`      property values <-> API parameters and results, budget status (stdlib only)
* :mod:`capella_bridge.client`       the HTTP client and the progress line (stdlib only)
* :mod:`capella_bridge.safety`       write checks and restoring saves (stdlib only)
* :mod:`capella_bridge.p4c_button`   the buttons' code over Python4Capella's simplified API (stdlib only)
* :mod:`capella_bridge.optimize`     ``capella optimize``: options -> study spec -> SwarmSim.Optimization (stdlib only)
* :mod:`capella_bridge.mbse_adapter` capellambse init / run / fetch / sweep / optimize, every Arcadia level
* :mod:`capella_bridge.cli`          ``tumbleweed capella init|run|fetch|show|sweep|optimize``
* ``capella_bridge/p4c/``            the Python4Capella EASE scripts (Run / Init Swarm Simulation, Optimize Swarm Design)

Importing this package imports nothing beyond the standard library (Python4Capella-safe).
"""

__all__ = ["mapping", "client"]

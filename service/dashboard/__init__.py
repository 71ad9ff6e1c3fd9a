"""Concurrent-engineering dashboard: server-rendered pages under ``/ui`` served by the API itself.

Run list (live progress), run page (parameters, statistics with intervals, trajectory map,
coverage plots, downloads, provenance), comparison of runs, clone-with-changes form. See
:mod:`service.dashboard.routes` for the routes and the API-key handling.
"""

from .routes import router

__all__ = ["router"]

"""The ASGI app: ``uvicorn service.main:app`` (settings from ``TUMBLEWEED_*``)."""

from __future__ import annotations

import logging
import threading
from contextlib import asynccontextmanager

from fastapi import FastAPI
from fastapi.routing import APIRoute

from .api.deps import RunQueue
from .api.main import api_router
from .api.problems import BodySizeLimit, install_problem_handlers
from .api.routes import health
from .core.config import Settings, get_settings
from .dashboard import router as dashboard_router
from .store import RunStore

__all__ = ["create_app", "app"]

log = logging.getLogger(__name__)


def _unique_id(route: APIRoute) -> str:
    return f"{route.tags[0]}-{route.name}"  # stable operationIds -> stable clients and OpenAPI diffs


def _warm_data_version() -> None:
    """Build the default environment in the background so the first POST does not wait ~1 s."""
    from sim_core.params import Environment

    from . import _sim_adapter as sa

    try:
        sa.data_version(Environment())
    except Exception:  # noqa: BLE001
        log.exception("could not warm the default environment")


from .dashboard.docs import install_offline_docs  # noqa: E402 - beside the dashboard router


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    from .observe import configure_logging

    configure_logging(settings.log_format)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        if settings.warm_environment:
            threading.Thread(target=_warm_data_version, daemon=True).start()
        stop = None
        if settings.reaper_in_api:
            from .reaper import start_reaper

            stop = start_reaper(app.state.store, app.state.queue, settings, name="tumbleweed-api-reaper")
        yield
        if stop is not None:
            stop.set()
        app.state.store.r.close()

    app = FastAPI(
        title="Tumbleweed viewpoint service",
        version="1.0.0",
        summary="Monte Carlo runs of wind-driven Tumbleweed rover swarms on Mars",
        description="Submit runs (POST /v1/runs), poll them (GET /v1/runs/{id}), fetch statistics and products. "
                    "Errors are RFC 9457 application/problem+json. Query parameters are strict: an undeclared "
                    "one, or a single-valued one given twice, is refused with 422 naming it (a misspelt filter "
                    "must not silently return everything).",
        generate_unique_id_function=_unique_id,
        lifespan=lifespan,
    )
    from .worker import make_celery

    app.state.settings = settings
    app.state.store = RunStore.from_settings(settings)
    app.state.queue = RunQueue(make_celery(settings), settings.queue)
    install_problem_handlers(app)
    app.include_router(health.router)
    app.include_router(api_router, prefix=settings.api_v1_str)
    app.include_router(dashboard_router)  # /ui: the concurrent-engineering dashboard
    install_offline_docs(app)  # /docs, /redoc from packaged assets (no CDN)
    app.add_middleware(BodySizeLimit, max_bytes=settings.max_body_bytes)
    return app


app = create_app()

"""Aggregates the v1 routers (mounted under ``settings.api_v1_str``)."""

from fastapi import APIRouter, Depends

from .deps import get_owner, reject_unknown_query
from .routes import environments, runs
from .routes import studies

api_router = APIRouter(dependencies=[Depends(get_owner), Depends(reject_unknown_query)])
api_router.include_router(runs.router)
api_router.include_router(environments.router)
api_router.include_router(studies.router)

"""/v1/environments: what this server can simulate on."""

from __future__ import annotations

from fastapi import APIRouter

from ...models import EnvironmentList
from ..deps import OwnerDep, SettingsDep
from ..problems import problem_responses

router = APIRouter(prefix="/environments", tags=["environments"])

_CLIMATES = {"reference": "built-in analytic reference climate (MCD layout; not the Mars Climate Database)",
             "reference-dust-storm": "reference climate, dust-storm variant"}


@router.get("", response_model=EnvironmentList, summary="Terrains and climates runs can use",
            responses={**problem_responses(401)})
def list_environments(settings: SettingsDep, _owner: OwnerDep):
    items = []
    for terrain in ("builtin", *settings.terrain_files):
        tname = "MOLA MEGDR 4 px/deg (built in)" if terrain == "builtin" else terrain
        for climate, cdesc in _CLIMATES.items():
            items.append({"id": f"mars:{terrain}:{climate}", "kind": "mars", "terrain": terrain, "climate": climate,
                          "description": f"{tname}; {cdesc}",
                          "parameters": {"kind": "mars", "terrain": terrain, "climate": climate}})
    for d in settings.mcd_dirs:
        items.append({"id": f"mars:builtin:mcd:{d}", "kind": "mars", "terrain": "builtin", "climate": "mcd", "mcd_dir": d,
                      "description": f"Mars Climate Database at {d}",
                      "parameters": {"kind": "mars", "terrain": "builtin", "climate": "mcd", "mcd_dir": d}})
    items.append({"id": "uniform", "kind": "uniform", "description": "flat or constant-slope ground, constant wind and density "
                  "(set environment.uniform)", "parameters": {"kind": "uniform"}})
    return {"items": items}

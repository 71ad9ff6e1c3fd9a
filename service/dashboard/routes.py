"""The dashboard's routes under ``/ui`` (not part of the OpenAPI document).

Auth: the same API keys as ``/v1``. The key is entered once on ``/ui/login`` and kept in the
``tw_api_key`` cookie (SameSite=Strict); pages and fragments read it from there, and the page
JavaScript sends it as ``X-API-Key`` to ``/v1`` (submitting a run). The cookie is only ever
accepted for reading (GET) here, so it cannot be used for cross-site writes.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Annotated, Any
from urllib.parse import quote, unquote

from fastapi import APIRouter, Query, Request
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse, RedirectResponse, Response
from jinja2 import Environment, FileSystemLoader, select_autoescape

from ..api.deps import get_owner
from ..api.downloads import artifact_response
from ..artifacts import run_key, study_key
from ..api.problems import ProblemException, problem_body
from ..models import TERMINAL
from . import data, plots

__all__ = ["router", "COOKIE"]

HERE = Path(__file__).resolve().parent
COOKIE = "tw_api_key"
RUN_ID = re.compile(r"^[0-9a-f]{32}$")
STATIC = {"dashboard.js": "text/javascript", "dashboard.css": "text/css"}
MEDIA = {".png": "image/png", ".nc": "application/x-netcdf", ".json": "application/json"}

router = APIRouter(prefix="/ui", tags=["dashboard"], include_in_schema=False)

_env = Environment(loader=FileSystemLoader(HERE / "templates"), autoescape=select_autoescape(["html"]),
                   trim_blocks=True, lstrip_blocks=True)
_env.filters["fmt"] = data.fmt
_env.filters["pct"] = lambda x: "—" if x is None else f"{100 * x:+.2f} %"
_env.filters["tojson_pretty"] = lambda x: json.dumps(x, indent=2, sort_keys=True)
_env.filters["unit"] = data.unit_text
_env.filters["q"] = data.fmt_q
_env.filters["n"] = data.fmt_n
_env.filters["short_ts"] = lambda t: t[5:16] if t else "—"  # "2026-12-16 18:52:51 UTC" -> "12-16 18:52"


# ---------------------------------------------------------------- helpers

def _key(request: Request) -> str | None:
    k = request.headers.get("x-api-key")
    if k is None and COOKIE in request.cookies:
        k = unquote(request.cookies[COOKIE]) or None
    return k


def _owner(request: Request) -> str:
    """The caller's owner name (raises the 401 problem of /v1 on a missing or wrong key)."""
    return get_owner(request.app.state.settings, _key(request))


def _needs_key(request: Request) -> bool:
    s = request.app.state.settings
    return bool(s.api_key or s.named_keys)


def _render(request: Request, name: str, status: int = 200, headers: dict | None = None, **ctx: Any) -> HTMLResponse:
    from sim_core import __version__ as simv

    s = request.app.state.settings
    ctx.setdefault("me", None)
    base = {"request": request, "needs_key": _needs_key(request), "sim_core_version": simv,
            "server_commit": data.server_commit(), "app_version": request.app.version,
            "queue": s.queue, "api": s.api_v1_str}
    html = _env.get_template(name).render(**base, **ctx)
    return HTMLResponse(html, status_code=status, headers=headers)


def _problem_page(request: Request, exc: ProblemException, me: str | None = None) -> HTMLResponse:
    body = problem_body(exc.status, exc.detail, kind=exc.kind, title=exc.title, instance=request.url.path, **exc.extra)
    return _render(request, "problem.html", status=exc.status, problem=body, me=me)


def _page_auth(request: Request) -> str | Response:
    """Owner for an HTML page, or a redirect to the login page."""
    try:
        return _owner(request)
    except ProblemException as exc:
        if exc.status == 401:
            nxt = request.url.path + (f"?{request.url.query}" if request.url.query else "")
            return RedirectResponse(f"/ui/login?next={quote(nxt, safe='')}", status_code=303)
        raise


def _run(request: Request, run_id: str) -> dict:
    if not RUN_ID.match(run_id):
        raise ProblemException(422, f"{run_id!r} is not a run id (32 hex digits)", kind="invalid-parameters",
                               title="Invalid parameters", errors=[{"field": "run_id", "message": "32 hex digits"}])
    rec = request.app.state.store.get(run_id)
    if rec is None:
        raise ProblemException(404, f"no run {run_id}", kind="run-not-found", title="Run not found")
    return rec


def _can_edit(request: Request, me: str, rec: dict) -> bool:
    """Archive / delete buttons: the owner or an admin key (the rule of ``require_owner`` on /v1)."""
    return rec.get("owner") in (None, me) or me in request.app.state.settings.admins


def _filters(owner, label, study, status) -> dict[str, str | None]:
    return {"owner": owner or None, "label": label or None, "study": study or None, "status": status or None}


Filter = Annotated[str | None, Query(max_length=200)]


# ---------------------------------------------------------------- login

@router.get("/login", response_class=HTMLResponse)
def login(request: Request, next: Annotated[str, Query(max_length=2000)] = "/ui", error: str | None = None):
    if not next.startswith("/ui") or next.startswith("//"):
        next = "/ui"
    return _render(request, "login.html", next=next, error=error)


@router.get("/whoami")
def whoami(request: Request):
    try:
        return {"owner": _owner(request)}
    except ProblemException as exc:
        return JSONResponse(problem_body(exc.status, exc.detail, kind=exc.kind, title=exc.title),
                            status_code=exc.status, media_type="application/problem+json")


@router.get("/static/{name}")
def static(name: str):
    if name not in STATIC:
        raise ProblemException(404, f"no static file {name}")
    return FileResponse(HERE / "static" / name, media_type=STATIC[name], headers={"Cache-Control": "no-cache"})


# ---------------------------------------------------------------- run list

Sort = Annotated[str | None, Query(max_length=200, pattern=r"^(created|status|owner|n_rovers|distance_km|fraction_moved|p:[\w.\[\]]+)$")]
Dir = Annotated[str | None, Query(pattern="^(asc|desc)$")]
Archived = Annotated[str | None, Query(pattern="^(hide|show|only)$")]


def _list(request: Request, me: str, f: dict, archived, sort, dir) -> tuple[list[dict], dict, str]:
    rows, facets = data.list_rows(request.app.state.store, **f, archived=archived, sort=sort,
                                  desc=None if dir is None else dir == "desc", me=me,
                                  admins=request.app.state.settings.admins)
    view = {**f, "archived": archived, "sort": sort, "dir": dir}
    return rows, facets, "&".join(f"{k}={quote(v)}" for k, v in view.items() if v)


@router.get("", response_class=HTMLResponse)
@router.get("/", response_class=HTMLResponse)
def run_list(request: Request, owner: Filter = None, label: Filter = None, study: Filter = None, status: Filter = None,
             archived: Archived = None, sort: Sort = None, dir: Dir = None):
    me = _page_auth(request)
    if isinstance(me, Response):
        return me
    f = _filters(owner, label, study, status)
    rows, facets, qs = _list(request, me, f, archived, sort, dir)
    return _render(request, "runs.html", me=me, rows=rows, facets=facets, filters={**f, "archived": archived},
                   qs=qs, view=_view(f, archived, sort, dir))


@router.get("/fragments/runs", response_class=HTMLResponse)
def run_rows(request: Request, owner: Filter = None, label: Filter = None, study: Filter = None, status: Filter = None,
             archived: Archived = None, sort: Sort = None, dir: Dir = None):
    """The whole run table (header too: its design-variable columns follow the listed runs)."""
    me = _owner(request)
    f = _filters(owner, label, study, status)
    rows, facets, _qs = _list(request, me, f, archived, sort, dir)
    active = sum(r["status"] not in TERMINAL for r in rows)
    return _render(request, "_runs_table.html", rows=rows, facets=facets, view=_view(f, archived, sort, dir),
                   headers={"X-Active-Runs": str(active)})


def _view(f: dict, archived, sort, dir) -> dict[str, Any]:
    """Sort state and the query string of the filters (header links keep the filters)."""
    keep = "&".join(f"{k}={quote(v)}" for k, v in {**f, "archived": archived}.items() if v)
    return {"sort": sort or "created", "dir": dir, "keep": keep}


# ---------------------------------------------------------------- one run

def _run_context(request: Request, rec: dict) -> dict[str, Any]:
    st, settings = request.app.state.store, request.app.state.settings
    row = data.run_row(st, rec)
    res = rec.get("result") or {}
    partial = []
    if rec["status"] not in TERMINAL:
        from .. import _sim_adapter as sa

        summaries = st.chunk_summaries(rec["id"])
        if summaries:
            from ..store import json_safe

            partial = data.partial_rows(json_safe(sa.partial_statistics(list(summaries.values()))))
    files = data.files_of(settings.artifact_store(), rec["id"]) if rec["status"] == "succeeded" else []
    avail = {f["name"] for f in files}
    plot_list = []
    if rec["status"] == "succeeded":
        for name, title in plots.PLOTS.items():
            if name == "coverage" and not ((res.get("metrics") or {}).get("coverage") or {}).get("vs_time"):
                continue
            if name == "coverage_map" and "trajectories.nc" not in avail:
                continue
            plot_list.append({"name": name, "title": title})
    study_ids = sorted(set(data.studies(st)[1].get(rec["id"], [])) | ({row["study"]} if row["study"] else set()))
    sections = data.metric_sections(res) if rec["status"] == "succeeded" else []
    return {"rec": rec, "row": row, "studies": study_ids, "params": data.param_fields(rec.get("params")),
            "sections": sections, "heads": data.headlines(sections), "partial": partial, "files": files, "has_map": "map.png" in avail, "plots": plot_list,
            "prov": data.provenance(st, rec), "error": rec.get("error")}


@router.get("/runs/{run_id}", response_class=HTMLResponse)
def run_page(request: Request, run_id: str, dedup: int = 0):
    me = _page_auth(request)
    if isinstance(me, Response):
        return me
    try:
        rec = _run(request, run_id)
    except ProblemException as exc:
        return _problem_page(request, exc, me)
    return _render(request, "run.html", me=me, dedup=bool(dedup), can_edit=_can_edit(request, me, rec),
                   **_run_context(request, rec))


@router.get("/fragments/runs/{run_id}/status", response_class=HTMLResponse)
def run_status_fragment(request: Request, run_id: str):
    _owner(request)
    rec = _run(request, run_id)
    ctx = _run_context(request, rec)
    return _render(request, "_status.html", headers={"X-Run-Status": rec["status"]}, **ctx)


@router.get("/runs/{run_id}/files/{name}")
def run_file(request: Request, run_id: str, name: str):
    _owner(request)
    rec = _run(request, run_id)
    settings = request.app.state.settings
    if name not in {f["name"] for f in data.files_of(settings.artifact_store(), rec["id"])}:
        raise ProblemException(404, f"run {run_id} has no file {name!r}", kind="artifact-missing", title="Not found")
    suffix = "." + name.rsplit(".", 1)[-1] if "." in name else ""
    return artifact_response(request, settings.artifact_store(), run_key(run_id, name),
                             MEDIA.get(suffix, "application/octet-stream"), f"{run_id}-{name}", inline=suffix == ".png")


@router.get("/runs/{run_id}/plots/{name}.png")
def run_plot(request: Request, run_id: str, name: str):
    _owner(request)
    rec = _run(request, run_id)
    if name not in plots.PLOTS:
        raise ProblemException(404, f"no plot {name!r}")
    if rec["status"] != "succeeded":
        raise ProblemException(409, f"run {run_id} is {rec['status']}", kind="run-not-finished", title="Result not available")
    png = plots.render(request.app.state.store, rec, request.app.state.settings.artifact_store(), name)
    if png is None:
        raise ProblemException(404, f"run {run_id} has no data for plot {name!r}", kind="artifact-missing")
    return Response(png, media_type="image/png", headers={"Cache-Control": "private, max-age=3600"})


@router.get("/runs/{run_id}/{doc}.json")
def run_json(request: Request, run_id: str, doc: str):
    """Downloads: ``parameters.json`` (canonical, re-submittable), ``provenance.json``, ``result.json``."""
    _owner(request)
    rec = _run(request, run_id)
    if doc == "parameters":
        body = rec["params"]
    elif doc == "provenance":
        body = {k: v for k, v in data.provenance(request.app.state.store, rec).items()}
    elif doc == "result" and rec["status"] == "succeeded":
        body = {"id": run_id, "owner": rec.get("owner"), "labels": data.labels_of(rec), "study": data.study_of(rec),
                "parameters": rec["params"], **rec["result"]}
    elif doc == "result":
        raise ProblemException(409, f"run {run_id} is {rec['status']}", kind="run-not-finished", title="Result not available")
    else:
        raise ProblemException(404, f"no document {doc!r}")
    return Response(json.dumps(body, indent=2, sort_keys=True, default=str), media_type="application/json",
                    headers={"Content-Disposition": f'attachment; filename="{run_id}-{doc}.json"'})


# ---------------------------------------------------------------- one study

STUDY_FILES = {"sensitivity.png": "image/png", "tornado.png": "image/png", "scatter.png": "image/png",
               "pareto.png": "image/png", "convergence.png": "image/png",
               "result.json": "application/json", "table.csv": "text/csv"}


def _study(request: Request, study_id: str) -> dict:
    if not RUN_ID.match(study_id):
        raise ProblemException(422, f"{study_id!r} is not a study id (32 hex digits)", kind="invalid-parameters",
                               title="Invalid parameters", errors=[{"field": "study_id", "message": "32 hex digits"}])
    v = data.study_view(request.app.state.store, study_id)
    if v is None:
        raise ProblemException(404, f"no study {study_id}", kind="study-not-found", title="Study not found")
    return v


@router.get("/studies/{study_id}", response_class=HTMLResponse)
def study_page(request: Request, study_id: str):
    me = _page_auth(request)
    if isinstance(me, Response):
        return me
    try:
        v = _study(request, study_id)
    except ProblemException as exc:
        return _problem_page(request, exc, me)
    return _render(request, "study.html", me=me, v=v)


@router.get("/fragments/studies/{study_id}", response_class=HTMLResponse)
def study_fragment(request: Request, study_id: str):
    _owner(request)
    v = _study(request, study_id)
    return _render(request, "_study_status.html", headers={"X-Run-Status": v["rec"]["status"]}, v=v)


@router.get("/studies/{study_id}/table.csv")
def study_table(request: Request, study_id: str):
    """The case table as it stands (also while the study runs)."""
    from sim_core.studies import table_csv

    _owner(request)
    v = _study(request, study_id)
    if v.get("optimize") is not None:
        from ..studies import optimize_table_csv

        text = optimize_table_csv(v["spec"], v["rows"], (v.get("result") or {}).get("optimization"))
    else:
        text = table_csv(v["spec"], v["rows"])
    return Response(text, media_type="text/csv",
                    headers={"Content-Disposition": f'attachment; filename="{study_id}-table.csv"'})


@router.get("/studies/{study_id}/files/{name}")
def study_file(request: Request, study_id: str, name: str):
    from ..studies import StudyStore, ensure_plots

    _owner(request)
    v = _study(request, study_id)
    st = request.app.state.store
    if name not in STUDY_FILES or v["rec"]["status"] != "succeeded":
        raise ProblemException(404, f"study {study_id} has no file {name!r}", kind="artifact-missing", title="Not found")
    store = request.app.state.settings.artifact_store()
    ensure_plots(StudyStore(st.r, st.p, st.ttl), study_id, store)
    return artifact_response(request, store, study_key(study_id, name), STUDY_FILES[name], f"{study_id}-{name}",
                             inline=name.endswith(".png"), missing=f"study {study_id} has no file {name!r}")


# ---------------------------------------------------------------- compare

def _compared(request: Request, ids: list[str], baseline: str | None) -> tuple[list[dict], int]:
    """The runs of ``ids`` (comma-separated or repeated) and the index of the baseline among them
    (``baseline``: a run id or its 8-digit prefix; default the first run)."""
    wanted = [i.strip() for part in ids for i in part.split(",") if i.strip()]
    if len(dict.fromkeys(wanted)) < 2:
        raise ProblemException(422, "select two or more runs to compare", kind="invalid-parameters",
                               title="Invalid parameters", errors=[{"field": "ids", "message": "at least two run ids"}])
    recs = [_run(request, i) for i in dict.fromkeys(wanted)]
    if not baseline:
        return recs, 0
    hit = [i for i, r in enumerate(recs) if r["id"] == baseline or (len(baseline) >= 8 and r["id"].startswith(baseline))]
    if len(hit) != 1:
        raise ProblemException(422, f"baseline {baseline!r} is not one of the compared runs", kind="invalid-parameters",
                               title="Invalid parameters", errors=[{"field": "baseline", "message": "one of ids"}])
    return recs, hit[0]


Ids = Annotated[list[str], Query(max_length=20)]
Baseline = Annotated[str | None, Query(max_length=32, pattern="^[0-9a-f]*$")]


@router.get("/compare", response_class=HTMLResponse)
def compare_page(request: Request, ids: Ids = [], baseline: Baseline = None):  # noqa: B006
    me = _page_auth(request)
    if isinstance(me, Response):
        return me
    try:
        recs, b = _compared(request, ids, baseline)
    except ProblemException as exc:
        return _problem_page(request, exc, me)
    rows = [data.run_row(request.app.state.store, r) for r in recs]
    provs = [data.provenance(request.app.state.store, r) for r in recs]
    files = [{f["name"] for f in data.files_of(request.app.state.settings.artifact_store(), r["id"])} for r in recs]
    qs = "ids=" + ",".join(r["id"] for r in recs) + f"&baseline={recs[b]['id']}"
    return _render(request, "compare.html", me=me, runs=rows, cmp=data.compare(recs, b), provs=provs, base=b,
                   has_map=["map.png" in f for f in files], qs=qs)


@router.get("/compare.csv")
def compare_csv(request: Request, ids: Ids = [], baseline: Baseline = None):  # noqa: B006
    """The comparison as CSV (quantity, unit, one column per run, changes against the baseline)."""
    _owner(request)
    recs, b = _compared(request, ids, baseline)
    name = f"compare-{recs[b]['id'][:8]}-vs-{len(recs) - 1}.csv"
    return Response(data.compare_csv(recs, b), media_type="text/csv",
                    headers={"Content-Disposition": f'attachment; filename="{name}"'})


# ---------------------------------------------------------------- new run / clone

def _form(request: Request, me: str, params: dict | None, source: dict | None) -> HTMLResponse:
    from ..models import RunRequest

    fields = data.param_fields(params)
    sections: dict[str, list] = {}
    for f in fields:
        sections.setdefault(f["section"], []).append(f)
    return _render(request, "form.html", me=me, sections=sections, source=source,
                   labels_supported="labels" in RunRequest.model_fields,
                   source_labels=", ".join(data.labels_of(source["rec"])) if source else "")


@router.get("/new", response_class=HTMLResponse)
def new_run(request: Request):
    me = _page_auth(request)
    if isinstance(me, Response):
        return me
    return _form(request, me, None, None)


@router.get("/runs/{run_id}/clone", response_class=HTMLResponse)
def clone_run(request: Request, run_id: str):
    me = _page_auth(request)
    if isinstance(me, Response):
        return me
    try:
        rec = _run(request, run_id)
    except ProblemException as exc:
        return _problem_page(request, exc, me)
    return _form(request, me, rec["params"], {"rec": rec, "row": data.run_row(request.app.state.store, rec)})

"""What the dashboard pages show, assembled from the run store (no HTML here).

Everything is read from the run records the API already keeps (``service.store``): the
dashboard adds no state of its own. Fields that later service changes may add to a record
(``labels``, ``study_id``) or to a result's provenance (``code_commit``, ``climate_sha256``,
``workers`` ...) are shown when present and marked "not recorded" otherwise (the one exception:
the ``archived`` flag, set by ``PUT /v1/runs/{id}/archive``).

Units: every quantity's unit comes from :func:`unit_for` (the parameter schema and the metric
catalogue). Intervals: fractions of a count (rovers that moved, rover-sols short of energy,
rovers reaching a target) get a Wilson score interval (:func:`wilson_interval`); other intervals are the
results' normal ones, clipped to the range the quantity can take.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import time
from datetime import datetime, timezone
from typing import Any

from ..models import TERMINAL
from ..store import RunStore

__all__ = ["flatten", "labels_of", "study_of", "run_row", "list_rows", "provenance", "param_fields",
           "files_of", "compare", "compare_csv", "delta", "fmt", "server_commit", "studies", "run_factors",
           "study_view", "unit_for", "unit_text", "wilson_interval", "metric_sections", "headlines", "sort_rows",
           "design_columns", "fmt_n", "fmt_q", "is_archived", "partial_rows"]

NOT_RECORDED = None  # rendered as "not recorded"


# ---------------------------------------------------------------- small helpers

def fmt(v: Any, digits: int = 4) -> str:
    """Compact human rendering of a value (numbers to ``digits`` significant figures)."""
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        if v == 0:
            return "0"
        if 1e-3 <= abs(v) < 1e6:
            return f"{v:.{digits}g}"
        return f"{v:.{digits - 1}e}"
    if isinstance(v, (list, tuple, dict)):
        return json.dumps(v)
    return str(v)


def unit_text(u: str | None) -> str:
    """A unit for display: dimensionless quantities show "1" (SI), a missing unit "—", powers as
    superscripts (km^2 -> km²)."""
    if not u:
        return "—"
    return "1" if u == "-" else u.replace("^-1", "⁻¹").replace("^2", "²").replace("^3", "³")


def fmt_n(v: Any, digits: int = 4) -> str:
    """A number in a metric table: like :func:`fmt`, but 1e4 <= |v| < 1e9 as digits with thin-space
    thousands separators (10 432, not 1.043e+04)."""
    if isinstance(v, float) and math.isfinite(v) and 1e4 <= abs(v) < 1e9:
        return f"{v:,.0f}".replace(",", "\u2009")
    if isinstance(v, int) and not isinstance(v, bool) and abs(v) >= 1e4:
        return f"{v:,d}".replace(",", "\u2009")
    return fmt(v, digits)


def fmt_q(v: Any, unit: str = "-", digits: int = 3) -> str:
    """A headline number: fractions as per cent, large values with thousands separators, else :func:`fmt`."""
    if not _num(v) or not math.isfinite(v):
        return fmt(v)
    if unit == "fraction":
        p = 100 * v
        return "0 %" if p == 0 else (f"{p:.{digits}g} %" if abs(p) >= 0.01 else f"{p:.1e} %")
    if abs(v) >= 10 ** digits and abs(v) < 1e9:
        return f"{v:,.0f}".replace(",", "\u2009")  # thin space: 47 730
    return fmt(v, digits)


def ts(x: float | None) -> str | None:
    return None if x is None else datetime.fromtimestamp(x, tz=timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def flatten(d: dict, prefix: str = "") -> dict[str, Any]:
    """Nested dict -> {dotted name: leaf} (lists are leaves)."""
    out: dict[str, Any] = {}
    for k, v in d.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(flatten(v, name + "."))
        else:
            out[name] = v
    return out


def _maybe_json(v: Any) -> Any:
    if isinstance(v, str):
        try:
            return json.loads(v)
        except ValueError:
            return v
    return v


def labels_of(rec: dict) -> list[str]:
    """A run's labels as ``key=value`` / ``tag`` strings (record field ``labels``: JSON dict or list)."""
    lab = _maybe_json(rec.get("labels"))
    if isinstance(lab, dict):
        return [f"{k}={v}" if v not in (None, "") else str(k) for k, v in sorted(lab.items())]
    if isinstance(lab, (list, tuple)):
        return [str(x) for x in lab]
    return [str(lab)] if lab else []


def study_of(rec: dict) -> str | None:
    s = rec.get("study_id") or rec.get("study")
    s = _maybe_json(s)
    if isinstance(s, dict):
        s = s.get("id")
    return str(s) if s else None


def _label_match(labels: list[str], want: str) -> bool:
    """``want`` matches a label exactly, or its key (``want=phase`` matches ``phase=B``)."""
    return any(lab == want or lab.split("=", 1)[0] == want for lab in labels)


# ---------------------------------------------------------------- rows of the run list

def run_row(st: RunStore, rec: dict) -> dict[str, Any]:
    """One line of the run list: status, owner, labels, study and progress (no partial statistics)."""
    run_id, chunks = rec["id"], rec["chunks"]
    n = chunks[-1][1] if chunks else 0
    status = rec["status"]
    done = set(range(len(chunks))) if status == "succeeded" else st.done_indices(run_id)
    prog = {} if status in TERMINAL else st.progress(run_id)
    num = 0.0
    for i, (a, b) in enumerate(chunks):
        if i in done:
            num += b - a
        elif i in prog and prog[i].get("steps_total"):
            num += (b - a) * prog[i]["steps_done"] / prog[i]["steps_total"]
    frac = min(1.0, num / n) if n else 1.0
    eta = None
    if status == "running" and rec.get("started_at") and 0 < frac < 1:
        eta = (time.time() - rec["started_at"]) * (1 - frac) / frac
    p = rec.get("params") or {}
    return {"id": run_id, "short": run_id[:8], "status": status, "owner": rec.get("owner", "?"),
            "labels": labels_of(rec), "study": study_of(rec), "fraction": frac, "percent": f"{100 * frac:.0f}",
            "chunks_done": len(done), "chunks_total": len(chunks), "n_rovers": n,
            "duration_sols": (p.get("mission") or {}).get("duration_sols"), "seed": p.get("seed"),
            "created": ts(rec.get("created_at")), "created_at": rec.get("created_at"), "eta_s": eta,
            "cancel_requested": rec.get("cancel_requested", False), "archived": is_archived(rec),
            "error": (rec.get("error") or {}).get("title") if rec.get("error") else None}


def is_archived(rec: dict) -> bool:
    """The ``archived`` field of the run record (set by PUT /v1/runs/{id}/archive)."""
    return str(rec.get("archived", "")).lower() in ("1", "true")


def studies(st: RunStore, limit: int = 50) -> tuple[list[dict], dict[str, list[str]]]:
    """Newest studies (``service.studies``) with names, case counts and an honest status text,
    and run id -> ids of the studies using it."""
    try:
        from ..studies import StudyStore, status_text
    except ImportError:  # a deployment without trade studies
        return [], {}
    ss = StudyStore(st.r, st.p, st.ttl)
    out, runs = [], {}
    for sid in st.r.zrevrange(f"{st.p}:studies", 0, limit - 1):
        rec = ss.get(sid)
        if rec is None:
            continue
        counts, _cached = ss.counts(sid)
        spec = rec.get("spec") if isinstance(rec.get("spec"), dict) else {}
        if spec.get("execution", "runs") == "runs":  # only run-backed cases have runs to list (batched: none)
            for c in ss.cases(sid).values():
                if c.get("run_id"):
                    runs.setdefault(c["run_id"], []).append(sid)
        for run_id in ss.r.hvals(ss.key(sid, "fullruns")):  # batched cases run in full
            runs.setdefault(run_id, []).append(sid)
        design = spec.get("design")
        out.append({"id": sid, "short": sid[:8], "name": spec.get("name") or f"study {sid[:8]}",
                    "status": rec["status"], "status_text": status_text(rec["status"], rec["n_cases"], counts),
                    "owner": rec.get("owner"), "n_cases": rec.get("n_cases"), "statuses": counts,
                    "design": design.get("type") if isinstance(design, dict) else design, "created": ts(rec.get("created_at"))})
    return out, runs


def run_factors(st: RunStore, limit: int = 50) -> dict[str, dict[str, Any]]:
    """run id -> {factor: value} of the study case it ran (execution ``runs``, or a batched case run
    in full); a batched study's case records are not read (a 10^4-case study on every refresh)."""
    try:
        from ..studies import StudyStore, spec_and_design
    except ImportError:
        return {}
    ss = StudyStore(st.r, st.p, st.ttl)
    out: dict[str, dict[str, Any]] = {}
    for sid in st.r.zrevrange(f"{st.p}:studies", 0, limit - 1):
        rec = ss.get(sid)
        if rec is None:
            continue
        run_ids = {int(k): v for k, v in ss.r.hgetall(ss.key(sid, "fullruns")).items()}
        spec = rec.get("spec") if isinstance(rec.get("spec"), dict) else {}
        if spec.get("execution", "runs") == "runs":
            run_ids.update({i: c["run_id"] for i, c in ss.cases(sid).items() if c.get("run_id")})
        if not run_ids:
            continue
        try:
            _spec, design = spec_and_design(sid, rec["spec"], ss)
        except Exception:  # noqa: BLE001 - a spec of an older version: no factor columns
            continue
        for i, run_id in run_ids.items():
            if i < len(design.cases):
                out.setdefault(run_id, design.cases[i])
    return out


def study_view(st: RunStore, study_id: str) -> dict[str, Any] | None:
    """Everything the study page shows: record, factors with units, case table, progress, analysis."""
    from sim_core.studies.analysis import table_rows

    from ..studies import StudyStore, build_outcomes, spec_and_design, status_text

    ss = StudyStore(st.r, st.p, st.ttl)
    rec = ss.get(study_id)
    if rec is None:
        return None
    from ..studies import is_optimize, optimize_rows

    spec, design = spec_and_design(study_id, rec["spec"], ss)
    cases = ss.cases(study_id)
    counts: dict[str, int] = {}
    for c in cases.values():
        counts[c.get("status", "?")] = counts.get(c.get("status", "?"), 0) + 1
    optimize = is_optimize(rec["spec"])
    rows = optimize_rows(spec, cases) if optimize else table_rows(spec, design, build_outcomes(ss, study_id, len(design)))
    n = rec["n_cases"]
    ended = counts.get("succeeded", 0) + counts.get("failed", 0)
    unit_of = unit_for  # the dashboard's one unit lookup
    factors = [{"name": f.name, "unit": unit_of(f.name), "kind": f.kind,
                "spread": (list(f.levels) if f.levels is not None else list(f.range) if f.range is not None
                           else f.distribution.to_dict())} for f in spec.factors]
    responses = [{"name": r.name, "path": r.path, "unit": unit_of(r.path)} for r in spec.responses]
    result = rec.get("result") if rec["status"] == "succeeded" else None
    opt = optimization_view(spec, rec["spec"], (result or {}).get("optimization"), cases) if optimize else None
    return {"rec": rec, "spec": spec, "optimize": opt, "name": spec.name or f"study {study_id[:8]}", "factors": factors,
            "responses": responses, "rows": rows, "counts": counts, "n_cases": n, "ended": ended,
            "percent": int(100 * ended / n) if n else 100, "status_text": status_text(rec["status"], n, counts),
            "terminal": rec["status"] in ("succeeded", "failed", "canceled"), "result": result,
            "full_runs": {int(k): v for k, v in ss.r.hgetall(ss.key(study_id, "fullruns")).items()},
            "created": ts(rec.get("created_at")), "finished": ts(rec.get("finished_at"))}


def optimization_view(spec, spec_dict: dict, block: dict | None, cases: dict[int, dict]) -> dict[str, Any]:
    """The optimisation part of the study page: objectives, constraints, budget and (once it has
    succeeded) the front with intervals, the recommendation and the evaluation counts."""
    d = spec_dict.get("design") or {}
    objectives = [{"path": o.get("path"), "name": o.get("name") or o.get("path"), "sense": o.get("sense"),
                   "unit": unit_for(o.get("path") or "")} for o in (d.get("objectives") or [])]
    out: dict[str, Any] = {"objectives": objectives, "constraints": d.get("constraints") or [],
                           "budget": d.get("budget") or {}, "algorithm": d.get("algorithm"), "batch": d.get("batch"),
                           "reevaluate_rovers": d.get("reevaluate_rovers"),
                           "n_reevaluations": sum(1 for c in cases.values() if c.get("reevaluation_of") is not None),
                           "n_cached": sum(1 for c in cases.values() if c.get("deduplicated")),
                           "front": [], "recommended": None, "n_feasible": None, "last": None}
    if not block:
        return out
    objectives = [{**o, "path": o2.get("path", o.get("path")), "name": o2.get("name") or o.get("name"),
                   "sense": o2.get("sense", o.get("sense"))}
                  for o, o2 in zip(objectives, block.get("objectives") or objectives)] or objectives
    out["objectives"] = objectives
    rec = block.get("recommended") or None
    front = []
    for p in block.get("front") or []:
        resp = p.get("responses") or {}
        vals = []
        for o in objectives:
            key = o["name"] if o["name"] in resp else o["path"]
            iv = (p.get("intervals") or {}).get(o["path"]) or (p.get("intervals") or {}).get(o["name"]) or [None, None]
            vals.append({"value": resp.get(key), "low": iv[0] if iv else None, "high": iv[1] if len(iv or []) > 1 else None})
        # the case whose run reproduces the reported numbers: the re-evaluation with more rovers, if any
        reev = [i for i, c in sorted(cases.items()) if c.get("reevaluation_of") == p["index"]
                and c.get("status") == "succeeded" and c.get("n_rovers") == p.get("n_rovers")]
        run_case = reev[-1] if p.get("reevaluated") and reev else p["index"]
        front.append({"index": p["index"], "run_case": run_case, "factors": p.get("factors") or {}, "objectives": vals,
                      "recommended": bool(rec) and rec.get("index") == p["index"],
                      "n_rovers": p.get("n_rovers") or (cases.get(p["index"]) or {}).get("n_rovers")})
    out["front"] = front
    out["recommended"] = rec
    out["n_feasible"] = len(block.get("feasible") or [])
    out["n_evaluations"] = len(block.get("evaluations") or [])
    conv = block.get("convergence") or []
    out["last"] = conv[-1] if conv else None
    return out


MAX_DESIGN_COLUMNS = 3
KEY_METRICS = (("distance_km", "mean distance", "km"), ("fraction_moved", "moved", "fraction"))
SORTS = ("created", "status", "owner", "n_rovers", "distance_km", "fraction_moved")
_STATUS_ORDER = {"running": 0, "queued": 1, "failed": 2, "canceled": 3, "succeeded": 4}


def key_metrics(rec: dict) -> dict[str, Any]:
    """The run list's metric columns, from the result's statistics (``None`` before it succeeded)."""
    st = (rec.get("result") or {}).get("statistics") or {} if rec.get("status") == "succeeded" else {}
    d = st.get("distance_km")
    return {"distance_km": d.get("avg") if isinstance(d, dict) else None,
            "fraction_moved": st.get("fraction_of_rovers_that_moved")}


def design_columns(rows: list[dict], max_cols: int = 8) -> list[dict[str, str]]:
    """Parameters whose value differs between the listed runs (schema order, the seed excluded: it has
    its own column), with their units: ``[{"name", "label", "unit"}]``."""
    flats = [r["_flat"] for r in rows]
    if len(flats) < 2:
        return []
    order = {f["name"]: i for i, f in enumerate(_schema())}
    units = _param_units()
    keys = sorted({k for fl in flats for k in fl} - {"seed"}, key=lambda k: (order.get(k, 10**6), k))
    cols = []
    for k in keys:
        if len({json.dumps(fl.get(k), sort_keys=True) for fl in flats}) > 1:
            cols.append({"name": k, "label": k.rsplit(".", 1)[-1], "unit": units.get(k, "-")})  # full name: title
    return cols[:max_cols]


def sort_rows(rows: list[dict], sort: str | None, desc: bool | None = None) -> list[dict]:
    """Sort the run list by ``sort`` (one of SORTS, or ``p:<parameter>``); missing values last either way.

    Default direction: newest / largest first for created and the metrics, ascending otherwise."""
    sort = sort or "created"
    if desc is None:
        desc = sort in ("created", "distance_km", "fraction_moved")

    def value(r: dict) -> Any:
        if sort == "created":
            return r.get("created_at")
        if sort == "status":
            return _STATUS_ORDER.get(r["status"], 9)
        if sort in ("owner", "n_rovers"):
            return r.get(sort)
        if sort in ("distance_km", "fraction_moved"):
            return r["metrics"].get(sort)
        if sort.startswith("p:"):
            v = r["_flat"].get(sort[2:])
            return v if _num(v) or isinstance(v, str) else (json.dumps(v) if v is not None else None)
        raise ValueError(f"unknown sort key {sort!r}")

    have = [r for r in rows if value(r) is not None]
    missing = [r for r in rows if value(r) is None]
    nums = all(_num(value(r)) for r in have)
    have.sort(key=(lambda r: value(r)) if nums else (lambda r: str(value(r))), reverse=desc)
    return have + missing


def list_rows(st: RunStore, *, owner: str | None = None, label: str | None = None, study: str | None = None,
              status: str | None = None, archived: str | None = None, sort: str | None = None,
              desc: bool | None = None, me: str | None = None, admins: frozenset[str] = frozenset(),
              limit: int = 200) -> tuple[list[dict], dict[str, Any]]:
    """The run list, filtered and sorted (newest first by default; archived runs hidden unless
    ``archived`` is ``show`` or ``only``); plus the facets (owners, labels, studies) for the filter menus
    and ``columns``: the design-variable columns (parameters differing between the listed runs)."""
    ids, _total = st.list(0, limit)
    study_list, run_studies = studies(st)
    factors = run_factors(st)
    rows, facets = [], {"owners": set(), "labels": set()}
    for run_id in ids:
        rec = st.get(run_id)
        if rec is None:
            continue
        labs = labels_of(rec)
        stu = sorted(set(run_studies.get(run_id, [])) | ({study_of(rec)} if study_of(rec) else set()))
        facets["owners"].add(rec.get("owner", "?"))
        facets["labels"].update(labs)
        if owner and rec.get("owner") != owner:
            continue
        if label and not _label_match(labs, label):
            continue
        if study and not any(s == study or s.startswith(study) for s in stu):
            continue
        if status and rec["status"] != status:
            continue
        arch = is_archived(rec)
        if (archived == "only" and not arch) or (archived not in ("show", "only") and arch):
            continue
        rows.append({**run_row(st, rec), "studies": stu, "factors": factors.get(run_id, {}),
                     "metrics": key_metrics(rec), "_flat": flatten(rec.get("params") or {}),
                     "can_edit": me is not None and (rec.get("owner") in (None, me) or me in admins)})
    rows = sort_rows(rows, sort, desc)
    # study factors first, then schema order; beyond MAX_DESIGN_COLUMNS the differences are tags in one
    # "other differences" cell (the table stays within a 1400 px window)
    factor_names = {k for r in rows for k in r["factors"]}
    every = sorted(design_columns(rows, max_cols=10**6), key=lambda c: c["name"] not in factor_names)
    cols, extra = every[:MAX_DESIGN_COLUMNS], every[MAX_DESIGN_COLUMNS:]
    # columns nobody fills are left out (a narrower table)
    show = {"labels": any(r["labels"] for r in rows), "study": any(r["studies"] for r in rows),
            "factors": any(r["factors"] for r in rows)}
    return rows, {"owners": sorted(facets["owners"]), "labels": sorted(facets["labels"]), "studies": study_list,
                  "columns": cols, "extra_columns": extra, "show": show}


# ---------------------------------------------------------------- provenance

def server_commit() -> str | None:
    """Commit of the code the API process runs (``TUMBLEWEED_COMMIT``, else ``git rev-parse``), or None."""
    from sim_core.provenance import code_commit

    c = code_commit()
    return None if c == "unknown" else c


def _chunk_meta(st: RunStore, run_id: str) -> dict[int, dict]:
    """Per chunk: worker host, attempt, kernel time (the per-rover arrays are dropped)."""
    out = {}
    for i, payload in st.chunk_results(run_id).items():
        out[i] = {"worker": payload.get("worker"), "attempt": payload.get("attempt"),
                  "wall_time_s": payload.get("wall_time_s"), "rover_steps": payload.get("rover_steps")}
    return out


def provenance(st: RunStore, rec: dict) -> dict[str, Any]:
    """Everything needed to reproduce the run, grouped for display; missing items are ``None``."""
    import sim_core

    res = rec.get("result") or {}
    prov = res.get("provenance") or {}
    params = rec.get("params") or {}
    chunks = rec.get("chunks") or []
    meta = _chunk_meta(st, rec["id"])
    workers = sorted({m["worker"] for m in meta.values() if m.get("worker")}) or prov.get("workers")
    canon = json.dumps(params, sort_keys=True, separators=(",", ":"))
    started, finished, created = rec.get("started_at"), rec.get("finished_at"), rec.get("created_at")
    kernel = [m["wall_time_s"] for m in meta.values() if m.get("wall_time_s") is not None]
    return {
        "code": {
            "sim_core version (worker)": prov.get("sim_core_version"),
            "code commit (worker)": prov.get("code_commit") or prov.get("commit"),
            "sim_core version (this API)": sim_core.__version__,
            "code commit (this API)": server_commit(),
        },
        "data": {
            "terrain": prov.get("terrain"),
            "terrain sha256": prov.get("terrain_sha256"),
            "climate": prov.get("climate"),
            "climate source": prov.get("climate_source"),
            "climate checksum": prov.get("climate_sha256") or prov.get("climate_checksum"),
            "data version (terrain + climate)": prov.get("data_version"),
            "start (J2000 TT days)": prov.get("start_j2000_tt_days"),
            "dedup key": rec.get("dedup_key"),
        },
        "parameters": {
            "seed": params.get("seed"),
            "canonical parameters sha256": hashlib.sha256(canon.encode()).hexdigest(),
            "environment": f"{(params.get('environment') or {}).get('kind')} / "
                           f"{(params.get('environment') or {}).get('terrain')} / "
                           f"{(params.get('environment') or {}).get('climate')}",
        },
        "chunking": {
            "chunks": len(chunks),
            "rovers per chunk": (chunks[0][1] - chunks[0][0]) if chunks else None,
            "aggregations": rec.get("aggregations"),
        },
        "timings": {
            "created": ts(created), "started": ts(started), "finished": ts(finished),
            "queued for [s]": (started - created) if started and created else None,
            "elapsed [s]": (finished - started) if finished and started else None,
            "kernel time, all chunks [s]": res.get("wall_time_s") if res else (sum(kernel) if kernel else None),
            "rover steps": res.get("rover_steps"),
        },
        "workers": {"hosts": ", ".join(workers) if workers else None},
        "chunk_table": [{"index": i, "rovers": f"{a}–{b - 1}", **meta.get(i, {})} for i, (a, b) in enumerate(chunks)],
        "canonical": params,
    }


# ---------------------------------------------------------------- parameters, statistics, metrics

@functools.lru_cache(maxsize=1)
def _schema() -> list[dict[str, Any]]:
    from sim_core.params import parameter_schema

    return parameter_schema()


def param_fields(values: dict[str, Any] | None = None) -> list[dict[str, Any]]:
    """Form fields, one per leaf parameter (schema order), with the value of ``values`` (else default)."""
    flat = flatten(values or {})
    out = []
    for f in _schema():
        v = flat.get(f["name"], f["default"])
        t = f["type"]
        if f.get("choices"):
            kind = "choice"
        elif t == "bool":
            kind = "bool"
        elif t.startswith("int"):
            kind = "int"
        elif t.startswith("float"):
            kind = "float"
        elif t.startswith("tuple") or isinstance(v, (list, tuple)):
            kind = "json"
        else:
            kind = "str"
        bounds = [f"{w} {f[k]}" for k, w in (("gt", ">"), ("ge", "≥"), ("lt", "<"), ("le", "≤")) if f.get(k) is not None]
        if kind in ("json", "choice"):
            text = json.dumps(v)  # choices keep their JSON type (metrics.coverage.nside is an int)
        else:
            text = "" if v is None else (str(v).lower() if kind == "bool" else str(v))
        out.append({"name": f["name"], "section": f["name"].split(".")[0] if "." in f["name"] else "run",
                    "kind": kind, "value": v, "text": text, "nullable": "None" in t,
                    "choices": [{"json": json.dumps(c), "label": str(c)} for c in f.get("choices") or ()], "unit": f.get("unit") or "",
                    "doc": f.get("doc") or "", "bounds": ", ".join(bounds), "default": f["default"],
                    "changed": v != f["default"] and not (isinstance(v, list) and list(map(list, f["default"] or ())) == v)})
    return out


def partial_rows(partial: dict[str, Any]) -> list[dict[str, Any]]:
    """Statistics of the chunks finished so far, as metric rows with units; the partial quantities
    (distance, lifetime, speeds) are >= 0 by definition, so their lower bounds are clipped at 0."""
    rows = []
    for k, v in partial.items():
        ci = v.get("ci95") or [None, None]
        rows.append(_interval_row(k, {"avg": v.get("mean"), "std": v.get("std"), "n": v.get("n"), "min": 0.0,
                                      "ci95_low": ci[0], "ci95_high": ci[1]}, unit_for(k)))
        rows[-1]["min"] = None  # not known until the run ends (0 above only marks the quantity as >= 0)
        rows[-1]["label"] = k
    return rows


def files_of(store, run_id: str) -> list[dict[str, Any]]:
    """The run's product files in the artifact store (chunk track objects excluded)."""
    from ..artifacts import StoreUnavailable, run_key

    try:
        objs = store.list(run_key(run_id))
    except StoreUnavailable:
        return []  # the page still renders; the downloads come back with the store
    return [{"name": k, "bytes": n} for k, n in sorted(objs.items()) if "/" not in k]


# ---------------------------------------------------------------- comparison

# a relative change is shown only against a baseline clearly away from 0: |base| > REL_FLOOR * |value|
# (else "+184181 %" of a quantity that was ~0); beyond REL_MAX_RATIO the change reads as a ratio
REL_FLOOR = 1e-3
REL_MAX_RATIO = 10.0


def delta(base: Any, v: Any, unit: str = "-") -> dict[str, Any] | None:
    """The change of ``v`` against the baseline value ``base``: ``{"abs", "rel", "text", "rel_text", "sign"}``.

    ``abs`` = v - base (in the quantity's unit); ``rel`` = abs / |base| only where that is meaningful
    (numbers of the same sign, |base| not ~0 against |v|); above a factor REL_MAX_RATIO the relative change
    is written as a ratio ("×25.3") instead of thousands of per cent. ``None`` when either is not a number."""
    if not (_num(base) and _num(v)) or not (math.isfinite(base) and math.isfinite(v)):
        return None
    d = v - base
    if abs(d) <= 1e-12 * max(abs(base), abs(v)):
        d = 0.0 if isinstance(d, float) else d  # rounding noise of the same value (e.g. 4e-16 sol)
    out: dict[str, Any] = {"abs": d, "rel": None, "sign": (d > 0) - (d < 0),
                           "text": "±0" if d == 0 else ("+" if d > 0 else "-") + fmt_n(abs(d))
                           + ("" if unit in ("-", "fraction", "count") else f" {unit}"),
                           "rel_text": None}
    if d == 0:
        out["rel"] = 0.0 if base != 0 else None
        return out
    if base != 0 and abs(base) > REL_FLOOR * abs(v) and (base > 0) == (v > 0 or v == 0):
        rel = d / abs(base)
        out["rel"] = rel
        ratio = v / base
        if ratio >= REL_MAX_RATIO:
            out["rel_text"] = f"×{ratio:.3g}"
        elif abs(rel) < 1e-4:
            out["rel_text"] = "<0.01 %" if rel > 0 else "> -0.01 %"
        else:
            out["rel_text"] = f"{100 * rel:+.3g} %"
    return out


def compare(recs: list[dict], baseline: int = 0) -> dict[str, Any]:
    """Side-by-side parameters (differing ones flagged), every metric section with its unit and the
    change of each run against ``recs[baseline]``, and the provenance."""
    flats = [flatten(r.get("params") or {}) for r in recs]
    names = [f["name"] for f in _schema()]
    units = _param_units()
    names += sorted({k for fl in flats for k in fl} - set(names))
    params = []
    for n in names:
        vals = [fl.get(n) for fl in flats]
        params.append({"name": n, "unit": units.get(n, "-"), "vals": vals,
                       "differs": any(json.dumps(v) != json.dumps(vals[baseline]) for v in vals)})
    params.sort(key=lambda r: not r["differs"])  # differing parameters first

    per_run = [metric_sections(r.get("result") or {}) if r.get("status") == "succeeded" else [] for r in recs]
    sections: list[dict[str, Any]] = []
    for key, title in SECTIONS:
        order: list[str] = []
        info: dict[str, dict] = {}
        vals: list[dict[str, Any]] = []
        for secs in per_run:
            got = {}
            for sec in secs:
                if sec["key"] == key:
                    for row in sec["rows"]:
                        if row["kind"] in ("interval", "scalar") and _num(row["value"]):
                            got[row["name"]] = row["value"]
                            if row["name"] not in info:
                                order.append(row["name"])
                                info[row["name"]] = row
            vals.append(got)
        rows = []
        for name in order:
            unit = info[name]["unit"]
            vs = [v.get(name) for v in vals]
            cells = [{"value": v, "delta": None if i == baseline else delta(vs[baseline], v, unit)}
                     for i, v in enumerate(vs)]
            rows.append({"name": name, "label": info[name]["label"], "unit": unit, "cells": cells,
                         "differs": any(c["delta"] and c["delta"]["abs"] != 0 for c in cells)})
        if rows:
            sections.append({"key": key, "title": title, "rows": rows})

    def prov_of(r: dict) -> dict[str, Any]:
        p = (r.get("result") or {}).get("provenance") or {}
        return {k: v for k, v in p.items() if not isinstance(v, (dict, list))}

    provs = [prov_of(r) for r in recs]
    pkeys: list[str] = []
    for p in provs:
        pkeys += [k for k in p if k not in pkeys]
    prov_rows = [{"name": k, "vals": [p.get(k) for p in provs],
                  "differs": len({json.dumps(p.get(k)) for p in provs}) > 1} for k in pkeys]
    stats = next((x["rows"] for x in sections if x["key"] == "statistics"), [])
    return {"params": params, "n_differ": sum(p["differs"] for p in params), "baseline": baseline,
            "sections": sections, "statistics": stats, "provenance": prov_rows}


def compare_csv(recs: list[dict], baseline: int = 0) -> str:
    """The comparison as CSV: section, quantity, unit, one value column per run (full id), then per other
    run the change against the baseline: ``delta <id8>`` (absolute, in the unit) and ``rel <id8>``
    (relative, a fraction; empty where not meaningful, see :func:`delta`). Differing parameters first."""
    import csv
    import io

    cmp = compare(recs, baseline)
    ids = [r["id"] for r in recs]
    others = [i for i in range(len(recs)) if i != baseline]
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["section", "quantity", "unit", *ids, *(f"{h} {ids[i][:8]} - {ids[baseline][:8]}" for i in others
                                                        for h in ("delta", "rel"))])

    def num(v: Any) -> str:
        return "" if v is None else (repr(float(v)) if isinstance(v, float) else json.dumps(v) if not isinstance(v, str) else v)

    for p in cmp["params"]:
        if not p["differs"]:
            continue
        ds = [delta(p["vals"][baseline], p["vals"][i], p["unit"]) for i in others]
        w.writerow(["parameters", p["name"], p["unit"], *(num(v) for v in p["vals"]),
                    *(x for d in ds for x in ((num(d["abs"]), num(d["rel"])) if d else ("", "")))])
    for sec in cmp["sections"]:
        for row in sec["rows"]:
            ds = [row["cells"][i]["delta"] for i in others]
            w.writerow([sec["key"], row["name"], row["unit"], *(num(c["value"]) for c in row["cells"]),
                        *(x for d in ds for x in ((num(d["abs"]), num(d["rel"])) if d else ("", "")))])
    return buf.getvalue()


# ---------------------------------------------------------------- units and intervals (run page, compare, list)

def unit_for(name: str) -> str:
    """Unit of a dotted quantity name (``statistics.distance_km`` -> ``km``) for display.

    The ONE place the dashboard looks units up: parameters from the parameter schema, metrics and
    statistics from the metric catalogue (``sim_core.metrics.catalog``; fractions and counts
    labelled so); keys the catalogue does not know (an older result) by the suffix rules of
    :func:`sim_core.studies.plots.unit_of`.
    """
    from sim_core.metrics.catalog import metric_info
    from sim_core.studies.plots import unit_of

    pu = _param_units()
    if name in pu:  # a parameter: the schema's unit
        return pu[name]
    try:
        info = metric_info(name)
    except KeyError:
        pass
    else:
        if info.kind in ("fraction", "count") and info.unit == "-":
            return info.kind
        return info.unit
    u = unit_of(name)  # a key the catalogue does not know (an older result): the name's suffix
    if u != "-":
        return u
    leaf = name.split(".")[-1].split("[")[0]
    if "fraction" in leaf:  # (coverage.overlap is a ratio >= 1, not a fraction)
        return "fraction"
    if leaf in ("n", "npix", "rover_steps", "rover_sols") or leaf.startswith("n_") or leaf.endswith(("_count", "_pixels")):
        return "count"
    return "-"


@functools.lru_cache(maxsize=1)
def _param_units() -> dict[str, str]:
    return {f["name"]: f.get("unit") or "-" for f in _schema()}


def wilson_interval(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion k/n (default 95 %), always within [0, 1]:
    :func:`sim_core.metrics.reachability.wilson_interval` (the metrics' own), with n = 0 giving the
    uninformative [0, 1] and a count outside 0..n refused."""
    from sim_core.metrics.reachability import wilson_interval as _wilson

    if n <= 0:
        return 0.0, 1.0
    if not 0 <= k <= n:
        raise ValueError(f"wilson_interval needs 0 <= k <= n (k={k}, n={n})")
    lo, hi = _wilson(k, n, z)
    return float(lo), float(hi)


def _num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def _finite(v: Any) -> Any:
    return None if isinstance(v, float) and not math.isfinite(v) else v


def _interval_row(name: str, s: dict[str, Any], unit: str) -> dict[str, Any]:
    """A summary (avg, std, min, max, ci95_*, n) as a row; bounds clipped to what the quantity can take
    (fractions within [0, 1], quantities whose every sample is >= 0 and counts not below 0)."""
    row = {"name": name, "unit": unit, "kind": "interval", "value": _finite(s.get("avg")), "std": _finite(s.get("std")),
           "min": _finite(s.get("min")), "max": _finite(s.get("max")), "n": s.get("n"),
           "ci_low": _finite(s.get("ci95_low")), "ci_high": _finite(s.get("ci95_high")), "method": "normal"}
    if s.get("p95") is not None:
        row["p95"] = s["p95"]
    lo_b = 0.0 if (unit in ("fraction", "count") or (_num(row["min"]) and row["min"] >= 0)) else None
    hi_b = 1.0 if unit == "fraction" else None
    clipped = False
    if lo_b is not None and _num(row["ci_low"]) and row["ci_low"] < lo_b:
        row["ci_low"], clipped = lo_b, True
    if hi_b is not None and _num(row["ci_high"]) and row["ci_high"] > hi_b:
        row["ci_high"], clipped = hi_b, True
    if clipped:
        row["method"] = "normal, clipped to the quantity's range"
    if row["n"] == 0 or row["value"] is None:
        row["kind"] = "empty"
    return row


def _fraction_row(name: str, k: int, n: int, unit: str = "fraction") -> dict[str, Any]:
    lo, hi = wilson_interval(k, n)
    return {"name": name, "unit": unit, "kind": "interval", "value": k / n if n else None, "ci_low": lo, "ci_high": hi,
            "n": n, "k": k, "std": None, "min": None, "max": None, "method": "Wilson"}


def _scalar_row(name: str, v: Any, unit: str) -> dict[str, Any]:
    return {"name": name, "unit": unit if _num(v) else "", "kind": "scalar" if _num(v) else "text", "value": _finite(v)}


def _list_row(name: str, vals: list, unit: str) -> dict[str, Any] | None:
    """Per-rover values without a summary of their own: mean, std, range and n (no raw numbers)."""
    xs = [float(x) for x in vals if _num(x) and math.isfinite(x)]
    if not xs:
        return None
    m = sum(xs) / len(xs)
    sd = math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1)) if len(xs) > 1 else None
    return {"name": name, "unit": unit, "kind": "interval", "value": m, "std": sd, "min": min(xs), "max": max(xs),
            "n": len(xs), "ci_low": None, "ci_high": None, "method": "per-rover values summarised"}


SECTIONS = (("statistics", "Mobility / statistics"), ("coverage", "Coverage"), ("reachability", "Reachability"),
            ("network", "Network"), ("power", "Power"), ("telemetry", "Telemetry"), ("timing", "Timing"))
_SECTION_OF = {"coverage": "coverage", "reachability": "reachability", "network": "network", "power": "power",
               "telemetry": "telemetry", "timing_s": "timing"}
_SUMMARY_KEYS = {"avg", "n"}


def metric_sections(result: dict[str, Any]) -> list[dict[str, Any]]:
    """The result grouped for the run page: one section per metric family, each with rows
    ``{name, label, unit, kind: interval|scalar|text|empty, value, ci_low, ci_high, std, min, max, n, method}``,
    its definition, and the series it omits (time series and by-sol arrays: in result.json)."""
    res = result or {}
    stats = res.get("statistics") or {}
    metrics = res.get("metrics") or {}
    sec: dict[str, dict[str, Any]] = {k: {"key": k, "title": t, "rows": [], "omitted": [], "definition": ""}
                                      for k, t in SECTIONS}
    s = sec["statistics"]
    n_rovers = next((v.get("n") for v in stats.values() if isinstance(v, dict) and "avg" in v and v.get("n")), None)
    defs = stats.get("definitions") or {}
    for k, v in stats.items():
        if k == "definitions":
            continue
        name = f"statistics.{k}"
        if isinstance(v, dict) and "avg" in v:
            row = _interval_row(name, v, unit_for(k))
        elif k.startswith("fraction") and _num(v) and n_rovers:
            row = _fraction_row(name, round(v * n_rovers), n_rovers)  # a mean of a per-rover 0/1 indicator
        else:
            row = _scalar_row(name, v, unit_for(k))
        row["definition"] = defs.get(k, "")
        s["rows"].append(row)
    for k in ("n_rovers", "n_track_samples"):
        if _num(metrics.get(k)):
            s["rows"].append(_scalar_row(f"metrics.{k}", metrics[k], "count"))

    for top, v in metrics.items():
        key = _SECTION_OF.get(top)
        if key is None or not isinstance(v, dict):
            continue
        target = sec[key]
        if top == "power":
            _power_rows(v, target)
        elif top == "reachability":
            _reach_rows(v, target)
        else:
            _walk_rows(v, f"metrics.{top}.", target, v)
    prov = res.get("provenance") or {}
    timing = sec["timing"]["rows"]
    for r in timing:
        r["label"] = f"{r['name'].rsplit('.', 1)[-1]} metric"
    for part, info in (prov.get("finish") or {}).items():
        if isinstance(info, dict) and _num(info.get("wall_time_s")):
            timing.append({**_scalar_row(f"provenance.finish.{part}.wall_time_s", info["wall_time_s"], "s"),
                           "label": f"finish: {part}", "definition": f"on {info.get('worker') or 'a worker'}"})
    if _num(res.get("wall_time_s")):
        timing.insert(0, {**_scalar_row("result.wall_time_s", res["wall_time_s"], "s"), "label": "kernel, all chunks",
                          "definition": "sum of the chunks' kernel wall times"})
    sec["timing"]["definition"] = "wall-clock times [s] of the parts of the run (elapsed time: see Provenance)"
    for r in (r for x in sec.values() for r in x["rows"]):
        r.setdefault("label", _label(r["name"]))
    return [x for x in sec.values() if x["rows"] or x["omitted"]]


def _label(name: str) -> str:
    """Display label: the dotted name without ``statistics.`` / ``metrics.<family>.`` (``metrics.power.margin_w``
    -> ``margin_w``); the full name stays in the row's ``name`` (tooltip, CSV)."""
    parts = name.split(".")
    if parts[0] == "statistics" and len(parts) > 1:
        return ".".join(parts[1:])
    if parts[0] == "metrics" and len(parts) > 1:
        return ".".join(parts[2:] if len(parts) > 2 else parts[1:])
    return name


def _walk_rows(d: dict, prefix: str, target: dict, top: dict) -> None:
    for k, v in d.items():
        name = f"{prefix}{k}"
        if k == "definition":
            target["definition"] = str(v)
            continue
        if k == "enabled":
            continue
        if isinstance(v, dict):
            if _SUMMARY_KEYS <= v.keys():
                target["rows"].append(_interval_row(name, v, unit_for(k)))
            elif k in ("vs_time", "series", "by_sol", "cdf"):
                target["omitted"].append(name)
            else:
                _walk_rows(v, name + ".", target, top)
        elif isinstance(v, list):
            base = k.removesuffix("_values")
            if isinstance(d.get(base), dict) or _has_summary(top, base):
                continue  # the summary row of these per-rover values is already there
            if "per_rover" in prefix:
                row = _list_row(name, v, unit_for(k))
                if row:
                    target["rows"].append(row)
                    continue
            target["omitted"].append(name)
        else:
            target["rows"].append(_scalar_row(name, v, unit_for(name)))


def _has_summary(top: dict, leaf: str) -> bool:
    """``telemetry.per_rover.X`` (a list) is summarised by ``telemetry.per_rover_summary.X``."""
    return any(isinstance(v, dict) and isinstance(v.get(leaf), dict) and "avg" in v[leaf]
               for k, v in top.items() if k.endswith("_summary"))


def _power_rows(p: dict, target: dict) -> None:
    """The negative-margin count, its Wilson interval and the rover-sols it counts go into one row."""
    n, k = p.get("rover_sols"), p.get("negative_margin_count")
    rest = {a: b for a, b in p.items() if a not in ("negative_margin_fraction", "negative_margin_count",
                                                    "negative_margin_ci95_low", "negative_margin_ci95_high")}
    if _num(n) and _num(k):
        row = _fraction_row("metrics.power.negative_margin_fraction", int(k), int(n))
        row["definition"] = f"{int(k)} of {int(n)} complete rover-sols with a negative energy margin"
        target["rows"].append(row)
    _walk_rows(rest, "metrics.power.", target, p)


def _reach_rows(r: dict, target: dict) -> None:
    if r.get("definition"):
        target["definition"] = str(r["definition"])
    for i, t in enumerate(r.get("targets") or []):
        if not isinstance(t, dict):
            continue
        base = f"metrics.reachability.targets[{i}]"
        where = f"{t.get('name', f'target_{i}')} ({fmt(t.get('lat_deg'))}°, {fmt(t.get('lon_deg'))}°, r = {fmt(t.get('radius_km'))} km)"
        if _num(t.get("n_reached")) and _num(t.get("n")):
            row = _fraction_row(f"{base}.fraction", int(t["n_reached"]), int(t["n"]))
            row["definition"] = f"{where}: {int(t['n_reached'])} of {int(t['n'])} rovers reached it"
            target["rows"].append(row)
        for k in ("first_arrival_sols", "closest_approach_km"):
            if isinstance(t.get(k), dict) and "avg" in t[k]:
                row = _interval_row(f"{base}.{k}", t[k], unit_for(k))
                if k == "first_arrival_sols" and _num(t[k].get("median")):
                    row["definition"] = f"median {fmt(t[k]['median'])} sol"
                target["rows"].append(row)
        if t.get("cdf"):
            target["omitted"].append(f"{base}.cdf")


# the headline numbers: (row name, caption); the first ones present are shown, in this order
HEADLINES = (("statistics.distance_km", "mean distance", ""), ("statistics.lifetime_sols", "mean lifetime", ""),
             ("statistics.fraction_of_rovers_that_moved", "rovers that moved", ""),
             ("metrics.coverage.union_area_km2", "area covered (union)", "footprint union of all rovers"),
             ("metrics.coverage.region.fraction", "region covered", "of the coverage region's area"),
             ("metrics.reachability.targets[0].fraction", "reached target 0", ""),
             ("metrics.power.margin_wh_per_sol", "mean energy margin", ""),
             ("metrics.power.negative_margin_fraction", "rover-sols short of energy", ""),
             ("metrics.network.fraction_of_time_connected", "time connected", "swarm graph connected"),
             ("metrics.telemetry.fraction_returned", "data returned", "of the bits generated"))


def headlines(sections: list[dict[str, Any]]) -> list[dict[str, Any]]:
    rows = {r["name"]: r for s in sections for r in s["rows"]}
    return [{**rows[n], "caption": c, "note": note} for n, c, note in HEADLINES
            if n in rows and rows[n]["value"] is not None]

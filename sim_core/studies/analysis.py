"""Study analysis: response extraction, results table (JSON / CSV), Sobol' S1/ST with bootstrap
intervals and Morris screening (SALib), main effects for tornado charts.

Indices come in SALib's layout (``S1``, ``S1_conf``, ``ST``, ``ST_conf``[, ``S2``]; ``mu``,
``mu_star``, ``sigma``, ``mu_star_conf``), one list entry per factor in the spec's order, plus
``*_interval`` = index -/+ conf. Sobol'/Morris need every case of their design: when some failed,
the index block says so in ``error`` instead of silently analysing a broken sample.

An index that the sample cannot resolve is flagged, with the sample size that would (see
:func:`sobol_warnings`, :func:`morris_warnings`): each index block carries its ``warnings`` and the
result lists them all under ``warnings`` (the API, the CLI and the dashboard show the ``message``).
"""

from __future__ import annotations

import csv
import io
import json
import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np

from .design import DesignMatrix
from .spec import StudySpec

__all__ = ["CaseOutcome", "ResponseError", "extract", "extract_responses", "analyze", "table_rows", "table_csv",
           "table_columns", "response_stderr", "sobol_warnings", "morris_warnings", "SOBOL_RESOLVED_CONF",
           "SOBOL_RANGE_TOL", "MORRIS_RESOLVED_REL"]


class ResponseError(LookupError):
    pass


@dataclass
class CaseOutcome:
    """What one case produced: a result mapping (``succeeded``) or an error (``failed``)."""

    status: str  # succeeded | failed
    result: Mapping[str, Any] | None = None
    error: Any = None  # problem dict or message
    run_id: str | None = None
    deduplicated: bool = False
    responses: dict[str, float] = field(default_factory=dict)
    #: Monte Carlo standard error of each response whose path is a swarm mean (statistics.Q.avg)
    stderr: dict[str, float] = field(default_factory=dict)
    n_rovers: int | None = None  # rovers the case took (differs from the spec with mission.precision)


def extract(result: Any, path: str) -> float:
    """The number at dotted ``path`` (list items by index: ``a.0.b``) of a nested result."""
    cur = result
    for part in path.split("."):
        if isinstance(cur, Mapping) and part in cur:
            cur = cur[part]
        elif isinstance(cur, (list, tuple)) and part.lstrip("-").isdigit() and -len(cur) <= int(part) < len(cur):
            cur = cur[int(part)]
        else:
            raise ResponseError(f"response {path!r}: no {part!r} in the result")
    if isinstance(cur, bool):
        return float(cur)
    if isinstance(cur, (int, float, np.number)):
        return float(cur)
    if cur is None:
        return math.nan  # JSON null (e.g. an undefined interval): the case has no value for it
    raise ResponseError(f"response {path!r} is not a number but {type(cur).__name__}")


def extract_responses(spec: StudySpec, result: Mapping[str, Any]) -> dict[str, float]:
    return {r.name: extract(result, r.path) for r in spec.responses}


def response_stderr(spec: StudySpec, result: Mapping[str, Any]) -> dict[str, float]:
    """Monte Carlo standard error of the responses that come with a 95 % interval in the result,
    half-width / 1.96: a swarm mean ``....Q.avg`` whose mapping holds ``ci95_low`` / ``ci95_high``
    (``statistics.distance_km.avg``, ``metrics.power.margin_w.avg``...), or a fraction ``....X`` with
    siblings ``X_ci95_low`` / ``X_ci95_high`` or, for ``..._fraction``, ``..._ci95_low`` / ``..._ci95_high``
    (Wilson intervals: ``metrics.reachability.targets.0.fraction``,
    ``metrics.power.negative_margin_fraction``). Other responses (``coverage.union_area_km2``) have none."""
    out = {}
    for r in spec.responses:
        se = _stderr_at(result, r.path)
        if se is not None:
            out[r.name] = se
    return out


def _stderr_at(result: Any, path: str) -> float | None:
    parts = path.split(".")
    parent: Any = result
    for part in parts[:-1]:
        if isinstance(parent, Mapping) and part in parent:
            parent = parent[part]
        elif isinstance(parent, (list, tuple)) and part.lstrip("-").isdigit() and -len(parent) <= int(part) < len(parent):
            parent = parent[int(part)]
        else:
            return None
    if not isinstance(parent, Mapping):
        return None
    last = parts[-1]
    keys = [(f"{last}_ci95_low", f"{last}_ci95_high")]
    if last == "avg":
        keys.insert(0, ("ci95_low", "ci95_high"))
    if last.endswith("_fraction"):
        keys.append((f"{last[:-len('_fraction')]}_ci95_low", f"{last[:-len('_fraction')]}_ci95_high"))
    for klo, khi in keys:
        lo, hi = parent.get(klo), parent.get(khi)
        if (isinstance(lo, (int, float)) and isinstance(hi, (int, float)) and not isinstance(lo, bool)
                and math.isfinite(hi - lo)):
            return (hi - lo) / (2 * 1.96)
    return None


def _f(x) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _fl(a) -> list[float | None]:
    return [_f(v) for v in np.asarray(a, dtype=float).ravel()]


def _jsonable(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    return v


def table_rows(spec: StudySpec, design: DesignMatrix, outcomes: Sequence[CaseOutcome | None]) -> list[dict]:
    rows = []
    for i, (vals, out) in enumerate(zip(design.cases, outcomes)):
        out = out or CaseOutcome(status="pending")
        rows.append({"case": i, "status": out.status, "run_id": out.run_id, "deduplicated": out.deduplicated,
                     "seed": design.seeds[i], "factors": {k: _jsonable(v) for k, v in vals.items()},
                     "responses": {r.name: _f(out.responses[r.name]) if r.name in out.responses else None
                                   for r in spec.responses},
                     "error": out.error, "n_rovers": out.n_rovers,
                     "stderr": {k: _f(v) for k, v in out.stderr.items()}})
    return rows


def table_columns(spec: StudySpec) -> list[str]:
    return (["case", "status", "run_id", "deduplicated", "seed"] + spec.factor_names
            + [r.name for r in spec.responses] + ["error"])


def table_csv(spec: StudySpec, rows: Sequence[Mapping]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(table_columns(spec))
    for r in rows:
        err = r.get("error")
        if isinstance(err, Mapping):
            err = err.get("detail") or err.get("title") or json.dumps(err)
        w.writerow([r["case"], r["status"], r.get("run_id") or "", r.get("deduplicated", False), r["seed"]]
                   + [json.dumps(v) if isinstance(v, (list, tuple)) else v for v in (r["factors"].get(n) for n in spec.factor_names)]
                   + ["" if r["responses"].get(x.name) is None else repr(r["responses"][x.name]) for x in spec.responses]
                   + [err or ""])
    return buf.getvalue()


def _response_matrix(spec: StudySpec, outcomes: Sequence[CaseOutcome | None]) -> np.ndarray:
    y = np.full((len(outcomes), len(spec.responses)), np.nan)
    for i, o in enumerate(outcomes):
        if o is not None and o.status == "succeeded":
            for j, r in enumerate(spec.responses):
                y[i, j] = o.responses.get(r.name, np.nan)
    return y


#: Sobol' indices are fractions of the variance: a half-width below this resolves an index whatever its
#: size (a negligible factor's S1 = 0.01 +/- 0.02 is a clear answer), and it is the half-width a
#: suggested sample size aims at.
SOBOL_RESOLVED_CONF = 0.05
#: How far outside [0, 1] an estimate may lie before it is flagged: the estimators scatter a truly 0 (or 1)
#: index by a few thousandths even at large N.
SOBOL_RANGE_TOL = 0.02
#: Morris mu* has the response's units: a half-width below this fraction of the largest mu* is resolved.
MORRIS_RESOLVED_REL = 0.05


def _next_pow2(n: float) -> int:
    return 1 << max(0, math.ceil(math.log2(max(n, 1.0))))


def _suggested(n: int, conf: float | None, target: float, pow2: bool) -> int:
    """Sample size at which a half-width ``conf`` measured with ``n`` shrinks to ``target``: bootstrap
    intervals narrow as 1/sqrt(N), so N' = N (conf / target)^2; at least 2 N (the index is flagged, so N
    is too small) and a power of 2 for Saltelli. An unknown half-width (NaN) asks for 4 N."""
    want = 4.0 * n if conf is None or not target > 0 else max(2.0 * n, n * (conf / target) ** 2)
    return _next_pow2(want) if pow2 else math.ceil(want)


def _fmt(x: float) -> str:
    return f"{x:.3g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.2e}"


def sobol_warnings(response: str, block: Mapping[str, Any], n_factors: int) -> list[dict[str, Any]]:
    """Sobol' S1/ST estimates the sample of base size N cannot vouch for:

    * ``out_of_range``: the index lies more than :data:`SOBOL_RANGE_TOL` outside [0, 1], where no true
      index can be (the estimator's sampling error is that large);
    * ``wide_interval``: its confidence interval is wider than the index (half-width > |index| / 2)
      and wider than +/- :data:`SOBOL_RESOLVED_CONF`;
    * ``undefined``: the estimate is NaN.

    Each names the N to try: the power of 2 at which the interval would shrink to about
    +/- SOBOL_RESOLVED_CONF (N (conf / 0.05)^2, bootstrap intervals narrowing as 1/sqrt(N)), and its
    number of cases, N (D + 2). S2 is not checked (its estimates are noisier still, and S1/ST flag
    the same too-small N)."""
    out: list[dict[str, Any]] = []
    n = int(block["N"])
    level = f"{100 * float(block.get('conf_level', 0.95)):g} %"
    cases_per_n = n_factors + 2
    for key in ("S1", "ST"):
        for i, f in enumerate(block["factors"]):
            s, conf = block[key][i], block[f"{key}_conf"][i]
            if s is None:
                problem, text = "undefined", "could not be estimated (NaN)"
            elif s < -SOBOL_RANGE_TOL or s > 1 + SOBOL_RANGE_TOL:
                problem, text = "out_of_range", "lies outside [0, 1]"
            elif conf is not None and conf > abs(s) / 2 and conf > SOBOL_RESOLVED_CONF:
                problem, text = "wide_interval", f"has a {level} interval wider than the index"
            else:
                continue
            better = _suggested(n, conf, SOBOL_RESOLVED_CONF, pow2=True)
            shown = "nan" if s is None else _fmt(s)
            if s is not None and conf is not None:
                shown += f" [{_fmt(s - conf)}, {_fmt(s + conf)}]"
            out.append({"analysis": "sobol", "response": response, "factor": f, "index": key, "value": s,
                        "conf": conf, "problem": problem, "samples": n, "suggested_samples": better,
                        "message": f"{response}: {key} of {f} = {shown} {text}: N={n} base samples is too few; "
                                   f"try samples >= {better} ({better * cases_per_n} cases) for intervals of about "
                                   f"+/- {SOBOL_RESOLVED_CONF:g}"})
    return out


def morris_warnings(response: str, block: Mapping[str, Any], n_factors: int) -> list[dict[str, Any]]:
    """Morris mu* estimates whose confidence interval is wider than the index (half-width > mu* / 2) and
    than :data:`MORRIS_RESOLVED_REL` of the largest mu* (a negligible factor next to a dominant one is
    a clear answer): ``wide_interval``, with the number of trajectories r at which the half-width would
    shrink to mu* / 2 (r (conf / (mu* / 2))^2, at least 2 r) and its cases, r (D + 1). A NaN mu* is
    ``undefined``. (mu* >= 0 by construction: there is no range to check.)"""
    out: list[dict[str, Any]] = []
    r = int(block["trajectories"])
    finite = [m for m in block["mu_star"] if m is not None]
    floor = MORRIS_RESOLVED_REL * max(finite, default=0.0)
    for i, f in enumerate(block["factors"]):
        m, conf = block["mu_star"][i], block["mu_star_conf"][i]
        if m is None:
            problem, text, target = "undefined", "could not be estimated (NaN)", None
        elif conf is not None and conf > m / 2 and conf > floor:
            problem, text, target = "wide_interval", "has a confidence interval wider than the index", max(m / 2, floor)
        else:
            continue
        better = _suggested(r, conf, target or 0.0, pow2=False)
        shown = "nan" if m is None else _fmt(m) + (f" [{_fmt(m - conf)}, {_fmt(m + conf)}]" if conf is not None else "")
        out.append({"analysis": "morris", "response": response, "factor": f, "index": "mu_star", "value": m,
                    "conf": conf, "problem": problem, "samples": r, "suggested_samples": better,
                    "message": f"{response}: mu* of {f} = {shown} {text}: {r} trajectories are too few; "
                               f"try samples >= {better} ({better * (n_factors + 1)} cases)"})
    return out


def _sobol(spec: StudySpec, design: DesignMatrix, y: np.ndarray) -> dict:
    from SALib.analyze import sobol

    out = {}
    for j, r in enumerate(spec.responses):
        yj = y[:, j]
        bad = int(np.count_nonzero(~np.isfinite(yj)))
        if bad:
            out[r.name] = {"error": f"{bad} of {yj.size} cases have no value; Sobol' indices need the whole "
                                    "Saltelli sample", "factors": spec.factor_names}
            continue
        if np.ptp(yj) == 0:
            out[r.name] = {"error": "the response is constant over the sample (no variance to apportion)",
                           "factors": spec.factor_names}
            continue
        res = sobol.analyze(design.problem, yj, calc_second_order=spec.design.second_order,
                            num_resamples=spec.num_resamples, conf_level=spec.conf_level, seed=spec.seed)
        block: dict[str, Any] = {"factors": spec.factor_names, "N": spec.design.samples,
                                 "num_resamples": spec.num_resamples, "conf_level": spec.conf_level}
        for key in ("S1", "S1_conf", "ST", "ST_conf"):
            block[key] = _fl(res[key])
        for key in ("S1", "ST"):
            block[f"{key}_interval"] = [[_f(s - c), _f(s + c)] for s, c in zip(res[key], res[f"{key}_conf"])]
        if spec.design.second_order:
            block["S2"] = [_fl(row) for row in res["S2"]]
            block["S2_conf"] = [_fl(row) for row in res["S2_conf"]]
        block["warnings"] = sobol_warnings(r.name, block, len(spec.factors))
        out[r.name] = block
    return out


def _morris(spec: StudySpec, design: DesignMatrix, y: np.ndarray) -> dict:
    from SALib.analyze import morris

    out = {}
    for j, r in enumerate(spec.responses):
        yj = y[:, j]
        bad = int(np.count_nonzero(~np.isfinite(yj)))
        if bad:
            out[r.name] = {"error": f"{bad} of {yj.size} cases have no value; Morris needs whole trajectories",
                           "factors": spec.factor_names}
            continue
        res = morris.analyze(design.problem, design.unit, yj, num_resamples=spec.num_resamples,
                             conf_level=spec.conf_level, num_levels=spec.design.num_levels, seed=spec.seed)
        block = {"factors": spec.factor_names, "trajectories": spec.design.samples,
                 "units": "response change per unit of the normalised factor range",
                 **{k: _fl(res[k]) for k in ("mu", "mu_star", "sigma", "mu_star_conf")}}
        block["warnings"] = morris_warnings(r.name, block, len(spec.factors))
        out[r.name] = block
    return out


def _ordinal(values: list) -> tuple[np.ndarray, list] | None:
    """Numeric codes of a factor's values (levels in first-seen order for non-numbers)."""
    if all(isinstance(v, (int, float, np.number)) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=float), []
    keys = [json.dumps(_jsonable(v)) for v in values]
    uniq = list(dict.fromkeys(keys))
    return np.asarray([uniq.index(k) for k in keys], dtype=float), [json.loads(u) for u in uniq]


def _effects(spec: StudySpec, design: DesignMatrix, y: np.ndarray) -> dict:
    """Per response and factor: mean response in the factor's low and high groups (lowest / highest
    level, or lower / upper quartile of a continuous factor), their swing, and Spearman's rho."""
    from scipy.stats import spearmanr

    out: dict[str, dict] = {}
    for j, r in enumerate(spec.responses):
        yj = y[:, j]
        ok = np.isfinite(yj)
        block = {}
        for f in spec.factors:
            x, labels = _ordinal([c.get(f.name) for c in design.cases])
            xs, ys = x[ok], yj[ok]
            e: dict[str, Any] = {"low": None, "high": None, "swing": None, "spearman_rho": None,
                                 "low_value": None, "high_value": None}
            if xs.size >= 2 and np.ptp(xs) > 0:
                uniq = np.unique(xs)
                if uniq.size <= 12:
                    lo_m, hi_m = xs == uniq[0], xs == uniq[-1]
                    lo_v, hi_v = uniq[0], uniq[-1]
                else:
                    q1, q3 = np.quantile(xs, [0.25, 0.75])
                    lo_m, hi_m = xs <= q1, xs >= q3
                    lo_v, hi_v = float(xs[lo_m].mean()), float(xs[hi_m].mean())
                lo, hi = float(ys[lo_m].mean()), float(ys[hi_m].mean())
                e.update(low=_f(lo), high=_f(hi), swing=_f(hi - lo),
                         low_value=labels[int(lo_v)] if labels else _f(lo_v),
                         high_value=labels[int(hi_v)] if labels else _f(hi_v))
                if np.ptp(ys) > 0:
                    e["spearman_rho"] = _f(spearmanr(xs, ys).statistic)
            block[f.name] = e
        out[r.name] = block
    return out


def _summary(spec: StudySpec, y: np.ndarray) -> dict:
    out = {}
    for j, r in enumerate(spec.responses):
        v = y[:, j][np.isfinite(y[:, j])]
        out[r.name] = {"path": r.path, "n": int(v.size),
                       "mean": _f(v.mean()) if v.size else None, "std": _f(v.std(ddof=1)) if v.size > 1 else None,
                       "min": _f(v.min()) if v.size else None, "max": _f(v.max()) if v.size else None}
    return out


def _noise(spec: StudySpec, outcomes: Sequence[CaseOutcome | None], y: np.ndarray) -> dict:
    """Are the differences between cases larger than their Monte Carlo noise?

    Per response with known case standard errors s_i: under "every case has the same true mean"
    sum((y_i - y_w)^2 / s_i^2) (y_w: inverse-variance weighted mean) is chi^2 with k - 1 degrees of
    freedom; ``differences_exceed_noise`` when its p-value is below 0.05. ``noise_fraction`` is the
    mean noise variance over the between-case variance of the responses."""
    from scipy.stats import chi2

    out = {}
    for j, r in enumerate(spec.responses):
        se = np.array([o.stderr.get(r.name, np.nan) if o is not None and o.status == "succeeded" else np.nan
                       for o in outcomes], dtype=float)
        ok = np.isfinite(y[:, j]) & np.isfinite(se) & (se > 0)
        k = int(ok.sum())
        if k < 2:
            out[r.name] = {"known": False, "cases": k,
                           "reason": "needs a swarm-mean response (statistics.<quantity>.avg) on 2+ succeeded cases"}
            continue
        yv, sv = y[ok, j], se[ok]
        w = 1 / sv**2
        yw = float((w * yv).sum() / w.sum())
        stat = float((((yv - yw) / sv) ** 2).sum())
        var_between = float(np.var(yv, ddof=1))
        noise_var = float(np.mean(sv**2))
        p = float(chi2.sf(stat, k - 1))
        out[r.name] = {"known": True, "cases": k, "chi2": _f(stat), "dof": k - 1, "p_value": _f(p),
                       "noise_fraction": _f(noise_var / var_between) if var_between > 0 else None,
                       "mean_stderr": _f(math.sqrt(noise_var)), "between_case_std": _f(math.sqrt(var_between)),
                       "differences_exceed_noise": bool(p < 0.05)}
    return out


def analyze(spec: StudySpec, design: DesignMatrix, outcomes: Sequence[CaseOutcome | None]) -> dict[str, Any]:
    """Everything but the plots: table, per-response summary, Sobol' / Morris, main effects, failures."""
    y = _response_matrix(spec, outcomes)
    rows = table_rows(spec, design, outcomes)
    sob = _sobol(spec, design, y) if spec.design.type == "sobol" else None
    mor = _morris(spec, design, y) if spec.design.type == "morris" else None
    n_ok = sum(1 for o in outcomes if o is not None and o.status == "succeeded")
    res: dict[str, Any] = {
        "spec": spec.to_dict(),
        "n_cases": len(design), "n_succeeded": n_ok,
        "n_failed": sum(1 for o in outcomes if o is not None and o.status == "failed"),
        "columns": table_columns(spec), "table": rows,
        "summary": _summary(spec, y),
        "sobol": sob,
        "morris": mor,
        # every index the sample cannot resolve, with the sample size to try (also in each index block)
        "warnings": [w for blocks in (sob, mor) for b in (blocks or {}).values() for w in b.get("warnings", [])],
        "effects": _effects(spec, design, y),
        "noise": _noise(spec, outcomes, y),
        "failed_cases": [{"case": r["case"], "factors": r["factors"], "run_id": r["run_id"], "error": r["error"]}
                         for r in rows if r["status"] == "failed"],
    }
    return res

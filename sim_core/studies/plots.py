"""Study plots (PNG, matplotlib ``Figure`` on the Agg canvas: no pyplot state, thread-safe, written atomically).

* ``sensitivity.png``: per response, Sobol' S1/ST bars with bootstrap intervals, else Morris mu*
  with sigma, else the tornado swing;
* ``tornado.png``: per response, the low -> high main-effect bars of each factor, largest on top;
* ``scatter.png``: response (rows) against each factor (columns), failed cases left out.

Optimisation studies (a result with ``optimization``) get :data:`OPTIMIZE_PLOT_FILES` instead:

* ``pareto.png``: objective against objective (each pair; one objective: against the evaluation
  number), feasible points, infeasible ones, the front highlighted with its 95 % interval bars
  (re-evaluated numbers, a dotted line from where the first evaluation had put the point) and the
  recommended design starred;
* ``convergence.png``: hypervolume (several objectives) or best feasible value (one) by evaluation;
* ``scatter.png`` as above.
"""

from __future__ import annotations

import functools
import itertools
import io
import os
from pathlib import Path
from typing import Any, Mapping

import numpy as np

__all__ = ["write_plots", "PLOT_FILES", "OPTIMIZE_PLOT_FILES", "plot_files", "unit_of"]

PLOT_FILES = ("sensitivity.png", "tornado.png", "scatter.png")
OPTIMIZE_PLOT_FILES = ("pareto.png", "convergence.png", "scatter.png")


def plot_files(result: Mapping[str, Any]) -> tuple[str, ...]:
    """The PNGs :func:`write_plots` writes for ``result``."""
    return OPTIMIZE_PLOT_FILES if result.get("optimization") else PLOT_FILES


def _atomic_bytes(path: Path, data: bytes) -> None:
    from ..output import atomic_write_bytes

    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write_bytes(path, data)


def _save(fig, path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    _atomic_bytes(path, buf.getvalue())


_UNIT_SUFFIX = (("_km2", "km²"), ("_km", "km"), ("_ms2", "m/s²"), ("_ms", "m/s"), ("_sols", "sol"), ("_kg", "kg"),
                ("_m2", "m²"), ("_m", "m"), ("_s", "s"), ("_j", "J"), ("_wh", "Wh"), ("_w", "W"), ("_deg", "deg"),
                ("_h", "h"), ("_n", "N"), ("_rad", "rad"), ("_kgm3", "kg/m³"))


@functools.lru_cache(maxsize=1)
def _param_units() -> dict[str, str]:
    from ..params import parameter_schema

    return {p["name"]: p.get("unit") or "-" for p in parameter_schema()}


def unit_of(name: str) -> str:
    """Unit of a factor (the parameter schema's) or response (the quantity's name suffix, e.g.
    ``statistics.distance_km.avg`` -> km; fractions and counts -> -)."""
    if name in _param_units():
        return _param_units()[name]
    for part in reversed(name.split(".")):
        for suf, unit in _UNIT_SUFFIX:
            if part.endswith(suf):
                return unit
    return "-"


def _short(name: str, width: int = 26) -> str:
    """The whole dotted name, wrapped at dots (never cut), with its unit."""
    lines, cur = [], ""
    for part in name.split("."):
        nxt = f"{cur}.{part}" if cur else part
        if cur and len(nxt) > width:
            lines.append(cur + ".")
            cur = part
        else:
            cur = nxt
    lines.append(cur)
    return "\n".join(lines) + f" [{unit_of(name)}]"


def _rlabel(resp: str, result: Mapping[str, Any], width: int = 60) -> str:
    """A response's name with the unit of its path (``vmax`` -> ``vmax [m/s]``)."""
    path = (result.get("summary", {}).get(resp) or {}).get("path") or resp
    return _short(resp, width).rsplit(" [", 1)[0] + f" [{unit_of(path)}]"


def _runit(resp: str, result: Mapping[str, Any]) -> str:
    return unit_of((result.get("summary", {}).get(resp) or {}).get("path") or resp)


def _sensitivity(ax, resp: str, result: Mapping[str, Any]) -> None:
    names = [f["name"] for f in result["spec"]["factors"]]
    y = np.arange(len(names))
    sob = (result.get("sobol") or {}).get(resp)
    mor = (result.get("morris") or {}).get(resp)
    if sob and "S1" in sob:
        s1, st = np.array(sob["S1"], float), np.array(sob["ST"], float)
        ax.barh(y - 0.2, s1, 0.4, xerr=np.array(sob["S1_conf"], float), label="S1 (first order)", color="#4c72b0")
        ax.barh(y + 0.2, st, 0.4, xerr=np.array(sob["ST_conf"], float), label="ST (total)", color="#dd8452")
        ax.set_xlabel(f"Sobol' index ({100 * sob['conf_level']:.0f} % bootstrap interval)")
        ax.legend(fontsize=8, loc="lower right")
    elif mor and "mu_star" in mor:
        ax.barh(y, np.array(mor["mu_star"], float), xerr=np.array(mor["mu_star_conf"], float), color="#55a868",
                label="mu*")
        ax.plot(np.array(mor["sigma"], float), y, "kd", label="sigma")
        ax.set_xlabel("Morris mu* (per normalised factor range)")
        ax.legend(fontsize=8, loc="lower right")
    else:
        eff = result["effects"][resp]
        sw = np.array([abs(eff[n]["swing"]) if eff[n]["swing"] is not None else np.nan for n in names])
        ax.barh(y, sw, color="#8172b3")
        ax.set_xlabel(f"|main-effect swing| (high - low group mean) [{_runit(resp, result)}]")
    ax.set_yticks(y, [_short(n) for n in names], fontsize=8)
    ax.set_title(_rlabel(resp, result), fontsize=9)
    ax.grid(axis="x", alpha=0.3)


def _tornado(ax, resp: str, result: Mapping[str, Any]) -> None:
    eff = result["effects"][resp]
    base = result["summary"][resp]["mean"]
    items = [(n, e) for n, e in eff.items() if e["swing"] is not None]
    items.sort(key=lambda t: abs(t[1]["swing"]))
    for k, (n, e) in enumerate(items):
        lo, hi = e["low"] - (base or 0.0), e["high"] - (base or 0.0)
        ax.barh(k, lo, color="#4c72b0", label="factor low" if k == 0 else None)
        ax.barh(k, hi, color="#c44e52", label="factor high" if k == 0 else None)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_yticks(range(len(items)), [_short(n) for n, _ in items], fontsize=8)
    unit = _runit(resp, result)
    ax.set_xlabel(f"response - mean ({base:.4g} {unit}) [{unit}]" if base is not None else f"response [{unit}]")
    ax.set_title(_rlabel(resp, result), fontsize=9)
    if items:
        ax.legend(fontsize=8, loc="lower right")
    ax.grid(axis="x", alpha=0.3)


def _title(result: Mapping[str, Any]) -> str:
    spec = result.get("spec") or {}
    return f"study {spec.get('name') or '(unnamed)'} · {spec.get('design', {}).get('type', '')} · " \
           f"{result.get('n_succeeded', '?')} of {result.get('n_cases', '?')} cases"


def _pareto_panel(ax, o: Mapping[str, Any], kx: int | None, ky: int) -> None:
    """Objective ky against objective kx (None: against the evaluation number)."""
    paths = [x["path"] for x in o["objectives"]]
    names = [x.get("name", x["path"]) for x in o["objectives"]]
    ev = [e for e in o["evaluations"] if e["status"] == "succeeded" and e["reevaluation_of"] is None]

    def xy(rows, key="responses"):
        xs = [r["index"] if kx is None else r[key].get(names[kx]) for r in rows]
        ys = [r[key].get(names[ky]) for r in rows]
        return xs, ys

    for feas, style in ((True, dict(marker="o", color="#4c72b0", alpha=0.55, label="feasible")),
                        (False, dict(marker="x", color="#999999", alpha=0.8, label="infeasible"))):
        rows = [e for e in ev if bool(e["feasible"]) == feas]
        if rows:
            x, y = xy(rows)
            ax.scatter(x, y, s=18, linewidths=1, **style)
    front = o.get("front") or []
    if front:
        fx = [f["index"] if kx is None else f["responses"][names[kx]] for f in front]
        fy = [f["responses"][names[ky]] for f in front]
        yerr = np.array([[f["responses"][names[ky]] - f["intervals"][paths[ky]][0],
                          f["intervals"][paths[ky]][1] - f["responses"][names[ky]]] for f in front]).T
        xerr = None if kx is None else np.array([[f["responses"][names[kx]] - f["intervals"][paths[kx]][0],
                                                   f["intervals"][paths[kx]][1] - f["responses"][names[kx]]]
                                                  for f in front]).T
        orig = {e["index"]: e for e in ev}
        for f, x1, y1 in zip(front, fx, fy):  # a re-evaluated point: where its first evaluation had put it
            e0 = orig.get(f["index"])
            if f.get("reevaluated") and e0 is not None:
                x0 = x1 if kx is None else e0["responses"].get(names[kx])
                y0 = e0["responses"].get(names[ky])
                if x0 is not None and y0 is not None:
                    ax.plot([x0, x1], [y0, y1], ":", color="#555555", lw=0.8)
        order = np.argsort(fx)
        if kx is not None:
            ax.plot(np.array(fx)[order], np.array(fy)[order], "-", color="#c44e52", lw=1, alpha=0.7)
        ax.errorbar(fx, fy, yerr=yerr, xerr=xerr, fmt="o", color="#c44e52", ms=5, capsize=2, lw=1,
                    label="front (95 % interval)")
    rec = o.get("recommended")
    if rec and rec.get("responses", {}).get(names[ky]) is not None:
        rx = rec["index"] if kx is None else rec["responses"].get(names[kx])
        ax.plot([rx], [rec["responses"][names[ky]]], "*", color="#dd8452", ms=15, mec="k",
                label=f"recommended ({rec['why']})")
    ax.set_xlabel("evaluation" if kx is None else _short(paths[kx], 40) + f" ({o['objectives'][kx]['sense']})",
                  fontsize=8)
    ax.set_ylabel(_short(paths[ky], 30) + f" ({o['objectives'][ky]['sense']})", fontsize=8)
    ax.tick_params(labelsize=7)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")


def write_optimize_plots(result: Mapping[str, Any], out_dir: str | os.PathLike) -> dict[str, Path]:
    """``pareto.png`` and ``convergence.png`` of an optimisation result (plus the scatter)."""
    from matplotlib.figure import Figure

    out = Path(out_dir)
    o = result["optimization"]
    k = len(o["objectives"])
    pairs = [(None, 0)] if k == 1 else list(itertools.combinations(range(k), 2))
    fig = Figure(figsize=(6.5 * len(pairs), 5), layout="constrained")
    for n, (a, b) in enumerate(pairs):
        _pareto_panel(fig.add_subplot(1, len(pairs), n + 1), o, a, b)
    fig.suptitle(_title(result) + f" · {o['algorithm']} · {len(o['front'])} on the front", fontsize=10)
    paths = {"pareto.png": out / "pareto.png"}
    _save(fig, paths["pareto.png"])

    fig = Figure(figsize=(6.5, 4), layout="constrained")
    ax = fig.add_subplot(1, 1, 1)
    conv = o.get("convergence") or []
    key = "best" if k == 1 else "hypervolume"
    pts = [(c["evaluations"], c[key]) for c in conv if c.get(key) is not None]
    if pts:
        x, y = zip(*pts)
        ax.step(x, y, where="post", color="#4c72b0")
        ax.plot(x, y, ".", color="#4c72b0", ms=3)
    ax.set_xlabel("evaluations")
    if k == 1:
        p = o["objectives"][0]["path"]
        ax.set_ylabel(f"best feasible {_short(p, 40)}", fontsize=8)
    else:
        ref = o.get("reference_point")
        ref_s = ", ".join(f"{r:.3g}" for r in ref) if ref else "-"
        ax.set_ylabel(f"hypervolume of the feasible front\n(reference point {ref_s})", fontsize=8)
    ax.grid(alpha=0.3)
    fig.suptitle(_title(result) + " · convergence", fontsize=10)
    paths["convergence.png"] = out / "convergence.png"
    _save(fig, paths["convergence.png"])
    paths.update(_scatter(result, out))
    return paths


def write_plots(result: Mapping[str, Any], out_dir: str | os.PathLike) -> dict[str, Path]:
    """Write :func:`plot_files` (:data:`PLOT_FILES`, or :data:`OPTIMIZE_PLOT_FILES` for an optimisation)
    for an :func:`~sim_core.studies.analysis.analyze` result."""
    from matplotlib.figure import Figure

    if result.get("optimization"):
        return write_optimize_plots(result, out_dir)
    out = Path(out_dir)
    resps = list(result["summary"])
    names = [f["name"] for f in result["spec"]["factors"]]
    nr, nf = len(resps), len(names)
    paths = {}
    title = _title(result)

    fig = Figure(figsize=(6.5, max(2.5, 0.5 + (0.45 * nf + 0.8) * nr)), layout="constrained")
    for i, r in enumerate(resps):
        _sensitivity(fig.add_subplot(nr, 1, i + 1), r, result)
    fig.suptitle(title, fontsize=10)
    paths["sensitivity.png"] = out / "sensitivity.png"
    _save(fig, paths["sensitivity.png"])

    fig = Figure(figsize=(6.5, max(2.5, 0.5 + (0.45 * nf + 0.8) * nr)), layout="constrained")
    for i, r in enumerate(resps):
        _tornado(fig.add_subplot(nr, 1, i + 1), r, result)
    fig.suptitle(title, fontsize=10)
    paths["tornado.png"] = out / "tornado.png"
    _save(fig, paths["tornado.png"])
    paths.update(_scatter(result, out))
    return paths


def _scatter(result: Mapping[str, Any], out: Path) -> dict[str, Path]:
    from matplotlib.figure import Figure

    resps = list(result["summary"])
    names = [f["name"] for f in result["spec"]["factors"]]
    nr, nf = len(resps), len(names)
    title = _title(result)
    paths = {}
    ncol, nrow = min(nf, 8), min(nr, 8)
    fig = Figure(figsize=(2.8 * ncol + 0.8, 2.4 * nrow + 0.8), layout="constrained")
    rows = [r for r in result["table"] if r["status"] == "succeeded"]
    for i, resp in enumerate(resps[:nrow]):
        for j, fac in enumerate(names[:ncol]):
            ax = fig.add_subplot(nrow, ncol, i * ncol + j + 1)
            xs = [r["factors"].get(fac) for r in rows]
            ys = [r["responses"].get(resp) for r in rows]
            pts = [(x, y) for x, y in zip(xs, ys) if y is not None]
            if pts:
                x, y = zip(*pts)
                if not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in x):
                    labels = list(dict.fromkeys(map(str, x)))
                    ax.set_xticks(range(len(labels)), labels, fontsize=7, rotation=30)
                    x = [labels.index(str(v)) for v in x]
                ax.scatter(x, y, s=8 if len(pts) > 200 else 16, alpha=0.6, edgecolors="none")
            if i == nrow - 1:
                ax.set_xlabel(_short(fac), fontsize=8)
            if j == 0:
                ax.set_ylabel(_rlabel(resp, result, 26), fontsize=8)
            ax.tick_params(labelsize=7)
    fig.suptitle(title + " · response vs factor", fontsize=10)
    paths["scatter.png"] = out / "scatter.png"
    _save(fig, paths["scatter.png"])
    return paths

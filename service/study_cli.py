"""``tumbleweed study STUDY.yaml``: run a trade study on a viewpoint service (or ``--local``ly).

The YAML/JSON file is the body of ``POST /v1/studies`` (see ``sim_core.studies.spec``). With
``--out DIR`` the result (``result.json``), the table (``table.csv``) and the plots are saved.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("study", help="trade study: DOE sweep + Sobol'/Morris sensitivity (POST /v1/studies)")
    p.add_argument("spec", help="study file (.yaml or .json): base, factors, design, responses, seed")
    p.add_argument("--url", default=os.environ.get("TUMBLEWEED_URL", "http://127.0.0.1:8000"), help="service base URL")
    p.add_argument("--api-key", default=os.environ.get("TUMBLEWEED_API_KEY"), help="X-API-Key (default: $TUMBLEWEED_API_KEY)")
    p.add_argument("--out", default=None, help="save result.json, table.csv and the PNG plots here")
    p.add_argument("--local", action="store_true", help="no service: simulate every case in this process")
    p.add_argument("--rows", type=int, default=40, help="cases printed in the results table (0: all)")
    p.add_argument("--no-wait", action="store_true", help="print the study id and return at once")
    p.add_argument("--timeout", type=float, default=7 * 24 * 3600, help="give up waiting after this many seconds")
    p.set_defaults(func=_study)


def _load(path: str) -> dict:
    text = Path(path).read_text(encoding="utf-8")
    if path.endswith((".yaml", ".yml")):
        import yaml

        return yaml.safe_load(text) or {}
    return json.loads(text)


def _num(v) -> str:
    return "-" if v is None else (f"{v:.4g}" if isinstance(v, float) else str(v))


def print_table(res: dict, max_rows: int = 40, out=None) -> None:
    """The case table: factors, responses, status (at most ``max_rows`` rows; all with --rows 0)."""
    out = out or sys.stdout
    rows = res.get("table") or []
    if not rows:
        return
    factors = list(rows[0]["factors"])
    responses = list(rows[0]["responses"])
    head = ["case"] + factors + responses + ["rovers", "status"]
    body = [[str(r["case"])] + [_num(r["factors"].get(f)) for f in factors]
            + [_num(r["responses"].get(x)) for x in responses] + [_num(r.get("n_rovers")), r["status"]]
            for r in (rows if max_rows <= 0 else rows[:max_rows])]
    width = [max(len(h), *(len(b[k]) for b in body)) for k, h in enumerate(head)]
    print("  ".join(h.rjust(w) for h, w in zip(head, width)), file=out)
    for b in body:
        print("  ".join(c.rjust(w) for c, w in zip(b, width)), file=out)
    if max_rows > 0 and len(rows) > max_rows:
        print(f"... {len(rows) - max_rows} more cases (--rows 0 prints all; --out DIR saves table.csv)", file=out)


def sensitivity_ranking(res: dict) -> dict[str, list[tuple[str, float, str]]]:
    """Per response: factors ranked by influence, (factor, value, measure): Sobol' ST, Morris mu*,
    else the main-effect swing (|high - low|)."""
    out: dict[str, list[tuple[str, float, str]]] = {}
    for name in res.get("summary", {}):
        sob = (res.get("sobol") or {}).get(name) or {}
        mor = (res.get("morris") or {}).get(name) or {}
        if sob and "error" not in sob:
            pairs = [(f, v, "ST") for f, v in zip(sob["factors"], sob["ST"]) if v is not None]
        elif mor and "error" not in mor:
            pairs = [(f, v, "mu*") for f, v in zip(mor["factors"], mor["mu_star"]) if v is not None]
        else:
            pairs = [(f, abs(e["swing"]), "|swing|") for f, e in (res.get("effects") or {}).get(name, {}).items()
                     if e.get("swing") is not None]
        out[name] = sorted(pairs, key=lambda p: -p[1])
    return out


def _objective_cell(point: dict, o: dict) -> str:
    """``value [low, high]`` of one objective at a front point."""
    resp = point.get("responses") or {}
    key = next((k for k in (o.get("name"), o.get("path")) if k and k in resp), o.get("path"))
    iv = (point.get("intervals") or {}).get(o.get("path")) or (point.get("intervals") or {}).get(o.get("name") or "")
    text = _num(resp.get(key))
    if iv and len(iv) == 2 and iv[0] is not None and iv[1] is not None:
        text += f" [{_num(iv[0])}, {_num(iv[1])}]"
    return text


def print_optimization(res: dict, out=None) -> None:
    """The Pareto front (factors, objectives with their intervals) and the recommended design."""
    out = out or sys.stdout
    opt = res.get("optimization")
    if not opt:
        return
    objs = opt.get("objectives") or []
    front = opt.get("front") or []
    evals = opt.get("evaluations") or []
    n_re = sum(1 for e in evals if e.get("reevaluation_of") is not None)
    print(f"optimisation ({opt.get('algorithm') or 'default algorithm'}): {len(evals)} evaluations "
          f"({n_re} re-evaluations), {len(opt.get('feasible') or [])} feasible, {len(front)} on the Pareto front",
          file=out)
    print("objectives: " + ", ".join(f"{o.get('sense')} {o.get('path')}" for o in objs), file=out)
    for c in opt.get("constraints") or []:
        print(f"constraint: {c if isinstance(c, str) else c.get('text') or json.dumps(c)}", file=out)
    if front:
        factors = list(dict.fromkeys(k for p in front for k in (p.get("factors") or {})))
        head = ["case"] + factors + [f"{o.get('sense', '')[:3]} {o.get('name') or o.get('path')} [95 % interval]"
                                     for o in objs] + ["rovers"]
        rec_i = (opt.get("recommended") or {}).get("index")
        body = [[f"{p['index']}{' *' if p['index'] == rec_i else ''}"]
                + [_num((p.get("factors") or {}).get(f)) for f in factors] + [_objective_cell(p, o) for o in objs]
                + [_num(p.get("n_rovers")) + (" (re-evaluated)" if p.get("reevaluated") else "")]
                for p in front]
        width = [max(len(h), *(len(b[k]) for b in body)) for k, h in enumerate(head)]
        print("Pareto front (* recommended):", file=out)
        print("  " + "  ".join(h.rjust(w) for h, w in zip(head, width)), file=out)
        for b in body:
            print("  " + "  ".join(c.rjust(w) for c, w in zip(b, width)), file=out)
    rec = opt.get("recommended")
    if rec:
        fac = ", ".join(f"{k}={_num(v)}" for k, v in (rec.get("factors") or {}).items())
        objtxt = "; ".join(f"{o.get('name') or o.get('path')} {_objective_cell(rec, o)}" for o in objs)
        print(f"recommended: case {rec.get('index')}: {fac}", file=out)
        print(f"  {objtxt}" + (f"  ({rec['why']})" if rec.get("why") else ""), file=out)
    else:
        print("recommended: none (no feasible design within the budget)", file=out)
    conv = opt.get("convergence") or []
    if conv and conv[-1].get("hypervolume") is not None:
        print(f"hypervolume after {conv[-1].get('evaluations')} evaluations: {_num(conv[-1]['hypervolume'])}", file=out)


def _print_summary(res: dict, max_rows: int = 40) -> None:
    print(f"{res['n_cases']} cases: {res['n_succeeded']} succeeded, {res['n_failed']} failed")
    print_table(res, max_rows)
    if res.get("optimization"):
        print_optimization(res)
        for c in res.get("failed_cases", [])[:20]:
            err = c.get("error") or {}
            print(f"  failed case {c['case']} {c['factors']}: {err.get('detail') if isinstance(err, dict) else err}")
        return
    for name, s in res["summary"].items():
        print(f"  {name}: mean {_num(s['mean'])}, min {_num(s['min'])}, max {_num(s['max'])} (n={s['n']})")
    for kind, key in (("sobol", "ST"), ("morris", "mu_star")):
        for name, block in (res.get(kind) or {}).items():
            if "error" in block:
                print(f"  {kind} {name}: {block['error']}")
                continue
            print(f"  {kind} {name}:")
            for i, f in enumerate(block["factors"]):
                if kind == "sobol":
                    print(f"    {f:<36} S1 {block['S1'][i]:+.3f} +/- {block['S1_conf'][i]:.3f}   "
                          f"ST {block['ST'][i]:+.3f} +/- {block['ST_conf'][i]:.3f}")
                else:
                    print(f"    {f:<36} mu* {block['mu_star'][i]:.4g} +/- {block['mu_star_conf'][i]:.3g}   "
                          f"sigma {block['sigma'][i]:.4g}")
    for w in res.get("warnings") or []:  # indices the sample cannot resolve, with the N to try
        print(f"  warning: {w['message']}")
    for name, ranked in sensitivity_ranking(res).items():
        if ranked:
            print(f"  sensitivity ranking, {name}:")
            for k, (f, v, measure) in enumerate(ranked, 1):
                print(f"    {k}. {f:<36} {measure} {v:.4g}")
    for name, nz in (res.get("noise") or {}).items():
        if nz.get("known"):
            verdict = "exceed" if nz["differences_exceed_noise"] else "do NOT exceed"
            print(f"  {name}: differences between cases {verdict} their Monte Carlo noise "
                  f"(chi2 {nz['chi2']:.3g} on {nz['dof']} dof, p = {nz['p_value']:.3g}; "
                  f"mean stderr {_num(nz['mean_stderr'])} vs between-case std {_num(nz['between_case_std'])})")
    for c in res["failed_cases"][:20]:
        err = c["error"] or {}
        print(f"  failed case {c['case']} {c['factors']}: {err.get('detail') if isinstance(err, dict) else err}")


def _local(spec_raw: dict, out: str | None, rows: int = 40) -> int:
    from sim_core.studies import LocalSimulationModel, StudyError, parse_spec, run_study

    try:
        spec = parse_spec(spec_raw)
    except StudyError as exc:
        print(f"tumbleweed study: {exc}", file=sys.stderr)
        return 2

    def progress(i, n):
        sys.stderr.write(f"\rcase {i}/{n}")
        sys.stderr.flush()

    model = LocalSimulationModel(metrics=spec.needs_metrics)
    if spec.design.type == "optimize":
        from sim_core.studies.optimize import run_optimization

        res = run_optimization(spec, model, out, progress=progress)
        sys.stderr.write("\n")
        res = _local_optimize_summary(res)
        _print_summary(res, rows)
        return 0
    res = run_study(spec, model, out, progress=progress)
    sys.stderr.write("\n")
    _print_summary(res, rows)
    return 0


def _local_optimize_summary(res: dict) -> dict:
    """``run_optimization``'s result with the counts the printout needs (n_cases, failed cases)."""
    rows = res.get("table") or []
    out = dict(res)
    out.setdefault("n_cases", len(rows))
    out.setdefault("n_succeeded", sum(1 for r in rows if r.get("status") == "succeeded"))
    out.setdefault("n_failed", sum(1 for r in rows if r.get("status") == "failed"))
    out.setdefault("failed_cases", [{"case": r.get("case"), "factors": r.get("factors"), "error": r.get("error")}
                                    for r in rows if r.get("status") == "failed"])
    out.setdefault("summary", {})
    return out


def _study(args) -> int:
    prog = "tumbleweed study"
    try:
        raw = _load(args.spec)
    except (OSError, ValueError) as exc:
        print(f"{prog}: cannot read {args.spec}: {exc}", file=sys.stderr)
        return 2
    if args.local:
        return _local(raw, args.out, args.rows)
    try:
        from .cli import problem_line, retry_note
        from .client import Client, ServiceError, ServiceUnreachable, WaitTimeout
    except ImportError as exc:  # the client needs the service extra (httpx, pydantic)
        print(f"{prog}: needs the service extra ({exc.name} is missing): pip install 'tumbleweed-swarm[service]' "
              f"(or --local)", file=sys.stderr)
        return 2
    with Client(args.url, args.api_key or None, on_retry=retry_note(prog)) as tw:
        try:
            status = tw.study(raw, wait=False)
        except ServiceUnreachable as exc:
            print(f"{prog}: cannot reach {args.url}: {exc.reason}", file=sys.stderr)
            return 3
        except ServiceError as exc:
            print(f"{prog}: rejected: {problem_line(exc)}", file=sys.stderr)
            return 2
        print(f"study {status.id}: {status.progress.cases_total} cases", file=sys.stderr)
        if args.no_wait:
            print(status.id)
            return 0
        t0 = time.monotonic()
        last = [status]

        def render(st) -> None:
            last[0] = st
            if st.status in ("succeeded", "failed", "canceled"):
                return  # as before: the bar shows the job under way, the summary its end
            p = st.progress
            sys.stderr.write(f"\r{st.status:<9} {100 * p.fraction:5.1f} %  {p.cases_succeeded} ok, "
                             f"{p.cases_failed} failed, {p.cases_in_flight} running, {p.cases_cached} cached, "
                             f"{time.monotonic() - t0:6.1f} s")
            sys.stderr.flush()

        try:
            status = tw.wait_study(status, timeout=args.timeout, on_progress=render, poll=1.0)
        except WaitTimeout as exc:
            print(f"\n{prog}: still {exc.last.status} after {args.timeout:g} s", file=sys.stderr)
            return 4
        except ServiceError as exc:
            print(f"\n{prog}: {problem_line(exc)}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            st = last[0]
            try:
                tw.cancel_study(st.id)
            except ServiceError:
                pass
            print(f"\n{prog}: canceled study {st.id}", file=sys.stderr)
            return 130
        sys.stderr.write("\n")
        if status.status != "succeeded":
            err = status.error
            print(f"{prog}: {status.status}: {(err.detail or '') if err else ''}", file=sys.stderr)
            return 1
        try:
            result = tw.study_result(status)
        except ServiceError as exc:
            print(f"{prog}: {problem_line(exc)}", file=sys.stderr)
            return 1
        res = result.model_dump(mode="json", exclude_unset=True)  # the JSON the service sent
        _print_summary(res, args.rows)
        if args.out:
            out = Path(args.out)
            out.mkdir(parents=True, exist_ok=True)
            (out / "result.json").write_text(json.dumps(res, indent=1))
            for name in result.artifacts:
                if name == "result.json":
                    continue
                try:  # streamed to a temp file and renamed: never half a file on disk
                    tw.download(result, name, out / name)
                except ServiceError:
                    pass  # as before: a missing plot does not fail the study
            print(f"result, table and plots in {out}", file=sys.stderr)
    return 0

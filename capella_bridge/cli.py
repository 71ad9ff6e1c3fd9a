"""``tumbleweed capella init|run|fetch|show|sweep|optimize`` (registered through the ``tumbleweed.commands`` entry point).

Exit codes (the same for every sub-command; in every non-zero case the model files are unchanged):

* 0 done;
* 2 bad model input or arguments: a missing/invalid property (all of them listed), an element not found
  or ambiguous, a model that cannot be written (checked before submitting), or a value the service
  refused (HTTP 422, named by element, group and property);
* 3 the service is unreachable or refused the request (connection, authentication, server error);
* 4 the run timed out (it keeps running: the message gives the ``fetch`` command), failed or was canceled
  (``optimize``: the study timed out, failed or was canceled);
* 5 the run succeeded but the model could not be saved (files restored, temporary files removed; the message
  gives the run id and the ``fetch`` command).
"""

from __future__ import annotations

import sys

__all__ = ["register", "EXIT_OK", "EXIT_MODEL", "EXIT_SERVICE", "EXIT_RUN", "EXIT_WRITE"]

EXIT_OK, EXIT_MODEL, EXIT_SERVICE, EXIT_RUN, EXIT_WRITE = 0, 2, 3, 4, 5


def _client(args):
    from .client import ServiceClient

    return ServiceClient(args.url, api_key=args.api_key, timeout_s=args.timeout)


def _report(fn):
    def wrapper(args):
        from .client import Progress, RunFailed, RunTimeout, ServiceError
        from .mapping import BridgeError
        from .mbse_adapter import OptimizationFailed, VariantsFailed, WriteFailed

        if args.quiet:
            log = lambda *a: None  # noqa: E731
            progress = None
        else:
            log = lambda s: print(s, file=sys.stderr)  # noqa: E731
            progress = Progress(log, stream=sys.stderr)
        try:
            return fn(args, log, progress)
        except WriteFailed as exc:
            print("tumbleweed capella: %s\nthe model files were restored (no temporary files left)" % exc,
                  file=sys.stderr)
            return EXIT_WRITE
        except BridgeError as exc:
            print("tumbleweed capella: %s\nthe model was not changed" % exc, file=sys.stderr)
            return EXIT_MODEL
        except ServiceError as exc:
            code = EXIT_RUN if isinstance(exc, (RunFailed, RunTimeout, VariantsFailed, OptimizationFailed)) \
                else EXIT_SERVICE
            print("tumbleweed capella: %s\nthe model was not changed" % exc, file=sys.stderr)
            return code

    return wrapper


def _where(args):
    return {"component": args.component, "layer": args.layer, "uuid": args.uuid}


@_report
def _init(args, log, progress):
    from .mbse_adapter import init_component

    init_component(args.model, mission=args.mission, log=log, **_where(args))
    import shlex

    print("initialised: edit the values in Capella (or keep the defaults), then run\n  tumbleweed capella run %s %s"
          % (shlex.quote(args.model), _who(args)))
    return 0


def _who(args):
    import shlex

    if args.uuid:
        return "--uuid %s" % args.uuid
    return "--component %s%s" % (shlex.quote(args.component), " --layer %s" % args.layer if args.layer else "")


@_report
def _run(args, log, progress):
    from .mbse_adapter import run_component

    pvs = run_component(args.model, client=_client(args), mission=args.mission, log=log, progress=progress,
                        **_where(args))
    for pv in pvs:
        print("%s = %s" % (pv.name, pv.value))
    return 0


@_report
def _fetch(args, log, progress):
    from .mbse_adapter import fetch_component

    pvs = fetch_component(args.model, args.run, client=_client(args), mission=args.mission, log=log, **_where(args))
    for pv in pvs:
        print("%s = %s" % (pv.name, pv.value))
    return 0


@_report
def _show(args, log, progress):
    from .mbse_adapter import show_results

    for name, value, unit in show_results(args.model, **_where(args)):
        print("%s = %s%s" % (name, value, " %s" % unit if unit not in (None, "-") else ""))
    return 0


@_report
def _sweep(args, log, progress):
    from .mbse_adapter import sweep_component

    rows = sweep_component(args.model, vary=args.vary, csv_path=args.csv, client=_client(args),
                           mission=args.mission, log=log, **_where(args))
    for r in rows:
        print("variant %s: run %s %s distance_km_avg=%s" % (r["variant"], r.get("run_id"), r.get("status"),
                                                           r.get("distance_km_avg")))
    return 0


@_report
def _optimize(args, log, progress):
    from .mbse_adapter import optimize_component

    if args.local and args.study:
        from .mapping import BridgeError

        raise BridgeError("--study ID takes an existing service study's result: it cannot be combined with --local")
    pvs, csv_path, applied = optimize_component(
        args.model, maximize=args.maximize, minimize=args.minimize, constraints=args.constraint, factors=args.factor,
        use_thresholds=not args.no_thresholds, budget_cases=args.budget_cases,
        budget_rover_steps=args.budget_rover_steps, seed=args.seed, algorithm=args.algorithm, batch=args.batch,
        reevaluate_rovers=args.reevaluate_rovers, apply_design=args.apply_design,
        client=None if args.local else _client(args), local=args.local, study_id=args.study, mission=args.mission,
        timeout_s=args.timeout, log=log, progress=progress, **_where(args))
    for pv in pvs:
        print("%s = %s" % (pv.name, pv.value))
    print("front_csv_path = %s" % csv_path)
    for line in applied:
        print("applied: %s" % line)
    return 0


def _common(p, service=True):
    p.add_argument("model", metavar="MODEL.aird", help="the Capella model's .aird file")
    who = p.add_mutually_exclusive_group(required=True)
    who.add_argument("--component", help="exact name of the component or actor (System Analysis, Logical or "
                                         "Physical Architecture; names are case-sensitive)")
    who.add_argument("--uuid", help="UUID of the component or actor (instead of --component)")
    p.add_argument("--layer", choices=("sa", "la", "pa"), help="Arcadia level to look in when a name is used on "
                                                              "several levels")
    p.add_argument("--mission", help="name or UUID of the component holding SwarmSim.Mission (default: the component, "
                                     "else its nearest owner that has one)")
    if service:
        p.add_argument("--url", default=None, help="service base URL (default $TUMBLEWEED_URL or http://127.0.0.1:8000)")
        p.add_argument("--api-key", default=None, help="X-API-Key (default $TUMBLEWEED_API_KEY)")
        p.add_argument("--timeout", type=float, default=1800.0, help="seconds to wait for each run (default 1800)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress messages on stderr")


def register(subparsers) -> None:
    p = subparsers.add_parser("capella", help="run the swarm simulation from a Capella model (capellambse)",
                              description="Read SwarmSim.Design/SwarmSim.Mission property values from a Capella "
                                          "model, run them on the service and write SwarmSim.Results back. Exit "
                                          "codes: 0 done, 2 bad model input (incl. a value the service refused), "
                                          "3 service unreachable, 4 run timed out/failed, 5 run done but the "
                                          "model could not be saved.")
    sub = p.add_subparsers(dest="capella_command", required=True)
    pi = sub.add_parser("init", help="create SwarmSim.Design/Mission/Thresholds with the defaults (idempotent)")
    _common(pi, service=False)
    pi.set_defaults(func=_init)
    pr = sub.add_parser("run", help="one run: read the design, call the service, write the results, save")
    _common(pr)
    pr.set_defaults(func=_run)
    pf = sub.add_parser("fetch", help="write the result of an existing run (e.g. after a timeout) into the model")
    _common(pf)
    pf.add_argument("--run", required=True, metavar="ID", help="the run id printed by `run`")
    pf.set_defaults(func=_fetch)
    pw = sub.add_parser("show", help="print the element's SwarmSim.Results (status and summary first, with units)")
    _common(pw, service=False)
    pw.set_defaults(func=_show)
    ps = sub.add_parser("sweep", help="trade study: vary design properties, record every variant")
    _common(ps)
    ps.add_argument("--vary", action="append", required=True, metavar="NAME=V1,V2,...",
                    help="property (Capella name, e.g. radius_m) or API name (rover.radius_m) and its values; "
                         "repeat for a full-factorial sweep")
    ps.add_argument("--csv", help="also write one CSV row per variant here")
    ps.set_defaults(func=_sweep)
    po = sub.add_parser("optimize", help="optimisation study: the design that meets SwarmSim.Thresholds with the best "
                                         "objectives, written to SwarmSim.Optimization (+ the front as CSV)",
                        description="Search the design space for the best objectives under constraints (by default "
                                    "the element's SwarmSim.Thresholds), on the service or --local. Writes "
                                    "SwarmSim.Optimization on the element and the Pareto front as CSV beside the "
                                    "model; SwarmSim.Design changes only with --apply-design.")
    _common(po)
    po.add_argument("--maximize", action="append", default=[], metavar="PATH",
                    help="response to maximize: a result name (distance_km_avg) or a dotted result path "
                         "(statistics.distance_km.avg); 1-3 objectives with --minimize")
    po.add_argument("--minimize", action="append", default=[], metavar="PATH", help="response to minimize")
    po.add_argument("--constraint", action="append", default=[], metavar="'PATH <= V'",
                    help="constraint 'PATH <= V' or 'PATH >= V' (repeatable), on top of SwarmSim.Thresholds")
    po.add_argument("--no-thresholds", action="store_true", help="do not turn SwarmSim.Thresholds into constraints")
    po.add_argument("--factor", action="append", default=[], metavar="NAME=LO:HI[:log|:int] | NAME=a,b,c",
                    help="varied parameter (Capella or API name) with a range or levels (repeatable; default: "
                         "radius_m and mass_kg from 1/1.5 to 1.5 times the model's values)")
    po.add_argument("--budget-cases", type=int, default=None, metavar="N",
                    help="evaluations (default: SwarmSim.OptimizationSetup's budget_cases, else 30)")
    po.add_argument("--budget-rover-steps", type=int, default=None, metavar="N", help="rover-step budget")
    po.add_argument("--seed", type=int, default=None, help="study seed (default: the model's seed)")
    po.add_argument("--algorithm", choices=("auto", "tpe", "nsga2", "gp", "random"), default=None,
                    help="optimiser (default auto)")
    po.add_argument("--batch", type=int, default=None, metavar="N", help="candidates asked for at once")
    po.add_argument("--reevaluate-rovers", type=int, default=None, metavar="N",
                    help="rovers of the re-evaluation of the front's candidates")
    po.add_argument("--apply-design", action="store_true",
                    help="also write the recommended values into SwarmSim.Design (SwarmSim.Mission for mission "
                         "parameters)")
    po.add_argument("--local", action="store_true", help="run the study in this process (no service)")
    po.add_argument("--study", metavar="ID", help="write the result of an existing service study (after a timeout or a "
                                                  "failed save) instead of starting one")
    po.set_defaults(func=_optimize)

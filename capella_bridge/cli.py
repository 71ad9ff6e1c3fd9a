"""``tumbleweed capella run|sweep`` (registered through the ``tumbleweed.commands`` entry point).

Exit codes: 0 done; 2 model or argument problem (nothing written); 3 the service is unreachable or
refused the request; 4 a run failed, was canceled or timed out (nothing written to the model).
"""

from __future__ import annotations

import sys

__all__ = ["register"]


def _client(args):
    from .client import ServiceClient

    return ServiceClient(args.url, api_key=args.api_key, timeout_s=args.timeout)


def _report(fn):
    def wrapper(args):
        from .client import RunFailed, RunTimeout, ServiceError
        from .mapping import BridgeError
        from .mbse_adapter import VariantsFailed

        log = (lambda *a: None) if args.quiet else (lambda s: print(s, file=sys.stderr))
        try:
            return fn(args, log)
        except BridgeError as exc:
            print("tumbleweed capella: %s\nthe model was not changed" % exc, file=sys.stderr)
            return 2
        except ServiceError as exc:
            code = 4 if isinstance(exc, (RunFailed, RunTimeout, VariantsFailed)) else 3
            print("tumbleweed capella: %s\nthe model was not changed" % exc, file=sys.stderr)
            return code

    return wrapper


@_report
def _run(args, log):
    from .mbse_adapter import run_component

    pvs = run_component(args.model, args.component, client=_client(args), mission=args.mission, log=log)
    for pv in pvs:
        print("%s = %s" % (pv.name, pv.value))
    return 0


@_report
def _sweep(args, log):
    from .mbse_adapter import sweep_component

    rows = sweep_component(args.model, args.component, args.vary, csv_path=args.csv, client=_client(args),
                           mission=args.mission, log=log)
    for r in rows:
        print("variant %s: run %s %s distance_km_avg=%s" % (r["variant"], r.get("run_id"), r.get("status"),
                                                           r.get("distance_km_avg")))
    return 0


def _common(p):
    p.add_argument("model", metavar="MODEL.aird", help="the Capella model's .aird file")
    p.add_argument("--component", required=True, help="name (or UUID) of the rover PhysicalComponent")
    p.add_argument("--mission", help="element holding SwarmSim.Mission (default: nearest owner that has one)")
    p.add_argument("--url", default=None, help="service base URL (default $TUMBLEWEED_URL or http://127.0.0.1:8000)")
    p.add_argument("--api-key", default=None, help="X-API-Key (default $TUMBLEWEED_API_KEY)")
    p.add_argument("--timeout", type=float, default=1800.0, help="seconds to wait for each run (default 1800)")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress messages on stderr")


def register(subparsers) -> None:
    p = subparsers.add_parser("capella", help="run the swarm simulation from a Capella model (capellambse)",
                              description="Read SwarmSim.Design/SwarmSim.Mission property values from a Capella "
                                          "model, run them on the service and write SwarmSim.Results back.")
    sub = p.add_subparsers(dest="capella_command", required=True)
    pr = sub.add_parser("run", help="one run: read the design, call the service, write the results, save")
    _common(pr)
    pr.set_defaults(func=_run)
    ps = sub.add_parser("sweep", help="trade study: vary design properties, record every variant")
    _common(ps)
    ps.add_argument("--vary", action="append", required=True, metavar="NAME=V1,V2,...",
                    help="property (Capella name, e.g. radius_m) or API name (rover.radius_m) and its values; "
                         "repeat for a full-factorial sweep")
    ps.add_argument("--csv", help="also write one CSV row per variant here")
    ps.set_defaults(func=_sweep)

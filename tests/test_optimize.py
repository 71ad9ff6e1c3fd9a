"""Optimisation studies (sim_core.studies.optimize, real Optuna): ZDT1/ZDT2 and a constrained problem with
known optima through the same study machinery (an analytic model with a small known Monte Carlo stderr in
place of the swarm), a 2-factor swarm problem checked against a dense grid, replay determinism, the
noise-aware dominance and the all-problems-at-once validation.

Measured yardsticks (seed 1, batch 4; hypervolume reference (1.1, 1.1), true front sampled at 5001 points;
seeds 1/2/3 in brackets):
  ZDT1, 5 vars, NSGA-II, 1000 evaluations: 0.765 of the true front's hypervolume (0.765 / 0.824 / 0.796)
  ZDT2, 5 vars, NSGA-II, 1000 evaluations: 0.499 (0.499 / 0.673 / 0.551)
  ZDT1, 5 vars, TPE, 250 evaluations: 0.664 (0.664 / 0.669 / 0.227); random search at 250: 0.0 (0.0 / 0.05 / 0.06)
  min x^2 + y^2 s.t. x + y >= 1, TPE, 150 evaluations: f = 0.5036 at (0.486, 0.518) (optimum 0.5 at (0.5, 0.5))
"""

from __future__ import annotations

import copy
import hashlib
import json
import math

import numpy as np
import pytest

from sim_core.studies import (LocalSimulationModel, Optimizer, StudyError, parse_spec, run_optimization, run_study,
                              table_csv)
from sim_core.studies.optimize import hypervolume, noisy_front, surely_dominates

pytest.importorskip("optuna")

REF = np.array([1.1, 1.1])


class Analytic:
    """A Model whose responses are an analytic function of the factors, each reported as a swarm mean
    with its 95 % interval (``Q.avg``, ``Q.ci95_low/high``) and a known Monte Carlo stderr ``se``
    (se x sqrt(100 / n_rovers): re-evaluations with more rovers are less noisy); the noise is a fixed
    function of the case (common random numbers: the same case gives the same numbers)."""

    def __init__(self, fn, names, se=1e-3):
        self.fn, self.names, self.se, self.calls = fn, names, se, 0

    def evaluate(self, params):
        self.calls += 1
        x = [params[n] for n in self.names]
        n = params.get("mission", {}).get("n_rovers", 100)
        se = self.se * math.sqrt(100 / n)
        rng = np.random.default_rng(int(hashlib.sha256(repr((x, n)).encode()).hexdigest()[:8], 16))
        out = {}
        for k, v in self.fn(*x).items():
            m = v + rng.normal(0, se)
            out[k] = {"avg": m, "ci95_low": m - 1.96 * se, "ci95_high": m + 1.96 * se}
        return out


def zdt(kind):
    def f(*x):
        f1 = x[0]
        g = 1 + 9 * sum(x[1:]) / (len(x) - 1)
        return {"f1": f1, "f2": g * (1 - math.sqrt(f1 / g)) if kind == 1 else g * (1 - (f1 / g) ** 2)}
    return f


def _zdt_spec(algorithm, cases, seed=1, nv=5):
    return parse_spec({"factors": [{"name": f"x{i}", "range": [0, 1]} for i in range(nv)],
                       "design": {"type": "optimize", "algorithm": algorithm, "budget": {"cases": cases},
                                  "objectives": [{"path": "f1.avg", "sense": "minimize", "reference": 1.1},
                                                 {"path": "f2.avg", "sense": "minimize", "reference": 1.1}],
                                  "reevaluate_max": 5},
                       "seed": seed}, validate_parameters=False)


def _true_hv(kind):
    f1 = np.linspace(0, 1, 5001)
    return hypervolume(np.c_[f1, 1 - np.sqrt(f1) if kind == 1 else 1 - f1 ** 2], REF)


@pytest.mark.parametrize("kind,floor", [(1, 0.75), (2, 0.45)])
def test_zdt_hypervolume_at_1000_evaluations(kind, floor):
    spec = _zdt_spec("nsga2", 1000)
    model = Analytic(zdt(kind), spec.factor_names)
    res = run_optimization(spec, model)
    o = res["optimization"]
    assert o["algorithm"] == "nsga2" and o["budget"]["used_cases"] == 1000
    assert 1 <= o["budget"]["reevaluations"] <= 5 and model.calls <= 1005  # identical cases evaluated once
    hv = o["convergence"][-1]["hypervolume"]
    frac = hv / _true_hv(kind)
    assert frac >= floor, frac
    hvs = [c["hypervolume"] for c in o["convergence"]]
    assert all(b >= a - 1e-12 for a, b in zip(hvs, hvs[1:])) and hvs[99] < hv  # monotone, and still improving
    # the front: no point surely dominated by another; re-evaluated points report 400-rover numbers
    front = o["front"]
    y = np.array([[f["responses"]["f1.avg"], f["responses"]["f2.avg"]] for f in front])
    se = np.array([[f["stderr"]["f1.avg"], f["stderr"]["f2.avg"]] for f in front])
    assert sorted(noisy_front(y, se)) == list(range(len(front)))
    re = [f for f in front if f["reevaluated"]]
    assert re and all(f["n_rovers"] == 400 and f["stderr"]["f1.avg"] == pytest.approx(5e-4) for f in re)
    g = [1 + 9 * sum(f["factors"][f"x{i}"] for i in range(1, 5)) / 4 for f in front]
    assert np.median(g) < 1.4  # near the true front (g = 1; the random start has a median g of 5.5)
    rec = o["recommended"]
    assert rec["why"] == "knee of the front" and rec["index"] in [f["index"] for f in front]


def test_tpe_beats_random_search_on_zdt1_at_250_evaluations():
    fr = {}
    for alg in ("tpe", "random"):
        spec = _zdt_spec(alg, 250)
        o = run_optimization(spec, Analytic(zdt(1), spec.factor_names))["optimization"]
        fr[alg] = o["convergence"][-1]["hypervolume"] / _true_hv(1)
    assert fr["tpe"] >= 0.6 and fr["random"] <= 0.1, fr


def test_constrained_known_optimum():
    spec = parse_spec({"factors": [{"name": "x", "range": [-2, 2]}, {"name": "y", "range": [-2, 2]}],
                       "design": {"type": "optimize", "objectives": [{"path": "f.avg", "sense": "minimize"}],
                                  "constraints": ["c.avg >= 1"], "budget": {"cases": 150}},
                       "seed": 1}, validate_parameters=False)
    res = run_optimization(spec, Analytic(lambda x, y: {"f": x * x + y * y, "c": x + y}, ["x", "y"]))
    o = res["optimization"]
    assert o["algorithm"] == "tpe" and o["constraints"][0]["text"] == "c.avg >= 1"
    rec = o["recommended"]
    assert rec["why"] == "best feasible" and rec["feasible"]
    assert rec["responses"]["f.avg"] == pytest.approx(0.5, abs=0.05)
    assert rec["factors"]["x"] == pytest.approx(0.5, abs=0.1) and rec["factors"]["y"] == pytest.approx(0.5, abs=0.1)
    infeasible = [e for e in o["evaluations"] if e["feasible"] is False]
    assert infeasible and all(e["responses"]["c.avg"] < 1 and e["violation"] > 0 for e in infeasible)
    assert set(o["feasible"]) == {e["index"] for e in o["evaluations"] if e["feasible"] and e["reevaluation_of"] is None}
    best = [c["best"] for c in o["convergence"] if c["best"] is not None]
    assert all(b <= a for a, b in zip(best, best[1:])) and best[-1] < 0.6
    # the usual study result around it: table rows (CSV export) for every evaluation
    assert len(res["table"]) == len(o["evaluations"]) and res["table"][3]["case"] == 3
    assert table_csv(spec, res["table"]).splitlines()[0].startswith("case,status,run_id,deduplicated,seed,x,y")


def test_no_feasible_point_recommends_the_least_infeasible():
    spec = parse_spec({"factors": [{"name": "x", "range": [0, 1]}],
                       "design": {"type": "optimize", "objectives": ["f.avg"], "constraints": ["f.avg >= 5"],
                                  "budget": {"cases": 12}}, "seed": 2}, validate_parameters=False)
    o = run_optimization(spec, Analytic(lambda x: {"f": x}, ["x"]))["optimization"]
    assert o["feasible"] == [] and o["front"] == []
    rec = o["recommended"]
    assert rec["why"] == "least infeasible"
    assert rec["responses"]["f.avg"] == max(e["responses"]["f.avg"] for e in o["evaluations"])


def test_dominance_only_where_the_intervals_say_so():
    # minimisation; intervals mean +/- 1.96 se; A dominates B: better beyond the noise somewhere, worse nowhere
    assert surely_dominates([0, 0], [0, 0], [1, 1], [0, 0])
    assert not surely_dominates([0, 1], [0, 0], [0, 1], [0, 0])  # equal: not dominated
    assert not surely_dominates([0.0, 0.0], [0.3, 0.3], [1.0, 1.0], [0.3, 0.3])  # 0.588 > 0.412: overlapping
    assert surely_dominates([0.0, 0.0], [0.2, 0.2], [1.0, 1.0], [0.2, 0.2])  # 0.392 < 0.608: apart
    # within the noise on f1 (even slightly worse in the mean), clearly better on f2: dominates
    assert surely_dominates([0.003, 1.2], [1e-3, 1e-3], [0.001, 2.0], [1e-3, 1e-3])
    assert not surely_dominates([0.01, 1.2], [1e-3, 1e-3], [0.001, 2.0], [1e-3, 1e-3])  # clearly worse on f1
    y = np.array([[0.0, 1.0], [1.0, 0.0], [0.5, 0.5], [0.6, 0.6], [3.0, 3.0]])
    assert noisy_front(y, np.zeros_like(y)) == [0, 1, 2]  # zero noise: the ordinary Pareto front
    assert noisy_front(y, np.full_like(y, 0.1)) == [0, 1, 2, 3]  # (0.6, 0.6) is within the noise of (0.5, 0.5)
    assert noisy_front(y, np.full_like(y, 0.01)) == [0, 1, 2]


def _drive(opt, model, ops):
    """Ask / tell script: ("ask", n) or ("tell", index)."""
    for op, arg in ops:
        if op == "ask":
            opt.ask(arg)
        else:
            c = opt.candidate(arg)
            r = model.evaluate(c.params)
            opt.tell(arg, {k: v["avg"] for k, v in ((p, r[p.split(".")[0]]) for p in ("f1.avg", "f2.avg"))},
                     {p: (r[p.split(".")[0]]["ci95_high"] - r[p.split(".")[0]]["ci95_low"]) / 3.92
                      for p in ("f1.avg", "f2.avg")})


@pytest.mark.parametrize("algorithm", ["tpe", "nsga2"])
def test_replay_gives_the_same_next_candidates(algorithm):
    spec = parse_spec({"factors": [{"name": "x0", "range": [0, 1]}, {"name": "x1", "range": [0, 1]},
                                   {"name": "k", "levels": ["a", "b", "c"]}, {"name": "n", "range": [1, 9], "integer": True}],
                       "design": {"type": "optimize", "algorithm": algorithm, "budget": {"cases": 60},
                                  "objectives": [{"path": "f1.avg", "sense": "minimize"},
                                                 {"path": "f2.avg", "sense": "maximize"}],
                                  "constraints": ["f1.avg <= 0.9"]}, "seed": 5}, validate_parameters=False)
    model = Analytic(lambda x0, x1, k, n: {"f1": x0 + 0.01 * n, "f2": x1 * (1 - x0) + {"a": 0, "b": 0.1, "c": 0.2}[k]},
                     ["x0", "x1", "k", "n"])
    # completions out of order, several in flight: the asynchronous service's pattern
    ops = [("ask", 6)] + [("tell", i) for i in (2, 0, 5, 1)] + [("ask", 5)] + [("tell", i) for i in (3, 4, 6, 8, 7)] \
        + [("ask", 12)] + [("tell", i) for i in range(9, 21)] + [("ask", 3)] + [("tell", 21)]
    a = Optimizer(spec)
    _drive(a, model, ops)
    hist = json.loads(json.dumps(a.history()))  # through JSON, as the service stores it (Redis)
    assert [h["index"] for h in hist if h["responses"] is None] == [22, 23, 24, 25]  # asked, in flight
    b = Optimizer.replay(spec, hist[::-1])  # order of the records does not matter
    na, nb = a.ask(4), b.ask(4)
    assert [c.index for c in na] == [c.index for c in nb] == [26, 27, 28, 29]  # no index handed out twice
    assert [c.factors for c in na] == [c.factors for c in nb]
    assert [c.params for c in na] == [c.params for c in nb]
    assert isinstance(na[0].factors["n"], int) and na[0].factors["k"] in ("a", "b", "c")
    # every record told: the replay asks exactly what the uninterrupted optimiser asks
    for opt in (a, b):
        _drive(opt, model, [("tell", i) for i in (23, 22, 29, 24, 25, 26, 27, 28)])
    c = Optimizer.replay(spec, json.loads(json.dumps(a.history())))
    assert [x.factors for x in a.ask(3)] == [x.factors for x in b.ask(3)] == [x.factors for x in c.ask(3)]
    # the same seed told in the same order gives the same evaluations; another seed does not
    again = Optimizer(spec)
    _drive(again, model, ops)
    assert [h["factors"] for h in again.history()] == [h["factors"] for h in hist]
    other = Optimizer(parse_spec({**_raw(spec), "seed": 6}, validate_parameters=False))
    _drive(other, model, ops)
    assert [h["factors"] for h in other.history()] != [h["factors"] for h in hist]
    # a repeated tell (at-least-once delivery) changes nothing
    before = a.result()
    a.tell(3, {"f1.avg": 99.0, "f2.avg": -99.0})
    assert a.result()["evaluations"][3] == before["evaluations"][3]


def _raw(spec):
    d = copy.deepcopy(spec.to_dict())
    d["design"]["budget"] = {"cases": spec.design.budget_cases}
    for k in ("max_in_flight", "execution", "batch_cases", "case_seeds", "analysis", "name", "description"):
        d.pop(k, None)
    return d


def test_identical_candidates_share_parameters_and_the_common_seed():
    spec = parse_spec({"base": {"seed": 11}, "factors": [{"name": "k", "levels": [1, 2]}],
                       "design": {"type": "optimize", "objectives": ["f.avg"], "budget": {"cases": 10},
                                  "reevaluate_max": 0}, "seed": 3}, validate_parameters=False)
    opt = Optimizer(spec)
    cands = opt.ask(10)
    assert len(cands) == 10 and not opt.ask(1)  # the budget: 10 evaluations
    assert {c.params["seed"] for c in cands} == {11}  # common random numbers (base.seed)
    by = {}
    for c in cands:
        by.setdefault(c.factors["k"], []).append(json.dumps(c.params, sort_keys=True))
    assert all(len(set(v)) == 1 for v in by.values())  # same factors, same parameters: the run cache serves them
    model = Analytic(lambda k: {"f": float(k)}, ["k"])
    res = run_optimization(spec, model)
    assert model.calls == 2 and res["n_cases"] == 10  # 10 evaluations, 2 distinct cases simulated


def test_validation_reports_every_problem_at_once():
    bad = {"base": {"mission": {"n_rovers": 4}},
           "factors": [{"name": "rover.radius_m", "range": [1, 5], "scale": "log"},
                       {"name": "rover.mass_kg", "distribution": {"type": "normal", "mean": 20, "std": 2}},
                       {"name": "mission.n_rovers", "range": [2, 9], "n_levels": 3}],
           "design": {"type": "optimize", "objectives": [{"path": "statistics.distance_km.avg", "sense": "up"},
                                                         {"path": "a"}, {"path": "b"}, {"path": "c"}],
                      "constraints": ["metrics.power.negative_margin_fraction < 0.05", {"path": "x", "op": "==", "value": 1}],
                      "budget": {"cases": 0, "time": 3}, "algorithm": "cmaes", "batch": 0, "reevaluate_rovers": -1,
                      "colour": "red"},
           "seed": -2}
    with pytest.raises(StudyError) as e:
        parse_spec(bad)
    fields = [x["field"] for x in e.value.errors]
    for f in ("design.colour", "design.objectives", "design.objectives[0].sense", "design.constraints[0]",
              "design.constraints[1].op", "design.budget.time", "design.budget.cases", "design.algorithm",
              "design.batch", "design.reevaluate_rovers", "factors[1].distribution", "factors[2].n_levels", "seed"):
        assert f in fields, (f, fields)
    assert len(fields) == len(set(fields)) >= 13
    with pytest.raises(StudyError) as e:
        parse_spec({**bad, "design": {"type": "optimize", "objectives": ["statistics.distance_km.avg"]}, "seed": 1,
                    "factors": bad["factors"][:1]})
    assert [x["field"] for x in e.value.errors] == ["design.budget"]
    ok = parse_spec({"factors": bad["factors"][:1] + [{"name": "mission.n_rovers", "range": [2, 9]}],
                     "design": {"type": "optimize", "objectives": ["statistics.distance_km.avg"],
                                "constraints": ["metrics.power.negative_margin_fraction <= 0.05"],
                                "budget": {"rover_steps": 1e8}}})
    assert [r.path for r in ok.responses] == ["statistics.distance_km.avg", "metrics.power.negative_margin_fraction"]
    assert ok.factors[1].integer and ok.design.constraints[0].value == 0.05 and ok.needs_metrics


SWARM_BASE = {"mission": {"n_rovers": 8, "duration_sols": 0.5, "spawn": {"model": "landing_site", "lon_deg": 0.0}},
              "metrics": {"enabled": False}, "seed": 3}


def test_swarm_two_factor_optimum_matches_a_dense_grid():
    """Maximise the swarm's mean distance over the landing latitude and the rover radius (8 rovers,
    half a sol): the recommendation lies within the Monte Carlo noise of a 13 x 4 grid's best, found with
    16 search evaluations + at most 3 re-evaluations (32 rovers) instead of 52."""
    model = LocalSimulationModel(metrics=False)
    lats, radii = np.linspace(-72, 72, 13), [2.0, 3.0, 4.0, 5.0]
    grid = []
    for lat in lats:
        for r in radii:
            p = copy.deepcopy(SWARM_BASE)
            p["mission"]["spawn"]["lat_deg"], p["rover"] = float(lat), {"radius_m": r}
            s = model.evaluate(p)["statistics"]["distance_km"]
            grid.append((s["avg"], (s["ci95_high"] - s["ci95_low"]) / 3.92, lat, r))
    best = max(grid)
    spec = parse_spec({"base": SWARM_BASE, "factors": [{"name": "mission.spawn.lat_deg", "range": [-72, 72]},
                                                       {"name": "rover.radius_m", "range": [2, 5]}],
                       "design": {"type": "optimize", "objectives": ["statistics.distance_km.avg"],
                                  "budget": {"cases": 16}, "reevaluate_max": 3}, "seed": 4})
    res = run_study(spec, model)  # run_study hands an optimize design to run_optimization
    o = res["optimization"]
    rec = o["recommended"]
    assert o["budget"]["used_cases"] == 16 and o["budget"]["reevaluations"] <= 3
    assert len(o["evaluations"]) <= 19 < len(grid) / 2
    assert rec["reevaluated"] and rec["n_rovers"] == 32
    v, se = rec["responses"]["statistics.distance_km.avg"], rec["stderr"]["statistics.distance_km.avg"]
    assert v + 1.96 * math.hypot(se, best[1]) >= best[0], (rec, best)
    assert v > np.percentile([g[0] for g in grid], 75)  # and it is a good design, not a lucky noisy one


def test_rover_steps_budget_and_cost_bound():
    from sim_core.cost import estimate_cost
    from sim_core.params import from_dict
    from sim_core.studies import cost_bound, max_evaluations

    base = {"mission": {"n_rovers": 5, "duration_sols": 1}, "metrics": {"enabled": False}}
    spec = parse_spec({"base": base, "factors": [{"name": "mission.n_rovers", "range": [2, 10]},
                                                 {"name": "rover.radius_m", "range": [2, 4]}],
                       "design": {"type": "optimize", "objectives": ["statistics.distance_km.avg"],
                                  "budget": {"rover_steps": 2.0e6}, "reevaluate_max": 2}, "seed": 1})
    one = estimate_cost(from_dict({**base, "mission": {"n_rovers": 10, "duration_sols": 1}}), threads=1).rover_steps
    opt = Optimizer(spec)
    cands = opt.ask(1000)
    spent = sum(c.rover_steps for c in cands)
    assert cands and spent + one > 2.0e6 >= spent  # asked while the costliest next case still fit
    assert all(c.rover_steps == estimate_cost(from_dict(c.params), threads=1).rover_steps for c in cands)
    assert len(cands) <= max_evaluations(spec) - 2 * 3  # reevaluate_max x (m - 1) replicates on top
    bound = cost_bound(spec)
    assert bound["rover_steps"] >= 2.0e6 and bound["cases"] == max_evaluations(spec)
    for c in cands:
        opt.tell(c.index, {"statistics.distance_km.avg": 10.0 + c.factors["rover.radius_m"]},
                 {"statistics.distance_km.avg": 1.0}, rover_steps=c.rover_steps)
    r = opt.result()
    assert r["budget"]["used_rover_steps"] == pytest.approx(spent) and r["budget"]["search_exhausted"]
    assert r["budget"]["reevaluation"] == "replicates"  # n_rovers is a factor: same swarm, other seeds
    re = opt.ask(10)
    assert 1 <= len(re) <= 2 * 3 and all(c.reevaluation_of is not None and c.n_rovers == opt.candidate(
        c.reevaluation_of).n_rovers and c.params["seed"] != cands[0].params["seed"] for c in re)


def test_spec_round_trip_and_stderr_of_fractions():
    from sim_core.studies.analysis import response_stderr

    spec = parse_spec({"base": {"mission": {"n_rovers": 4}},
                       "factors": [{"name": "rover.radius_m", "range": [2, 4], "scale": "log"},
                                   {"name": "environment.climate", "levels": ["reference", "reference-dust-storm"]}],
                       "design": {"type": "optimize", "budget": {"cases": 9, "rover_steps": 1e9},
                                  "objectives": [{"path": "metrics.reachability.targets.0.fraction", "reference": 0}],
                                  "constraints": [{"path": "metrics.power.negative_margin_fraction", "op": "<=",
                                                   "value": 0.05}], "algorithm": "nsga2", "batch": 2}, "seed": 9})
    again = parse_spec(spec.to_dict())  # what the service stores is a valid spec again
    assert again == spec
    res = {"metrics": {"reachability": {"targets": [{"fraction": 0.25, "fraction_ci95_low": 0.1, "fraction_ci95_high": 0.492}]},
                       "power": {"negative_margin_fraction": 0.0, "negative_margin_ci95_low": 0.0,
                                 "negative_margin_ci95_high": 0.392}}}
    se = response_stderr(spec, res)
    assert se == pytest.approx({"metrics.reachability.targets.0.fraction": 0.1, "metrics.power.negative_margin_fraction": 0.1})


def test_precision_base_evaluates_to_precision_and_reevaluates_tighter():
    spec = parse_spec({"base": {"mission": {"n_rovers": 4, "duration_sols": 0.3,
                                            "precision": {"ci_halfwidth_rel": 0.3, "max_rovers": 40}},
                                "metrics": {"enabled": False}, "seed": 2},
                       "factors": [{"name": "rover.radius_m", "range": [2, 5]}],
                       "design": {"type": "optimize", "objectives": ["statistics.distance_km.avg"],
                                  "budget": {"cases": 4}, "reevaluate_max": 1}, "seed": 1})
    res = run_optimization(spec, LocalSimulationModel(metrics=False))
    o = res["optimization"]
    search = [e for e in o["evaluations"] if e["reevaluation_of"] is None]
    re = [e for e in o["evaluations"] if e["reevaluation_of"] is not None]
    assert len(search) == 4 and len(re) == 1 and o["budget"]["reevaluation"] == "more rovers"
    assert all(4 < e["n_rovers"] <= 40 for e in search)  # rovers added until +/- 30 % (or the cap)
    orig = o["evaluations"][re[0]["reevaluation_of"]]
    assert re[0]["n_rovers"] > orig["n_rovers"]  # half the half-width: more rovers, cap 160
    assert re[0]["stderr"]["statistics.distance_km.avg"] < orig["stderr"]["statistics.distance_km.avg"]
    assert [r["n_rovers"] for r in res["table"]] == [e["n_rovers"] for e in o["evaluations"]]


def test_objectives_and_constraints_must_be_responses_not_parameters():
    """A factor or a parameter as an objective or constraint would fail every case at run time
    ("no 'rover' in the result"): refused at once, each named, with what to do instead."""
    from sim_core.studies.spec import StudyError, parse_spec

    spec = {"base": {"mission": {"n_rovers": 3, "duration_sols": 1}},
            "factors": [{"name": "rover.radius_m", "range": [2, 4]}, {"name": "rover.mass_kg", "range": [10, 30]}],
            "design": {"type": "optimize", "budget": {"cases": 4},
                       "objectives": [{"path": "statistics.distance_km.avg"}, {"path": "mission.n_rovers"}],
                       "constraints": ["rover.mass_kg <= 25", "metrics.power.negative_margin_fraction <= 0.05"]},
            "seed": 1}
    with pytest.raises(StudyError) as e:
        parse_spec(spec)
    fields = {x["field"]: x["message"] for x in e.value.errors}
    assert set(fields) == {"design.objectives[1].path", "design.constraints[0].path"}, fields
    assert "factor" in fields["design.constraints[0].path"] and "range" in fields["design.constraints[0].path"]
    assert "parameter" in fields["design.objectives[1].path"]

"""Optimisation studies (``design: {type: optimize}``): search the factor space for the designs that
maximise / minimise 1-3 responses under constraints, on Monte Carlo responses with their noise.

**Library: Optuna** (not pymoo). Optuna's ask/tell interface takes asynchronous completions: a
candidate can be asked while earlier ones are still running (TPE's *constant liar* keeps the
in-flight points from being proposed twice), so the service never waits for a whole generation's
slowest case; its TPE, NSGA-II and GP samplers all take constraints; it is maintained and needs no
compiled extras (GP needs PyTorch). pymoo's ask/tell is generational (a population at a time).

Algorithms: ``tpe`` (multivariate TPE with constant liar, any number of objectives, 10-20 random
start-up trials), ``nsga2`` (NSGA-II, population ``max(10, min(50, budget / 100))``: small
populations and many generations did best on ZDT1/2, see tests/test_optimize.py), ``gp`` (Gaussian
process, needs PyTorch), ``random``; ``auto`` = TPE, or NSGA-II for 2-3 objectives with a budget of
more than 300 cases (where TPE's per-ask cost grows and NSGA-II catches up).

**Determinism.** The optimiser's state is a deterministic function of the spec and the evaluation
records (:meth:`Optimizer.replay`): candidate ``i`` is sampled by a sampler seeded with
``SeedSequence([seed, i])`` from a study holding exactly the earlier records (told ones complete or
failed, asked-but-untold ones running); NSGA-II's generation of trial ``i`` is ``i // population``
and its parent populations are recomputed from the records rather than cached (so they never depend
on the order in which completions arrived).

**Noise.** Every candidate runs with the study's common seed (common random numbers: differences
between candidates are not seed noise) at the base's ``mission.n_rovers`` (or its
``mission.precision``). A response's interval is mean +/- 1.96 stderr (stderr: the Monte Carlo
standard error the result gives, :func:`~sim_core.studies.analysis.response_stderr`; 0 where the
result has none, e.g. a coverage area). With objectives oriented to minimisation, **A dominates B only
where the intervals say so: A is better beyond the noise on at least one objective (A's interval
entirely on the better side of B's, upper(A) < lower(B)) and worse beyond the noise on none**; with
zero noise this is ordinary Pareto dominance, and a difference within the noise never makes a point
dominated (nor keeps it from being dominated on another objective where the difference is clear). The front is the
feasible evaluations no other feasible one dominates in that sense. A constraint is ``feasible`` when
its mean satisfies it and ``surely_feasible`` when its whole interval does. When the search budget
is spent, the front's points (at most ``reevaluate_max``) are re-evaluated with ``reevaluate_rovers``
rovers (default 4 x the base's; ``mission.precision`` off) and the front is recomputed with those
numbers (new front points are re-evaluated in turn, within the cap; with ``mission.precision`` and no
``reevaluate_rovers``: at half the target half-width and 4 x the rover cap). That is right for per-rover
responses (a swarm mean or a fraction of rovers: every objective and constraint came with a Monte
Carlo interval in the search). A swarm-extensive response (a coverage area, a total distance) grows
with the swarm, and ``mission.n_rovers`` may be a factor: then the re-evaluation is ``m - 1``
independent replicates at the candidate's own swarm size (seeds common + 1 ... common + m - 1,
m = round(reevaluate_rovers / base n_rovers), at least 2) and the reported numbers are the mean of the
m evaluations, with stderr sqrt(sum s_j^2) / m, or the replicates' standard deviation / sqrt(m) where
the result gives no stderr.

**Recommendation.** Among the front's re-evaluated points (all front points if none was): one
objective, the best feasible mean ("best feasible"); several, the point closest to the ideal point
once each objective is scaled to those points' range ("knee of the front"); no feasible point: the smallest total constraint
violation ("least infeasible"; each constraint's excess relative to |value|, absolute where the
value is 0).

Budget: ``cases`` counts search evaluations, ``rover_steps`` their estimated rover-steps
(:func:`sim_core.cost.estimate_cost`); a candidate is asked only while the committed cost plus the
costliest possible evaluation stays within it. Front re-evaluations come on top (:func:`cost_bound`).
"""

from __future__ import annotations

import itertools
import json
import math
import os
import warnings
from dataclasses import dataclass
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from .design import case_parameters, set_dotted
from .spec import StudyError, StudySpec

__all__ = ["Candidate", "Optimizer", "run_optimization", "max_evaluations", "cost_bound", "hypervolume",
           "surely_dominates", "noisy_front", "Z95", "summary_lines"]

#: two-sided 95 % normal quantile: intervals are mean +/- Z95 stderr
Z95 = 1.96


@dataclass
class Candidate:
    """One evaluation to run: ``params`` is the full case (base + factors, the common seed)."""

    index: int  # 0-based evaluation number
    factors: dict[str, Any]  # dotted factor name -> value
    params: dict
    n_rovers: int
    reevaluation_of: int | None = None
    seed: int = 0  # the case's simulation seed (params["seed"])
    rover_steps: float | None = None  # estimated cost (sim_core.cost); None for non-simulator models

    def record(self) -> dict:
        """The history record of this candidate before it is told (pending): store it at ask time so
        that a replay never hands out an index that is still in flight."""
        return {"index": self.index, "factors": self.factors, "n_rovers": self.n_rovers,
                "reevaluation_of": self.reevaluation_of, "responses": None, "stderr": None, "failed": False}


def _optuna():
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    return optuna


def _jsonable(v):
    if isinstance(v, np.generic):
        return v.item()
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    return v


def _common_seed(spec: StudySpec) -> int:
    return int(spec.base.get("seed", spec.seed)) if isinstance(spec.base, dict) else int(spec.seed)


def _base_n_rovers(spec: StudySpec) -> int:
    m = spec.base.get("mission") if isinstance(spec.base, dict) else None
    n = m.get("n_rovers") if isinstance(m, dict) else None
    if n is None:
        from ..params import SimulationParams

        n = SimulationParams().mission.n_rovers
    return int(n)


def _has_precision(spec: StudySpec) -> bool:
    m = spec.base.get("mission") if isinstance(spec.base, dict) else None
    p = m.get("precision") if isinstance(m, dict) else None
    return isinstance(p, dict) and p.get("ci_halfwidth_rel") is not None


def _default_max_rovers() -> int:
    from ..params import SimulationParams

    return int(SimulationParams().mission.precision.max_rovers)


def _cost(params: dict) -> float | None:
    """Estimated rover-steps of one case (a ``mission.precision`` case at its rover cap, the most it
    can take); None when ``params`` are not simulator parameters."""
    from ..cost import estimate_cost
    from ..params import ParameterError, from_dict

    try:
        p = from_dict(params)
        if p.mission.precision.ci_halfwidth_rel is not None:
            p = from_dict({**params, "mission": {**params.get("mission", {}), "n_rovers": p.mission.precision.max_rovers}})
        return float(estimate_cost(p, threads=1).rover_steps)
    except (ParameterError, TypeError, ValueError, KeyError):
        return None


def _corner_costs(spec: StudySpec, n_rovers: int | None = None) -> list[float]:
    """Costs at the corners of the cost-relevant factors (mission.*, numerics.*): bounds of a range,
    every level; the costliest / cheapest evaluation lies at one of them (rover-steps grow with the
    swarm size and duration, fall with dt)."""
    rel = [f for f in spec.factors if f.name.startswith(("mission.", "numerics."))]
    choices = [list(f.levels) if f.levels is not None else [f._cast(f.range[0]), f._cast(f.range[1])] for f in rel]
    out = []
    for combo in itertools.islice(itertools.product(*choices), 256):
        p = case_parameters(spec, dict(zip([f.name for f in rel], combo)), _common_seed(spec))
        if n_rovers is not None:
            set_dotted(p, "mission.n_rovers", n_rovers)
            set_dotted(p, "mission.precision.ci_halfwidth_rel", None)
        c = _cost(p)
        if c is not None:
            out.append(c)
    return out


def _rovers_is_factor(spec: StudySpec) -> bool:
    return "mission.n_rovers" in spec.factor_names


def _reeval_rovers(spec: StudySpec) -> int:
    return int(spec.design.reevaluate_rovers or 4 * _base_n_rovers(spec))


def _replicates(spec: StudySpec) -> int:
    """m: evaluations per front point when re-evaluating by replicates (the original included)."""
    return max(2, round(_reeval_rovers(spec) / _base_n_rovers(spec)))


def max_evaluations(spec: StudySpec) -> int:
    """Upper bound on the evaluations of an optimize spec: search budget + ``reevaluate_max`` x (m - 1)
    re-evaluations (one each when they add rovers; m - 1 replicates otherwise)."""
    from .spec import MAX_CASES

    d = spec.design
    n = d.budget_cases
    if d.budget_rover_steps is not None:
        costs = _corner_costs(spec)
        by_cost = int(d.budget_rover_steps // min(costs)) if costs and min(costs) > 0 else MAX_CASES
        n = by_cost if n is None else min(n, by_cost)
    return int(min(n if n is not None else MAX_CASES, MAX_CASES)) + d.reevaluate_max * (_replicates(spec) - 1)


def cost_bound(spec: StudySpec) -> dict[str, float | int | None]:
    """What an optimize study can cost at most, for admission: ``cases`` (:func:`max_evaluations`) and
    ``rover_steps`` (search: the budget, or cases x the costliest evaluation; plus ``reevaluate_max``
    re-evaluations at ``reevaluate_rovers``); rover_steps None for non-simulator models."""
    d = spec.design
    costs = _corner_costs(spec)
    if not costs:
        return {"cases": max_evaluations(spec), "rover_steps": None}
    search = d.budget_rover_steps if d.budget_rover_steps is not None else d.budget_cases * max(costs)
    if d.budget_rover_steps is not None and d.budget_cases is not None:
        search = min(search, d.budget_cases * max(costs))
    more_rovers = max(_corner_costs(spec, _reeval_rovers(spec)) or [0.0]) if not _rovers_is_factor(spec) else 0.0
    replicates = (_replicates(spec) - 1) * max(costs)
    return {"cases": max_evaluations(spec),
            "rover_steps": float(search + d.reevaluate_max * max(more_rovers, replicates))}


# --------------------------------------------------------------------------- Pareto / hypervolume

def surely_dominates(a_mean, a_se, b_mean, b_se, z: float = Z95) -> bool:
    """A dominates B (objectives oriented to minimisation; intervals mean +/- z stderr) only where the
    intervals say so: A is better beyond the noise on at least one objective (upper(A) < lower(B)) and
    worse beyond the noise on none (no upper(B) < lower(A))."""
    a, sa, b, sb = (np.asarray(v, float) for v in (a_mean, a_se, b_mean, b_se))
    return bool(np.any(a + z * sa < b - z * sb) and not np.any(b + z * sb < a - z * sa))


def noisy_front(y: np.ndarray, se: np.ndarray, z: float = Z95) -> list[int]:
    """Rows of ``y`` (n, k; minimisation) that no other row surely dominates (:func:`surely_dominates`)."""
    y, se = np.asarray(y, float), np.asarray(se, float)
    if not len(y):
        return []
    hi, lo = y + z * se, y - z * se
    # better[a, b, k]: a is better than b beyond the noise on objective k
    better = hi[:, None, :] < lo[None, :, :]
    dom = better.any(axis=2) & ~better.transpose(1, 0, 2).any(axis=2)
    np.fill_diagonal(dom, False)
    return [int(b) for b in np.flatnonzero(~dom.any(axis=0))]


def _pareto(y: np.ndarray) -> list[int]:
    return noisy_front(y, np.zeros_like(y))


def hypervolume(points: np.ndarray, reference: np.ndarray) -> float:
    """Hypervolume dominated by ``points`` (n, k; minimisation) up to ``reference`` (exact)."""
    pts = np.asarray(points, float).reshape(-1, len(reference))
    ref = np.asarray(reference, float)
    pts = pts[np.all(pts < ref, axis=1) & np.all(np.isfinite(pts), axis=1)]
    if not len(pts):
        return 0.0
    pts = pts[_pareto(pts)]
    if pts.shape[1] == 1:
        return float(ref[0] - pts[:, 0].min())
    if pts.shape[1] == 2:
        pts = pts[np.argsort(pts[:, 0])]
        hv, prev = 0.0, ref[1]
        for x, yv in pts:
            if yv < prev:
                hv += (ref[0] - x) * (prev - yv)
                prev = yv
        return float(hv)
    from optuna._hypervolume import compute_hypervolume  # WFG, exact for k >= 3

    return float(compute_hypervolume(pts, ref, assume_pareto=True))


# --------------------------------------------------------------------------- samplers

def _nsga2_class():
    optuna = _optuna()

    class IndexedNSGAII(optuna.samplers.NSGAIISampler):
        """NSGA-II whose generations follow the evaluation index (trial ``i`` is in generation
        ``i // population``) and whose parent populations are recomputed from the trials (memoised
        on the completed trials they come from, never on arrival order): the sample is a function of
        the records, not of the order in which completions came in."""

        memo: dict = {}

        def get_trial_generation(self, study, trial):
            gen = trial.number // self._population_size
            if trial.system_attrs.get(self._get_generation_key()) is None:
                study._storage.set_trial_system_attr(trial._trial_id, self._get_generation_key(), gen)
            return gen

        def get_parent_population(self, study, generation):
            if generation == 0:
                return []
            trials = study._get_trials(deepcopy=False)
            pop = self._population_size
            parents: list = []
            key: tuple = ()
            for g in range(1, generation + 1):
                done = tuple(t.number for t in trials[(g - 1) * pop: g * pop]
                             if t.state == optuna.trial.TrialState.COMPLETE)
                key = (g, done, key)
                if key not in self.memo:
                    chosen = self._elite_population_selection_strategy(study, [trials[n] for n in done] + parents)
                    self.memo[key] = tuple(t.number for t in chosen)
                parents = [trials[n] for n in self.memo[key]]
            return parents

    return IndexedNSGAII


class Optimizer:
    """Ask/tell optimiser of an optimize study spec (see the module docstring).

    ``ask(n)`` hands out up to ``n`` candidates (fewer, or none, while the search budget is spent and
    evaluations are still in flight, or when :meth:`done`); ``tell(index, responses, stderr, failed)``
    records one evaluation (responses by response name or path; repeated tells of an index are ignored);
    :meth:`result` is JSON-able at any time."""

    def __init__(self, spec: StudySpec):
        if spec.design.type != "optimize":
            raise StudyError("design.type", f"an Optimizer needs an optimize design, not {spec.design.type}")
        optuna = _optuna()
        self.spec = spec
        d = spec.design
        self.objectives = list(d.objectives)
        self.constraints = list(d.constraints)
        self.algorithm = d.algorithm
        if self.algorithm == "auto":
            self.algorithm = "nsga2" if len(self.objectives) > 1 and (d.budget_cases or 0) > 300 else "tpe"
        self.seed = int(spec.seed)
        self.common_seed = _common_seed(spec)
        self.base_rovers = _base_n_rovers(spec)
        self.reeval_rovers = _reeval_rovers(spec)
        self.n_replicates = _replicates(spec)
        budget = d.budget_cases or 10**9
        self.population = max(10, min(50, budget // 100))  # small populations, more generations: measured on ZDT1/2
        self._dists = {}
        for f in spec.factors:
            if f.levels is not None:
                self._dists[f.name] = optuna.distributions.CategoricalDistribution(list(range(len(f.levels))))
            elif f.integer:
                self._dists[f.name] = optuna.distributions.IntDistribution(
                    math.ceil(f.range[0]), math.floor(f.range[1]), log=f.scale == "log")
            else:
                self._dists[f.name] = optuna.distributions.FloatDistribution(f.range[0], f.range[1],
                                                                             log=f.scale == "log")
        self._name = {}  # response path -> response name (tell accepts either)
        for r in spec.responses:
            self._name.setdefault(r.path, r.name)
        self._max_cost: float | None = None
        if d.budget_rover_steps is not None:
            costs = _corner_costs(spec)
            if not costs:
                raise StudyError("design.budget.rover_steps", "a rover-steps budget needs simulator parameters "
                                                              "(give a cases budget)")
            self._max_cost = max(costs)
        directions = ["maximize" if o.sense == "maximize" else "minimize" for o in self.objectives]
        self._study = optuna.create_study(directions=directions, sampler=optuna.samplers.RandomSampler(seed=0))
        self._evals: dict[int, dict] = {}
        self._next = 0  # next index to hand out
        self._nsga2_memo: dict = {}
        self._re_of: dict[int, list[dict]] = {}  # search index -> its re-evaluation records
        self._rep_cache: tuple[int, bool] = (-1, True)
        self._simulator: bool | None = None

    # ------------------------------------------------------------------ sampling
    def _constraints_func(self, trial) -> list[float]:
        return list(self._evals[trial.number]["g"])

    def _sampler(self, index: int):
        _optuna()  # imported with its logging quieted before the sampler is made
        seed = int(np.random.SeedSequence([self.seed, index]).generate_state(1)[0])
        cf = self._constraints_func if self.constraints else None
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # ExperimentalWarning (multivariate TPE, constraints)
            sampler = self._make_sampler(seed, cf)
        if hasattr(sampler, "infer_relative_search_space"):
            # the search space is the spec's factors, fixed: skip the per-ask scan over every trial
            space = {k: v for k, v in self._dists.items() if not v.single()}
            sampler.infer_relative_search_space = lambda study, trial: dict(space)
        return sampler

    def _make_sampler(self, seed: int, cf):
        optuna = _optuna()
        if self.algorithm == "tpe":
            budget = self.spec.design.budget_cases or 100
            return optuna.samplers.TPESampler(seed=seed, multivariate=True, constant_liar=True,
                                              constraints_func=cf, n_startup_trials=max(10, min(20, budget // 10)))
        if self.algorithm == "nsga2":
            sampler = _nsga2_class()(population_size=self.population, seed=seed, constraints_func=cf)
            sampler.memo = self._nsga2_memo  # parent populations, keyed by the completed trials
            return sampler
        if self.algorithm == "gp":
            return optuna.samplers.GPSampler(seed=seed, constraints_func=cf)
        return optuna.samplers.RandomSampler(seed=seed)

    def _factor_values(self, opt_params: Mapping[str, Any]) -> dict[str, Any]:
        out = {}
        for f in self.spec.factors:
            v = opt_params[f.name]
            out[f.name] = _jsonable(f.levels[int(v)]) if f.levels is not None else (int(v) if f.integer else float(v))
        return out

    def _opt_params(self, factors: Mapping[str, Any]) -> dict[str, Any]:
        out = {}
        for f in self.spec.factors:
            v = factors[f.name]
            if f.levels is not None:
                keys = [json.dumps(_jsonable(x)) for x in f.levels]
                out[f.name] = keys.index(json.dumps(_jsonable(v)))
            else:
                out[f.name] = int(v) if f.integer else float(v)
        return out

    @property
    def replicate(self) -> bool:
        """Re-evaluation by replicates at the same swarm size (True) or with more rovers (False): more
        rovers only when n_rovers is no factor and every objective and constraint is a per-rover
        response (it had a Monte Carlo interval in every succeeded search evaluation)."""
        if _rovers_is_factor(self.spec):
            return True
        ok = self._succeeded()
        if self._rep_cache[0] != len(ok):  # only changes while the search is still being told
            paths = [o.path for o in self.objectives] + [c.path for c in self.constraints]
            self._rep_cache = (len(ok), not ok or not all(self._lookup(self._evals[i]["stderr"], p) is not None
                                                          for i in ok for p in paths))
        return self._rep_cache[1]

    def _candidate(self, index: int, factors: dict, reevaluation_of: int | None = None, replicate: int = 0) -> Candidate:
        seed = self.common_seed + (replicate if reevaluation_of is not None and self.replicate else 0)
        params = case_parameters(self.spec, factors, seed)
        if reevaluation_of is not None and not self.replicate:
            if _has_precision(self.spec) and self.spec.design.reevaluate_rovers is None:
                # precision runs: half the target half-width (about 4 x the rovers), 4 x the rover cap
                prec = params["mission"]["precision"]
                prec["ci_halfwidth_rel"] = prec["ci_halfwidth_rel"] / 2
                prec["max_rovers"] = min(10_000_000, 4 * int(prec.get("max_rovers") or _default_max_rovers()))
            else:
                set_dotted(params, "mission.n_rovers", self.reeval_rovers)
                if _has_precision(self.spec):
                    set_dotted(params, "mission.precision.ci_halfwidth_rel", None)
        m = params.get("mission") if isinstance(params.get("mission"), dict) else {}
        n = int(m.get("n_rovers", self.base_rovers))
        if self._simulator is None:  # a simulator parameter set (a rover-steps cost) or a test-only model's
            self._simulator = _cost(case_parameters(self.spec, {}, seed)) is not None
        return Candidate(index=index, factors=dict(factors), params=params, n_rovers=n,
                         reevaluation_of=reevaluation_of, seed=seed,
                         rover_steps=_cost(params) if self._simulator else None)

    def _add(self, cand: Candidate) -> None:
        self._evals[cand.index] = {"cand": cand, "told": False, "failed": False, "responses": None, "stderr": None,
                                   "g": None, "rover_steps": cand.rover_steps}
        if cand.reevaluation_of is not None:
            self._re_of.setdefault(cand.reevaluation_of, []).append(self._evals[cand.index])
        self._next = max(self._next, cand.index + 1)

    # ------------------------------------------------------------------ budget
    def _search(self) -> list[dict]:
        return [e for i, e in sorted(self._evals.items()) if e["cand"].reevaluation_of is None]

    def _n_search(self) -> int:
        s = [i for i, e in self._evals.items() if e["cand"].reevaluation_of is None]
        return max(s) + 1 if s else 0

    def _committed_rover_steps(self) -> float:
        return float(sum(e["rover_steps"] or 0.0 for e in self._search()))

    def search_exhausted(self) -> bool:
        d = self.spec.design
        if any(e["cand"].reevaluation_of is not None for e in self._evals.values()):
            return True  # re-evaluation began: the search is over
        if d.budget_cases is not None and self._n_search() >= d.budget_cases:
            return True
        if d.budget_rover_steps is not None and self._committed_rover_steps() + self._max_cost > d.budget_rover_steps:
            return True
        return False

    def candidate(self, index: int) -> Candidate:
        """The candidate handed out as ``index`` (also after a replay)."""
        return self._evals[index]["cand"]

    def pending(self) -> list[int]:
        """Indices asked and not yet told."""
        return sorted(i for i, e in self._evals.items() if not e["told"])

    def ask(self, n: int = 1) -> list[Candidate]:
        out = []
        for _ in range(max(0, int(n))):
            c = self._ask_one()
            if c is None:
                break
            out.append(c)
        return out

    def _ask_one(self) -> Candidate | None:
        if not self.search_exhausted():
            index = self._next
            self._fill_gaps(index)
            self._study.sampler = self._sampler(index)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                trial = self._study.ask(self._dists)
            assert trial.number == index, (trial.number, index)
            cand = self._candidate(index, self._factor_values(trial.params))
            self._add(cand)
            return cand
        if any(not e["told"] and e["cand"].reevaluation_of is None for e in self._evals.values()):
            return None  # the front is not known until every search evaluation is in
        todo = self._reevaluations_needed()
        if not todo:
            return None
        i, j = todo[0]
        cand = self._candidate(self._next, dict(self._evals[i]["cand"].factors), reevaluation_of=i, replicate=j)
        self._add(cand)
        return cand

    def _fill_gaps(self, upto: int) -> None:
        """Indices lost from the history (asked, never recorded) become failed trials: trial numbers
        stay equal to evaluation indices."""
        optuna = _optuna()
        while len(self._study._get_trials(deepcopy=False)) < upto:
            self._study.add_trial(optuna.trial.create_trial(state=optuna.trial.TrialState.FAIL))

    # ------------------------------------------------------------------ tell
    def _lookup(self, d: Mapping[str, float] | None, path: str) -> float | None:
        if not d:
            return None
        v = d.get(self._name.get(path, path), d.get(path))
        return None if v is None else float(v)

    def tell(self, index: int, responses: Mapping[str, float] | None, stderr: Mapping[str, float] | None = None,
             failed: bool = False, rover_steps: float | None = None, n_rovers: int | None = None) -> None:
        """Record evaluation ``index``: responses (and Monte Carlo stderr) by response name or path;
        ``failed`` (or a missing / non-finite objective or constraint) records a failure;
        ``rover_steps``: the case's actual cost (default: the estimate); ``n_rovers``: the rovers it
        took (``mission.precision`` adds rovers; default: the candidate's)."""
        if index not in self._evals:
            raise KeyError(f"evaluation {index} was never asked")
        e = self._evals[index]
        if e["told"]:
            return  # at-least-once delivery: a repeated tell changes nothing
        resp = {k: (None if v is None else float(v)) for k, v in (responses or {}).items()}
        se = {k: float(v) for k, v in (stderr or {}).items() if v is not None and math.isfinite(float(v))}
        vals = [self._lookup(resp, o.path) for o in self.objectives]
        cvals = [self._lookup(resp, c.path) for c in self.constraints]
        bad = failed or any(v is None or not math.isfinite(v) for v in vals + cvals)
        e.update(told=True, failed=bool(bad), responses=resp, stderr=se)
        if rover_steps is not None:
            e["rover_steps"] = float(rover_steps)
        if n_rovers is not None:
            e["n_rovers"] = int(n_rovers)
        if e["cand"].reevaluation_of is not None:
            return
        optuna = _optuna()
        if bad:
            self._study.tell(index, state=optuna.trial.TrialState.FAIL)
            return
        e["g"] = [(v - c.value) if c.op == "<=" else (c.value - v) for v, c in zip(cvals, self.constraints)]
        if self.constraints:  # after_trial stores the constraint values on the trial (nothing else to do)
            self._study.sampler = self._sampler(index)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            self._study.tell(index, values=vals)

    # ------------------------------------------------------------------ replay
    @classmethod
    def replay(cls, spec: StudySpec, history: Sequence[Mapping[str, Any]]) -> "Optimizer":
        """The optimiser after the evaluation records ``history`` ({index, factors, n_rovers,
        reevaluation_of, responses, stderr, failed}; ``responses`` None and not failed: asked, still
        in flight), in any order: the same state as the optimiser that produced them."""
        optuna = _optuna()
        opt = cls(spec)
        recs = sorted(history, key=lambda r: int(r["index"]))
        if len({int(r["index"]) for r in recs}) != len(recs):
            raise ValueError("history lists an index twice")
        for r in recs:
            i = int(r["index"])
            factors = {k: _jsonable(v) for k, v in r["factors"].items()}
            re_of = r.get("reevaluation_of")
            j = len(opt._re_of.get(int(re_of), ())) + 1 if re_of is not None else 0  # replicate number: by order
            cand = opt._candidate(i, factors, None if re_of is None else int(re_of), j)
            opt._add(cand)
            told = r.get("responses") is not None or bool(r.get("failed"))
            if re_of is not None:
                if told:
                    opt.tell(i, r.get("responses"), r.get("stderr"), bool(r.get("failed")), r.get("rover_steps"))
                continue
            opt._fill_gaps(i)
            params = opt._opt_params(factors)
            sys_attrs: dict[str, Any] = {}
            if opt.algorithm == "nsga2":
                sys_attrs[_nsga2_class()._get_generation_key()] = i // opt.population
            state, values = optuna.trial.TrialState.RUNNING, None
            if told:
                e = opt._evals[i]
                # the same bookkeeping as tell(): responses, failure, constraint values
                resp = {k: (None if v is None else float(v)) for k, v in (r.get("responses") or {}).items()}
                se = {k: float(v) for k, v in (r.get("stderr") or {}).items()
                      if v is not None and math.isfinite(float(v))}
                vals = [opt._lookup(resp, o.path) for o in opt.objectives]
                cvals = [opt._lookup(resp, c.path) for c in opt.constraints]
                bad = bool(r.get("failed")) or any(v is None or not math.isfinite(v) for v in vals + cvals)
                e.update(told=True, failed=bad, responses=resp, stderr=se)
                if r.get("rover_steps") is not None:
                    e["rover_steps"] = float(r["rover_steps"])
                if bad:
                    state = optuna.trial.TrialState.FAIL
                else:
                    state, values = optuna.trial.TrialState.COMPLETE, vals
                    e["g"] = [(v - c.value) if c.op == "<=" else (c.value - v) for v, c in zip(cvals, opt.constraints)]
                    if opt.constraints and opt.algorithm != "random":  # what after_trial stores in tell()
                        sys_attrs["constraints"] = tuple(e["g"])
            frozen = optuna.trial.create_trial(state=state, params=params, distributions=opt._dists, values=values,
                                               system_attrs=sys_attrs)
            if state == optuna.trial.TrialState.RUNNING:
                opt._study._storage.create_new_trial(opt._study._study_id, template_trial=frozen)
            else:
                opt._study.add_trial(frozen)
        return opt

    def history(self) -> list[dict]:
        """The evaluation records (what :meth:`replay` takes)."""
        out = []
        for i, e in sorted(self._evals.items()):
            c = e["cand"]
            out.append({"index": i, "factors": c.factors, "n_rovers": c.n_rovers, "reevaluation_of": c.reevaluation_of,
                        "responses": e["responses"] if e["told"] else None, "stderr": e["stderr"] if e["told"] else None,
                        "failed": bool(e["failed"]), "rover_steps": e["rover_steps"]})
        return out

    # ------------------------------------------------------------------ analysis
    def _numbers(self, i: int) -> tuple[dict, dict, bool]:
        """(responses, stderr, reevaluated) reported for search evaluation ``i``: its re-evaluation's
        numbers (more rovers) or the mean over the original and its replicates."""
        e = self._evals[i]
        re = [x for x in self._re_of.get(i, ()) if x["told"] and not x["failed"]]
        if not re:
            return dict(e["responses"] or {}), dict(e["stderr"] or {}), False
        if not self.replicate:
            return dict(re[-1]["responses"]), dict(re[-1]["stderr"]), True
        runs = [e] + re
        resp, se = {}, {}
        for k in e["responses"] or {}:
            vals = [r["responses"].get(k) for r in runs if r["responses"].get(k) is not None]
            if not vals:
                continue
            m = len(vals)
            resp[k] = float(np.mean(vals))
            ss = [r["stderr"].get(k) for r in runs if r["responses"].get(k) is not None]
            if all(x is not None for x in ss):
                se[k] = math.sqrt(sum(x * x for x in ss)) / m
            elif m > 1:
                se[k] = float(np.std(vals, ddof=1) / math.sqrt(m))
        return resp, se, True

    def _oriented(self, resp: dict, se: dict) -> tuple[np.ndarray, np.ndarray]:
        y = np.array([self._lookup(resp, o.path) * (-1 if o.sense == "maximize" else 1) for o in self.objectives])
        s = np.array([self._lookup(se, o.path) or 0.0 for o in self.objectives])
        return y, s

    def _feasibility(self, resp: dict, se: dict) -> dict:
        feasible = surely = True
        violation = 0.0
        per = []
        for c in self.constraints:
            v = self._lookup(resp, c.path)
            s = self._lookup(se, c.path) or 0.0
            if v is None or not math.isfinite(v):
                feasible = surely = False
                violation = math.inf
                per.append({"constraint": str(c), "value": None, "feasible": False, "surely_feasible": False})
                continue
            g = (v - c.value) if c.op == "<=" else (c.value - v)
            g_hi = g + Z95 * s  # the interval's worst end
            ok, sure = g <= 0, g_hi <= 0
            feasible, surely = feasible and ok, surely and sure
            violation += max(0.0, g) / (abs(c.value) if c.value != 0 else 1.0)
            per.append({"constraint": str(c), "value": v, "feasible": ok, "surely_feasible": sure})
        return {"feasible": feasible, "surely_feasible": surely, "violation": violation, "constraints": per}

    def _succeeded(self) -> list[int]:
        return [i for i, e in sorted(self._evals.items())
                if e["cand"].reevaluation_of is None and e["told"] and not e["failed"]]

    def _front_indices(self) -> list[int]:
        seen, ids = set(), []
        for i in self._succeeded():  # identical candidates (same factors, same case): the first stands for all
            key = json.dumps(self._evals[i]["cand"].factors, sort_keys=True, default=str)
            if key not in seen and self._feasibility(*self._numbers(i)[:2])["feasible"]:
                seen.add(key)
                ids.append(i)
        if not ids:
            return []
        ys, ss = zip(*(self._oriented(*self._numbers(i)[:2]) for i in ids))
        return [ids[k] for k in noisy_front(np.array(ys), np.array(ss))]

    def _reevaluations_needed(self) -> list[tuple[int, int]]:
        """(search index, replicate number) still to ask: the front's points, at most ``reevaluate_max``
        of them, one re-evaluation each with more rovers or m - 1 replicates."""
        d = self.spec.design
        per_point = self.n_replicates - 1 if self.replicate else 1
        started = [i for i in self._re_of]
        todo = [(i, j) for i in started for j in range(len(self._re_of[i]) + 1, per_point + 1)]
        left = d.reevaluate_max - len(started)
        if left <= 0 or any(not x["told"] for i in started for x in self._re_of[i]):
            return todo  # new front points only once the started ones are in
        front = [i for i in self._front_indices() if i not in self._re_of]
        if not front:
            return todo
        # the mean-Pareto (classic) front first: those matter most when the cap cuts the list
        ys = np.array([self._oriented(*self._numbers(i)[:2])[0] for i in front])
        classic = {front[k] for k in _pareto(ys)}
        front.sort(key=lambda i: (i not in classic, i))
        return todo + [(i, j) for i in front[:left] for j in range(1, per_point + 1)]

    def done(self) -> bool:
        """Search budget spent, nothing in flight and the front re-evaluated."""
        return self.search_exhausted() and not self.pending() and not self._reevaluations_needed()

    def _reference(self) -> np.ndarray | None:
        """Hypervolume reference (oriented): each objective's ``reference``, else the worst feasible
        value over the search plus 10 % of its range."""
        ids = [i for i in self._succeeded() if self._feasibility(self._evals[i]["responses"], self._evals[i]["stderr"])["feasible"]]
        ys = np.array([self._oriented(self._evals[i]["responses"], {})[0] for i in ids]) if ids else None
        ref = []
        for k, o in enumerate(self.objectives):
            if o.reference is not None:
                ref.append(-o.reference if o.sense == "maximize" else o.reference)
            elif ys is None:
                return None
            else:
                lo, hi = float(ys[:, k].min()), float(ys[:, k].max())
                ref.append(hi + 0.1 * ((hi - lo) or abs(hi) or 1.0))
        return np.array(ref)

    def _entry(self, i: int) -> dict:
        resp, se, reev = self._numbers(i)
        c = self._evals[i]["cand"]
        iv = {}
        for o in self.objectives + self.constraints:
            v, s = self._lookup(resp, o.path), self._lookup(se, o.path) or 0.0
            iv[o.path] = None if v is None else [v - Z95 * s, v + Z95 * s]
        done = [x for x in self._re_of.get(i, ()) if x["told"] and not x["failed"]]
        n_rovers, evaluations = self._evals[i].get("n_rovers", c.n_rovers), 1 + len(done)
        if reev and not self.replicate:
            n_rovers, evaluations = done[-1].get("n_rovers", done[-1]["cand"].n_rovers), 1
        return {"index": i, "factors": c.factors, "responses": resp, "stderr": se, "intervals": iv,
                "reevaluated": reev, "n_rovers": n_rovers, "evaluations": evaluations, **{k: v for k, v in self._feasibility(resp, se).items()
                                                              if k != "constraints"}}

    def result(self) -> dict:
        """The ``optimization`` block (JSON-able): see the module docstring."""
        evals = []
        for i, e in sorted(self._evals.items()):
            c = e["cand"]
            row = {"index": i, "factors": c.factors, "responses": e["responses"] if e["told"] else None,
                   "stderr": e["stderr"] if e["told"] else None, "n_rovers": e.get("n_rovers", c.n_rovers),
                   "reevaluation_of": c.reevaluation_of, "seed": c.seed, "rover_steps": e["rover_steps"],
                   "status": "pending" if not e["told"] else "failed" if e["failed"] else "succeeded",
                   "feasible": None, "surely_feasible": None, "violation": None}
            if e["told"] and not e["failed"]:
                fz = self._feasibility(e["responses"], e["stderr"])
                row.update(feasible=fz["feasible"], surely_feasible=fz["surely_feasible"],
                           violation=fz["violation"] if math.isfinite(fz["violation"]) else None,
                           constraints=fz["constraints"])
            evals.append(row)
        succ = self._succeeded()
        feas = [i for i in succ if self._feasibility(*self._numbers(i)[:2])["feasible"]]
        front = [self._entry(i) for i in self._front_indices()]
        front.sort(key=lambda f: [self._oriented(f["responses"], {})[0][k] for k in range(len(self.objectives))])
        recommended = None
        if front:
            # among the re-evaluated points when there are any: their numbers are the ones to trust
            pool = [f for f in front if f["reevaluated"]] or front
            ys = np.array([self._oriented(f["responses"], {})[0] for f in pool])
            if len(self.objectives) == 1:
                k, why = int(np.argmin(ys[:, 0])), "best feasible"
            else:
                span = ys.max(axis=0) - ys.min(axis=0)
                z = (ys - ys.min(axis=0)) / np.where(span > 0, span, 1.0)
                k, why = int(np.argmin(np.sqrt((z ** 2).sum(axis=1)))), "knee of the front"
            recommended = {**pool[k], "why": why}
        elif succ:
            viol = [(self._feasibility(*self._numbers(i)[:2])["violation"], i) for i in succ]
            recommended = {**self._entry(min(viol)[1]), "why": "least infeasible"}
        ref = self._reference()
        conv, seen = [], []
        for i, e in sorted(self._evals.items()):
            if e["cand"].reevaluation_of is not None or not e["told"]:
                continue
            if not e["failed"] and self._feasibility(e["responses"], e["stderr"])["feasible"]:
                seen.append(self._oriented(e["responses"], {})[0])
                seen = [seen[k] for k in _pareto(np.array(seen))]  # only the front matters to best / HV
            best = hv = None
            if seen:
                arr = np.array(seen)
                if len(self.objectives) == 1:
                    o = self.objectives[0]
                    best = float(arr[:, 0].min() * (-1 if o.sense == "maximize" else 1))
                if ref is not None:
                    hv = hypervolume(arr, ref) if len(self.objectives) > 1 else None
            conv.append({"evaluations": i + 1, "best": best, "hypervolume": hv})
        d = self.spec.design
        re_ev = [e for e in self._evals.values() if e["cand"].reevaluation_of is not None]
        budget = {"cases": d.budget_cases, "rover_steps": d.budget_rover_steps,
                  "used_cases": sum(1 for e in self._search() if e["told"]),
                  "asked_cases": self._n_search(),
                  "used_rover_steps": self._committed_rover_steps(),
                  "reevaluations": len(re_ev), "reevaluation_rover_steps": float(sum(e["rover_steps"] or 0 for e in re_ev)),
                  "reevaluate_rovers": self.reeval_rovers,
                  "reevaluation": "replicates" if self.replicate else "more rovers",
                  "replicates": self.n_replicates if self.replicate else None,
                  "reevaluate_max": d.reevaluate_max, "search_exhausted": self.search_exhausted()}
        return {"objectives": [{**o.to_dict(), "name": self._name.get(o.path, o.path)} for o in self.objectives],
                "constraints": [{**c.to_dict(), "text": str(c)} for c in self.constraints],
                "algorithm": self.algorithm, "evaluations": evals, "feasible": feas, "front": front,
                "recommended": recommended, "convergence": conv,
                "reference_point": None if ref is None else [float(-r if o.sense == "maximize" else r)
                                                            for r, o in zip(ref, self.objectives)],
                "budget": budget, "seed": self.seed, "common_seed": self.common_seed, "done": self.done(),
                "dominance": "A dominates B only if A's 95 % interval (mean +/- 1.96 stderr) lies entirely on the "
                             "better side of B's on at least one objective and entirely on the worse side on none"}

    def study_result(self) -> dict:
        """:func:`~sim_core.studies.analysis.analyze`'s result over the evaluations (table, summary,
        effects, noise: CSV export and the usual printouts work) plus ``optimization``."""
        from .analysis import CaseOutcome, analyze
        from .design import DesignMatrix, salib_problem

        items = sorted(self._evals.items())
        design = DesignMatrix(cases=[e["cand"].factors for _, e in items], unit=None,
                              seeds=[e["cand"].seed for _, e in items], problem=salib_problem(self.spec))
        outcomes = []
        for _, e in items:
            if not e["told"]:
                outcomes.append(None)
            elif e["failed"]:
                outcomes.append(CaseOutcome(status="failed", error=e.get("error") or {"title": "Evaluation failed"},
                                            responses={k: v for k, v in (e["responses"] or {}).items() if v is not None},
                                            n_rovers=e.get("n_rovers", e["cand"].n_rovers)))
            else:
                outcomes.append(CaseOutcome(status="succeeded", responses={k: v for k, v in e["responses"].items()
                                                                           if v is not None},
                                            stderr=e["stderr"], n_rovers=e.get("n_rovers", e["cand"].n_rovers)))
        res = analyze(self.spec, design, outcomes)
        for row, (i, e) in zip(res["table"], items):
            row["case"] = i
            row["reevaluation_of"] = e["cand"].reevaluation_of
        res["failed_cases"] = [{"case": r["case"], "factors": r["factors"], "run_id": r["run_id"], "error": r["error"]}
                               for r in res["table"] if r["status"] == "failed"]
        res["optimization"] = self.result()
        return res


# --------------------------------------------------------------------------- in-process driver

def run_optimization(spec: StudySpec, model, out_dir: str | os.PathLike | None = None,
                     progress: Callable[[int, int], None] | None = None, *, plots: bool = True) -> dict:
    """Optimise in this process: keep ``design.batch`` candidates asked (told one at a time, oldest
    first, so later asks see earlier completions while others are in flight), evaluate each with
    ``model`` (:class:`~sim_core.studies.runner.Model`); identical parameter sets are evaluated once
    (the in-process run cache); write ``result.json``, ``table.csv`` and the plots to ``out_dir``."""
    from collections import deque

    from .runner import evaluate_case, write_outputs

    opt = Optimizer(spec)
    total = max_evaluations(spec)
    cache: dict[str, Any] = {}
    queue: deque = deque()
    n_done = 0
    while True:
        queue.extend(opt.ask(spec.design.batch - len(queue)))
        if not queue:
            break
        c = queue.popleft()
        key = json.dumps(c.params, sort_keys=True, default=str)
        if key not in cache:
            cache[key] = evaluate_case(spec, model, c.params)
        out = cache[key]
        ok = out.status == "succeeded"
        steps = out.result.get("rover_steps") if ok and isinstance(out.result, Mapping) else None
        opt.tell(c.index, out.responses if ok else None, out.stderr if ok else None, failed=not ok,
                 rover_steps=steps if isinstance(steps, (int, float)) else None, n_rovers=out.n_rovers)
        if not ok:
            opt._evals[c.index]["error"] = out.error
        n_done += 1
        if progress:
            progress(n_done, total)
    result = opt.study_result()
    if out_dir is not None:
        write_outputs(result, spec, out_dir, plots=plots)
    return result


def summary_lines(result: Mapping[str, Any]) -> list[str]:
    """The front and the recommendation as text lines (for ``tumbleweed study``)."""
    o = result.get("optimization") or result
    paths = [x["path"] for x in o["objectives"]]
    names = [x.get("name", x["path"]) for x in o["objectives"]]
    lines = [f"optimization ({o['algorithm']}): {o['budget']['used_cases']} evaluations, "
             f"{o['budget']['reevaluations']} re-evaluations, {len(o['feasible'])} feasible, "
             f"{len(o['front'])} on the front"]
    for f in o["front"]:
        vals = ", ".join(f"{n} {f['responses'].get(n, float('nan')):.4g} [{f['intervals'][p][0]:.4g}, "
                         f"{f['intervals'][p][1]:.4g}]" for p, n in zip(paths, names) if f["intervals"].get(p))
        lines.append(f"  front #{f['index']} {json.dumps(f['factors'])}: {vals}"
                     + (" (re-evaluated)" if f.get("reevaluated") else ""))
    r = o.get("recommended")
    if r:
        lines.append(f"  recommended ({r['why']}): #{r['index']} {json.dumps(r['factors'])}")
    return lines

"""examples/studies/: one spec per design type, each run through the real in-process study runner
(sim_core.studies.run_study with LocalSimulationModel: the kernel, no service), and one through the
documented command ``tumbleweed study SPEC --local --out DIR``."""

from __future__ import annotations

import csv
import itertools
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from sim_core.studies import DESIGNS, LocalSimulationModel, parse_spec, run_study

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples" / "studies"

#: cases each example must produce, counted by hand from its file (not by sim_core.studies.n_cases)
EXPECTED_CASES = {
    "full_factorial": 3 * 2,  # radius 3 levels x mass 2 levels
    "latin_hypercube": 8,  # samples
    "sobol": 16 * (2 + 2),  # N (D + 2)
    "morris": 4 * (3 + 1),  # r (D + 1)
    "monte_carlo": 6,  # samples
    "list": 3,  # the listed cases
}


#: the optimisation examples (design type optimize): file -> (search budget, factors)
OPTIMIZE_EXAMPLES = {"optimize_sizing": (24, ["rover.radius_m", "rover.mass_kg", "mission.n_rovers"]),
                     "optimize_landing": (24, ["mission.spawn.lat_deg", "mission.spawn.lon_deg"])}


def test_one_example_per_design_type():
    stems = sorted(p.stem for p in EXAMPLES.glob("*.yaml"))
    assert sorted(set(stems) - set(OPTIMIZE_EXAMPLES)) == sorted(set(DESIGNS) - {"optimize"}) == sorted(EXPECTED_CASES)
    assert set(OPTIMIZE_EXAMPLES) <= set(stems)
    for p in EXAMPLES.glob("*.yaml"):
        text = p.read_text()
        assert text.startswith("#") and f"tumbleweed study examples/studies/{p.name} --local" in text, p.name
        kind = "optimize" if p.stem in OPTIMIZE_EXAMPLES else p.stem
        assert yaml.safe_load(text)["design"]["type"] == kind  # the file is named after its design


@pytest.fixture(scope="module")
def results():
    out = {}
    for name in EXPECTED_CASES:
        raw = yaml.safe_load((EXAMPLES / f"{name}.yaml").read_text())
        spec = parse_spec(raw)  # strict: real parameter names, values within their bounds
        out[name] = (raw, spec, run_study(spec, LocalSimulationModel(metrics=spec.needs_metrics)))
    return out


@pytest.mark.parametrize("name", sorted(EXPECTED_CASES))
def test_example_runs_with_the_cases_it_should(results, name):
    raw, spec, res = results[name]
    assert res["n_cases"] == len(res["table"]) == EXPECTED_CASES[name]
    assert res["n_succeeded"] == EXPECTED_CASES[name] and res["failed_cases"] == []
    for row in res["table"]:
        assert set(row["factors"]) == set(spec.factor_names)
        for r in spec.responses:
            v = row["responses"][r.name]
            assert v is not None and math.isfinite(v), (name, row)
    # each case really is a simulation of the base swarm: 4 rovers
    assert {row["n_rovers"] for row in res["table"]} == {raw["base"]["mission"]["n_rovers"]}


def test_full_factorial_is_every_combination(results):
    _raw, _spec, res = results["full_factorial"]
    got = [(r["factors"]["rover.radius_m"], r["factors"]["rover.mass_kg"]) for r in res["table"]]
    assert got == list(itertools.product([2.0, 2.5, 3.0], [15, 25]))
    # physics sanity across the grid: a lighter sphere rolls further (same radius, same seed)
    by = {k: r["responses"]["distance_km"] for k, r in zip(got, res["table"])}
    assert all(by[(rad, 15)] > by[(rad, 25)] for rad in (2.0, 2.5, 3.0))


def test_latin_hypercube_strata_and_metrics_response(results):
    _raw, _spec, res = results["latin_hypercube"]
    n = EXPECTED_CASES["latin_hypercube"]
    cd = np.array([r["factors"]["rover.drag_coefficient"] for r in res["table"]])
    # one case in each of the n equal strata of the (linear) range [1.0, 1.6]
    assert sorted(np.floor((cd - 1.0) / 0.6 * n).astype(int)) == list(range(n))
    cov = [r["responses"]["coverage"] for r in res["table"]]
    assert all(0 < c < 1 for c in cov)  # a metrics.* response: the mission metrics were computed


def test_sobol_and_morris_examples_carry_their_indices(results):
    _raw, _spec, sob = results["sobol"]
    block = sob["sobol"]["distance_km"]
    assert block["N"] == 16 and block["factors"] == ["rover.radius_m", "rover.mass_kg"] and "error" not in block
    # N = 16 is too few, as the file's comment says: the result says so and names a larger N
    assert sob["warnings"] and all(w["suggested_samples"] > 16 for w in sob["warnings"])
    _raw, _spec, mor = results["morris"]
    m = mor["morris"]["distance_km"]
    assert m["trajectories"] == 4 and len(m["mu_star"]) == 3 and all(v is not None and v > 0 for v in m["mu_star"])


def test_list_and_monte_carlo_cases(results):
    raw, _spec, res = results["list"]
    assert [r["factors"] for r in res["table"]] == raw["design"]["cases"]  # exactly the listed cases, in order
    _raw, _spec, mc = results["monte_carlo"]
    ls = [r["factors"]["mission.start.ls_deg"] for r in mc["table"]]
    assert all(0 <= v <= 360 for v in ls) and len(set(ls)) == len(ls)
    assert len({r["seed"] for r in mc["table"]}) == len(ls)  # case_seeds: per_case


def test_documented_local_command(tmp_path):
    out = tmp_path / "study-ff"
    proc = subprocess.run([sys.executable, "-m", "sim_core.cli", "study", str(EXAMPLES / "full_factorial.yaml"),
                           "--local", "--out", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert "6 cases: 6 succeeded, 0 failed" in proc.stdout
    with open(out / "table.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 6 and {r["status"] for r in rows} == {"succeeded"}
    assert (out / "result.json").is_file()


@pytest.mark.parametrize("name", sorted(OPTIMIZE_EXAMPLES))
def test_optimize_example_runs_as_written(tmp_path, name):
    """Each optimisation example through the documented command: every search evaluation succeeds, the
    front is reported with intervals, its points re-evaluated, a recommendation made, the plots written."""
    import json

    budget, factors = OPTIMIZE_EXAMPLES[name]
    out = tmp_path / name
    proc = subprocess.run([sys.executable, "-m", "sim_core.cli", "study", str(EXAMPLES / f"{name}.yaml"),
                           "--local", "--out", str(out)], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert proc.returncode == 0, proc.stderr
    res = json.loads((out / "result.json").read_text())
    o = res["optimization"]
    raw = yaml.safe_load((EXAMPLES / f"{name}.yaml").read_text())
    assert o["budget"]["used_cases"] == budget and o["budget"]["search_exhausted"] and o["done"]
    search = [e for e in o["evaluations"] if e["reevaluation_of"] is None]
    assert len(search) == budget and all(e["status"] == "succeeded" for e in search)
    assert all(set(e["factors"]) == set(factors) for e in o["evaluations"])
    assert o["front"] and o["budget"]["reevaluations"] >= 1 and any(f["reevaluated"] for f in o["front"])
    for f in o["front"]:
        for obj in raw["design"]["objectives"]:
            lo, hi = f["intervals"][obj["path"]]
            assert lo <= f["responses"][obj["path"]] <= hi
    assert o["recommended"]["why"] == "knee of the front" and o["recommended"]["reevaluated"]
    # swarm-extensive responses (coverage area): re-evaluated by replicates at the same swarm size
    assert o["budget"]["reevaluation"] == "replicates"
    reev = [e for e in o["evaluations"] if e["reevaluation_of"] is not None]
    assert all(e["n_rovers"] == o["evaluations"][e["reevaluation_of"]]["n_rovers"] for e in reev)
    assert len({e["seed"] for e in reev}) >= 2 and all(e["seed"] != search[0]["seed"] for e in reev)
    with open(out / "table.csv") as fh:
        assert len(list(csv.DictReader(fh))) == len(o["evaluations"])
    for png in ("pareto.png", "convergence.png", "scatter.png"):
        assert (out / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

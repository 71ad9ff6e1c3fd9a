"""Sobol'/Morris results flag indices their sample cannot resolve and name the sample size to try.

Real SALib analyses through the study runner (sim_core.studies.run_study) on analytic models:
a small base N gives out-of-range or loosely bounded indices and warnings; a large N gives
the analytic indices and no warning; the suggested N really resolves the indices.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_core.studies import FunctionModel, parse_spec, run_study
from sim_core.studies.analysis import (MORRIS_RESOLVED_REL, SOBOL_RANGE_TOL, SOBOL_RESOLVED_CONF, morris_warnings,
                                       sobol_warnings)

PI = math.pi


def ishigami(x1, x2, x3, a=7.0, b=0.1):
    return math.sin(x1) + a * math.sin(x2) ** 2 + b * x3 ** 4 * math.sin(x1)


def linear(x1, x2):
    return 1.0 * x1 + 2.0 * x2  # uniform inputs on [0, 1]: S1 = ST = a^2 / (a^2 + b^2) = 0.2, 0.8


def _study(fn, names, lo, hi, design, seed):
    spec = parse_spec({"factors": [{"name": n, "range": [lo, hi]} for n in names], "design": design,
                       "responses": ["y"], "seed": seed}, validate_parameters=False)
    return run_study(spec, FunctionModel(fn, names))


def _violates(block, key, i) -> bool:
    """The rule, restated from the numbers: outside [0, 1] (with tolerance), or an interval wider than the
    index that is also wider than +/- SOBOL_RESOLVED_CONF."""
    s, c = block[key][i], block[f"{key}_conf"][i]
    return (s < -SOBOL_RANGE_TOL or s > 1 + SOBOL_RANGE_TOL) or (c > abs(s) / 2 and c > SOBOL_RESOLVED_CONF)


def test_small_sobol_sample_flags_an_out_of_range_index():
    res = _study(ishigami, ["x1", "x2", "x3"], -PI, PI, {"type": "sobol", "samples": 16}, seed=1)
    block = res["sobol"]["y"]
    # this seed's S1 of x3 (truly 0) comes out at about -0.15: impossible for a variance fraction
    assert block["S1"][2] < -0.1
    out = [w for w in block["warnings"] if w["problem"] == "out_of_range"]
    assert [(w["index"], w["factor"]) for w in out] == [("S1", "x3")]
    w = out[0]
    lo, hi = block["S1_interval"][2]
    assert w["message"] == (f"y: S1 of x3 = {block['S1'][2]:.3g} [{lo:.3g}, {hi:.3g}] lies outside [0, 1]: N=16 base "
                            f"samples is too few; try samples >= {w['suggested_samples']} "
                            f"({w['suggested_samples'] * 5} cases) for intervals of about +/- 0.05")
    # the suggestion is a Saltelli base size (power of 2) that shrinks conf ~ 1/sqrt(N) to ~0.05
    n2 = w["suggested_samples"]
    assert n2 & (n2 - 1) == 0 and n2 >= 16 * (block["S1_conf"][2] / SOBOL_RESOLVED_CONF) ** 2 > 32
    # exactly the indices that break the rule are flagged, each once
    flagged = {(w["index"], w["factor"]) for w in block["warnings"]}
    expect = {(k, f) for k in ("S1", "ST") for i, f in enumerate(block["factors"]) if _violates(block, k, i)}
    assert flagged == expect and len(block["warnings"]) == len(flagged)
    assert res["warnings"] == block["warnings"]  # the result carries them for the API / CLI / dashboard


def test_wide_interval_is_flagged_and_the_suggested_n_resolves_it():
    small = _study(linear, ["x1", "x2"], 0, 1, {"type": "sobol", "samples": 16}, seed=0)
    warn = small["warnings"]
    assert warn and all(w["problem"] == "wide_interval" for w in warn)
    assert all("interval wider than the index" in w["message"] and "N=16 base samples is too few" in w["message"]
               for w in warn)
    # follow the advice: at the largest suggested N the indices are resolved and nothing is flagged
    n2 = max(w["suggested_samples"] for w in warn)
    assert n2 <= 4096  # (keeps the test quick; the projection is N (conf / 0.05)^2)
    big = _study(linear, ["x1", "x2"], 0, 1, {"type": "sobol", "samples": n2}, seed=0)
    assert big["warnings"] == []
    block = big["sobol"]["y"]
    assert max(block["S1_conf"] + block["ST_conf"]) < 2 * SOBOL_RESOLVED_CONF  # the projection was honest
    np.testing.assert_allclose(block["S1"], [0.2, 0.8], atol=0.05)


def test_large_n_linear_model_matches_analytic_indices_without_warnings():
    res = _study(linear, ["x1", "x2"], 0, 1, {"type": "sobol", "samples": 4096}, seed=2)
    block = res["sobol"]["y"]
    np.testing.assert_allclose(block["S1"], [0.2, 0.8], atol=0.02)
    np.testing.assert_allclose(block["ST"], [0.2, 0.8], atol=0.02)  # additive: no interactions
    assert block["warnings"] == [] and res["warnings"] == []


def test_large_n_ishigami_negligible_factor_is_not_flagged():
    # S1 of x3 is exactly 0: its estimate straddles 0 with an interval "wider than the index", but
    # +/- 0.03 resolves it (negligible), so no false alarm
    res = _study(ishigami, ["x1", "x2", "x3"], -PI, PI, {"type": "sobol", "samples": 4096}, seed=0)
    block = res["sobol"]["y"]
    np.testing.assert_allclose(block["S1"], [0.3139, 0.4424, 0.0], atol=0.03)
    np.testing.assert_allclose(block["ST"], [0.5576, 0.4424, 0.2437], atol=0.03)
    assert abs(block["S1"][2]) < block["S1_conf"][2] < SOBOL_RESOLVED_CONF
    assert res["warnings"] == []


def test_morris_small_r_flagged_large_r_clean():
    small = _study(ishigami, ["x1", "x2", "x3"], -PI, PI, {"type": "morris", "samples": 4}, seed=0)
    block = small["morris"]["y"]
    flagged = {w["factor"] for w in small["warnings"]}
    # x1 and x3 scatter (sin(x1) and the x1-x3 interaction); x2's elementary effects are all equal
    assert flagged == {"x1", "x3"}
    for w in small["warnings"]:
        i = block["factors"].index(w["factor"])
        assert block["mu_star_conf"][i] > block["mu_star"][i] / 2
        assert w["suggested_samples"] > 4 and f"try samples >= {w['suggested_samples']}" in w["message"]
        assert w["message"].startswith(f"y: mu* of {w['factor']} = ") and "4 trajectories are too few" in w["message"]
    r2 = max(w["suggested_samples"] for w in small["warnings"])
    big = _study(ishigami, ["x1", "x2", "x3"], -PI, PI, {"type": "morris", "samples": r2}, seed=0)
    assert big["warnings"] == []  # the suggested number of trajectories resolves every mu*


def test_morris_linear_model_exact_and_clean():
    res = _study(linear, ["x1", "x2"], 0, 1, {"type": "morris", "samples": 4}, seed=3)
    np.testing.assert_allclose(res["morris"]["y"]["mu_star"], [1.0, 2.0], atol=1e-9)  # every effect = its slope
    assert res["warnings"] == []  # conf = 0: even 4 trajectories resolve a linear model


@pytest.mark.parametrize("s, conf, problem", [
    (1.0 + SOBOL_RANGE_TOL / 2, 0.01, None),  # estimator noise at the boundary: tolerated
    (1.0 + 2 * SOBOL_RANGE_TOL, 0.01, "out_of_range"),
    (-2 * SOBOL_RANGE_TOL, 0.01, "out_of_range"),
    (0.10, 0.06, "wide_interval"),  # interval [0.04, 0.16] wider than 0.10 and than +/- 0.05
    (0.01, 0.04, None),  # wider than the index, but +/- 0.04 resolves it: negligible
    (0.50, 0.20, None),  # [0.3, 0.7]: narrower than the index
    (None, None, "undefined"),
])
def test_sobol_rule_boundaries(s, conf, problem):
    block = {"factors": ["a"], "N": 64, "conf_level": 0.95, "S1": [s], "S1_conf": [conf], "ST": [0.5], "ST_conf": [0.01]}
    got = [w["problem"] for w in sobol_warnings("y", block, 1) if w["index"] == "S1"]
    assert got == ([problem] if problem else [])


def test_morris_rule_ignores_negligible_factors():
    block = {"factors": ["big", "tiny"], "trajectories": 10, "mu_star": [10.0, 0.1], "mu_star_conf": [1.0, 0.3]}
    # tiny's interval is wider than its mu*, but its half-width is below 5 % of the largest mu*
    assert 0.3 < MORRIS_RESOLVED_REL * 10.0
    assert morris_warnings("y", block, 2) == []
    block["mu_star_conf"] = [9.0, 0.3]
    (w,) = morris_warnings("y", block, 2)
    # r (conf / (mu* / 2))^2 trajectories shrink the half-width to mu* / 2
    assert w["factor"] == "big" and w["suggested_samples"] == math.ceil(10 * (9.0 / 5.0) ** 2) == 33
    block["mu_star_conf"] = [5.5, 0.3]
    assert morris_warnings("y", block, 2)[0]["suggested_samples"] == 20  # flagged: at least twice the trajectories

"""mission.precision: rovers are added in batches until the 95 % interval is that narrow, and the
result is the fixed-size run of the final rover count (rover streams do not depend on batching)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_core.metrics import swarm_statistics
from sim_core.montecarlo import simulate
from sim_core.params import ParameterError, from_dict
from sim_core.precision import simulate_to_precision, with_n_rovers

# short rovers on the real Mars environment; exponential lifetimes without duration_sols make the
# shared time axis grow with the rover count (the padding path)
BASE = {"mission": {"n_rovers": 6, "lifetime": {"model": "exponential", "mean_sols": 0.3}},
        "numerics": {"dt_s": 60.0}, "metrics": {"enabled": False}, "seed": 11}


def _params(**prec):
    return from_dict({**BASE, "mission": {**BASE["mission"], "precision": prec}})


def test_interval_reaches_the_target_and_equals_a_fixed_run():
    params = _params(response="distance_km", ci_halfwidth_rel=0.35, max_rovers=400)
    res, rep = simulate_to_precision(params)
    assert rep.reached and len(rep.batches) >= 2 and rep.batches[0] == 6 and rep.n_rovers == rep.batches[-1]
    # the interval really is that narrow, computed independently from the per-rover distances
    d = res.distance_m / 1e3
    half = 1.96 * np.std(d, ddof=1) / math.sqrt(d.size)
    assert d.size == rep.n_rovers and half / abs(d.mean()) <= 0.35
    assert math.isclose(rep.halfwidth, half, rel_tol=1e-12) and rep.achieved_rel <= rep.target_rel
    # the batch before the last one was not yet precise enough (it did not overshoot blindly)
    prev = d[: rep.batches[-2]]
    assert 1.96 * np.std(prev, ddof=1) / math.sqrt(prev.size) / abs(prev.mean()) > 0.35
    # identical to one fixed-size run of the final rover count: per-rover arrays, tracks, statistics
    fixed = simulate(with_n_rovers(params, rep.n_rovers))
    assert res.params == fixed.params and res.params.mission.n_rovers == rep.n_rovers
    for k in ("rover_index", "lat0_deg", "lifetime_s", "lat_deg", "lon_deg", "distance_m", "max_speed_ms"):
        np.testing.assert_array_equal(getattr(res, k), getattr(fixed, k), err_msg=k)
    np.testing.assert_array_equal(res.time_s, fixed.time_s)
    np.testing.assert_array_equal(res.track_lat_deg, fixed.track_lat_deg)
    np.testing.assert_array_equal(res.track_lon_deg, fixed.track_lon_deg)
    assert swarm_statistics(res) == swarm_statistics(fixed)


def test_cap_is_reported_and_off_means_one_batch():
    res, rep = simulate_to_precision(_params(ci_halfwidth_rel=0.001, max_rovers=20))
    assert not rep.reached and rep.n_rovers == 20 and res.distance_m.size == 20 and rep.achieved_rel > 0.001
    res, rep = simulate_to_precision(_params())
    assert rep.batches == (6,) and rep.reached and res.distance_m.size == 6
    with pytest.raises(ParameterError) as e:
        simulate_to_precision(_params(ci_halfwidth_rel=0.1, max_rovers=3))
    assert e.value.field == "mission.precision.max_rovers"
    with pytest.raises(ParameterError) as e:
        _params(ci_halfwidth_rel=0.0)
    assert e.value.field == "mission.precision.ci_halfwidth_rel"


def test_precision_step_is_the_rule_simulate_to_precision_applies():
    """The one copy of the batching rule (the chunked service calls it too): stop when the target is
    met, at max_rovers or with the target off; else the count the spread predicts, within bounds."""
    from sim_core.params import Precision
    from sim_core.precision import precision_step

    rng = np.random.default_rng(3)
    x = rng.exponential(1.0, 10)
    mean, half, _, want = precision_step(x, Precision(ci_halfwidth_rel=rel_of(x) * 0.5, max_rovers=1000), 10)
    assert (mean, half) == (float(np.mean(x)), 1.96 * float(np.std(x, ddof=1)) / math.sqrt(10))
    assert want == min(40, math.ceil(10 * 4 * 1.1))  # (rel/target)^2 = 4, +10 %, at most 4x
    assert precision_step(x, Precision(ci_halfwidth_rel=rel_of(x), max_rovers=1000), 10)[3] is None  # met
    assert precision_step(x, Precision(ci_halfwidth_rel=0.01, max_rovers=10), 10)[3] is None  # at the cap
    assert precision_step(x, Precision(ci_halfwidth_rel=0.01, max_rovers=25), 10)[3] == 25  # up to the cap
    assert precision_step(x, Precision(ci_halfwidth_rel=rel_of(x) / 1.01, max_rovers=1000), 10)[3] == 20  # >= n + first
    assert precision_step(x, Precision(), 10)[3] is None  # target off: one batch
    # the batches of a precision run are exactly the rule applied to the rovers so far
    params = _params(response="distance_km", ci_halfwidth_rel=0.35, max_rovers=400)
    res, rep = simulate_to_precision(params)
    d = res.distance_m / 1e3
    for a, b in zip(rep.batches, rep.batches[1:]):
        assert precision_step(d[:a], params.mission.precision, 6)[3] == b
    assert precision_step(d, params.mission.precision, 6)[3] is None


def rel_of(x: np.ndarray) -> float:
    return 1.96 * float(np.std(x, ddof=1)) / math.sqrt(x.size) / abs(float(np.mean(x)))

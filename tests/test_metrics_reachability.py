"""Reachability: Wilson interval known values, exact first-arrival times between samples,
misses, the antimeridian, spawning inside, fraction with interval."""

import math

import numpy as np
import pytest

from sim_core.constants import SOL_S
from sim_core.metrics.config import ReachabilityConfig
from sim_core.metrics.mission import synthetic_result
from sim_core.metrics.reachability import first_arrival, quantile_ci, reachability_metrics, wilson_interval

R_KM = 3389.5


def test_wilson_known_values():
    z2 = 1.959963984540054**2
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0 and hi == pytest.approx(z2 / (10 + z2))  # 0.2775
    assert hi == pytest.approx(0.2775, abs=1e-4)
    lo, hi = wilson_interval(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=1e-4)
    lo, hi = wilson_interval(10, 10)
    assert lo == pytest.approx(10 / (10 + z2)) and hi == pytest.approx(1.0)
    lo, hi = wilson_interval(np.array([1, 50]), np.array([100, 100]))
    assert lo == pytest.approx([0.0018, 0.4038], abs=1e-4) and hi == pytest.approx([0.0545, 0.5962], abs=1e-4)
    assert all(math.isnan(x) for x in wilson_interval(0, 0))


def test_quantile_ci_brackets_the_median():
    x = np.arange(1.0, 101.0)
    lo, hi = quantile_ci(x, 0.5)
    assert lo <= 50.5 <= hi and (lo, hi) == (40.0, 61.0)  # binomial ranks 40 and 61 for n = 100
    assert all(math.isnan(v) for v in quantile_ci(np.arange(3.0), 0.5))  # too few for 95 %


def _equator_track(lon0, lon1, n, dt=600.0, lat=0.0):
    return np.arange(n) * dt, np.full(n, lat), np.linspace(lon0, lon1, n)


def test_first_arrival_is_interpolated_between_samples():
    t, lat, lon = _equator_track(0.0, 10.0, 21)  # samples 0.5 deg = 29.6 km apart
    r = synthetic_result(t, lat, lon)
    rad = 10.0
    ta, dmin = first_arrival(r, 0.0, 5.2, rad)
    lon_entry = 5.2 - math.degrees(rad / R_KM)
    expected = lon_entry / 10.0 * t[-1]
    assert ta[0] == pytest.approx(expected, abs=1.0)  # within a second of a 600 s step
    assert dmin[0] == pytest.approx(0.0, abs=1e-3)


def test_miss_reports_closest_approach_and_antimeridian():
    t, lat, lon = _equator_track(175.0, 185.0, 41, lat=0.0)
    lon = np.mod(lon + 180, 360) - 180  # stored as -180..180
    r = synthetic_result(t, lat, lon)
    off = math.degrees(20.0 / R_KM)
    ta, dmin = first_arrival(r, off, 180.0, 10.0)
    assert np.isnan(ta[0]) and dmin[0] == pytest.approx(20.0, rel=1e-4)
    ta, _ = first_arrival(r, off, 180.0, 25.0)
    expected_lon = 180.0 - math.degrees(math.acos(math.cos(25 / R_KM) / math.cos(20 / R_KM)))
    assert ta[0] == pytest.approx((expected_lon - 175.0) / 10.0 * t[-1], abs=2.0)


def test_fraction_reached_with_interval_and_cdf():
    n = 60
    t = np.arange(n) * 600.0
    lat = np.zeros((4, n))
    lon = np.stack([np.linspace(0, 2, n), np.linspace(0, 1, n), np.linspace(0, 3, n), np.full(n, 30.0)])
    lat[1, 40:] = np.nan  # dies before arriving
    r = synthetic_result(t, lat, lon)
    out = reachability_metrics(r, ReachabilityConfig(targets=((0.0, 0.9, 1.0), (0.0, 30.0, 5.0)), cdf_step_sols=0.1))
    a, b = out["targets"]
    assert b["n_reached"] == 1 and b["first_arrival_sols"]["max"] == 0.0  # spawned inside
    assert a["n_reached"] == 2  # rover 1 dies at lon ~0.66 deg
    assert a["fraction"] == 0.5
    assert (a["fraction_ci95_low"], a["fraction_ci95_high"]) == pytest.approx(wilson_interval(2, 4))
    cdf = np.array(a["cdf"]["fraction"])
    assert np.all(np.diff(cdf) >= 0) and cdf[-1] == 0.5 and cdf[0] == 0.0
    # rover 2 (3 deg over 59 steps) arrives first at (0.9 - 1/R) / 3 of the run
    first = (0.9 - math.degrees(1.0 / R_KM)) / 3.0 * t[-1] / SOL_S
    assert a["first_arrival_sols"]["min"] == pytest.approx(first, abs=1e-4)

"""Tests of sim_core.marstime against published values.

Sources
-------
[M24] NASA GISS, "Mars24 Sunclock: Algorithm and Worked Examples",
      https://www.giss.nasa.gov/tools/mars24/help/algorithm.html
      Example A: 2000-01-06 00:00:00 UTC; example B: 2004-01-03 13:46:31 UTC
      at 184.702 deg W (= 175.298 deg E).
[P15] Piqueux et al. (2015), Icarus 251, 332-338, table of Mars Year start
      dates (Clancy et al. 2000 convention: MY 1 began 1955-04-11).
[IAU] J2000.0 = 2000-01-01 12:00:00 TT = 11:58:55.816 UTC (TT - UTC = 64.184 s).
[IERS] Bulletin C 52: leap second at 2016-12-31 23:59:60 UTC, TAI - UTC = 37 s.
"""

from __future__ import annotations

from datetime import datetime, timedelta, timezone

import numpy as np
import pytest

from sim_core import marstime as mt

SEC_H = 1.0 / 3600.0  # one second [h]
SEC_D = 1.0 / 86400.0  # one second [d]


def hms(h: int, m: int, s: float) -> float:
    return h + m / 60.0 + s / 3600.0


def circ_diff(a: float, b: float, period: float) -> float:
    """Smallest signed difference a - b on a circle of the given period."""
    return (a - b + 0.5 * period) % period - 0.5 * period


# --- UTC -> TT --------------------------------------------------------------

def test_j2000_epoch_in_utc() -> None:  # [IAU]
    d = mt.utc_to_j2000_tt_days(datetime(2000, 1, 1, 11, 58, 55, 816000))
    assert abs(d) < 1e-3 * SEC_D


def test_aware_datetime_and_leap_second() -> None:  # [IERS]
    naive = mt.utc_to_j2000_tt_days(datetime(2020, 1, 1))
    aware = mt.utc_to_j2000_tt_days(datetime(2020, 1, 1, 2, tzinfo=timezone(timedelta(hours=2))))
    assert naive == aware
    before = mt.utc_to_j2000_tt_days(datetime(2016, 12, 31, 23, 59, 59))
    after = mt.utc_to_j2000_tt_days(datetime(2017, 1, 1))
    assert (after - before) / SEC_D == pytest.approx(2.0, abs=1e-4)  # 23:59:60 inserted
    # TT - UTC = 32.184 + 37 s after 2017.
    jd_ut = 2440587.5 + datetime(2020, 1, 1, tzinfo=timezone.utc).timestamp() / 86400.0
    assert (naive - (jd_ut - 2451545.0)) / SEC_D == pytest.approx(69.184, abs=1e-4)


# --- Mars24 worked examples -------------------------------------------------

def test_mars24_example_a() -> None:  # [M24] example A
    d = mt.utc_to_j2000_tt_days(datetime(2000, 1, 6))
    assert d == pytest.approx(4.500743, abs=1e-6)
    assert mt.mars_ls_deg(d) == pytest.approx(277.18758, abs=2e-5)  # B-5
    assert mt.equation_of_time_deg(d) == pytest.approx(-5.18774, abs=5e-5)  # C-1
    assert mt.mars_sol_date(d) == pytest.approx(44795.99976, abs=1e-5)  # C-2
    assert mt.mean_solar_time_prime_meridian_h(d) == pytest.approx(hms(23, 59, 39), abs=1 * SEC_H)
    assert mt.true_solar_time_prime_meridian_h(d) == pytest.approx(hms(23, 38, 54), abs=1 * SEC_H)
    assert mt.mars_year(d) == 24


def test_mars24_example_b() -> None:  # [M24] example B, east longitude 360 - 184.702
    d = mt.utc_to_j2000_tt_days(datetime(2004, 1, 3, 13, 46, 31))
    lon_e = 360.0 - 184.702
    assert mt.mars_ls_deg(d) == pytest.approx(327.32416, abs=2e-5)
    assert mt.mean_solar_time_prime_meridian_h(d) == pytest.approx(hms(13, 9, 55), abs=1 * SEC_H)
    lmst = (mt.mean_solar_time_prime_meridian_h(d) + lon_e / 15.0) % 24.0
    assert lmst == pytest.approx(hms(0, 51, 7), abs=1 * SEC_H)
    assert abs(circ_diff(mt.local_true_solar_time_h(d, lon_e), 0.0, 24.0)) < 1.5 * SEC_H


def test_local_time_is_east_positive() -> None:
    d = np.linspace(0.0, 700.0, 11)
    ltst0 = mt.true_solar_time_prime_meridian_h(d)
    np.testing.assert_allclose(mt.local_true_solar_time_h(d, 90.0), (ltst0 + 6.0) % 24.0, atol=1e-9)


# --- Mars years ---------------------------------------------------------------

@pytest.mark.parametrize("my, date", [
    (1, datetime(1955, 4, 11)), (24, datetime(1998, 7, 14)),
    (36, datetime(2021, 2, 7)), (37, datetime(2022, 12, 26)),
])
def test_mars_year_start_dates(my: int, date: datetime) -> None:  # [P15]
    noon = mt.utc_to_j2000_tt_days(date + timedelta(hours=12))
    assert abs(circ_diff(mt.mars_ls_deg(noon), 0.0, 360.0)) < 0.5
    assert mt.mars_year(noon + 2.0) == my
    assert mt.mars_year(noon - 2.0) == my - 1
    t0 = mt.ls_to_j2000_tt_days(0.0, my)
    assert mt.utc_to_j2000_tt_days(date) <= t0 < mt.utc_to_j2000_tt_days(date + timedelta(days=1))


def test_ls_round_trip() -> None:
    rng = np.random.default_rng(1)
    ls = np.concatenate([rng.uniform(0.0, 360.0, 200), [0.0, 1e-9, 359.9999999]])
    my = rng.integers(1, 60, ls.size)
    t = mt.ls_to_j2000_tt_days(ls, my)
    np.testing.assert_array_equal(mt.mars_year(t), my)
    err = np.array([circ_diff(a, b, 360.0) for a, b in zip(mt.mars_ls_deg(t), ls)])
    assert np.max(np.abs(err)) < 1e-7  # < 0.02 s at >= 0.43 deg/day
    target = mt._LS_UNWRAPPED_MY1 + 360.0 * (my - 1) + ls  # < 1 s in time
    assert np.all(mt.mars_ls_unwrapped_deg(t - SEC_D) < target)
    assert np.all(mt.mars_ls_unwrapped_deg(t + SEC_D) > target)


def test_ls_rate_perihelion_vs_aphelion() -> None:
    # Kepler: dLs/dt ∝ (1 + e cos ν)^2, ratio ((1+e)/(1-e))^2 ≈ 1.454 for e = 0.0934.
    def rate(ls: float) -> float:
        t = mt.ls_to_j2000_tt_days(ls, 36)
        return mt.mars_ls_unwrapped_deg(t + 0.5) - mt.mars_ls_unwrapped_deg(t - 0.5)
    e = mt.MARS_ECCENTRICITY
    assert rate(251.0) / rate(71.0) == pytest.approx(((1 + e) / (1 - e)) ** 2, rel=0.01)


def test_vectorised_matches_scalar() -> None:
    d = np.array([[-16000.0, 0.0], [4.5, 9000.0]])
    ls = mt.mars_ls_deg(d)
    assert ls.shape == d.shape and np.all((ls >= 0) & (ls < 360))
    assert ls[1, 0] == mt.mars_ls_deg(4.5)
    assert mt.mars_year(d).tolist() == [[mt.mars_year(x) for x in row] for row in d]


# --- Simulator helpers ---------------------------------------------------------

def test_time_tables_shape_and_consistency() -> None:
    start = mt.ls_to_j2000_tt_days(355.0, 36)  # crosses Ls = 0
    duration = 30 * mt.SOL_S
    ls, ut = mt.time_tables(start, duration, 3600.0)
    n = int(np.ceil(duration / 3600.0)) + 2
    assert ls.shape == ut.shape == (n,) and ls.dtype == ut.dtype == np.float64
    assert np.all(np.diff(ls) > 0) and np.all(np.diff(ut) > 0)
    assert 0.0 <= ls[0] < 360.0 and 0.0 <= ut[0] < 24.0 and ls[-1] > 360.0
    d = start + np.arange(n) * 3600.0 / 86400.0
    np.testing.assert_allclose(ls % 360.0, mt.mars_ls_deg(d), atol=1e-9)
    np.testing.assert_allclose(ut % 24.0, mt.true_solar_time_prime_meridian_h(d), atol=1e-9)
    assert np.all(np.abs(np.diff(mt.time_tables(start, duration, mt.SOL_S)[1]) - 24.0) < 0.02)
    assert mt.time_tables(start, 0.0)[0].size == 2


def test_start_instant_forms() -> None:
    dt = datetime(2021, 2, 18, 20, 55)
    assert mt.start_instant(utc=dt) == mt.utc_to_j2000_tt_days(dt)
    assert mt.start_instant(utc="2021-02-18T20:55:00Z") == mt.utc_to_j2000_tt_days(dt)
    t = mt.start_instant(ls_deg=120.0)
    assert mt.mars_year(t) == mt.DEFAULT_MARS_YEAR == 37
    assert mt.mars_ls_deg(t) == pytest.approx(120.0, abs=1e-7)
    assert mt.mars_year(mt.start_instant(ls_deg=120.0, mars_year=36)) == 36


@pytest.mark.parametrize("call, name", [
    (lambda: mt.start_instant(), "ls_deg"),
    (lambda: mt.start_instant(ls_deg=10.0, utc="2021-01-01"), "utc"),
    (lambda: mt.start_instant(utc="2021-01-01", mars_year=36), "mars_year"),
    (lambda: mt.start_instant(utc="not a date"), "utc"),
    (lambda: mt.start_instant(ls_deg=360.0), "ls_deg"),
    (lambda: mt.start_instant(ls_deg=10.0, mars_year=36.5), "mars_year"),
    (lambda: mt.start_instant(ls_deg="10"), "ls_deg"),
    (lambda: mt.ls_to_j2000_tt_days(-1.0, 36), "ls_deg"),
    (lambda: mt.ls_to_j2000_tt_days(10.0, 36.5), "mars_year"),
    (lambda: mt.mars_ls_deg(np.nan), "dt_j2000_tt_days"),
    (lambda: mt.utc_to_j2000_tt_days("2021-01-01"), "dt"),
    (lambda: mt.time_tables(np.nan, 10.0), "start_j2000_tt_days"),
    (lambda: mt.time_tables(0.0, -1.0), "duration_s"),
    (lambda: mt.time_tables(0.0, 10.0, 0.0), "step_s"),
])
def test_bad_input_names_parameter(call, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        call()

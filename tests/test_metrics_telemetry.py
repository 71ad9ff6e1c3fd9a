"""Telemetry budget: closed-form storage, backlog and returned volumes for orbiter passes,
relay links, storage limits and distance-proportional data."""

import math

import numpy as np
import pytest

from sim_core import marstime
from sim_core.constants import SOL_S
from sim_core.metrics.config import NetworkConfig, TelemetryConfig
from sim_core.metrics.mission import synthetic_result
from sim_core.metrics.telemetry import pass_counts, telemetry_metrics

DT = 600.0
R_KM = 3389.5


def _stationary(sols, lat=5.0, lon=40.0):
    m = int(round(sols * SOL_S / DT)) + 1
    return synthetic_result(np.arange(m) * DT, np.full(m, lat), np.full(m, lon))


def _mid_sol_pass(r, lon=40.0):
    """A pass time half a sol away from the start's local time (so a whole number of sols has
    exactly that many passes)."""
    lt0 = marstime.local_true_solar_time_h(r.provenance["start_j2000_tt_days"], lon)
    return float((lt0 + 12.0) % 24.0)


def test_pass_counts():
    lt = np.linspace(0.0, 72.0, 1000)[None, :]
    assert pass_counts(lt, 2, 3.0).sum() == 6  # 3, 15, 27, 39, 51, 63
    assert pass_counts(lt, 0, 3.0).sum() == 0


def test_daily_pass_with_ample_volume():
    r = _stationary(5)
    rate = 3.6e6  # 1000 bit/s
    cfg = TelemetryConfig(data_rate_bits_per_hour=rate, data_per_km_bits=0.0, orbiter_passes_per_sol=1,
                          first_pass_ltst_h=_mid_sol_pass(r), bits_per_pass=1e15)
    out = telemetry_metrics(r, cfg, NetworkConfig())
    gen = rate * (len(r.time_s) - 1) * DT / 3600
    assert out["total_generated_bits"] == pytest.approx(gen)
    pr = out["per_rover"]
    assert pr["returned_bits"][0] + pr["backlog_end_bits"][0] == pytest.approx(gen)
    # peak storage: one sol of data between passes, to within one step
    assert abs(pr["high_water_bits"][0] - rate * SOL_S / 3600) <= rate * DT / 3600 + 1e-6
    # end-of-life backlog: data since the last pass, half a sol (+- one step)
    assert abs(pr["backlog_end_bits"][0] - rate * 0.5 * SOL_S / 3600) <= rate * DT / 3600 + 1e-6
    assert out["generated_bits_per_hour"] == pytest.approx(rate)
    assert out["relay_link"] is None


def test_pass_volume_limits_the_return():
    r = _stationary(5)
    v = 1.0e6
    cfg = TelemetryConfig(data_rate_bits_per_hour=1e6, data_per_km_bits=0.0, orbiter_passes_per_sol=2,
                          first_pass_ltst_h=(_mid_sol_pass(r) + 6.0) % 12.0, bits_per_pass=v)
    out = telemetry_metrics(r, cfg, NetworkConfig())
    gen = out["total_generated_bits"]
    assert out["total_returned_bits"] == pytest.approx(10 * v)  # 2 passes x 5 sols
    assert out["per_rover"]["backlog_end_bits"][0] == pytest.approx(gen - 10 * v)
    assert out["fraction_returned"] == pytest.approx(10 * v / gen)
    # passes a quarter sol off the start: storage keeps growing, the peak is at the end
    assert out["per_rover"]["high_water_bits"][0] == pytest.approx(gen - 10 * v, rel=1e-3)


def test_relay_in_range_returns_everything():
    r = _stationary(2)
    rate = 7.2e6
    cfg = TelemetryConfig(data_rate_bits_per_hour=rate, data_per_km_bits=0.0, orbiter_passes_per_sol=0,
                          relay_range_km=5.0, relay_rate_bits_per_s=1e5)
    out = telemetry_metrics(r, cfg, NetworkConfig(relays=((5.0, 40.0),)))
    assert out["fraction_returned"] == pytest.approx(1.0)
    assert out["per_rover"]["backlog_end_bits"][0] == pytest.approx(0.0, abs=1e-6)
    assert out["per_rover"]["high_water_bits"][0] == pytest.approx(rate * DT / 3600)
    link = out["relay_link"]
    assert link["fraction_of_time_in_range"] == 1.0 and link["nearest_relay_km"]["max"] == pytest.approx(0.0, abs=1e-3)


def test_storage_limit_loses_the_excess():
    r = _stationary(1)
    cfg = TelemetryConfig(data_rate_bits_per_hour=1e6, data_per_km_bits=0.0, orbiter_passes_per_sol=0,
                          storage_capacity_bits=5e6)
    out = telemetry_metrics(r, cfg, NetworkConfig())
    gen = out["total_generated_bits"]
    assert out["per_rover"]["backlog_end_bits"][0] == pytest.approx(5e6)
    assert out["total_lost_bits"] == pytest.approx(gen - 5e6)
    assert out["per_rover"]["high_water_bits"][0] == pytest.approx(5e6)


def test_data_per_km_and_link_range_statistics():
    m = 101
    lon = np.linspace(0.0, 1.0, m)  # 59.16 km along the equator
    r = synthetic_result(np.arange(m) * DT, np.zeros(m), lon)
    cfg = TelemetryConfig(data_rate_bits_per_hour=0.0, data_per_km_bits=1e3, orbiter_passes_per_sol=0,
                          relay_range_km=10.0, relay_rate_bits_per_s=0.0)
    out = telemetry_metrics(r, cfg, NetworkConfig(relays=((0.0, 0.0),)))
    km = math.radians(1.0) * R_KM
    assert out["total_generated_bits"] == pytest.approx(1e3 * km, rel=1e-5)
    assert out["generated_bits_per_km"] == pytest.approx(1e3, rel=1e-5)
    link = out["relay_link"]
    assert link["nearest_relay_km"]["min"] == pytest.approx(0.0, abs=1e-3)
    assert link["nearest_relay_km"]["max"] == pytest.approx(km, rel=1e-5)
    assert link["nearest_relay_km"]["median"] == pytest.approx(km / 2, abs=0.06)  # 50 m histogram
    n_in = int(np.sum(np.radians(lon) * R_KM <= 10.0))
    assert link["fraction_of_time_in_range"] == pytest.approx(n_in / m)

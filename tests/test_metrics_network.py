"""Swarm network: lambda_2 of graphs with known spectra, disk graphs from rover positions,
relays, components, per-rover in-range fraction."""

import math

import numpy as np
import pytest

from sim_core.metrics.config import NetworkConfig
from sim_core.metrics.mission import synthetic_result
from sim_core.metrics.network import algebraic_connectivity, disk_graph, network_metrics
from sim_core.metrics.coverage import latlon_to_vec

R_KM = 3389.5


def _path(n):
    a = np.zeros((n, n))
    i = np.arange(n - 1)
    a[i, i + 1] = a[i + 1, i] = 1
    return a


@pytest.mark.parametrize("n", [2, 3, 5, 10, 17])
def test_lambda2_known_graphs(n):
    assert algebraic_connectivity(_path(n)) == pytest.approx(2 * (1 - math.cos(math.pi / n)))  # path P_n
    assert algebraic_connectivity(np.ones((n, n)) - np.eye(n)) == pytest.approx(n)  # complete K_n
    if n >= 3:
        cyc = _path(n)
        cyc[0, -1] = cyc[-1, 0] = 1
        assert algebraic_connectivity(cyc) == pytest.approx(2 * (1 - math.cos(2 * math.pi / n)))  # cycle C_n
    star = np.zeros((n, n))
    star[0, 1:] = star[1:, 0] = 1
    assert algebraic_connectivity(star) == pytest.approx(1.0 if n > 2 else 2.0)  # star S_n
    two = np.zeros((2 * n, 2 * n))
    two[:n, :n] = two[n:, n:] = np.ones((n, n)) - np.eye(n)
    assert algebraic_connectivity(two) == 0.0  # disconnected


def test_disk_graph_uses_great_circle_range():
    step_deg = math.degrees(9.0 / R_KM)
    v = latlon_to_vec(np.zeros(6), np.arange(6) * step_deg)
    a = disk_graph(v, 10.0 / R_KM).toarray()
    assert np.array_equal(a, _path(6))
    # across the antimeridian and over the pole
    v = latlon_to_vec([0.0, 0.0, 89.96, 89.96], [179.95, -179.95, 0.0, 180.0])
    a = disk_graph(v, 10.0 / R_KM).toarray()
    assert a[0, 1] == 1 and a[2, 3] == 1 and a[0, 2] == 0


def test_network_series_path_swarm_with_relay():
    n, m = 6, 25
    step_deg = math.degrees(9.0 / R_KM)  # 9 km spacing, 10 km range: a path graph
    lat = np.zeros((n, m))
    lon = np.repeat((np.arange(n) * step_deg)[:, None], m, axis=1)
    lat[3, 12:] = np.nan  # rover 3 dies: the chain breaks in two
    r = synthetic_result(np.arange(m) * 600.0, lat, lon)
    cfg = NetworkConfig(comm_range_km=10.0, sample_interval_s=600.0, relays=((0.0, -step_deg),))
    out = network_metrics(r, cfg)
    s = out["series"]
    assert s["n_alive"][0] == 6 and s["n_alive"][-1] == 5
    assert s["lambda2"][0] == pytest.approx(2 * (1 - math.cos(math.pi / 7)))  # P_7 with the relay
    assert s["n_components"][0] == 1 and s["n_components"][-1] == 2
    assert s["fraction_connected_to_relay"][0] == 1.0 and s["fraction_connected_to_relay"][-1] == pytest.approx(3 / 5)
    assert s["lambda2"][-1] == 0.0
    assert s["median_nearest_km"][0] == pytest.approx(9.0, rel=1e-6)
    frac = out["per_rover_fraction_in_range_values"]
    assert frac[:3] == [1.0, 1.0, 1.0]
    assert frac[4] == 1.0 and frac[5] == 1.0  # 4 and 5 stay linked to each other
    assert out["fraction_of_time_connected"] == pytest.approx(12 / 25)


def test_cluster_is_complete_graph_and_loner_fraction():
    m = 10
    lat = np.array([[0.0] * m, [0.01] * m, [0.02] * m, [0.0] * m, [0.0] * 5 + [40.0] * 5])
    lon = np.array([[0.0] * m, [0.0] * m, [0.0] * m, [0.01] * m, [0.02] * m])
    r = synthetic_result(np.arange(m) * 3600.0, lat, lon)
    out = network_metrics(r, NetworkConfig(comm_range_km=5.0, sample_interval_s=3600.0))
    assert out["series"]["lambda2"][0] == pytest.approx(5.0)  # K_5
    assert out["series"]["lambda2"][-1] == pytest.approx(4.0) or out["series"]["lambda2"][-1] == 0.0
    assert out["series"]["n_components"][-1] == 2 and out["series"]["lambda2"][-1] == 0.0
    assert out["per_rover_fraction_in_range_values"][4] == 0.5
    assert math.isnan(out["series"]["fraction_connected_to_relay"][0])  # no relays

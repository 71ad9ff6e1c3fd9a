"""Swarm network: lambda_2 of graphs with known spectra, disk graphs from rover positions,
relays, components, per-rover in-range fraction; the batched evaluation against a brute-force
snapshot-by-snapshot reference, and independence of the batch size."""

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


# --- equivalence with a brute-force, snapshot-by-snapshot reference ------------------------------

def _reference(r, cfg, step):
    """Straightforward per-snapshot evaluation: dense haversine distances between all nodes,
    scipy components per snapshot, np.median, dense eigvalsh."""
    from scipy.sparse.csgraph import connected_components

    R = r.params.planet.radius_m / 1e3
    lat = np.asarray(r.track_lat_deg, dtype=float)
    lon = np.asarray(r.track_lon_deg, dtype=float)
    rel = np.array(cfg.relays, dtype=float).reshape(-1, 2)
    n, T = lat.shape
    keys = ("n_alive", "n_components", "largest_component_fraction", "fraction_with_neighbour",
            "fraction_connected_to_relay", "lambda2", "median_nearest_km")
    ser = {k: [] for k in keys}
    has_nb, n_alive = np.zeros(n), np.zeros(n)
    for k in range(0, T, step):
        a = np.flatnonzero(np.isfinite(lat[:, k]) & np.isfinite(lon[:, k]))
        m = a.size
        la = np.radians(np.concatenate([lat[a, k], rel[:, 0]]))
        lo = np.radians(np.concatenate([lon[a, k], rel[:, 1]]))
        nn = la.size
        h = (np.sin((la[:, None] - la[None, :]) / 2) ** 2
             + np.cos(la[:, None]) * np.cos(la[None, :]) * np.sin((lo[:, None] - lo[None, :]) / 2) ** 2)
        d = 2 * np.arcsin(np.sqrt(np.clip(h, 0, 1))) * R  # great-circle km
        adj = (d <= cfg.comm_range_km) & ~np.eye(nn, dtype=bool)
        nc, lab = connected_components(adj.astype(float), directed=False) if nn else (0, np.zeros(0, int))
        deg = adj.sum(axis=1)
        n_alive[a] += 1
        has_nb[a] += deg[:m] > 0
        nan = float("nan")
        ser["n_alive"].append(m)
        ser["n_components"].append(nc)
        ser["largest_component_fraction"].append(max(np.sum(lab[:m] == c) for c in range(nc)) / m if m else nan)
        ser["fraction_with_neighbour"].append(np.sum(deg[:m] > 0) / m if m else nan)
        to_relay = sum(lab[i] in set(lab[m:]) for i in range(m)) / m if m and len(rel) else nan
        ser["fraction_connected_to_relay"].append(to_relay)
        if m and nn >= 2:
            dn = np.where(np.eye(nn, dtype=bool), np.inf, d)[:m]
            ser["median_nearest_km"].append(np.median(dn.min(axis=1)))
        else:
            ser["median_nearest_km"].append(nan)
        if nn < 2:
            ser["lambda2"].append(nan)
        elif nc > 1:
            ser["lambda2"].append(0.0)
        else:
            lap = np.diag(deg.astype(float)) - adj
            ser["lambda2"].append(np.linalg.eigvalsh(lap)[1] if nn <= cfg.max_nodes_lambda2 else nan)
    frac = np.where(n_alive > 0, has_nb / np.maximum(n_alive, 1), np.nan)
    return {k: np.array(v, dtype=float) for k, v in ser.items()}, frac


def _check_against_reference(r, cfg, step):
    out = network_metrics(r, cfg)
    ref, frac = _reference(r, cfg, step)
    s = out["series"]
    assert out["n_snapshots"] == len(ref["n_alive"]) == len(s["time_sols"])
    for k in ("n_alive", "n_components", "largest_component_fraction", "fraction_with_neighbour",
              "fraction_connected_to_relay"):
        np.testing.assert_array_equal(np.array(s[k]), ref[k], err_msg=k)  # counts and count ratios
    for k in ("lambda2", "median_nearest_km"):
        np.testing.assert_allclose(np.array(s[k]), ref[k], rtol=1e-12, err_msg=k)
    np.testing.assert_array_equal(np.array(out["per_rover_fraction_in_range_values"]), frac)
    assert all(type(v) is float for k in s for v in s[k])
    live = ref["n_alive"] > 0
    for k, summ in out["summary"].items():
        v = ref[k][live & np.isfinite(ref[k])]
        assert summ["n"] == v.size, k
        if v.size:
            assert summ["avg"] == pytest.approx(v.mean(), rel=1e-12)
            assert summ["max"] == pytest.approx(v.max(), rel=1e-12)
    lam = ref["lambda2"][np.isfinite(ref["lambda2"])]
    assert out["fraction_of_time_connected"] == pytest.approx(np.mean(lam > 0))
    return out, ref


def _clustered_swarm():
    """Three clusters of 4 rovers (~2 km across) that converge on the origin mid-mission and part
    again; rovers 10 and 11 die early, rover 5 later; relays at the origin and 6 km east."""
    rng = np.random.default_rng(7)
    T = 41
    f = np.abs(np.cos(np.pi * np.arange(T) / (T - 1)))  # 1 -> 0 -> 1
    centres = np.array([[0.0, 0.0], [0.6, 0.2], [-0.3, 0.7]])  # deg (1 deg ~ 59 km)
    off = rng.uniform(-0.015, 0.015, (12, 2))
    jit = rng.normal(0, 0.004, (12, T, 2))
    c = centres[np.arange(12) // 4]
    lat = c[:, 0, None] * f + off[:, 0, None] + jit[..., 0]
    lon = c[:, 1, None] * f + off[:, 1, None] + jit[..., 1]
    lat[10:, 15:] = lon[10:, 15:] = np.nan
    lat[5, 33:] = lon[5, 33:] = np.nan
    cfg = NetworkConfig(comm_range_km=10.0, sample_interval_s=1200.0, relays=((0.0, 0.0), (0.0, 0.1)))
    return synthetic_result(np.arange(T) * 600.0, lat, lon), cfg


def test_batched_matches_brute_force_clustered_swarm():
    r, cfg = _clustered_swarm()
    out, ref = _check_against_reference(r, cfg, step=2)
    # the case really exercises what it claims to
    assert np.nanmax(ref["lambda2"]) > 0 and np.nanmin(ref["lambda2"]) == 0.0
    assert np.nanmin(ref["n_components"]) == 1 and np.nanmax(ref["n_components"]) >= 3
    frac = ref["largest_component_fraction"]
    assert np.any((frac > 1 / ref["n_alive"]) & (frac < 1))  # multi-rover, not all
    assert 0 < np.nanmin(ref["fraction_connected_to_relay"]) < 1
    assert ref["n_alive"][0] == 12 and ref["n_alive"][-1] == 9
    assert out["per_rover_fraction_in_range_values"][11] == 1.0


@pytest.mark.parametrize("relays", [(), ((10.0, 10.0),), ((10.0, 10.0), (10.0, 10.05))])
def test_batched_matches_brute_force_sparse_snapshots(relays):
    # snapshots: all three; only rover 0; nobody; two far apart; two in range; rover 2 alone
    nan = np.nan
    lat = np.array([[10.0, 10.0, nan, 10.0, 10.0, nan],
                    [10.01, nan, nan, nan, 10.05, nan],
                    [10.02, nan, nan, 20.0, nan, 10.0]])
    lon = np.where(np.isfinite(lat), 10.0, nan)
    r = synthetic_result(np.arange(6) * 3600.0, lat, lon)
    cfg = NetworkConfig(comm_range_km=5.0, sample_interval_s=3600.0, relays=relays)
    out, ref = _check_against_reference(r, cfg, step=1)
    s = out["series"]
    assert s["n_alive"] == [3.0, 1.0, 0.0, 2.0, 2.0, 1.0]
    assert s["n_components"][2] == (0.0 if not relays else 1.0)  # nobody alive: the relays alone
    assert math.isnan(s["median_nearest_km"][2]) and math.isnan(s["fraction_with_neighbour"][2])
    if not relays:
        assert math.isnan(s["median_nearest_km"][1]) and math.isnan(s["lambda2"][1])  # a single node
        assert s["lambda2"][3] == 0.0 and s["lambda2"][4] == pytest.approx(2.0)  # K_2
        assert out["per_rover_fraction_in_range_values"][0] == 0.5
    else:
        assert s["median_nearest_km"][1] == pytest.approx(0.0, abs=1e-9)  # on top of a relay
        assert out["per_rover_fraction_in_range_values"][0] == 1.0


@pytest.mark.parametrize("batch_nodes", [1, 7, 40, 10**9])
def test_batches_do_not_change_results(batch_nodes, monkeypatch):
    import sim_core.metrics.network as net

    r, cfg = _clustered_swarm()
    whole = network_metrics(r, cfg)
    _check_against_reference(r, cfg, step=2)
    monkeypatch.setattr(net, "BATCH_PAIRS", 10**9)
    assert _same(network_metrics(r, cfg, batch_nodes=batch_nodes), whole)
    monkeypatch.setattr(net, "BATCH_PAIRS", 200)  # possible-pairs bound splits batches instead
    assert _same(network_metrics(r, cfg, batch_nodes=batch_nodes), whole)


def _same(a, b):
    """Exact equality of nested outputs, NaN equal to NaN, types included."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return list(a) == list(b) and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if isinstance(a, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b

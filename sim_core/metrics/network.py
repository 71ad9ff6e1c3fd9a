"""Swarm communication network as a disk graph over time.

Nodes are the rovers alive at a snapshot plus the fixed relays (``network.relays``); two nodes
are linked when their great-circle distance is at most ``comm_range_km`` (found with a k-d tree
on 3-D positions and the equivalent chord, so the cost is near-linear in the swarm size).
Snapshots are every ``sample_interval_s`` (rounded to a multiple of the track step).

Per snapshot: number of alive rovers, connected components (scipy.sparse.csgraph) of the whole
graph, size of the largest component, fraction of alive rovers with at least one neighbour,
fraction of alive rovers with a multi-hop path to a relay, median nearest-node distance, and
the algebraic connectivity lambda_2 = second-smallest eigenvalue of the graph Laplacian
L = D - A (Fiedler 1973; lambda_2 > 0 iff connected; Zavlanos, Egerstedt & Pappas, Proc. IEEE
2011), computed with a dense symmetric eigensolver for graphs up to ``max_nodes_lambda2``.
Per rover: the fraction of its alive snapshots with at least one neighbour (rover or relay).
"""

from __future__ import annotations

import math

import numpy as np
from scipy import sparse
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..constants import SOL_S
from .config import NetworkConfig
from .coverage import _summary, latlon_to_vec, track_arrays

__all__ = ["laplacian", "algebraic_connectivity", "disk_graph", "snapshot_indices", "network_metrics"]


def laplacian(adjacency) -> np.ndarray:
    """Dense combinatorial Laplacian D - A of a symmetric 0/1 (or weighted) adjacency."""
    a = adjacency.toarray() if sparse.issparse(adjacency) else np.asarray(adjacency, dtype=float)
    return np.diag(a.sum(axis=1)) - a


def algebraic_connectivity(adjacency) -> float:
    """lambda_2 of the Laplacian (0 for a disconnected graph, NaN for fewer than 2 nodes)."""
    n = adjacency.shape[0]
    if n < 2:
        return float("nan")
    ev = np.linalg.eigvalsh(laplacian(adjacency))
    return float(max(ev[1], 0.0)) if abs(ev[1]) > 1e-9 * max(1.0, ev[-1]) else 0.0


def disk_graph(vecs: np.ndarray, range_rad: float, tree: cKDTree | None = None) -> sparse.csr_matrix:
    """Symmetric adjacency of unit vectors (n, 3) linked within central angle ``range_rad``."""
    n = vecs.shape[0]
    if n < 2:
        return sparse.csr_matrix((n, n))
    chord = 2.0 * math.sin(min(range_rad, math.pi) / 2.0)
    tree = tree if tree is not None else cKDTree(vecs)
    pairs = tree.query_pairs(chord * (1 + 1e-12), output_type="ndarray")
    if pairs.size == 0:
        return sparse.csr_matrix((n, n))
    i, j = pairs[:, 0], pairs[:, 1]
    data = np.ones(2 * i.size)
    return sparse.csr_matrix((data, (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n))


def snapshot_indices(time_s: np.ndarray, interval_s: float) -> np.ndarray:
    """Indices of the track samples used as network snapshots."""
    if len(time_s) < 2:
        return np.arange(len(time_s))
    step = max(1, int(round(interval_s / float(time_s[1] - time_s[0]))))
    return np.arange(0, len(time_s), step)


def network_metrics(result, cfg: NetworkConfig | None = None) -> dict:
    """Network time series and per-rover connectivity of a SwarmResult (module docstring)."""
    cfg = cfg if cfg is not None else result.params.metrics.network
    R = result.params.planet.radius_m
    rng = cfg.comm_range_km * 1e3 / R
    t, lat, lon, alive = track_arrays(result)
    relays = np.array(cfg.relays, dtype=float).reshape(-1, 2)
    rv = latlon_to_vec(relays[:, 0], relays[:, 1]) if relays.size else np.zeros((0, 3))
    n_rel = rv.shape[0]
    idx = snapshot_indices(t, cfg.sample_interval_s)
    n = lat.shape[0]
    has_nb = np.zeros(n)
    n_alive_snaps = np.zeros(n)
    ser = {k: [] for k in ("n_alive", "n_components", "largest_component_fraction", "fraction_with_neighbour",
                           "fraction_connected_to_relay", "lambda2", "median_nearest_km")}
    for k in idx:
        a = np.flatnonzero(alive[:, k])
        m = a.size
        vecs = np.concatenate([latlon_to_vec(lat[a, k], lon[a, k]).reshape(-1, 3), rv])
        tree = cKDTree(vecs) if vecs.shape[0] >= 2 else None
        adj = disk_graph(vecs, rng, tree)
        deg = np.asarray(adj.sum(axis=1)).ravel()
        ncomp, labels = connected_components(adj, directed=False) if vecs.shape[0] else (0, np.zeros(0, int))
        rl = labels[:m]
        n_alive_snaps[a] += 1
        has_nb[a] += deg[:m] > 0
        if m:
            sizes = np.bincount(rl)
            largest = sizes.max() / m
            nb = float(np.mean(deg[:m] > 0))
            if n_rel:
                relay_comps = np.unique(labels[m:])
                to_relay = float(np.mean(np.isin(rl, relay_comps)))
            else:
                to_relay = float("nan")
        else:
            largest = nb = to_relay = float("nan")
        if tree is not None and m:
            dd, _ = tree.query(vecs[:m], k=2)
            med = float(np.median(2 * np.arcsin(np.clip(dd[:, 1] / 2, 0, 1)) * R / 1e3))
        else:
            med = float("nan")
        nn = vecs.shape[0]
        if nn < 2:
            lam = float("nan")
        elif ncomp > 1:
            lam = 0.0  # lambda_2 = 0 exactly for a disconnected graph (Fiedler 1973)
        else:
            lam = algebraic_connectivity(adj) if nn <= cfg.max_nodes_lambda2 else float("nan")
        for key, val in (("n_alive", m), ("n_components", ncomp), ("largest_component_fraction", largest),
                         ("fraction_with_neighbour", nb), ("fraction_connected_to_relay", to_relay),
                         ("lambda2", lam), ("median_nearest_km", med)):
            ser[key].append(val)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_rover = np.where(n_alive_snaps > 0, has_nb / n_alive_snaps, np.nan)
    arr = {k: np.asarray(v, dtype=float) for k, v in ser.items()}
    live = arr["n_alive"] > 0
    lam = arr["lambda2"]
    return {
        "definition": "disk graph of alive rovers and relays linked within comm_range_km; "
                      "lambda2 = second-smallest Laplacian eigenvalue (> 0 iff connected)",
        "comm_range_km": cfg.comm_range_km, "n_relays": n_rel, "n_snapshots": int(idx.size),
        "sample_interval_s": float(t[idx[1]] - t[idx[0]]) if idx.size > 1 else float("nan"),
        "per_rover_fraction_in_range": _summary(per_rover[np.isfinite(per_rover)]),
        "per_rover_fraction_in_range_values": per_rover.tolist(),
        "fraction_of_time_connected": float(np.mean(lam[np.isfinite(lam)] > 0)) if np.isfinite(lam).any() else float("nan"),
        "summary": {k: _summary(arr[k][live & np.isfinite(arr[k])])
                    for k in ("n_components", "largest_component_fraction", "fraction_with_neighbour",
                              "fraction_connected_to_relay", "lambda2", "median_nearest_km")},
        "series": {"time_sols": (t[idx] / SOL_S).tolist(), **{k: v.tolist() for k, v in arr.items()}},
    }

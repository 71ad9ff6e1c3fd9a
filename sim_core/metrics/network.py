"""Swarm communication network as a disk graph over time.

Nodes are the rovers alive at a snapshot plus the fixed relays (``network.relays``); two nodes
are linked when their great-circle distance is at most ``comm_range_km`` (found with a k-d tree
on unit vectors and the equivalent chord, so the cost is near-linear in the swarm size).
Snapshots are every ``sample_interval_s`` (rounded to a multiple of the track step).

Per snapshot: number of alive rovers, connected components (scipy.sparse.csgraph) of the whole
graph, size of the largest component, fraction of alive rovers with at least one neighbour,
fraction of alive rovers with a multi-hop path to a relay, median nearest-node distance, and
the algebraic connectivity lambda_2 = second-smallest eigenvalue of the graph Laplacian
L = D - A (Fiedler 1973; lambda_2 > 0 iff connected; Zavlanos, Egerstedt & Pappas, Proc. IEEE
2011), computed with a dense symmetric eigensolver for graphs up to ``max_nodes_lambda2``.
Per rover: the fraction of its alive snapshots with at least one neighbour (rover or relay).

Snapshots are processed in batches (bounded in nodes and in possible pairs) rather than one by
one, since per-snapshot scipy calls cost more than the geometry: each batch is one 4-D k-d tree
whose 4th coordinate, 4 * (snapshot in batch), keeps pairs and nearest neighbours (chords <= 2)
within their snapshot; pairs are listed only among nodes whose nearest neighbour is in range;
one block-diagonal graph gives all components; per-snapshot numbers are numpy reductions. The
results equal a snapshot-by-snapshot evaluation.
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


BATCH_NODES = 500_000  # nodes per k-d tree batch: bounds memory for large swarms
BATCH_PAIRS = 10_000_000  # possible pairs, sum of n (n - 1) / 2, per batch: bounds the pair list


def _batch_nodes(lat, lon, alive_s, idx, rv, s0, s1):
    """Nodes of snapshots s0..s1-1 as rows (x, y, z, 4 * snapshot in batch): per snapshot the
    alive rovers in index order, then the relays.

    Returns (points, snapshot of each rover node, its rover index, rover node indices, relay node
    indices, first node of each snapshot with the total appended)."""
    n_rel = rv.shape[0]
    sa, rov = np.nonzero(alive_s[:, s0:s1].T)  # grouped by snapshot, rover order within
    mb = np.bincount(sa, minlength=s1 - s0)
    off = np.concatenate([[0], np.cumsum(mb + n_rel)])
    rnode = np.arange(sa.size) + n_rel * sa  # relays of earlier snapshots come before
    lnode = ((off[:-1] + mb)[:, None] + np.arange(n_rel)).ravel()
    pts = np.empty((off[-1], 4))
    k = idx[s0 + sa]
    pts[rnode, :3] = latlon_to_vec(lat[rov, k], lon[rov, k]).reshape(-1, 3)
    pts[lnode, :3] = np.tile(rv, (s1 - s0, 1))
    # Chords of unit vectors are <= 2 < 4: pairs in range and nearest neighbours stay in a snapshot.
    pts[:, 3] = np.repeat(np.arange(s1 - s0) * 4.0, mb + n_rel)
    return pts, sa, rov, rnode, lnode, off


def network_metrics(result, cfg: NetworkConfig | None = None, *, batch_nodes: int | None = None) -> dict:
    """Network time series and per-rover connectivity of a SwarmResult (module docstring).

    ``batch_nodes`` caps the nodes per batch (default ``BATCH_NODES``); results do not depend on it."""
    cfg = cfg if cfg is not None else result.params.metrics.network
    R = result.params.planet.radius_m
    rng = cfg.comm_range_km * 1e3 / R
    chord = 2.0 * math.sin(min(rng, math.pi) / 2.0) * (1 + 1e-12)  # as in disk_graph
    t, lat, lon, alive = track_arrays(result)
    relays = np.array(cfg.relays, dtype=float).reshape(-1, 2)
    rv = latlon_to_vec(relays[:, 0], relays[:, 1]) if relays.size else np.zeros((0, 3))
    n_rel = rv.shape[0]
    idx = snapshot_indices(t, cfg.sample_interval_s)
    n, S = lat.shape[0], idx.size
    alive_s = alive[:, idx]
    m_s = alive_s.sum(axis=0)  # alive rovers per snapshot
    nn_s = m_s + n_rel  # nodes per snapshot
    n_alive_snaps = alive_s.sum(axis=1)
    has_nb = np.zeros(n, dtype=np.int64)
    ncomp = np.zeros(S, dtype=np.int64)
    largest, nb, to_relay, lam, med = (np.full(S, np.nan) for _ in range(5))
    # Whole snapshots per batch, bounded in nodes and in possible pairs (a dense cluster lists
    # them all); at least one each, so a huge swarm falls back to one snapshot per batch.
    cum_nodes = np.concatenate([[0], np.cumsum(nn_s)])
    cum_pairs = np.concatenate([[0], np.cumsum(nn_s * (nn_s - 1) // 2)])
    max_nodes = BATCH_NODES if batch_nodes is None else batch_nodes
    s1 = 0
    while s1 < S:
        s0 = s1
        end_nodes = np.searchsorted(cum_nodes, cum_nodes[s0] + max_nodes, side="right") - 1
        end_pairs = np.searchsorted(cum_pairs, cum_pairs[s0] + BATCH_PAIRS, side="right") - 1
        s1 = max(s0 + 1, int(min(end_nodes, end_pairs)))
        sl = slice(s0, s1)
        B, mb, nnb = s1 - s0, m_s[sl], nn_s[sl]
        pts, sa, rov, rnode, lnode, off = _batch_nodes(lat, lon, alive_s, idx, rv, s0, s1)
        N = len(pts)
        if N == 0:
            continue
        live = mb > 0
        # Sliding-midpoint tree: faster to build and query here; distances are exact either way.
        tree = cKDTree(pts, balanced_tree=False)
        # Nearest other node of each rover; the bound (chords <= 2 < 2.5 < 4) prunes the other
        # snapshots early. A rover alone in its snapshot gets inf; that snapshot's median is NaN.
        dd = tree.query(pts[rnode], k=2, distance_upper_bound=2.5)[0][:, 1] if rnode.size else np.zeros(0)
        km = 2 * np.arcsin(np.clip(dd / 2, 0, 1)) * R / 1e3
        first = np.cumsum(mb) - mb
        ok = live & (nnb >= 2)
        for m in np.unique(mb[ok]):  # snapshots with m rovers as the rows of one array
            g = np.flatnonzero(ok & (mb == m))
            lo, hi = (m - 1) // 2, m // 2
            v = np.partition(km[first[g][:, None] + np.arange(m)], [lo, hi], axis=1)
            med[s0 + g] = (v[:, lo] + v[:, hi]) / 2  # as np.median: mean of the middle two (or the one)
        # Only rovers with their nearest node in range, and relays, can be linked: list the pairs
        # among those alone (same test; far fewer nodes in a sparse swarm).
        sub = np.concatenate([rnode[dd <= chord * (1 + 1e-9)], lnode])
        if sub.size == N:
            pairs = tree.query_pairs(chord, output_type="ndarray")
        elif sub.size >= 2:
            pairs = sub[cKDTree(pts[sub], balanced_tree=False).query_pairs(chord, output_type="ndarray")]
        else:
            pairs = np.zeros((0, 2), dtype=np.intp)
        i, j = pairs[:, 0], pairs[:, 1]
        # One entry per pair: directed=False follows edges both ways; half the CSR to sort.
        nc, labels = connected_components(sparse.csr_matrix((np.ones(i.size), (i, j)), shape=(N, N)), directed=False)
        node_snap = np.repeat(np.arange(B), nnb)
        comp_snap = np.empty(nc, dtype=np.int64)
        comp_snap[labels] = node_snap  # a component never spans snapshots
        nc_b = np.bincount(comp_snap, minlength=B)
        ncomp[sl] = nc_b
        linked = np.zeros(N, dtype=bool)
        linked[pairs.ravel()] = True
        rl, rlinked = labels[rnode], linked[rnode]
        has_nb += np.bincount(rov[rlinked], minlength=n)
        big = np.zeros(B, dtype=np.int64)
        np.maximum.at(big, comp_snap, np.bincount(rl, minlength=nc))  # rovers in the largest component
        largest[sl][live] = big[live] / mb[live]
        nb[sl][live] = np.bincount(sa[rlinked], minlength=B)[live] / mb[live]
        if n_rel:
            relay_comp = np.zeros(nc, dtype=bool)
            relay_comp[labels[lnode]] = True
            to_relay[sl][live] = np.bincount(sa[relay_comp[rl]], minlength=B)[live] / mb[live]
        lam_b = lam[sl]
        lam_b[(nnb >= 2) & (nc_b > 1)] = 0.0  # lambda_2 = 0 exactly for a disconnected graph (Fiedler 1973)
        conn = np.flatnonzero((nc_b == 1) & (nnb >= 2) & (nnb <= cfg.max_nodes_lambda2))
        if conn.size:
            order = np.argsort(node_snap[i], kind="stable")
            cut = np.searchsorted(node_snap[i][order], np.arange(B + 1))
            for k in conn:
                # the snapshot's own adjacency, nodes in its order (alive rovers by index, relays)
                e = order[cut[k]:cut[k + 1]]
                a = np.zeros((nnb[k], nnb[k]))
                a[i[e] - off[k], j[e] - off[k]] = a[j[e] - off[k], i[e] - off[k]] = 1.0
                lam_b[k] = algebraic_connectivity(a)
    with np.errstate(invalid="ignore", divide="ignore"):
        per_rover = np.where(n_alive_snaps > 0, has_nb.astype(float) / n_alive_snaps, np.nan)
    arr = {"n_alive": m_s.astype(float), "n_components": ncomp.astype(float), "largest_component_fraction": largest,
           "fraction_with_neighbour": nb, "fraction_connected_to_relay": to_relay, "lambda2": lam,
           "median_nearest_km": med}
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

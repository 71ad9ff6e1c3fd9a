"""Everything the service needs from sim_core, in one place (sim_core itself is not edited).

Chunk results cross process boundaries in two parts: the per-rover arrays as JSON in Redis
(floats round-trip exactly through ``repr``) and the (n, n_obs) float32 track arrays, with the
chunk's mission-metric partials, as a compressed ``.npz`` object per chunk in the artifact store
(:mod:`service.artifacts`: a local directory or an object store), written whole.
Tracks are ~1.7 MB per 100 rovers x 80 sols; Redis memory stays small and bounded.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import io
import json
import math
import zipfile
from typing import Any

import numpy as np

import sim_core
from sim_core.constants import SOL_S
from sim_core.params import Environment, SimulationParams, from_dict, to_dict

__all__ = ["canonical", "data_version", "dedup_key", "plan_chunks", "expected_rover_sols", "chunk_payload",
           "tracks_bytes", "tracks_from_bytes", "chunk_metrics_partial", "merge_partials", "result_from_chunk",
           "partial_statistics", "chunk_summary", "PARTIAL_QUANTITIES", "precision_response", "round_params"]

_SCALARS = ("rover_steps", "wall_time_s", "completed", "provenance", "params")


def _array_fields(res) -> tuple[list[str], list[str]]:
    """Split SwarmResult's array fields: per-rover 1-D (-> JSON) and the rest (time axis, tracks -> .npz).

    Derived from the dataclass so new per-rover outputs of sim_core travel without changes here."""
    per_rover, bulk = [], []
    for f in dataclasses.fields(res):
        v = getattr(res, f.name)
        if isinstance(v, np.ndarray):
            (per_rover if v.ndim == 1 and f.name != "time_s" else bulk).append(f.name)
    return per_rover, bulk
PARTIAL_QUANTITIES = ("distance_km", "lifetime_sols", "mean_speed_elapsed_ms", "mean_speed_moving_ms", "max_speed_ms")


def canonical(body: dict[str, Any]) -> tuple[SimulationParams, dict[str, Any]]:
    """Validate with sim_core (raises ParameterError) and return the full, defaults-filled dict."""
    params = from_dict(body)
    return params, to_dict(params)


@functools.lru_cache(maxsize=16)
def _data_version(env_json: str) -> str:
    from sim_core.environment.build import build_environment

    env = from_dict({"environment": json.loads(env_json)}).environment
    terrain, climate = build_environment(env)
    return hashlib.sha256(f"{terrain.sha256}|{climate.checksum()}".encode()).hexdigest()


def data_version(env: Environment | dict) -> str:
    """Hash of the terrain file and the climate fields the run would use (cached per process)."""
    d = env if isinstance(env, dict) else to_dict(SimulationParams(environment=env))["environment"]
    return _data_version(json.dumps(d, sort_keys=True))


def code_commit() -> str:
    """Commit of the running code (:func:`sim_core.provenance.code_commit`)."""
    from sim_core.provenance import code_commit as _commit

    return _commit()


def dedup_key(canonical_params: dict[str, Any], data_ver: str) -> str:
    """Identical canonical parameters (seed included) + code version + data version -> same key."""
    blob = json.dumps({"params": canonical_params, "sim_core": sim_core.__version__, "data": data_ver},
                      sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()


def plan_chunks(n_rovers: int, chunk_rovers: int, max_chunks: int, sols_per_rover: float = 0.0,
                chunk_rover_sols: float = 0.0) -> list[tuple[int, int]]:
    """Rover ranges [start, stop) of the chunk tasks: at least ``chunk_rovers`` rovers and
    ``chunk_rover_sols`` expected rover-sols each (``sols_per_rover``: expected simulated sols of
    one rover), at most ``max_chunks`` chunks. Results never depend on the chunking."""
    size = max(chunk_rovers, math.ceil(n_rovers / max_chunks))
    if chunk_rover_sols > 0 and sols_per_rover > 0:
        size = max(size, math.ceil(chunk_rover_sols / sols_per_rover))
    return [(s, min(n_rovers, s + size)) for s in range(0, n_rovers, size)]


def expected_rover_sols(p: SimulationParams) -> float:
    """n_rovers x expected simulated sols per rover (capped by duration_sols) [rover-sol]."""
    per = p.mission.lifetime.mean_sols
    if p.mission.duration_sols is not None:
        per = min(per, p.mission.duration_sols)
    return float(p.mission.n_rovers * per)


def chunk_payload(res) -> dict[str, Any]:
    """JSON-able per-rover part of a chunk result (tracks go to :func:`tracks_bytes`)."""
    per_rover, _ = _array_fields(res)
    d: dict[str, Any] = {"arrays": {k: [str(getattr(res, k).dtype), getattr(res, k).tolist()] for k in per_rover}}
    d.update(rover_steps=int(res.rover_steps), wall_time_s=float(res.wall_time_s), provenance=res.provenance,
             n_obs=int(res.time_s.size))
    return d


#: Prefix of the metric-partial arrays stored in a chunk's .npz beside its tracks.
_PARTIAL_PREFIX = "metrics."


def chunk_metrics_partial(res, climate) -> dict[str, np.ndarray] | None:
    """The chunk's share of the per-rover mission metrics (coverage, reachability, power,
    telemetry) as flat arrays, computed on the worker beside the kernel; None when metrics are off."""
    from sim_core.metrics.mission import metrics_partial, partial_to_arrays

    if not res.params.metrics.enabled:
        return None
    return partial_to_arrays(metrics_partial(res, climate))


def tracks_bytes(res, partial: dict[str, np.ndarray] | None = None) -> bytes:
    """Tracks (and the chunk's metric partial) as one compressed .npz, in memory: the artifact
    store writes it whole (:mod:`service.artifacts`)."""
    _, bulk = _array_fields(res)
    arrays = {k: getattr(res, k) for k in bulk}
    arrays.update({_PARTIAL_PREFIX + k: v for k, v in (partial or {}).items()})
    # np.savez_compressed's zlib level 6 cost 2.4x level 1's CPU per chunk for 7 % fewer bytes
    # (400 rovers x 2 sols: 93 vs 38 ms, 666 vs 720 kB); np.load reads either
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as z:
        for k, v in arrays.items():
            with z.open(k + ".npy", "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(v), allow_pickle=False)
    return buf.getvalue()


def tracks_from_bytes(data: bytes) -> tuple[dict[str, np.ndarray], dict | None]:
    """(tracks, metrics partial or None) of a chunk's .npz bytes."""
    from sim_core.metrics.mission import partial_from_arrays

    with np.load(io.BytesIO(data)) as z:
        tracks = {k: z[k] for k in z.files if not k.startswith(_PARTIAL_PREFIX)}
        flat = {k[len(_PARTIAL_PREFIX):]: z[k] for k in z.files if k.startswith(_PARTIAL_PREFIX)}
    return tracks, (partial_from_arrays(flat) if flat else None)


def result_from_chunk(params: SimulationParams, payload: dict[str, Any], tracks: dict[str, np.ndarray]):
    from sim_core.montecarlo import SwarmResult

    arrays = {k: np.asarray(v, dtype=np.dtype(dt)) for k, (dt, v) in payload["arrays"].items()}
    return SwarmResult(params=params, **arrays, **tracks, rover_steps=int(payload["rover_steps"]),
                       wall_time_s=float(payload["wall_time_s"]), completed=True,
                       provenance=dict(payload["provenance"]))


def chunk_summary(res) -> dict[str, list[float]]:
    """Mergeable summary of a chunk for the partial statistics: (n, mean, M2) per quantity.

    Stored beside the chunk result, so a status poll reads a few numbers per chunk instead of
    every rover's arrays."""
    from sim_core.metrics.stats import per_rover_table

    table = per_rover_table(res)
    out = {}
    for q in PARTIAL_QUANTITIES:
        x = np.asarray(table[q], dtype=float)
        m = float(x.mean()) if x.size else 0.0
        out[q] = [int(x.size), m, float(((x - m) ** 2).sum())]
    return out


def precision_response(payloads: list[dict[str, Any]], response: str) -> np.ndarray:
    """Per-rover ``response`` (``sim_core.metrics.stats.per_rover_table``, the quantity
    ``sim_core.precision`` uses) of the rovers of ``payloads`` (chunk payloads in rover order),
    from the per-rover arrays they carry with their dtypes: the array the in-process batches give."""
    from types import SimpleNamespace

    from sim_core.metrics.stats import per_rover_table

    parts = []
    for pl in payloads:
        arrays = {k: np.asarray(v, dtype=np.dtype(dt)) for k, (dt, v) in pl["arrays"].items()}
        parts.append(per_rover_table(SimpleNamespace(**arrays))[response])
    return np.concatenate(parts) if parts else np.zeros(0)


def round_params(params: SimulationParams, batches: list[int] | None, stop: int) -> SimulationParams:
    """Parameters a chunk ending at rover ``stop`` runs with: a precision run's rovers of one round
    are those of a fixed run of that round's rover count (its time axis; ``sim_core.precision``)."""
    if not batches:
        return params
    from sim_core.precision import with_n_rovers

    return with_n_rovers(params, min((b for b in batches if b >= stop), default=params.mission.n_rovers))


def partial_statistics(summaries: list[dict[str, list[float]]]) -> dict[str, dict[str, Any]]:
    """Mean, std and 95 % CI of the Table-10 quantities over the rovers of the finished chunks,
    combined from :func:`chunk_summary` parts (Chan et al.'s pairwise update)."""
    if not summaries:
        return {}
    out = {}
    for q in PARTIAL_QUANTITIES:
        n, mean, m2 = 0, 0.0, 0.0
        for s in summaries:
            nb, mb, m2b = s[q]
            if nb == 0:
                continue
            d = mb - mean
            tot = n + nb
            mean += d * nb / tot
            m2 += m2b + d * d * n * nb / tot
            n = tot
        sd = math.sqrt(m2 / (n - 1)) if n > 1 else None
        half = 1.96 * sd / math.sqrt(n) if sd is not None else None
        out[q] = {"mean": mean, "std": sd, "n": n,
                  "ci95": [mean - half, mean + half] if half is not None else [None, None]}
    return out


def steps_to_sols(steps: int, dt_s: float) -> float:
    return steps * dt_s / SOL_S


def merge_partials(partials: list[dict | None]) -> dict | None:
    """Merged metrics partial of all chunks; None if any chunk has none (metrics off, or a chunk
    file written before partials existed: the aggregation then computes everything itself)."""
    from sim_core.metrics.mission import merge_metrics_partials

    return merge_metrics_partials(partials) if partials and all(p is not None for p in partials) else None


def mission_metrics(result, climate=None, partial: dict | None = None) -> dict[str, Any]:
    """Mission metrics (``sim_core.metrics.mission_metrics``) of the merged run from the chunks'
    merged partial (the network, which needs every rover at once, is computed here)."""
    from sim_core.metrics.mission import mission_metrics as metrics

    if not result.params.metrics.enabled:
        return {}
    return json.loads(json.dumps(metrics(result, climate=climate, partial=partial), default=float))

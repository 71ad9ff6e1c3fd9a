"""Celery tasks: ``run_chunk`` (rovers ``start <= i < stop`` of one run), ``render_maps`` and ``aggregate``.

No chord: the chunk that completes the set enqueues the two halves of the aggregation,
``render_maps`` (map.png, coverage.png, trajectories.nc) and ``aggregate`` (mission metrics from the
chunks' partials plus the network, stats.json, tracks.geojson, plots.png, the result); the one that finishes
last succeeds the run. Both are re-runnable (locks, recorded finished parts and a terminal-status
check make each run once); ``aggregate`` renders the maps itself if that half is neither done
nor running (a lost message), and the API's watchdog re-triggers ``aggregate`` if all chunks
are done but the run never finished (a lost message, a killed worker).
Tasks take only the run id and a chunk index: parameters come from the run record.

Answers at a chosen precision (``mission.precision.ci_halfwidth_rel``): when every chunk of a run
is done, :func:`_precision_gate` (before any aggregation) reads the per-rover response of the
finished chunks and applies ``sim_core.precision.precision_step``; if the interval is still too
wide and ``max_rovers`` not reached, it appends the chunks of the next batch (rovers ``[n, n_next)``,
in the chunk size planned at submission for max_rovers) to the run record and dispatches them
(the reaper re-dispatches them like any chunk if a message is lost), else it records the
PrecisionReport and the aggregation goes on as for a fixed run. One caller per round decides (the
``extend`` lock) and the append is a compare-and-set on the chunk list, so duplicate deliveries
never add a round twice. Rover streams do not depend on batching: the result is the fixed run of
the final rover count.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import tempfile
import time
import uuid
from pathlib import Path

import redis

from celery.exceptions import SoftTimeLimitExceeded

from .artifacts import StoreUnavailable, run_key
from .core.config import get_settings
from .models import TERMINAL
from .store import RunStore
from .worker import celery_app

log = logging.getLogger(__name__)

_store: RunStore | None = None


def store() -> RunStore:
    global _store
    if _store is None:
        s = get_settings()
        _store = RunStore.from_settings(s)
    return _store


def artifacts():
    """This process's artifact store (:mod:`service.artifacts`): the only place chunk tracks and
    products are read or written. Its failed operations count in the cluster's /metrics."""
    from . import artifacts as A

    if not _error_hook:
        from . import observe

        _error_hook.append(lambda _op: observe.record_store_error(store(), observe.HOST))
        A._on_error.append(_error_hook[0])
    return get_settings().artifact_store()


_error_hook: list = []


def chunk_key(run_id: str, index: int) -> str:
    return run_key(run_id, "chunks", f"{index:05d}.npz")


@contextlib.contextmanager
def _products_dir(run_id: str, phases: dict | None = None):
    """A private temporary directory for sim_core's product writers; its files are then put into the
    store under ``runs/<id>/`` (each object whole), and the directory removed. ``phases``: gets
    the seconds spent writing ("products") and uploading ("upload")."""
    with tempfile.TemporaryDirectory(prefix=f"tw-{run_id[:8]}-") as d:
        t = time.perf_counter()
        yield Path(d)
        t_up = time.perf_counter()
        artifacts().put_dir(run_key(run_id), d)
        if phases is not None:
            phases.update(products=t_up - t, upload=time.perf_counter() - t_up)


def problem(title: str, detail: str, status: int = 500, kind: str = "run-failed") -> dict:
    return {"type": f"https://tumbleweed.example/problems/{kind}", "title": title, "status": status, "detail": detail}


class _Canceled(Exception):
    pass


class _Deadline(Exception):
    pass


def _retrying(fn, *args, tries: int = 20, wait_s: float = 0.5):
    """Call a Redis write through a short outage (a restart): the chunk's work is not thrown away."""
    for k in range(tries):
        try:
            return fn(*args)
        except redis.RedisError:
            if k == tries - 1:
                raise
            time.sleep(wait_s)


@celery_app.task(name="tumbleweed.run_chunk", bind=True, acks_late=True, reject_on_worker_lost=True)
def run_chunk(self, run_id: str, index: int) -> str:
    """One chunk, under a lease (``P:run:{id}:lease:{index}``) renewed between kernel batches.

    A second copy of a chunk whose lease is held returns at once; a worker that dies stops
    renewing and the reaper (:mod:`service.reaper`) dispatches the chunk again. Redis errors
    never fail the run: the chunk gives up and the lease lapses."""
    try:
        return _run_chunk(self, run_id, index)
    except redis.RedisError as exc:
        log.warning("chunk %s/%d: Redis unavailable (%s); the reaper re-dispatches it", run_id, index,
                    type(exc).__name__)
        return "redis unavailable"


def _run_chunk(self, run_id: str, index: int) -> str:
    st, settings = store(), get_settings()
    rec = st.get(run_id)
    if rec is None:
        return "unknown run"
    if rec["status"] in TERMINAL:
        return rec["status"]
    if index in st.done_indices(run_id):
        _maybe_aggregate(run_id)  # redelivered after the result was stored
        return "done already"
    token = uuid.uuid4().hex
    ttl = settings.lease_ttl_s
    if not st.acquire_lease(run_id, index, token, ttl):
        return "leased elsewhere"  # another copy runs it (a redelivery beside a re-dispatch)
    try:
        return _leased_chunk(self, st, settings, rec, run_id, index, token)
    finally:
        try:
            st.release_lease(run_id, index, token)
        except redis.RedisError:
            pass  # it lapses by itself


def _leased_chunk(self, st, settings, rec, run_id, index, token) -> str:
    from sim_core.montecarlo import simulate_chunk
    from sim_core.params import from_dict

    from . import _sim_adapter as sa

    attempts = st.chunk_attempt(run_id, index)
    st.mark_started(run_id, index)
    if attempts > settings.chunk_max_attempts:
        st.transition(run_id, "failed", error=problem(
            "Chunk failed repeatedly", f"chunk {index} was started {attempts} times without finishing "
            "(worker killed, out of memory or past the hard time limit?)", kind="chunk-redelivery"))
        return "poison"
    if st.cancel_requested(run_id):
        st.transition(run_id, "canceled")
        return "canceled"
    mismatch = _data_mismatch(rec, from_dict(rec["params"]).environment)
    if mismatch:
        st.transition(run_id, "failed", error=problem("Worker data differ", f"chunk {index} refused by worker "
                      f"{self.request.hostname}: {mismatch}", kind="data-mismatch"))
        return "data mismatch"
    st.transition(run_id, "running")
    start, stop = rec["chunks"][index]
    # a precision run's chunk runs with its round's rover count (that round's time axis)
    params = sa.round_params(from_dict(rec["params"]), rec.get("precision_batches"), stop)
    dt = params.numerics.dt_s
    ttl = settings.lease_ttl_s
    # the kernel returns to Python between batches: the soft limit is checked there, with a margin
    t_start = time.monotonic()
    deadline = t_start + 0.9 * settings.soft_time_limit_s
    last = [0.0, t_start]
    why: list[str] = []

    def progress(p) -> None:
        now = time.monotonic()
        try:
            if now - last[1] > ttl / 4:  # renew the lease well before it lapses
                st.renew_lease(run_id, index, token, ttl)
                last[1] = now
            # two Redis round trips per batch add up on big runs: report at most every 0.25 s
            # (and always at the end of the chunk)
            if now - last[0] >= 0.25 or p.rovers_done >= p.rovers_total:
                last[0] = now
                st.set_progress(run_id, index, p.rovers_done, p.steps_done, p.steps_total,
                                sa.steps_to_sols(p.steps_done, dt))
                if st.cancel_requested(run_id) or st.r.hget(st.run_key(run_id), "status") in TERMINAL:
                    why.append("canceled")
                    raise StopIteration  # kernel stops after this batch
        except redis.RedisError:
            pass  # Redis restarting: keep computing, the result is written with retries
        if now > deadline and p.steps_done < p.steps_total:
            why.append("deadline")
            raise StopIteration

    try:
        if st.cancel_requested(run_id):
            raise _Canceled
        # slices of ~min(lease/4, soft limit/10) of kernel time: the lease is renewed and the
        # deadline checked inside one long rover too (bit-identical to an unsliced run)
        from sim_core.cost import STEPS_PER_S_PER_THREAD

        slice_steps = max(1, int(STEPS_PER_S_PER_THREAD * min(ttl / 4, settings.soft_time_limit_s / 10)))
        res = simulate_chunk(params, start, stop, callback=progress,
                             batch_rovers=max(1, settings.batch_rovers), slice_steps=slice_steps)
        if not res.completed:
            if why and why[-1] == "deadline":
                raise _Deadline(f"{res.rover_steps} of the chunk's steps were done")
            raise _Canceled
        # the per-rover metric families run here, in parallel across workers; only the network
        # (all rovers at once) is left for the aggregation
        from sim_core.environment.build import build_environment

        _, climate = build_environment(params.environment, params.rover.radius_m)
        t_metrics = time.monotonic()
        partial = sa.chunk_metrics_partial(res, climate)
        t_pack = time.monotonic()
        blob = sa.tracks_bytes(res, partial)
        t_put = time.monotonic()
        # whole or not at all: the aggregation never reads a half-written chunk (retried through an outage)
        artifacts().put(chunk_key(run_id, index), blob)
        payload = sa.chunk_payload(res)
        # where a chunk's time goes (bench/hosts.py sums them): kernel, metric partials, packing, store
        payload["phases_s"] = {"kernel": float(res.wall_time_s), "metrics": t_pack - t_metrics,
                               "pack": t_put - t_pack, "store": time.monotonic() - t_put,
                               "total": time.monotonic() - t_start}
        payload["worker"] = self.request.hostname  # who computed it (diagnostics; tests check sharing)
        payload["attempt"] = attempts
        payload["finished_at"] = time.time()  # [s since epoch] for the run's timeline
        _retrying(st.put_summary, run_id, index, sa.chunk_summary(res))  # first: the chunk counts as done after
        _retrying(st.put_chunk, run_id, index, payload)
        st.touch(run_id)
        from . import observe

        observe.record_chunk(st, str(self.request.hostname).rpartition("@")[2] or observe.HOST,
                             time.monotonic() - t_start)
        log.info("chunk %s/%d done: rovers %d..%d, %d rover-steps in %.2f s", run_id, index, start, stop - 1,
                 res.rover_steps, time.monotonic() - t_start)
    except _Canceled:
        st.transition(run_id, "canceled")
        return "canceled"
    except (SoftTimeLimitExceeded, _Deadline) as exc:
        st.transition(run_id, "failed", error=problem(
            "Chunk time limit exceeded", f"chunk {index} (rovers {start}..{stop - 1}) ran past its deadline "
            f"({settings.soft_time_limit_s} s soft limit){': ' + str(exc) if str(exc) else ''}; "
            "a larger numerics.dt_s or fewer rovers per run keeps chunks shorter", kind="time-limit"))
        return "time limit"
    except redis.RedisError:
        raise
    except StoreUnavailable as exc:  # past the retry window: the run fails naming the store
        log.error("chunk %s/%d: %s", run_id, index, exc)
        st.transition(run_id, "failed", error=problem("Artifact store unavailable", f"chunk {index}: {exc}",
                                                      status=503, kind="store-unavailable"))
        return "store unavailable"
    except Exception as exc:  # noqa: BLE001 - any kernel error fails the run with its message
        log.exception("chunk %s/%d failed", run_id, index)
        st.transition(run_id, "failed", error=problem("Simulation failed", f"chunk {index}: {type(exc).__name__}: {exc}"))
        return "failed"
    _maybe_aggregate(run_id)
    return "ok"


def _data_mismatch(rec: dict, env) -> str | None:
    """Why this worker must not compute the run (its terrain/climate data differ from what the API
    saw at submission: another MCD directory or MEGDR at the same path), or None."""
    want = rec.get("data_version")
    if not want:
        return None  # a record from before data versions were recorded
    from . import _sim_adapter as sa

    try:
        have = sa.data_version(env)
    except Exception as exc:  # noqa: BLE001 - e.g. the MCD directory is not on this host
        return f"it cannot load the run's terrain/climate data ({type(exc).__name__}: {exc})"
    if have == want:
        return None
    where = ", ".join(f"{k}={v}" for k, v in (("environment.terrain", getattr(env, "terrain", None)),
                                              ("environment.mcd_dir", getattr(env, "mcd_dir", None))) if v)
    return (f"its terrain/climate data (checksum {have[:12]}) differ from the API's ({want[:12]})"
            f"{' for ' + where if where else ''}; every worker host needs the same data files at the configured paths")


def _precision_decided(rec: dict) -> bool:
    rep = rec.get("precision_report")
    return bool(rep) and bool(rec["chunks"]) and rep.get("n_rovers") == rec["chunks"][-1][1]


def _precision_gate(st: RunStore, run_id: str, rec: dict) -> bool:
    """True when the run may be aggregated: no precision target, or its last round met the target
    (or ``max_rovers``), the PrecisionReport recorded. Otherwise False: the next batch was appended
    and dispatched here, another caller is deciding this round, or not every chunk is done.

    Under the ``extend`` lock, with the record re-read; the append itself is a compare-and-set on
    the chunk count (:meth:`RunStore.extend_run`), so a lapsed lock cannot add a round twice. A
    decider that dies leaves the round undecided: the reaper's (or the API watchdog's) aggregate
    re-trigger, which comes once every chunk is done, runs this gate again."""
    pr = (rec["params"].get("mission") or {}).get("precision") or {}
    if pr.get("ci_halfwidth_rel") is None:
        return True
    if _precision_decided(rec):
        return True
    settings = get_settings()
    if not st.try_lock(run_id, "extend", max(10, int(2 * settings.lease_ttl_s))):
        return False
    try:
        rec = st.get(run_id)
        if rec is None or rec["status"] in TERMINAL or st.cancel_requested(run_id):
            return False
        if _precision_decided(rec):
            return True
        return _precision_round(st, run_id, rec)
    finally:
        st.unlock(run_id, "extend")


def _precision_round(st: RunStore, run_id: str, rec: dict) -> bool:
    """Decide one round (the ``extend`` lock held): record the report (True) or extend (False)."""
    from sim_core.params import from_dict
    from sim_core.precision import precision_report, precision_step, with_n_rovers

    from . import _sim_adapter as sa

    chunks = rec["chunks"]
    payloads = st.chunk_results(run_id)
    if any(i not in payloads for i in range(len(chunks))):
        return False  # not every chunk is done (a stale caller)
    params = from_dict(rec["params"])
    pr = params.mission.precision
    n = chunks[-1][1]
    batches = rec.get("precision_batches") or [n]
    x = sa.precision_response([payloads[i] for i in range(len(chunks))], pr.response)  # rover order
    mean, half, rel, want = precision_step(x, pr, batches[0])
    if want is None:
        st.record_precision(run_id, precision_report(pr, mean, half, rel, batches).to_dict())
        return True
    # the chunk size planned at submission for the worst case (max_rovers): max_chunks holds even there
    size = int(rec.get("precision_chunk_rovers") or (chunks[0][1] - chunks[0][0]))
    new = [[a, min(want, a + size)] for a in range(n, want, size)]
    grown = {**rec["params"], "mission": {**rec["params"]["mission"], "n_rovers": int(want)}}
    last = {"n_rovers": n, "mean": mean, "halfwidth": half, "achieved_rel": rel}
    if st.extend_run(run_id, len(chunks), [*chunks, *new], grown, [*batches, int(want)],
                     sa.expected_rover_sols(with_n_rovers(params, want)), last):
        q = get_settings().queue
        for i in range(len(chunks), len(chunks) + len(new)):
            run_chunk.apply_async((run_id, i), queue=q)
        log.info("run %s: precision %.4g > %.4g after %d rovers: %d more", run_id, rel, pr.ci_halfwidth_rel, n,
                 want - n)
    return False


def _maybe_aggregate(run_id: str) -> None:
    """Every chunk of the run done (the chunk list read afresh: a precision round may have grown
    it): the precision gate, then the two halves of the aggregation."""
    st = store()
    rec = st.get(run_id)
    if rec is None or rec["status"] in TERMINAL:
        return
    if st.chunks_done(run_id) >= len(rec["chunks"]):
        if not _precision_gate(st, run_id, rec):
            return  # more rovers: the new chunks finish the run
        st.reset_aggregate_request(run_id)
        # two halves that run in parallel where two workers are free: the maps and the netCDF need
        # only the tracks and coverage partials; metrics, statistics, GeoJSON and plots go with the result
        q = get_settings().queue
        render_maps.apply_async((run_id,), queue=q)
        aggregate.apply_async((run_id,), queue=q)


#: Parts of the aggregation; the run succeeds when both are done (whichever finishes last).
FINISH_PARTS = ("summary", "maps")


def _merged_run(run_id: str, rec: dict, payloads: dict):
    """(params, merged SwarmResult, per-chunk metric partials) of a run whose chunks are all done."""
    from sim_core.montecarlo import merge_results
    from sim_core.params import from_dict
    from sim_core.precision import pad_tracks

    from . import _sim_adapter as sa

    params = from_dict(rec["params"])
    parts, partials = [], []
    for i in range(len(rec["chunks"])):
        tracks, partial = sa.tracks_from_bytes(artifacts().get(chunk_key(run_id, i)))
        parts.append(sa.result_from_chunk(params, payloads[i], tracks))
        partials.append(partial)
    # the rounds of a precision run have growing time axes: earlier rounds' tracks are NaN-padded
    # to the last (longest) axis, which is what a fixed run of the final rover count holds there
    longest = max(parts, key=lambda r: r.time_s.size)
    parts = [r if r.time_s.size == longest.time_s.size else
             dataclasses.replace(pad_tracks(r, longest.time_s.size), time_s=longest.time_s) for r in parts]
    return params, merge_results(parts), partials


def _render(run_id: str, rec: dict, payloads: dict, host: str, run=None) -> None:
    """The map half: map.png, coverage.png, trajectories.nc. Call with the ``render`` lock held."""
    from sim_core.environment.build import build_environment
    from sim_core.metrics.coverage import merge_coverage
    from sim_core.products import save_map_products, save_summary_products

    t, t_epoch = time.perf_counter(), time.time()
    # ``run``: the aggregation's own (params, merged, partials) when it draws the maps itself, so the
    # chunk tracks are not read from the store a second time
    params, merged, partials = run or _merged_run(run_id, rec, payloads)
    phases = {"read": time.perf_counter() - t}
    terrain, _ = build_environment(params.environment, params.rover.radius_m)
    coverage = merge_coverage([p["coverage"] for p in partials]) \
        if partials and all(p is not None and "coverage" in p for p in partials) else None
    with _products_dir(run_id, phases) as d:
        save_map_products(merged, d, terrain, coverage)
        # trajectories.nc needs the tracks and terrain only: written in this half, beside the metrics
        # of the other, it balances the two (default run: 3.0 / 3.7 s instead of 4.5 / 2.2 s; 10 000
        # rovers x 2 sols: 5.8 / 6.6 s instead of 9.1 / 3.2 s)
        save_summary_products(merged, d, terrain=terrain, products=("trajectories",))
    store().finish_part_done(run_id, "maps", {"worker": host, "started_at": t_epoch,
                                              "wall_time_s": time.perf_counter() - t, "phases_s": phases})


def _summed_phases(phases) -> dict[str, float]:
    total: dict[str, float] = {}
    for ph in phases:
        for k, v in (ph or {}).items():
            total[k] = total.get(k, 0.0) + float(v)
    return total


def _try_complete(run_id: str) -> bool:
    """Succeed the run if both halves are done (atomic: of two racing callers one wins)."""
    st = store()
    parts = st.finished_parts(run_id)
    result = st.pending_result(run_id)
    if result is None or any(p not in parts for p in FINISH_PARTS):
        return False
    result["provenance"]["finish"] = parts
    return st.transition(run_id, "succeeded", result=result)


@celery_app.task(name="tumbleweed.render_maps", bind=True, acks_late=True, reject_on_worker_lost=True)
def render_maps(self, run_id: str) -> str:
    st, settings = store(), get_settings()
    rec = st.get(run_id)
    if rec is None or rec["status"] in TERMINAL:
        return "nothing to do"
    if "maps" in st.finished_parts(run_id):
        return "done already"
    payloads = st.chunk_results(run_id)
    if len(payloads) < len(rec["chunks"]):
        return "chunks missing"
    if st.cancel_requested(run_id):
        st.transition(run_id, "canceled")
        return "canceled"
    if not _precision_gate(st, run_id, rec):
        return "precision: more rovers"
    if not st.try_lock(run_id, "render", settings.hard_time_limit_s):
        return "locked"
    try:
        if "maps" not in st.finished_parts(run_id):
            _render(run_id, rec, payloads, self.request.hostname)
    except Exception as exc:  # noqa: BLE001
        log.exception("rendering of %s failed", run_id)
        st.transition(run_id, "failed", error=problem("Rendering failed", f"{type(exc).__name__}: {exc}"))
        return "failed"
    finally:
        st.unlock(run_id, "render")
    return "succeeded" if _try_complete(run_id) else "maps done"


@celery_app.task(name="tumbleweed.aggregate", bind=True, acks_late=True, reject_on_worker_lost=True)
def aggregate(self, run_id: str) -> str:
    from sim_core.environment.build import build_environment
    from sim_core.metrics import swarm_statistics
    from sim_core.products import PRODUCT_FILES, SUMMARY_PRODUCTS, save_summary_products

    from . import _sim_adapter as sa

    st, settings = store(), get_settings()
    rec = st.get(run_id)
    if rec is None or rec["status"] in TERMINAL:
        return "nothing to do"
    n_chunks = len(rec["chunks"])
    payloads = st.chunk_results(run_id)
    if len(payloads) < n_chunks:
        return "chunks missing"
    if not st.try_lock_aggregate(run_id, settings.hard_time_limit_s):
        return "locked"
    t_start, t_epoch = time.perf_counter(), time.time()
    try:
        if st.cancel_requested(run_id):
            st.transition(run_id, "canceled")
            return "canceled"
        if not _precision_gate(st, run_id, rec):  # a re-triggered aggregate decides an undecided round
            return "precision: more rovers"
        rec = st.get(run_id) or rec  # with the precision report, if the gate just recorded it
        merged_run = None
        if "summary" not in st.finished_parts(run_id) or st.pending_result(run_id) is None:
            merged_run = params, merged, partials = _merged_run(run_id, rec, payloads)
            phases = {"read": time.perf_counter() - t_start}
            _, climate = build_environment(params.environment, params.rover.radius_m)
            partial = sa.merge_partials(partials)
            metrics = sa.mission_metrics(merged, climate, partial)  # once: stats.json and the result share it
            phases["metrics"] = time.perf_counter() - t_start - phases["read"]
            with _products_dir(run_id, phases) as d:  # trajectories.nc: the map half (_render)
                save_summary_products(merged, d, climate=climate, metrics=metrics or None,
                                      products=tuple(k for k in SUMMARY_PRODUCTS if k != "trajectories"))
            # enough to reproduce the run exactly: code, data identities, chunking, who ran what
            provenance = {**merged.provenance, "code_commit": sa.code_commit(),
                          "climate_sha256": climate.checksum(), "data_version": sa.data_version(params.environment),
                          "seed": params.seed, "chunks": rec["chunks"],
                          "workers": sorted({str(payloads[i].get("worker")) for i in range(n_chunks)}),
                          "chunk_wall_time_s": [payloads[i].get("wall_time_s") for i in range(n_chunks)],
                          # summed over the chunks: kernel, metric partials, packing, store, total
                          "chunk_phases_s": _summed_phases(payloads[i].get("phases_s") for i in range(n_chunks)),
                          "chunks_finished_at": [payloads[i].get("finished_at") for i in range(n_chunks)],
                          "aggregated_by": self.request.hostname}
            if rec.get("precision_report"):  # how many rovers the precision target took
                provenance["precision_batches"] = rec["precision_report"]["batches"]
            result = {"statistics": swarm_statistics(merged), "metrics": metrics,
                      "provenance": provenance, "wall_time_s": merged.wall_time_s,
                      "rover_steps": merged.rover_steps,
                      "artifacts": {"trajectories": PRODUCT_FILES["trajectories"], "map": PRODUCT_FILES["map"]}}
            if rec.get("precision_report"):
                result["precision"] = rec["precision_report"]
            st.r.hincrby(st.run_key(run_id), "aggregations", 1)
            st.put_pending_result(run_id, result)
            st.finish_part_done(run_id, "summary", {"worker": self.request.hostname, "started_at": t_epoch,
                                                    "wall_time_s": time.perf_counter() - t_start,
                                                    "phases_s": phases})
        # the map half is done, running elsewhere, or (lost message, busy queue) done here
        if "maps" not in st.finished_parts(run_id) and st.try_lock(run_id, "render", settings.hard_time_limit_s):
            try:
                if "maps" not in st.finished_parts(run_id):
                    _render(run_id, rec, payloads, self.request.hostname, merged_run)
            finally:
                st.unlock(run_id, "render")
        return "succeeded" if _try_complete(run_id) else "summary done"
    except Exception as exc:  # noqa: BLE001
        log.exception("aggregation of %s failed", run_id)
        st.transition(run_id, "failed", error=problem("Aggregation failed", f"{type(exc).__name__}: {exc}"))
        return "failed"
    finally:
        st.unlock_aggregate(run_id)

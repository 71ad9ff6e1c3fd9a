"""The reaper: no run stays queued or running for ever.

It walks the live runs (``P:live``) every ``reaper_interval_s`` — in every worker main process
and in the API, one pass at a time across the deployment (a Redis lock) — independent of
Celery's visibility timeout:

* a chunk that started since its last dispatch but holds no lease any more lost its worker
  (main or pool process killed, hard time limit, Redis restart, lost connection): dispatched
  again, or, after ``chunk_max_attempts`` starts, the run fails naming the chunk;
* a chunk not started ``dispatch_grace_s`` after its dispatch while the broker queue is empty
  lost its message: dispatched again;
* every chunk done but the run not finished (lost aggregation message, killed aggregator):
  the aggregation is enqueued again after ``aggregate_stale_s``;
* a run whose cancel flag is set ends as canceled; a run that ended or whose record expired
  leaves the live index and its owner's active set (the per-key quota);
* retention: listed runs whose record expired leave the list and lose their artifacts; above
  ``artifacts_budget_bytes`` the oldest unpinned finished runs are purged.

Re-dispatching is always safe: chunks are idempotent (per-rover seeds, set-if-absent results)
and a second copy of a chunk whose lease is held returns at once.
"""

from __future__ import annotations

import logging
import threading
import time

from .models import TERMINAL
from .observe import record_redispatch
from .store import RunStore

__all__ = ["reap_once", "start_reaper", "sweep_retention"]

log = logging.getLogger(__name__)


def _problem(title: str, detail: str, kind: str) -> dict:
    return {"type": f"https://tumbleweed.example/problems/{kind}", "title": title, "status": 500, "detail": detail}


def reap_once(st: RunStore, queue, settings) -> dict[str, int]:
    """One pass over the live runs; returns counts of what it did (for logs and tests)."""
    done = {"redispatched": 0, "failed": 0, "canceled": 0, "forgotten": 0, "aggregations": 0}
    now = time.time()
    qlen: int | None = None
    for run_id, owner in st.live().items():
        rec = st.get(run_id)
        if rec is None or rec["status"] in TERMINAL:
            st.forget_live(run_id, owner)
            done["forgotten"] += 1
            continue
        if rec["cancel_requested"] or st.cancel_requested(run_id):
            if st.transition(run_id, "canceled"):
                done["canceled"] += 1
            continue
        n = len(rec["chunks"])
        finished = st.done_indices(run_id)
        if len(finished) >= n:
            if not st.aggregate_locked(run_id) and \
                    now - float(rec.get("aggregate_requested_at") or 0.0) > settings.aggregate_stale_s:
                st.reset_aggregate_request(run_id)
                queue.enqueue_aggregate(run_id)
                done["aggregations"] += 1
            continue
        todo = [i for i in range(n) if i not in finished]
        alive = st.leases_alive(run_id, todo)
        dispatched, started, attempts = st.dispatch_times(run_id), st.start_times(run_id), st.attempts(run_id)
        again: list[int] = []
        for i in todo:
            if alive[i]:
                continue
            d = dispatched.get(i, rec["created_at"])
            s = started.get(i)
            if s is not None and s >= d:  # started since its last dispatch, lease lapsed: the worker is gone
                if attempts.get(i, 0) >= settings.chunk_max_attempts:
                    if st.transition(run_id, "failed", error=_problem(
                            "Chunk lost repeatedly",
                            f"chunk {i} (rovers {rec['chunks'][i][0]}..{rec['chunks'][i][1] - 1}) was started "
                            f"{attempts.get(i, 0)} times and each time its worker stopped renewing the lease "
                            f"(killed, out of memory, past the hard time limit of {settings.hard_time_limit_s} s, "
                            "or cut off from Redis)", "chunk-lost")):
                        done["failed"] += 1
                    break
                again.append(i)
            elif now - d > settings.dispatch_grace_s:
                if qlen is None:
                    qlen = queue.queue_length()
                if qlen == 0:  # nothing waits in the broker: the message is gone
                    again.append(i)
        cur = st.get(run_id) if again else None
        if cur is not None and cur["status"] not in TERMINAL:
            st.mark_dispatched(run_id, again)
            for i in again:
                queue.enqueue_chunk(run_id, i)
            done["redispatched"] += len(again)
            record_redispatch(st, len(again))
            log.warning("reaper: run %s chunks %s dispatched again", run_id, again)
    sweep_retention(st, settings, now)
    return done


def sweep_retention(st: RunStore, settings, now: float | None = None) -> int:
    """Trim the run list and artifacts of expired runs; enforce the storage budget (in the artifact
    store, whichever backend). Returns runs removed."""
    from .artifacts import run_key

    now = time.time() if now is None else now
    store = settings.artifact_store()
    removed = 0
    for run_id in st.expired_ids(now - settings.run_ttl_s):
        if not st.exists(run_id):  # the record expired: the list entry and the objects follow it
            st.unlist(run_id)
            store.delete_prefix(run_key(run_id))
            removed += 1
    budget = settings.artifacts_budget_bytes
    if budget:
        sizes = store.usage("runs")
        total = sum(sizes.values())
        for run_id in st.oldest():  # oldest first
            if total <= budget:
                break
            if run_id not in sizes or st.pinned(run_id):
                continue
            rec = st.get(run_id)
            if rec is not None and rec["status"] not in TERMINAL:
                continue
            st.purge(run_id)
            store.delete_prefix(run_key(run_id))
            total -= sizes.pop(run_id)
            removed += 1
    return removed


def start_reaper(st: RunStore, queue, settings, name: str = "reaper") -> threading.Event:
    """A daemon thread running :func:`reap_once` every ``reaper_interval_s``; set the event to stop it."""
    stop = threading.Event()

    def loop() -> None:
        while not stop.wait(settings.reaper_interval_s):
            try:
                if st.try_reaper_lock(settings.reaper_interval_s):
                    out = reap_once(st, queue, settings)
                    if any(out.values()):
                        log.info("reaper: %s", out)
            except Exception as exc:  # noqa: BLE001 - Redis or broker down: try again next interval
                log.warning("reaper pass failed: %s", type(exc).__name__)

    threading.Thread(target=loop, name=name, daemon=True).start()
    return stop

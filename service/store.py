"""Run records in Redis under the service's own keys (independent of Celery result expiry).

Keys (``P`` = ``settings.key_prefix``)::

    P:run:{id}              hash: owner, status, target_status, params (JSON), chunks (JSON [[start, stop], ...]),
                            created_at/started_at/finished_at/updated_at (epoch s), error (JSON), result (JSON)
    P:run:{id}:chunks       hash chunk index -> chunk result JSON, written set-if-absent (HSETNX)
    P:run:{id}:progress     hash chunk index -> {"rovers_done", "steps_done", "steps_total"} JSON
    P:run:{id}:attempts     hash chunk index -> deliveries (poison-message cap)
    P:run:{id}:cancel       cooperative-cancel flag, checked by the kernel callback between batches
    P:run:{id}:agg          aggregation lock (SET NX EX)
    P:runs                  sorted set id -> created_at (listing)
    P:dedup:{sha256}        canonical params + seed + code + data version -> run id
    P:idem:{owner}:{key}    Idempotency-Key -> {"id", "fingerprint"}
    P:active:{owner}        set of queued/running run ids (per-key cap)
    P:live                  hash run id -> owner of every queued/running run (what the reaper walks)
    P:run:{id}:dispatch     hash chunk index -> epoch s of its last dispatch (enqueue)
    P:run:{id}:started      hash chunk index -> epoch s of its last start on a worker
    P:run:{id}:lease:{i}    chunk lease (SET NX EX lease_ttl_s), renewed by the running chunk between batches
    P:run:{id}:interest     set of other owners whose submissions deduplicated onto this run
    P:run:{id}:pinned       retention pin (no expiry, never purged by the disk budget)
    P:run:{id}:extend       precision-round lock (SET NX EX): one caller decides whether the run grows

A run with ``mission.precision.ci_halfwidth_rel`` set grows by rounds: ``precision_batches`` (JSON, the
planned rover count after each batch), ``precision_chunk_rovers`` (chunk size of later batches), ``precision_last`` (JSON, the interval after the last finished
round), ``precision_report`` (JSON, the PrecisionReport once the run stops growing) and ``extensions``
(rounds appended) in the run hash; ``chunks`` and ``params.mission.n_rovers`` grow with each round.

Every run key expires after ``run_ttl_s``. Status changes go through one Lua script so a
terminal status (succeeded, failed, canceled) is never overwritten.
"""

from __future__ import annotations

import json
import math
import time
import uuid
from typing import Any

import redis

from .models import TERMINAL

__all__ = ["RunStore", "json_safe"]

_TRANSITION = """
local s = redis.call('HGET', KEYS[1], 'status')
if not s then return 0 end
if s == 'succeeded' or s == 'failed' or s == 'canceled' then return 0 end
local new = ARGV[1]
if new == s then return 0 end
if new == 'running' and s ~= 'queued' then return 0 end
redis.call('HSET', KEYS[1], 'status', new, 'updated_at', ARGV[2])
if new == 'running' then redis.call('HSETNX', KEYS[1], 'started_at', ARGV[2]) end
if new == 'succeeded' or new == 'failed' or new == 'canceled' then
  redis.call('HSET', KEYS[1], 'finished_at', ARGV[2])
  redis.call('SREM', KEYS[2], ARGV[3])
  redis.call('HDEL', KEYS[3], ARGV[3])
end
for i = 4, #ARGV, 2 do redis.call('HSET', KEYS[1], ARGV[i], ARGV[i + 1]) end
return 1
"""


# renew (or re-take) a lease unless another holder has it
_LEASE_RENEW = """
local v = redis.call('GET', KEYS[1])
if v and v ~= ARGV[1] then return 0 end
redis.call('SET', KEYS[1], ARGV[1], 'PX', ARGV[2])
return 1
"""
_LEASE_RELEASE = """
if redis.call('GET', KEYS[1]) == ARGV[1] then return redis.call('DEL', KEYS[1]) end
return 0
"""


# append the chunks of a precision round: only if the chunk list still has ARGV[1] entries (of racing
# callers exactly one wins) and the run is live and not being canceled; the new chunks count as dispatched
_EXTEND = """
local cur = redis.call('HGET', KEYS[1], 'chunks')
if not cur or #cjson.decode(cur) ~= tonumber(ARGV[1]) then return 0 end
local s = redis.call('HGET', KEYS[1], 'status')
if s == 'succeeded' or s == 'failed' or s == 'canceled' then return 0 end
if redis.call('EXISTS', KEYS[3]) == 1 or redis.call('HEXISTS', KEYS[1], 'precision_report') == 1 then return 0 end
redis.call('HSET', KEYS[1], 'chunks', ARGV[2], 'params', ARGV[3], 'precision_batches', ARGV[4],
           'rover_sols_total', ARGV[5], 'precision_last', ARGV[6], 'updated_at', ARGV[7])
redis.call('HINCRBY', KEYS[1], 'extensions', 1)
for i = 9, #ARGV do redis.call('HSET', KEYS[2], ARGV[i], ARGV[7]) end
redis.call('EXPIRE', KEYS[2], tonumber(ARGV[8]))
return 1
"""


def json_safe(obj: Any) -> Any:
    """NaN/inf -> None, recursively (JSON has no NaN; ci95 of a single rover is NaN)."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


class RunStore:
    def __init__(self, url: str, prefix: str = "tw", ttl_s: int = 30 * 86400, client: redis.Redis | None = None,
                 **redis_kwargs):
        # redis_kwargs: TLS options of a rediss:// URL (Settings.redis_kwargs); password/ACL user ride in the URL
        self.r = client or redis.Redis.from_url(url, decode_responses=True, socket_timeout=10, socket_connect_timeout=5,
                                                health_check_interval=30, **redis_kwargs)
        self.p = prefix
        self.ttl = ttl_s
        self._transition = self.r.register_script(_TRANSITION)
        self._lease_renew = self.r.register_script(_LEASE_RENEW)
        self._lease_release = self.r.register_script(_LEASE_RELEASE)
        self._extend = self.r.register_script(_EXTEND)

    @classmethod
    def from_settings(cls, settings) -> "RunStore":
        return cls(settings.redis_url, settings.key_prefix, settings.run_ttl_s, **settings.redis_kwargs())

    # ------------------------------------------------------------------ keys
    def k(self, *parts: str) -> str:
        return ":".join((self.p, *parts))

    def run_key(self, run_id: str, *sub: str) -> str:
        return self.k("run", run_id, *sub)

    def _run_keys(self, run_id: str) -> list[str]:
        return [self.run_key(run_id), *(self.run_key(run_id, s) for s in ("chunks", "progress", "attempts", "cancel",
                                                                          "finished", "pending", "dispatch", "started",
                                                                          "summaries", "interest", "pinned"))]

    # ------------------------------------------------------------------ create / read
    def create(self, *, owner: str, params: dict, chunks: list[tuple[int, int]], dedup_key: str,
               rover_sols_total: float, run_id: str | None = None, labels: dict | None = None,
               rover_steps_total: float = 0.0, data_version: str | None = None) -> str:
        run_id = run_id or uuid.uuid4().hex
        now = time.time()
        rec = {"id": run_id, "owner": owner, "status": "queued", "target_status": "succeeded",
               "params": json.dumps(params, sort_keys=True), "chunks": json.dumps([list(c) for c in chunks]),
               "dedup_key": dedup_key, "rover_sols_total": repr(float(rover_sols_total)),
               "rover_steps_total": repr(float(rover_steps_total)),
               "created_at": repr(now), "updated_at": repr(now), "labels": json.dumps(labels or {}, sort_keys=True)}
        if data_version:  # terrain + climate checksum the API saw: every worker must compute on the same data
            rec["data_version"] = data_version
        pipe = self.r.pipeline()
        pipe.hset(self.run_key(run_id), mapping=rec)
        pipe.expire(self.run_key(run_id), self.ttl)
        pipe.zadd(self.k("runs"), {run_id: now})
        pipe.sadd(self.k("active", owner), run_id)
        pipe.hset(self.k("live"), run_id, owner)
        pipe.execute()
        return run_id

    def get(self, run_id: str) -> dict | None:
        raw = self.r.hgetall(self.run_key(run_id))
        if not raw:
            return None
        rec: dict[str, Any] = dict(raw)
        for f in ("params", "chunks", "error", "result", "labels", "precision_batches", "precision_last",
                  "precision_report"):
            if f in rec:
                rec[f] = json.loads(rec[f])
        for f in ("created_at", "updated_at", "started_at", "finished_at", "rover_sols_total", "rover_steps_total"):
            if f in rec:
                rec[f] = float(rec[f])
        rec["cancel_requested"] = rec.get("cancel_requested") == "1"
        return rec

    def list(self, offset: int, limit: int) -> tuple[list[str], int]:
        total = self.r.zcard(self.k("runs"))
        return list(self.r.zrevrange(self.k("runs"), offset, offset + limit - 1)), total

    def active_count(self, owner: str) -> int:
        return int(self.r.scard(self.k("active", owner)))

    def active_ids(self, owner: str) -> list[str]:
        return list(self.r.smembers(self.k("active", owner)))

    def inflight_rover_steps(self, owner: str) -> float:
        """Estimated steps of the owner's queued + running runs (per-key admission)."""
        ids = self.active_ids(owner)
        if not ids:
            return 0.0
        pipe = self.r.pipeline()
        for i in ids:
            pipe.hmget(self.run_key(i), "rover_steps_total", "status")
        total = 0.0
        for steps, status in pipe.execute():
            if status is not None and status not in TERMINAL:
                total += float(steps or 0.0)
        return total

    def live(self) -> dict[str, str]:
        """run id -> owner of every run the service still considers queued or running."""
        return dict(self.r.hgetall(self.k("live")))

    def forget_live(self, run_id: str, owner: str) -> None:
        """Drop a run that ended or expired from the live index and its owner's active set."""
        pipe = self.r.pipeline()
        pipe.hdel(self.k("live"), run_id)
        pipe.srem(self.k("active", owner), run_id)
        pipe.execute()

    # ------------------------------------------------------------------ teams
    def add_interest(self, run_id: str, owner: str) -> None:
        key = self.run_key(run_id, "interest")
        self.r.sadd(key, owner)
        self.r.expire(key, self.ttl)

    def withdraw_interest(self, run_id: str, owner: str) -> bool:
        return bool(self.r.srem(self.run_key(run_id, "interest"), owner))

    def interested(self, run_id: str) -> set[str]:
        return set(self.r.smembers(self.run_key(run_id, "interest")))

    # ------------------------------------------------------------------ retention
    def pin(self, run_id: str) -> None:
        pipe = self.r.pipeline()
        pipe.set(self.run_key(run_id, "pinned"), "1")
        for k in self._run_keys(run_id):
            pipe.persist(k)
        pipe.execute()

    def unpin(self, run_id: str) -> None:
        pipe = self.r.pipeline()
        pipe.delete(self.run_key(run_id, "pinned"))
        for k in self._run_keys(run_id):
            pipe.expire(k, self.ttl)
        pipe.execute()

    def set_labels(self, run_id: str, labels: dict) -> None:
        self.r.hset(self.run_key(run_id), mapping={"labels": json.dumps(labels, sort_keys=True),
                                                   "updated_at": repr(time.time())})

    def pinned(self, run_id: str) -> bool:
        return bool(self.r.exists(self.run_key(run_id, "pinned")))

    def purge(self, run_id: str) -> None:
        """Remove a run's record and every key of it (the caller removes its artifacts)."""
        owner = self.r.hget(self.run_key(run_id), "owner") or ""
        dkey = self.r.hget(self.run_key(run_id), "dedup_key")
        pipe = self.r.pipeline()
        pipe.delete(*self._run_keys(run_id), self.run_key(run_id, "agg"), self.run_key(run_id, "render"))
        pipe.zrem(self.k("runs"), run_id)
        pipe.srem(self.k("active", owner), run_id)
        pipe.hdel(self.k("live"), run_id)
        pipe.execute()
        if dkey and self.r.get(self.k("dedup", dkey)) == run_id:
            self.r.delete(self.k("dedup", dkey))

    def expired_ids(self, older_than: float, limit: int = 500) -> list[str]:
        """Listed runs created before ``older_than`` [epoch s] (candidates for trimming the list)."""
        return list(self.r.zrangebyscore(self.k("runs"), "-inf", older_than, start=0, num=limit))

    def exists(self, run_id: str) -> bool:
        return bool(self.r.exists(self.run_key(run_id)))

    def unlist(self, run_id: str) -> None:
        self.r.zrem(self.k("runs"), run_id)

    def oldest(self, limit: int = 1000) -> list[str]:
        return list(self.r.zrange(self.k("runs"), 0, limit - 1))

    # ------------------------------------------------------------------ dedup / idempotency
    def claim_dedup(self, dedup_key: str, run_id: str) -> str | None:
        """Register ``run_id`` for ``dedup_key``; return the id already registered, if any."""
        key = self.k("dedup", dedup_key)
        if self.r.set(key, run_id, nx=True, ex=self.ttl):
            return None
        return self.r.get(key)

    def find_dedup(self, dedup_key: str) -> str | None:
        return self.r.get(self.k("dedup", dedup_key))

    def replace_dedup(self, dedup_key: str, old_id: str, new_id: str) -> bool:
        """Point ``dedup_key`` at ``new_id`` if it still points at ``old_id`` (a failed/canceled run)."""
        key = self.k("dedup", dedup_key)
        with self.r.pipeline() as pipe:
            try:
                pipe.watch(key)
                if pipe.get(key) != old_id:
                    return False
                pipe.multi()
                pipe.set(key, new_id, ex=self.ttl)
                pipe.execute()
                return True
            except redis.WatchError:
                return False

    def idempotency_get(self, owner: str, key: str) -> dict | None:
        raw = self.r.get(self.k("idem", owner, key))
        return json.loads(raw) if raw else None

    def idempotency_bind(self, owner: str, key: str, run_id: str, fingerprint: str, ttl_s: int) -> None:
        self.r.set(self.k("idem", owner, key), json.dumps({"id": run_id, "fingerprint": fingerprint}), ex=ttl_s)

    def idempotency_claim(self, owner: str, key: str, run_id: str, fingerprint: str, ttl_s: int) -> dict | None:
        """Bind ``key`` to ``run_id``; return the earlier binding instead if there is one."""
        val = json.dumps({"id": run_id, "fingerprint": fingerprint})
        if self.r.set(self.k("idem", owner, key), val, nx=True, ex=ttl_s):
            return None
        return self.idempotency_get(owner, key)

    def delete_unstarted(self, run_id: str, owner: str) -> None:
        """Remove a record that lost a creation race (it was never enqueued)."""
        pipe = self.r.pipeline()
        pipe.delete(*self._run_keys(run_id))
        pipe.zrem(self.k("runs"), run_id)
        pipe.srem(self.k("active", owner), run_id)
        pipe.hdel(self.k("live"), run_id)
        pipe.execute()

    def forget_idempotency(self, owner: str, key: str, run_id: str) -> None:
        """Drop an Idempotency-Key binding to ``run_id`` (a submission that failed is never replayed)."""
        cur = self.idempotency_get(owner, key)
        if cur is not None and cur.get("id") == run_id:
            self.r.delete(self.k("idem", owner, key))

    def release_dedup(self, dedup_key: str, run_id: str) -> None:
        key = self.k("dedup", dedup_key)
        if self.r.get(key) == run_id:
            self.r.delete(key)

    # ------------------------------------------------------------------ status
    def transition(self, run_id: str, status: str, **fields: Any) -> bool:
        rec_owner = self.r.hget(self.run_key(run_id), "owner") or ""
        args: list[Any] = [status, repr(time.time()), run_id]
        for k, v in fields.items():
            args += [k, v if isinstance(v, str) else json.dumps(json_safe(v), sort_keys=True)]
        ok = bool(self._transition(keys=[self.run_key(run_id), self.k("active", rec_owner), self.k("live")],
                                   args=args))
        if ok and status in TERMINAL:
            self.r.expire(self.run_key(run_id), self.ttl)
        return ok

    def request_cancel(self, run_id: str) -> None:
        pipe = self.r.pipeline()
        pipe.set(self.run_key(run_id, "cancel"), "1", ex=self.ttl)
        pipe.hset(self.run_key(run_id), mapping={"cancel_requested": "1", "target_status": "canceled",
                                                 "updated_at": repr(time.time())})
        pipe.execute()

    def cancel_requested(self, run_id: str) -> bool:
        return bool(self.r.exists(self.run_key(run_id, "cancel")))

    # ------------------------------------------------------------------ chunks
    def chunk_attempt(self, run_id: str, index: int) -> int:
        key = self.run_key(run_id, "attempts")
        n = int(self.r.hincrby(key, str(index), 1))
        self.r.expire(key, self.ttl)
        return n

    def attempts(self, run_id: str) -> dict[int, int]:
        return {int(k): int(v) for k, v in self.r.hgetall(self.run_key(run_id, "attempts")).items()}

    # leases: a chunk on a worker holds P:run:{id}:lease:{i}; the reaper re-dispatches when it lapses
    def lease_key(self, run_id: str, index: int) -> str:
        return self.run_key(run_id, "lease", str(index))

    def acquire_lease(self, run_id: str, index: int, token: str, ttl_s: float) -> bool:
        return bool(self.r.set(self.lease_key(run_id, index), token, nx=True, px=int(ttl_s * 1000)))

    def renew_lease(self, run_id: str, index: int, token: str, ttl_s: float) -> bool:
        return bool(self._lease_renew(keys=[self.lease_key(run_id, index)], args=[token, int(ttl_s * 1000)]))

    def release_lease(self, run_id: str, index: int, token: str) -> None:
        self._lease_release(keys=[self.lease_key(run_id, index)], args=[token])

    def leases_alive(self, run_id: str, indices: list[int]) -> dict[int, bool]:
        pipe = self.r.pipeline()
        for i in indices:
            pipe.exists(self.lease_key(run_id, i))
        return {i: bool(v) for i, v in zip(indices, pipe.execute())}

    def mark_dispatched(self, run_id: str, indices) -> None:
        now = repr(time.time())
        key = self.run_key(run_id, "dispatch")
        pipe = self.r.pipeline()
        pipe.hset(key, mapping={str(i): now for i in indices})
        pipe.expire(key, self.ttl)
        pipe.execute()

    def mark_started(self, run_id: str, index: int) -> None:
        key = self.run_key(run_id, "started")
        self.r.hset(key, str(index), repr(time.time()))
        self.r.expire(key, self.ttl)

    def dispatch_times(self, run_id: str) -> dict[int, float]:
        return {int(k): float(v) for k, v in self.r.hgetall(self.run_key(run_id, "dispatch")).items()}

    def start_times(self, run_id: str) -> dict[int, float]:
        return {int(k): float(v) for k, v in self.r.hgetall(self.run_key(run_id, "started")).items()}

    def try_reaper_lock(self, interval_s: float) -> bool:
        """One reaper pass per interval across every process of the deployment."""
        return bool(self.r.set(self.k("reaper"), "1", nx=True, px=max(1, int(interval_s * 900))))

    def set_progress(self, run_id: str, index: int, rovers_done: int, steps_done: int, steps_total: int,
                     rover_sols_done: float) -> None:
        key = self.run_key(run_id, "progress")
        self.r.hset(key, str(index), json.dumps({"rovers_done": rovers_done, "steps_done": steps_done,
                                                 "steps_total": steps_total, "rover_sols_done": rover_sols_done}))
        self.r.expire(key, self.ttl)

    def progress(self, run_id: str) -> dict[int, dict]:
        return {int(k): json.loads(v) for k, v in self.r.hgetall(self.run_key(run_id, "progress")).items()}

    def put_chunk(self, run_id: str, index: int, payload: dict) -> bool:
        """Store a chunk result once (set-if-absent); a redelivered chunk's identical copy is dropped."""
        key = self.run_key(run_id, "chunks")
        ok = bool(self.r.hsetnx(key, str(index), json.dumps(payload)))
        self.r.expire(key, self.ttl)
        return ok

    def put_summary(self, run_id: str, index: int, summary: dict) -> None:
        key = self.run_key(run_id, "summaries")
        self.r.hsetnx(key, str(index), json.dumps(summary))
        self.r.expire(key, self.ttl)

    def chunk_summaries(self, run_id: str) -> dict[int, dict]:
        return {int(k): json.loads(v) for k, v in self.r.hgetall(self.run_key(run_id, "summaries")).items()}

    def chunks_done(self, run_id: str) -> int:
        return int(self.r.hlen(self.run_key(run_id, "chunks")))

    def done_indices(self, run_id: str) -> set[int]:
        return {int(k) for k in self.r.hkeys(self.run_key(run_id, "chunks"))}

    def chunk_results(self, run_id: str) -> dict[int, dict]:
        return {int(k): json.loads(v) for k, v in self.r.hgetall(self.run_key(run_id, "chunks")).items()}

    def touch(self, run_id: str) -> None:
        self.r.hset(self.run_key(run_id), "updated_at", repr(time.time()))

    # ------------------------------------------------------------------ precision (adaptive rover count)
    def init_precision(self, run_id: str, first_batch: int, chunk_rovers: int) -> None:
        """Mark a new run as adaptive (before any dispatch): its first batch is its planned chunks,
        later batches are cut into chunks of ``chunk_rovers``."""
        self.r.hset(self.run_key(run_id), mapping={"precision_batches": json.dumps([int(first_batch)]),
                                                   "precision_chunk_rovers": str(int(chunk_rovers))})

    def extend_run(self, run_id: str, n_chunks: int, chunks: list, params: dict, batches: list[int],
                   rover_sols_total: float, last: dict) -> bool:
        """Append a precision round: ``chunks`` is the whole new chunk list (the ``n_chunks`` old ones
        first), ``params`` the parameters with the new ``mission.n_rovers``. Compare-and-set on the
        number of chunks: of callers deciding the same round exactly one appends (True); none does
        once the run ended, is being canceled or has its precision report."""
        now = repr(time.time())
        args = [int(n_chunks), json.dumps([list(c) for c in chunks]), json.dumps(params, sort_keys=True),
                json.dumps([int(b) for b in batches]), repr(float(rover_sols_total)),
                json.dumps(json_safe(last), sort_keys=True), now, int(self.ttl),
                *(str(i) for i in range(n_chunks, len(chunks)))]
        return bool(self._extend(keys=[self.run_key(run_id), self.run_key(run_id, "dispatch"),
                                       self.run_key(run_id, "cancel")], args=args))

    def record_precision(self, run_id: str, report: dict) -> None:
        """The run stops growing: its PrecisionReport (``PrecisionReport.to_dict``)."""
        self.r.hset(self.run_key(run_id), mapping={"precision_report": json.dumps(json_safe(report), sort_keys=True),
                                                   "updated_at": repr(time.time())})

    # ------------------------------------------------------------------ finishing (two parts)
    def try_lock(self, run_id: str, name: str, ttl_s: int) -> bool:
        return bool(self.r.set(self.run_key(run_id, name), "1", nx=True, ex=ttl_s))

    def unlock(self, run_id: str, name: str) -> None:
        self.r.delete(self.run_key(run_id, name))

    def locked(self, run_id: str, name: str) -> bool:
        return bool(self.r.exists(self.run_key(run_id, name)))

    def finish_part_done(self, run_id: str, part: str, info: dict) -> dict[str, dict]:
        """Record a finished part of the aggregation (``summary``, ``tracks``) and return all finished parts."""
        key = self.run_key(run_id, "finished")
        pipe = self.r.pipeline()
        pipe.hset(key, part, json.dumps(info))
        pipe.expire(key, self.ttl)
        pipe.hgetall(key)
        return {k: json.loads(v) for k, v in pipe.execute()[-1].items()}

    def finished_parts(self, run_id: str) -> dict[str, dict]:
        return {k: json.loads(v) for k, v in self.r.hgetall(self.run_key(run_id, "finished")).items()}

    def put_pending_result(self, run_id: str, result: dict) -> None:
        """The run's result, kept until every part of the aggregation has finished."""
        self.r.set(self.run_key(run_id, "pending"), json.dumps(json_safe(result), sort_keys=True), ex=self.ttl)

    def pending_result(self, run_id: str) -> dict | None:
        raw = self.r.get(self.run_key(run_id, "pending"))
        return json.loads(raw) if raw else None

    def try_lock_aggregate(self, run_id: str, ttl_s: int) -> bool:
        return bool(self.r.set(self.run_key(run_id, "agg"), "1", nx=True, ex=ttl_s))

    def unlock_aggregate(self, run_id: str) -> None:
        self.r.delete(self.run_key(run_id, "agg"))

    def aggregate_locked(self, run_id: str) -> bool:
        return bool(self.r.exists(self.run_key(run_id, "agg")))

    def mark_aggregate_requested(self, run_id: str) -> bool:
        """True for the first caller within ``aggregate_stale`` (see :meth:`RunStore.aggregate_requested_at`)."""
        return bool(self.r.hsetnx(self.run_key(run_id), "aggregate_requested_at", repr(time.time())))

    def reset_aggregate_request(self, run_id: str) -> None:
        self.r.hset(self.run_key(run_id), "aggregate_requested_at", repr(time.time()))

    def ping(self) -> bool:
        return bool(self.r.ping())

    # ------------------------------------------------------------------ archive (dashboard; appended, issue 17)
    # only on an existing record: a purge racing an archive must not leave a stub hash without expiry
    _ARCHIVE = """
if redis.call('EXISTS', KEYS[1]) == 0 then return 0 end
if ARGV[1] == '1' then redis.call('HSET', KEYS[1], 'archived', '1') else redis.call('HDEL', KEYS[1], 'archived') end
redis.call('HSET', KEYS[1], 'updated_at', ARGV[2])
return 1
"""

    def set_archived(self, run_id: str, archived: bool) -> bool:
        """``archived`` = "1" hides a run from the dashboard's default run list; nothing else changes
        (not its expiry, not its dedup key, not its products). False when the run no longer exists."""
        return bool(self.r.eval(self._ARCHIVE, 1, self.run_key(run_id), "1" if archived else "0", repr(time.time())))

    def archived(self, run_id: str) -> bool:
        return self.r.hget(self.run_key(run_id), "archived") == "1"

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
end
for i = 4, #ARGV, 2 do redis.call('HSET', KEYS[1], ARGV[i], ARGV[i + 1]) end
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
    def __init__(self, url: str, prefix: str = "tw", ttl_s: int = 30 * 86400, client: redis.Redis | None = None):
        self.r = client or redis.Redis.from_url(url, decode_responses=True, socket_timeout=10, socket_connect_timeout=5,
                                                health_check_interval=30)
        self.p = prefix
        self.ttl = ttl_s
        self._transition = self.r.register_script(_TRANSITION)

    # ------------------------------------------------------------------ keys
    def k(self, *parts: str) -> str:
        return ":".join((self.p, *parts))

    def run_key(self, run_id: str, *sub: str) -> str:
        return self.k("run", run_id, *sub)

    def _run_keys(self, run_id: str) -> list[str]:
        return [self.run_key(run_id), *(self.run_key(run_id, s) for s in ("chunks", "progress", "attempts", "cancel",
                                                                          "finished", "pending"))]

    # ------------------------------------------------------------------ create / read
    def create(self, *, owner: str, params: dict, chunks: list[tuple[int, int]], dedup_key: str,
               rover_sols_total: float, run_id: str | None = None, labels: dict | None = None) -> str:
        run_id = run_id or uuid.uuid4().hex
        now = time.time()
        rec = {"id": run_id, "owner": owner, "status": "queued", "target_status": "succeeded",
               "params": json.dumps(params, sort_keys=True), "chunks": json.dumps([list(c) for c in chunks]),
               "dedup_key": dedup_key, "rover_sols_total": repr(float(rover_sols_total)),
               "created_at": repr(now), "updated_at": repr(now), "labels": json.dumps(labels or {}, sort_keys=True)}
        pipe = self.r.pipeline()
        pipe.hset(self.run_key(run_id), mapping=rec)
        pipe.expire(self.run_key(run_id), self.ttl)
        pipe.zadd(self.k("runs"), {run_id: now})
        pipe.sadd(self.k("active", owner), run_id)
        pipe.execute()
        return run_id

    def get(self, run_id: str) -> dict | None:
        raw = self.r.hgetall(self.run_key(run_id))
        if not raw:
            return None
        rec: dict[str, Any] = dict(raw)
        for f in ("params", "chunks", "error", "result", "labels"):
            if f in rec:
                rec[f] = json.loads(rec[f])
        for f in ("created_at", "updated_at", "started_at", "finished_at", "rover_sols_total"):
            if f in rec:
                rec[f] = float(rec[f])
        rec["cancel_requested"] = rec.get("cancel_requested") == "1"
        return rec

    def list(self, offset: int, limit: int) -> tuple[list[str], int]:
        total = self.r.zcard(self.k("runs"))
        return list(self.r.zrevrange(self.k("runs"), offset, offset + limit - 1)), total

    def active_count(self, owner: str) -> int:
        return int(self.r.scard(self.k("active", owner)))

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
        pipe.execute()

    # ------------------------------------------------------------------ status
    def transition(self, run_id: str, status: str, **fields: Any) -> bool:
        rec_owner = self.r.hget(self.run_key(run_id), "owner") or ""
        args: list[Any] = [status, repr(time.time()), run_id]
        for k, v in fields.items():
            args += [k, v if isinstance(v, str) else json.dumps(json_safe(v), sort_keys=True)]
        ok = bool(self._transition(keys=[self.run_key(run_id), self.k("active", rec_owner)], args=args))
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

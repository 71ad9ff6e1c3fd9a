"""Observability for an operator of several hosts: cluster-wide Prometheus metrics and JSON logs.

Counters live in Redis (one hash, ``P:metrics``), incremented by whichever worker or API process
saw the event, so one scrape of any API process's ``/metrics`` shows the whole cluster (per-process
prometheus counters would show one process's share and reset with it). Gauges (queue length, runs
and chunks by status) are read from Redis at scrape time.

Logs: ``TUMBLEWEED_LOG_FORMAT=json`` makes every log line one JSON object; lines about a run carry
``run_id`` (and ``chunk``) as fields, taken from the message's ``extra`` or the ``run %s`` /
``chunk %s/%d`` arguments the service's messages use.
"""

from __future__ import annotations

import json
import logging
import time

__all__ = ["record_chunk", "record_redispatch", "record_store_error", "metrics_text", "JsonFormatter",
           "configure_logging", "CHUNK_BUCKETS_S"]

log = logging.getLogger(__name__)

#: This process's host label in the metrics: the host part of the Celery node name (``-n name@host``,
#: set at worker start), else the machine's host name.
HOST = __import__("socket").gethostname()

#: Upper bounds of the chunk-duration histogram [s].
CHUNK_BUCKETS_S = (0.5, 1, 2, 5, 10, 30, 60, 120, 300, 600, 1800)


def _key(st) -> str:
    return st.k("metrics")


def record_chunk(st, host: str, seconds: float) -> None:
    """A chunk finished on ``host`` after ``seconds`` of work (best effort: never fails a chunk)."""
    try:
        pipe = st.r.pipeline(transaction=False)
        k = _key(st)
        pipe.hincrby(k, f"chunks_done|{host}", 1)
        pipe.hincrbyfloat(k, "chunk_seconds_sum", float(seconds))
        pipe.hincrby(k, "chunk_seconds_count", 1)
        for le in CHUNK_BUCKETS_S:
            if seconds <= le:
                pipe.hincrby(k, f"chunk_seconds_bucket|{le:g}", 1)
        pipe.execute()
    except Exception:  # noqa: BLE001
        log.debug("could not record chunk metrics", exc_info=True)


def record_redispatch(st, n: int) -> None:
    try:
        st.r.hincrby(_key(st), "redispatched", int(n))
    except Exception:  # noqa: BLE001
        log.debug("could not record re-dispatches", exc_info=True)


def record_store_error(st, host: str) -> None:
    try:
        st.r.hincrby(_key(st), f"store_errors|{host}", 1)
    except Exception:  # noqa: BLE001 - Redis may be down too
        pass


def _collect(st, queue):
    from prometheus_client.core import CounterMetricFamily, GaugeMetricFamily, HistogramMetricFamily

    from .models import TERMINAL

    raw = st.r.hgetall(_key(st))
    q = GaugeMetricFamily("tumbleweed_queue_length", "chunk and aggregation messages waiting in the broker")
    try:
        q.add_metric([], float(queue.queue_length()))
    except Exception:  # noqa: BLE001 - broker down: the gauge is absent, the scrape still answers
        pass
    yield q

    ids = st.r.zrange(st.k("runs"), 0, -1)
    pipe = st.r.pipeline(transaction=False)
    for i in ids:
        pipe.hget(st.run_key(i), "status")
    counts: dict[str, int] = {}
    for s in pipe.execute() if ids else []:
        if s:
            counts[s] = counts.get(s, 0) + 1
    runs = GaugeMetricFamily("tumbleweed_runs", "runs by status (records kept, run_ttl_s)", labels=["status"])
    for s in ("queued", "running", "succeeded", "failed", "canceled"):
        runs.add_metric([s], float(counts.get(s, 0)))
    yield runs

    chunks = {"done": 0, "running": 0, "waiting": 0}
    for run_id in st.live():
        rec = st.get(run_id)
        if rec is None or rec["status"] in TERMINAL:
            continue
        n = len(rec["chunks"])
        done = st.done_indices(run_id)
        todo = [i for i in range(n) if i not in done]
        alive = st.leases_alive(run_id, todo) if todo else {}
        running = sum(1 for i in todo if alive.get(i))
        chunks["done"] += len(done)
        chunks["running"] += running
        chunks["waiting"] += len(todo) - running
    g = GaugeMetricFamily("tumbleweed_chunks", "chunks of unfinished runs by status", labels=["status"])
    for s, v in chunks.items():
        g.add_metric([s], float(v))
    yield g

    by_host = CounterMetricFamily("tumbleweed_chunks_done", "chunks finished, by worker host", labels=["host"])
    errors = CounterMetricFamily("tumbleweed_store_errors", "failed artifact-store operations (each retry counts), "
                                 "by host", labels=["host"])
    for k, v in raw.items():
        name, _, host = k.partition("|")
        if name == "chunks_done":
            by_host.add_metric([host], float(v))
        elif name == "store_errors":
            errors.add_metric([host], float(v))
    yield by_host
    yield errors
    red = CounterMetricFamily("tumbleweed_chunks_redispatched", "chunks the reaper dispatched again (lost message, "
                              "dead or cut-off worker)")
    red.add_metric([], float(raw.get("redispatched", 0)))
    yield red
    buckets, acc = [], 0.0
    for le in CHUNK_BUCKETS_S:
        acc = float(raw.get(f"chunk_seconds_bucket|{le:g}", 0))
        buckets.append((f"{le:g}", acc))
    buckets.append(("+Inf", float(raw.get("chunk_seconds_count", 0))))
    h = HistogramMetricFamily("tumbleweed_chunk_duration_seconds", "wall time of finished chunks [s]")
    h.add_metric([], buckets, float(raw.get("chunk_seconds_sum", 0.0)))
    yield h


def metrics_text(st, queue) -> bytes:
    """The Prometheus text exposition of the cluster-wide metrics."""
    from prometheus_client import CollectorRegistry, generate_latest

    class _C:
        def collect(self):
            yield from _collect(st, queue)

    reg = CollectorRegistry(auto_describe=False)
    reg.register(_C())
    return generate_latest(reg)


class JsonFormatter(logging.Formatter):
    """One JSON object per line: time, level, logger, message, and run_id / chunk where known."""

    def format(self, record: logging.LogRecord) -> str:
        d = {"time": time.strftime("%Y-%m-%dT%H:%M:%S", time.gmtime(record.created)) + f".{int(record.msecs):03d}Z",
             "level": record.levelname, "logger": record.name, "message": record.getMessage()}
        for f in ("run_id", "chunk", "study_id", "host"):
            v = getattr(record, f, None)
            if v is not None:
                d[f] = v
        if "run_id" not in d and isinstance(record.args, tuple) and record.args:
            # the service's messages name the run first ("run %s ...", "chunk %s/%d ...")
            first = record.args[0]
            if isinstance(first, str) and len(first) == 32 and all(c in "0123456789abcdef" for c in first):
                d["run_id"] = first
                if record.msg.startswith("chunk %s/%d") and len(record.args) > 1:
                    d["chunk"] = record.args[1]
        if record.exc_info:
            d["exc"] = self.formatException(record.exc_info)
        return json.dumps(d, default=str)


def configure_logging(fmt: str) -> None:
    """``json``: every handler of the root logger (and new ones) writes JSON lines."""
    if fmt != "json":
        return
    root = logging.getLogger()
    if not root.handlers:
        root.addHandler(logging.StreamHandler())
    for h in root.handlers:
        h.setFormatter(JsonFormatter())

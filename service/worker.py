"""The Celery app: ``celery -A service.worker worker -P prefork -c N``.

Reliability settings (see shared/docs/service_conventions.md §1): chunk tasks are idempotent
(each rover's random stream comes from the run seed and its index), so they are acked late and
requeued when a pool process dies; one task reserved per process; visibility timeout above the
hard time limit on every transport option. Recovery does not wait for Celery: every running
chunk holds a lease in Redis and the reaper (in every worker's main process and the API)
re-dispatches chunks whose lease lapsed (:mod:`service.reaper`).
"""

from __future__ import annotations

import logging
import os

from celery import Celery, signals

from .core.config import Settings, get_settings

__all__ = ["make_celery", "celery_app", "app"]

log = logging.getLogger(__name__)


def make_celery(settings: Settings) -> Celery:
    capp = Celery("tumbleweed", broker=settings.broker, backend=settings.backend, include=["service.tasks", "service.studies"])
    vt = settings.visibility_timeout_s
    capp.conf.update(
        task_serializer="json", result_serializer="json", accept_content=["json"], result_accept_content=["json"],
        task_acks_late=True, task_reject_on_worker_lost=True,
        worker_prefetch_multiplier=1, task_track_started=True,
        task_ignore_result=True,  # run state lives in service.store, not in Celery results
        task_soft_time_limit=settings.soft_time_limit_s, task_time_limit=settings.hard_time_limit_s,
        broker_transport_options={"visibility_timeout": vt},
        result_backend_transport_options={"visibility_timeout": vt},
        visibility_timeout=vt,
        # a chunk cut off from Redis keeps computing and writes its result with retries once Redis is
        # back (set-if-absent); the lease stops a second copy from running beside it. Canceling
        # would kill the pool process and pay a new one's warm-up for nothing (service/reaper.py)
        worker_cancel_long_running_tasks_on_connection_loss=False,
        broker_connection_retry_on_startup=True,
        worker_soft_shutdown_timeout=settings.worker_soft_shutdown_timeout_s,
        worker_enable_soft_shutdown_on_idle=True,
        result_expires=7 * 24 * 3600,
        worker_max_memory_per_child=2_000_000,  # KiB: replace a child that grew past ~2 GB
        worker_proc_alive_timeout=120,  # child start-up warms the environment and the kernel
        task_default_queue=settings.queue,
        worker_hijack_root_logger=False,
    )
    # rediss:// (TLS) for broker and backend: Celery wants the certificate policy spelt out
    if settings.celery_ssl(settings.broker):
        capp.conf.broker_use_ssl = settings.celery_ssl(settings.broker)
    if settings.celery_ssl(settings.backend):
        capp.conf.redis_backend_use_ssl = settings.celery_ssl(settings.backend)
    capp.conf.tumbleweed_settings = settings
    return capp


celery_app = make_celery(get_settings())
app = celery_app


@signals.celeryd_init.connect
def _host_label(sender=None, **_kw) -> None:
    """Per-host counts in /metrics use the node name's host part (network-namespace test hosts and
    containers may share a kernel host name)."""
    from . import observe

    if sender:
        observe.HOST = str(sender).rpartition("@")[2] or observe.HOST


@signals.after_setup_logger.connect
@signals.after_setup_task_logger.connect
def _json_logs(logger=None, **_kw) -> None:
    """TUMBLEWEED_LOG_FORMAT=json: the worker's lines as JSON objects with run_id / chunk."""
    if get_settings().log_format == "json" and logger is not None:
        from .observe import JsonFormatter

        for h in logger.handlers or logging.getLogger().handlers:
            h.setFormatter(JsonFormatter())


@signals.worker_ready.connect
def _start_reaper(sender=None, **_kw) -> None:
    """The worker's main process also runs the reaper (:mod:`service.reaper`): a deployment
    without a running API still recovers stranded chunks."""
    from .api.deps import RunQueue
    from .reaper import start_reaper
    from .store import RunStore

    settings = get_settings()
    st = RunStore.from_settings(settings)
    start_reaper(st, RunQueue(celery_app, settings.queue), settings, name="tumbleweed-reaper")
    log.info("reaper started (every %.1f s, lease %.1f s)", settings.reaper_interval_s, settings.lease_ttl_s)


@signals.worker_process_init.connect
def _warm(**_kw) -> None:
    """Build the default environment, load the compiled kernel, the metrics code and matplotlib once
    per pool process."""
    import numba

    numba.set_num_threads(int(os.environ.get("TUMBLEWEED_NUMBA_THREADS", "1")))
    settings = get_settings()
    if not settings.warm_environment:
        return
    from sim_core.environment.build import build_environment
    from sim_core.montecarlo import simulate_chunk
    from sim_core.params import from_dict

    from ._sim_adapter import chunk_metrics_partial

    p = from_dict({"mission": {"n_rovers": 1, "duration_sols": 0.05}})
    # the first chunk of the first run should not pay for imports and compiled-code loading
    chunk_metrics_partial(simulate_chunk(p, 0, 1), build_environment(p.environment, p.rover.radius_m)[1])
    from sim_core.output import warm_up

    warm_up()
    log.info("worker process %d warm", os.getpid())

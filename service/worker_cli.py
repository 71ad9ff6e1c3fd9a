"""``tumbleweed worker``: join this host's Celery worker to a stack (Redis + artifact store) elsewhere.

    tumbleweed worker --redis 'redis://:PASSWORD@api-host:6379/0' --artifacts 's3://tumbleweed/artifacts'

Endpoint and credentials of an S3 store come from the standard AWS variables (AWS_ENDPOINT_URL,
AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_REGION). Both services are checked before the worker
starts, so a typo in a URL is one clear line (exit 2), not a worker retrying for ever.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys

__all__ = ["register"]


def register(subparsers) -> None:
    p = subparsers.add_parser("worker", help="start a worker on this host for a stack whose Redis and artifact "
                                             "store are elsewhere (adding a worker host)")
    p.add_argument("--redis", default=None, metavar="URL",
                   help="Redis of the stack: redis://[:PASSWORD@]HOST:PORT/DB or rediss:// for TLS "
                        "(default $TUMBLEWEED_REDIS_URL)")
    p.add_argument("--artifacts", default=None, metavar="URL",
                   help="artifact store of the stack: s3://BUCKET/PREFIX (or file:///PATH on a shared disk); "
                        "default $TUMBLEWEED_ARTIFACTS_URL")
    p.add_argument("--concurrency", "-c", type=int, default=1, help="worker processes (one per core) [-]")
    p.add_argument("--name", default=None, help="worker node name (default tumbleweed-<pid>@<hostname>)")
    p.add_argument("--loglevel", default="INFO")
    p.add_argument("--check", action="store_true", help="check Redis and the store, then exit (0 when both answer)")
    p.set_defaults(func=_worker)


def redact(url: str) -> str:
    """The URL without its password (for messages and logs)."""
    return re.sub(r"(//[^:/@]*:)[^@]*@", r"\1***@", url)


def _worker(args) -> int:
    # the options become the settings of this process and of the celery worker it starts
    if args.redis:
        os.environ["TUMBLEWEED_REDIS_URL"] = args.redis
        os.environ.pop("TUMBLEWEED_BROKER_URL", None)  # one URL for records, broker and backend
        os.environ.pop("TUMBLEWEED_RESULT_BACKEND", None)
    if args.artifacts:
        os.environ["TUMBLEWEED_ARTIFACTS_URL"] = args.artifacts
    from .core.config import Settings

    try:
        settings = Settings()
    except Exception as exc:  # noqa: BLE001 - pydantic names the setting
        print(f"tumbleweed worker: invalid settings: {exc}", file=sys.stderr)
        return 2
    if not settings.artifacts_url:
        print("tumbleweed worker: --artifacts (or TUMBLEWEED_ARTIFACTS_URL) is needed: a worker on another host "
              "cannot use the API host's local directory", file=sys.stderr)
        return 2
    import redis

    try:
        redis.Redis.from_url(settings.redis_url, socket_connect_timeout=5, socket_timeout=5,
                             **settings.redis_kwargs()).ping()
    except redis.RedisError as exc:
        print(f"tumbleweed worker: Redis at {redact(settings.redis_url)} does not answer: {type(exc).__name__}: "
              f"{exc}", file=sys.stderr)
        return 2
    from .artifacts import StoreUnavailable, open_store

    try:
        open_store(settings.artifacts, retry_s=5.0).list("runs")
    except (StoreUnavailable, ValueError, OSError) as exc:
        print(f"tumbleweed worker: artifact store {settings.artifacts}: {exc}", file=sys.stderr)
        return 2
    if args.check:
        print(f"redis {redact(settings.redis_url)}: ok; artifact store {settings.artifacts}: ok")
        return 0
    name = args.name or f"tumbleweed-{os.getpid()}@%h"
    cmd = [sys.executable, "-m", "celery", "-A", "service.worker", "worker", "-P", "prefork",
           "-c", str(max(1, args.concurrency)), "-Q", settings.queue, "-n", name, "--loglevel", args.loglevel]
    print(f"tumbleweed worker {name}: redis {redact(settings.redis_url)}, artifacts {settings.artifacts}, "
          f"{args.concurrency} process(es)", file=sys.stderr)
    try:
        return subprocess.call(cmd)
    except KeyboardInterrupt:
        return 130

"""Service settings, read from ``TUMBLEWEED_*`` environment variables (or a ``.env`` file)."""

from __future__ import annotations

import re
from functools import lru_cache
from pathlib import Path

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

__all__ = ["Settings", "get_settings"]


class Settings(BaseSettings):
    model_config = SettingsConfigDict(env_prefix="TUMBLEWEED_", env_file=".env", env_ignore_empty=True, extra="ignore")

    api_v1_str: str = "/v1"
    redis_url: str = Field("redis://127.0.0.1:6379/0", description="run records, progress and cancel flags")
    broker_url: str | None = Field(None, description="Celery broker; defaults to redis_url")
    result_backend: str | None = Field(None, description="Celery result backend; defaults to redis_url")
    key_prefix: str = Field("tw", description="prefix of the service's own Redis keys")
    queue: str = Field("tumbleweed", description="Celery queue the chunk tasks go to")
    artifacts_dir: Path = Field(Path("artifacts"), description="local directory for chunk tracks and products when "
                                "artifacts_url is not set (every process must see it: one host or a shared volume)")
    artifacts_url: str | None = Field(None, description="the artifact store: file:///path or s3://bucket/prefix (S3 "
                                      "endpoint and credentials from AWS_ENDPOINT_URL, AWS_ACCESS_KEY_ID, ...); "
                                      "default file://<artifacts_dir>")
    store_retry_s: float = Field(120.0, gt=0, description="how long a store operation is retried through an outage "
                                 "before the run fails with an error naming the store [s]")
    artifacts_presign_s: float = Field(0.0, ge=0, description="object stores: downloads redirect (307) to a presigned "
                                       "URL valid this long; 0 = stream through the API [s]")
    redis_ca_file: str | None = Field(None, description="CA bundle that signs the Redis server's certificate "
                                      "(rediss:// URLs); default: the system's trust store")
    log_format: str = Field("text", pattern="^(text|json)$", description="log lines as text or as one JSON object "
                            "each (with run_id and chunk where known)")

    api_key: str | None = Field(None, description="when set, every endpoint except health needs X-API-Key")
    api_keys: str | None = Field(None, description="named team keys 'alice:key1,bob:key2': the name becomes the run "
                                                   "owner; when set, every endpoint except health needs X-API-Key")
    max_body_bytes: int = Field(1 << 20, ge=1, description="request body cap [bytes]")
    max_rover_sols: float = Field(2.0e6, gt=0, description="cap on n_rovers x simulated sols per run [rover-sol]")
    max_active_runs_per_key: int = Field(20, ge=1, description="cap on queued + running runs per API key")
    chunk_rovers: int = Field(4, ge=1, description="minimum rovers per chunk task")
    chunk_rover_sols: float = Field(800.0, ge=0, description="minimum expected work per chunk task [rover-sol]: "
                                    "each task has a fixed cost (metrics set-up, files, Redis), so a chunk should "
                                    "hold ~0.2 s of kernel time or more; 0 = rovers only")
    max_chunks: int = Field(32, ge=1, description="chunks per run at most (chunks grow to respect it): enough to spread "
                            "over the workers, few enough that per-task overhead stays small")
    batch_rovers: int = Field(2, ge=1, description="rovers per kernel batch: progress and cancel checks happen between batches")
    chunk_max_attempts: int = Field(3, ge=1, description="starts of one chunk before the run fails (poison-message cap)")
    lease_ttl_s: float = Field(60.0, gt=0, description="chunk lease: a running chunk renews it between kernel batches; "
                               "the reaper re-dispatches a chunk whose lease expired [s]")
    reaper_interval_s: float = Field(10.0, gt=0, description="how often the reaper (in every worker and API process, "
                                     "one at a time) checks the runs that are not finished [s]")
    dispatch_grace_s: float = Field(30.0, gt=0, description="a chunk not started this long after its dispatch while "
                                    "the broker queue is empty counts as a lost message [s]")
    reaper_in_api: bool = Field(True, description="also run the reaper in the API process")
    admin_owners: str | None = Field(None, description="comma-separated names from api_keys that may cancel, relabel, "
                                     "pin or purge any team's runs and studies")
    max_run_rover_steps: float = Field(2.0e11, gt=0, description="cap on the estimated integration steps of one run "
                                       "(n_rovers x life / dt_s) [-]")
    max_study_rover_steps: float = Field(2.0e12, gt=0, description="cap on the summed estimated steps of a study's cases [-]")
    max_key_inflight_rover_steps: float = Field(5.0e11, gt=0, description="cap on the estimated steps of one key's "
                                                "queued + running runs [-]")
    max_run_memory_bytes: float = Field(2 * 1024**3, gt=0, description="cap on the stored tracks of one run [byte]")
    max_rovers_per_run: int = Field(200_000, ge=1, description="cap on n_rovers (per-rover results live in Redis, "
                                    "~0.6 kB each) [-]")
    artifacts_budget_bytes: float | None = Field(None, gt=0, description="disk budget of artifacts_dir/runs: the "
                                                 "reaper purges the oldest unpinned finished runs above it [byte]")
    terrain_files: list[str] = Field(default_factory=list, description="terrain files clients may name in environment.terrain")
    mcd_dirs: list[str] = Field(default_factory=list, description="MCD directories clients may name in environment.mcd_dir")

    soft_time_limit_s: int = Field(1800, ge=1, description="chunk soft time limit [s]")
    hard_time_limit_s: int = Field(2100, ge=1, description="chunk hard time limit [s]")
    visibility_timeout_s: int | None = Field(None, description="Redis visibility timeout [s]; default hard limit + 600")
    worker_soft_shutdown_timeout_s: float = Field(10.0, ge=0, description="warm-shutdown requeue window [s]")
    run_ttl_s: int = Field(30 * 86400, ge=60, description="how long run records are kept [s] (AIP-151: ~30 days)")
    idempotency_ttl_s: int = Field(86400, ge=1, description="how long an Idempotency-Key is remembered [s]")
    retry_after_s: int = Field(2, ge=1, description="Retry-After hint on 202 responses [s]")
    max_wait_s: float = Field(30.0, ge=0, description="longest long poll of GET /v1/runs/{id}?wait_s= and "
                              "GET /v1/studies/{id}?wait_s= [s]")
    aggregate_stale_s: float = Field(60.0, gt=0, description="watchdog: re-trigger aggregation after this long [s]")
    warm_environment: bool = Field(True, description="build the default environment at worker/API start-up")

    @model_validator(mode="after")
    def _limits(self):
        if self.soft_time_limit_s >= self.hard_time_limit_s:
            raise ValueError("soft_time_limit_s must be below hard_time_limit_s")
        if self.visibility_timeout_s is None:
            self.visibility_timeout_s = self.hard_time_limit_s + 600
        self.named_keys  # noqa: B018 - reject a malformed api_keys at start-up
        if self.visibility_timeout_s <= self.hard_time_limit_s:
            # a longer task would get a second concurrent copy (celery#5935)
            raise ValueError("visibility_timeout_s must exceed hard_time_limit_s")
        return self

    @property
    def named_keys(self) -> dict[str, str]:
        """``api_keys`` parsed: key -> owner name."""
        out: dict[str, str] = {}
        for item in (self.api_keys or "").split(","):
            if not item.strip():
                continue
            name, sep, key = item.strip().partition(":")
            if not sep or not key or not re.fullmatch(r"[A-Za-z0-9_.-]{1,64}", name) or name == "anonymous" \
                    or name.startswith("key-"):
                raise ValueError("api_keys must be 'name:key,...' with names of [A-Za-z0-9_.-] (not 'anonymous' "
                                 "nor starting with 'key-')")
            if key in out:
                raise ValueError("api_keys lists the same key twice")
            out[key] = name
        return out

    @property
    def admins(self) -> frozenset[str]:
        return frozenset(x.strip() for x in (self.admin_owners or "").split(",") if x.strip())

    @property
    def artifacts(self) -> str:
        """The artifact store URL (``artifacts_url`` or the local ``artifacts_dir``)."""
        return self.artifacts_url or Path(self.artifacts_dir).resolve().as_uri()

    def artifact_store(self):
        from ..artifacts import open_store

        return open_store(self.artifacts, retry_s=self.store_retry_s)

    def redis_kwargs(self) -> dict:
        """TLS options for redis-py clients of a ``rediss://`` URL (password/ACL user ride in the URL)."""
        if not self.redis_url.startswith("rediss://"):
            return {}
        kw: dict = {"ssl_cert_reqs": "required"}
        if self.redis_ca_file:
            kw["ssl_ca_certs"] = self.redis_ca_file
        return kw

    def celery_ssl(self, url: str) -> dict | None:
        """``broker_use_ssl`` / ``redis_backend_use_ssl`` for a ``rediss://`` URL (Celery needs it spelt out)."""
        if not url.startswith("rediss://"):
            return None
        import ssl

        d: dict = {"ssl_cert_reqs": ssl.CERT_REQUIRED}
        if self.redis_ca_file:
            d["ssl_ca_certs"] = self.redis_ca_file
        return d

    @property
    def broker(self) -> str:
        return self.broker_url or self.redis_url

    @property
    def backend(self) -> str:
        return self.result_backend or self.redis_url


@lru_cache
def get_settings() -> Settings:
    return Settings()

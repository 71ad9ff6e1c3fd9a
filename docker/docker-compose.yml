# Viewpoint service stack:
#   TUMBLEWEED_REDIS_PASSWORD=... MINIO_ROOT_PASSWORD=... docker compose -f docker/docker-compose.yml up --build --scale worker=4
# Redis holds the broker queue and the run records: append-only file on a volume, noeviction
# (evicted kombu keys break the broker), so queued and finished runs survive a restart; it has a
# password, so it can be opened to worker hosts (docker/docker-compose.worker.yml; put TLS in front
# of it, rediss://, across networks you do not trust).
# Artifacts (chunk tracks, products, study files) live in the object store (MinIO): API and workers
# share no volume, and workers on other hosts use the same store. The single-volume mode of one host:
#   docker compose -f docker/docker-compose.yml -f docker/docker-compose.local-volume.yml up
name: tumbleweed

x-service-env: &service-env
  TUMBLEWEED_REDIS_URL: redis://:${TUMBLEWEED_REDIS_PASSWORD:?set TUMBLEWEED_REDIS_PASSWORD}@redis:6379/0
  TUMBLEWEED_ARTIFACTS_URL: ${TUMBLEWEED_ARTIFACTS_URL:-s3://tumbleweed/artifacts}
  AWS_ENDPOINT_URL: ${AWS_ENDPOINT_URL:-http://minio:9000}
  AWS_ACCESS_KEY_ID: ${AWS_ACCESS_KEY_ID:-tumbleweed}
  AWS_SECRET_ACCESS_KEY: ${MINIO_ROOT_PASSWORD:?set MINIO_ROOT_PASSWORD}
  AWS_REGION: ${AWS_REGION:-us-east-1}
  TUMBLEWEED_API_KEY: ${TUMBLEWEED_API_KEY:-}
  # same visibility timeout on every worker (the shortest wins); above the hard limit
  TUMBLEWEED_SOFT_TIME_LIMIT_S: "1800"
  TUMBLEWEED_HARD_TIME_LIMIT_S: "2100"
  TUMBLEWEED_VISIBILITY_TIMEOUT_S: "2700"
  TUMBLEWEED_WORKER_SOFT_SHUTDOWN_TIMEOUT_S: "20"
  # stranded chunks are re-dispatched by the reaper once their lease lapses (not after the
  # visibility timeout); retention: records and artifacts expire after 30 days, artifacts are
  # kept under a disk budget (oldest unpinned finished runs purged first)
  TUMBLEWEED_LEASE_TTL_S: "60"
  TUMBLEWEED_REAPER_INTERVAL_S: "10"
  TUMBLEWEED_RUN_TTL_S: "2592000"
  TUMBLEWEED_ARTIFACTS_BUDGET_BYTES: ${TUMBLEWEED_ARTIFACTS_BUDGET_BYTES:-20000000000}
  TUMBLEWEED_API_KEYS: ${TUMBLEWEED_API_KEYS:-}
  TUMBLEWEED_ADMIN_OWNERS: ${TUMBLEWEED_ADMIN_OWNERS:-}

services:
  redis:
    image: redis:7.4-alpine
    # sizing: ~0.6 kB per rover of every unexpired run (per-rover results as JSON; tracks live in the
    # artifacts volume) + ~5 kB per run record + the queue. 2 GB holds ~3 M rover-results (~15 runs
    # at the max_rovers_per_run cap). noeviction: at the limit writes fail (503 to clients) instead
    # of evicting kombu's keys (that breaks the broker); lower TUMBLEWEED_RUN_TTL_S or raise it.
    command: ["redis-server", "--appendonly", "yes", "--appendfsync", "everysec",
              "--maxmemory", "${TUMBLEWEED_REDIS_MAXMEMORY:-2gb}", "--maxmemory-policy", "noeviction",
              "--requirepass", "${TUMBLEWEED_REDIS_PASSWORD:?set TUMBLEWEED_REDIS_PASSWORD}"]
    environment:
      REDISCLI_AUTH: ${TUMBLEWEED_REDIS_PASSWORD:?set TUMBLEWEED_REDIS_PASSWORD}  # for the healthcheck's redis-cli
    volumes:
      - redis-data:/data
    healthcheck:
      test: ["CMD", "redis-cli", "ping"]  # authenticates with REDISCLI_AUTH
      interval: 5s
      timeout: 3s
      retries: 10
      start_period: 5s
    restart: unless-stopped

  minio:
    # S3-compatible object store for the artifacts; its console stays on loopback
    image: minio/minio:RELEASE.2025-09-07T16-13-09Z
    command: ["server", "/data", "--console-address", ":9001"]
    environment:
      MINIO_ROOT_USER: ${AWS_ACCESS_KEY_ID:-tumbleweed}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:?set MINIO_ROOT_PASSWORD}
    volumes:
      - minio-data:/data
    ports:
      - "127.0.0.1:9001:9001"
    healthcheck:
      test: ["CMD", "mc", "ready", "local"]
      interval: 5s
      timeout: 5s
      retries: 10
      start_period: 5s
    restart: unless-stopped

  minio-init:
    # the bucket, once (idempotent); exits 0
    image: minio/mc:RELEASE.2025-08-13T08-35-41Z
    entrypoint: ["/bin/sh", "-c"]
    command: ["mc alias set local http://minio:9000 \"$$MINIO_ROOT_USER\" \"$$MINIO_ROOT_PASSWORD\" && mc mb --ignore-existing local/tumbleweed"]
    environment:
      MINIO_ROOT_USER: ${AWS_ACCESS_KEY_ID:-tumbleweed}
      MINIO_ROOT_PASSWORD: ${MINIO_ROOT_PASSWORD:?set MINIO_ROOT_PASSWORD}
    depends_on:
      minio:
        condition: service_healthy
    restart: "no"

  api:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      args:
        TUMBLEWEED_COMMIT: ${TUMBLEWEED_COMMIT:-unknown}  # TUMBLEWEED_COMMIT=$(git rev-parse HEAD) docker compose ...
    image: tumbleweed-service:latest
    command: ["uvicorn", "service.main:app", "--host", "0.0.0.0", "--port", "8000", "--proxy-headers"]
    environment: *service-env
    ports:
      - "127.0.0.1:8000:8000"
    depends_on:
      redis:
        condition: service_healthy
        restart: true
      minio-init:
        condition: service_completed_successfully
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request; urllib.request.urlopen('http://127.0.0.1:8000/healthz', timeout=3)"]
      interval: 10s
      timeout: 5s
      retries: 5
      start_period: 20s
    restart: unless-stopped

  worker:
    image: tumbleweed-service:latest
    # no container_name and no ports: `--scale worker=N` starts N identical workers
    command: ["celery", "-A", "service.worker", "worker", "-P", "prefork", "--loglevel", "INFO"]
    environment: *service-env
    depends_on:
      redis:
        condition: service_healthy
        restart: true
      minio-init:
        condition: service_completed_successfully
      api:
        condition: service_started
    healthcheck:
      test: ["CMD", "celery", "-A", "service.worker", "inspect", "ping", "--timeout", "5"]
      interval: 30s
      timeout: 15s
      retries: 3
      start_period: 60s
    # SIGTERM = warm shutdown; longer than the soft-shutdown window (20 s) + margin, else every
    # `docker compose down` acts like SIGKILL and chunks wait out the visibility timeout
    stop_grace_period: 60s
    restart: unless-stopped

volumes:
  redis-data:
  minio-data:

# A worker-only host: joins a stack whose Redis and object store run elsewhere. On the new host:
#   export TUMBLEWEED_REDIS_URL='rediss://:PASSWORD@api-host:6380/0'   # or redis://:PASSWORD@... on a trusted LAN
#   export TUMBLEWEED_ARTIFACTS_URL='s3://tumbleweed/artifacts'
#   export AWS_ENDPOINT_URL=https://store-host:9000 AWS_ACCESS_KEY_ID=... AWS_SECRET_ACCESS_KEY=...
#   docker compose -f docker/docker-compose.worker.yml up -d --scale worker=$(nproc)
# No volume is shared with the API host; built-in terrain and climate ship in the image. An MCD
# directory or a custom MEGDR must be mounted at the same path as on the API host (a worker whose
# data checksum differs refuses the chunk).
name: tumbleweed-worker-host

services:
  worker:
    build:
      context: ..
      dockerfile: docker/Dockerfile
      args:
        TUMBLEWEED_COMMIT: ${TUMBLEWEED_COMMIT:-unknown}
    image: tumbleweed-service:latest
    command: ["tumbleweed", "worker", "--concurrency", "1"]
    environment:
      TUMBLEWEED_REDIS_URL: ${TUMBLEWEED_REDIS_URL:?set TUMBLEWEED_REDIS_URL (with the password)}
      TUMBLEWEED_ARTIFACTS_URL: ${TUMBLEWEED_ARTIFACTS_URL:?set TUMBLEWEED_ARTIFACTS_URL (s3://bucket/prefix)}
      TUMBLEWEED_REDIS_CA_FILE: ${TUMBLEWEED_REDIS_CA_FILE:-}
      AWS_ENDPOINT_URL: ${AWS_ENDPOINT_URL:?set AWS_ENDPOINT_URL}
      AWS_ACCESS_KEY_ID: ${AWS_ACCESS_KEY_ID:?set AWS_ACCESS_KEY_ID}
      AWS_SECRET_ACCESS_KEY: ${AWS_SECRET_ACCESS_KEY:?set AWS_SECRET_ACCESS_KEY}
      AWS_REGION: ${AWS_REGION:-us-east-1}
      TUMBLEWEED_SOFT_TIME_LIMIT_S: "1800"
      TUMBLEWEED_HARD_TIME_LIMIT_S: "2100"
      TUMBLEWEED_VISIBILITY_TIMEOUT_S: "2700"
      TUMBLEWEED_WORKER_SOFT_SHUTDOWN_TIMEOUT_S: "20"
      TUMBLEWEED_LEASE_TTL_S: "60"
    healthcheck:
      test: ["CMD", "celery", "-A", "service.worker", "inspect", "ping", "--timeout", "5"]
      interval: 30s
      timeout: 15s
      retries: 3
      start_period: 60s
    stop_grace_period: 60s
    restart: unless-stopped
